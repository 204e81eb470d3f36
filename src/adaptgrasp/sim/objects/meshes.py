"""User meshes (OBJ/STL) as targets: laid on a stable face, aligned, scaled into the size limits."""

from __future__ import annotations

import os
import warnings
import zlib
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial import QhullError

from adaptgrasp.sim.objects.target import (
    SizeLimits,
    Target,
    assemble,
    hull,
    min_width_rotation,
    rotation_onto,
    size_violations,
    unit_normals,
    volume_centroid,
)

_MESH_SUFFIXES = (".obj", ".stl")
MESH_STREAM = 8
"""First word of a user mesh's mass draw: the number of procedural families when meshes were added, fixed so that
adding a family never moves a mesh's mass."""

# ---------------------------------------------------------------------------------------------
# User meshes


def _resting_rotation(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Rotation putting a convex mesh (centroid at the origin) on a stable face, face down.

    The file's own orientation is kept (up to levelling) when its flattest downward facet is
    within 1 degree of horizontal and the centroid lies above it. Otherwise the mesh rests on
    the facet whose plane is nearest the centroid: the foot of the perpendicular from an interior
    point to the nearest facet plane always lies inside that facet, so the pose is stable.
    """
    normals = unit_normals(vertices, faces)
    tri = vertices[faces]
    heights = np.einsum("ij,ij->i", normals, tri[:, 0])  # distance of each face plane from the centroid
    flattest = int(np.argmin(normals[:, 2]))
    if normals[flattest, 2] < -np.cos(np.deg2rad(1.0)) and _centroid_above(flattest, normals, heights, tri):
        chosen = flattest
    else:
        chosen = int(np.argmin(heights))
    return rotation_onto(normals[chosen], np.array([0.0, 0.0, -1.0]))


def _centroid_above(face: int, normals: np.ndarray, heights: np.ndarray, tri: np.ndarray) -> bool:
    """Whether the origin projects, along the face normal, into the facet (coplanar faces) of `face`."""
    normal = normals[face]
    scale = np.abs(tri).max()
    coplanar = (normals @ normal > 1 - 1e-9) & (np.abs(heights - heights[face]) < 1e-9 * scale)
    foot = heights[face] * normal
    corners = tri[coplanar]
    edges = np.roll(corners, -1, axis=1) - corners
    sides = np.einsum("ijk,k->ij", np.cross(edges, foot - corners), normal)
    return bool((sides >= -1e-12 * scale**2).all(axis=1).any())


def _fit_scale(extents: np.ndarray, limits: SizeLimits) -> tuple[float, list[str]]:
    """Uniform scale for a mesh with (length, width, height) `extents`: 1 if it already fits.

    When no single scale meets every bound, the upper bounds win (the target must fit the
    grippers) and the violated lower bounds are returned.
    """
    length, width, height = extents
    low = max(limits.min_width / width, limits.min_height / height)
    high = min(limits.max_width / width, limits.max_length / length, limits.max_height / height)
    if low <= high:
        return float(np.clip(1.0, low, high)), []
    return float(high), size_violations(tuple(extents * high), limits)


def target_from_mesh_file(path: str | os.PathLike, limits: SizeLimits = SizeLimits(), seed: int = 0) -> Target:
    """A target from an OBJ or STL file.

    The target is the convex hull of the file's mesh (MuJoCo collides with the hull anyway), so
    open or non-convex meshes are accepted with a warning. It is centred at the hull's centroid,
    laid on a stable face (see `_resting_rotation`: the file's z-up is kept when it rests flat
    and stably), turned about z so its narrowest horizontal direction is y, and scaled uniformly
    into `limits` (scale 1 when it already fits; when no uniform scale fits every bound, the upper
    bounds are met and a warning names the violated lower bounds). Its nominal mass is drawn from
    `limits.mass_range` with a generator seeded by (seed, file stem).

    params records the mapping: object_vertex = scale * rotation @ (file_vertex - file_centroid).
    Raises ValueError, naming the file, when it is missing, not .obj/.stl, unreadable, holds no
    triangles, has NaN/infinite coordinates, or is degenerate (zero volume).
    """
    path = Path(path)

    def fail(reason: str) -> ValueError:
        return ValueError(f"cannot use mesh file {path}: {reason}")

    if path.suffix.lower() not in _MESH_SUFFIXES:
        raise fail(f"unsupported format {path.suffix!r} (expected .obj or .stl)")
    if not path.is_file():
        raise fail("no such file")
    try:  # process=False: trimesh would otherwise quietly drop NaN vertices
        raw = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types for malformed files
        raise fail(f"unreadable ({type(exc).__name__}: {exc})") from exc
    vertices = np.asarray(getattr(raw, "vertices", np.zeros((0, 3))), dtype=np.float64)
    faces = np.asarray(getattr(raw, "faces", np.zeros((0, 3))), dtype=np.int64)
    if len(faces) == 0:
        raise fail("contains no triangles (empty, or not a mesh)")
    if not np.isfinite(vertices).all():
        raise fail("has NaN or infinite vertex coordinates")
    mesh = trimesh.Trimesh(vertices, faces)  # merges duplicate vertices (STL) for the checks below
    try:
        hull_vertices, hull_faces = hull(mesh.vertices[np.unique(mesh.faces)])
    except QhullError as exc:
        raise fail("degenerate: its vertices are coplanar or collinear (zero volume)") from exc
    hull_volume, centroid = volume_centroid(hull_vertices, hull_faces)
    if hull_volume <= 1e-9 * np.ptp(hull_vertices, axis=0).max() ** 3:
        raise fail("degenerate: zero volume")
    if not mesh.is_watertight:
        warnings.warn(f"mesh file {path} is not watertight; using its convex hull", stacklevel=2)
    elif abs(mesh.volume) < 0.98 * hull_volume:
        warnings.warn(
            f"mesh file {path} is not convex (volume {abs(mesh.volume):.3g} vs hull {hull_volume:.3g}); "
            "using its convex hull, which is also what MuJoCo collides with",
            stacklevel=2,
        )

    centred = hull_vertices - centroid
    rotation = _resting_rotation(centred, hull_faces)
    rested = centred @ rotation.T
    yaw = np.eye(3)
    yaw[:2, :2] = min_width_rotation(rested[:, :2])
    rotation = yaw @ rotation
    oriented = centred @ rotation.T
    scale, violations = _fit_scale(np.ptp(oriented, axis=0), limits)
    if violations:
        warnings.warn(
            f"mesh file {path}: no uniform scale fits every size limit; scaled by {scale:.4g} to meet "
            f"the upper bounds, leaving {'; '.join(violations)}",
            stacklevel=2,
        )
    rng = np.random.default_rng([MESH_STREAM, seed, zlib.crc32(path.stem.encode())])
    mass = float(rng.uniform(*limits.mass_range))
    params = {"scale": scale, "rotation": rotation.tolist(), "file_centroid": centroid.tolist()}
    return assemble(f"mesh/{path.stem}", "mesh", -1, params, oriented * scale, hull_faces, mass, str(path))


def scan_mesh_folder(folder: str | os.PathLike, limits: SizeLimits = SizeLimits(),
                     strict: bool = False) -> tuple[list[Target], list[dict]]:
    """Targets from every .obj/.stl file (any case) directly in `folder`, sorted by file name, and the files it could
    not use, one {"file", "reason"} each (unreadable, empty, NaN or infinite coordinates, degenerate, or a target id
    another file already gives): a folder of meshes is a dataset, and one broken file does not void it. strict:
    refuse the folder at its first unusable file instead. Refused either way when the folder is missing, holds no
    mesh file, or no usable one."""
    folder = Path(folder)
    if not folder.is_dir():
        raise ValueError(f"mesh folder {folder} does not exist or is not a folder")
    files = sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in _MESH_SUFFIXES)
    if not files:
        raise ValueError(f"mesh folder {folder} holds no .obj or .stl files")
    targets, skipped, by_id = [], [], {}
    for file in files:
        target_id = f"mesh/{file.stem}"
        try:
            if target_id in by_id:
                raise ValueError(f"mesh folder {folder}: {by_id[target_id].name} and {file.name} both give target "
                                 f"id {target_id}")
            targets.append(target_from_mesh_file(file, limits))
            by_id[target_id] = file
        except ValueError as error:
            if strict:
                raise
            skipped.append({"file": file.name, "reason": str(error).removeprefix(f"cannot use mesh file {file}: ")})
    if not targets:
        reasons = "; ".join(f"{s['file']}: {s['reason']}" for s in skipped[:3])
        raise ValueError(f"mesh folder {folder} holds no usable mesh ({len(skipped)} skipped: {reasons})")
    return targets, skipped


def load_mesh_folder(folder: str | os.PathLike, limits: SizeLimits = SizeLimits()) -> list[Target]:
    """Targets from every .obj/.stl file directly in `folder`, sorted by file name; any unusable file is refused
    (`scan_mesh_folder` skips them instead)."""
    return scan_mesh_folder(folder, limits, strict=True)[0]
