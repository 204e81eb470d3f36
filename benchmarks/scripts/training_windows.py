"""Training-episode success and failure classes over step windows, per run, from its episodes.csv. JSON.

S(n) (rolling 100 episodes) at every 20k steps, then per window (FROM:TO in steps, episodes ending in (FROM, TO]):
episodes, mean per-episode success, failure counts, `failures_at_horizon` (the failed episodes that ran to the
task's horizon, from the run's config.json, else the default: stuck rather than dropped, as no grasp or too little
lift) and the share of S(n), read every 1,000 steps as the report logs it, that is at or above tau. Also the longest
stretch of S(n) >= tau (logged points x 1,000 steps): how close a run came to the sustained threshold N_tau. Default
windows: 70k-100k, plus the last 100k when the run has 200k steps or more and no given window reaches its end.

    python benchmarks/scripts/training_windows.py RUN_DIR... [--window 70000:100000 ...] [--tau 0.95]
"""

import argparse
import collections
import csv
import json
from pathlib import Path

from adaptgrasp.metrics import rolling_success
from adaptgrasp.sim.task import TaskConfig


def _window(text: str) -> tuple[int, int]:
    low, sep, high = text.partition(":")
    try:
        low, high = int(low), int(high)
    except ValueError:
        raise argparse.ArgumentTypeError(f"window {text!r}: expected FROM:TO in steps, e.g. 70000:100000") from None
    if not sep or not 0 <= low < high:
        raise argparse.ArgumentTypeError(f"window {text!r}: need 0 <= FROM < TO")
    return low, high


LOG_EVERY = 1_000  # steps between the S(n) points the report reads


def summarize(run: Path, windows: list[tuple[int, int]], tau: float = 0.95) -> dict:
    with open(run / "episodes.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise ValueError(f"{run}/episodes.csv has no episodes")
    steps = [int(r["step"]) for r in rows]
    config = run / "config.json"
    horizon = json.loads(config.read_text())["task"]["horizon"] if config.is_file() else TaskConfig().horizon
    success = [r["success"] in ("1", "True", "true") for r in rows]
    top = steps[-1]
    trace_steps, rates = rolling_success(steps, success, window=100)
    marks = {}
    for n in list(range(20_000, top + 1, 20_000)) + ([top] if top % 20_000 else []):
        before = [rate for s, rate in zip(trace_steps, rates) if s <= n]
        marks[f"{n // 1000}k"] = round(float(before[-1]), 3) if before else None
    points, last = [], -1  # (n, S(n)) every LOG_EVERY steps, from the first episode on
    for n in range(LOG_EVERY, top + 1, LOG_EVERY):
        while last + 1 < len(trace_steps) and trace_steps[last + 1] <= n:
            last += 1
        if last >= 0:
            points.append((n, float(rates[last])))
    longest = run_length = 0
    for _, rate in points:
        run_length = run_length + 1 if rate >= tau else 0
        longest = max(longest, run_length)
    out = {"steps": top, "episodes": len(rows), "rolling_success_100": marks, "tau": tau,
           "longest_stretch_at_or_above_tau_steps": longest * LOG_EVERY, "windows": {}}
    if top >= 200_000 and not any(high >= top for _, high in windows):
        windows = windows + [(top - 100_000, top)]
    for low, high in windows:
        chosen = [i for i, s in enumerate(steps) if low < s <= high]
        failures = collections.Counter(rows[i]["failure"] for i in chosen if rows[i]["failure"])
        inside = [(n, r) for n, r in points if low < n <= high]
        out["windows"][f"{low // 1000}k-{high // 1000}k"] = {
            "episodes": len(chosen),
            "mean_success": round(sum(success[i] for i in chosen) / len(chosen), 4) if chosen else None,
            "failures": dict(sorted(failures.items())),
            "failures_at_horizon": sum(bool(rows[i]["failure"]) and int(rows[i]["length"]) >= horizon for i in chosen),
            "share_of_S_at_or_above_tau": round(sum(r >= tau for _, r in inside) / len(inside), 3) if inside else None,
        }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+")
    parser.add_argument("--window", type=_window, action="append", default=None,
                        help="FROM:TO in environment steps (repeatable; default 70000:100000)")
    parser.add_argument("--tau", type=float, default=0.95, help="success threshold in (0, 1] (default 0.95)")
    args = parser.parse_args()
    if not 0 < args.tau <= 1:
        parser.error(f"--tau must lie in (0, 1], got {args.tau}")
    for run in args.runs:
        if not (Path(run) / "episodes.csv").is_file():
            parser.error(f"{run} is not a training run folder (no episodes.csv)")
    windows = args.window or [(70_000, 100_000)]
    print(json.dumps({Path(run).name: summarize(Path(run), windows, args.tau) for run in args.runs}, indent=1))


if __name__ == "__main__":
    main()
