"""What a target is: a convex, watertight mesh in its resting pose with its physical properties, the size limits it
must fit, and the geometry that puts a shape into that form (shared by the procedural families and user meshes)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull

_SIZE_TOL = 1e-12  # metres; absorbs float rounding of the extents, far below any physical scale


@dataclass(frozen=True)
class SizeLimits:
    """Graspable size range of a target, measured on its object-frame bounding box."""

    min_width: float = 0.025
    """Lower bound of the smallest horizontal extent (the grasp width, along y), metres."""
    max_width: float = 0.050
    """Upper bound of the grasp width, metres: every target must fit in every gripper's aperture."""
    max_length: float = 0.080
    """Upper bound of the largest horizontal extent (along x), metres."""
    min_height: float = 0.030
    """Lower bound of the vertical extent, metres."""
    max_height: float = 0.080
    """Upper bound of the vertical extent, metres."""
    mass_range: tuple[float, float] = (0.04, 0.16)
    """Range (kg) from which each target's nominal mass is drawn uniformly; its density is mass / volume.

    Drawing the mass (not the density) keeps the object-to-object mass spread narrow (4x instead of ~30x for a
    fixed density range over these volumes), so the grip budget 2 mu F >= m (|g| + a) is decided by the physics
    context e and the gripper, which is what makes e matter in the benchmark."""

    def __post_init__(self) -> None:
        if not 0 < self.min_width <= self.max_width <= self.max_length:
            raise ValueError(f"SizeLimits need 0 < min_width <= max_width <= max_length, got {self}")
        if not 0 < self.min_height <= self.max_height:
            raise ValueError(f"SizeLimits need 0 < min_height <= max_height, got {self}")
        low, high = self.mass_range
        if not 0 < low <= high:
            raise ValueError(f"SizeLimits need 0 < mass_range[0] <= mass_range[1], got {self}")


@dataclass(frozen=True, eq=False)  # eq=False: field-wise == on arrays is ambiguous; compare fields
class Target:
    """One grasp target: a convex mesh in its object frame plus its physical properties."""

    id: str
    """'family/seed' (e.g. 'box/3'); 'mesh/<file stem>' for user meshes."""
    family: str
    """One of FAMILIES, or 'mesh' for user meshes."""
    seed: int
    """Generator seed; -1 for user meshes."""
    params: dict
    """The family's shape parameters (JSON-serialisable), in metres where they are lengths."""
    vertices: np.ndarray
    """(N, 3) float64 object-frame vertices (origin at the centroid, z up, resting pose), read-only."""
    faces: np.ndarray
    """(M, 3) int32 vertex indices, counter-clockwise seen from outside; watertight; read-only."""
    density: float
    """kg/m^3."""
    volume: float
    """Mesh volume, m^3."""
    nominal_mass: float
    """Drawn from SizeLimits.mass_range, kg (= density * volume)."""
    extents: tuple[float, float, float]
    """Axis-aligned bounding-box sizes (x, y, z) in the object frame, metres."""
    rest_height: float
    """Height of the origin (centre of mass) above the table when resting: -min(vertices[:, 2])."""
    source: str | None = None
    """Path of the user mesh file it came from, if any."""

    def manifest_entry(self) -> dict:
        """JSON-serialisable summary of the target (everything but the mesh arrays)."""
        entry = {
            "id": self.id,
            "family": self.family,
            "seed": self.seed,
            "params": self.params,
            "volume": self.volume,
            "nominal_mass": self.nominal_mass,
            "density": self.density,
            "extents": list(self.extents),
            "rest_height": self.rest_height,
            "n_vertices": len(self.vertices),
            "n_faces": len(self.faces),
        }
        if self.source is not None:
            entry["source"] = self.source
        return entry


# ---------------------------------------------------------------------------------------------
# Geometry helpers


