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
from adaptgrasp.sim.task import CONTROL_DT, FINGER_SPEED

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
TIP_CLEARANCE = 0.004
"""The fingertips stay this far (m) above the table: the grasp height of a target whose centre lies lower ..."""
FLAT_HEIGHT = 0.02
"""... except a target under this height (m), pinched with the fingertips on the table: on the YCB meshes the
oracle lifts flat targets under 1 cm in 0.81 of episodes so, against 0.23 with the tips 4 mm up (1-1.5 cm: 0.97
against 0.61; taller targets unchanged). The training families are all taller."""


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
    squeeze: float = 3.0
    """Jaw force limit (N) while closed, on a task whose action has a squeeze entry (`TaskConfig.squeeze_action`)."""
    close_speed: float = 1.0
    """Closing speed of the jaws as a fraction of their fastest (`task.FINGER_SPEED`)."""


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
        unknown = sorted(set(blind_entries) - set(phys.ALL_NAMES))
        if unknown:
            raise ValueError(f"blind_entries: unknown physics parameter(s) {unknown}; accepted {list(phys.ALL_NAMES)}")
        if not 0 < settings.lift_speed <= 1:
            raise ValueError(f"lift_speed must lie in (0, 1], got {settings.lift_speed}")
        if not (math.isfinite(settings.aim_offset) and abs(settings.aim_offset) <= 0.05):
            raise ValueError(f"aim_offset must lie in [-0.05, 0.05] m, got {settings.aim_offset}")
        if not (math.isfinite(settings.grasp_raise) and 0 <= settings.grasp_raise <= 0.05):
            raise ValueError(f"grasp_raise must lie in [0, 0.05] m, got {settings.grasp_raise}")
        if not (math.isfinite(settings.squeeze) and settings.squeeze > 0):
            raise ValueError(f"squeeze must be a force > 0 N, got {settings.squeeze}")
        if not 0 < settings.close_speed <= 1:
            raise ValueError(f"close_speed must lie in (0, 1], got {settings.close_speed}")
        self.mode, self.settings, self.blind_entries = mode, settings, tuple(blind_entries)

    def lift_speed_for(self, env) -> float:
        """The lift speed the episode starts its lift at: fixed, the fastest the friction budget allows (from e),
        or the reactive mode's slowest."""
        if self.mode == "fixed":
            return self.settings.lift_speed
        if self.mode == "reactive":
            return MIN_LIFT_SPEED
        ratio = grip_ratio(self._told(env).to_dict(), env.target.nominal_mass, env.gripper.grip_force)
        # Lift speed grows linearly from the minimum at R = 1 (static hold only) to full speed at FULL_SPEED_GRIP_RATIO.
        return float(np.clip((ratio - 1.0) / (FULL_SPEED_GRIP_RATIO - 1.0), MIN_LIFT_SPEED, 1.0))

    def _told(self, env) -> phys.PhysicsParams:
        """The physics e tells (what a policy observes, decoded back to physical units; a saturated entry decodes to
        its range's edge), with each of blind_entries read as 0, its range's middle."""
        e = np.array(env.e, dtype=np.float64)
        for name in self.blind_entries:
            e[env.context_names.index(name)] = 0.0
        return phys.denormalize(e, env.config.normalization_ranges)

    def knobs_for(self, env) -> tuple[float, float, float]:
        """The episode's (squeeze N, lift speed, closing speed): the lift speed by mode, the others the settings'."""
        return self.settings.squeeze, self.lift_speed_for(env), self.settings.close_speed

    def reset(self, env) -> None:
        self._phase = "approach"
        self._closing = 0
        self._squeeze, self._lift_speed, self._close_speed = self.knobs_for(env)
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
        clearance = 0.0 if env.target.extents[2] < FLAT_HEIGHT else TIP_CLEARANCE
        grasp_z = max(env._rest_z, TIP_BELOW_TCP + clearance) + s.grasp_raise
        hover_z = top + TIP_BELOW_TCP + s.hover
        yaw = env._setpoint[3]
        aim = obj[:2] + s.aim_offset * np.array([math.cos(yaw), math.sin(yaw)])
        err_xy = aim - setpoint[:2]
        action = np.zeros(env.action_space.shape, dtype=np.float64)
        grip = len(action) - 1 - int(cfg.squeeze_action)  # the gripper command's index
        if self._phase == "approach":
            target_z = max(hover_z, min(setpoint[2], hover_z + 0.05))
            action[:2] = err_xy / scale
            action[2] = (target_z - setpoint[2]) / scale
            action[grip] = -1.0
            if np.linalg.norm(aim - tcp[:2]) < 0.004:
                self._phase = "descend"
        if self._phase == "descend":
            action[:2] = err_xy / scale
            action[2] = (grasp_z - setpoint[2]) / scale
            action[grip] = -1.0
            if abs(tcp[2] - grasp_z) < 0.003:
                self._phase = "close"
        if self._phase == "close":
            action[:3] = 0.0
            action[grip] = self._grip_command(env)
            self._closing += 1
            if env._last_state["grasped"] or self._closing >= s.close_steps / self._close_speed:
                self._phase = "lift"
        elif self._phase == "lift":
            if self.mode == "reactive":
                self._react(float(obj[2]), float(tcp[2]))
            action[:3] = 0.0
            action[2] = self._lift_speed
            action[grip] = self._grip_command(env)
        if cfg.squeeze_action:
            low, high = cfg.squeeze_range
            action[-1] = 2.0 * math.log(self._squeeze / low) / math.log(high / low) - 1.0
        return np.clip(action, -1.0, 1.0)

    def _grip_command(self, env) -> float:
        """The gripper command while closed: the setting's, reached at close_speed (a slower finger set-point)."""
        if self._close_speed >= 1.0 or all(env._last_state["pads"]):
            return self.settings.grip  # both pads on: the jaws' full travel, so the servo presses at its force limit
        half = env.gripper.max_aperture / 2.0
        goal = env._finger_setpoint + self._close_speed * FINGER_SPEED * CONTROL_DT
        return min(self.settings.grip, 2.0 * goal / half - 1.0)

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


