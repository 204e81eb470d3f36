"""Training-episode success and failure classes over step windows, per run, from its episodes.csv. JSON.

S(n) (rolling 100 episodes) at every 20k steps, then per window (FROM:TO in steps, episodes ending in (FROM, TO]):
episodes, mean per-episode success, failure counts. Default windows: 70k-100k and the last 100k (when the run
has 200k steps or more).

    python benchmarks/scripts/training_windows.py RUN_DIR... [--window 70000:100000 ...]
"""

import argparse
import collections
import csv
import json
from pathlib import Path

from adaptgrasp.metrics import rolling_success


def _window(text: str) -> tuple[int, int]:
    low, sep, high = text.partition(":")
    try:
        low, high = int(low), int(high)
    except ValueError:
        raise argparse.ArgumentTypeError(f"window {text!r}: expected FROM:TO in steps, e.g. 70000:100000") from None
    if not sep or not 0 <= low < high:
        raise argparse.ArgumentTypeError(f"window {text!r}: need 0 <= FROM < TO")
    return low, high


def summarize(run: Path, windows: list[tuple[int, int]]) -> dict:
    with open(run / "episodes.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise ValueError(f"{run}/episodes.csv has no episodes")
    steps = [int(r["step"]) for r in rows]
    success = [r["success"] in ("1", "True", "true") for r in rows]
    top = steps[-1]
    trace_steps, rates = rolling_success(steps, success, window=100)
    marks = {}
    for n in list(range(20_000, top + 1, 20_000)) + ([top] if top % 20_000 else []):
        before = [rate for s, rate in zip(trace_steps, rates) if s <= n]
        marks[f"{n // 1000}k"] = round(float(before[-1]), 3) if before else None
    out = {"steps": top, "episodes": len(rows), "rolling_success_100": marks, "windows": {}}
    if top >= 200_000:
        windows = windows + [(top - 100_000, top)]
    for low, high in windows:
        chosen = [i for i, s in enumerate(steps) if low < s <= high]
        failures = collections.Counter(rows[i]["failure"] for i in chosen if rows[i]["failure"])
        out["windows"][f"{low // 1000}k-{high // 1000}k"] = {
            "episodes": len(chosen),
            "mean_success": round(sum(success[i] for i in chosen) / len(chosen), 4) if chosen else None,
            "failures": dict(sorted(failures.items())),
        }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+")
    parser.add_argument("--window", type=_window, action="append", default=None,
                        help="FROM:TO in environment steps (repeatable; default 70000:100000)")
    args = parser.parse_args()
    for run in args.runs:
        if not (Path(run) / "episodes.csv").is_file():
            parser.error(f"{run} is not a training run folder (no episodes.csv)")
    windows = args.window or [(70_000, 100_000)]
    print(json.dumps({Path(run).name: summarize(Path(run), windows) for run in args.runs}, indent=1))


if __name__ == "__main__":
    main()
