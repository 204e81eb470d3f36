"""Each randomized physical parameter, measured in simulation, plus sampling and normalization contracts."""

import math

import mujoco
import numpy as np
import pytest

from adaptgrasp.sim import physics as phys
from adaptgrasp.sim.task import GraspLiftEnv

FAR = (0.3, 0.3)  # outside the gripper's reach, so only table and object interact


@pytest.fixture(scope="module")
def env():
    env = GraspLiftEnv(snapshot=False, sleep=False)  # a sleeping object reports no contacts
    yield env
    env.close()


def place(env, physics: dict, obj="box/0", z=None, xy=FAR, quat=None):
    """Reset with forced physics, then move the target to xy (and height z) at rest."""
    env.reset(seed=0, options={"physics": physics, "object": obj})
    m, d, h = env.model, env.data, env.handles
    adr = h.target_qpos
    d.qpos[adr:adr + 2] = xy
    if z is not None:
        d.qpos[adr + 2] = z
    if quat is not None:
        d.qpos[adr + 3:adr + 7] = quat
    d.qvel[h.target_qvel:h.target_qvel + 6] = 0
    mujoco.mj_forward(m, d)
    return m, d, h


def test_free_fall_acceleration_equals_gravity(env):
    for g in (-7.0, -9.81, -11.0, -1.62):
        m, d, h = place(env, {"gravity_z": g, "damping_lin": 0.0, "damping_ang": 0.0}, z=0.6)
        mujoco.mj_step(m, d, nstep=100)
        t = 100 * m.opt.timestep
        accel = d.qvel[h.target_qvel + 2] / t
        assert accel == pytest.approx(g, rel=0.02)


def test_resting_contact_force_equals_weight(env):
    for scale, g in ((0.6, -7.0), (1.0, -9.81), (1.6, -11.0)):
        m, d, h = place(env, {"mass_scale": scale, "gravity_z": g})
        mujoco.mj_step(m, d, nstep=500)
        wrench, normal = np.zeros(6), 0.0
        for i in range(d.ncon):
            c = d.contact[i]
            if {c.geom1, c.geom2} == {h.target_geom, h.table_geom}:
                mujoco.mj_contactForce(m, d, i, wrench)
                normal += wrench[0]
        weight = env.target.nominal_mass * scale * abs(g)
        assert m.body_mass[h.target_body] == pytest.approx(env.target.nominal_mass * scale, rel=1e-9)
        assert normal == pytest.approx(weight, rel=0.02)


@pytest.mark.parametrize("rate", [0.1, 0.4])
def test_linear_velocity_decays_exponentially(env, rate):
    m, d, h = place(env, {"gravity_z": 0.0, "damping_lin": rate, "damping_ang": 0.0}, z=0.5)
    d.qvel[h.target_qvel:h.target_qvel + 3] = (0.2, -0.1, 0.05)
    mujoco.mj_step(m, d, nstep=500)  # 1 s
    speed = np.linalg.norm(d.qvel[h.target_qvel:h.target_qvel + 3])
    assert speed == pytest.approx(np.linalg.norm((0.2, -0.1, 0.05)) * math.exp(-rate * 1.0), rel=0.05)


@pytest.mark.parametrize("obj", ["box/0", "morphed_cube/3"])
@pytest.mark.parametrize("rate", [0.1, 0.4])
def test_angular_velocity_decays_exponentially(env, obj, rate):
    m, d, h = place(env, {"gravity_z": 0.0, "damping_lin": 0.0, "damping_ang": rate}, obj=obj, z=0.5)
    for axis in range(3):  # spin about each principal axis (the body frame is the principal frame)
        w0 = np.zeros(3)
        w0[axis] = 2.0
        d.qvel[h.target_qvel + 3:h.target_qvel + 6] = w0
        start = d.time
        mujoco.mj_step(m, d, nstep=500)
        w = d.qvel[h.target_qvel + 3:h.target_qvel + 6]
        assert np.linalg.norm(w) == pytest.approx(2.0 * math.exp(-rate * (d.time - start)), rel=0.05)


