"""Episode-wise physics randomization: sample, validate, normalize (e) and apply to a MuJoCo model.

Everything here is a pure function of its inputs. `apply` always writes from stored nominal values, so nothing
compounds over resets. The order of PARAM_NAMES is the order of the 8 entries of e (SPEC section 3); a task whose
mechanisms need more properties adds entries of EXTRA_NAMES to its ranges, after those 8 (`PhysicsRanges.names`).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

PARAM_NAMES: tuple[str, ...] = (
    "mu_obj",
    "mu_table",
    "mu_gripper",
    "mass_scale",
    "gravity_z",
    "restitution",
    "damping_lin",
    "damping_ang",
)

EXTRA_NAMES: tuple[str, ...] = ("crush_strength",)
"""Context entries beyond the paper's 8, each used by a task that names it in its ranges (the space family)."""
ALL_NAMES = PARAM_NAMES + EXTRA_NAMES
CRUSH_DENSITY_EXPONENT = 1.0
"""A target's crushing force grows with its density (mass_scale, the geometry being fixed) to this power. (1.5,
open-cell foams' law, was tried: with strengths that keep light targets solvable, heavy ones never break, and the
best blind squeeze came within 0.03 of the aware oracle on 100 episodes.)"""

# MuJoCo rejects friction below mjMINMU; an evaluation asking for 0 gets this instead.
MIN_FRICTION = 1e-5
MAX_RESTITUTION = 0.45
"""Largest restitution MuJoCo's soft contacts reproduce at the scene's time step and contact time constant."""


@dataclass(frozen=True)
class PhysicsParams:
    """One episode's physics, in physical units (not normalized)."""

    mu_obj: float = 0.7
    """Object friction coefficient."""
    mu_table: float = 0.65
    """Table friction coefficient."""
    mu_gripper: float = 1.3
    """Finger pad (and palm) friction coefficient."""
    mass_scale: float = 1.0
    """Multiplier on the object's nominal mass and inertia."""
    gravity_z: float = -9.81
    """Vertical gravity in m/s^2 (negative points down)."""
    restitution: float = 0.1
    """Coefficient of restitution of the object's contacts with the table and other objects, in [0, MAX_RESTITUTION]."""
    damping_lin: float = 0.2
    """Object linear damping rate in 1/s: free-flight velocity decays as exp(-d t)."""
    damping_ang: float = 0.2
    """Object angular damping rate in 1/s."""
    crush_strength: float = math.inf
    """Crushing force (N) of the target at its nominal density: a finger pressing harder than `crushing_force`
    breaks it. inf: unbreakable (GraspLift-v0)."""

    def as_array(self, names: tuple[str, ...] = PARAM_NAMES) -> np.ndarray:
        return np.array([getattr(self, n) for n in names], dtype=np.float64)

    def to_dict(self) -> dict[str, float]:
        """The paper's 8 parameters, and each extra one that is set (finite)."""
        return {n: float(getattr(self, n)) for n in ALL_NAMES if n in PARAM_NAMES or math.isfinite(getattr(self, n))}

    @property
    def crushing_force(self) -> float:
        """The force (N) at which a finger breaks the target: crush_strength x mass_scale^CRUSH_DENSITY_EXPONENT.
        The geometry is fixed, so mass_scale is the density's multiplier, and a cellular material's crushing stress
        grows with its density (linearly for prismatic cells loaded along their axis; Gibson & Ashby)."""
        return self.crush_strength * self.mass_scale**CRUSH_DENSITY_EXPONENT

    @classmethod
    def from_array(cls, values, names: tuple[str, ...] = PARAM_NAMES) -> PhysicsParams:
        values = np.asarray(values, dtype=np.float64)
        if values.shape != (len(names),):
            raise ValueError(f"physics vector must have shape ({len(names)},), got {values.shape}")
        return cls(**{n: float(v) for n, v in zip(names, values)})

    def replace(self, **overrides) -> PhysicsParams:
        unknown = sorted(set(overrides) - set(ALL_NAMES))
        if unknown:
            raise ValueError(f"unknown physics parameter(s) {unknown}; accepted names: {list(ALL_NAMES)}")
        values = {}
        for name, value in overrides.items():
            try:
                values[name] = float(value)
            except (TypeError, ValueError):
                raise ValueError(f"physics.{name} must be a number, got {value!r}") from None
        return dataclasses.replace(self, **values)


