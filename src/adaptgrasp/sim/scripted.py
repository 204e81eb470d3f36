"""The benchmark's oracle: a scripted approach - descend - close - lift controller with privileged state.

Its one e-dependent knob is the lift speed: a fast lift succeeds sooner, but its onset can shake a slippery or heavy
object out of the jaws. Three modes:
- `fixed`: one lift speed for every episode (e-blind);
- `adaptive`: reads e back into physical units and lifts as fast as the friction budget allows: the grip ratio
  R = 2 mu_pair F / (m |g|) of the episode's friction, mass scale and gravity (from e), the target's nominal mass and
  the gripper's force limit F sets the lift speed (e-aware);
- `reactive`: e-blind, but it senses: it starts the lift at the slowest speed and speeds up step by step while the
  object rises with the jaws, and slows down for good once it lags behind them (a slip reflex).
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
REACTIVE_RAMP = 0.15
"""The reactive controller's lift speed grows by this per step while the object follows the jaws."""
REACTIVE_LAG = 0.5
"""... and it counts a slip when the object rose less than this share of the TCP's rise over the last step."""
MODES = ("fixed", "adaptive", "reactive")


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
    """Acts on a GraspLiftEnv (unwrapped) using its privileged state; call reset() after each env.reset().
    blind_entries: in adaptive mode, these entries of e are read as 0 (their range's middle), as by a controller not
    told them (`sim.context_value`'s per-parameter value)."""

    def __init__(self, mode: str = "fixed", settings: ScriptedSettings = ScriptedSettings(),
                 blind_entries: tuple[str, ...] = ()):
        if mode not in MODES:
            raise ValueError(f"scripted mode must be one of {list(MODES)}, got {mode!r}")
        unknown = sorted(set(blind_entries) - set(phys.PARAM_NAMES))
        if unknown:
            raise ValueError(f"blind_entries: unknown physics parameter(s) {unknown}; accepted {list(phys.PARAM_NAMES)}")
        if not 0 < settings.lift_speed <= 1:
            raise ValueError(f"lift_speed must lie in (0, 1], got {settings.lift_speed}")
        if not (math.isfinite(settings.aim_offset) and abs(settings.aim_offset) <= 0.05):
            raise ValueError(f"aim_offset must lie in [-0.05, 0.05] m, got {settings.aim_offset}")
        if not (math.isfinite(settings.grasp_raise) and 0 <= settings.grasp_raise <= 0.05):
            raise ValueError(f"grasp_raise must lie in [0, 0.05] m, got {settings.grasp_raise}")
        self.mode, self.settings, self.blind_entries = mode, settings, tuple(blind_entries)

    def lift_speed_for(self, env) -> float:
        """The lift speed the episode starts its lift at: fixed, the fastest the friction budget allows (from e),
        or the reactive mode's slowest."""
        if self.mode == "fixed":
            return self.settings.lift_speed
        if self.mode == "reactive":
            return MIN_LIFT_SPEED
        e = np.array(env.e, dtype=np.float64)
        for name in self.blind_entries:
            e[phys.PARAM_NAMES.index(name)] = 0.0
        # Decode e (what a policy observes) back to physical units; saturated entries decode to the range edge.
        told = phys.denormalize(e, env.config.normalization_ranges).to_dict()
        ratio = grip_ratio(told, env.target.nominal_mass, env.gripper.grip_force)
        # Lift speed grows linearly from the minimum at R = 1 (static hold only) to full speed at FULL_SPEED_GRIP_RATIO.
        return float(np.clip((ratio - 1.0) / (FULL_SPEED_GRIP_RATIO - 1.0), MIN_LIFT_SPEED, 1.0))

    def reset(self, env) -> None:
        self._phase = "approach"
        self._closing = 0
        self._lift_speed = self.lift_speed_for(env)
        self._slipped = False
        self._heights = None  # (object z, TCP z) at the last step of the lift, for the reactive mode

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
            if self.mode == "reactive":
                self._react(float(obj[2]), float(tcp[2]))
            action[:3] = 0.0
            action[2] = self._lift_speed
            action[-1] = s.grip
        return np.clip(action, -1.0, 1.0)

    def _react(self, object_z: float, tcp_z: float) -> None:
        """The slip reflex: faster while the object rose with the TCP over the last step, slowest for good once it
        lagged behind."""
        if self._heights is not None and not self._slipped:
            tcp_rise = tcp_z - self._heights[1]
            if tcp_rise > 1e-4:
                if object_z - self._heights[0] < REACTIVE_LAG * tcp_rise:
                    self._slipped, self._lift_speed = True, MIN_LIFT_SPEED
                else:
                    self._lift_speed = min(1.0, self._lift_speed + REACTIVE_RAMP)
        self._heights = (object_z, tcp_z)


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