def rebound_height(env, restitution, drop=0.1, obj="box/0"):
    m, d, h = place(env, {"restitution": restitution, "damping_lin": 0.0, "damping_ang": 0.0, "gravity_z": -9.81},
                    obj=obj)
    rest_z = d.qpos[h.target_qpos + 2]
    d.qpos[h.target_qpos + 2] = rest_z + drop
    mujoco.mj_forward(m, d)
    heights, bounced = [], False
    for _ in range(1500):
        mujoco.mj_step(m, d)
        vz = d.qvel[h.target_qvel + 2]
        if vz > 0:
            bounced = True
        if bounced:
            heights.append(d.qpos[h.target_qpos + 2] - rest_z)
            if vz < 0:
                break
    return max(heights) if heights else 0.0


@pytest.mark.parametrize("obj", ["box/0", "cylinder/2", "morphed_cube/5"])
@pytest.mark.parametrize("restitution", [0.1, 0.2, 0.4])
def test_dropped_object_rebounds_to_restitution_squared(env, restitution, obj):
    height = rebound_height(env, restitution, obj=obj)
    assert height == pytest.approx(restitution**2 * 0.1, rel=0.15)


def test_no_rebound_at_zero_restitution(env):
    assert rebound_height(env, 0.0) < 0.02 * 0.1**2 * 0.1 + 1e-4


@pytest.mark.parametrize("mu_obj,mu_table", [(0.2, 0.3), (0.6, 0.6), (1.2, 1.0)])
def test_sliding_starts_at_pair_friction_times_normal_force(env, mu_obj, mu_table):
    m, d, h = place(env, {"mu_obj": mu_obj, "mu_table": mu_table, "gravity_z": -9.81, "mass_scale": 1.0})
    mujoco.mj_step(m, d, nstep=200)
    weight = m.body_mass[h.target_body] * 9.81
    expected = (mu_obj + mu_table) / 2 * weight  # the pair's coefficient is the mean of the two
    start_x = d.xpos[h.target_body][0]
    ramp = np.linspace(0.5, 1.5, 101) * expected
    onset = None
    for force in ramp:  # push through the centre of mass, slowly increasing
        d.xfrc_applied[h.target_body, 0] = force
        mujoco.mj_step(m, d, nstep=25)
        if d.xpos[h.target_body][0] - start_x > 0.002:
            onset = force
            break
    assert onset is not None
    assert onset == pytest.approx(expected, rel=0.10)


def test_sampled_parameters_lie_in_their_ranges():
    rng = np.random.default_rng(0)
    ranges = phys.PAPER_RANGES
    draws = np.array([phys.sample(rng, ranges).as_array() for _ in range(2000)])
    assert np.all(draws >= ranges.lows()) and np.all(draws <= ranges.highs())
    # and they use the whole range
    span = (draws.max(0) - draws.min(0)) / (ranges.highs() - ranges.lows())
    assert np.all(span > 0.95)


def test_a_resting_object_sleeps_and_wakes_when_touched():
    from adaptgrasp.sim.scripted import ScriptedController

    env = GraspLiftEnv(snapshot=False, randomize_physics=False, object_ids=("box/0",), gripper_ids=(0,))
    env.reset(seed=0)
    for _ in range(10):  # hover without moving: the untouched object falls asleep
        env.step(np.array([0.0, 0.0, 0.0, -1.0]))
    assert not env.data.body_awake[env.handles.target_body]
    controller = ScriptedController("fixed")
    controller.reset(env)
    done, info = False, {}
    while not done:
        _, _, terminated, truncated, info = env.step(controller.act(env))
        done = terminated or truncated
    assert info["success"] and env.data.body_awake[env.handles.target_body]
    env.close()


def test_nothing_compounds_over_resets():
    env = GraspLiftEnv(snapshot=False, object_ids=("box/0",), gripper_ids=(0,))
    env.reset(seed=1)
    for _ in range(1000):
        _, info = env.reset()
    params = phys.PhysicsParams(**info["physics"])
    h, m = env.handles, env.model
    assert m.body_mass[h.target_body] == pytest.approx(env.target.nominal_mass * params.mass_scale, rel=1e-12)
    assert m.opt.gravity[2] == params.gravity_z
    assert m.dof_damping[h.target_qvel] == pytest.approx(params.damping_lin * m.body_mass[h.target_body], rel=1e-12)
    table_pair = [i for i, (a, b) in enumerate(h.pair_geoms) if {a, b} == {h.target_geom, h.table_geom}][0]
    assert m.pair_friction[table_pair, 0] == pytest.approx((params.mu_obj + params.mu_table) / 2, rel=1e-12)
    env.close()


