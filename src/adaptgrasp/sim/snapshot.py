"""The one-shot camera: RGB (uint8), depth (metres) and the target's segmentation mask, rendered once per episode.

A new MuJoCo model is compiled every reset, but its structure (number of meshes, textures) stays the same, so one
OpenGL context and one MjrContext serve every episode: only the meshes are re-uploaded (0.6 ms instead of ~40 ms for a
fresh mujoco.Renderer). Rendering is offscreen through EGL on the CPU (set MUJOCO_GL=egl; Mesa llvmpipe).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import mujoco
import numpy as np


@dataclass(frozen=True)
class SensorConfig:
    """The snapshot camera ("sensor configuration"): image size, pose jitter and noise, all per episode."""

    width: int = 128
    """Image width in pixels."""
    height: int = 128
    """Image height in pixels."""
    position_jitter: float = 0.0
    """Std of a Gaussian offset (m) added to the camera position each episode."""
    lookat_jitter: float = 0.0
    """Std of a Gaussian offset (m) added to the camera's look-at point each episode."""
    fovy_jitter: float = 0.0
    """Std of a Gaussian offset (degrees) added to the vertical field of view each episode."""
    rgb_noise: float = 0.0
    """Std of Gaussian pixel noise on RGB, in uint8 units."""
    depth_noise: float = 0.0
    """Std of Gaussian noise on depth, in metres."""
    shadows: bool = True
    """Render shadows (about 3x the cost of rendering without)."""

    def __post_init__(self):
        for name in ("width", "height"):
            value = getattr(self, name)
            if not isinstance(value, int) or not 16 <= value <= 1024:
                raise ValueError(f"sensor.{name} must be an integer in [16, 1024], got {value!r}")
        for name in ("position_jitter", "lookat_jitter", "fovy_jitter", "rgb_noise", "depth_noise"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"sensor.{name} must be a finite number >= 0, got {value!r}")


@dataclass(frozen=True)
class Snapshot:
    """What the camera saw at reset, with the intrinsics and pose needed to back-project depth."""

    rgb: np.ndarray
    """(H, W, 3) uint8."""
    depth: np.ndarray
    """(H, W) float32, metres along the optical axis (z-depth); 0 where nothing was hit."""
    segmentation: np.ndarray
    """(H, W) bool: pixels where the target object is visible."""
    intrinsics: np.ndarray
    """(3, 3) pinhole matrix K (pixel centres at integer coordinates, row 0 at the top)."""
    camera_position: np.ndarray
    """(3,) camera position in the world frame."""
    camera_rotation: np.ndarray
    """(3, 3) camera-to-world rotation; the camera looks along its -z axis, y up (OpenGL convention)."""

    def as_dict(self) -> dict[str, np.ndarray]:
        return {
            "rgb": self.rgb,
            "depth": self.depth,
            "segmentation": self.segmentation,
            "intrinsics": self.intrinsics,
            "camera_position": self.camera_position,
            "camera_rotation": self.camera_rotation,
        }


def _gl_context_class():
    """The OpenGL context class for MUJOCO_GL (EGL by default), chosen now rather than when mujoco was first imported:
    mujoco fixes its own choice at import, which may predate adaptgrasp setting MUJOCO_GL."""
    backend = os.environ.get("MUJOCO_GL", "egl").lower()
    if backend == "egl":
        from mujoco.egl import GLContext
    elif backend == "osmesa":
        from mujoco.osmesa import GLContext
    elif backend == "glfw":
        from mujoco.glfw import GLContext
    else:
        raise ValueError(f"MUJOCO_GL={backend!r}: accepted 'egl' (default, headless), 'osmesa' or 'glfw'")
    return GLContext


