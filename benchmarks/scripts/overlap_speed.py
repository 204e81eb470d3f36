"""Environment steps per second of a training run resumed alone from its checkpoint: SB3's order (step the
environments, then update) against overlapped updates (`TrainConfig.overlap_updates`: the updates run while the
worker process steps), on the torch threads given. Prints JSON.

For each round, thread count and arm, RUN's config.json (with overlap_updates set or not and total_steps = the
checkpoint's step + --steps) and its latest checkpoint are copied into a scratch folder and resumed there through
`learning.train.train` for --steps environment steps; the arms alternate, so the host's drift hits both. Steps per
second are --steps / the run's `wall_s_this_run` (the learn loop with its final checkpoint, the same for both arms).
Nothing in RUN is written. Run it on an otherwise idle machine.

    python benchmarks/scripts/overlap_speed.py RUN [--steps 4000] [--rounds 2] [--threads 1 2]
"""

import argparse
import dataclasses
import json
import shutil
import tempfile
from pathlib import Path

import numpy as np

from adaptgrasp.learning.config import TrainConfig
from adaptgrasp.learning.train import latest_checkpoint, train
from adaptgrasp.sim.bench import machine


def _resumed_copy(run: Path, scratch: Path, config: TrainConfig) -> None:
    checkpoint = latest_checkpoint(run)
    (scratch / "checkpoints").mkdir(parents=True)
    shutil.copytree(checkpoint, scratch / "checkpoints" / checkpoint.name)
    (scratch / "checkpoints" / "latest").write_text(checkpoint.name)
    for name in ("episodes.csv", "eval.csv"):
        if (run / name).is_file():
            shutil.copy2(run / name, scratch / name)
    (scratch / "config.json").write_text(json.dumps(config.to_dict(), indent=1))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--steps", type=int, default=4000)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    args = parser.parse_args()
    for field in ("steps", "rounds"):
        if getattr(args, field) < 1:
            parser.error(f"--{field} must be >= 1, got {getattr(args, field)}")
    if any(not 1 <= t <= 64 for t in args.threads):
        parser.error(f"--threads must lie in [1, 64], got {args.threads}")
    checkpoint = latest_checkpoint(args.run)
    if checkpoint is None or not (args.run / "config.json").is_file():
        parser.error(f"{args.run} holds no training run with a checkpoint")
    step = json.loads((checkpoint / "state.json").read_text())["step"]
    saved = TrainConfig.from_dict(json.loads((args.run / "config.json").read_text()))
    arms = {"sb3_order": False, "overlapped_updates": True}
    rates = {(t, arm): [] for t in args.threads for arm in arms}
    with tempfile.TemporaryDirectory(prefix="overlap_speed_") as root:
        for round_ in range(args.rounds):
            for threads in args.threads:
                for arm, overlap in arms.items():
                    config = dataclasses.replace(saved, total_steps=step + args.steps, overlap_updates=overlap)
                    scratch = Path(root) / f"{arm}_threads{threads}_round{round_}"
                    _resumed_copy(args.run, scratch, config)
                    summary = train(scratch, config, resume=True, progress=False, threads=threads)
                    rates[threads, arm].append(args.steps / summary["wall_s_this_run"])
                    shutil.rmtree(scratch)
    rows = []
    for threads in args.threads:
        sb3, overlapped = (np.array(rates[threads, arm]) for arm in arms)
        rows.append({"torch_threads": threads,
                     "steps_per_s": {arm: [round(float(r), 1) for r in rates[threads, arm]] for arm in arms},
                     "median_steps_per_s": {arm: round(float(np.median(rates[threads, arm])), 1) for arm in arms},
                     "median_ratio_overlapped_over_sb3_order": round(float(np.median(overlapped / sb3)), 3)})
    print(json.dumps({"machine": machine(), "run_label": saved.label, "resumed_from_step": step,
                      "steps": args.steps, "rounds": args.rounds, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
