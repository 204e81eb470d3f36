"""How does a trained policy's grasp differ from the oracle's, and what do its slips have in common? Prints JSON.

Runs a run's deterministic (or, with --sampled, its sampled) policy and the scripted oracle
(`adaptgrasp.sim.scripted`: the fixed full-speed lift and the adaptive lift that reads e) on the same
in-distribution episodes (seeds 5,000,000 + i, the evaluation seeds of the studies) and records, per episode, the
outcome and the grasp as it was at the first held step and over the held steps that follow:

- `grasp_dz`: object centre minus TCP height (m) at the first held step (how deep the jaws sit on the object);
- `grasp_dxy`: horizontal distance object centre - TCP (m) at the first held step (off-centre grasps), and its
  parts `grasp_off_width` along the fingers' width (the gripper's x axis, which the jaws do not re-centre) and
  `grasp_off_closing` along the closing axis (y, which the coupled jaws centre as they close);
- `lift_cmd`: mean z command over the first 5 held steps (1: full-speed lift);
- `grip_cmd`: lowest gripper command over the held steps (1: fully closed target);
- `lateral_cmd`: mean horizontal command magnitude over the held steps (dragging the object sideways);
- `close_to_lift`: control steps from the first held step to the first step whose z command exceeds 0.3.

It then compares slips with successes (medians), gives the policy's slip rate per tercile of each feature, and counts,
episode by episode, the policy's failures that each oracle lifts and the oracles' failures that the policy lifts.
`--aim-offsets` adds the fixed oracle aiming off centre by each distance, on the same episodes: what an imprecise
grasp costs a controller that otherwise acts as the oracle does. `--sampled --mean-grip` samples every action
dimension but the gripper's, which takes the policy's mean: what the exploration noise on the grip costs.

    python benchmarks/scripts/grasp_features.py RUN_DIR [--episodes 400] [--step N] [--sampled [--mean-grip]]
        [--aim-offsets M ...]
"""

import argparse
import collections
import json
import math

import numpy as np
from _run import load_run
from tqdm import tqdm

from adaptgrasp.sim.bench import machine
from adaptgrasp.sim.scripted import ScriptedController, ScriptedSettings, grip_ratio

FEATURES = ("grasp_dz", "grasp_dxy", "grasp_off_width", "grasp_off_closing", "lift_cmd", "grip_cmd", "lateral_cmd",
            "close_to_lift")


def rollout(env, seed: int, act, on_reset=None) -> dict:
    """One episode with `act(obs)`; the grasp features of the module docstring and the outcome. `on_reset(base)`
    runs after the reset (the scripted controller reads the new episode's state)."""
    base = env.unwrapped
    obs, info = env.reset(seed=seed)
    if on_reset is not None:
        on_reset(base)
    ratio = grip_ratio(info["physics"], base.target.nominal_mass, base.gripper.grip_force)
    held_actions, first_p, done = [], None, False
    while not done:
        action = np.asarray(act(obs), dtype=np.float64)
        if first_p is not None:
            held_actions.append(action)
        obs, _, terminated, truncated, step_info = env.step(action)
        done = terminated or truncated
        if first_p is None and base._last_state["grasped"]:
            first_p = base._last_state["p"].astype(np.float64)
            yaw = float(base.data.qpos[base._arm_slice][3])
    row = {"seed": seed, "R": float(ratio), "outcome": step_info["failure"] or "success",
           "object_family": step_info["object_id"].split("/")[0]}
    if first_p is None:
        return row
    row["grasp_dz"] = float(first_p[2])
    row["grasp_dxy"] = float(np.hypot(first_p[0], first_p[1]))
    # p in the gripper's frame: the fingers close along its y axis
    row["grasp_off_width"] = abs(math.cos(yaw) * first_p[0] + math.sin(yaw) * first_p[1])
    row["grasp_off_closing"] = abs(-math.sin(yaw) * first_p[0] + math.cos(yaw) * first_p[1])
    if held_actions:
        acts = np.array(held_actions)
        row["lift_cmd"] = float(acts[:5, 2].mean())
        row["grip_cmd"] = float(acts[:, -1].min())
        row["lateral_cmd"] = float(np.hypot(acts[:, 0], acts[:, 1]).mean())
        lifting = np.flatnonzero(acts[:, 2] > 0.3)
        row["close_to_lift"] = int(lifting[0]) if lifting.size else None
    return row


def policy_actor(policy, sampled: bool, mean_grip: bool = False):
    """obs -> action: the policy's mean, its sample, or (mean_grip) its sample with the gripper dimension (the last)
    replaced by the mean."""
    if not sampled:
        return lambda obs: policy.predict(obs, deterministic=True)[0]
    if not mean_grip:
        return lambda obs: policy.predict(obs, deterministic=False)[0]

    def act(obs):
        action = np.array(policy.predict(obs, deterministic=False)[0], dtype=np.float64)
        action[-1] = policy.predict(obs, deterministic=True)[0][-1]
        return action

    return act


