"""Procedural parallel-jaw gripper morphologies and their descriptors x_G.

A gripper is deterministic from its integer id. Ids below HELD_OUT_FIRST_ID form the training pool; ids from
HELD_OUT_FIRST_ID on are held-out morphologies drawn from the same distribution with disjoint seeds.

Gripper frame (all geometry below): origin at the tool centre point (TCP), midway between the finger pads and
`TIP_BELOW_TCP` above the fingertips; y is the closing axis; z points up, from fingertips to palm.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

HELD_OUT_FIRST_ID = 100_000
TIP_BELOW_TCP = 0.01
"""Fingertips end this far below the TCP (m), so a TCP at the object's centre grips above the table."""


@dataclass(frozen=True)
class GripperRanges:
    """Sampling ranges of the morphology parameters; each is (low, high) in SI units."""

    finger_length: tuple[float, float] = (0.050, 0.080)
    """Length of a finger below the palm (m)."""
    finger_width: tuple[float, float] = (0.015, 0.030)
    """Finger extent across the closing axis (m): the pad width."""
    finger_thickness: tuple[float, float] = (0.006, 0.014)
    """Finger extent along the closing axis (m)."""
    max_aperture: tuple[float, float] = (0.100, 0.130)
    """Gap between the pads when fully open (m); exceeds the widest target footprint at any yaw (~0.094 m)."""
    palm_depth: tuple[float, float] = (0.030, 0.050)
    """Palm extent across the closing axis (m)."""
    grip_force: tuple[float, float] = (2.5, 5.0)
    """Force limit of each finger actuator (N): what makes heavy, slippery objects need a gentle lift."""

    def __post_init__(self):
        for name in PARAM_NAMES:
            low, high = getattr(self, name)
            if not (math.isfinite(low) and math.isfinite(high)) or low <= 0 or low > high:
                raise ValueError(f"gripper range {name}=({low}, {high}): need 0 < min <= max, finite")

    def with_grip_force_scaled(self, scale: float) -> GripperRanges:
        """These ranges with the force limit's scaled at both ends: every gripper id keeps its draw within the range,
        so its force scales by `scale` and its other parameters and normalized descriptor stay the same."""
        return dataclasses.replace(self, grip_force=tuple(scale * f for f in self.grip_force))


PARAM_NAMES: tuple[str, ...] = (
    "finger_length",
    "finger_width",
    "finger_thickness",
    "max_aperture",
    "palm_depth",
    "grip_force",
)
PALM_HEIGHT = 0.02
"""Palm thickness along z (m); fixed, it does not touch the target in a normal grasp."""


