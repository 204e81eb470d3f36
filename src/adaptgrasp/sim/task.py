"""GraspLift-v0: pick up and lift one object in a single attempt, under per-episode physics, object and gripper draws.

Task
    A floating parallel-jaw gripper (ideal Cartesian arm) must grasp the target object on the table and lift it.
    Control at 20 Hz (`CONTROL_DT`), physics at 2 ms (`TIMESTEP`), horizon `TaskConfig.horizon` (50) control steps.

Randomizations (every reset; all drawn from one numpy Generator derived from (seed, episode index))
    - physics: the 8 parameters of `physics.PARAM_NAMES`, uniform in `TaskConfig.physics_ranges`
      (`TaskConfig.randomize_physics=False` uses `physics.NOMINAL`);
    - target: one of `TaskConfig.object_families` x seeds in `TaskConfig.object_seeds` (or `object_ids`, or the meshes
      of `mesh_folder`), at a uniform planar position in +-`object_region` with uniform yaw;
    - gripper: a morphology id in `TaskConfig.gripper_ids` (default the first `n_grippers` training morphologies);
    - gripper start: open, TCP uniform in +-`tcp_start_xy` and `tcp_start_z`; yaw uniform in +-`start_yaw` (0: off);
    - clutter: `clutter` distractor objects from the same pool;
    - sensor: camera jitter and image noise of `TaskConfig.sensor`.
    `reset(options={"physics": {...}, "object": "box/3", "gripper": 7})` forces any of them.
    - drift: `reset(options={"drift": {"parameter": "mass_scale", "to": 3.0, "start": 10, "ramp": 5}})` moves one
      entry of the physics linearly within the episode (a payload taken on, a friction that changes, a gravity ramp);
      e follows it at every step, and the reset's info records it. A drifting mass keeps the crushing force the
      target had at reset (the load changes, not the material).

Success and failure (`info["failure"]`, None while running or on success)
    success: object >= `lift_height` above its resting height while both pads hold it, `success_hold_steps` steps in a
    row (terminated). Failures:
    - `slip`: held, then the object or the TCP rose >= 5 mm, then the hold was lost for 2 steps (terminated);
    - `missed`: fingers closed on nothing, never having lifted, then the TCP rose 3 cm: the attempt is spent
      (terminated);
    - `knocked_off`: the object left the table, or rose above 0.6 m unheld (terminated);
    - `sim_unstable`: MuJoCo reset a diverging state or the state went non-finite (terminated, never silently reset);
    - `insufficient_lift`: held at some point but not lifted enough by the horizon (truncated);
    - `no_grasp`: never held by the horizon (truncated).

Observation (Dict)
    p (3): object position minus TCP position (world frame, m); e (8): normalized physics context in
    `physics.PARAM_NAMES` order, constant in an episode; proprio (5): finger gap (m), TCP height (m) and the
    set-point minus the TCP position (m) (2 entries with `setpoint_error=False`, none with `proprioception=False`,
    the paper's example); force (8, only with `force_sensing=True`): the wrist force-torque reading, the wrench the
    gripper's contacts exert on it (force in N, torque in N m about the TCP, both in the gripper's frame: x along the
    fingers' width, y along the closing axis, z up; the gripper's own weight is compensated, like a tared sensor),
    then each jaw's force as its motor reports it (N, left and right: the finger servo's force, at most the gripper's
    force limit); `force_noise` adds Gaussian noise. The one-shot
    snapshot (RGB, depth, target mask, camera intrinsics and pose) is rendered once at reset and returned as
    `info["snapshot"]` of reset, never again.

Action (Box [-1, 1]^4, or ^5 with action_mode="pos_yaw")
    TCP displacement in the world frame, scaled to at most `max_displacement` per step, interpolated over the step;
    [yaw increment scaled to `max_yaw_step`]; gripper command g: -1 fully open, +1 fully closed (finger position
    targets; each finger's force is limited by the gripper's grip_force). Out-of-range values are clipped; NaN or inf
    raise ValueError.

Reward
    dense: sum_k w_k term_k over the named terms of `adaptgrasp.sim.rewards.TERMS` (each documented there), weights
    `TaskConfig.reward_weights`, each raw term in `info["reward_terms"]`, plus the success fill on the success step.
    sparse: the success term.
"""

from __future__ import annotations

