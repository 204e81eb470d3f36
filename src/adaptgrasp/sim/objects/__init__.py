"""Grasp targets: procedurally generated convex shape families and user-supplied meshes.

Every target is a watertight, outward-wound, convex triangle mesh in its *object frame*:

* the origin is the volume centroid (the centre of mass at uniform density);
* z is up and the mesh is in a stable resting pose: its lowest face is a flat facet with the
  centre of mass above it, so placing the body at height ``rest_height`` above the table (with
  any yaw) puts it at rest;
* the smallest horizontal extent is along y (the grasp width, across which a parallel gripper
  closes) and the largest along x, for the procedural families and for user meshes alike.

Shapes are convex because MuJoCo collides a mesh geom with its convex hull anyway, so the
collision shape, the inertia and the mesh agree.
"""

from adaptgrasp.sim.objects.families import (
    EVERYDAY_FAMILIES,
    FAMILIES,
    FAMILY_LIMITS,
    FLAT_THIN_FAMILIES,
    HELD_OUT_FAMILIES,
    SMALL_IRREGULAR_FAMILIES,
    TRAIN_FAMILIES,
    SizeLimits,
    Target,
    make_target,
    sample_target_ids,
    target_from_id,
)
from adaptgrasp.sim.objects.meshes import (
    load_mesh_folder,
    scan_mesh_folder,
    target_from_mesh_file,
)
from adaptgrasp.sim.objects.sets import (
    FORMAT_VERSION,
    generate_target_set,
    load_target_set,
)

__all__ = [
    "EVERYDAY_FAMILIES",
    "FAMILIES",
    "FAMILY_LIMITS",
    "FLAT_THIN_FAMILIES",
    "FORMAT_VERSION",
    "HELD_OUT_FAMILIES",
    "SMALL_IRREGULAR_FAMILIES",
    "TRAIN_FAMILIES",
    "SizeLimits",
    "Target",
    "generate_target_set",
    "load_mesh_folder",
    "load_target_set",
    "make_target",
    "sample_target_ids",
    "scan_mesh_folder",
    "target_from_id",
    "target_from_mesh_file",
]