def test_apply_is_idempotent_from_nominal(env):
    env.reset(seed=2)
    m, d, h = env.model, env.data, env.handles
    params = phys.PhysicsParams(mass_scale=1.5, damping_lin=0.3)
    phys.apply(m, d, h.physics, params)
    first = (m.body_mass.copy(), m.body_inertia.copy(), m.dof_damping.copy(), m.pair_friction.copy())
    for _ in range(5):
        phys.apply(m, d, h.physics, params)
    for before, after in zip(first, (m.body_mass, m.body_inertia, m.dof_damping, m.pair_friction)):
        np.testing.assert_array_equal(before, after)


def test_normalization_matches_equation():
    ranges = phys.PAPER_RANGES
    e, saturated = phys.normalize(phys.PhysicsParams(mu_obj=0.2, mu_table=1.0, mu_gripper=1.3, mass_scale=1.1,
                                                      gravity_z=-9.0, restitution=0.05, damping_lin=0.1,
                                                      damping_ang=0.4), ranges)
    np.testing.assert_allclose(e, [-1.0, 1.0, 0.0, 0.0, 0.0, -0.5, -0.5, 1.0], atol=1e-6)
    assert not saturated.any()
    e, saturated = phys.normalize(phys.NOMINAL.replace(gravity_z=-1.62, mass_scale=3.0), ranges)
    assert e[4] == 1.0 and e[3] == 1.0 and saturated[3] and saturated[4] and saturated.sum() == 2
    log_ranges = phys.PhysicsRanges(transform={"mass_scale": "log"})
    e, _ = phys.normalize(phys.NOMINAL.replace(mass_scale=math.sqrt(0.6 * 1.6)), log_ranges)
    assert e[3] == pytest.approx(0.0, abs=1e-6)


def test_restitution_damping_ratio_formula():
    for e in (0.05, 0.1, 0.2, 0.5):
        zeta = phys.restitution_to_dampratio(e)
        assert math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2)) == pytest.approx(e, rel=1e-12)
    assert phys.restitution_to_dampratio(0.0) == 1.0


@pytest.mark.parametrize("bounds,match", [
    ({"mu_obj": (1.0, 0.5)}, "mu_obj.*min must be <= max"),
    ({"mu_table": (0.0, 0.5)}, "mu_table.*friction must be > 0"),
    ({"mass_scale": (-1.0, 1.0)}, "mass_scale.*mass scale must be > 0"),
    ({"gravity_z": (float("nan"), 1.0)}, "gravity_z.*finite"),
    ({"restitution": (0.0, 0.9)}, r"restitution.*\[0, 0.45\]"),
    ({"damping_lin": (-0.1, 0.2)}, "damping_lin.*>= 0"),
])
def test_invalid_ranges_are_rejected(bounds, match):
    with pytest.raises(ValueError, match=match):
        phys.PAPER_RANGES.with_bounds(**bounds)


def test_unknown_names_are_rejected():
    with pytest.raises(ValueError, match="unknown physics parameter"):
        phys.PAPER_RANGES.with_bounds(friction=(0.1, 0.2))
    with pytest.raises(ValueError, match="unknown physics parameter"):
        phys.NOMINAL.replace(gravity=0.0)
    with pytest.raises(ValueError, match="physics.mass_scale must be > 0"):
        phys.check_params(phys.NOMINAL.replace(mass_scale=0.0))


