"""The procedural target families: convex shapes sized into `SizeLimits`, each deterministic from (family, seed)."""

from __future__ import annotations

import itertools
import re
from collections.abc import Callable, Sequence

import numpy as np
from scipy.spatial import ConvexHull

from adaptgrasp.sim.objects.target import (
    SizeLimits,
    Target,
    assemble,
    hull,
    min_width_rotation,
    size_violations,
    volume_centroid,
)

FAMILIES: tuple[str, ...] = (
    "box",
    "cylinder",
    "ellipsoid",
    "capsule",
    "tri_prism",
    "hex_prism",
    "morphed_cube",
    "superquadric",
    "disc",
    "slab",
    "rod",
    "small",
    "blob",
)
HELD_OUT_FAMILIES: tuple[str, ...] = ("hex_prism", "superquadric")
FLAT_THIN_FAMILIES: tuple[str, ...] = ("disc", "slab", "rod")
"""Coins and lids, phones and books, pens and cutlery: flatter and thinner than the default size limits allow, each
with its own (FAMILY_LIMITS). Not in TRAIN_FAMILIES until a grammar refit and training with them are measured."""
SMALL_IRREGULAR_FAMILIES: tuple[str, ...] = ("small", "blob")
"""Dice, nuts and erasers (`small`: a box, cylinder or ellipsoid of 1.2-3 cm), and lumpy non-convex things, stones
and fruit and toys, taken as their convex hull as MuJoCo collides them (`blob`). Not in TRAIN_FAMILIES yet either."""
EVERYDAY_FAMILIES: tuple[str, ...] = tuple(
    f for f in FAMILIES if f not in HELD_OUT_FAMILIES)
"""The training families with the flat, thin, small and irregular ones: the candidate distribution of what people
grasp (`--task.object-families`, `grammar fit --families`)."""
TRAIN_FAMILIES: tuple[str, ...] = tuple(
    f for f in FAMILIES if f not in HELD_OUT_FAMILIES + FLAT_THIN_FAMILIES + SMALL_IRREGULAR_FAMILIES)
FAMILY_LIMITS: dict[str, SizeLimits] = {
    # Heights from 6 mm. The oracle pinches far flatter targets from the table (scripted.FLAT_HEIGHT): discs of 2 mm
    # in 100 of 100 episodes (benchmarks/results/pinch_height.json); 6 mm keeps them 2 of the grammar's 3.4 mm voxels.
    "disc": SizeLimits(min_width=0.03, max_width=0.05, max_length=0.05, min_height=0.006, max_height=0.02),
    "slab": SizeLimits(min_width=0.025, max_width=0.05, max_length=0.08, min_height=0.006, max_height=0.02),
    # Lying rods 1-2 cm thick: thinner than the default 2.5 cm grasp width, as tall as they are wide.
    "rod": SizeLimits(min_width=0.01, max_width=0.02, max_length=0.08, min_height=0.01, max_height=0.02),
    "small": SizeLimits(min_width=0.012, max_width=0.025, max_length=0.03, min_height=0.012, max_height=0.03),
}
"""The size limits a family is drawn in when the caller gives the default SizeLimits()."""

# Round shapes: ring segments and latitude rings. Faces of a hull of N points in convex position
# are 2N - 4, so these keep every family under ~400 faces.
_CYLINDER_SEGMENTS = 32
_CAPSULE_SEGMENTS = 24
_CAPSULE_CAP_RINGS = 3
_SPHERE_LONGITUDES = 20
_SPHERE_LATITUDES = 9


