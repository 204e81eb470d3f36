"""`adaptgrasp reproduce`: the paper's experiment end to end, resumable.

1. the grammar (datasets, autoencoders, both fusion models) unless its artifacts exist (`grammar fit` resumes);
2. every (variant, seed) training run of the preset (a finished run is skipped, an interrupted one resumed);
3. the report over all runs (summary table and learning-curve grid).

Targets and grippers are procedural (built from their ids on demand), so there is no mesh set to build first.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path

from adaptgrasp.files import write_json
from adaptgrasp.learning.config import VARIANTS, TaskOptions, TrainConfig
from adaptgrasp.sim.objects import EVERYDAY_FAMILIES


@dataclass(frozen=True)
class Preset:
    """What one preset trains."""

    variants: tuple[str, ...]
    seeds: tuple[int, ...]
    steps: dict
    """Environment steps per variant."""
    train: dict
    """TrainConfig overrides shared by every run."""
    grammar: dict | None
    """FitConfig overrides (None: the default fit)."""
    description: str
    log_every: int = 1000
    """The report's logging interval in steps (the paper's tables and figures: 1000)."""
    task: str = "adaptgrasp/GraspLift-v0"
    """The task every run trains on and the grammar is fit on (`adaptgrasp.sim.tasks.TASK_IDS`)."""
    families: tuple[str, ...] = ()
    """The target families of training and of the grammar's training samples (empty: the task's)."""


PRESETS = {
    "smoke": Preset(
        variants=("latent_env", "latent", "visual", "state"), seeds=(0,),
        steps={v: 1_200 for v in VARIANTS},
        train={"n_envs": 2, "gradient_steps": 1, "learning_starts": 800, "demo_episodes": 2, "batch_size": 64,
               "buffer_size": 5_000, "eval_every": 600, "eval_episodes": 2, "checkpoint_every": 600,
               "net_arch": (64, 64)},
        grammar={"data": {"episodes": 40, "held_out_episodes": 12}, "target_latents": (8, 32), "target_steps": 15,
                 "gripper_steps": 10, "fusion_steps": 40, "n_train_grippers": 8, "width": 4, "checkpoint_every": 10},
        description="every stage in a few minutes, for CI and first contact (numbers mean nothing)",
        log_every=100,  # 12 points per curve over 1,200 steps, where 1000 would leave one and an empty figure
    ),
    "default": Preset(
        variants=("latent_env", "latent"), seeds=(0, 1, 2),
        steps={v: 300_000 for v in VARIANTS},
        train={}, grammar=None,
        description="the paper's comparison on the recommended configuration: latent_env and latent x 3 seeds at "
                    "300k steps each (--variants visual adds the one-shot visual variant, whose CNN makes each "
                    "update several times dearer)",
    ),
    "space": Preset(
        variants=("latent_env", "latent", "latent_hist", "latent_window", "state", "state_blind"), seeds=(0, 1, 2),
        steps={v: 300_000 for v in VARIANTS},
        # No charge for lifting fast: the time budget fails slow lifts. With GraspLift-v0's lift_speed -3,
        # insufficient_lift grew to half of latent_env's episodes (0.27 at 60-80k); at 0, 0.05 (latent_env seed 0,
        # benchmarks/results/space_learning_seed0.json).
        train={"reward": {"lift_speed": 0.0}}, grammar={}, task="adaptgrasp/GraspLiftSpace-v1",
        description="the paper's claim on the space family (Earth to near-microgravity, where knowing e decides the "
                    "grasp): latent_env, latent, adaptation without e (latent_hist with its phase 2, latent_window) "
                    "and the privileged state with and without e, 3 seeds x 300k steps, with no lift-speed charge",
    ),
    "everyday": Preset(
        variants=("latent_env", "latent"), seeds=(0, 1, 2),
        steps={v: 300_000 for v in VARIANTS},
        train={}, grammar={}, families=EVERYDAY_FAMILIES,
        description="the default comparison on the shapes people grasp: the training families with flat, thin, small "
                    "and irregular ones (sim.objects.EVERYDAY_FAMILIES), grammar refit on them; for third-party sets",
    ),
    "paper": Preset(
        variants=("latent_env", "latent", "visual"), seeds=(0,),
        steps={"latent_env": 10_000_000, "latent": 6_000_000, "visual": 10_000_000, "state": 10_000_000},
        train={"buffer_size": 1_000_000, "checkpoint_every": 250_000, "eval_every": 100_000}, grammar=None,
        description="the paper's budgets (Table results_summary): 10M / 6M / 10M steps, one seed each",
    ),
}


def _fit_config(overrides: dict | None, task: str, families: tuple[str, ...]):
    from adaptgrasp.grammar.dataset import DatasetConfig
    from adaptgrasp.grammar.train import FitConfig

    overrides = dict(overrides or {})
    data = DatasetConfig(**{**overrides.pop("data", {}), "task": task, "families": families})
    return FitConfig(data=data, **overrides)


def plan(preset: str, out=None, variants=None, seeds=None) -> dict:
    """The runs a preset consists of: {"grammar": folder, "fit": FitConfig, "runs": [(folder, TrainConfig)]}."""
    if preset not in PRESETS:
        raise ValueError(f"preset must be one of {sorted(PRESETS)}, got {preset!r}")
    p = PRESETS[preset]
    variants = tuple(variants or p.variants)
    unknown = [v for v in variants if v not in VARIANTS]
    if unknown:
        raise ValueError(f"variants {unknown}: accepted {list(VARIANTS)}")
    seeds = tuple(seeds if seeds is not None else p.seeds)
    if not seeds or any((not isinstance(s, int)) or s < 0 for s in seeds):
        raise ValueError(f"seeds must be integers >= 0, got {seeds!r}")
    root = Path(out or f"outputs/reproduce_{preset}")
    grammar = root / "grammar"
    runs = []
    for variant in variants:
        for seed in seeds:
            config = TrainConfig(variant=variant, seed=seed, total_steps=p.steps[variant], grammar=str(grammar),
                                 task=TaskOptions(id=p.task, object_families=p.families), **p.train)
            runs.append((root / "runs" / f"{variant}_seed{seed}", config))
    return {"root": root, "grammar": grammar, "fit": _fit_config(p.grammar, p.task, p.families), "runs": runs}


def _check_saved_runs(runs, preset: str) -> None:
    """Before any work: a run folder saved under other settings (say, by an earlier version of the preset) would be
    skipped as finished, or refused half-way by train, and its logs would enter the report under the wrong label."""
    for run, config in runs:
        saved = run / "config.json"
        if saved.exists() and (diff := TrainConfig.from_dict(json.loads(saved.read_text())).differences(config)):
            raise ValueError(f"{run} holds a run with settings other than preset {preset}'s (differing: "
                             f"{', '.join(diff)}); move it aside or pass another --out")


def _finished(run: Path, config: TrainConfig) -> bool:
    summary = run / "summary.json"
    return summary.exists() and json.loads(summary.read_text()).get("steps", 0) >= config.total_steps


def _train_job(run: str, config: dict, threads: int, log: str) -> None:
    """One training run in its own process, its output in `log` (the parent shows the overall progress)."""
    import contextlib
    import traceback

    from adaptgrasp.learning.train import train

    config_obj = TrainConfig.from_dict(config)
    with open(log, "a") as stream, contextlib.redirect_stdout(stream), contextlib.redirect_stderr(stream):
        try:
            train(run, config_obj, resume=(Path(run) / "config.json").exists(), progress=True, threads=threads)
        except BaseException:
            traceback.print_exc(file=stream)  # into the log, not the terminal the parent's progress bar owns
            raise SystemExit(1) from None


def _steps_done(run: Path) -> int:
    """The step of the last logged episode (read from the end of episodes.csv, which may be being appended to)."""
    path = run / "episodes.csv"
    try:
        with open(path, "rb") as f:
            f.seek(max(0, path.stat().st_size - 4096))
            lines = f.read().decode(errors="replace").splitlines()
    except OSError:
        return 0
    for line in reversed(lines[1:] if len(lines) > 1 else []):
        first = line.split(",", 1)[0]
        if first.isdigit():
            return int(first)
    return 0


def launch_order(jobs: list[tuple[Path, TrainConfig]]) -> list[tuple[Path, TrainConfig]]:
    """Visual runs first, the rest in their given order: the CNN's updates make a visual run the longest by far
    (~11x a latent one's per step), so starting it first lets the other runs fill the free slots beside it."""
    return sorted(jobs, key=lambda job: job[1].variant != "visual")


def run_threads(parallel: int, threads: int | None) -> int:
    """Torch threads per training run: `threads` when given, else the cores shared out among the parallel runs."""
    import os

    return threads or max(1, (os.cpu_count() or 2) // parallel)


def _train_parallel(jobs: list[tuple[Path, TrainConfig]], parallel: int, progress: bool,
                    threads: int | None = None) -> None:
    """Train `parallel` runs at a time, each a spawned process, the cores shared out as torch threads (on 2 cores,
    two 1-thread learners side by side: 50-52 steps/s each, ~1.4x the 72 of one 2-thread learner alone)."""
    import multiprocessing as mp
    import time

    from tqdm import tqdm

    context = mp.get_context("spawn")
    threads = run_threads(parallel, threads)
    pending, running = launch_order(jobs), []
    bar = tqdm(total=sum(c.total_steps for _, c in jobs), disable=not progress, desc="training", unit="step")
    done_steps = 0
    try:
        while pending or running:
            while pending and len(running) < parallel:
                run, config = pending.pop(0)
                run.parent.mkdir(parents=True, exist_ok=True)
                log = run.parent / f"{run.name}.log"
                process = context.Process(target=_train_job, args=(str(run), config.to_dict(), threads, str(log)))
                process.start()
                running.append((run, config, process, log))
            time.sleep(2.0)
            for job in list(running):
                run, config, process, log = job
                if process.exitcode is None:
                    continue
                running.remove(job)
                if process.exitcode != 0:
                    raise RuntimeError(f"training {run} failed (exit code {process.exitcode}); see {log}")
                done_steps += config.total_steps
            bar.n = done_steps + sum(min(_steps_done(r), c.total_steps) for r, c, _, _ in running)
            bar.set_postfix(running=", ".join(r.name for r, _, _, _ in running), refresh=False)
            bar.refresh()
    finally:
        for _, _, process, _ in running:  # an error or Ctrl-C: stop the others; their checkpoints resume
            process.terminate()
            process.join()
        bar.close()


@contextlib.contextmanager
def _torch_threads(threads: int | None):
    """torch's intra-op threads set to `threads` inside the block (None: left as they are)."""
    import torch

    before = torch.get_num_threads()
    if threads:
        torch.set_num_threads(threads)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def reproduce(preset: str = "default", out=None, variants=None, seeds=None, progress: bool = True,
              parallel: int = 3, threads: int | None = None) -> dict:
    """Run a preset end to end; `parallel` training runs at a time (1: one after another, 2 torch threads).
    threads caps the torch threads of the grammar fit and of each run (default: the cores shared out), so that two
    calls side by side do not oversubscribe the cores."""
    from adaptgrasp.evaluation.report import report
    from adaptgrasp.grammar.train import fit
    from adaptgrasp.learning.adapt import MODULE_DIR, adapt
    from adaptgrasp.learning.train import train

    if not 1 <= parallel <= 8:
        raise ValueError(f"parallel must lie in [1, 8], got {parallel}")
    if threads is not None and not 1 <= threads <= 64:
        raise ValueError(f"threads must lie in [1, 64], got {threads}")
    work = plan(preset, out, variants, seeds)
    _check_saved_runs(work["runs"], preset)
    root: Path = work["root"]
    root.mkdir(parents=True, exist_ok=True)
    write_json(root / "preset.json", {"preset": preset, **dataclasses.asdict(PRESETS[preset]),
                                      "runs": [str(r.relative_to(root)) for r, _ in work["runs"]]})
    if any(c.encoder_artifact is not None for _, c in work["runs"]):
        if not all((work["grammar"] / "artifacts" / v / "hash.txt").exists() for v in ("latent", "latent_env")):
            with _torch_threads(threads):
                fit(work["grammar"], work["fit"], progress=progress)
    todo = [(run, config) for run, config in work["runs"] if not _finished(run, config)]
    if parallel == 1:
        for run, config in todo:
            train(run, config, resume=(run / "config.json").exists(), progress=progress, threads=threads or 2)
    else:
        _train_parallel(todo, parallel, progress, threads)
    for run, config in work["runs"]:  # RMA's phase 2 of every latent_hist run (`adaptgrasp adapt`)
        if config.variant == "latent_hist" and not (run / MODULE_DIR / "adapt.json").exists():
            adapt(run, resume=(run / MODULE_DIR / "data.npz").exists(), progress=progress)
    report_dir = root / "report"
    report([r for r, _ in work["runs"]], report_dir, log_every=PRESETS[preset].log_every)
    return {"report": str(report_dir), "summary_md": (report_dir / "summary.md").read_text()}
