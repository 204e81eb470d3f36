"""`adaptgrasp study STUDY.toml`: a grid of training and evaluation jobs as Ray tasks, one result folder.

    out = "outputs/study"                 # where everything lands (--out overrides)

    [train]                               # optional: variants x seeds training runs -> runs/<variant>_seed<k>
    variants = ["latent_env", "latent"]
    seeds = [0, 1, 2]
    total_steps = 90000
    options = { n_envs = 8 }              # any other TrainConfig field ("task" = TaskOptions fields)

    runs = ["outputs/runs/latent_env_seed0", "outputs/runs/visual_seed0@40000"]
                                          # optional: existing run folders to evaluate as well; FOLDER@STEP pins
                                          # the policy at that step (eval --step) -> evals/<name>/<folder>@<step>

    [[eval]]                              # any number: every run x every eval -> evals/<name>/<variant>_seed<k>
    name = "held_out_objects"
    objects = "held_out_seeds"            # any EvalSpec field
    episodes = 100

Local Ray by default (one machine; a training job takes `train_cpus` cores and as many torch threads, an evaluation
`eval_cpus`; on 2 cores `train_cpus = 1` trains two runs side by side, ~1.4x the steps/s of one), or a Ray cluster
with `--address`; local workers run at the caller's niceness, not Ray's 15, so a study shares the machine fairly with
a training run beside it. The driver writes nothing but the folders' results. A job whose result exists is skipped
before anything is submitted (a training run is finished when final/model.zip and summary.json exist with its step
count; an evaluation when its summary.json exists), and an interrupted training run resumes from its checkpoint. An
evaluation of an older policy than its run's newest (the run trained on since, or will train on in this study) is
refused before any job starts, naming the folders: skipping it would report the old policy, and redoing it would
overwrite a result. At the end `robustness/` holds the report over every evaluation.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import tomllib
from dataclasses import dataclass
from pathlib import Path

from adaptgrasp.evaluation.evaluate import EvalSpec
from adaptgrasp.learning.config import VARIANTS, TrainConfig

STUDY_KEYS = {"out", "train", "runs", "eval", "train_cpus", "eval_cpus"}
TRAIN_KEYS = {"variants", "seeds", "total_steps", "options"}


@dataclass(frozen=True)
class Job:
    kind: str
    """'train' or 'eval'."""
    out: Path
    """The job's result folder."""
    config: object
    """TrainConfig (train) or EvalSpec (eval)."""
    run: Path | None = None
    """The run an evaluation reads."""
    step: int | None = None
    """The run's policy step an evaluation reads (None: its newest)."""

    def done(self) -> bool:
        if self.kind == "eval":
            return (self.out / "summary.json").exists()
        summary = self.out / "summary.json"
        return (self.out / "final" / "model.zip").exists() and summary.exists() and \
            json.loads(summary.read_text()).get("steps", -1) >= self.config.total_steps


def _train_config(variant: str, seed: int, total_steps: int, options: dict) -> TrainConfig:
    options = dict(options)
    fields = {f.name for f in dataclasses.fields(TrainConfig)}
    unknown = sorted(set(options) - fields)
    if unknown:
        raise ValueError(f"study train.options: unknown TrainConfig fields {unknown}")
    return TrainConfig.from_options({**options, "variant": variant, "seed": seed, "total_steps": total_steps})