NOMINAL = PhysicsParams()
"""Nominal physics: Earth gravity, unit mass scale, mid-range friction, restitution and damping."""


def check_params(params: PhysicsParams) -> None:
    """Reject physics values no simulation can use (evaluation may go far outside the training ranges)."""
    for name, value in params.to_dict().items():
        if not math.isfinite(value):
            raise ValueError(f"physics.{name} must be finite, got {value}")
    if not params.crush_strength > 0:
        raise ValueError(f"physics.crush_strength must be > 0 N (inf: unbreakable), got {params.crush_strength}")
    for name in ("mu_obj", "mu_table", "mu_gripper"):
        if getattr(params, name) < 0:
            raise ValueError(f"physics.{name} must be >= 0, got {getattr(params, name)}")
    if params.mass_scale <= 0:
        raise ValueError(f"physics.mass_scale must be > 0, got {params.mass_scale}")
    if not 0.0 <= params.restitution <= MAX_RESTITUTION:
        raise ValueError(f"physics.restitution must lie in [0, {MAX_RESTITUTION}], got {params.restitution}")
    for name in ("damping_lin", "damping_ang"):
        if getattr(params, name) < 0:
            raise ValueError(f"physics.{name} must be >= 0, got {getattr(params, name)}")


def _paper_ranges() -> dict[str, tuple[float, float]]:
    # Paper Table "Episode-wise randomized physics parameters"; mu_table is ours (the paper names no range).
    return {
        "mu_obj": (0.2, 1.2),
        "mu_table": (0.3, 1.0),
        "mu_gripper": (0.6, 2.0),
        "mass_scale": (0.6, 1.6),
        "gravity_z": (-11.0, -7.0),
        "restitution": (0.0, 0.2),
        "damping_lin": (0.0, 0.4),
        "damping_ang": (0.0, 0.4),
    }


@dataclass(frozen=True)
class PhysicsRanges:
    """Sampling (and normalization) ranges, one (low, high) pair per parameter: the paper's 8 of PARAM_NAMES, then any
    of EXTRA_NAMES a task needs. Each parameter is drawn uniformly on its phi scale (uniform, or log-uniform where its
    transform is 'log')."""

    bounds: dict[str, tuple[float, float]] = field(default_factory=_paper_ranges)
    """Parameter name -> (low, high). low == high fixes a parameter."""
    transform: dict[str, str] = field(default_factory=dict)
    """Parameter name -> 'identity' (default) or 'log': phi_i of Eq. env_norm_method."""

    def __post_init__(self):
        missing = [n for n in PARAM_NAMES if n not in self.bounds]
        unknown = sorted(set(self.bounds) - set(ALL_NAMES))
        if missing or unknown:
            raise ValueError(
                f"physics ranges need the names {list(PARAM_NAMES)} and may add {list(EXTRA_NAMES)}; "
                f"missing {missing}, unknown {unknown}"
            )
        for name in self.names:
            low, high = self.bounds[name]
            where = f"physics range {name}=({low}, {high})"
            if not (math.isfinite(low) and math.isfinite(high)):
                raise ValueError(f"{where}: bounds must be finite numbers")
            if low > high:
                raise ValueError(f"{where}: min must be <= max")
            if name.startswith("mu_") and low <= 0:
                raise ValueError(f"{where}: friction must be > 0")
            if name == "crush_strength" and low <= 0:
                raise ValueError(f"{where}: crushing strength must be > 0 N")
            if name == "mass_scale" and low <= 0:
                raise ValueError(f"{where}: mass scale must be > 0")
            if name == "restitution" and not (0 <= low and high <= MAX_RESTITUTION):
                raise ValueError(f"{where}: restitution must lie in [0, {MAX_RESTITUTION}]")
            if name.startswith("damping") and low < 0:
                raise ValueError(f"{where}: damping must be >= 0")
        for name, kind in self.transform.items():
            if name not in self.names:
                raise ValueError(f"physics transform for unknown parameter {name!r}; accepted: {list(self.names)}")
            if kind not in ("identity", "log"):
                raise ValueError(f"physics transform {name}={kind!r}: accepted 'identity' or 'log'")
            if kind == "log" and min(abs(v) for v in self.bounds[name]) == 0:
                raise ValueError(f"physics transform {name}='log' needs bounds away from 0, got {self.bounds[name]}")
            if kind == "log" and self.bounds[name][0] * self.bounds[name][1] < 0:
                raise ValueError(f"physics transform {name}='log' needs bounds of one sign, got {self.bounds[name]}")

    @property
    def names(self) -> tuple[str, ...]:
        """The entries of e these ranges define, in order: PARAM_NAMES, then the extra ones present."""
        return PARAM_NAMES + tuple(n for n in EXTRA_NAMES if n in self.bounds)

    def with_bounds(self, **bounds: tuple[float, float]) -> PhysicsRanges:
        merged = dict(self.bounds)
        for name, value in bounds.items():
            if name not in self.names:
                raise ValueError(f"unknown physics parameter {name!r}; accepted names: {list(self.names)}")
            merged[name] = (float(value[0]), float(value[1]))
        return PhysicsRanges(bounds=merged, transform=dict(self.transform))

    def lows(self) -> np.ndarray:
        return np.array([self.bounds[n][0] for n in self.names], dtype=np.float64)

    def highs(self) -> np.ndarray:
        return np.array([self.bounds[n][1] for n in self.names], dtype=np.float64)

    def contains(self, params: PhysicsParams) -> bool:
        x = params.as_array(self.names)
        return bool(np.all(x >= self.lows()) and np.all(x <= self.highs()))


