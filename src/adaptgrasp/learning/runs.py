"""Reading a training run folder (layout: `adaptgrasp.learning.train`): its configuration, its checkpoints and the
policies it kept. Training writes these folders; evaluation, the report and the analysis scripts read them through
this module, without depending on training."""

from __future__ import annotations

import json
from pathlib import Path

from adaptgrasp.learning.config import TrainConfig


def read_config(run_dir) -> TrainConfig:
    """The TrainConfig a run folder was trained with (its config.json)."""
    path = Path(run_dir) / "config.json"
    if not path.exists():
        raise ValueError(f"{run_dir} is not a training run folder (no config.json)")
    return TrainConfig.from_dict(json.loads(path.read_text()))


def latest_checkpoint(out) -> Path | None:
    pointer = Path(out) / "checkpoints" / "latest"
    if not pointer.exists():
        return None
    path = pointer.parent / pointer.read_text().strip()
    return path if (path / "state.json").exists() else None


def load_policy(run_dir, step: int | None = None):
    """The SAC model of a run folder at `step` (model_at; default its newest), without environments."""
    return load_model(model_at(run_dir, step))


def model_at(run_dir, step: int | None = None) -> Path:
    """The saved model of a run's policy at environment step `step` (policies/step_N.zip, or the final or latest
    checkpoint's model when it was saved at that step); None: the newest (newest_model)."""
    if step is None:
        return newest_model(run_dir)
    run = Path(run_dir)
    kept = run / "policies" / f"step_{step}.zip"
    if kept.exists():
        return kept
    try:
        newest = newest_model(run)
    except ValueError:  # neither a final policy nor a checkpoint: the error below says what there is
        newest = None
    if newest is not None and _saved_step(newest) == step:
        return newest
    raise ValueError(f"{run} has no policy at step {step}; it has steps {policy_steps(run)}")


def policy_steps(run_dir) -> list[int]:
    """The steps at which a run's policy can be evaluated (model_at), ascending."""
    run = Path(run_dir)
    steps = {int(p.stem.removeprefix("step_")) for p in (run / "policies").glob("step_*.zip")}
    try:
        steps.add(_saved_step(newest_model(run)))
    except ValueError:  # neither a final policy nor a checkpoint
        pass
    return sorted(steps)


def newest_model(run_dir) -> Path:
    """final/model.zip, unless the latest checkpoint is further on (a run resumed to more steps keeps its earlier
    final until it reaches its new end)."""
    run = Path(run_dir)
    final, checkpoint = run / "final" / "model.zip", latest_checkpoint(run)
    if checkpoint is None and not final.exists():
        raise ValueError(f"{run} holds neither final/model.zip nor a checkpoint")
    if checkpoint is not None and (not final.exists() or _saved_step(checkpoint / "model.zip") > _saved_step(final)):
        return checkpoint / "model.zip"
    return final


def newest_policy_step(run_dir) -> int:
    """The environment step of the policy load_policy gives, read without loading it."""
    return _saved_step(newest_model(run_dir))


def _saved_data(path) -> dict:
    """The JSON attributes of a saved SB3 model (its zip's `data` entry), read without unpickling anything."""
    import zipfile

    with zipfile.ZipFile(path) as archive:
        return json.loads(archive.read("data"))


def _saved_step(path) -> int:
    """The environment step a saved SB3 model was saved at."""
    return int(_saved_data(path)["num_timesteps"])


def load_model(path, env=None):
    """SAC.load with the learner class the model was trained with."""
    from stable_baselines3 import SAC

    learner = SAC
    if _policy_class_name(path) == "SnapshotSACPolicy":
        from adaptgrasp.learning.visual import SnapshotSAC

        learner = SnapshotSAC  # the visual variant's own update; SAC.load would train it with SB3's
    elif _saved_data(path).get("held_target_entropy") is not None:
        from adaptgrasp.learning.split_entropy import SplitEntropySAC

        learner = SplitEntropySAC  # and its own temperatures, which SAC.load would drop
    return learner.load(path, env=env, device="cpu")


def _policy_class_name(path) -> str:
    """The class name of the policy a saved SB3 model holds (read from its zip, without unpickling it)."""
    import base64
    import pickletools

    entry = _saved_data(path)["policy_class"]
    pickled = base64.b64decode(entry[":serialized:"])
    strings = [arg for op, arg, _ in pickletools.genops(pickled) if isinstance(arg, str)]
    return strings[-1] if strings else ""