def load_study(path, out=None) -> dict:
    """Parse and validate a study file: {"out": Path, "jobs": [Job], "train_cpus", "eval_cpus"}."""
    path = Path(path)
    if not path.exists():
        raise ValueError(f"study file {path} does not exist")
    try:
        study = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as error:
        raise ValueError(f"study file {path}: {error}") from None
    unknown = sorted(set(study) - STUDY_KEYS)
    if unknown:
        raise ValueError(f"study: unknown keys {unknown}; accepted {sorted(STUDY_KEYS)}")
    root = Path(out or study.get("out", "outputs/study"))
    jobs: list[Job] = []
    runs: list[tuple[Path, int | None]] = []
    train = study.get("train")
    if train is not None:
        unknown = sorted(set(train) - TRAIN_KEYS)
        if unknown:
            raise ValueError(f"study [train]: unknown keys {unknown}; accepted {sorted(TRAIN_KEYS)}")
        variants, seeds = train.get("variants", ["latent_env"]), train.get("seeds", [0])
        bad = [v for v in variants if v not in VARIANTS]
        if bad:
            raise ValueError(f"study train.variants {bad}: accepted {list(VARIANTS)}")
        for variant in variants:
            for seed in seeds:
                config = _train_config(variant, seed, train.get("total_steps", TrainConfig.total_steps),
                                       train.get("options", {}))
                folder = root / "runs" / f"{variant}_seed{seed}"
                jobs.append(Job("train", folder, config))
                runs.append((folder, None))
    for entry in study.get("runs", []):
        runs.append(_pinned_run(entry))
    names = set()
    for entry in study.get("eval", []):
        entry = dict(entry)
        name = entry.pop("name", None)
        if not name or name in names or "/" in name:
            raise ValueError(f"study [[eval]]: every entry needs a unique name without '/', got {name!r}")
        names.add(name)
        fields = {f.name for f in dataclasses.fields(EvalSpec)}
        unknown = sorted(set(entry) - fields)
        if unknown:
            raise ValueError(f"study eval {name!r}: unknown EvalSpec fields {unknown}")
        spec = EvalSpec(**{k: tuple(v) if isinstance(v, list) else v for k, v in entry.items()})
        spec.cells()
        for run, step in runs:
            folder = run.name if step is None else f"{run.name}@{step}"
            jobs.append(Job("eval", root / "evals" / name / folder, spec, run=run, step=step))
    if not jobs:
        raise ValueError("study: nothing to do (give [train] and/or runs, and [[eval]] entries)")
    cpus = {k: study.get(k, default) for k, default in (("train_cpus", 2), ("eval_cpus", 1))}
    for key, value in cpus.items():
        if not isinstance(value, (int, float)) or value <= 0:
            raise ValueError(f"study {key} must be a number > 0, got {value!r}")
    return {"out": root, "jobs": jobs, **cpus}


def _pinned_run(entry: str) -> tuple[Path, int | None]:
    """A study `runs` entry, FOLDER or FOLDER@STEP, as (folder, step), checked: the folder holds a run and, with a
    step, its policy at that step."""
    from adaptgrasp.learning.runs import model_at

    entry = str(entry)
    folder, at, step_text = entry.rpartition("@") if "@" in entry and not Path(entry, "config.json").exists() \
        else (entry, "", "")
    if at and not step_text.isdigit():
        raise ValueError(f"study runs: {entry!r}: the part after '@' must be an environment step, e.g. @40000")
    run, step = Path(folder), int(step_text) if at else None
    if not (run / "config.json").exists():
        raise ValueError(f"study runs: {folder} is not a training run folder (no config.json)")
    if step is not None:
        try:
            model_at(run, step)
        except ValueError as error:
            raise ValueError(f"study runs: {error}") from None
    return run, step


def _train_job(cwd: str, out: str, config: TrainConfig, threads: int = 2) -> str:
    import os

    from adaptgrasp.learning.train import train

    os.chdir(cwd)  # relative paths in configs (e.g. the grammar folder) mean what they mean to the driver
    train(out, config, resume=Path(out, "config.json").exists(), progress=False, threads=threads)
    return out


def _eval_job(cwd: str, run: str, out: str, spec: EvalSpec, step: int | None = None, _after=None) -> str:
    import os

    from adaptgrasp.evaluation.evaluate import evaluate_run

    os.chdir(cwd)
    evaluate_run(run, out, spec, progress=False, step=step)
    return out