@dataclass(frozen=True)
class Gripper:
    """One parallel-jaw morphology."""

    id: int
    finger_length: float
    finger_width: float
    finger_thickness: float
    max_aperture: float
    palm_depth: float
    grip_force: float
    ranges: GripperRanges = GripperRanges()

    @property
    def held_out(self) -> bool:
        return self.id >= HELD_OUT_FIRST_ID

    @property
    def palm_width(self) -> float:
        return self.max_aperture + 2 * self.finger_thickness

    def params(self) -> dict[str, float]:
        return {n: float(getattr(self, n)) for n in PARAM_NAMES}

    def normalized(self) -> np.ndarray:
        """The descriptor's parameter part: each parameter mapped affinely from its range to [-1, 1]."""
        out = np.zeros(len(PARAM_NAMES), dtype=np.float32)
        for i, name in enumerate(PARAM_NAMES):
            lo, hi = getattr(self.ranges, name)
            out[i] = 0.0 if hi == lo else 2 * (getattr(self, name) - lo) / (hi - lo) - 1
        return out

    def boxes_open(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """(centre, half-size) of every collision box in the gripper frame with the fingers fully open."""
        finger_z = self.finger_length / 2 - TIP_BELOW_TCP
        finger_half = np.array([self.finger_width / 2, self.finger_thickness / 2, self.finger_length / 2])
        y = self.max_aperture / 2 + self.finger_thickness / 2
        palm_z = self.finger_length - TIP_BELOW_TCP + PALM_HEIGHT / 2
        palm_half = np.array([self.palm_depth / 2, self.palm_width / 2, PALM_HEIGHT / 2])
        return [
            (np.array([0.0, y, finger_z]), finger_half),
            (np.array([0.0, -y, finger_z]), finger_half),
            (np.array([0.0, 0.0, palm_z]), palm_half),
        ]

    def voxels(self, resolution: int = 32, extent: float = 0.18) -> np.ndarray:
        """Occupancy grid (resolution^3, bool) of the open gripper in a cube of side `extent` centred on the TCP.

        Axis order (x, y, z); voxel centres at -extent/2 + (i + 0.5) * extent / resolution.
        """
        if resolution < 2:
            raise ValueError(f"voxel resolution must be >= 2, got {resolution}")
        centres = -extent / 2 + (np.arange(resolution) + 0.5) * extent / resolution
        x, y, z = np.meshgrid(centres, centres, centres, indexing="ij")
        occupied = np.zeros((resolution,) * 3, dtype=bool)
        for centre, half in self.boxes_open():
            occupied |= (
                (np.abs(x - centre[0]) <= half[0]) & (np.abs(y - centre[1]) <= half[1])
                & (np.abs(z - centre[2]) <= half[2])
            )
        return occupied

    def descriptor(self, resolution: int = 32) -> dict[str, np.ndarray]:
        """x_G: the normalized parameter vector and the voxel grid of the open geometry."""
        return {"params": self.normalized(), "voxels": self.voxels(resolution)}


def make_gripper(gripper_id: int, ranges: GripperRanges = GripperRanges()) -> Gripper:
    """The morphology with this id; the same id always gives the same gripper."""
    if isinstance(gripper_id, bool) or not isinstance(gripper_id, (int, np.integer)) or gripper_id < 0:
        raise ValueError(f"gripper id must be an integer >= 0, got {gripper_id!r}")
    rng = np.random.default_rng([0x6A1F, int(gripper_id)])
    values = {name: float(rng.uniform(*getattr(ranges, name))) for name in PARAM_NAMES}
    return Gripper(id=int(gripper_id), ranges=ranges, **values)


def training_ids(n: int) -> list[int]:
    """The first n training morphologies."""
    if not 1 <= n <= HELD_OUT_FIRST_ID:
        raise ValueError(f"number of training grippers must lie in [1, {HELD_OUT_FIRST_ID}], got {n}")
    return list(range(n))


def held_out_ids(n: int) -> list[int]:
    """The first n held-out morphologies (never in any training pool)."""
    if n < 1:
        raise ValueError(f"number of held-out grippers must be >= 1, got {n}")
    return list(range(HELD_OUT_FIRST_ID, HELD_OUT_FIRST_ID + n))


def generate_gripper_set(out_dir, n: int, held_out: bool = False, resolution: int = 32, progress: bool = True) -> dict:
    """Write n morphologies (training ids 0.., or held-out ids) with their descriptors to out_dir.

    manifest.json lists each gripper's id and parameters; descriptors.npz holds `params` (n, 6) normalized and
    `voxels` (n, r, r, r) bool packed with np.packbits along the last axis. Refuses to overwrite a different set;
    rerunning with the same arguments is a no-op.
    """
    from tqdm import tqdm

    from adaptgrasp.files import close_set, open_set, write_atomic

    if not isinstance(n, int) or not 1 <= n <= HELD_OUT_FIRST_ID:
        raise ValueError(f"n must be an integer in [1, {HELD_OUT_FIRST_ID}], got {n!r}")
    if not isinstance(resolution, int) or not 2 <= resolution <= 128:
        raise ValueError(f"resolution must be an integer in [2, 128], got {resolution!r}")
    ids = held_out_ids(n) if held_out else training_ids(n)
    header = {"format_version": 1, "n": n, "held_out": held_out, "resolution": resolution,
              "ranges": {k: list(getattr(GripperRanges(), k)) for k in PARAM_NAMES}}
    existing = open_set(out_dir, header, "gripper set")
    if existing is not None:
        return existing
    grippers = [make_gripper(i) for i in tqdm(ids, disable=not progress, desc="grippers", unit="gripper")]
    params = np.stack([g.normalized() for g in grippers])
    voxels = np.stack([np.packbits(g.voxels(resolution), axis=-1) for g in grippers])
    write_atomic(f"{out_dir}/descriptors.npz",
                 lambda f: np.savez_compressed(f, ids=np.array(ids), params=params, voxels=voxels), "wb")
    return close_set(out_dir, {**header, "grippers": [{"id": g.id, **g.params()} for g in grippers]})
