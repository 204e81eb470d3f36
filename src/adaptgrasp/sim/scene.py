"""Compose table + target + gripper (+ clutter) + camera into one compiled MuJoCo model.

Each episode draws a new target and gripper, so a model is compiled per reset (about a millisecond for this scene).
All collisions go through explicit contact pairs: that is how a pair's friction becomes the mean of its two bodies'
coefficients instead of MuJoCo's default max (see physics.apply).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import mujoco
import numpy as np
import trimesh

from adaptgrasp.sim.grippers import Gripper
from adaptgrasp.sim.physics import PhysicsHandles

TIMESTEP = 0.002
TABLE_HALF = (0.4, 0.4, 0.02)
"""Table half-sizes (m); its top is the plane z = 0."""
PAIR_TIMECONST = 0.005
"""Contact solref time constant (s) of the gripper's contacts: stiff (2.5 physics steps), critically damped."""
BOUNCE_TIMECONST = 0.01
"""Time constant (s) of object-table and object-object contacts, whose damping follows the restitution: at 0.005 the
2 ms step cannot reproduce restitution above ~0.2 (the discrete contact gains energy at low damping)."""
PAIR_SOLIMP = (0.95, 0.99, 0.001, 0.5, 2.0)
"""Contact impedance: near-rigid (0.95 -> 0.99 over the first millimetre of penetration)."""
MATERIAL_OBJECT, MATERIAL_TABLE, MATERIAL_GRIPPER = 0, 1, 2
PAD_SENSE_GAP = 0.001
"""Finger pads sense the object this close (m) without exerting force."""

# Servo gains of the ideal Cartesian arm and the fingers; the damping is joint damping (about critical with the
# armature below), which damps absolute velocity exactly as a position actuator's kv would.
ARM_KP, ARM_KV, ARM_FORCE = 4000.0, 63.0, 80.0
YAW_KP, YAW_KV = 5.0, 0.45
FINGER_KP, FINGER_KV = 500.0, 12.0  # FINGER_KP: GraspLift-v0's jaw stiffness (TaskConfig.jaw_stiffness's default)
PALM_MASS, FINGER_MASS = 0.3, 0.05


@dataclass(frozen=True)
class CameraPose:
    """Where the one-shot camera sits and what it looks at (world frame, metres, degrees)."""

    position: tuple[float, float, float] = (0.40, 0.0, 0.42)
    lookat: tuple[float, float, float] = (0.0, 0.0, 0.0)
    fovy: float = 36.0
    """Vertical field of view: the 0.2 m x 0.2 m object region plus margin fills most of the image."""


@dataclass(frozen=True)
class Placement:
    """An object's initial pose: planar position and yaw (its resting height comes from the mesh)."""

    x: float
    y: float
    yaw: float


@dataclass
class SceneHandles:
    """Ids into one compiled model, for the task to read state and write controls without name look-ups."""

    target_body: int
    target_geom: int
    target_qpos: int
    target_qvel: int
    distractor_bodies: list[int]
    finger_geoms: tuple[int, int]
    gripper_geoms: list[int]
    table_geom: int
    arm_qpos: np.ndarray  # x, y, z, yaw joint qpos addresses of the gripper
    finger_qpos: np.ndarray  # left, right finger joint qpos addresses
    arm_actuators: np.ndarray  # x, y, z, yaw
    finger_actuators: np.ndarray
    camera: int
    physics: PhysicsHandles
    pair_geoms: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), dtype=int))


@functools.lru_cache(maxsize=4096)
def _principal_frame(key: str, vertices_bytes: bytes, faces_bytes: bytes, density: float):
    """Mass, principal inertia and principal-axes rotation of a mesh (cached per target id)."""
    vertices = np.frombuffer(vertices_bytes, dtype=np.float64).reshape(-1, 3)
    faces = np.frombuffer(faces_bytes, dtype=np.int32).reshape(-1, 3)
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    mesh.density = density
    tensor = mesh.moment_inertia  # about the centroid, which is the object-frame origin
    inertia, axes = np.linalg.eigh(tensor)
    if np.linalg.det(axes) < 0:  # a proper rotation
        axes[:, 0] = -axes[:, 0]
    return float(mesh.mass), inertia, axes


def _quat_from_matrix(matrix: np.ndarray) -> np.ndarray:
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(matrix, dtype=np.float64).reshape(9))
    return quat


