"""A trained policy on the same in-distribution episodes (seeds 5,000,000 + i), once with its deterministic (mean)
action and once sampling, as in training: outcome counts and the gripper command while holding. Prints JSON.

    python benchmarks/scripts/sampled_vs_deterministic.py RUN_DIR [--episodes 300]
"""

import argparse
import collections
import json

import numpy as np
import torch
from _run import load_run

from adaptgrasp.sim.bench import machine


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run")
    parser.add_argument("--episodes", type=int, default=300)
    args = parser.parse_args()
    if args.episodes < 1:
        parser.error("--episodes must be >= 1")
    torch.manual_seed(0)  # before loading, as the committed result was made: loading draws initial weights
    config, policy, env = load_run(args.run)
    base = env.unwrapped
    result = {"command": f"python benchmarks/scripts/sampled_vs_deterministic.py {args.run} --episodes {args.episodes}",
              "machine": machine(), "run_label": config.label, "episodes": args.episodes}
    for deterministic in (True, False):
        outcomes, grips = collections.Counter(), []
        for i in range(args.episodes):
            obs, _ = env.reset(seed=5_000_000 + i)
            done = False
            while not done:
                action, _ = policy.predict(obs, deterministic=deterministic)
                if base._last_state["grasped"]:
                    grips.append(float(action[-1]))
                obs, _, terminated, truncated, info = env.step(action)
                done = terminated or truncated
            outcomes[info["failure"] or "success"] += 1
        result["deterministic" if deterministic else "sampled"] = {
            "success_rate": outcomes["success"] / args.episodes, "outcomes": dict(sorted(outcomes.items())),
            "grip_command_while_held_median": round(float(np.median(grips)), 3),
            "grip_command_while_held_p5": round(float(np.percentile(grips, 5)), 3)}
    env.close()
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
