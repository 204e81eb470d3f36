"""Failure rates of `adaptgrasp eval` records by object family and by quartiles of each physics parameter. JSON.

    python benchmarks/scripts/failure_breakdown.py EVAL_DIR... [--outcome slip]
"""

import argparse
import collections
import json
from pathlib import Path

import numpy as np

from adaptgrasp.evaluation.evaluate import read_records
from adaptgrasp.sim.physics import PARAM_NAMES


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("evals", nargs="+")
    parser.add_argument("--outcome", default="slip", help="failure class to break down (default slip)")
    args = parser.parse_args()
    records = []
    for folder in args.evals:
        path = Path(folder) / "episodes.jsonl"
        if not path.is_file():
            parser.error(f"{folder} is not an `adaptgrasp eval` folder (no episodes.jsonl)")
        records += read_records(path)
    hit = np.array([r["failure"] == args.outcome for r in records])
    families = collections.defaultdict(list)
    for r, h in zip(records, hit):
        families[r["object_id"].split("/")[0]].append(h)
    quartiles = {}
    for name in PARAM_NAMES:
        values = np.array([r["physics"][name] for r in records])
        edges = np.quantile(values, [0, 0.25, 0.5, 0.75, 1])
        index = np.clip(np.searchsorted(edges[1:-1], values, side="right"), 0, 3)
        quartiles[name] = {"edges": [round(float(e), 3) for e in edges],
                           "rate": [round(float(hit[index == q].mean()), 3) for q in range(4)]}
    print(json.dumps({
        "command": "python benchmarks/scripts/failure_breakdown.py " + " ".join(args.evals)
                   + f" --outcome {args.outcome}",
        "episodes": len(records), "outcome": args.outcome, "rate": round(float(hit.mean()), 4),
        "by_family": {k: {"episodes": len(v), "rate": round(float(np.mean(v)), 3)}
                      for k, v in sorted(families.items())},
        "by_physics_quartile": quartiles}, indent=1))


if __name__ == "__main__":
    main()
