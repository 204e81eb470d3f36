"""Does a trained policy slow its lift when the grip is marginal? Prints JSON.

For each in-distribution episode (seeds 5,000,000 + i, the evaluation seeds of the studies) it computes the grip
ratio R = 2 mu_pair F_grip / (m |g|) the adaptive oracle uses (`adaptgrasp.sim.scripted`; it lifts at full speed
only from R = 8), the policy's mean lift command over its first 5 held steps, and the outcome; then bins by R.

    python benchmarks/scripts/grip_ratio_lift.py RUN_DIR [--episodes 400]
"""

import argparse
import collections
import json

import numpy as np
from _run import load_run

from adaptgrasp.sim.bench import machine
from adaptgrasp.sim.scripted import grip_ratio

BINS = ((0, 3), (3, 5), (5, 8), (8, 12), (12, float("inf")))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run")
    parser.add_argument("--episodes", type=int, default=400)
    args = parser.parse_args()
    if args.episodes < 1:
        parser.error("--episodes must be >= 1")
    config, policy, env = load_run(args.run)
    base = env.unwrapped
    rows = []
    for i in range(args.episodes):
        obs, info = env.reset(seed=5_000_000 + i)
        ratio = grip_ratio(info["physics"], base.target.nominal_mass, base.gripper.grip_force)
        held, lifts, done = False, [], False
        while not done:
            action, _ = policy.predict(obs, deterministic=True)
            if held:
                lifts.append(float(action[2]))
            obs, _, terminated, truncated, step_info = env.step(action)
            done = terminated or truncated
            held |= bool(base._last_state["grasped"])
        rows.append({"R": ratio, "outcome": step_info["failure"] or "success",
                     "lift": float(np.mean(lifts[:5])) if lifts else None})
    env.close()
    bins = []
    for low, high in BINS:
        inside = [r for r in rows if low <= r["R"] < high]
        lifts = [r["lift"] for r in inside if r["lift"] is not None]
        bins.append({"R": [low, high if high != float("inf") else None], "episodes": len(inside),
                     "failure_rate": round(float(np.mean([r["outcome"] != "success" for r in inside])), 3)
                     if inside else None,
                     "median_lift_command": round(float(np.median(lifts)), 3) if lifts else None,
                     "outcomes": dict(collections.Counter(r["outcome"] for r in inside))})
    print(json.dumps({"command": f"python benchmarks/scripts/grip_ratio_lift.py {args.run} --episodes {args.episodes}",
                      "machine": machine(), "run_label": config.label, "episodes": args.episodes, "bins": bins},
                     indent=1))


if __name__ == "__main__":
    main()
