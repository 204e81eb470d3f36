"""The flattest target the gripper pinches from the table: the e-aware scripted oracle on discs and slabs drawn at
one height each (FAMILY_LIMITS narrowed to [h, 1.1 h]), randomized physics and grippers, the same episode seeds at
every height. JSON: success and failures per family and height.

    python benchmarks/scripts/pinch_height.py [--heights 0.002 0.003 ...] [--episodes 60]
"""

import argparse
import collections
import dataclasses
import json

import numpy as np

import adaptgrasp  # noqa: F401  (selects the offscreen backend before mujoco loads)
from adaptgrasp.metrics import bootstrap_ci
from adaptgrasp.sim.bench import machine
from adaptgrasp.sim.objects import families
from adaptgrasp.sim.scripted import ScriptedController, run_episodes
from adaptgrasp.sim.task import GraspLiftEnv


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--heights", nargs="+", type=float, default=[0.002, 0.003, 0.004, 0.005, 0.006, 0.008])
    parser.add_argument("--families", nargs="+", default=["disc", "slab"])
    parser.add_argument("--episodes", type=int, default=60)
    args = parser.parse_args()
    if any(not 0.001 <= h <= 0.02 for h in args.heights):
        parser.error(f"--heights must lie in [0.001, 0.02] m, got {args.heights}")
    if args.episodes < 1:
        parser.error(f"--episodes must be >= 1, got {args.episodes}")
    rows = []
    for height in args.heights:
        for family in args.families:
            base = families.FAMILY_LIMITS[family]
            families.FAMILY_LIMITS[family] = dataclasses.replace(base, min_height=height, max_height=1.1 * height)
            try:
                env = GraspLiftEnv(snapshot=False, object_families=(family,))
                records = run_episodes(env, ScriptedController("adaptive"), args.episodes, 0)
                env.close()
            finally:
                families.FAMILY_LIMITS[family] = base
            success = [float(r["success"]) for r in records]
            rows.append({"family": family, "height": height, "success": round(float(np.mean(success)), 4),
                         "ci95": [round(v, 4) for v in bootstrap_ci(success)],
                         "failures": dict(collections.Counter(r["failure"] for r in records if not r["success"]))})
    print(json.dumps({"episodes": args.episodes, "rows": rows, "machine": machine()}, indent=1))


if __name__ == "__main__":
    main()