def _fit_box(points: np.ndarray, size: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """Scale `points` per axis so their bounding box is exactly `size`; returns (points, scale)."""
    low, high = points.min(axis=0), points.max(axis=0)
    scale = np.asarray(size, dtype=np.float64) / (high - low)
    return (points - low) * scale, scale


def _prism(footprint: np.ndarray, height: float) -> np.ndarray:
    """Points of an upright prism over a 2D footprint, bottom at z = 0."""
    bottom = np.column_stack([footprint, np.zeros(len(footprint))])
    top = np.column_stack([footprint, np.full(len(footprint), height)])
    return np.vstack([bottom, top])


def _signed_power(values: np.ndarray, exponent: float) -> np.ndarray:
    return np.sign(values) * np.abs(values) ** exponent


def _superellipsoid(eps_vertical: float, eps_horizontal: float) -> np.ndarray:
    """Points on a unit superellipsoid on a latitude-longitude grid without poles.

    Leaving out the poles makes the bottom (and top) a flat polygonal facet, so the mesh rests on
    a face, not on a vertex.
    """
    lat = -np.pi / 2 + (np.arange(_SPHERE_LATITUDES) + 0.5) * np.pi / _SPHERE_LATITUDES
    lon = np.arange(_SPHERE_LONGITUDES) * 2 * np.pi / _SPHERE_LONGITUDES
    eta, omega = np.meshgrid(lat, lon, indexing="ij")
    ring = _signed_power(np.cos(eta), eps_vertical)
    x = ring * _signed_power(np.cos(omega), eps_horizontal)
    y = ring * _signed_power(np.sin(omega), eps_horizontal)
    z = _signed_power(np.sin(eta), eps_vertical)
    return np.column_stack([x.ravel(), y.ravel(), z.ravel()])


# ---------------------------------------------------------------------------------------------
# Families. Each builder draws its parameters from `rng` and returns points in the resting pose
# (any translation) whose convex hull is the shape, plus the parameters.


def _uniform(rng: np.random.Generator, low: float, high: float, what: str) -> float:
    if low > high:
        raise ValueError(f"SizeLimits leave no valid {what}: the range [{low:.4g}, {high:.4g}] is empty")
    return float(rng.uniform(low, high))


def _box(rng: np.random.Generator, lim: SizeLimits) -> tuple[np.ndarray, dict]:
    width = _uniform(rng, lim.min_width, lim.max_width, "box width")
    length = _uniform(rng, width, lim.max_length, "box length")
    height = _uniform(rng, lim.min_height, lim.max_height, "box height")
    corners = np.array(list(itertools.product((0.0, 1.0), repeat=3)))
    points, _ = _fit_box(corners, (length, width, height))
    return points, {"length": length, "width": width, "height": height}


def _cylinder(rng: np.random.Generator, lim: SizeLimits) -> tuple[np.ndarray, dict]:
    diameter = _uniform(rng, lim.min_width, lim.max_width, "cylinder diameter")
    height = _uniform(rng, lim.min_height, lim.max_height, "cylinder height")
    # A multiple of 4 segments puts vertices on both axes, so the extents are the diameter.
    angles = np.arange(_CYLINDER_SEGMENTS) * 2 * np.pi / _CYLINDER_SEGMENTS
    points = _prism(np.column_stack([np.cos(angles), np.sin(angles)]) * diameter / 2, height)
    return points, {"radius": diameter / 2, "height": height}


def _ellipsoid_like(
    rng: np.random.Generator, lim: SizeLimits, eps_vertical: float, eps_horizontal: float, what: str
) -> tuple[np.ndarray, np.ndarray]:
    # The vertical axis is the shortest, so the shape rests stably on its flattest side.
    width = _uniform(rng, max(lim.min_width, lim.min_height), lim.max_width, f"{what} width")
    length = _uniform(rng, width, lim.max_length, f"{what} length")
    height = _uniform(rng, lim.min_height, min(lim.max_height, width), f"{what} height")
    return _fit_box(_superellipsoid(eps_vertical, eps_horizontal), (length, width, height))


def _ellipsoid(rng: np.random.Generator, lim: SizeLimits) -> tuple[np.ndarray, dict]:
    points, semi_axes = _ellipsoid_like(rng, lim, 1.0, 1.0, "ellipsoid")
    a, b, c = (float(s) for s in semi_axes)
    return points, {"semi_axis_x": a, "semi_axis_y": b, "semi_axis_z": c}


def _superquadric(rng: np.random.Generator, lim: SizeLimits) -> tuple[np.ndarray, dict]:
    # Exponents <= 1 keep the superquadric convex (and between a box and an ellipsoid).
    eps_vertical = float(rng.uniform(0.3, 1.0))
    eps_horizontal = float(rng.uniform(0.3, 1.0))
    points, semi_axes = _ellipsoid_like(rng, lim, eps_vertical, eps_horizontal, "superquadric")
    a, b, c = (float(s) for s in semi_axes)
    return points, {
        "semi_axis_x": a,
        "semi_axis_y": b,
        "semi_axis_z": c,
        "eps_vertical": eps_vertical,
        "eps_horizontal": eps_horizontal,
    }


def _capsule(rng: np.random.Generator, lim: SizeLimits) -> tuple[np.ndarray, dict]:
    """A capsule lying on its side, axis along x, resting on a flat strip of its polygonal side."""
    # Ring vertices sit half a segment off the vertical, so a flat facet faces down and the
    # width and height of the mesh are 2 r cos(pi / segments).
    flat = np.cos(np.pi / _CAPSULE_SEGMENTS)
    diameter = _uniform(
        rng, max(lim.min_width, lim.min_height), min(lim.max_width, lim.max_height), "capsule diameter"
    )
    radius = diameter / (2 * flat)
    length = _uniform(rng, min(1.25 * diameter, lim.max_length), lim.max_length, "capsule length")
    half_cylinder = length / 2 - radius  # >= 0: length >= 1.25 * diameter > 2 * radius
    phi = (np.arange(_CAPSULE_SEGMENTS) + 0.5) * 2 * np.pi / _CAPSULE_SEGMENTS - np.pi / 2
    latitudes = np.arange(_CAPSULE_CAP_RINGS) * (np.pi / 2) / _CAPSULE_CAP_RINGS
    points = [np.array([[-length / 2, 0, 0], [length / 2, 0, 0]])]  # the two cap tips
    for side in (-1.0, 1.0):
        for latitude in latitudes:
            ring_radius = radius * np.cos(latitude)
            x = side * (half_cylinder + radius * np.sin(latitude))
            ring = np.column_stack([np.full_like(phi, x), ring_radius * np.cos(phi), ring_radius * np.sin(phi)])
            points.append(ring)
    return np.vstack(points), {"radius": float(radius), "length": length}


def _tri_prism(rng: np.random.Generator, lim: SizeLimits) -> tuple[np.ndarray, dict]:
    """An upright triangular prism: triangle face down, so all side faces are vertical.

    The triangle's longest side lies along x; its altitude onto that side (the y extent) is then
    the triangle's minimum width, so the grasp width is honest. A longest side of length L with
    altitude W needs L >= 2 W / sqrt(3), and the apex x must keep both other sides <= L.
    """
    width = _uniform(rng, lim.min_width, min(lim.max_width, np.sqrt(3) / 2 * lim.max_length), "tri_prism width")
    length = _uniform(rng, 2 * width / np.sqrt(3), lim.max_length, "tri_prism length")
    height = _uniform(rng, lim.min_height, lim.max_height, "tri_prism height")
    reach = np.sqrt(length**2 - width**2)
    apex = _uniform(rng, length - reach, reach, "tri_prism apex")
    footprint = np.array([[0.0, 0.0], [length, 0.0], [apex, width]])
    return _prism(footprint, height), {"length": length, "width": width, "height": height, "apex_x": apex}


def _hex_prism(rng: np.random.Generator, lim: SizeLimits) -> tuple[np.ndarray, dict]:
    """An upright, slightly irregular hexagonal prism (jittered corner angles and radii)."""
    angles = np.arange(6) * np.pi / 3 + rng.uniform(-1.0, 1.0, 6) * np.deg2rad(4.0)
    radii = 1.0 + rng.uniform(-0.06, 0.06, 6)
    footprint = radii[:, None] * np.column_stack([np.cos(angles), np.sin(angles)])
    footprint = footprint @ min_width_rotation(footprint).T
    unit_length, unit_width = np.ptp(footprint, axis=0)
    max_width = min(lim.max_width, lim.max_length * unit_width / unit_length)
    width = _uniform(rng, lim.min_width, max_width, "hex_prism width")
    height = _uniform(rng, lim.min_height, lim.max_height, "hex_prism height")
    footprint = footprint * (width / unit_width)
    params = {"length": float(unit_length * width / unit_width), "width": width, "height": height}
    return _prism(footprint, height), params


def _morphed_cube(rng: np.random.Generator, lim: SizeLimits) -> tuple[np.ndarray, dict]:
    """A cube with perturbed corners, a tapered and sheared top and a non-flat top face.

    The bottom corners stay at z = 0, so it rests on a flat quadrilateral; the perturbations are
    small enough (<= 0.12 of a side) that the centre of mass stays well inside it.
    """
    width = _uniform(rng, lim.min_width, lim.max_width, "morphed_cube width")
    length = _uniform(rng, width, lim.max_length, "morphed_cube length")
    height = _uniform(rng, lim.min_height, lim.max_height, "morphed_cube height")
    taper = float(rng.uniform(0.7, 1.0))
    shear = rng.uniform(-0.12, 0.12, 2)
    square = np.array([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]])
    bottom = square + rng.uniform(-0.12, 0.12, (4, 2))
    top_xy = square * taper + shear + rng.uniform(-0.08, 0.08, (4, 2))
    top_z = 1.0 - rng.uniform(0.0, 0.15, 4)
    corners = np.vstack([np.column_stack([bottom, np.zeros(4)]), np.column_stack([top_xy, top_z])])
    # Turn the narrowest direction onto y before stretching, so the y extent is the grasp width.
    corners[:, :2] = corners[:, :2] @ min_width_rotation(corners[:, :2]).T
    points, _ = _fit_box(corners, (length, width, height))
    params = {
        "length": length,
        "width": width,
        "height": height,
        "taper": taper,
        "shear_x": float(shear[0]),
        "shear_y": float(shear[1]),
    }
    return points, params


