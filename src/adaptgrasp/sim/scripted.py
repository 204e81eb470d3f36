"""The benchmark's oracle: a scripted approach - descend - close - lift controller with privileged state.

Two settings policies show that e matters:
- `fixed`: one lift speed for every episode (the fastest, tuned at nominal physics);
- `adaptive`: reads e back into physical units and lifts as fast as the friction budget allows: the grip ratio
  R = 2 mu_pair F / (m |g|) of the episode's friction, mass scale and gravity (from e), the target's nominal mass and
  the gripper's force limit F sets the lift speed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from adaptgrasp.sim import physics as phys
from adaptgrasp.sim.grippers import TIP_BELOW_TCP

FULL_SPEED_GRIP_RATIO = 8.0
"""Grip ratio R = 2 mu_pair F / (m |g|) from which a full-speed lift holds: the lift-onset transient (up to ~1 g)
and tapered faces eat into the static margin. Calibrated on 300 nominal episodes, where fast lifts slipped up to
R = 7.7 (tapered prisms and morphed cubes)."""
MIN_LIFT_SPEED = 0.3
"""Slowest lift the adaptive controller uses: slower would not finish within the horizon."""


@dataclass(frozen=True)
class ScriptedSettings:
    """The knobs of the scripted controller."""

    lift_speed: float = 1.0
    """Lift command as a fraction of the maximum displacement per step."""
    hover: float = 0.03
    """Clearance (m) above the object's top while moving over it."""
    close_steps: int = 10
    """Most control steps spent closing; the lift starts as soon as both pads hold the object."""
    grip: float = 1.0
    """Gripper command while closed."""
    aim_offset: float = 0.0
    """Aim this far (m) off the object's centre along the gripper's x axis (the fingers' width, which the closing
    jaws do not re-centre): a diagnostic of how much grasp precision matters
    (`benchmarks/scripts/grasp_features.py --aim-offsets`)."""
    grasp_raise: float = 0.0
    """Close this far (m) above the usual grasp height (the object's resting centre, or as low as the fingertips
    clear the table): a diagnostic of what a shallow grasp, high on the object, costs."""


def grip_ratio(params: dict, nominal_mass: float, grip_force: float) -> float:
    """R = 2 mu_pair F / (m |g|): the friction budget of a two-finger hold over the object's weight (R = 1: a static
    hold only); mu_pair is the mean of object and pad friction."""
    mu_pair = (params["mu_obj"] + params["mu_gripper"]) / 2.0
    return 2.0 * mu_pair * grip_force / (nominal_mass * params["mass_scale"] * abs(params["gravity_z"]))