def _yaw_quat(yaw: float) -> np.ndarray:
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.zeros(4)
    mujoco.mju_mulQuat(out, a, b)
    return out


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    # np.cross costs ~0.1 ms per call (axis handling); this is called per reset.
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def look_at_quat(position, lookat) -> np.ndarray:
    """Quaternion of a MuJoCo camera at `position` looking at `lookat` (camera looks along -z, y up)."""
    position, lookat = np.asarray(position, float), np.asarray(lookat, float)
    forward = lookat - position
    forward /= np.linalg.norm(forward)
    right = _cross(forward, np.array([0.0, 0.0, 1.0]))
    if np.linalg.norm(right) < 1e-9:  # looking straight down
        right = np.array([0.0, -1.0, 0.0])
    right /= np.linalg.norm(right)
    up = _cross(right, forward)
    return _quat_from_matrix(np.column_stack([right, up, -forward]))


def object_pose(target, placement: Placement, lift: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """World position and quaternion of an object's body (its body frame is the principal frame)."""
    _, _, axes = _principal(target)
    quat = _quat_mul(_yaw_quat(placement.yaw), _quat_from_matrix(axes))
    return np.array([placement.x, placement.y, target.rest_height + lift]), quat


def _principal(target):
    vertices = np.ascontiguousarray(target.vertices, dtype=np.float64)
    faces = np.ascontiguousarray(target.faces, dtype=np.int32)
    return _principal_frame(target.id, vertices.tobytes(), faces.tobytes(), float(target.density))


def _add_object(spec: mujoco.MjSpec, name: str, target, placement: Placement, rgba) -> None:
    mass, inertia, axes = _principal(target)
    spec.add_mesh(
        name=f"{name}_mesh",
        uservert=np.asarray(target.vertices, dtype=np.float64).ravel().tolist(),
        userface=np.asarray(target.faces, dtype=np.int32).ravel().tolist(),
    )
    pos, quat = object_pose(target, placement)
    body = spec.worldbody.add_body(name=name, pos=pos, quat=quat)
    # The body frame is the principal frame, so rotational dof damping = rate x principal inertia is exact.
    body.explicitinertial = True
    body.mass = target.nominal_mass
    body.inertia = inertia * (target.nominal_mass / mass)
    body.ipos = [0.0, 0.0, 0.0]
    body.iquat = [1.0, 0.0, 0.0, 0.0]
    body.add_freejoint(name=f"{name}_free")
    body.add_geom(
        name=f"{name}_geom",
        type=mujoco.mjtGeom.mjGEOM_MESH,
        meshname=f"{name}_mesh",
        quat=_quat_from_matrix(axes.T),
        rgba=rgba,
        contype=0,
        conaffinity=0,
        mass=0.0,
    )


def _add_gripper(spec: mujoco.MjSpec, gripper: Gripper) -> list[str]:
    # The root sits at the world origin so the slide joints' qpos is the TCP's world position.
    root = spec.worldbody.add_body(name="gripper", pos=(0, 0, 0), gravcomp=1.0)
    root.sleep = mujoco.mjtSleepPolicy.mjSLEEP_NEVER
    for axis_name, axis in (("x", (1, 0, 0)), ("y", (0, 1, 0)), ("z", (0, 0, 1))):
        root.add_joint(
            name=f"gripper_{axis_name}", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=axis, armature=0.1, damping=ARM_KV,
        )
    root.add_joint(name="gripper_yaw", type=mujoco.mjtJoint.mjJNT_HINGE, axis=(0, 0, 1), armature=0.01, damping=YAW_KV)
    boxes = gripper.boxes_open()
    palm_centre, palm_half = boxes[2]
    root.add_geom(
        name="palm", type=mujoco.mjtGeom.mjGEOM_BOX, pos=palm_centre, size=palm_half, mass=PALM_MASS,
        rgba=(0.25, 0.27, 0.3, 1), contype=0, conaffinity=0,
    )
    root.add_site(name="tcp", pos=(0, 0, 0), size=(0.004, 0, 0), rgba=(1, 0.2, 0.2, 0.6), group=4)
    names = ["palm"]
    for side, sign in (("left", 1.0), ("right", -1.0)):
        centre, half = boxes[0] if sign > 0 else boxes[1]
        finger = root.add_body(name=f"finger_{side}", pos=centre, gravcomp=1.0)
        # q = 0 fully open; q = max_aperture / 2 pads meet at the centre.
        finger.add_joint(
            name=f"finger_{side}_joint", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=(0, -sign, 0),
            range=(0.0, gripper.max_aperture / 2 + 0.002), armature=0.05, damping=FINGER_KV,
        )
        finger.add_geom(
            name=f"finger_{side}", type=mujoco.mjtGeom.mjGEOM_BOX, size=half, mass=FINGER_MASS,
            rgba=(0.15, 0.45, 0.8, 1), contype=0, conaffinity=0,
        )
        names.append(f"finger_{side}")
    return names


def _add_actuators(spec: mujoco.MjSpec, gripper: Gripper, jaw_stiffness: float) -> None:
    # The jaws are mechanically coupled, as in real parallel grippers: they stay symmetric about the TCP, so a
    # pinched object is centred instead of drifting between two force-limited fingers.
    spec.add_equality(
        type=mujoco.mjtEq.mjEQ_JOINT, name1="finger_left_joint", name2="finger_right_joint",
        data=[0, 1, 0, 0, 0] + [0] * 7, solref=(0.004, 1.0),
    )
    for axis_name in ("x", "y", "z"):
        act = spec.add_actuator(
            name=f"arm_{axis_name}", target=f"gripper_{axis_name}", trntype=mujoco.mjtTrn.mjTRN_JOINT,
            forcelimited=1, forcerange=(-ARM_FORCE, ARM_FORCE),
        )
        act.set_to_position(kp=ARM_KP)
    act = spec.add_actuator(name="arm_yaw", target="gripper_yaw", trntype=mujoco.mjtTrn.mjTRN_JOINT)
    act.set_to_position(kp=YAW_KP)
    for side in ("left", "right"):
        act = spec.add_actuator(
            name=f"finger_{side}", target=f"finger_{side}_joint", trntype=mujoco.mjtTrn.mjTRN_JOINT,
            forcelimited=1, forcerange=(-gripper.grip_force, gripper.grip_force),
        )
        act.set_to_position(kp=jaw_stiffness)


def build_scene(
    target,
    gripper: Gripper,
    target_placement: Placement,
    distractors: list[tuple[object, Placement]] = (),
    camera: CameraPose = CameraPose(),
    image_size: tuple[int, int] = (128, 128),
    sleep: bool = True,
    jaw_stiffness: float = FINGER_KP,
) -> tuple[mujoco.MjModel, SceneHandles]:
    """Compile the episode's scene. Returns the model (nominal physics) and its handles. jaw_stiffness: the jaw
    servos' position gain (N/m, `TaskConfig.jaw_stiffness`)."""
    spec = mujoco.MjSpec()
    spec.modelname = "grasplift"
    spec.option.timestep = TIMESTEP
    # Semi-implicit Euler: 1.5x faster than implicitfast here, and stable because every servo's damping is joint
    # damping (integrated implicitly) rather than actuator kv.
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_EULER
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = 10.0  # stiff friction relative to normal force: little creep in a held grasp
    if sleep:
        # Objects at rest sleep (no dynamics, no collisions, no reported contacts) until something awake touches
        # them: ~25 % faster episodes, since the target rests untouched for most of the approach. The actuated
        # gripper never sleeps, so a held object never does either.
        spec.option.enableflags |= mujoco.mjtEnableBit.mjENBL_SLEEP
    spec.compiler.autolimits = True
    # MjData's arena defaults to 14 MB here, and allocating it was 0.7 ms of every reset; this small scene peaks far
    # below 4 MB even with the maximum clutter.
    spec.memory = 4 << 20
    spec.visual.global_.offwidth = max(640, image_size[1])
    spec.visual.global_.offheight = max(480, image_size[0])
    spec.visual.quality.shadowsize = 1024

    spec.worldbody.add_light(pos=(0.3, 0.3, 1.2), dir=(-0.25, -0.25, -1), diffuse=(0.7, 0.7, 0.7), castshadow=True)
    spec.worldbody.add_light(pos=(-0.4, -0.2, 1.0), dir=(0.3, 0.2, -1), diffuse=(0.3, 0.3, 0.3), castshadow=False)
    spec.worldbody.add_geom(
        name="table", type=mujoco.mjtGeom.mjGEOM_PLANE, pos=(0, 0, 0), size=(TABLE_HALF[0], TABLE_HALF[1], 0.01),
        rgba=(0.72, 0.66, 0.58, 1), contype=0, conaffinity=0,
    )
    spec.worldbody.add_geom(
        name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, pos=(0, 0, -0.6), size=(2, 2, 0.1),
        rgba=(0.35, 0.38, 0.42, 1), contype=0, conaffinity=0,
    )
    spec.worldbody.add_camera(
        name="snapshot", pos=camera.position, quat=look_at_quat(camera.position, camera.lookat), fovy=camera.fovy,
    )

    view_pos, view_at = (0.55, -0.45, 0.42), (0.0, 0.0, 0.06)
    spec.worldbody.add_camera(name="view", pos=view_pos, quat=look_at_quat(view_pos, view_at), fovy=45.0)

    _add_object(spec, "target", target, target_placement, rgba=(0.85, 0.35, 0.2, 1))
    distractor_names = []
    for i, (obj, placement) in enumerate(distractors):
        name = f"distractor_{i}"
        _add_object(spec, name, obj, placement, rgba=(0.45, 0.6, 0.35, 1))
        distractor_names.append(name)
    gripper_geoms = _add_gripper(spec, gripper)
    _add_actuators(spec, gripper, jaw_stiffness)

    objects = ["target", *distractor_names]
    material = {"table": MATERIAL_TABLE, **{g: MATERIAL_GRIPPER for g in gripper_geoms}}
    material.update({f"{o}_geom": MATERIAL_OBJECT for o in objects})
    pairs = []
    for i, obj in enumerate(objects):
        geom = f"{obj}_geom"
        pairs += [(geom, "table"), *[(geom, g) for g in gripper_geoms], *[(geom, f"{o}_geom") for o in objects[i + 1:]]]
    pairs += [(g, "table") for g in gripper_geoms]
    for geom1, geom2 in pairs:
        # condim 4 adds torsional friction, which keeps a pinched object from spinning about the closing axis.
        # Pad pairs report contacts from PAD_SENSE_GAP away (margin = gap: no force until touching), so the task can
        # tell a held object from a pad that momentarily rings off the surface.
        holds = geom2 in ("finger_left", "finger_right")
        bouncy = geom1 not in gripper_geoms and geom2 not in gripper_geoms
        spec.add_pair(
            geomname1=geom1, geomname2=geom2, condim=4 if holds else 3,
            friction=(1.0, 1.0, 0.002 if holds else 0.0, 0.0, 0.0),
            solref=(BOUNCE_TIMECONST if bouncy else PAIR_TIMECONST, 1.0), solimp=PAIR_SOLIMP,
            margin=PAD_SENSE_GAP if holds else 0.0, gap=PAD_SENSE_GAP if holds else 0.0,
        )

    model = spec.compile()
    body = lambda n: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n)  # noqa: E731
    geom = lambda n: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n)  # noqa: E731
    joint = lambda n: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n)  # noqa: E731
    actuator = lambda n: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, n)  # noqa: E731

    object_bodies = np.array([body(o) for o in objects])
    object_dofs = np.array([model.jnt_dofadr[joint(f"{o}_free")] + np.arange(6) for o in objects])
    # The compiler orders contact pairs its own way (not as added): read each pair's geoms back from the model.
    pairs = [(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, int(a)),
              mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, int(b)))
             for a, b in zip(model.pair_geom1, model.pair_geom2)]
    pair_geoms = np.stack([model.pair_geom1, model.pair_geom2], axis=1).astype(int)
    pair_materials = np.array([[material[a], material[b]] for a, b in pairs])
    # Restitution is the objects' and table's: rubber pads and the gripper's body meet everything critically damped.
    bouncy = np.array([a not in gripper_geoms and b not in gripper_geoms for a, b in pairs])
    physics_handles = PhysicsHandles(
        object_bodies=object_bodies,
        object_dofs=object_dofs,
        pair_materials=pair_materials,
        bouncy_pairs=bouncy,
        nominal_mass=model.body_mass[object_bodies].copy(),
        nominal_inertia=model.body_inertia[object_bodies].copy(),
        pair_timeconst=np.where(bouncy, BOUNCE_TIMECONST, PAIR_TIMECONST),
        pair_solimp=PAIR_SOLIMP,
    )
    handles = SceneHandles(
        target_body=body("target"),
        target_geom=geom("target_geom"),
        target_qpos=int(model.jnt_qposadr[joint("target_free")]),
        target_qvel=int(model.jnt_dofadr[joint("target_free")]),
        distractor_bodies=[body(n) for n in distractor_names],
        finger_geoms=(geom("finger_left"), geom("finger_right")),
        gripper_geoms=[geom(g) for g in gripper_geoms],
        table_geom=geom("table"),
        arm_qpos=np.array([model.jnt_qposadr[joint(f"gripper_{a}")] for a in ("x", "y", "z", "yaw")]),
        finger_qpos=np.array([model.jnt_qposadr[joint(f"finger_{s}_joint")] for s in ("left", "right")]),
        arm_actuators=np.array([actuator(f"arm_{a}") for a in ("x", "y", "z", "yaw")]),
        finger_actuators=np.array([actuator(f"finger_{s}") for s in ("left", "right")]),
        camera=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, "snapshot"),
        physics=physics_handles,
        pair_geoms=pair_geoms,
    )
    return model, handles
