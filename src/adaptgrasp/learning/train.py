"""`adaptgrasp train`: Soft Actor-Critic (Stable-Baselines3) on one observation variant, resumable.

Run folder
    config.json          the resolved TrainConfig (a resume must match it)
    episodes.csv         one row per finished training episode: step, success, return, length, failure
    eval.csv             one row per periodic evaluation: step, success_rate, mean_return, episodes
    tensorboard/         SB3's scalars (rollout/*, train/*, time/fps) plus eval/*, hyperparameters at start
    checkpoints/latest   the newest complete checkpoint: model.zip (policy, critics, optimizers, entropy
                         coefficient), replay.pkl (the replay buffer), state.json (step, episode count, RNG)
    policies/step_N.zip  the policy of every checkpoint, kept when the checkpoint is replaced (a hard link to its
                         model.zip, so no extra bytes until then): `adaptgrasp eval RUN --step N` evaluates it
    final/model.zip      the trained policy (written at the end)

Resume (`--resume`) reloads the latest checkpoint and truncates episodes.csv / eval.csv to its step, so nothing a
restarted run logs is counted twice. Environments restart at fresh episodes (an episode in flight at the
checkpoint is dropped), so a resumed run is the same learner, not a bit-identical replay of the uninterrupted one.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.utils import FloatSchedule

from adaptgrasp.files import write_atomic, write_json
from adaptgrasp.learning.config import TrainConfig
from adaptgrasp.learning.heap import keep_freed_memory
from adaptgrasp.learning.runs import latest_checkpoint, load_model
from adaptgrasp.learning.variants import make_variant_env, run_env_kwargs

EPISODE_FIELDS = ("step", "success", "return", "length", "failure")
EVAL_FIELDS = ("step", "success_rate", "mean_return", "episodes")
EVAL_SEED = 1_000_000
"""Evaluation episodes use seeds EVAL_SEED + i: disjoint from training seeds (seed * 1000 + worker offsets)."""


def make_vec_env(config: TrainConfig, seed: int, n_envs: int | None = None, subprocess: bool = True):
    """The training environments (one worker process) behind VecMonitor, seeded seed, seed + 1, ..."""
    from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

    from adaptgrasp.sim.vector import BatchedSubprocVecEnv

    n = n_envs or config.n_envs
    kwargs = run_env_kwargs(config)
    if subprocess:
        envs = BatchedSubprocVecEnv(1, n, env_fn=make_variant_env, **kwargs)
    else:
        envs = DummyVecEnv([lambda: make_variant_env(**kwargs) for _ in range(n)])
    envs.seed(seed)
    return VecMonitor(envs)


def _ramp(initial: float, final: float, start: int, end: int, step: float) -> float:
    """`initial` up to `start`, then linear to `final` at `end`, held after."""
    done = min(1.0, max(0.0, (step - start) / (end - start)))
    return initial + done * (final - initial)


def anneal_start(config: TrainConfig) -> int:
    """The environment step where the learning rate and the entropy target start their anneal."""
    return round(config.anneal_from * config.total_steps)


@dataclass(frozen=True)
class LinearDecay:
    """SB3's learning-rate schedule for TrainConfig.learning_rate_final: SB3 passes the progress remaining,
    1 - step / total_steps (its learn() is always called up to config.total_steps), read back here as the step."""

    initial: float
    final: float
    decay_from: int
    total_steps: int

    def __call__(self, progress_remaining: float) -> float:
        step = (1.0 - progress_remaining) * self.total_steps
        return _ramp(self.initial, self.final, self.decay_from, self.total_steps, step)


def learning_rate_schedule(config: TrainConfig):
    """The learning rate SB3 is given: the constant, or the decay of learning_rate_final."""
    if config.learning_rate_final is None:
        return config.learning_rate
    return LinearDecay(config.learning_rate, config.learning_rate_final, anneal_start(config), config.total_steps)


def target_entropy_at(config: TrainConfig, step: int) -> float:
    """The entropy target per dimension at environment step `step`: target_entropy, or its ramp to
    target_entropy_final at total_steps (an extended run stretches it, as the learning rate's)."""
    if config.target_entropy_final is None:
        return config.target_entropy
    return _ramp(config.target_entropy, config.target_entropy_final, anneal_start(config), config.total_steps, step)


def build_model(config: TrainConfig, env):
    """The SAC learner of `config` (its logger is set by the caller)."""
    from stable_baselines3 import SAC

    # fused Adam: the same update, ~10 % less time per SAC step on 2 cores (measured against the default)
    policy_kwargs: dict = {"net_arch": list(config.net_arch), "optimizer_kwargs": {"fused": True}}
    extra: dict = {}
    learner, policy = SAC, "MlpPolicy"
    entropy_dims = float(np.prod(env.action_space.shape))
    if config.held_target_entropy is not None:  # summed over the dimensions, as SB3's target_entropy
        from adaptgrasp.learning.split_entropy import SplitEntropySAC

        learner = SplitEntropySAC
        extra["held_target_entropy"] = config.held_target_entropy * entropy_dims
    if config.variant == "visual":
        from adaptgrasp.learning.visual import (
            SnapshotCNN,
            SnapshotSAC,
            SnapshotSACPolicy,
        )

        learner, policy = SnapshotSAC, SnapshotSACPolicy  # SnapshotSAC picks its snapshot replay buffer
        policy_kwargs.update(features_extractor_class=SnapshotCNN,
                             features_extractor_kwargs={"features_dim": config.visual.features})
        extra.update(image_shift=config.visual.image_shift, snapshot_group=config.visual.snapshot_group)
    elif config.input_e_scale != 1.0:
        from adaptgrasp.learning.context import ScaledContext

        e_block = {"e_dims": len(config.task_config().normalization_ranges.names), "e_scale": config.input_e_scale}
        if config.variant == "state":
            from adaptgrasp.learning.variants import StateObservation

            e_block["e_start"] = StateObservation.E_START
        policy_kwargs.update(features_extractor_class=ScaledContext, features_extractor_kwargs=e_block)
    return learner(policy, env,
                   learning_rate=learning_rate_schedule(config), buffer_size=config.buffer_size,
                   learning_starts=config.learning_starts, batch_size=config.batch_size, tau=config.tau,
                   gamma=config.gamma, train_freq=1, gradient_steps=config.gradient_steps,
                   ent_coef="auto", target_entropy=target_entropy_at(config, 0) * entropy_dims,
                   policy_kwargs=policy_kwargs, seed=config.seed, device="cpu", verbose=0, **extra)


def evaluate(model, config: TrainConfig, episodes: int, seed: int = EVAL_SEED) -> dict:
    """The deterministic policy on `episodes` fixed seeds, randomization as in training (one env, this process)."""
    from adaptgrasp.sim.episodes import ModelPolicy, run_episodes, summarize

    env = make_variant_env(**run_env_kwargs(config))
    try:
        summary = summarize(run_episodes(env, ModelPolicy(model), range(seed, seed + episodes)))
    finally:
        env.close()
    return {"success_rate": summary["success_rate"], "mean_return": summary["mean_return"], "episodes": episodes}


def _append_csv(path: Path, fields: tuple[str, ...], rows: list[dict]) -> None:
    new = not path.exists()
    with path.open("a", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields)
        if new:
            writer.writeheader()
        writer.writerows(rows)


def _truncate_csv(path: Path, fields: tuple[str, ...], max_step: int) -> None:
    if not path.exists():
        return
    with path.open(newline="") as f:
        rows = [r for r in csv.DictReader(f) if int(float(r["step"])) <= max_step]
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields)
        writer.writeheader()
        writer.writerows(rows)
    os.replace(tmp, path)