HOLD_MARGIN = 2.5
"""The space controller squeezes at least this many times the two-pad hold m (|g| + a) / (2 mu_pair) ..."""
LIFT_ACCELERATION = 2.0
"""... with a (m/s^2) the held target's peak acceleration at the onset of a full-speed lift (the servo's jerk).
Both fitted to the least squeeze that holds (7 of 8 episodes) over gravity x mass x friction."""
CLOSE_MIN_SQUEEZE = 0.7
"""Weaker jaws (N) close too slowly against their own damping to hold in time."""
CRUSH_MARGIN = 1.4
"""The space controller keeps its squeeze this far under the crushing force: the pads' impact at contact and the
lift add to the squeeze (measured: peaks up to ~1.5x the limit at a closing speed of 0.2)."""
BAND_POSITION = 0.5
"""Where in the band between the hold and the crushing force (0: the hold, 1: the crushing force; log scale) the
space controller squeezes: nearer the hold, since a pad's impact overshoots the squeeze."""
SPACE_CLOSE_SPEED = 1.0
"""The space controller's closing speed: full speed. The crushing check reads the pad force over a control step, on
which a fast contact's 2-6 ms knock weighs little, and a gentle closing (0.2) spends the steps a 30-step budget
lacks (aware 0.81 at 0.2, 0.958 at 1.0; on light targets at mass scale 0.2, 0.2 / 0.4 / 0.6 / 1.0 gave 0.78 / 0.83 /
0.83 / 0.85 of 40 episodes at Earth gravity, their failures slips and late lifts, not crushing)."""
PRESHAPE_CLEARANCE = 0.03
"""The space controller opens its jaws only this much (m) wider than the target while descending, so a gentle
closing is short."""
REACTIVE_START_SQUEEZE = 2.0
"""The reactive space controller starts at this squeeze (N), the best single one for the space family
(`adaptgrasp bench context`'s blind search), and doubles it at each slip it senses. (Starting at 0.7 N, gentler, it
lifted 0.55 of 200 episodes against 0.82: most slips come too late to catch.)"""
SPACE_KNOBS = ("squeeze", "lift_speed", "close_speed")
SPACE_GRID = tuple((squeeze, lift, close) for squeeze in (0.5, 0.7, 1.0, 1.4, 2.0, 2.8, 4.0, 5.6, 8.0, 11.0, 16.0)
                   for lift in (0.3, 1.0) for close in (0.2, 1.0))