def _small(rng: np.random.Generator, lim: SizeLimits) -> tuple[np.ndarray, dict]:
    """A box, an upright cylinder or an ellipsoid (its parameters say which), drawn in `small`'s limits."""
    return (_box, _cylinder, _ellipsoid)[int(rng.integers(3))](rng, lim)


_BLOB_LOBES = (2, 4)
"""Lobes per blob (inclusive)."""
_BLOB_POINTS = 40
"""Surface points sampled per lobe; the hull keeps ~50-60 of them."""
_BLOB_BASES = (0.2, 0.3, 0.4, 0.5)
"""Shares of the height cut flat at the bottom, tried in turn until the centre of mass stands over the cut: a blob
rests on a face rather than rolling off a vertex (a higher cut gives a wider base)."""


_BLOB_DRAWS = 20
"""Lobe draws tried before giving up (a generator bug, not a user error)."""


def _stands(points: np.ndarray) -> bool:
    """Whether the hull's centre of mass lies over its lowest face, with 2 % of the base's size to spare."""
    vertices, faces = hull(points)
    _, centroid = volume_centroid(vertices, faces)
    base = vertices[np.isclose(vertices[:, 2], vertices[:, 2].min(), atol=1e-9)][:, :2]
    if len(base) < 3:
        return False
    edges = ConvexHull(base).equations  # outward normals n and offsets b: inside where n . x + b <= 0
    margin = 0.02 * float(np.ptp(base, axis=0).min())
    return bool((edges[:, :2] @ centroid[:2] + edges[:, 2] <= -margin).all())


