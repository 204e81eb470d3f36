"""The figures a learning result reports, per arm and seed, from run folders and their held-out evaluations. JSON.

Per run: N_first,0.95 and N_0.95 with W = 50k and 200k (the report's, `adaptgrasp report`), the mean training
success over a step window (default the last 100k of the run), and, for each `adaptgrasp eval` folder of that run,
its held-out success. Per arm (TrainConfig.label): the mean over seeds with a bootstrap 95 % interval, how many seeds
meet W 50k and the median N (a seed that never does counting as later than any that does), and, for two arms
evaluated on the same episodes, the paired difference of held-out success with its interval (`adaptgrasp compare`).

    python benchmarks/scripts/seed_summary.py RUN... [--evals EVAL...] [--window 200000:300000]
"""

import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

from adaptgrasp.evaluation.report import _median_counting_unreached, run_summary
from adaptgrasp.evaluation.robustness import compare
from adaptgrasp.learning.runs import read_config
from adaptgrasp.metrics import bootstrap_ci
from adaptgrasp.sim.bench import machine


def _window(text: str) -> tuple[int, int]:
    low, sep, high = text.partition(":")
    if not sep or not low.isdigit() or not high.isdigit() or int(low) >= int(high):
        raise argparse.ArgumentTypeError(f"window {text!r}: expected FROM:TO in steps with FROM < TO")
    return int(low), int(high)


def window_success(run: Path, window: tuple[int, int]) -> dict:
    """Mean success of the training episodes ending in (FROM, TO], and their count."""
    data = np.genfromtxt(run / "episodes.csv", delimiter=",", names=True, dtype=None, encoding=None)
    steps, success = np.atleast_1d(data["step"]), np.atleast_1d(data["success"]).astype(float)
    inside = (steps > window[0]) & (steps <= window[1])
    return {"episodes": int(inside.sum()), "success": round(float(success[inside].mean()), 4) if inside.any()
            else None}


def _mean(values: list) -> dict:
    kept = [v for v in values if v is not None]
    low, high = bootstrap_ci(kept)
    return {"mean": round(float(np.mean(kept)), 4) if kept else None, "ci95": [round(low, 4), round(high, 4)],
            "values": values}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--evals", nargs="*", type=Path, default=[])
    parser.add_argument("--window", type=_window, default=None, help="FROM:TO steps (default: the last 100k)")
    args = parser.parse_args()
    evals_of = defaultdict(list)
    for folder in args.evals:
        summary_path = folder / "summary.json"
        if not summary_path.exists():
            parser.error(f"{folder} is not an `adaptgrasp eval` folder (no summary.json)")
        summary = json.loads(summary_path.read_text())
        evals_of[Path(summary["run"]).resolve()].append((folder, summary))
    arms = defaultdict(list)
    for run in args.runs:
        config = read_config(run)
        window = args.window or (max(0, config.total_steps - 100_000), config.total_steps)
        row = run_summary(run)["row"]
        seed = {"run": str(run), "seed": config.seed, "steps": row["steps"], "N_first_0.95": row["N_first_0.95"],
                "N_0.95_W50k": row["N_0.95_W50k"], "N_0.95_W200k": row["N_0.95_W200k"],
                "window": list(window), "window_training_success": window_success(run, window)["success"],
                "held_out": {str(folder): {"success": s["success_rate"], "ci95": s["success_ci95"],
                                           "episodes": s["episodes"], "policy_step": s["policy_step"],
                                           "outcome_rates": s["cells"][0]["outcome_rates"]}
                             for folder, s in evals_of[run.resolve()]}}
        arms[config.label].append(seed)
    result = {"machine": machine(), "command": " ".join(["python", *sys.argv]), "arms": {}}
    for label, seeds in arms.items():
        held = [next(iter(s["held_out"].values()))["success"] if s["held_out"] else None for s in seeds]
        w50 = [s["N_0.95_W50k"] for s in seeds]
        result["arms"][label] = {
            "seeds": seeds,
            "window_training_success": _mean([s["window_training_success"] for s in seeds]),
            "W50k_met": f"{sum(n is not None for n in w50)}/{len(seeds)}",
            "N_0.95_W50k_median": _median_counting_unreached(w50),
            "W200k_met": f"{sum(s['N_0.95_W200k'] is not None for s in seeds)}/{len(seeds)}",
            "N_first_0.95_median": _median_counting_unreached([s["N_first_0.95"] for s in seeds]),
            "held_out_success": _mean(held),
        }
    labels = list(arms)
    if len(labels) == 2 and all(all(s["held_out"] for s in arms[label]) for label in labels):
        a, b = ([Path(next(iter(s["held_out"]))) for s in arms[label]] for label in labels)
        result["paired_held_out"] = {"a_arm": labels[0], "b_arm": labels[1],
                                     **compare([str(p) for p in a], [str(p) for p in b])}
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