import dataclasses
import math
from collections import OrderedDict

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from adaptgrasp.sim import physics as phys
from adaptgrasp.sim import rewards
from adaptgrasp.sim.config import TaskConfig
from adaptgrasp.sim.grippers import make_gripper
from adaptgrasp.sim.objects import Target, scan_mesh_folder, target_from_id
from adaptgrasp.sim.scene import (
    PAD_SENSE_GAP,
    TIMESTEP,
    CameraPose,
    Placement,
    build_scene,
    object_pose,
)
from adaptgrasp.sim.snapshot import (
    Snapshot,
    SnapshotRenderer,
    add_noise,
    camera_intrinsics,
)

CONTROL_DT = 0.05
SUBSTEPS = round(CONTROL_DT / TIMESTEP)
INTERPOLATION_CHUNKS = 5
"""The arm's set-point moves in this many equal increments per control step (a smooth velocity command)."""
FINGER_SPEED = 0.3
"""Maximum speed of each finger's set-point (m/s), like a real gripper's closing speed."""
SETPOINT_LEAD = 0.03
"""The arm set-point never runs further than this (m) from the measured TCP (no wind-up against obstacles)."""
SQUEEZE_MIN = 0.001
"""A finger squeezes when its set-point lies this far (m) past its position; a pad on the object then pushes it."""
SETTLE_STEPS = 10
"""Physics steps run at reset so contacts reach rest before the resting height is read."""
TABLE_LIMIT = 0.38
"""The object is knocked off once its centre leaves |x|, |y| <= this (m) or drops below the table top."""
WORKSPACE_TOP = 0.6
"""... or rises above this height (m) without being held (e.g. flung away at zero gravity)."""
FORCE_NOISE_ARM = 0.05
"""Lever (m) turning the force noise of `TaskConfig.force_noise` into the torque readings' (N m)."""
LIFT_STARTED = 0.005
"""A grasp counts as lifted once the object or the TCP has risen this far (m) since the grasp closed."""
TOUCH_GAP = 0.003
"""A gripper part this close (m) to the target counts as touching it, for `floated_away`."""
FAILURES = ("slip", "insufficient_lift", "missed", "knocked_off", "no_grasp", "sim_unstable")
SPACE_FAILURES = ("crushed", "floated_away")
"""Failure classes of the tasks whose targets break (`crush_strength` in e) or float (`TaskConfig.float_away`):
- `crushed`: a finger pressed on the target harder than its crushing force, averaged over a control step (the mean
  of 100 Hz samples; terminated);
- `floated_away`: touched by the gripper, not held, and moved `float_away` from where it rested (terminated)."""