def _blob(rng: np.random.Generator, lim: SizeLimits) -> tuple[np.ndarray, dict]:
    """A lumpy shape: 2-4 overlapping ellipsoidal lobes of random size and placement, taken as their convex hull
    (how MuJoCo collides a non-convex mesh), cut flat at the bottom, in the default size limits."""
    width = _uniform(rng, lim.min_width, lim.max_width, "blob width")
    length = _uniform(rng, width, lim.max_length, "blob length")
    height = _uniform(rng, lim.min_height, lim.max_height, "blob height")
    for _ in range(_BLOB_DRAWS):  # a draw whose every cut leaves it toppling is drawn again (none in 300 seeds)
        lobes = int(rng.integers(_BLOB_LOBES[0], _BLOB_LOBES[1] + 1))
        clouds = []
        for _ in range(lobes):
            direction = rng.normal(size=(_BLOB_POINTS, 3))
            direction /= np.linalg.norm(direction, axis=1, keepdims=True)
            clouds.append(direction * rng.uniform(0.3, 0.7, 3) + rng.uniform(-0.5, 0.5, 3) * [1.0, 1.0, 0.6])
        cloud = np.vstack(clouds)
        cloud[:, :2] = cloud[:, :2] @ min_width_rotation(cloud[:, :2]).T  # the grasp width along y
        low, high = cloud[:, 2].min(), cloud[:, 2].max()
        for base in _BLOB_BASES:
            points = cloud.copy()
            points[:, 2] = np.maximum(points[:, 2], low + base * (high - low))
            points, _ = _fit_box(points, (length, width, height))
            if _stands(points):
                return points, {"lobes": float(lobes), "base": base, "length": length, "width": width,
                                "height": height}
    raise RuntimeError(f"no blob of {_BLOB_DRAWS} draws stands on its base (size limits {lim})")


