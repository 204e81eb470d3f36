"""`adaptgrasp reproduce`: the paper's experiment end to end, resumable.

1. the grammar (datasets, autoencoders, both fusion models) unless its artifacts exist (`grammar fit` resumes);
2. every (variant, seed) training run of the preset (a finished run is skipped, an interrupted one resumed);
3. the report over all runs (summary table and learning-curve grid).

Targets and grippers are procedural (built from their ids on demand), so there is no mesh set to build first.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path

from adaptgrasp.learning.config import VARIANTS, TrainConfig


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


PRESETS = {
    "smoke": Preset(
        variants=("latent_env", "latent", "visual", "state"), seeds=(0,),
        steps={v: 1_200 for v in VARIANTS},
        train={"n_envs": 2, "gradient_steps": 1, "learning_starts": 400, "demo_episodes": 2, "batch_size": 64, "buffer_size": 5_000,
               "eval_every": 600, "eval_episodes": 2, "checkpoint_every": 600, "net_arch": (64, 64)},
        grammar={"data": {"episodes": 40, "held_out_episodes": 12}, "target_latents": (8, 32), "target_steps": 15,
                 "gripper_steps": 10, "fusion_steps": 40, "n_train_grippers": 8, "width": 4, "checkpoint_every": 10},
        description="every stage in a few minutes, for CI and first contact (numbers mean nothing)",
    ),
    "default": Preset(
        variants=("latent_env", "latent"), seeds=(0, 1, 2),
        steps={"latent_env": 90_000, "latent": 90_000, "visual": 90_000, "state": 90_000},
        train={}, grammar=None,
        description="latent_env and latent x 3 seeds at 90k steps each (~24 min a run at ~65 steps/s, ~2.4 h, plus "
                    "~26 min for the grammar fit when it is missing: ~2.9 h here, estimated); "
                    "visual only on request (--variants visual): its CNN makes an update ~27x dearer (656 ms), "
                    "~8 h for 90k steps on this CPU (estimated)",
    ),
    "paper": Preset(
        variants=("latent_env", "latent", "visual"), seeds=(0,),
        steps={"latent_env": 10_000_000, "latent": 6_000_000, "visual": 10_000_000, "state": 10_000_000},
        train={"buffer_size": 1_000_000, "checkpoint_every": 250_000, "eval_every": 100_000}, grammar=None,
        description="the paper's budgets (Table results_summary): 10M / 6M / 10M steps, one seed each",
    ),
}


def _fit_config(overrides: dict | None):
    from adaptgrasp.grammar.dataset import DatasetConfig
    from adaptgrasp.grammar.train import FitConfig

    if overrides is None:
        return FitConfig()
    overrides = dict(overrides)
    data = DatasetConfig(**overrides.pop("data", {}))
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
                                 **p.train)
            runs.append((root / "runs" / f"{variant}_seed{seed}", config))
    return {"root": root, "grammar": grammar, "fit": _fit_config(p.grammar), "runs": runs}


def _finished(run: Path, config: TrainConfig) -> bool:
    summary = run / "summary.json"
    return summary.exists() and json.loads(summary.read_text()).get("steps", 0) >= config.total_steps


def reproduce(preset: str = "default", out=None, variants=None, seeds=None, progress: bool = True) -> dict:
    from adaptgrasp.evaluation.report import report
    from adaptgrasp.grammar.train import fit
    from adaptgrasp.learning.train import train

    work = plan(preset, out, variants, seeds)
    root: Path = work["root"]
    root.mkdir(parents=True, exist_ok=True)
    (root / "preset.json").write_text(json.dumps(
        {"preset": preset, **dataclasses.asdict(PRESETS[preset]),
         "runs": [str(r.relative_to(root)) for r, _ in work["runs"]]}, indent=1, default=list))
    if any(c.variant in ("latent", "latent_env") for _, c in work["runs"]):
        if not all((work["grammar"] / "artifacts" / v / "hash.txt").exists() for v in ("latent", "latent_env")):
            fit(work["grammar"], work["fit"], progress=progress)
    for run, config in work["runs"]:
        if _finished(run, config):
            continue
        train(run, config, resume=(run / "config.json").exists(), progress=progress)
    report_dir = root / "report"
    report([r for r, _ in work["runs"]], report_dir)
    return {"report": str(report_dir), "summary_md": (report_dir / "summary.md").read_text()}
