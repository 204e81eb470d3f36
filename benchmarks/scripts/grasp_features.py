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
- `close_to_lift`: control steps from the first held step to the first step whose z command exceeds 0.3;
- `one_pad_steps`: steps before the first hold on which one pad already touched the object (bumping it);
- `regrasps`: holds started in the episode (1: one clean grasp);
- `tip_before_hold`: lowest object height relative to its resting height up to the first hold (m), and `tipped`
  (1 if below -3 mm: the object tipped over before it was held);
- `z_cmd_at_close`, `xy_cmd_at_close`: mean vertical command and horizontal command magnitude over the 4 steps up to
  the first hold (closing while still descending, or sideways).

It then compares slips with successes (medians), gives the policy's slip rate per tercile of each feature (per value
of the counted ones), and counts,
episode by episode, the policy's failures that each oracle lifts and the oracles' failures that the policy lifts.
`--aim-offsets` adds the fixed oracle aiming off centre by each distance, on the same episodes: what an imprecise
grasp costs a controller that otherwise acts as the oracle does. `--sampled --mean-grip` samples every action
dimension but the gripper's, which takes the policy's mean: what the exploration noise on the grip costs.
`--still-when-held` zeroes the policy's horizontal commands from its first hold on: what dragging a held object costs.
`--lift-cap C` caps the policy's z command at C from its first hold on: what its full-speed lift costs (the scripted
oracle lifting at a fixed 0.3 of full speed slips less than at full speed).
`--grasp-raises` adds the adaptive oracle closing that much above its usual grasp height (a shallow grasp).
`action_noise` gives the policy's sampling noise (the pre-tanh standard deviation of each action dimension, median
over the steps of its first 30 deterministic episodes) far from the object, within 3 cm of it, and while holding it.

    python benchmarks/scripts/grasp_features.py RUN_DIR [--episodes 400] [--step N] [--sampled [--mean-grip]]
        [--aim-offsets M ...] [--grasp-raises M ...] [--still-when-held] [--lift-cap C]
