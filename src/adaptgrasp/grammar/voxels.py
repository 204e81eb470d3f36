"""The target input x_T (SPEC section 5): an occupancy voxel grid of the target plus its nominal physical parameters.

Two ways to build the grid, one convention:

* **perceived** (the default, true to single-shot exteroception): the snapshot's masked depth pixels are
  back-projected to world points (`backproject`) and voxelized (`perceived_voxels`);
* **privileged** (ablation): the target's mesh in its world pose at reset is voxelized as a solid
  (`privileged_voxels`).

Grid convention (both modes)
    A cube of side `VoxelGrid.extent` split into `VoxelGrid.resolution` (r) voxels per axis, with **world-aligned
    axes** (the object's yaw shows in the grid) and centred on the object's *reference point* c. Voxel
    ``occupancy[i, j, k]`` (i along world x, j along world y, k along world z, all increasing with the index) has its
    centre at ``c + (np.array([i, j, k]) - (r - 1) / 2) * voxel_size``; the grid spans ``c +- extent / 2``. A voxel is
    occupied when its *centre* lies inside the solid (privileged), or when an observed point lies anywhere in the
    voxel (perceived).

Reference point c (both modes, the same definition applied to different points)
    ``c = (mid of the x range, mid of the y range, (table_z + z_max) / 2)`` of the object's points, with table_z the
    table-top height (`VoxelGrid.table_z`, 0 in the benchmark): the centre of the object's world axis-aligned
    bounding box, its bottom taken as the table top. Privileged mode applies it to the mesh's world vertices, perceived
    mode to the back-projected points. The camera sees only the near side, so the perceived centre is shifted
    towards the camera wherever the far side's silhouette lies inside the true footprint (round shapes): over the
    default resets of seeds 0-49 the two centres differ by 2.6 mm on average (median 2.0, max 6.1 mm, i.e. up to
    ~2 voxels at 32^3), almost all along +x (the camera sits at +x); z agrees within 0.2 mm, as the top is always
    seen. c is *not* the centre of mass (the body position): they differ by 1.1 mm on average (max 7.9 mm).
    To train shape completion from perceived input, voxelize the full shape in the perceived frame:
    ``privileged_voxels(env, grid, centre=perceived_centre(snapshot, grid))``.

Perceived occupancy (`fill`)
    'none': only voxels holding an observed surface point (a thin, partial shell: no back, no bottom); points below
    the table top (float rounding, depth noise) are lifted onto it first;
    'down': each observed voxel's column filled down to the table (a "visual hull" style prior: objects rest on the
    table and are solid below their visible top);
    'hull' (the default): the solid convex hull of the observed points together with their vertical projections
    onto the table (exact for upright prisms seen from above; the benchmark's targets are all convex), plus the
    observed voxels.
    IoU against the privileged solid in the same (perceived) frame, mean over the default resets of seeds 0-49 at
    32^3: 'none' 0.058, 'down' 0.643, 'hull' 0.814 (min 0.641; ellipsoids and capsules lowest, ~0.7, prisms and
    boxes ~0.9). 'down' suffers from the top face being sampled more sparsely than one voxel at the camera's
    oblique angle (empty columns); the hull closes those gaps.

A target larger than the grid is clipped (with a `GridClipWarning`); the default extent (0.10 m) holds every target
of the benchmark's `SizeLimits` at any yaw (footprint diagonal <= sqrt(0.08^2 + 0.05^2) = 0.094 m, height <= 0.08 m).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull, QhullError

__all__ = [
    "DEFAULT_FILL",
    "FILL_MODES",
    "PARAM_NAMES",
    "EmptyObservationError",
    "GridClipWarning",
    "VoxelGrid",
    "backproject",
    "env_target_input",
    "iou",
    "perceived_centre",
    "perceived_voxels",
    "privileged_centre",
    "privileged_voxels",
    "reference_centre",
    "target_input",
    "target_pose",
    "voxelize_mesh",
    "world_vertices",
]

FILL_MODES: tuple[str, ...] = ("none", "down", "hull")
DEFAULT_FILL = "hull"
"""Default perceived fill: the best IoU against the privileged solid over 50 benchmark resets (module docstring)."""
PARAM_NAMES: tuple[str, ...] = ("nominal_mass",)
"""Names of the entries of x_T's physical-parameter vector (kg)."""