def hull(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Convex hull of `points` as (vertices, faces): hull vertices only, faces wound outward."""
    hull = ConvexHull(points)
    used, faces = np.unique(hull.simplices, return_inverse=True)
    faces = faces.reshape(-1, 3).astype(np.int32)
    vertices = np.ascontiguousarray(points[used], dtype=np.float64)
    tri = vertices[faces]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    inward = np.einsum("ij,ij->i", normals, hull.equations[:, :3]) < 0  # qhull's normals point out
    faces[inward] = faces[inward][:, ::-1]
    return vertices, faces


def volume_centroid(vertices: np.ndarray, faces: np.ndarray) -> tuple[float, np.ndarray]:
    """Volume and volume centroid of a closed, outward-wound triangle mesh."""
    reference = vertices.mean(axis=0)  # tetrahedra fanned from a nearby point: less cancellation
    tri = vertices[faces] - reference
    six_volumes = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2]))
    volume = six_volumes.sum() / 6.0
    centroid = (six_volumes[:, None] * tri.sum(axis=1)).sum(axis=0) / (24.0 * volume)
    return float(volume), centroid + reference


def unit_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    tri = vertices[faces]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    return normals / np.linalg.norm(normals, axis=1, keepdims=True)


def min_width_rotation(xy: np.ndarray) -> np.ndarray:
    """2x2 rotation that puts the narrowest direction of a 2D point set along y.

    The minimum width of a convex polygon is attained perpendicular to one of its edges.
    """
    ring = xy[ConvexHull(xy).vertices]
    edges = np.roll(ring, -1, axis=0) - ring
    normals = np.column_stack([-edges[:, 1], edges[:, 0]]) / np.linalg.norm(edges, axis=1)[:, None]
    widths = np.ptp(ring @ normals.T, axis=0)
    nx, ny = normals[np.argmin(widths)]
    return np.array([[ny, -nx], [nx, ny]])


def rotation_onto(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Smallest rotation taking unit vector a onto unit vector b."""
    axis = np.cross(a, b)
    sin, cos = np.linalg.norm(axis), float(a @ b)
    if sin < 1e-12:
        if cos > 0:
            return np.eye(3)
        # Antiparallel: half a turn about any axis perpendicular to a.
        perpendicular = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        perpendicular /= np.linalg.norm(perpendicular)
        return 2 * np.outer(perpendicular, perpendicular) - np.eye(3)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]]) / sin
    return np.eye(3) + sin * k + (1 - cos) * (k @ k)


# ---------------------------------------------------------------------------------------------
# Targets


def assemble(
    target_id: str,
    family: str,
    seed: int,
    params: dict,
    vertices: np.ndarray,
    faces: np.ndarray,
    mass: float,
    source: str | None = None,
) -> Target:
    """Centre a closed outward mesh at its centroid and wrap it with its physical properties."""
    volume, centroid = volume_centroid(vertices, faces)
    density = mass / volume
    vertices = vertices - centroid
    vertices.flags.writeable = False
    faces = np.ascontiguousarray(faces, dtype=np.int32)
    faces.flags.writeable = False
    extents = np.ptp(vertices, axis=0)
    return Target(
        id=target_id,
        family=family,
        seed=seed,
        params=params,
        vertices=vertices,
        faces=faces,
        density=density,
        volume=volume,
        nominal_mass=mass,
        extents=(float(extents[0]), float(extents[1]), float(extents[2])),
        rest_height=float(-vertices[:, 2].min()),
        source=source,
    )


def size_violations(extents: Sequence[float], limits: SizeLimits) -> list[str]:
    length, width, height = max(extents[:2]), min(extents[:2]), extents[2]
    checks = [
        (width >= limits.min_width - _SIZE_TOL, f"width {width:.4g} < min_width {limits.min_width}"),
        (width <= limits.max_width + _SIZE_TOL, f"width {width:.4g} > max_width {limits.max_width}"),
        (length <= limits.max_length + _SIZE_TOL, f"length {length:.4g} > max_length {limits.max_length}"),
        (height >= limits.min_height - _SIZE_TOL, f"height {height:.4g} < min_height {limits.min_height}"),
        (height <= limits.max_height + _SIZE_TOL, f"height {height:.4g} > max_height {limits.max_height}"),
    ]
    return [message for ok, message in checks if not ok]