PAPER_RANGES = PhysicsRanges()


def _space_ranges() -> PhysicsRanges:
    # The space family (task card in sim/space.py): Earth to near-microgravity and mass over 25x, both drawn and
    # normalized on a log scale; slippery to grippy objects and tables; contact as bouncy as it stays physical; and
    # the targets' crushing strength (N at nominal density).
    return PhysicsRanges(
        bounds={
            "mu_obj": (0.05, 1.2),
            "mu_table": (0.05, 1.0),
            "mu_gripper": (0.5, 1.0),
            "mass_scale": (0.2, 5.0),
            "gravity_z": (-9.81, -0.1),
            "restitution": (0.0, 0.4),
            "damping_lin": (0.0, 0.4),
            "damping_ang": (0.0, 0.4),
            "crush_strength": (5.0, 15.0),
        },
        transform={"gravity_z": "log", "mass_scale": "log", "crush_strength": "log"},
    )


SPACE_RANGES = _space_ranges()


def sample(rng: np.random.Generator, ranges: PhysicsRanges = PAPER_RANGES) -> PhysicsParams:
    """Draw every parameter independently and uniformly from its range on its phi scale (paper Sec. 7.1; a
    log-transformed parameter log-uniformly, so each decade of gravity is drawn as often)."""
    if not ranges.transform:  # the paper's ranges: one uniform draw per parameter, as always
        return PhysicsParams.from_array(rng.uniform(ranges.lows(), ranges.highs()), ranges.names)
    # Uniform on each phi scale; the log of a negative range (gravity) runs the other way, so sort each pair.
    bounds = np.array([sorted(_phi(n, np.array(ranges.bounds[n]), ranges)) for n in ranges.names])
    phi = rng.uniform(bounds[:, 0], bounds[:, 1])
    logs = np.array([ranges.transform.get(n) == "log" for n in ranges.names])
    return PhysicsParams.from_array(np.where(logs, np.sign(ranges.lows()) * np.exp(phi), phi), ranges.names)


def _phi(name: str, values: np.ndarray, ranges: PhysicsRanges) -> np.ndarray:
    if ranges.transform.get(name, "identity") == "log":
        return np.log(np.abs(values))
    return values