def _save_checkpoint(model, out: Path, state: dict) -> None:
    """Write a complete checkpoint folder, then swap it in as `latest` (the old one is removed only after)."""
    root = out / "checkpoints"
    root.mkdir(parents=True, exist_ok=True)
    staging = root / f"step_{model.num_timesteps}.tmp"
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir()
    model.save(staging / "model.zip")
    model.save_replay_buffer(staging / "replay.pkl")
    write_json(staging / "state.json", state, indent=None)
    final = root / f"step_{model.num_timesteps}"
    shutil.rmtree(final, ignore_errors=True)
    os.replace(staging, final)
    write_atomic(root / "latest", final.name)
    _keep_policy(out, final / "model.zip", model.num_timesteps)
    for old in root.glob("step_*"):
        if old != final:
            shutil.rmtree(old, ignore_errors=True)


def _keep_policy(out: Path, model_zip: Path, step: int) -> None:
    """policies/step_N.zip for a saved model: a hard link (a copy where the file system has none), swapped in
    atomically; one that exists is left alone."""
    target = out / "policies" / f"step_{step}.zip"
    if target.exists():
        return
    target.parent.mkdir(exist_ok=True)
    staging = target.with_name(target.name + ".tmp")
    staging.unlink(missing_ok=True)
    try:
        os.link(model_zip, staging)
    except OSError:
        shutil.copy2(model_zip, staging)
    os.replace(staging, target)