"""

import argparse
import collections
import json
import math

import numpy as np
from _run import load_run, mixed_action
from tqdm import tqdm

from adaptgrasp.sim.bench import machine
from adaptgrasp.sim.scripted import ScriptedController, ScriptedSettings, grip_ratio

FEATURES = ("grasp_dz", "grasp_dxy", "grasp_off_width", "grasp_off_closing", "lift_cmd", "grip_cmd", "lateral_cmd",
            "close_to_lift", "one_pad_steps", "regrasps", "tip_before_hold", "tipped", "z_cmd_at_close",
            "xy_cmd_at_close")
COUNTED = ("one_pad_steps", "regrasps", "tipped")
"""Discrete features, whose slip rate is given per value (0, 1, 2, 3 or more) rather than per tercile."""
TIPPED = -0.003
"""`tip_before_hold` below this (m): the object tipped over before it was held (`tipped` = 1)."""
NEAR_OBJECT = 0.03
"""Distance (m) within which `action_noise` counts a step as near the object."""


def rollout(env, seed: int, act, on_reset=None) -> dict:
    """One episode with `act(obs)`; the grasp features of the module docstring and the outcome. `on_reset(base)`
    runs after the reset (the scripted controller reads the new episode's state)."""
    base = env.unwrapped
    obs, info = env.reset(seed=seed)
    if on_reset is not None:
        on_reset(base)
    ratio = grip_ratio(info["physics"], base.target.nominal_mass, base.gripper.grip_force)
    held_actions, approach_actions, first_p, done = [], [], None, False
    one_pad_steps, regrasps, was_held, lowest = 0, 0, False, 0.0
    while not done:
        action = np.asarray(act(obs), dtype=np.float64)
        (held_actions if first_p is not None else approach_actions).append(action)
        obs, _, terminated, truncated, step_info = env.step(action)
        done = terminated or truncated
        state = base._last_state
        regrasps += state["grasped"] and not was_held
        was_held = state["grasped"]
        if first_p is None:
            lowest = min(lowest, float(state["lift"]))
            if state["grasped"]:
                first_p = state["p"].astype(np.float64)
                yaw = float(base.data.qpos[base._arm_slice][3])
            elif any(state["pads"]):
                one_pad_steps += 1
    row = {"seed": seed, "R": float(ratio), "outcome": step_info["failure"] or "success",
           "object_family": step_info["object_id"].split("/")[0]}
    if first_p is None:
        return row
    row["grasp_dz"] = float(first_p[2])
    row["grasp_dxy"] = float(np.hypot(first_p[0], first_p[1]))
    # p in the gripper's frame: the fingers close along its y axis
    row["grasp_off_width"] = abs(math.cos(yaw) * first_p[0] + math.sin(yaw) * first_p[1])
    row["grasp_off_closing"] = abs(-math.sin(yaw) * first_p[0] + math.cos(yaw) * first_p[1])
    row["one_pad_steps"], row["regrasps"], row["tip_before_hold"] = one_pad_steps, int(regrasps), lowest
    row["tipped"] = int(lowest < TIPPED)
    closing = np.array(approach_actions[-4:])
    row["z_cmd_at_close"] = float(closing[:, 2].mean())
    row["xy_cmd_at_close"] = float(np.hypot(closing[:, 0], closing[:, 1]).mean())
    if held_actions:
        acts = np.array(held_actions)
        row["lift_cmd"] = float(acts[:5, 2].mean())
        row["grip_cmd"] = float(acts[:, -1].min())
        row["lateral_cmd"] = float(np.hypot(acts[:, 0], acts[:, 1]).mean())
        lifting = np.flatnonzero(acts[:, 2] > 0.3)
        row["close_to_lift"] = int(lifting[0]) if lifting.size else None
    return row


def policy_actor(policy, sampled: bool, mean_grip: bool = False, still_when=None, lift_cap=None, held=None):
    """obs -> action: the policy's mean, its sample, or (mean_grip) its sample with the gripper dimension (the last)
    replaced by the mean; with `still_when()` true, the horizontal commands (the first two) are zeroed; with
    `lift_cap` and `held()` true, the z command (the third) is capped at lift_cap."""
    def act(obs):
        action = mixed_action(policy, obs, sample_motion=sampled, sample_grip=sampled and not mean_grip)
        if still_when is not None and still_when():
            action[:2] = 0.0
        if lift_cap is not None and held():
            action[2] = min(action[2], lift_cap)
        return action

    return act


def action_noise(policy, env, episodes: int = 30) -> dict:
    """Median pre-tanh std of each action dimension of the policy's Gaussian, far from the object, within NEAR_OBJECT
    of it and while holding it, over the steps of `episodes` deterministic episodes."""
    import torch

    base, by_phase = env.unwrapped, {"far": [], "near": [], "held": []}
    for i in range(episodes):
        obs, _ = env.reset(seed=5_000_000 + i)
        done = False
        while not done:
            tensor, _ = policy.policy.obs_to_tensor(obs)
            with torch.no_grad():
                _, log_std, _ = policy.actor.get_action_dist_params(tensor)
            phase = "held" if base._ever_grasped else \
                "near" if float(np.linalg.norm(base._last_state["p"])) < NEAR_OBJECT else "far"
            by_phase[phase].append(log_std.exp().numpy()[0])
            obs, _, terminated, truncated, _ = env.step(policy.predict(obs, deterministic=True)[0])
            done = terminated or truncated
    return {phase: {"steps": len(v), "pre_tanh_std": [round(float(x), 3) for x in np.median(v, axis=0)]} if v else
            {"steps": 0} for phase, v in by_phase.items()}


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
    parser.add_argument("--still-when-held", action="store_true",
                        help="zero the policy's horizontal commands from its first hold on")
    parser.add_argument("--lift-cap", type=float, default=None,
                        help="cap the policy's z command at this value in (0, 1] from its first hold on")
    parser.add_argument("--grasp-raises", type=float, nargs="*", default=[],
                        help="also run the adaptive oracle closing this far (m) above its usual grasp height")
    args = parser.parse_args()
    if args.episodes < 1:
        parser.error("--episodes must be >= 1")
    if args.mean_grip and not args.sampled:
        parser.error("--mean-grip needs --sampled (the deterministic policy's grip is its mean already)")
    if any(not abs(d) <= 0.05 for d in args.aim_offsets):
        parser.error("--aim-offsets must lie in [-0.05, 0.05] m")
    if any(not 0 <= d <= 0.05 for d in args.grasp_raises):
        parser.error("--grasp-raises must lie in [0, 0.05] m")
    if args.lift_cap is not None and not 0 < args.lift_cap <= 1:
        parser.error(f"--lift-cap must lie in (0, 1], got {args.lift_cap}")
    config, policy, env = load_run(args.run, step=args.step)
    oracles = {mode: ScriptedController(mode) for mode in ("fixed", "adaptive")}
    oracles |= {f"fixed, aim {1000 * d:g} mm off": ScriptedController("fixed", ScriptedSettings(aim_offset=d))
                for d in args.aim_offsets}
    oracles |= {f"adaptive, grasp {1000 * d:g} mm higher":
                ScriptedController("adaptive", ScriptedSettings(grasp_raise=d)) for d in args.grasp_raises}
    ever_grasped = lambda: env.unwrapped._ever_grasped  # noqa: E731
    act = policy_actor(policy, args.sampled, args.mean_grip,
                       still_when=ever_grasped if args.still_when_held else None,
                       lift_cap=args.lift_cap, held=ever_grasped)
    policy_rows, oracle_rows = [], {mode: [] for mode in oracles}
    for i in tqdm(range(args.episodes), desc="episodes", unit="ep"):
        seed = 5_000_000 + i
        policy_rows.append(rollout(env, seed, act))
        for mode, oracle in oracles.items():
            oracle_rows[mode].append(rollout(env, seed, lambda _obs, o=oracle: o.act(env.unwrapped), oracle.reset))
    noise = action_noise(policy, env)
    env.close()
    paired = {mode: collections.Counter(f"policy {p['outcome']} / oracle {o['outcome']}"
                                        for p, o in zip(policy_rows, rows))
              for mode, rows in oracle_rows.items()}
    step = (f" --step {args.step}" if args.step is not None else "") + (" --sampled" if args.sampled else "")
    step += " --mean-grip" if args.mean_grip else ""
    step += " --still-when-held" if args.still_when_held else ""
    step += f" --lift-cap {args.lift_cap:g}" if args.lift_cap is not None else ""
    if args.aim_offsets:
        step += " --aim-offsets " + " ".join(f"{d:g}" for d in args.aim_offsets)
    if args.grasp_raises:
        step += " --grasp-raises " + " ".join(f"{d:g}" for d in args.grasp_raises)
    print(json.dumps({
        "command": f"python benchmarks/scripts/grasp_features.py {args.run} --episodes {args.episodes}{step}",
        "machine": machine(), "run_label": config.label, "episodes": args.episodes,
        "policy_actions": (("sampled, mean grip" if args.mean_grip else "sampled") if args.sampled else "deterministic")
        + (", still when held" if args.still_when_held else "")
        + (f", z command capped at {args.lift_cap:g} once held" if args.lift_cap is not None else ""),
        "action_noise": noise,
        "policy": summary(policy_rows) | {"slip_rate_by_feature_tercile": slip_by_tercile(policy_rows),
                                          "slip_rate_by_count": slip_by_count(policy_rows)},
        "oracles": {mode: summary(rows) for mode, rows in oracle_rows.items()},
        "paired_outcomes": {mode: dict(sorted(c.items())) for mode, c in paired.items()},
    }, indent=1))


def slip_by_count(rows: list[dict]) -> dict:
    """Episodes and slip rate of the held episodes per value of each COUNTED feature (0, 1, 2, '3+')."""
    out = {}
    for name in COUNTED:
        groups = collections.defaultdict(list)
        for r in rows:
            if r.get(name) is not None:
                groups[str(r[name]) if r[name] < 3 else "3+"].append(r["outcome"] == "slip")
        out[name] = {k: {"episodes": len(v), "slip_rate": round(float(np.mean(v)), 4)}
                     for k, v in sorted(groups.items())}
    return out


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
