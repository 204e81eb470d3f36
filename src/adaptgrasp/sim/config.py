"""TaskConfig: everything that defines a GraspLift-v0 episode distribution, validated at construction. Its defaults
are the benchmark, and what `adaptgrasp train` trains on."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from adaptgrasp.sim import physics as phys
from adaptgrasp.sim import rewards
from adaptgrasp.sim.grippers import GripperRanges
from adaptgrasp.sim.objects import FAMILIES, TRAIN_FAMILIES
from adaptgrasp.sim.scene import FINGER_KP, CameraPose
from adaptgrasp.sim.snapshot import SensorConfig


def _is_int(value) -> bool:
    """An integer that is not a bool (isinstance(True, int) holds in Python)."""
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def _range(name, value, low=-math.inf, high=math.inf, *, ordered=True):
    """Validate a (low, high) config pair inside [low, high]."""
    if len(value) != 2 or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in value):
        raise ValueError(f"{name} must be a pair of finite numbers, got {value!r}")
    if ordered and value[0] > value[1]:
        raise ValueError(f"{name}=({value[0]}, {value[1]}): min must be <= max")
    if value[0] < low or value[1] > high:
        raise ValueError(f"{name}={tuple(value)} must lie within [{low}, {high}]")


@dataclass(frozen=True)
class TaskConfig:
    """Everything that defines a GraspLift-v0 variant. Validated at construction."""

    horizon: int = 50
    """Control steps before truncation."""
    action_mode: str = "pos"
    """'pos': 3-D TCP displacement + gripper; 'pos_yaw': adds a yaw increment."""
    max_displacement: float = 0.02
    """TCP displacement (m) of a full-scale action per control step."""
    max_yaw_step: float = 0.15
    """Yaw increment (rad) of a full-scale yaw action (pos_yaw only)."""
    reward_mode: str = "dense"
    """'dense' (weighted named terms) or 'sparse' (1 on success)."""
    reward_weights: dict[str, float] = field(default_factory=lambda: dict(rewards.DEFAULT_WEIGHTS))
    """Weight of each named term of the dense reward (`adaptgrasp.sim.rewards.TERMS`; names left out keep their
    default weight)."""
    fill_discount: float = rewards.DEFAULT_DISCOUNT
    """Weight d^k of the k-th remaining step of the success fill (`rewards.dense_reward`); the default is `adaptgrasp
    train`'s discount, which sets it to its own gamma."""
    lift_height: float = 0.08
    """h_lift (m) above the resting height for success."""
    success_hold_steps: int = 3
    """Consecutive control steps the lift must be held."""
    randomize_physics: bool = True
    """Draw physics each episode from physics_ranges; False uses physics.NOMINAL."""
    physics_ranges: phys.PhysicsRanges = phys.PAPER_RANGES
    """Sampling ranges (may be out-of-distribution for evaluation)."""
    normalization_ranges: phys.PhysicsRanges = phys.PAPER_RANGES
    """Ranges defining e (Eq. env_norm_method); values beyond them saturate e at +-1."""
    object_families: tuple[str, ...] = TRAIN_FAMILIES
    """Procedural families the target is drawn from."""
    object_seeds: tuple[int, int] = (0, 200)
    """Seeds [start, stop) per family: the default pool is 6 training families x 200 = 1,200 targets."""
    object_ids: tuple[str, ...] = ()
    """Explicit target ids ('family/seed'); overrides families and seeds when given."""
    mesh_folder: str | None = None
    """A folder of OBJ/STL meshes used as the target set instead of procedural targets; files it cannot use are
    skipped and listed in the env's `skipped_meshes` (`objects.scan_mesh_folder`)."""
    mesh_folder_strict: bool = False
    """With mesh_folder: refuse the whole folder at its first unusable file instead."""
    n_grippers: int = 100
    """Training morphologies 0 .. n-1 (ignored when gripper_ids is given)."""
    gripper_ids: tuple[int, ...] = ()
    """Explicit gripper morphology ids (e.g. held-out ones)."""
    gripper_ranges: GripperRanges = GripperRanges()
    object_region: float = 0.1
    """Half-side (m) of the square region the target's centre is drawn from (0.2 m x 0.2 m)."""
    tcp_start_xy: float = 0.1
    """Half-side (m) of the square the TCP starts above."""
    tcp_start_z: tuple[float, float] = (0.14, 0.22)
    """TCP start height range (m)."""
    start_yaw: float = 0.0
    """Gripper start yaw drawn uniformly in +-start_yaw (rad); 0 keeps q = identity."""
    clutter: int = 0
    """Number of distractor objects."""
    proprioception: bool = True
    """Add finger gap and TCP height to the observation (False: p alone, the paper's example, which aliases
    "closing" with "lifting": see `adaptgrasp.learning.variants`)."""
    setpoint_error: bool = True
    """With proprioception, also the arm's tracking error, set-point minus TCP (3, m): ~0 in free motion, up to
    SETPOINT_LEAD when the gripper pushes against the table or the object (what joint effort tells a real arm);
    without it a gripper blocked by the table looks like a free one."""
    force_sensing: bool = False
    """Add what a gripper's own sensors report to the observation (`force`, 8): the wrist force-torque reading and
    each jaw's force (see the task card); off in the paper's task."""
    force_noise: float = 0.0
    """Std (N) of Gaussian noise on each force reading; torques get force_noise x FORCE_NOISE_ARM (m)."""
    squeeze_action: bool = False
    """The action gains a last entry, the squeeze: [-1, 1] sets each jaw's force limit, log-spaced over
    squeeze_range (a force-controlled gripper); the gripper's own grip_force is then unused. Off in the paper's
    task."""
    squeeze_range: tuple[float, float] = (0.3, 30.0)
    """Jaw force limits (N) that squeeze -1 and +1 command."""
    jaw_stiffness: float = FINGER_KP
    """Each jaw servo's position gain (N/m). A servo aimed at its closed end presses with at most this times the
    travel left, half the target's width: at 500 N/m a 4 cm target gets ~10 N whatever the force limit, so a larger
    squeeze is not delivered. A force-controlled gripper needs it stiff enough for squeeze_range's top."""
    target_mass: float | None = None
    """Every target's nominal mass (kg), so that mass_scale alone tells its mass; None: each target's own, drawn
    from its SizeLimits.mass_range."""
    float_away: float | None = None
    """A target that a gripper touched, not held, that has moved this far (m) from where it rested ends the episode
    as `floated_away`; None: off (the paper's task keeps its failure classes)."""
    snapshot: bool = True
    """Render the one-shot snapshot at reset."""
    sleep: bool = True
    """Let untouched resting objects sleep (MuJoCo island sleeping, as PhysX does): ~25 % faster, but a sleeping
    object's contacts are not reported; turn off to read resting contact forces."""
    camera: CameraPose = CameraPose()
    sensor: SensorConfig = SensorConfig()

    def __post_init__(self):
        if not _is_int(self.horizon) or not 1 <= self.horizon <= 10_000:
            raise ValueError(f"horizon must be an integer in [1, 10000], got {self.horizon!r}")
        if self.action_mode not in ("pos", "pos_yaw"):
            raise ValueError(f"action_mode must be 'pos' or 'pos_yaw', got {self.action_mode!r}")
        if self.setpoint_error and not self.proprioception:
            raise ValueError("setpoint_error=True needs proprioception=True (it extends the proprio entry)")
        if self.reward_mode not in ("dense", "sparse"):
            raise ValueError(f"reward_mode must be 'dense' or 'sparse', got {self.reward_mode!r}")
        if not 0 < self.max_displacement <= 0.1:
            raise ValueError(f"max_displacement must lie in (0, 0.1] m, got {self.max_displacement}")
        if not 0 < self.max_yaw_step <= math.pi:
            raise ValueError(f"max_yaw_step must lie in (0, pi] rad, got {self.max_yaw_step}")
        if not 0 < self.lift_height <= 0.3:
            raise ValueError(f"lift_height must lie in (0, 0.3] m, got {self.lift_height}")
        if not _is_int(self.success_hold_steps) or not 1 <= self.success_hold_steps <= self.horizon:
            raise ValueError(f"success_hold_steps must be an integer in [1, horizon={self.horizon}], "
                             f"got {self.success_hold_steps!r}")
        unknown = [f for f in self.object_families if f not in FAMILIES]
        if unknown or not self.object_families:
            raise ValueError(f"object_families {list(self.object_families)}: need a non-empty subset of "
                             f"{list(FAMILIES)}")
        start, stop = self.object_seeds
        if not (_is_int(start) and _is_int(stop) and 0 <= start < stop and stop - start <= 1_000_000):
            raise ValueError(
                f"object_seeds must be integers (start, stop) with 0 <= start < stop and at most 1,000,000 seeds, "
                f"got {self.object_seeds!r}"
            )
        if not _is_int(self.n_grippers) or not 1 <= self.n_grippers <= 100_000:
            raise ValueError(f"n_grippers must be an integer in [1, 100000], got {self.n_grippers!r}")
        if any((not _is_int(g)) or g < 0 for g in self.gripper_ids):
            raise ValueError(f"gripper_ids must be integers >= 0, got {self.gripper_ids!r}")
        if not 0 <= self.object_region <= 0.2:
            raise ValueError(f"object_region must lie in [0, 0.2] m, got {self.object_region}")
        if not 0 <= self.tcp_start_xy <= 0.2:
            raise ValueError(f"tcp_start_xy must lie in [0, 0.2] m, got {self.tcp_start_xy}")
        _range("tcp_start_z", self.tcp_start_z, 0.12, 0.35)
        if not 0 <= self.start_yaw <= math.pi:
            raise ValueError(f"start_yaw must lie in [0, pi] rad, got {self.start_yaw}")
        if not _is_int(self.clutter) or not 0 <= self.clutter <= 6:
            raise ValueError(f"clutter must be an integer in [0, 6], got {self.clutter!r}")
        if not 1.0 <= self.camera.fovy <= 160.0:
            raise ValueError(f"camera.fovy must lie in [1, 160] degrees, got {self.camera.fovy}")
        if not isinstance(self.reward_weights, Mapping):
            raise ValueError(f"reward_weights must be a mapping of term names to weights, got {self.reward_weights!r}")
        object.__setattr__(self, "reward_weights", rewards.check_weights(self.reward_weights))
        if not (isinstance(self.force_noise, (int, float)) and math.isfinite(self.force_noise)
                and 0 <= self.force_noise <= 10):
            raise ValueError(f"force_noise must lie in [0, 10] N, got {self.force_noise!r}")
        if self.physics_ranges.names != self.normalization_ranges.names:
            raise ValueError(f"physics_ranges and normalization_ranges must define the same entries of e, got "
                             f"{list(self.physics_ranges.names)} and {list(self.normalization_ranges.names)}")
        _range("squeeze_range", self.squeeze_range, 0.01, 1000.0)
        if self.squeeze_range[0] <= 0:
            raise ValueError(f"squeeze_range must be positive forces (N), got {self.squeeze_range}")
        if self.target_mass is not None and not (isinstance(self.target_mass, (int, float))
                                                 and 0.001 <= self.target_mass <= 10):
            raise ValueError(f"target_mass must be None or lie in [0.001, 10] kg, got {self.target_mass!r}")
        if not (isinstance(self.jaw_stiffness, (int, float)) and 50.0 <= self.jaw_stiffness <= 20_000.0):
            raise ValueError(f"jaw_stiffness must lie in [50, 20000] N/m, got {self.jaw_stiffness!r}")
        if self.float_away is not None and not (isinstance(self.float_away, (int, float))
                                                and 0.005 <= self.float_away <= 0.5):
            raise ValueError(f"float_away must be None or lie in [0.005, 0.5] m, got {self.float_away!r}")
        if not (isinstance(self.fill_discount, (int, float)) and 0 < self.fill_discount <= 1):
            raise ValueError(f"fill_discount must lie in (0, 1], got {self.fill_discount!r}")

    def replace(self, **overrides) -> TaskConfig:
        names = {f.name for f in dataclasses.fields(self)}
        unknown = sorted(set(overrides) - names)
        if unknown:
            raise ValueError(f"unknown TaskConfig field(s) {unknown}; accepted: {sorted(names)}")
        return dataclasses.replace(self, **overrides)