_VERTICAL = 1e-9  # |n_z| below this: a face plane counts as vertical (its z term is < 1e-10 m over the grid)
_CONVEX_TOL = 1e-9  # metres: a vertex this far outside a face plane still counts as convex (qhull rounding)


class EmptyObservationError(ValueError):
    """The snapshot shows no pixel of the target (empty mask, or no depth return on it): there is nothing to voxelize.

    A ValueError, so callers that skip such episodes can catch it specifically."""


class GridClipWarning(UserWarning):
    """Part of the object lies outside the voxel grid and was dropped."""


@dataclass(frozen=True)
class VoxelGrid:
    """The voxel grid of x_T: its size, resolution and the table height used to centre it."""

    resolution: int = 32
    """Voxels per axis (r); the grid holds r^3 voxels. At least 4."""
    extent: float = 0.11
    """Side of the cubic grid in metres. The default holds every target within the benchmark's SizeLimits at any
    yaw (footprint diagonal <= 0.094 m, height <= 0.08 m) even when the grid is centred on the perceived centre,
    which sits up to ~6 mm off the privileged one (measured over 50 resets)."""
    table_z: float = 0.0
    """World height (m) of the table top: the bottom of the object's bounding box in the reference-point
    definition, and the floor of the perceived 'down' and 'hull' fills."""

    def __post_init__(self):
        resolution = self.resolution
        if isinstance(resolution, bool) or not isinstance(resolution, (int, np.integer)) or resolution < 4:
            raise ValueError(f"VoxelGrid.resolution must be an integer >= 4, got {self.resolution!r}")
        if not (isinstance(self.extent, (int, float, np.floating)) and math.isfinite(self.extent) and self.extent > 0):
            raise ValueError(f"VoxelGrid.extent must be a finite number > 0 (metres), got {self.extent!r}")
        if not (isinstance(self.table_z, (int, float, np.floating)) and math.isfinite(self.table_z)):
            raise ValueError(f"VoxelGrid.table_z must be a finite number (metres), got {self.table_z!r}")

    @property
    def voxel_size(self) -> float:
        """Side of one voxel, metres."""
        return self.extent / self.resolution

    @property
    def voxel_volume(self) -> float:
        """Volume of one voxel, m^3."""
        return self.voxel_size**3

    def axis_coordinates(self, centre) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """World x, y and z coordinates of the voxel centres along each axis, each (r,)."""
        centre = _as_centre(centre)
        offsets = (np.arange(self.resolution) - (self.resolution - 1) / 2) * self.voxel_size
        return centre[0] + offsets, centre[1] + offsets, centre[2] + offsets

    def voxel_centres(self, centre) -> np.ndarray:
        """(r, r, r, 3) world coordinates of every voxel centre, indexed [i, j, k] = [x, y, z]."""
        xs, ys, zs = self.axis_coordinates(centre)
        return np.stack(np.meshgrid(xs, ys, zs, indexing="ij"), axis=-1)

    def point_indices(self, points, centre) -> tuple[np.ndarray, np.ndarray]:
        """(N, 3) integer voxel indices of world points, and an (N,) bool mask of the points inside the grid."""
        points = _as_points(points)
        corner = _as_centre(centre) - self.extent / 2
        index = np.floor((points - corner) / self.voxel_size).astype(np.int64)
        inside = np.all((index >= 0) & (index < self.resolution), axis=1)
        return index, inside


# ------------------------------------------------------------------------------------------------- validation helpers


def _as_centre(centre) -> np.ndarray:
    centre = np.asarray(centre, dtype=np.float64)
    if centre.shape != (3,) or not np.all(np.isfinite(centre)):
        raise ValueError(f"centre must be 3 finite numbers, got {centre!r}")
    return centre


def _as_points(points) -> np.ndarray:
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {points.shape}")
    if not np.all(np.isfinite(points)):
        raise ValueError("points must be finite")
    return points


def _as_grid(grid) -> VoxelGrid:
    if grid is None:
        return VoxelGrid()
    if not isinstance(grid, VoxelGrid):
        raise TypeError(f"grid must be a VoxelGrid, got {type(grid).__name__}")
    return grid


# ------------------------------------------------------------------------------------------------- reference point