def medians(rows: list[dict]) -> dict:
    out = {"episodes": len(rows)}
    for name in FEATURES:
        values = [r[name] for r in rows if r.get(name) is not None]
        out[name] = round(float(np.median(values)), 4) if values else None
    return out


def summary(rows: list[dict]) -> dict:
    by_outcome = collections.defaultdict(list)
    for r in rows:
        by_outcome[r["outcome"]].append(r)
    return {
        "success_rate": round(float(np.mean([r["outcome"] == "success" for r in rows])), 4),
        "outcomes": dict(collections.Counter(r["outcome"] for r in rows)),
        "medians_by_outcome": {k: medians(v) for k, v in sorted(by_outcome.items())},
        "slips_by_family": dict(collections.Counter(r["object_family"] for r in by_outcome["slip"])),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run")
    parser.add_argument("--episodes", type=int, default=400)
    parser.add_argument("--step", type=int, default=None, help="evaluate the run's policy kept at this step")
    parser.add_argument("--aim-offsets", type=float, nargs="*", default=[],
                        help="also run the fixed oracle aiming this far (m) off centre along the fingers' width")
    parser.add_argument("--sampled", action="store_true",
                        help="sample the policy's actions as training does, instead of its deterministic mean")
    parser.add_argument("--mean-grip", action="store_true",
                        help="with --sampled: the gripper dimension takes the policy's mean (no exploration noise)")
    args = parser.parse_args()
    if args.episodes < 1:
        parser.error("--episodes must be >= 1")
    if args.mean_grip and not args.sampled:
        parser.error("--mean-grip needs --sampled (the deterministic policy's grip is its mean already)")
    if any(not abs(d) <= 0.05 for d in args.aim_offsets):
        parser.error("--aim-offsets must lie in [-0.05, 0.05] m")
    config, policy, env = load_run(args.run, step=args.step)
    oracles = {mode: ScriptedController(mode) for mode in ("fixed", "adaptive")}
    oracles |= {f"fixed, aim {1000 * d:g} mm off": ScriptedController("fixed", ScriptedSettings(aim_offset=d))
                for d in args.aim_offsets}
    act = policy_actor(policy, args.sampled, args.mean_grip)
    policy_rows, oracle_rows = [], {mode: [] for mode in oracles}
    for i in tqdm(range(args.episodes), desc="episodes", unit="ep"):
        seed = 5_000_000 + i
        policy_rows.append(rollout(env, seed, act))
        for mode, oracle in oracles.items():
            oracle_rows[mode].append(rollout(env, seed, lambda _obs, o=oracle: o.act(env.unwrapped), oracle.reset))
    env.close()
    paired = {mode: collections.Counter(f"policy {p['outcome']} / oracle {o['outcome']}"
                                        for p, o in zip(policy_rows, rows))
              for mode, rows in oracle_rows.items()}
    step = (f" --step {args.step}" if args.step is not None else "") + (" --sampled" if args.sampled else "")
    step += " --mean-grip" if args.mean_grip else ""
    if args.aim_offsets:
        step += " --aim-offsets " + " ".join(f"{d:g}" for d in args.aim_offsets)
    print(json.dumps({
        "command": f"python benchmarks/scripts/grasp_features.py {args.run} --episodes {args.episodes}{step}",
        "machine": machine(), "run_label": config.label, "episodes": args.episodes,
        "policy_actions": ("sampled, mean grip" if args.mean_grip else "sampled") if args.sampled else "deterministic",
        "policy": summary(policy_rows) | {"slip_rate_by_feature_tercile": slip_by_tercile(policy_rows)},
        "oracles": {mode: summary(rows) for mode, rows in oracle_rows.items()},
        "paired_outcomes": {mode: dict(sorted(c.items())) for mode, c in paired.items()},
    }, indent=1))


def slip_by_tercile(rows: list[dict]) -> dict:
    """Slip rate of the held episodes in each tercile of each feature (low, middle, high), with the tercile edges."""
    out = {}
    for name in FEATURES:
        held = [r for r in rows if r.get(name) is not None]
        if len(held) < 3:
            continue
        values = np.array([r[name] for r in held], dtype=np.float64)
        edges = np.quantile(values, [1 / 3, 2 / 3])
        bins = np.digitize(values, edges)
        slips = np.array([r["outcome"] == "slip" for r in held])
        out[name] = {"edges": [round(float(e), 4) for e in edges],
                     "slip_rate": [round(float(slips[bins == b].mean()), 4) if (bins == b).any() else None
                                   for b in range(3)]}
    return out

if __name__ == "__main__":
    main()