class _Monitor(BaseCallback):
    """Episode log, progress bar (steps/s, success of the last 100 episodes, ETA), evaluation and checkpoints."""

    def __init__(self, config: TrainConfig, out: Path, progress: bool, episodes_done: int):
        super().__init__()
        self.config, self.out, self.progress = config, out, progress
        self.episodes_done = episodes_done
        self.recent: list[int] = []
        self.next_eval = self.next_checkpoint = 0
        self.checkpoint_due = False
        self.bar = None

    def _on_training_start(self) -> None:
        from tqdm import tqdm

        step, c = self.model.num_timesteps, self.config
        self.next_eval = (step // c.eval_every + 1) * c.eval_every
        self.next_checkpoint = (step // c.checkpoint_every + 1) * c.checkpoint_every
        self.bar = tqdm(total=c.total_steps, initial=step, disable=not self.progress, unit="step",
                        desc=f"{c.variant} seed {c.seed}", smoothing=0.05)
        self.entropy_dims = int(np.prod(self.model.action_space.shape))

    def _on_step(self) -> bool:
        rows = []
        for done, info in zip(self.locals["dones"], self.locals["infos"]):
            if done:
                episode = info["episode"]
                rows.append({"step": self.num_timesteps, "success": int(bool(info.get("is_success"))),
                             "return": round(float(episode["r"]), 4), "length": int(episode["l"]),
                             "failure": info.get("failure") or ""})
        if rows:
            _append_csv(self.out / "episodes.csv", EPISODE_FIELDS, rows)
            self.episodes_done += len(rows)
            self.recent = (self.recent + [r["success"] for r in rows])[-100:]
        step = self.num_timesteps
        if self.bar is not None:
            self.bar.update(step - self.bar.n)
            if rows:
                self.bar.set_postfix(success=f"{np.mean(self.recent):.2f}", episodes=self.episodes_done, refresh=False)
        if step >= self.next_eval:
            result = evaluate(self.model, self.config, self.config.eval_episodes)
            for key in ("success_rate", "mean_return"):
                self.logger.record(f"eval/{key}", result[key])
            _append_csv(self.out / "eval.csv", EVAL_FIELDS, [{"step": step, **result}])
            self.next_eval += self.config.eval_every
        if step >= self.next_checkpoint:
            self.checkpoint_due = True
        return True

    def _on_rollout_end(self) -> None:
        # SB3 updates right after the rollout: the entropy target of this step's updates
        self.set_entropy_target(self.num_timesteps)

    def set_entropy_target(self, step: int) -> None:
        """The entropy target of the updates that belong to `step`."""
        if self.config.target_entropy_final is not None:
            self.model.target_entropy = target_entropy_at(self.config, step) * self.entropy_dims

    def _on_rollout_start(self) -> None:
        # Here, not in _on_step: SB3 stores a step's transition after the callback and updates after the rollout,
        # so only now does the state on disk equal the learner's after step n (transition and update included).
        if self.checkpoint_due:
            self.save()
            self.checkpoint_due = False
            every = self.config.checkpoint_every
            self.next_checkpoint = (self.num_timesteps // every + 1) * every

    def save(self) -> None:
        _save_checkpoint(self.model, self.out, {"step": self.num_timesteps, "episodes": self.episodes_done})

    def _on_training_end(self) -> None:
        if self.bar is not None:
            self.bar.close()


def train(out_dir, config: TrainConfig = TrainConfig(), resume: bool = False, progress: bool = True,
          threads: int = 2) -> dict:
    """Train (or resume) one run into `out_dir`; returns a summary with the final evaluation."""
    import torch

    out = Path(out_dir)
    config_path = out / "config.json"
    if config_path.exists():
        if not resume:
            raise ValueError(f"{out} already holds a run; pass --resume to continue it, or choose another --out")
        # through TrainConfig: a run saved before a setting existed ran with that setting's default
        mismatch = TrainConfig.from_dict(json.loads(config_path.read_text())).differences(config)
        if mismatch:
            raise ValueError(f"{out} holds a run with different {mismatch}; resume with the same options "
                             "(only --total-steps may change, to extend a run)")
    elif resume and out.exists() and any(out.iterdir()):
        raise ValueError(f"{out} has no config.json: not a training run folder")
    if config.encoder_artifact is not None:
        from adaptgrasp.learning.variants import grammar_artifact

        grammar_artifact(config.grammar, config.encoder_artifact)  # a clear error now, not in a worker process
    if not 1 <= threads <= 64:
        raise ValueError(f"threads must lie in [1, 64], got {threads}")
    out.mkdir(parents=True, exist_ok=True)
    write_json(config_path, config.to_dict())
    torch.set_num_threads(threads)
    if config.variant == "visual":
        keep_freed_memory()  # its 16 MB snapshot batches; the MLP variants' updates fault in a few pages at most

    checkpoint = latest_checkpoint(out) if resume else None
    episodes_done = 0
    env_seed = config.seed * 1000
    if checkpoint is not None:
        state = json.loads((checkpoint / "state.json").read_text())
        episodes_done = state["episodes"]
        for name, fields in (("episodes.csv", EPISODE_FIELDS), ("eval.csv", EVAL_FIELDS)):
            _truncate_csv(out / name, fields, state["step"])
        env_seed += state["step"]  # fresh episodes after a resume, not a replay of the ones already seen
        _keep_policy(out, checkpoint / "model.zip", state["step"])  # a run checkpointed before policies/ existed
    else:
        for name in ("episodes.csv", "eval.csv"):
            (out / name).unlink(missing_ok=True)
    env = make_vec_env(config, env_seed)
    try:
        model = restore(checkpoint, env) if checkpoint is not None else build_model(config, env)
        if checkpoint is not None and config.learning_rate_final is not None:
            # the saved decay ends at the saved run's total_steps; one extended by --total-steps ends at its new one
            model.learning_rate = learning_rate_schedule(config)  # what SB3 saves, and rebuilds lr_schedule from
            model.lr_schedule = FloatSchedule(model.learning_rate)
        model.set_logger(_logger(out))
        if checkpoint is None and config.demo_episodes:
            _seed_replay(model, config, progress)
        if checkpoint is None:  # the hyperparameters, once, at the start of a run
            from stable_baselines3.common.logger import HParam

            model.logger.record("hparams", HParam(
                {k: (str(v) if not isinstance(v, (int, float, str, bool)) else v)
                 for k, v in _flat(config.to_dict()).items()}, {"eval/success_rate": 0.0}), exclude=("stdout",))
            model.logger.dump(0)
        remaining = config.total_steps - model.num_timesteps
        started = time.perf_counter()
        if remaining > 0:
            monitor = _Monitor(config, out, progress, episodes_done)
            model.learn(total_timesteps=remaining, callback=monitor, log_interval=20, reset_num_timesteps=False)
            monitor.save()  # the final state, after the last update
        wall = time.perf_counter() - started
        (out / "final").mkdir(exist_ok=True)
        model.save(out / "final" / "model.zip")
        final_eval = evaluate(model, config, config.eval_episodes)
    finally:
        env.close()
    summary = {"variant": config.variant, "seed": config.seed, "steps": int(model.num_timesteps),
               "wall_s_this_run": wall, "final_eval": final_eval}
    write_json(out / "summary.json", summary)
    return summary


DEMO_SEED = 2_000_000
"""Oracle episodes use seeds DEMO_SEED + i: disjoint from training and evaluation seeds."""


def _seed_replay(model, config: TrainConfig, progress: bool) -> None:
    """Fill the replay buffer with oracle episodes seen through the variant (they count as no environment steps)."""
    from adaptgrasp.learning.demos import add_to_buffer, scripted_transitions

    env = make_variant_env(**run_env_kwargs(config))
    try:
        transitions = scripted_transitions(env, config.demo_episodes, DEMO_SEED + config.seed * 10_000, progress)
    finally:
        env.close()
    add_to_buffer(model.replay_buffer, transitions)


def restore(checkpoint, env=None):
    """The SAC model of a checkpoint folder with its replay buffer, step count and entropy coefficient."""
    checkpoint = Path(checkpoint)
    model = load_model(checkpoint / "model.zip", env=env)
    model.load_replay_buffer(checkpoint / "replay.pkl")
    if hasattr(model.replay_buffer, "restart_episodes"):
        model.replay_buffer.restart_episodes()  # the environments restart at fresh episodes (see the module doc)
    return model


def _logger(out: Path):
    from stable_baselines3.common.logger import configure

    return configure(str(out / "tensorboard"), ["tensorboard"])


def _flat(d: dict, prefix: str = "") -> dict:
    flat = {}
    for k, v in d.items():
        if isinstance(v, dict):
            flat.update(_flat(v, f"{prefix}{k}."))
        else:
            flat[f"{prefix}{k}"] = v
    return flat


