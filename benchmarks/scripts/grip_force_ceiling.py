"""What a stronger grip would do to the task's ceiling, and whether e would still matter. Prints JSON.

The scripted oracles (`adaptgrasp.sim.scripted`: fixed lift at full and at 0.3 speed, and the adaptive one that reads
the grip ratio from e) run on the same seeded episodes with the grippers' force limits scaled by each factor. The
range (2.5, 5.0) N is scaled at both ends, so every gripper id keeps its other parameters and its draw within the
range: a paired comparison. Two regimes: randomized physics (training objects and grippers, as in training) and the
demo's hard corner (slippery, heavy, high gravity), where the SPEC asks that a fixed setting fail and the adaptive one
succeed. Scale 1 is the benchmark as it stands; the others are what-ifs, not the task.

    python benchmarks/scripts/grip_force_ceiling.py [--scales 1 1.25 1.5 2] [--episodes 1000] [--hard-episodes 300]
"""

import argparse
import json
import math
import multiprocessing as mp
import sys
import time

from adaptgrasp.sim.bench import machine
from adaptgrasp.sim.demo import CONTROLLERS, HARD_CORNER
from adaptgrasp.sim.grippers import GripperRanges
from adaptgrasp.sim.episodes import summarize
from adaptgrasp.sim.scripted import ScriptedController, run_episodes
from adaptgrasp.sim.task import GraspLiftEnv

SEED = 5_000_000
"""The evaluation seeds of `adaptgrasp eval`."""


def cells(job: tuple[float, int, int]) -> dict:
    scale, episodes, hard_episodes = job
    ranges = GripperRanges().with_grip_force_scaled(scale)
    env = GraspLiftEnv(snapshot=False, gripper_ranges=ranges)
    out = {"scale": scale, "grip_force_range_n": list(ranges.grip_force)}
    regimes = (("randomized", episodes, None), ("hard_corner", hard_episodes, {"physics": HARD_CORNER}))
    for regime, n, options in regimes:
        out[regime] = {}
        for name, (mode, settings) in CONTROLLERS.items():
            summary = summarize(run_episodes(env, ScriptedController(mode, settings), n, SEED, options))
            out[regime][name] = {"success_rate": summary["success_rate"], "failures": summary["failures"]}
    env.close()
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scales", type=float, nargs="+", default=[1.0, 1.25, 1.5, 2.0])
    parser.add_argument("--episodes", type=int, default=1000, help="randomized-physics episodes per cell")
    parser.add_argument("--hard-episodes", type=int, default=300, help="hard-corner episodes per cell")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    bad = [s for s in args.scales if not (math.isfinite(s) and 0.25 <= s <= 10.0)]
    if bad:
        sys.exit(f"--scales must lie in [0.25, 10], got {bad}")
    for name in ("episodes", "hard_episodes", "workers"):
        if getattr(args, name) < 1:
            sys.exit(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    jobs = [(s, args.episodes, args.hard_episodes) for s in args.scales]
    started = time.perf_counter()
    with mp.get_context("spawn").Pool(min(args.workers, len(jobs))) as pool:
        rows = pool.map(cells, jobs)
    print(json.dumps({"command": " ".join(["python benchmarks/scripts/grip_force_ceiling.py", *sys.argv[1:]]),
                      "machine": machine(), "seed": SEED, "controllers": list(CONTROLLERS), "rows": rows,
                      "wall_s": round(time.perf_counter() - started, 1)}, indent=1))


if __name__ == "__main__":
    main()
