"""A trained policy on the same in-distribution episodes (seeds 5,000,000 + i), once with its deterministic (mean)
action and once sampling, as in training: outcome counts and the gripper command while holding. Two mixed modes
apportion the gap between them: every dimension sampled but the grip at its mean ("sampled, mean grip"), and the
motion at its mean with the grip sampled ("mean motion, sampled grip"). Prints JSON.

    python benchmarks/scripts/sampled_vs_deterministic.py RUN_DIR [--episodes 300] [--step N] [--modes sampled ...]
"""

import argparse
import collections
import json

import numpy as np
import torch
from _run import load_run, mixed_action

from adaptgrasp.sim.bench import machine

# mode name -> (sample the motion dimensions, sample the grip dimension)
MODES = {"deterministic": (False, False), "sampled": (True, True),
         "sampled_mean_grip": (True, False), "mean_motion_sampled_grip": (False, True)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run")
    parser.add_argument("--episodes", type=int, default=300)
    parser.add_argument("--step", type=int, default=None, help="the policy kept at this step (default: the newest)")
    parser.add_argument("--modes", nargs="+", choices=MODES, default=list(MODES),
                        help="which modes to run, in this order whatever the order given (default: all)")
    args = parser.parse_args()
    if args.episodes < 1:
        parser.error("--episodes must be >= 1")
    torch.manual_seed(0)  # before loading, as the committed result was made: loading draws initial weights
    config, policy, env = load_run(args.run, step=args.step)
    base = env.unwrapped
    command = f"python benchmarks/scripts/sampled_vs_deterministic.py {args.run} --episodes {args.episodes}" + \
        (f" --step {args.step}" if args.step is not None else "") + \
        (f" --modes {' '.join(args.modes)}" if set(args.modes) != set(MODES) else "")
    result = {"command": command, "machine": machine(), "run_label": config.label, "episodes": args.episodes,
              "policy_step": policy.num_timesteps}
    # a mean pass draws no noise, so a mode's draws do not depend on which deterministic modes ran before it
    for name, (sample_motion, sample_grip) in MODES.items():
        if name not in args.modes:
            continue
        outcomes, grips = collections.Counter(), []
        for i in range(args.episodes):
            obs, _ = env.reset(seed=5_000_000 + i)
            done = False
            while not done:
                action = mixed_action(policy, obs, sample_motion, sample_grip)
                if base._last_state["grasped"]:
                    grips.append(float(action[-1]))
                obs, _, terminated, truncated, info = env.step(action)
                done = terminated or truncated
            outcomes[info["failure"] or "success"] += 1
        result[name] = {
            "success_rate": outcomes["success"] / args.episodes, "outcomes": dict(sorted(outcomes.items())),
            "grip_command_while_held_median": round(float(np.median(grips)), 3),
            "grip_command_while_held_p5": round(float(np.percentile(grips, 5)), 3)}
    env.close()
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