def _init_ray(address: str | None) -> None:
    """Connect to the cluster at `address`, or start local Ray whose workers run at this process's niceness.

    Ray's default worker niceness is 15: beside a training run started by hand, two evaluation jobs got ~6 % of a
    core each (measured on the 2-core machine), so a study crawled until the other run ended. Set
    RAY_worker_niceness=15 to keep a local study in the background on purpose."""
    import os

    import ray

    if address:
        ray.init(address=address, log_to_driver=False)
        return
    unset = "RAY_worker_niceness" not in os.environ
    if unset:
        os.environ["RAY_worker_niceness"] = "0"  # read by the raylet that ray.init starts
    try:
        ray.init(include_dashboard=False, log_to_driver=False, object_store_memory=100 * 1024**2)
    finally:
        if unset:
            del os.environ["RAY_worker_niceness"]


def stale_evaluations(jobs: list[Job]) -> list[str]:
    """The finished evaluations made of another policy than the one they name (their run's newest, or the pinned
    step), or of a run this study trains on: one line each. Evaluations written before summaries recorded
    policy_step (2026-12-17) cannot be checked."""
    from adaptgrasp.learning.runs import newest_policy_step

    training = {job.out: job.config.total_steps for job in jobs if job.kind == "train" and not job.done()}
    newest = functools.cache(newest_policy_step)  # one read of each run's model, however many evaluations it has
    stale = []
    for job in jobs:
        if job.kind != "eval" or not job.done():
            continue
        step = json.loads((job.out / "summary.json").read_text()).get("policy_step")
        if job.run in training:
            stale.append(f"{job.out}: policy step {step}, and this study trains {job.run} on to {training[job.run]}")
        elif job.step is not None:
            if step != job.step:
                stale.append(f"{job.out}: policy step {step}, but the study pins {job.run} at step {job.step}")
        elif step is not None and step != newest(job.run):
            stale.append(f"{job.out}: policy step {step}, but {job.run}'s newest policy is at step {newest(job.run)}")
    return stale


def run_study(path, out=None, address: str | None = None) -> dict:
    """Run the study's unfinished jobs on Ray; returns {"done": [folders run now], "skipped": [...], "report"}."""
    study = load_study(path, out)
    stale = stale_evaluations(study["jobs"])
    if stale:
        raise ValueError("study: evaluations of an older policy than their run's newest (move them away, or give "
                         "the study another --out, to evaluate the newest):\n  " + "\n  ".join(stale))
    pending = [job for job in study["jobs"] if not job.done()]
    skipped = [str(job.out) for job in study["jobs"] if job.done()]
    ran: list[str] = []
    if pending:
        import ray

        started_here = not ray.is_initialized()
        if started_here:
            _init_ray(address)
        try:
            train_task = ray.remote(num_cpus=study["train_cpus"], max_retries=0)(_train_job)
            eval_task = ray.remote(num_cpus=study["eval_cpus"], max_retries=0)(_eval_job)
            cwd = str(Path.cwd())
            trained = {}
            for job in pending:
                if job.kind == "train":
                    job.out.parent.mkdir(parents=True, exist_ok=True)
                    trained[job.out] = train_task.remote(cwd, str(job.out.resolve()), job.config,
                                                         max(1, int(study["train_cpus"])))  # torch threads
            refs = list(trained.values())
            for job in pending:
                if job.kind == "eval":
                    job.out.parent.mkdir(parents=True, exist_ok=True)
                    after = trained.get(job.run)  # an evaluation waits for the run it reads
                    refs.append(eval_task.remote(cwd, str(job.run.resolve()), str(job.out.resolve()), job.config,
                                                 job.step, after))
            ran = [str(Path(p)) for p in ray.get(refs)]
        finally:
            if started_here:
                ray.shutdown()
    report = None
    evals = [job.out for job in study["jobs"] if job.kind == "eval" and job.done()]
    if evals:
        from adaptgrasp.evaluation.robustness import robustness

        report = study["out"] / "robustness"
        robustness(evals, report)
    return {"done": ran, "skipped": skipped, "report": str(report) if report else None}