class SnapshotRenderer:
    """Renders snapshots of successive models that share one structure; recreates its context when it changes."""

    def __init__(self, width: int, height: int, shadows: bool = True):
        self.width, self.height, self.shadows = width, height, shadows
        self._gl = None
        self._context = None
        self._context_signature = None
        self._rect = mujoco.MjrRect(0, 0, width, height)
        self._option = mujoco.MjvOption()
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED

    def _prepare(self, model: mujoco.MjModel) -> None:
        if self._gl is None:
            self._gl = _gl_context_class()(max(self.width, 640), max(self.height, 480))
        self._gl.make_current()
        signature = (model.nmesh, model.ntex, model.nskin, model.nhfield, model.vis.global_.offwidth,
                     model.vis.global_.offheight)
        if self._context is None or signature != self._context_signature:
            if self._context is not None:
                self._context.free()
            self._context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_50.value)
            mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._context)
            self._context_signature = signature
        else:
            for mesh in range(model.nmesh):
                mujoco.mjr_uploadMesh(model, self._context, mesh)

    def render(self, model: mujoco.MjModel, data: mujoco.MjData, camera_id: int, target_geoms) -> tuple:
        """(rgb uint8, depth metres, target mask) from the fixed camera `camera_id`; state must be forwarded."""
        self._prepare(model)
        scene = mujoco.MjvScene(model, maxgeom=200)
        self._camera.fixedcamid = camera_id
        mujoco.mjv_updateScene(model, data, self._option, None, self._camera, mujoco.mjtCatBit.mjCAT_ALL.value, scene)
        scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = self.shadows
        rgb = np.empty((self.height, self.width, 3), dtype=np.uint8)
        mujoco.mjr_render(self._rect, scene, self._context)
        mujoco.mjr_readPixels(rgb, None, self._rect, self._context)
        # Segment pass: flat id colours, and depth read from it (no shading, exact z-buffer).
        scene.flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = True
        scene.flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = True
        ids = np.empty((self.height, self.width, 3), dtype=np.uint8)
        zbuffer = np.empty((self.height, self.width), dtype=np.float32)
        mujoco.mjr_render(self._rect, scene, self._context)
        mujoco.mjr_readPixels(ids, zbuffer, self._rect, self._context)

        extent = model.stat.extent
        near, far = model.vis.map.znear * extent, model.vis.map.zfar * extent
        z = zbuffer.astype(np.float64)
        depth = (near * far / (far - z * (far - near))).astype(np.float32)
        depth[zbuffer >= 1.0] = 0.0  # nothing hit (beyond the far plane): 0, as depth sensors report no return
        # IDCOLOR encodes (segid + 1) in the RGB bytes; segid indexes scene.geoms.
        id_bytes = ids.astype(np.int32)
        segid = id_bytes[..., 0] + id_bytes[..., 1] * 256 + id_bytes[..., 2] * 65536 - 1
        geom_of_segid = np.array([g.objid if g.objtype == mujoco.mjtObj.mjOBJ_GEOM else -1
                                  for g in scene.geoms[: scene.ngeom]])
        lookup = np.full(scene.ngeom + 1, -1)
        lookup[: scene.ngeom] = geom_of_segid
        geom_id = lookup[np.where((segid >= 0) & (segid < scene.ngeom), segid, scene.ngeom)]
        mask = np.isin(geom_id, np.asarray(target_geoms))
        # OpenGL rows run bottom-up.
        return np.flipud(rgb).copy(), np.flipud(depth).copy(), np.flipud(mask).copy()

    def close(self) -> None:
        if self._context is not None:
            self._context.free()
            self._context = None
        if self._gl is not None:
            self._gl.free()
            self._gl = None


def camera_intrinsics(fovy_deg: float, width: int, height: int) -> np.ndarray:
    """Pinhole K of a MuJoCo camera (square pixels; fovy is the vertical field of view)."""
    f = 0.5 * height / math.tan(math.radians(fovy_deg) / 2)
    return np.array([[f, 0.0, (width - 1) / 2], [0.0, f, (height - 1) / 2], [0.0, 0.0, 1.0]])


def add_noise(rng: np.random.Generator, rgb: np.ndarray, depth: np.ndarray, sensor: SensorConfig):
    """Gaussian image noise; a zero std leaves the image untouched (and draws nothing)."""
    if sensor.rgb_noise > 0:
        noisy = rgb.astype(np.float32) + rng.normal(0.0, sensor.rgb_noise, rgb.shape)
        rgb = np.clip(np.rint(noisy), 0, 255).astype(np.uint8)
    if sensor.depth_noise > 0:
        depth = (depth + rng.normal(0.0, sensor.depth_noise, depth.shape)).astype(np.float32)
    return rgb, depth