def _held_still(gravity_z: float, seed: int, **config):
    """The oracle's grasp, lifted 3 cm, then held still (closed, no motion) for 12 steps: the last 5 readings."""
    from adaptgrasp.sim.scripted import ScriptedController
    from adaptgrasp.sim.task import GraspLiftEnv

    env = GraspLiftEnv(snapshot=False, randomize_physics=False, force_sensing=True, start_yaw=1.0, **config)
    env.reset(seed=seed, options={"physics": {"gravity_z": gravity_z}})
    controller = ScriptedController("fixed")
    controller.reset(env)
    for _ in range(env.config.horizon):
        *_, info = env.step(controller.act(env))
        if info["is_grasped"] and info["lift_height"] > 0.03:
            break
    readings = [env.step(np.array([0.0, 0.0, 0.0, 1.0]))[0]["force"] for _ in range(12)]
    assert env.step(np.array([0.0, 0.0, 0.0, 1.0]))[-1]["is_grasped"]
    mass, grip = env.target.nominal_mass * env.params.mass_scale, env.gripper.grip_force
    env.close()
    return np.array(readings[-5:]), mass, grip


@pytest.mark.parametrize("gravity_z", [-9.81, -3.71, -1.62, -0.1])
def test_a_held_resting_target_weighs_m_g_on_the_wrist_and_the_pads_squeeze_at_the_force_limit(gravity_z):
    """The wrist force-torque reading (the gripper's contact wrench, gravity-compensated like a tared sensor) of a
    target held still reads its weight m |g| straight down, in every gravity from Earth to near microgravity, within
    1 % (plus 1 mN); a symmetric pinch puts no torque on the wrist; each jaw reports the gripper's force limit, at
    which its position servo saturates while it squeezes (its set-point lies past the pads)."""
    readings, mass, grip = _held_still(gravity_z, seed=0)
    force, torque, pads = readings[:, :3].mean(0), readings[:, 3:6].mean(0), readings[:, 6:].mean(0)
    weight = mass * abs(gravity_z)
    assert force[2] == pytest.approx(-weight, rel=0.01, abs=1e-3)
    assert np.abs(force[:2]).max() < 0.01 * weight + 1e-3 and np.abs(torque).max() < 1e-3
    assert pads == pytest.approx([grip, grip], rel=0.002)


def test_force_noise_is_gaussian_with_the_configured_std_and_off_by_default():
    clean, _, _ = _held_still(-9.81, seed=1)
    noisy, _, _ = _held_still(-9.81, seed=1, force_noise=0.5)
    spread = (noisy - clean)[:, [0, 1, 2, 6, 7]]
    assert 0.2 < spread.std() < 1.0 and np.abs((noisy - clean)[:, 3:6]).max() < 0.5 * 0.05 * 5
    from adaptgrasp.sim.config import TaskConfig
    from adaptgrasp.sim.task import GraspLiftEnv

    assert "force" not in GraspLiftEnv(snapshot=False).observation_space.spaces  # the paper's task: no force entry
    sensing = GraspLiftEnv(snapshot=False, force_sensing=True)
    obs, _ = sensing.reset(seed=2)  # open, in the air, touching nothing
    assert sensing.observation_space.contains(obs) and np.abs(obs["force"]).max() < 1e-6
    sensing.close()
    with pytest.raises(ValueError, match=r"force_noise must lie in \[0, 10\] N"):
        TaskConfig(force_noise=-1.0)


def test_each_contact_pair_gets_the_mean_friction_of_its_two_materials():
    # MuJoCo's compiler orders explicit pairs its own way: a pad on the target must get the target's and the pad's
    # friction (not the table's), with distractors too
    env = GraspLiftEnv(snapshot=False, clutter=2)
    env.reset(seed=1, options={"physics": {"mu_obj": 0.2, "mu_table": 0.6, "mu_gripper": 1.0}})
    model, h = env.model, env.handles
    objects = {h.target_geom, *[model.body_geomadr[b] for b in h.distractor_bodies]}
    material = {g: 0.2 for g in objects} | {h.table_geom: 0.6} | {g: 1.0 for g in h.gripper_geoms}
    for i in range(model.npair):
        a, b = int(model.pair_geom1[i]), int(model.pair_geom2[i])
        assert model.pair_friction[i, 0] == pytest.approx((material[a] + material[b]) / 2), (
            mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, a),
            mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, b))
        bouncy = a not in h.gripper_geoms and b not in h.gripper_geoms
        assert (model.pair_solref[i, 1] != 1.0) == bouncy  # restitution: objects and table only
    env.close()