_BUILDERS: dict[str, Callable[[np.random.Generator, SizeLimits], tuple[np.ndarray, dict]]] = {
    "box": _box,
    "cylinder": _cylinder,
    "ellipsoid": _ellipsoid,
    "capsule": _capsule,
    "tri_prism": _tri_prism,
    "hex_prism": _hex_prism,
    "morphed_cube": _morphed_cube,
    "superquadric": _superquadric,
    "disc": _cylinder,
    "slab": _box,
    "rod": _capsule,
    "small": _small,
    "blob": _blob,
}


def _accepted() -> str:
    return ", ".join(FAMILIES)


def _check_family(family: str) -> None:
    if family not in FAMILIES:
        raise ValueError(f"unknown target family {family!r}; accepted families: {_accepted()}")


def make_target(family: str, seed: int, limits: SizeLimits = SizeLimits()) -> Target:
    """The target of `family` drawn with `seed`: bit-identical for the same (family, seed, limits)."""
    _check_family(family)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"target seed must be a non-negative integer, got {seed!r}")
    seed = int(seed)
    if limits == SizeLimits():
        limits = FAMILY_LIMITS.get(family, limits)
    rng = np.random.default_rng([FAMILIES.index(family), seed])
    mass = float(rng.uniform(*limits.mass_range))
    points, params = _BUILDERS[family](rng, limits)
    target = assemble(f"{family}/{seed}", family, seed, params, *hull(points), mass)
    violations = size_violations(target.extents, limits)
    if violations:  # a generator bug, not a user error
        raise RuntimeError(f"{target.id} breaks its size limits: {'; '.join(violations)}")
    return target


def target_from_id(target_id: str, limits: SizeLimits = SizeLimits()) -> Target:
    """Rebuild a procedural target from its id, e.g. 'box/3' -> make_target('box', 3)."""
    family, slash, seed_text = target_id.partition("/")
    if not slash or not family or not seed_text:
        raise ValueError(
            f"malformed target id {target_id!r}: expected '<family>/<seed>' such as 'box/3'; "
            f"accepted families: {_accepted()}"
        )
    if family == "mesh":
        raise ValueError(
            f"target id {target_id!r} names a user mesh, which cannot be rebuilt from its id; "
            f"load it with target_from_mesh_file or load_mesh_folder (procedural families: {_accepted()})"
        )
    if family not in FAMILIES:
        raise ValueError(f"unknown family {family!r} in target id {target_id!r}; accepted families: {_accepted()}")
    if not re.fullmatch(r"[0-9]+", seed_text):
        raise ValueError(
            f"bad seed {seed_text!r} in target id {target_id!r}: it must be a non-negative integer "
            f"('<family>/<seed>'; accepted families: {_accepted()})"
        )
    return make_target(family, int(seed_text), limits)


def sample_target_ids(
    rng: np.random.Generator,
    n: int,
    families: Sequence[str] = TRAIN_FAMILIES,
    seeds: Sequence[int] = range(10_000),
) -> list[str]:
    """`n` target ids drawn uniformly, with replacement: family from `families`, seed from `seeds`."""
    for family in families:
        _check_family(family)
    if not families or not len(seeds):
        raise ValueError("sample_target_ids needs at least one family and one seed")
    family_index = rng.integers(len(families), size=n)
    seed_index = rng.integers(len(seeds), size=n)
    return [f"{families[f]}/{int(seeds[s])}" for f, s in zip(family_index, seed_index)]