def normalize(params: PhysicsParams, ranges: PhysicsRanges = PAPER_RANGES) -> tuple[np.ndarray, np.ndarray]:
    """e of Eq. env_norm_method: 2 (phi(u) - phi(min)) / (phi(max) - phi(min)) - 1, clipped to [-1, 1].

    Returns (e, saturated), one entry per name of `ranges.names`: saturated[i] is True where the raw value fell outside
    the normalization range, so e_i was clipped. A fixed parameter (min == max) maps to 0.
    """
    names = ranges.names
    e = np.zeros(len(names), dtype=np.float64)
    x = params.as_array(names)
    for i, name in enumerate(names):
        lo, hi = ranges.bounds[name]
        if hi == lo:
            continue
        p_lo, p_hi, p_x = _phi(name, np.array([lo, hi, x[i]]), ranges)
        e[i] = 2.0 * (p_x - p_lo) / (p_hi - p_lo) - 1.0
    saturated = np.abs(e) > 1.0 + 1e-12
    return np.clip(e, -1.0, 1.0).astype(np.float32), saturated


def denormalize(e, ranges: PhysicsRanges = PAPER_RANGES) -> PhysicsParams:
    """The physics an e stands for (the inverse of `normalize` inside the ranges; a saturated entry reads as the
    range's edge): what a controller that is told e knows."""
    e = np.clip(np.asarray(e, dtype=np.float64), -1.0, 1.0)
    values = []
    for i, name in enumerate(ranges.names):
        lo, hi = ranges.bounds[name]
        if ranges.transform.get(name, "identity") == "log":
            sign = 1.0 if lo > 0 else -1.0
            p_lo, p_hi = np.log(abs(lo)), np.log(abs(hi))
            values.append(sign * float(np.exp(p_lo + (e[i] + 1.0) / 2.0 * (p_hi - p_lo))))
        else:
            values.append(float(lo + (e[i] + 1.0) / 2.0 * (hi - lo)))
    return PhysicsParams.from_array(values, ranges.names)


def restitution_to_dampratio(restitution: float) -> float:
    """Damping ratio zeta of a linear spring-damper whose coefficient of restitution is
    e = exp(-zeta pi / sqrt(1 - zeta^2)).

    e = 0 maps to critical damping (zeta = 1): no rebound. The continuous-time reference; `apply` uses the measured
    `dampratio_for_restitution`, which differs from it by the discretization of MuJoCo's contacts.
    """
    if restitution <= 0.0:
        return 1.0
    log_e = math.log(restitution)
    return -log_e / math.sqrt(math.pi**2 + log_e**2)


def _drop_rebound(dampratio: float, timeconst: float, timestep: float, solimp: tuple, drop: float = 0.1) -> float:
    """Rebound apex (m) of a box dropped `drop` m onto a plane through one contact pair with these settings."""
    spec = mujoco.MjSpec()
    spec.option.timestep = timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_EULER
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = 10.0
    spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=(1, 1, 0.1), contype=0, conaffinity=0)
    body = spec.worldbody.add_body(pos=(0, 0, 0.02 + drop))
    body.add_freejoint()
    body.add_geom(name="box", type=mujoco.mjtGeom.mjGEOM_BOX, size=(0.02,) * 3, mass=0.1, contype=0, conaffinity=0)
    spec.add_pair(geomname1="box", geomname2="floor", condim=3, solref=(timeconst, dampratio), solimp=solimp)
    model = spec.compile()
    data = mujoco.MjData(model)
    apex, bounced = 0.0, False
    for _ in range(int(2.0 / timestep)):
        mujoco.mj_step(model, data)
        bounced |= data.qvel[2] > 0
        if bounced:
            apex = max(apex, data.qpos[2] - 0.02)
            if data.qvel[2] < 0:
                break
    return apex


@functools.lru_cache(maxsize=8)
def _restitution_calibration(timeconst: float, timestep: float, solimp: tuple) -> tuple[np.ndarray, np.ndarray]:
    """(restitution, damping ratio) pairs measured by dropping a box in MuJoCo (~70 ms, once per process).

    The time-discretized soft contact does not follow the continuous spring-damper formula exactly (at a 2 ms step it
    rebounds up to 30 % off), so the damping ratio that reproduces a restitution is looked up from measurement.
    """
    ratios = np.linspace(0.2, 1.0, 33)
    measured = np.array([math.sqrt(_drop_rebound(z, timeconst, timestep, solimp) / 0.1) for z in ratios])
    measured = np.minimum.accumulate(measured)  # monotone in the damping ratio (drop sub-mm noise near zero)
    return measured[::-1].copy(), ratios[::-1].copy()