"""The blind search of `adaptgrasp bench context` on the space family."""


class SpaceController(ScriptedController):
    """The scripted controller of the space family (`sim.space`), whose knobs are the squeeze, the lift speed and
    the closing speed. `adaptive` (e-aware) reads the target's mass, friction, gravity and crushing force from e and
    squeezes inside the band between the hold it needs and the force that breaks it; `fixed` uses the settings;
    `reactive` (e-blind) closes gently at a light squeeze and doubles it each time it senses a slip."""

    @staticmethod
    def hold_force(told: phys.PhysicsParams, mass: float) -> float:
        """The squeeze (N) that holds a target of this mass through a full-speed lift (with HOLD_MARGIN)."""
        mu_pair = (told.mu_obj + told.mu_gripper) / 2.0
        return max(CLOSE_MIN_SQUEEZE,
                   HOLD_MARGIN * mass * (abs(told.gravity_z) + LIFT_ACCELERATION) / (2.0 * mu_pair))

    def knobs_for(self, env) -> tuple[float, float, float]:
        s = self.settings
        if self.mode == "fixed":
            return s.squeeze, s.lift_speed, s.close_speed
        if self.mode == "reactive":
            return REACTIVE_START_SQUEEZE, 1.0, SPACE_CLOSE_SPEED
        told = self._told(env)
        floor = self.hold_force(told, env.target.nominal_mass * told.mass_scale)
        ceiling = told.crushing_force / CRUSH_MARGIN
        # Inside the band, BAND_POSITION of the way up on a log scale; no band: as near the crushing force as it may.
        squeeze = floor * (ceiling / floor) ** BAND_POSITION if ceiling > floor else ceiling
        return max(squeeze, 0.3), 1.0, SPACE_CLOSE_SPEED

    def reset(self, env) -> None:
        super().reset(env)
        self._width = None

    def act(self, env) -> np.ndarray:
        action = super().act(env)
        if self._phase in ("approach", "descend"):  # preshape: open just wider than the target
            half = env.gripper.max_aperture / 2.0
            if self._width is None:  # the target's extent along the closing axis, as it lies
                yaw = env._setpoint[3]
                axis = np.array([-math.sin(yaw), math.cos(yaw), 0.0])
                world = env.target.vertices @ env.data.xmat[env.handles.target_body].reshape(3, 3).T
                self._width = float(np.ptp(world @ axis))
            finger = max(0.0, (env.gripper.max_aperture - self._width - PRESHAPE_CLEARANCE) / 2.0)
            action[len(action) - 1 - int(env.config.squeeze_action)] = min(1.0, 2.0 * finger / half - 1.0)
        return action

    def _react(self, object_z: float, tcp_z: float) -> None:
        """The grip reflex: the object lagging the jaws over the last step doubles the squeeze."""
        if self._heights is not None:
            tcp_rise = tcp_z - self._heights[1]
            if tcp_rise > 1e-4 and object_z - self._heights[0] < REACTIVE_LAG * tcp_rise:
                self._squeeze = min(self._squeeze * 2.0, 30.0)
        self._heights = (object_z, tcp_z)


def controller_for(config, mode: str = "adaptive", settings: ScriptedSettings = ScriptedSettings()
                   ) -> ScriptedController:
    """A task's scripted controller (config: its TaskConfig): the space family's when the squeeze is an action, else
    GraspLift-v0's; by default the e-aware oracle."""
    return (SpaceController if config.squeeze_action else ScriptedController)(mode, settings)