def reference_centre(points, table_z: float = 0.0) -> np.ndarray:
    """The grid centre c of a set of object points (world frame): the middle of their x and y ranges, and
    (table_z + max z) / 2 in z. Shared by both modes (see the module docstring)."""
    points = _as_points(points)
    if len(points) == 0:
        raise ValueError("reference_centre needs at least one point")
    low, high = points.min(axis=0), points.max(axis=0)
    return np.array([(low[0] + high[0]) / 2, (low[1] + high[1]) / 2, (table_z + high[2]) / 2])


# ------------------------------------------------------------------------------------------------- solid voxelization


def _halfspaces_of_mesh(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
    """Unit outward normals n and offsets d of the face planes (inside: n . x <= d), and whether the mesh is convex."""
    tri = vertices[faces]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norms = np.linalg.norm(normals, axis=1)
    keep = norms > 1e-12 * max(float(np.ptp(vertices, axis=0).max()), 1e-12) ** 2  # drop degenerate triangles
    normals = normals[keep] / norms[keep, None]
    offsets = np.einsum("ij,ij->i", normals, tri[keep, 0])
    if len(normals) < 4:
        return normals, offsets, False
    excess = vertices @ normals.T - offsets  # (V, P): > 0 where a vertex lies outside a face plane
    return normals, offsets, bool(excess.max() <= _CONVEX_TOL)


def _voxelize_halfspaces(normals: np.ndarray, offsets: np.ndarray, grid: VoxelGrid, centre: np.ndarray,
                         bounds: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Voxels whose centres satisfy every n . x <= d (a convex polytope), solved per column as a z interval: exact
    and O(r^2 P) instead of O(r^3 P). bounds: the polytope's (low, high) corners, if known: only the columns over
    its footprint are solved (same result, a few times faster)."""
    r = grid.resolution
    xs, ys, zs = grid.axis_coordinates(centre)
    i0, i1, j0, j1 = 0, r, 0, r
    if bounds is not None:
        low, high = bounds
        i0, i1 = np.searchsorted(xs, low[0], side="left"), np.searchsorted(xs, high[0], side="right")
        j0, j1 = np.searchsorted(ys, low[1], side="left"), np.searchsorted(ys, high[1], side="right")
    occupancy = np.zeros((r, r, r), dtype=bool)
    if i0 >= i1 or j0 >= j1:
        return occupancy
    gx, gy = np.meshgrid(xs[i0:i1], ys[j0:j1], indexing="ij")
    xy = np.column_stack([gx.ravel(), gy.ravel()])  # (columns, 2)
    rhs = offsets[None, :] - xy @ normals[:, :2].T  # (columns, P): n_z z <= rhs
    nz = normals[:, 2]
    up, down, vertical = nz > _VERTICAL, nz < -_VERTICAL, np.abs(nz) <= _VERTICAL
    top = np.min(rhs[:, up] / nz[up], axis=1, initial=np.inf)
    bottom = np.max(rhs[:, down] / nz[down], axis=1, initial=-np.inf)
    feasible = np.all(rhs[:, vertical] >= 0, axis=1)
    inside = feasible[:, None] & (zs[None, :] >= bottom[:, None]) & (zs[None, :] <= top[:, None])
    occupancy[i0:i1, j0:j1] = inside.reshape(i1 - i0, j1 - j0, r)
    return occupancy


def _voxelize_parity(vertices: np.ndarray, faces: np.ndarray, grid: VoxelGrid, centre: np.ndarray) -> np.ndarray:
    """Any watertight mesh: a voxel centre is inside when a vertical ray from it crosses the surface an odd number
    of times. Columns are shifted by ~1e-6 voxel in x and y so that no ray runs exactly through a mesh edge."""
    xs, ys, zs = grid.axis_coordinates(centre)
    shift = grid.voxel_size * np.array([1.2345e-6, 2.3456e-6])
    gx, gy = np.meshgrid(xs + shift[0], ys + shift[1], indexing="ij")
    px, py = gx.ravel()[:, None], gy.ravel()[:, None]  # (r^2, 1)
    tri = vertices[faces]
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    det = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1])
    ok = np.abs(det) > 1e-18  # triangles seen edge-on from above are never crossed
    a, b, c, det = a[ok], b[ok], c[ok], det[ok]
    # Barycentric coordinates of each column in each triangle's xy projection: (r^2, M).
    w1 = ((px - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (py - a[:, 1])) / det
    w2 = ((b[:, 0] - a[:, 0]) * (py - a[:, 1]) - (px - a[:, 0]) * (b[:, 1] - a[:, 1])) / det
    w0 = 1.0 - w1 - w2
    hit = (w0 >= 0) & (w1 >= 0) & (w2 >= 0)
    column, face = np.nonzero(hit)
    z_hit = w0[column, face] * a[face, 2] + w1[column, face] * b[face, 2] + w2[column, face] * c[face, 2]
    r = grid.resolution
    # A crossing at height z_hit lies above every voxel centre below it: count crossings above each centre.
    below = np.searchsorted(zs, z_hit, side="left")  # voxel centres [0, below) lie under the crossing
    diff = np.zeros((r * r, r + 1), dtype=np.int64)
    np.add.at(diff, (column, np.zeros_like(column)), 1)
    np.add.at(diff, (column, below), -1)
    crossings = np.cumsum(diff, axis=1)[:, :r]
    return (crossings % 2 == 1).reshape(r, r, r)


def voxelize_mesh(
    vertices_world, faces, grid: VoxelGrid | None = None, centre=None, *, method: str = "auto"
) -> np.ndarray:
    """Solid occupancy (r, r, r) bool of a closed, outward-wound triangle mesh given in world coordinates: a voxel is
    occupied when its centre lies inside the mesh (on a face counts as inside).

    centre: the grid centre (3,); None uses `reference_centre` of the vertices (the privileged convention).
    method: 'halfspace' (convex meshes only: intersection of the face half-spaces, exact, ~1 ms at 32^3), 'parity'
    (any watertight mesh: vertical ray crossings), or 'auto' (halfspace when the mesh is convex, else parity).
    """
    grid = _as_grid(grid)
    vertices = _as_points(vertices_world)
    faces = np.asarray(faces)
    if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0 or not np.issubdtype(faces.dtype, np.integer):
        raise ValueError(f"faces must be a non-empty (M, 3) integer array, got shape {faces.shape} dtype {faces.dtype}")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise ValueError(f"faces index vertices 0..{len(vertices) - 1}, got indices {faces.min()}..{faces.max()}")
    if method not in ("auto", "halfspace", "parity"):
        raise ValueError(f"method must be 'auto', 'halfspace' or 'parity', got {method!r}")
    centre = reference_centre(vertices, grid.table_z) if centre is None else _as_centre(centre)
    _warn_if_clipped(vertices, grid, centre, "the mesh")
    if method == "parity":
        return _voxelize_parity(vertices, faces, grid, centre)
    normals, offsets, convex = _halfspaces_of_mesh(vertices, faces)
    if method == "halfspace" and not convex:
        raise ValueError("method='halfspace' needs a convex mesh; use method='parity' or 'auto'")
    if convex:
        return _voxelize_halfspaces(normals, offsets, grid, centre, (vertices.min(axis=0), vertices.max(axis=0)))
    return _voxelize_parity(vertices, faces, grid, centre)


def _warn_if_clipped(points: np.ndarray, grid: VoxelGrid, centre: np.ndarray, what: str) -> None:
    low, high = centre - grid.extent / 2, centre + grid.extent / 2
    if len(points) and (np.any(points.min(axis=0) < low) or np.any(points.max(axis=0) > high)):
        warnings.warn(
            f"{what} extends beyond the {grid.extent} m voxel grid around {np.round(centre, 4).tolist()}: "
            "the part outside is dropped (raise VoxelGrid.extent)", GridClipWarning, stacklevel=3,
        )


# ------------------------------------------------------------------------------------------------- privileged mode


def _quat_to_matrix(quat) -> np.ndarray:
    w, x, y, z = np.asarray(quat, dtype=np.float64) / np.linalg.norm(quat)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def target_pose(env) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) mapping the target's object-frame vertices to the world now: world = R @ v + t.

    Read from the target geom's world pose. MuJoCo recentres and re-orients a mesh asset when it compiles it
    (model.mesh_pos / mesh_quat: compiled vertex = mesh_quat^-1 (v - mesh_pos)), and geom_xpos / geom_xmat map the
    *compiled* vertices to the world; composing with mesh_pos / mesh_quat maps `Target.vertices`. (The body frame is
    the principal-axes frame, not the object frame, so the body pose alone is not it either.)
    """
    model, data, handles = env.model, env.data, env.handles
    if data is None:
        raise ValueError("the environment has no episode running: call reset() first")
    geom = handles.target_geom
    mesh = int(model.geom_dataid[geom])
    geom_rotation = np.asarray(data.geom_xmat[geom], dtype=np.float64).reshape(3, 3)
    mesh_rotation = _quat_to_matrix(model.mesh_quat[mesh])
    rotation = geom_rotation @ mesh_rotation.T
    mesh_offset = np.asarray(model.mesh_pos[mesh], dtype=np.float64)
    translation = np.asarray(data.geom_xpos[geom], dtype=np.float64) - rotation @ mesh_offset
    return rotation, translation


def _pose_of(pose, target) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) of a pose given as (R, t) or a scene Placement (yaw about z, resting on the table)."""
    if hasattr(pose, "yaw") and hasattr(pose, "x") and hasattr(pose, "y"):
        # scene.object_pose: the body frame is yaw * principal axes and the geom sits at the inverse of the axes,
        # so the object frame is the placement's yaw, at the resting height (before the reset's settling steps).
        c, s = math.cos(pose.yaw), math.sin(pose.yaw)
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]), np.array([pose.x, pose.y, target.rest_height])
    try:
        rotation, translation = pose
    except (TypeError, ValueError):
        raise ValueError("pose must be (R (3, 3), t (3,)) or a Placement") from None
    rotation, translation = np.asarray(rotation, dtype=np.float64), np.asarray(translation, dtype=np.float64)
    finite = np.all(np.isfinite(rotation)) and np.all(np.isfinite(translation))
    if rotation.shape != (3, 3) or translation.shape != (3,) or not finite:
        raise ValueError(f"pose must be a finite (R (3, 3), t (3,)), got shapes {rotation.shape}, {translation.shape}")
    if not np.allclose(rotation.T @ rotation, np.eye(3), atol=1e-6) or np.linalg.det(rotation) < 0:
        raise ValueError("pose R must be a proper rotation matrix")
    return rotation, translation


def _target_and_pose(source, pose):
    if hasattr(source, "target") and hasattr(source, "data") and hasattr(source, "handles"):  # a GraspLiftEnv
        if pose is not None:
            raise ValueError("pass either an environment or a target with a pose, not an environment and a pose")
        if source.data is None:
            raise ValueError("the environment has no episode running: call reset() first")
        return source.target, target_pose(source)
    if hasattr(source, "vertices") and hasattr(source, "faces"):  # a Target
        if pose is None:
            raise ValueError("a Target needs its world pose: pose=(R, t) or a Placement")
        return source, _pose_of(pose, source)
    raise ValueError(f"source must be a GraspLiftEnv after reset() or a Target, got {type(source).__name__}")


def world_vertices(source, pose=None) -> np.ndarray:
    """(N, 3) world coordinates of the target's vertices: of env.target in its current pose (source a GraspLiftEnv),
    or of a Target in `pose` ((R, t) or a Placement)."""
    target, (rotation, translation) = _target_and_pose(source, pose)
    return np.asarray(target.vertices, dtype=np.float64) @ rotation.T + translation


def privileged_centre(source, grid: VoxelGrid | None = None, *, pose=None) -> np.ndarray:
    """The reference point c of the target's mesh in its world pose (see `privileged_voxels` for the arguments)."""
    return reference_centre(world_vertices(source, pose), _as_grid(grid).table_z)


def privileged_voxels(source, grid: VoxelGrid | None = None, *, pose=None, centre=None) -> np.ndarray:
    """Solid occupancy (r, r, r) bool of the target's mesh in its world pose.

    source: a GraspLiftEnv right after reset() (the pose at reset, i.e. when the snapshot was taken; later calls
    follow the moving object), or a Target with pose=(R, t) (world = R @ v + t) or pose=Placement(x, y, yaw).
    centre: None centres on the mesh's reference point (`privileged_centre`); pass another centre (e.g. the
    perceived one) to voxelize the full shape in that frame, e.g. as the shape-completion target of perceived input.
    """
    target, (rotation, translation) = _target_and_pose(source, pose)
    vertices = np.asarray(target.vertices, dtype=np.float64) @ rotation.T + translation
    return voxelize_mesh(vertices, target.faces, grid, centre)


# ------------------------------------------------------------------------------------------------- perceived mode


def _snapshot_fields(snapshot) -> dict:
    keys = ("depth", "segmentation", "intrinsics", "camera_position", "camera_rotation")
    if isinstance(snapshot, dict):
        missing = [k for k in keys if k not in snapshot]
        if missing:
            raise ValueError(f"snapshot dict lacks {missing}")
        fields = {k: snapshot[k] for k in keys}
    elif all(hasattr(snapshot, k) for k in keys):
        fields = {k: getattr(snapshot, k) for k in keys}
    else:
        raise ValueError(f"snapshot must be a Snapshot or its as_dict(), got {type(snapshot).__name__}")
    depth = np.asarray(fields["depth"], dtype=np.float64)
    if depth.ndim != 2:
        raise ValueError(f"snapshot depth must be (H, W), got {depth.shape}")
    segmentation = np.asarray(fields["segmentation"])
    if segmentation.shape != depth.shape:
        raise ValueError(f"snapshot segmentation {segmentation.shape} must match depth {depth.shape}")
    intrinsics = np.asarray(fields["intrinsics"], dtype=np.float64)
    position = np.asarray(fields["camera_position"], dtype=np.float64)
    rotation = np.asarray(fields["camera_rotation"], dtype=np.float64)
    if intrinsics.shape != (3, 3) or position.shape != (3,) or rotation.shape != (3, 3):
        raise ValueError("snapshot intrinsics must be (3, 3), camera_position (3,), camera_rotation (3, 3)")
    if not (intrinsics[0, 0] > 0 and intrinsics[1, 1] > 0):
        raise ValueError(f"snapshot intrinsics need positive focal lengths, got {intrinsics}")
    return {"depth": depth, "segmentation": segmentation.astype(bool), "intrinsics": intrinsics,
            "camera_position": position, "camera_rotation": rotation}


def backproject(snapshot, mask=None) -> np.ndarray:
    """(N, 3) world points of the pixels in `mask` (default: the target's segmentation) that hit something (depth > 0).

    Pinhole model of the snapshot (OpenGL camera: looks along its -z axis, y up, row 0 at the top): pixel
    (u = column, v = row) at z-depth d is x_cam = (u - cx) d / fx, y_cam = -(v - cy) d / fy, z_cam = -d, and
    world = camera_rotation @ cam + camera_position. Points come in row-major pixel order (deterministic).
    """
    fields = _snapshot_fields(snapshot)
    depth = fields["depth"]
    mask = fields["segmentation"] if mask is None else np.asarray(mask)
    if mask.shape != depth.shape:
        raise ValueError(f"mask {mask.shape} must match depth {depth.shape}")
    valid = mask.astype(bool) & np.isfinite(depth) & (depth > 0)
    rows, cols = np.nonzero(valid)
    d = depth[rows, cols]
    k = fields["intrinsics"]
    cam = np.column_stack([(cols - k[0, 2]) * d / k[0, 0], -(rows - k[1, 2]) * d / k[1, 1], -d])
    return cam @ fields["camera_rotation"].T + fields["camera_position"]


def _target_points(snapshot) -> np.ndarray:
    points = backproject(snapshot)
    if len(points) == 0:
        raise EmptyObservationError("the snapshot shows no pixel of the target (empty mask or no depth on it)")
    return points


def perceived_centre(snapshot, grid: VoxelGrid | None = None) -> np.ndarray:
    """The reference point c of the snapshot's back-projected target points. Raises EmptyObservationError when the
    target is not visible."""
    return reference_centre(_target_points(snapshot), _as_grid(grid).table_z)


def perceived_voxels(snapshot, grid: VoxelGrid | None = None, *, fill: str = DEFAULT_FILL, centre=None) -> np.ndarray:
    """Occupancy (r, r, r) bool of the target as seen in the snapshot (a Snapshot or its as_dict()).

    fill: 'none' (observed surface voxels only), 'down' (each observed voxel's column filled down to the table) or
    'hull' (solid convex hull of the points and their projections onto the table, plus the observed voxels); see
    the module docstring. centre: None centres on `perceived_centre`.
    Raises EmptyObservationError (a ValueError) when no target pixel has depth: the grid would be meaningless and
    there is no centre to put it at. Deterministic: the same snapshot gives the same grid.
    """
    grid = _as_grid(grid)
    if fill not in FILL_MODES:
        raise ValueError(f"fill must be one of {FILL_MODES}, got {fill!r}")
    points = _target_points(snapshot)
    points[:, 2] = np.maximum(points[:, 2], grid.table_z)  # nothing lies below the table top (float or sensor noise)
    centre = reference_centre(points, grid.table_z) if centre is None else _as_centre(centre)
    r = grid.resolution
    index, inside = grid.point_indices(points, centre)
    if not inside.all():
        _warn_if_clipped(points, grid, centre, "the observed target")
    occupancy = np.zeros((r, r, r), dtype=bool)
    occupancy[tuple(index[inside].T)] = True
    if fill == "none":
        return occupancy
    _, _, zs = grid.axis_coordinates(centre)
    above_table = zs > grid.table_z
    if fill == "hull":
        floor = points.copy()
        floor[:, 2] = grid.table_z
        solid_points = np.vstack([points, floor])
        try:
            # QJ (joggled input) skips qhull's merging of the many coplanar points of flat faces: half the time,
            # and on 300 benchmark snapshots the very same grids as the default options (deterministic too).
            hull = ConvexHull(solid_points, qhull_options="QJ")
        except (QhullError, ValueError):  # degenerate (e.g. every point on the table): fall back to columns
            pass
        else:
            equations = hull.equations  # n . x + offset <= 0 inside, n a unit outward normal
            bounds = (solid_points.min(axis=0), solid_points.max(axis=0))
            solid = _voxelize_halfspaces(equations[:, :3], -equations[:, 3], grid, centre, bounds)
            return (solid & above_table[None, None, :]) | occupancy
    # 'down': a voxel is filled when an observed voxel lies at or above it in its column.
    filled = np.flip(np.logical_or.accumulate(np.flip(occupancy, axis=2), axis=2), axis=2)
    return (filled & above_table[None, None, :]) | occupancy


# ------------------------------------------------------------------------------------------------- x_T


def target_input(occupancy, nominal_mass: float) -> tuple[np.ndarray, np.ndarray]:
    """x_T = (grid (1, r, r, r) float32 in {0, 1}, physical parameters float32 in PARAM_NAMES order: [nominal mass,
    kg]), as the prior grammarization work feeds voxels and mass. The mass is raw (kg, within SizeLimits.mass_range
    for benchmark targets); normalize it in the encoder."""
    occupancy = np.asarray(occupancy)
    if occupancy.ndim != 3 or len(set(occupancy.shape)) != 1:
        raise ValueError(f"occupancy must be a cubic (r, r, r) grid, got shape {occupancy.shape}")
    if occupancy.dtype != bool and not np.all((occupancy == 0) | (occupancy == 1)):
        raise ValueError("occupancy must be boolean or hold only 0 and 1")
    if isinstance(nominal_mass, (bool, np.bool_)) or not (
            isinstance(nominal_mass, (int, float, np.floating, np.integer)) and math.isfinite(nominal_mass)
            and nominal_mass > 0):
        raise ValueError(f"nominal_mass must be a finite number > 0 (kg), got {nominal_mass!r}")
    return occupancy.astype(np.float32)[None], np.array([nominal_mass], dtype=np.float32)


def env_target_input(env, grid: VoxelGrid | None = None, *, mode: str = "perceived", fill: str = DEFAULT_FILL,
                     snapshot=None) -> tuple[np.ndarray, np.ndarray]:
    """x_T of a GraspLiftEnv's current episode (call right after reset()): `target_input` of the perceived grid
    (from `snapshot`, default env.snapshot) or the privileged one (mode='privileged'), with env.target's nominal
    mass."""
    if mode not in ("perceived", "privileged"):
        raise ValueError(f"mode must be 'perceived' or 'privileged', got {mode!r}")
    if mode == "privileged":
        occupancy = privileged_voxels(env, grid)
    else:
        snapshot = env.snapshot if snapshot is None else snapshot
        if snapshot is None:
            raise ValueError("perceived mode needs a snapshot: the environment rendered none (TaskConfig.snapshot)")
        occupancy = perceived_voxels(snapshot, grid, fill=fill)
    return target_input(occupancy, float(env.target.nominal_mass))


def iou(a, b) -> float:
    """Intersection over union of two boolean grids of the same shape (1.0 when both are empty)."""
    a, b = np.asarray(a, dtype=bool), np.asarray(b, dtype=bool)
    if a.shape != b.shape:
        raise ValueError(f"grids must have the same shape, got {a.shape} and {b.shape}")
    union = np.count_nonzero(a | b)
    return 1.0 if union == 0 else np.count_nonzero(a & b) / union