def dampratio_for_restitution(restitution: float, timeconst: float, timestep: float, solimp: tuple) -> float:
    """The contact damping ratio at which MuJoCo's contact (these settings) rebounds with `restitution`."""
    if restitution <= 0.0:
        return 1.0
    e, zeta = _restitution_calibration(float(timeconst), float(timestep), tuple(float(v) for v in solimp))
    if restitution > e[-1] + 1e-9:
        raise ValueError(f"physics.restitution {restitution} exceeds {e[-1]:.3f}, the most these contacts reproduce")
    return float(np.interp(restitution, e, zeta))


@dataclass(frozen=True)
class PhysicsHandles:
    """Where the randomized quantities live in one compiled scene, and their nominal (unrandomized) values."""

    object_bodies: np.ndarray
    """Body ids whose mass and damping follow the object parameters (target and distractors)."""
    object_dofs: np.ndarray
    """(n_objects, 6) free-joint dof addresses of those bodies: 3 translational (world frame), 3 rotational (body
    frame)."""
    pair_materials: np.ndarray
    """(n_pairs, 2) material index of each contact pair's geoms: 0 object, 1 table, 2 gripper."""
    bouncy_pairs: np.ndarray
    """(n_pairs,) bool: pairs whose contact damping follows the restitution (the others stay critically damped)."""
    nominal_mass: np.ndarray
    """Nominal mass of each object body."""
    nominal_inertia: np.ndarray
    """(n_objects, 3) nominal principal inertia of each object body."""
    pair_timeconst: np.ndarray
    """(n_pairs,) contact time constant (s) of each pair's solref."""
    pair_solimp: tuple
    """Contact impedance shared by every pair (needed to calibrate restitution)."""


def apply(model: mujoco.MjModel, data: mujoco.MjData, handles: PhysicsHandles, params: PhysicsParams) -> None:
    """Write `params` into `model`, always starting from the nominal values in `handles` (nothing compounds).

    `data` is used as scratch by mj_setConst (it is left at qpos0): call this before setting the episode's state.
    """
    check_params(params)
    # Friction of a pair is the mean of its two bodies' coefficients (PhysX "average", as in SAPIEN), not MuJoCo's
    # default max; explicit contact pairs carry it.
    mu = np.array([params.mu_obj, params.mu_table, params.mu_gripper])
    pair_mu = np.maximum(mu[handles.pair_materials].mean(axis=1), MIN_FRICTION)
    model.pair_friction[:, 0] = pair_mu
    model.pair_friction[:, 1] = pair_mu
    model.pair_solref[:, 0] = handles.pair_timeconst
    model.pair_solref[:, 1] = 1.0
    bouncy = handles.bouncy_pairs
    if bouncy.any():
        timeconst = float(handles.pair_timeconst[bouncy][0])
        model.pair_solref[bouncy, 1] = dampratio_for_restitution(
            params.restitution, timeconst, model.opt.timestep, handles.pair_solimp
        )

    mass = handles.nominal_mass * params.mass_scale
    inertia = handles.nominal_inertia * params.mass_scale
    model.body_mass[handles.object_bodies] = mass
    model.body_inertia[handles.object_bodies] = inertia
    # PhysX-style damping: force = -rate * mass * v, torque = -rate * I * w, so velocity decays as exp(-rate t).
    # The object's body frame is its principal frame (scene.py), so the rotational dofs are principal axes.
    model.dof_damping[handles.object_dofs[:, :3]] = params.damping_lin * mass[:, None]
    model.dof_damping[handles.object_dofs[:, 3:]] = params.damping_ang * inertia
    model.opt.gravity[:] = (0.0, 0.0, params.gravity_z)
    # Mass changed: recompute derived constants (subtree masses, dof_invweight0, actuator_acc0, ...).
    mujoco.mj_setConst(model, data)