class ScriptedController:
    """Acts on a GraspLiftEnv (unwrapped) using its privileged state; call reset() after each env.reset()."""

    def __init__(self, mode: str = "fixed", settings: ScriptedSettings = ScriptedSettings()):
        if mode not in ("fixed", "adaptive"):
            raise ValueError(f"scripted mode must be 'fixed' or 'adaptive', got {mode!r}")
        if not 0 < settings.lift_speed <= 1:
            raise ValueError(f"lift_speed must lie in (0, 1], got {settings.lift_speed}")
        if not (math.isfinite(settings.aim_offset) and abs(settings.aim_offset) <= 0.05):
            raise ValueError(f"aim_offset must lie in [-0.05, 0.05] m, got {settings.aim_offset}")
        if not (math.isfinite(settings.grasp_raise) and 0 <= settings.grasp_raise <= 0.05):
            raise ValueError(f"grasp_raise must lie in [0, 0.05] m, got {settings.grasp_raise}")
        self.mode, self.settings = mode, settings

    def lift_speed_for(self, env) -> float:
        """The lift speed for this episode: fixed, or the fastest the friction budget allows (from e)."""
        if self.mode == "fixed":
            return self.settings.lift_speed
        cfg = env.config
        ranges = cfg.normalization_ranges
        # Decode e (what a policy observes) back to physical units; saturated entries decode to the range edge.
        lows, highs = ranges.lows(), ranges.highs()
        values = lows + (np.asarray(env.e, dtype=np.float64) + 1.0) / 2.0 * (highs - lows)
        ratio = grip_ratio(dict(zip(phys.PARAM_NAMES, values)), env.target.nominal_mass, env.gripper.grip_force)
        # Lift speed grows linearly from the minimum at R = 1 (static hold only) to full speed at FULL_SPEED_GRIP_RATIO.
        return float(np.clip((ratio - 1.0) / (FULL_SPEED_GRIP_RATIO - 1.0), MIN_LIFT_SPEED, 1.0))

    def reset(self, env) -> None:
        self._phase = "approach"
        self._closing = 0
        self._lift_speed = self.lift_speed_for(env)

    def act(self, env) -> np.ndarray:
        s, cfg = self.settings, env.config
        obj = env.data.xpos[env.handles.target_body]
        tcp = env.data.qpos[env._arm_slice][:3]
        # Commands are set-point increments: steering the set-point (not the lagging TCP) avoids overshoot.
        setpoint = env._setpoint[:3]
        scale = cfg.max_displacement
        top = env._rest_z + env.target.extents[2] - env.target.rest_height
        grasp_z = max(env._rest_z, TIP_BELOW_TCP + 0.004) + s.grasp_raise
        hover_z = top + TIP_BELOW_TCP + s.hover
        yaw = env._setpoint[3]
        aim = obj[:2] + s.aim_offset * np.array([math.cos(yaw), math.sin(yaw)])
        err_xy = aim - setpoint[:2]
        action = np.zeros(env.action_space.shape, dtype=np.float64)
        if self._phase == "approach":
            target_z = max(hover_z, min(setpoint[2], hover_z + 0.05))
            action[:2] = err_xy / scale
            action[2] = (target_z - setpoint[2]) / scale
            action[-1] = -1.0
            if np.linalg.norm(aim - tcp[:2]) < 0.004:
                self._phase = "descend"
        if self._phase == "descend":
            action[:2] = err_xy / scale
            action[2] = (grasp_z - setpoint[2]) / scale
            action[-1] = -1.0
            if abs(tcp[2] - grasp_z) < 0.003:
                self._phase = "close"
        if self._phase == "close":
            action[:3] = 0.0
            action[-1] = s.grip
            self._closing += 1
            if env._last_state["grasped"] or self._closing >= s.close_steps:
                self._phase = "lift"
        elif self._phase == "lift":
            action[:3] = 0.0
            action[2] = self._lift_speed
            action[-1] = s.grip
        return np.clip(action, -1.0, 1.0)


class Oracle:
    """The scripted controller as a policy of the episode runner (`sim.episodes`): it acts on the unwrapped env's
    privileged state, whatever wrappers the runner sees."""

    def __init__(self, controller: ScriptedController):
        self.controller = controller
        self.env = None

    def start(self, env, obs=None, info=None) -> None:
        self.env = env.unwrapped
        self.controller.reset(self.env)

    def act(self, obs) -> np.ndarray:
        return self.controller.act(self.env)


def run_episodes(env, controller: ScriptedController, episodes: int, seed: int, options: dict | None = None,
                 progress: bool = False) -> list[dict]:
    """`episodes` oracle episodes with seeds seed, seed + 1, ...; one record each (`sim.episodes.run_episode`'s,
    plus the episode's lift speed)."""
    from tqdm import tqdm

    from adaptgrasp.sim.episodes import run_episode

    oracle = Oracle(controller)
    records = []
    for i in tqdm(range(episodes), disable=not progress, desc=f"scripted[{controller.mode}]", unit="ep"):
        record, _ = run_episode(env, oracle, seed + i, options)
        records.append({**record, "lift_speed": controller._lift_speed})
    return records