class GraspLiftEnv(gym.Env):
    __doc__ = __doc__
    metadata = {"render_modes": ["rgb_array"], "render_fps": int(round(1 / CONTROL_DT))}

    def __init__(self, config: TaskConfig | None = None, render_mode: str | None = None, **overrides):
        config = (config or TaskConfig()).replace(**overrides) if overrides else (config or TaskConfig())
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.config = config
        self.render_mode = render_mode
        self.skipped_meshes: list[dict] = []  # files of config.mesh_folder it could not use, with the reason
        self._object_pool = self._build_object_pool(config)
        self._gripper_pool = list(config.gripper_ids) or list(range(config.n_grippers))
        self._targets: OrderedDict[str, Target] = OrderedDict()

        n_act = (5 if config.action_mode == "pos_yaw" else 4) + (1 if config.squeeze_action else 0)
        self.action_space = spaces.Box(-1.0, 1.0, (n_act,), dtype=np.float32)
        self.context_names = config.normalization_ranges.names
        obs = {
            "p": spaces.Box(-np.inf, np.inf, (3,), dtype=np.float32),
            "e": spaces.Box(-1.0, 1.0, (len(self.context_names),), dtype=np.float32),
        }
        if config.proprioception:
            obs["proprio"] = spaces.Box(-np.inf, np.inf, (5 if config.setpoint_error else 2,), dtype=np.float32)
        if config.force_sensing:
            obs["force"] = spaces.Box(-np.inf, np.inf, (8,), dtype=np.float32)
        self.observation_space = spaces.Dict(obs)

        self._base_seed: int | None = None
        self._episode = -1
        self._snapshot_renderer: SnapshotRenderer | None = None
        self._view_renderer: SnapshotRenderer | None = None
        self.model: mujoco.MjModel | None = None
        self.data: mujoco.MjData | None = None
        self.snapshot: Snapshot | None = None

    # ----------------------------------------------------------------------------------------------- pools
    def _build_object_pool(self, config: TaskConfig) -> list | None:
        """An explicit list of targets or ids, or None for the procedural families x seeds (indexed lazily)."""
        if config.mesh_folder is not None:  # validated (and scaled) here, before any episode
            targets, self.skipped_meshes = scan_mesh_folder(config.mesh_folder, strict=config.mesh_folder_strict)
            return targets
        if config.object_ids:
            for target_id in config.object_ids:
                target_from_id(target_id)  # fail now, with the id in the message
            return list(config.object_ids)
        return None

    def _pool_size(self) -> int:
        if self._object_pool is not None:
            return len(self._object_pool)
        start, stop = self.config.object_seeds
        return (stop - start) * len(self.config.object_families)

    def _pool_entry(self, index: int):
        if self._object_pool is not None:
            return self._object_pool[index]
        families = self.config.object_families
        return f"{families[index % len(families)]}/{self.config.object_seeds[0] + index // len(families)}"

    def _target(self, entry) -> Target:
        if isinstance(entry, Target):
            return entry
        target = self._targets.get(entry)
        if target is None:
            target = target_from_id(entry)
            self._targets[entry] = target
            if len(self._targets) > 2048:
                self._targets.popitem(last=False)
        return target

    def _resolve_object(self, value) -> Target:
        if isinstance(value, Target):
            return value
        if isinstance(value, str) and (value.lower().endswith(".obj") or value.lower().endswith(".stl")):
            from adaptgrasp.sim.objects import target_from_mesh_file

            return target_from_mesh_file(value)
        if isinstance(value, str):
            for entry in self._object_pool or ():
                if isinstance(entry, Target) and entry.id == value:
                    return entry
            return self._target(value)
        raise ValueError(f"options['object'] must be an object id 'family/seed' or a mesh path, got {value!r}")

    # ----------------------------------------------------------------------------------------------- reset
    def _next_episode(self, seed: int | None) -> tuple[int, int]:
        """(base seed, episode index) of the episode a reset with this seed starts."""
        if seed is not None:
            return int(seed), 0
        if self._base_seed is None:
            self._base_seed = int(np.random.SeedSequence().entropy % (2**63))
        return self._base_seed, self._episode + 1

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode. A reset that raises (bad options) leaves no episode running and no seed consumed."""
        self.data = None  # until this reset succeeds, step() refuses
        base_seed, episode = self._next_episode(seed)
        observation, info = self._reset(base_seed, episode, options)
        self._base_seed, self._episode = base_seed, episode
        super().reset(seed=seed)
        return observation, info

    def _reset(self, base_seed: int, episode: int, options: dict | None):
        options = dict(options or {})
        unknown = sorted(set(options) - {"physics", "object", "gripper", "drift"})
        if unknown:
            raise ValueError(f"unknown reset option(s) {unknown}; accepted: ['drift', 'gripper', 'object', 'physics']")
        drift = self._check_drift(options.get("drift"))
        rng = np.random.default_rng([base_seed, episode])
        cfg = self.config

        # Draw everything first, in a fixed order, so a forced option never shifts the other draws.
        params = phys.sample(rng, cfg.physics_ranges) if cfg.randomize_physics else phys.NOMINAL
        object_entry = self._pool_entry(int(rng.integers(self._pool_size())))
        gripper_id = self._gripper_pool[rng.integers(len(self._gripper_pool))]
        placement = Placement(*rng.uniform(-cfg.object_region, cfg.object_region, 2), rng.uniform(-math.pi, math.pi))
        tcp = np.array([*rng.uniform(-cfg.tcp_start_xy, cfg.tcp_start_xy, 2), rng.uniform(*cfg.tcp_start_z)])
        yaw0 = float(rng.uniform(-cfg.start_yaw, cfg.start_yaw)) if cfg.start_yaw > 0 else 0.0
        distractor_entries = [self._pool_entry(int(i)) for i in rng.integers(self._pool_size(), size=cfg.clutter)]
        distractor_places = self._place_distractors(rng, placement, cfg.clutter)
        camera = self._jittered_camera(rng)
        noise_rng = np.random.default_rng(rng.integers(2**63))
        self._force_rng = np.random.default_rng(rng.integers(2**63))  # drawn last: no other draw moves

        if "physics" in options:
            forced = options["physics"]
            if not isinstance(forced, dict):
                raise ValueError("options['physics'] must be a dict of physics parameter names to values")
            params = params.replace(**forced)
            phys.check_params(params)
        target = self._resolve_object(options["object"]) if "object" in options else self._target(object_entry)
        if cfg.target_mass is not None:
            target = dataclasses.replace(target, nominal_mass=cfg.target_mass, density=cfg.target_mass / target.volume)
        if "gripper" in options:
            gripper_id = options["gripper"]
        gripper = make_gripper(gripper_id, self.config.gripper_ranges)
        distractors = [(self._target(d), p) for d, p in zip(distractor_entries, distractor_places)]

        model, handles = build_scene(
            target, gripper, placement, distractors, camera, (cfg.sensor.height, cfg.sensor.width), cfg.sleep,
            cfg.jaw_stiffness,
        )
        data = mujoco.MjData(model)
        phys.apply(model, data, handles.physics, params)
        mujoco.mj_resetData(model, data)
        for body, (obj, place) in zip([handles.target_body, *handles.distractor_bodies],
                                      [(target, placement), *distractors]):
            joint = model.body_jntadr[body]
            pos, quat = object_pose(obj, place)
            data.qpos[model.jnt_qposadr[joint]:model.jnt_qposadr[joint] + 7] = [*pos, *quat]
        data.qpos[handles.arm_qpos] = [*tcp, yaw0]
        data.ctrl[handles.arm_actuators] = [*tcp, yaw0]
        data.ctrl[handles.finger_actuators] = 0.0
        mujoco.mj_step(model, data, nstep=SETTLE_STEPS)

        self.model, self.data, self.handles = model, data, handles
        # The gripper's joints and actuators are contiguous (scene.py adds them in order): slices beat fancy indexing,
        # and ctrl is exactly (x, y, z, yaw, finger_left, finger_right).
        self._arm_slice = slice(int(handles.arm_qpos[0]), int(handles.arm_qpos[0]) + 4)
        self._finger_slice = slice(int(handles.finger_qpos[0]), int(handles.finger_qpos[0]) + 2)
        assert list(handles.arm_actuators) == [0, 1, 2, 3] and list(handles.finger_actuators) == [4, 5]
        assert model.nu == 6
        self._physics_dict = params.to_dict()
        self.params, self.target, self.gripper = params, target, gripper
        self.e, saturated = phys.normalize(params, cfg.normalization_ranges)
        self.e_saturated = {n: bool(s) for n, s in zip(self.context_names, saturated)}
        self._crushing_force = params.crushing_force  # inf: unbreakable; a drifting mass leaves the material as it was
        self._drift = None if drift is None else {**drift, "from": float(getattr(params, drift["parameter"]))}
        self._scratch = None
        self._crushed = False
        self._touched = False
        self._rest_pos = data.xpos[handles.target_body].copy()
        self._setpoint = np.array([*tcp, yaw0])
        self._finger_setpoint = 0.0
        self._rest_z = float(data.xpos[handles.target_body][2])
        self._grasp_width = float(min(target.extents[0], target.extents[1]))
        self._steps = 0
        self._success_streak = 0
        self._ever_grasped = False
        self._grasp_tcp_z = math.inf
        self._was_lifted = False
        self._lost_streak = 0
        self._closed_empty_min_z: float | None = None
        self._failure: str | None = None
        self.q0 = np.array([math.cos(yaw0 / 2), 0.0, 0.0, math.sin(yaw0 / 2)])

        state = self._evaluate(unstable=abs(data.time - SETTLE_STEPS * TIMESTEP) > 0.5 * TIMESTEP)
        if self._failure is not None:  # e.g. forced gravity so strong the object falls through the table
            self.data = None
            raise ValueError(f"these physics end the episode while it settles ({self._failure}): {params.to_dict()}")
        self._last_p = state["p"]
        info = self._info(state, None, reset=True)
        if cfg.snapshot:
            self.snapshot = self._render_snapshot(noise_rng, camera)
            info["snapshot"] = self.snapshot.as_dict()
        else:
            self.snapshot = None
        return self._observation(state), info

    def _place_distractors(self, rng: np.random.Generator, target: Placement, k: int) -> list[Placement]:
        placed: list[Placement] = []
        region = self.config.object_region + 0.08
        for _ in range(k):
            for _attempt in range(200):
                x, y = rng.uniform(-region, region, 2)
                if all(math.hypot(x - p.x, y - p.y) >= 0.1 for p in [target, *placed]):
                    break
            else:
                raise RuntimeError(f"could not place {k} distractors without overlap; lower clutter")
            placed.append(Placement(float(x), float(y), float(rng.uniform(-math.pi, math.pi))))
        return placed

    def _jittered_camera(self, rng: np.random.Generator) -> CameraPose:
        cam, sensor = self.config.camera, self.config.sensor
        offsets = rng.normal(size=7)  # always drawn, so jitter settings never shift later draws
        return CameraPose(
            position=tuple(np.add(cam.position, sensor.position_jitter * offsets[:3])),
            lookat=tuple(np.add(cam.lookat, sensor.lookat_jitter * offsets[3:6])),
            fovy=float(np.clip(cam.fovy + sensor.fovy_jitter * offsets[6], 5.0, 150.0)),
        )

    def _render_snapshot(self, rng: np.random.Generator, camera: CameraPose) -> Snapshot:
        sensor = self.config.sensor
        if self._snapshot_renderer is None:
            self._snapshot_renderer = SnapshotRenderer(sensor.width, sensor.height, sensor.shadows)
        rgb, depth, mask = self._snapshot_renderer.render(self.model, self.data, self.handles.camera,
                                                          [self.handles.target_geom])
        rgb, depth = add_noise(rng, rgb, depth, sensor)
        cam = self.handles.camera
        return Snapshot(
            rgb=rgb, depth=depth, segmentation=mask,
            intrinsics=camera_intrinsics(camera.fovy, sensor.width, sensor.height),
            camera_position=self.data.cam_xpos[cam].copy(),
            camera_rotation=self.data.cam_xmat[cam].reshape(3, 3).copy(),
        )

    # ----------------------------------------------------------------------------------------------- step
    def step(self, action):
        if self.data is None:
            raise RuntimeError("call reset() before step()")
        if self._failure is not None or self._success_streak >= self.config.success_hold_steps:
            raise RuntimeError("the episode has ended; call reset()")
        action = np.asarray(action, dtype=np.float64)
        if action.shape != self.action_space.shape:
            raise ValueError(f"action must have shape {self.action_space.shape}, got {action.shape}")
        act = action.tolist()
        if not math.isfinite(sum(act)):  # any NaN or inf makes the sum non-finite
            raise ValueError(f"action must be finite, got {act}")
        act = [min(max(v, -1.0), 1.0) for v in act]
        cfg, model, data = self.config, self.model, self.data
        if self._drift is not None:
            self._follow_drift()

        # Python floats, not numpy: a handful of scalars per step, where numpy's per-call cost dominates.
        tcp = data.qpos[self._arm_slice].tolist()
        start = self._setpoint.tolist()
        scale = cfg.max_displacement
        goal = [min(max(start[i] + scale * act[i], tcp[i] - SETPOINT_LEAD), tcp[i] + SETPOINT_LEAD) for i in range(3)]
        goal[2] = max(goal[2], -0.02)
        goal.append(start[3] + cfg.max_yaw_step * act[3] if cfg.action_mode == "pos_yaw" else start[3])
        grip = act[4 if cfg.action_mode == "pos_yaw" else 3]
        if cfg.squeeze_action:  # the jaws' force limit, log-spaced over squeeze_range
            low, high = cfg.squeeze_range
            squeeze = low * (high / low) ** ((act[-1] + 1.0) / 2.0)
            model.actuator_forcerange[4:6] = (-squeeze, squeeze)
        finger_goal = (grip + 1.0) / 2.0 * self.gripper.max_aperture / 2.0
        finger_step = FINGER_SPEED * CONTROL_DT / INTERPOLATION_CHUNKS
        finger = self._finger_setpoint
        descent_while_closing = max(0.0, -act[2]) if finger_goal > finger else 0.0
        ctrl = data.ctrl
        expected_time = data.time + SUBSTEPS * TIMESTEP
        pad_forces = 0.0
        for k in range(1, INTERPOLATION_CHUNKS + 1):
            f = k / INTERPOLATION_CHUNKS
            finger += min(max(finger_goal - finger, -finger_step), finger_step)
            ctrl[:] = (start[0] + (goal[0] - start[0]) * f, start[1] + (goal[1] - start[1]) * f,
                       start[2] + (goal[2] - start[2]) * f, start[3] + (goal[3] - start[3]) * f, finger, finger)
            mujoco.mj_step(model, data, nstep=SUBSTEPS // INTERPOLATION_CHUNKS)
            if (self._crushing_force < math.inf and not self._crushed) or (cfg.float_away is not None
                                                                            and not self._touched):
                pad_force, touching = self._target_contacts()  # at 100 Hz: a touch may end within the step
                pad_forces += pad_force
                self._touched |= touching
        # Crushed by the pad force sustained over the step (its 100 Hz mean), not by a sample of it: a first
        # contact's 2-6 ms spike (up to ~2.5x the squeeze, measured) is the soft contact's penetration recovery, set
        # by its solver parameters, and a cellular material collapses under a sustained load.
        self._crushed |= pad_forces / INTERPOLATION_CHUNKS > self._crushing_force
        # MuJoCo answers a diverging state (bad qacc) by resetting data, which rewinds the clock: catch it here.
        unstable = abs(data.time - expected_time) > 0.5 * TIMESTEP
        self._finger_setpoint = finger
        self._setpoint = np.array(goal)
        self._steps += 1

        state = self._evaluate(unstable)
        if unstable:  # MuJoCo's automatic reset state means nothing: report the last finite observation
            state["p"] = self._last_p
        self._last_p = state["p"]
        outcome = rewards.StepOutcome(
            distance=math.sqrt(float(state["p"] @ state["p"])), held=state["grasped"],
            lift_fraction=min(max(state["lift"] / cfg.lift_height, 0.0), 1.0), success=state["success"],
            touching=any(state["pads"]), closing_descent=descent_while_closing, lift_command=float(act[2]))
        terms = rewards.terms(outcome)
        if cfg.reward_mode == "dense":
            reward = rewards.dense_reward(terms, cfg.reward_weights, cfg.horizon - self._steps, cfg.fill_discount)
        else:
            reward = terms["success"]
        terminated = state["success"] or self._failure is not None
        truncated = (not terminated) and self._steps >= cfg.horizon
        if truncated:
            self._failure = "insufficient_lift" if self._ever_grasped else "no_grasp"
        info = self._info(state, terms)
        return self._observation(state), float(reward), bool(terminated), bool(truncated), info

    def _pads_touching(self) -> tuple[bool, bool]:
        """Whether each finger pad is within scene.PAD_SENSE_GAP of the target."""
        data, h = self.data, self.handles
        n = data.ncon
        if n == 0:
            return False, False
        contact = data.contact
        # Plain lists: for the handful of contacts here, Python beats numpy's per-call overhead several times over.
        geoms, dists = contact.geom[:n].tolist(), contact.dist[:n].tolist()
        target, (left, right) = h.target_geom, h.finger_geoms
        touching = {a + b - target for (a, b), dist in zip(geoms, dists) if dist < PAD_SENSE_GAP and target in (a, b)}
        return left in touching, right in touching

    def _target_contacts(self) -> tuple[float, bool]:
        """(the larger of the two pads' normal forces on the target now, N, each summed over its contact points;
        whether any part of the gripper is within TOUCH_GAP of the target)."""
        data, h = self.data, self.handles
        target, gripper = h.target_geom, set(h.gripper_geoms)
        wrench, pads, touching = np.zeros(6), dict.fromkeys(h.finger_geoms, 0.0), False
        for i in range(data.ncon):
            a, b = data.contact.geom[i]
            other = b if a == target else a if b == target else None
            if other not in gripper:
                continue
            touching |= bool(data.contact.dist[i] < TOUCH_GAP)
            if other in pads:
                mujoco.mj_contactForce(self.model, data, i, wrench)
                pads[other] += float(wrench[0])
        return max(pads.values()), touching

    def _evaluate(self, unstable: bool = False) -> dict:
        """Compute the episode's state once per step; reward, termination and info all read it."""
        data, h, cfg = self.data, self.handles, self.config
        if not unstable and not math.isfinite(float(data.qpos @ data.qpos) + float(data.qvel @ data.qvel)):
            unstable = True  # a NaN or inf anywhere in the state (or a state so large it overflows)
        # Python floats from here on: for a dozen scalars they are several times cheaper than numpy calls.
        obj = data.xpos[h.target_body].tolist()
        tcp = data.qpos[self._arm_slice].tolist()[:3]
        if unstable:
            obj, tcp = np.nan_to_num(obj).tolist(), np.nan_to_num(tcp).tolist()
        left, right = (False, False) if unstable else self._pads_touching()
        qf = data.qpos[self._finger_slice].tolist()
        # Held: both pads on the object while the fingers are still commanded to squeeze (set-point past the pads).
        squeezing = self._finger_setpoint > max(qf[0], qf[1]) + SQUEEZE_MIN
        grasped = left and right and squeezing
        lift = obj[2] - self._rest_z
        gap = self.gripper.max_aperture - qf[0] - qf[1]
        success = False
        if unstable:
            self._failure = "sim_unstable"
        else:
            if grasped and not self._ever_grasped:
                self._grasp_tcp_z = tcp[2]
            self._ever_grasped |= grasped
            self._success_streak = self._success_streak + 1 if (grasped and lift >= cfg.lift_height) else 0
            success = self._success_streak >= cfg.success_hold_steps
            if self._ever_grasped and (
                (grasped and lift >= LIFT_STARTED) or tcp[2] - self._grasp_tcp_z >= LIFT_STARTED
            ):
                self._was_lifted = True  # the gripper rose with (or after) the grasp: losing it now is a slip
            self._lost_streak = 0 if grasped else self._lost_streak + 1
            self._touched |= left or right
            closed_empty = (not grasped) and gap < 0.5 * self._grasp_width
            if closed_empty:
                low = tcp[2] if self._closed_empty_min_z is None else min(self._closed_empty_min_z, tcp[2])
                self._closed_empty_min_z = low
            else:
                self._closed_empty_min_z = None
            if not success:
                if (abs(obj[0]) > TABLE_LIMIT or abs(obj[1]) > TABLE_LIMIT or obj[2] < -0.02
                        or (obj[2] > WORKSPACE_TOP and not grasped)):
                    self._failure = "knocked_off"
                elif self._crushed:
                    self._failure = "crushed"
                elif (cfg.float_away is not None and self._touched and not grasped
                      and math.dist(obj, self._rest_pos.tolist()) >= cfg.float_away):
                    self._failure = "floated_away"
                elif self._was_lifted and self._lost_streak >= 2:
                    self._failure = "slip"
                elif closed_empty and not self._was_lifted and tcp[2] > self._closed_empty_min_z + 0.03:
                    self._failure = "missed"
        self._last_state = state = {
            "p": np.array([obj[0] - tcp[0], obj[1] - tcp[1], obj[2] - tcp[2]], dtype=np.float32),
            "grasped": grasped, "lift": lift, "gap": gap, "tcp_z": tcp[2],
            "success": success, "pads": (left, right),
        }
        return state

    def _observation(self, state: dict) -> dict[str, np.ndarray]:
        obs = {"p": state["p"], "e": self.e.copy()}
        if self.config.proprioception:
            proprio = [state["gap"], state["tcp_z"]]
            if self.config.setpoint_error:
                proprio += (self._setpoint[:3] - self.data.qpos[self._arm_slice][:3]).tolist()
            obs["proprio"] = np.array(proprio, dtype=np.float32)
        if self.config.force_sensing:
            obs["force"] = self._force_reading()
        return obs

    def _force_reading(self) -> np.ndarray:
        """The wrist wrench of the gripper's contacts (gripper frame) and each jaw's force, with noise."""
        model, data, h = self.model, self.data, self.handles
        gripper_geoms = set(h.gripper_geoms)
        tcp = data.qpos[self._arm_slice][:3]
        force, torque = np.zeros(3), np.zeros(3)
        wrench = np.zeros(6)
        for i in range(data.ncon):
            contact = data.contact[i]
            ours = [g for g in (contact.geom1, contact.geom2) if g in gripper_geoms]
            if len(ours) != 1:  # (inactive contacts, e.g. within a pad's sensing margin, carry no force)
                continue
            mujoco.mj_contactForce(model, data, i, wrench)
            frame = contact.frame.reshape(3, 3)  # rows: the contact normal (geom1 -> geom2) and two tangents
            on_geom2 = frame.T @ wrench[:3]  # the force geom1 exerts on geom2, world frame
            on_gripper = on_geom2 if ours[0] == contact.geom2 else -on_geom2
            force += on_gripper
            torque += np.cross(contact.pos - tcp, on_gripper)
        yaw = float(data.qpos[self._arm_slice][3])
        c, s = math.cos(yaw), math.sin(yaw)
        to_gripper = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
        squeeze = np.abs(data.actuator_force[h.finger_actuators])  # what each jaw motor reports: >= 0, closing
        reading = np.concatenate([to_gripper @ force, to_gripper @ torque, squeeze])
        if self.config.force_noise:
            scale = np.r_[np.ones(3), np.full(3, FORCE_NOISE_ARM), np.ones(2)] * self.config.force_noise
            reading = reading + self._force_rng.normal(0.0, scale)
        return reading.astype(np.float32)

    def _check_drift(self, drift: dict | None) -> dict | None:
        """A reset's drift option: {"parameter": an entry of e (not crush_strength), "to": its value at the end,
        "start": the step (0-based) whose physics first differ, "ramp": steps over which it moves linearly (0: a step
        change)}."""
        if drift is None:
            return None
        if not isinstance(drift, dict) or set(drift) - {"parameter", "to", "start", "ramp"} or "parameter" not in drift \
                or "to" not in drift:
            raise ValueError("options['drift'] must be a dict with 'parameter' and 'to', and optionally 'start' and "
                             f"'ramp', got {drift!r}")
        name = drift["parameter"]
        drifting = [n for n in self.context_names if n != "crush_strength"]
        if name not in drifting:
            raise ValueError(f"drift parameter must be one of {drifting}, got {name!r}")
        drift = {"parameter": name, "to": float(drift["to"]), "start": drift.get("start", 0), "ramp": drift.get("ramp", 0)}
        phys.check_params(phys.NOMINAL.replace(**{name: drift["to"]}))
        for key in ("start", "ramp"):
            value = drift[key]
            if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= self.config.horizon:
                raise ValueError(f"drift {key} must be an integer in [0, horizon={self.config.horizon}], got {value!r}")
        return drift

    def _follow_drift(self) -> None:
        """The drifting parameter's value for the step about to be taken, written into the model when it moved."""
        d = self._drift
        share = min(max((self._steps - d["start"] + 1) / (d["ramp"] + 1), 0.0), 1.0)
        value = d["from"] + (d["to"] - d["from"]) * share
        if value == getattr(self.params, d["parameter"]):
            return
        self.params = self.params.replace(**{d["parameter"]: value})
        if self._scratch is None:  # mj_setConst works on a data of its own: this episode's state stays untouched
            self._scratch = mujoco.MjData(self.model)
        phys.apply(self.model, self._scratch, self.handles.physics, self.params)
        self._physics_dict = self.params.to_dict()
        self.e, saturated = phys.normalize(self.params, self.config.normalization_ranges)
        self.e_saturated = {n: bool(s) for n, s in zip(self.context_names, saturated)}

    def _info(self, state: dict, terms, reset: bool = False) -> dict:
        info = {
            "success": bool(state["success"]),
            "is_success": bool(state["success"]),
            "is_grasped": bool(state["grasped"]),
            "lift_height": state["lift"],
            "failure": self._failure,
            "physics": dict(self._physics_dict),
            "e": self.e.copy(),
            "e_saturated": any(self.e_saturated.values()),
            "object_id": self.target.id,
            "gripper_id": self.gripper.id,
            "elapsed_steps": self._steps,
        }
        if reset:
            if self._drift is not None:
                info["drift"] = dict(self._drift)
            info["q0"] = self.q0.copy()
            info["gripper_params"] = self.gripper.normalized()
            info["tcp_start"] = self._setpoint[:3].copy()
        else:
            info["reward_terms"] = terms
        return info

    # ----------------------------------------------------------------------------------------------- render
    def render(self):
        if self.render_mode != "rgb_array" or self.data is None:
            return None
        if self._view_renderer is None:
            self._view_renderer = SnapshotRenderer(320, 240, shadows=True)
        view = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, "view")
        rgb, _, _ = self._view_renderer.render(self.model, self.data, view, [self.handles.target_geom])
        return rgb

    def close(self):
        for renderer in (self._snapshot_renderer, self._view_renderer):
            if renderer is not None:
                renderer.close()
        self._snapshot_renderer = self._view_renderer = None
        super().close()
