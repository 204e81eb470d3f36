"""Contract tests of the Gymnasium task adaptgrasp/GraspLift-v0 (SPEC section 3 and the task's docstring card)."""

# adaptgrasp must be imported before mujoco: it selects the EGL offscreen backend, which mujoco reads on first import.
import adaptgrasp  # noqa: F401  (isort: skip)

import math
import os
import re
import subprocess
import sys
import warnings

import gymnasium
import mujoco
import numpy as np
import pytest
import trimesh
from gymnasium.utils.env_checker import check_env

from adaptgrasp.sim import physics as phys
from adaptgrasp.sim.grippers import HELD_OUT_FIRST_ID, TIP_BELOW_TCP, make_gripper
from adaptgrasp.sim.objects import TRAIN_FAMILIES, SizeLimits, target_from_id
from adaptgrasp.sim.scene import CameraPose
from adaptgrasp.sim.scripted import ScriptedController, ScriptedSettings, run_episodes
from adaptgrasp.sim.snapshot import SensorConfig, SnapshotRenderer
from adaptgrasp.sim import rewards
from adaptgrasp.sim.config import TaskConfig
from adaptgrasp.sim.task import FAILURES, GraspLiftEnv

ENV_ID = "adaptgrasp/GraspLift-v0"
INFO_KEYS = {"success", "is_success", "is_grasped", "lift_height", "failure", "physics", "e", "e_saturated",
             "object_id", "gripper_id"}
RESET_KEYS = INFO_KEYS | {"q0", "gripper_params"}
TERM_NAMES = {"reach", "grasp_precision", "grasp", "lift", "success", "touch", "closing_descent", "lift_speed"}


@pytest.fixture
def make_env():
    """Factory of GraspLiftEnv instances, all closed (GL contexts freed) at teardown."""
    envs = []

    def factory(**overrides):
        env = GraspLiftEnv(**overrides)
        envs.append(env)
        return env

    yield factory
    for env in envs:
        env.close()


def rollout(env, policy, seed, options=None):
    """One episode; returns (reset_info, [(obs, reward, terminated, truncated, info), ...])."""
    obs, info = env.reset(seed=seed, options=options)
    steps, done = [], False
    while not done:
        out = env.step(policy(env, obs, len(steps)))
        steps.append(out)
        done = out[2] or out[3]
    return info, steps


def oracle_policy(controller):
    def policy(env, obs, t):
        if t == 0:
            controller.reset(env)
        return controller.act(env)
    return policy


def tcp_z(env):
    return float(env.data.qpos[env.handles.arm_qpos[2]])


# ---------------------------------------------------------------------------------------------- 1. API / spaces
@pytest.mark.parametrize("overrides", [{}, {"proprioception": False, "setpoint_error": False},
                                       {"action_mode": "pos_yaw"}])
def test_gymnasium_env_checker_passes(overrides):
    env = gymnasium.make(ENV_ID, **overrides)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped, skip_render_check=True)
    env.close()
    # The only acceptable complaints are about the deliberately unbounded p / proprio boxes.
    others = [str(w.message) for w in caught if "infinity" not in str(w.message)]
    assert others == []


def test_spaces_match_the_card():
    assert GraspLiftEnv().action_space == gymnasium.spaces.Box(-1.0, 1.0, (4,), np.float32)
    assert GraspLiftEnv(action_mode="pos_yaw").action_space == gymnasium.spaces.Box(-1.0, 1.0, (5,), np.float32)
    space = GraspLiftEnv().observation_space
    assert set(space.spaces) == {"p", "e", "proprio"}
    assert space["p"].shape == (3,) and space["e"].shape == (8,) and space["proprio"].shape == (5,)
    assert np.all(space["e"].low == -1) and np.all(space["e"].high == 1)
    assert GraspLiftEnv(setpoint_error=False).observation_space["proprio"].shape == (2,)
    assert set(GraspLiftEnv(proprioception=False, setpoint_error=False).observation_space.spaces) == {"p", "e"}


@pytest.mark.parametrize("overrides", [{}, {"proprioception": False, "setpoint_error": False, "action_mode": "pos_yaw"}])
def test_random_rollout_stays_in_observation_space(overrides):
    env = gymnasium.make(ENV_ID, snapshot=False, **overrides)
    base = env.unwrapped
    env.action_space.seed(0)
    obs, info = env.reset(seed=0)
    e0, episodes, length = obs["e"].copy(), 0, 0
    for _ in range(300):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        length += 1
        assert env.observation_space.contains(obs), obs
        assert all(np.isfinite(v).all() for v in obs.values())
        assert math.isfinite(reward) and isinstance(reward, float)
        assert isinstance(terminated, bool) and isinstance(truncated, bool) and not (terminated and truncated)
        np.testing.assert_array_equal(obs["e"], e0)  # constant within an episode
        np.testing.assert_array_equal(info["e"], e0)
        if "proprio" in obs:
            qf = base.data.qpos[base.handles.finger_qpos]
            np.testing.assert_allclose(obs["proprio"][:2], [base.gripper.max_aperture - qf.sum(), tcp_z(base)], atol=1e-6)
        assert length <= base.config.horizon
        if terminated or truncated:
            assert info["success"] or info["failure"] in FAILURES
            assert truncated == (length == base.config.horizon and not terminated)
            episodes += 1
            obs, info = env.reset()
            e0, length = obs["e"].copy(), 0
            assert env.observation_space.contains(obs)
    assert episodes >= 5
    env.close()


# ---------------------------------------------------------------------------------------------- 2. determinism
def _fingerprint(info):
    return info["physics"], info["object_id"], info["gripper_id"]


def test_same_seed_reproduces_episode_and_snapshot(make_env):
    a, b = make_env(), make_env()
    actions = np.random.default_rng(42).uniform(-1, 1, (20, 4))
    runs = []
    for env in (a, b, a):  # a twice: the renderer's reused GL context must not change the image
        obs, info = env.reset(seed=123)
        trace = [(obs, 0.0, False, False, info)]
        for act in actions:
            out = env.step(act)
            trace.append(out)
            if out[2] or out[3]:
                break
        runs.append(trace)
    ref = runs[0]
    for other in runs[1:]:
        assert len(other) == len(ref) == 21
        i0, i1 = ref[0][4], other[0][4]
        assert _fingerprint(i0) == _fingerprint(i1)
        for key in ("rgb", "depth", "segmentation", "intrinsics", "camera_position"):
            np.testing.assert_array_equal(i0["snapshot"][key], i1["snapshot"][key])
        np.testing.assert_array_equal(i0["q0"], i1["q0"])
        for (o0, r0, *_, inf0), (o1, r1, *_, inf1) in zip(ref, other):
            for k in o0:
                np.testing.assert_array_equal(o0[k], o1[k])
            assert r0 == r1
            assert inf0.get("reward_terms") == inf1.get("reward_terms")
            assert inf0["lift_height"] == inf1["lift_height"] and inf0["is_grasped"] == inf1["is_grasped"]


def test_different_seeds_differ(make_env):
    env = make_env(snapshot=False)
    infos = [env.reset(seed=s)[1] for s in range(10)]
    physics = [tuple(i["physics"].values()) for i in infos]
    assert len(set(physics)) == len(physics), "every seed must draw different physics"
    assert len({i["object_id"] for i in infos}) > 1
    assert len({i["gripper_id"] for i in infos}) > 1


def test_seeded_then_plain_resets_are_reproducible(make_env):
    a, b = make_env(snapshot=False), make_env(snapshot=False)

    def sequence(env, act_between):
        out = []
        for k in range(4):
            obs, info = env.reset(seed=7) if k == 0 else env.reset()
            out.append((_fingerprint(info), obs["p"].tolist(), info["q0"].tolist()))
            for _ in range(act_between):  # what happens inside an episode must not shift later episodes
                env.step(env.action_space.sample())
        return out

    a.action_space.seed(1)
    first, second = sequence(a, 5), sequence(b, 0)
    assert first == second
    assert len({str(f[0][0]) for f in first}) == 4, "plain resets must draw new episodes"


# ---------------------------------------------------------------------------------------------- 3. info contract
def _check_common_info(info, env):
    assert INFO_KEYS <= set(info)
    assert isinstance(info["success"], bool) and info["is_success"] == info["success"]
    assert isinstance(info["is_grasped"], bool)
    assert isinstance(info["lift_height"], float) and math.isfinite(info["lift_height"])
    assert info["failure"] is None or info["failure"] in FAILURES
    assert tuple(info["physics"]) == phys.PARAM_NAMES
    assert all(isinstance(v, float) for v in info["physics"].values())
    e = info["e"]
    assert isinstance(e, np.ndarray) and e.dtype == np.float32 and e.shape == (8,)
    assert np.all(e >= -1) and np.all(e <= 1)
    expected_e, saturated = phys.normalize(phys.PhysicsParams(**info["physics"]), env.config.normalization_ranges)
    np.testing.assert_array_equal(e, expected_e)
    assert isinstance(info["e_saturated"], bool) and info["e_saturated"] == bool(saturated.any())
    assert re.fullmatch(r"[a-z_]+/-?\d+", info["object_id"]) or info["object_id"].startswith("mesh/")
    assert info["object_id"] == env.target.id
    assert isinstance(info["gripper_id"], int) and info["gripper_id"] == env.gripper.id


def test_reset_info_contract(make_env):
    env = make_env()
    for seed in range(3):
        obs, info = env.reset(seed=seed)
        _check_common_info(info, env)
        assert RESET_KEYS | {"snapshot"} <= set(info)
        assert info["success"] is False and info["failure"] is None and info["is_grasped"] is False
        assert abs(info["lift_height"]) < 2e-3  # at rest after the settle steps
        assert info["e_saturated"] is False  # sampled from the normalization ranges
        np.testing.assert_array_equal(obs["e"], info["e"])
        family, seed_text = info["object_id"].split("/")
        assert family in TRAIN_FAMILIES and 0 <= int(seed_text) < 200
        assert 0 <= info["gripper_id"] < 100
        np.testing.assert_array_equal(info["gripper_params"], make_gripper(info["gripper_id"]).normalized())
        np.testing.assert_array_equal(info["q0"], [1.0, 0.0, 0.0, 0.0])
        np.testing.assert_allclose(
            obs["p"], env.data.xpos[env.handles.target_body] - env.data.qpos[env.handles.arm_qpos[:3]], atol=1e-6)
        snap = info["snapshot"]
        assert snap["rgb"].dtype == np.uint8 and snap["rgb"].shape == (128, 128, 3)
        assert snap["depth"].dtype == np.float32 and snap["depth"].shape == (128, 128)
        assert snap["segmentation"].dtype == np.bool_ and snap["segmentation"].shape == (128, 128)
        assert snap["segmentation"].sum() > 0
        assert np.isfinite(snap["depth"]).all() and (snap["depth"] > 0).all()
        assert snap["rgb"].std() > 5  # an actual image, not a blank buffer


def test_gripper_starts_open_above_the_object(make_env):
    env = make_env(snapshot=False, setpoint_error=False)
    lo, hi = env.config.tcp_start_z
    for seed in range(10):
        obs, _ = env.reset(seed=seed)
        gap, z = obs["proprio"]
        assert gap == pytest.approx(env.gripper.max_aperture, abs=1e-3)  # open
        assert lo - 5e-3 <= z <= hi + 5e-3
        top = env.data.xpos[env.handles.target_body][2] + env.target.extents[2] - env.target.rest_height
        assert z - TIP_BELOW_TCP > top  # fingertips clear the object
        assert obs["p"][2] < 0


def test_setpoint_error_is_near_zero_in_free_motion_and_large_when_pushing_into_the_table(make_env):
    with pytest.raises(ValueError, match="setpoint_error=True needs proprioception=True"):
        TaskConfig(proprioception=False)
    env = make_env(snapshot=False)  # the default proprioception: gap, TCP height, set-point error
    assert env.observation_space["proprio"].shape == (5,)
    obs, _ = env.reset(seed=0)
    assert np.allclose(obs["proprio"][2:], 0.0, atol=1e-6)
    obs, *_ = env.step(np.array([0.0, 0.0, 0.5, -1.0]))  # rising freely: the TCP follows its set-point
    free = obs["proprio"][2:].copy()
    for _ in range(15):  # straight down, open, until the fingertips meet the table or the object
        obs, _, terminated, truncated, _ = env.step(np.array([0.0, 0.0, -1.0, -1.0]))
        if terminated or truncated:
            break
    assert np.abs(free).max() < 0.01
    assert obs["proprio"][4] < -0.02  # the set-point sits ~3 cm below a TCP that cannot follow
    assert np.allclose(obs["proprio"][2:], env._setpoint[:3] - env.data.qpos[env._arm_slice][:3], atol=1e-6)


def _back_project(snap):
    """World points of every pixel from the snapshot's depth, intrinsics and camera pose (OpenGL camera axes)."""
    depth, K = snap["depth"].astype(np.float64), snap["intrinsics"]
    v, u = np.mgrid[0:depth.shape[0], 0:depth.shape[1]]
    cam = np.stack([(u - K[0, 2]) / K[0, 0] * depth, -(v - K[1, 2]) / K[1, 1] * depth, -depth], axis=-1)
    return cam @ snap["camera_rotation"].T + snap["camera_position"]


def test_snapshot_depth_is_metric_and_mask_is_the_target(make_env):
    env = make_env()
    for seed in range(3):
        _, info = env.reset(seed=seed)
        snap = info["snapshot"]
        points = _back_project(snap)
        # Table pixels (back-projected onto z = 0 inside the table square) dominate the image, at plausible depths.
        table = (np.abs(points[..., 2]) < 3e-3) & (np.abs(points[..., 0]) < 0.38) & (np.abs(points[..., 1]) < 0.38)
        assert table.mean() > 0.5
        assert 0.2 < snap["depth"][table].min() and snap["depth"][table].max() < 3.0
        # Target pixels back-project onto the target: within its half-diagonal of its centre.
        seg = snap["segmentation"]
        centre = env.data.xpos[env.handles.target_body]
        radius = 0.5 * np.linalg.norm(env.target.extents) + 0.005
        assert np.linalg.norm(points[seg] - centre, axis=1).max() < radius
        assert 0.2 < snap["depth"][seg].min() and snap["depth"][seg].max() < 3.0


def test_step_info_and_reward_terms(make_env):
    env = make_env(snapshot=False, randomize_physics=False)
    reset_info, steps = rollout(env, oracle_policy(ScriptedController("fixed")), seed=0)
    assert steps[-1][4]["success"]
    for obs, reward, terminated, truncated, info in steps:
        _check_common_info(info, env)
        assert "snapshot" not in info
        assert info["physics"] == reset_info["physics"] and info["object_id"] == reset_info["object_id"]
        terms = info["reward_terms"]
        assert set(terms) == TERM_NAMES
        assert all(0.0 <= value <= 1.0 for value in terms.values()), terms  # every term lies in [0, 1]
        distance = np.linalg.norm(obs["p"])  # the step's own displacement
        assert terms["reach"] == pytest.approx(1 - math.tanh(10 * distance), abs=1e-6)
        assert terms["grasp"] == float(info["is_grasped"])
        assert terms["grasp_precision"] == pytest.approx(terms["grasp"] * (1 - math.tanh(50 * distance)), abs=1e-6)
        assert terms["lift"] == pytest.approx(terms["grasp"] * min(max(info["lift_height"] / 0.08, 0.0), 1.0))
        assert terms["success"] == float(info["success"])
    assert any(s[4]["is_grasped"] for s in steps)
    # Success fires on the 3rd consecutive step held at >= lift_height, not before and not later.
    up = [s[4]["is_grasped"] and s[4]["lift_height"] >= 0.08 for s in steps]
    assert up[-3:] == [True, True, True] and not up[-4]
    assert not any(s[4]["success"] for s in steps[:-1]) and steps[-1][2] and not steps[-1][3]


@pytest.mark.parametrize("fill_discount", [1.0, 0.8])
def test_dense_reward_is_the_weighted_sum_of_the_terms_plus_the_fill(make_env, fill_discount):
    weights = {"reach": 0.5, "grasp_precision": 0.75, "grasp": 1.5, "lift": 3.0, "success": 7.0, "touch": -2.0,
               "closing_descent": 0.0, "lift_speed": -1.0}
    env = make_env(snapshot=False, randomize_physics=False, reward_weights=weights, fill_discount=fill_discount)
    _, steps = rollout(env, oracle_policy(ScriptedController("fixed")), seed=1)
    assert steps[-1][4]["success"] and len(steps) < env.config.horizon
    for t, (_, reward, *_, info) in enumerate(steps, start=1):
        terms = info["reward_terms"]
        expected = sum(weights[name] * terms[name] for name in weights)
        if terms["success"]:  # the fill: the positive weights of the per-step terms, for each remaining step
            remaining = env.config.horizon - t
            expected += (0.5 + 0.75 + 1.5 + 3.0) * sum(fill_discount ** k for k in range(1, remaining + 1))
        assert reward == pytest.approx(expected, rel=1e-9, abs=1e-12)


def test_the_default_reward_is_the_recommended_weights_discounted_like_training():
    config = TaskConfig()
    assert config.reward_weights == rewards.DEFAULT_WEIGHTS == {
        "reach": 1.0, "grasp_precision": 2.0, "grasp": 1.0, "lift": 2.0, "success": 10.0, "touch": -1.5,
        "closing_descent": -3.0, "lift_speed": -3.0}
    assert config.fill_discount == 0.9
    # a partial mapping changes only the terms it names
    assert TaskConfig(reward_weights={"touch": 0.0}).reward_weights == {**rewards.DEFAULT_WEIGHTS, "touch": 0.0}


@pytest.mark.parametrize("weights, match", [
    ({"fast_lift": 1.0}, r"unknown reward term\(s\) \['fast_lift'\]; accepted: \['reach', 'grasp_precision'"),
    ({"touch": math.inf}, r"reward_weights.touch must be a finite number in \[-100, 100\]"),
    ({"lift": 101.0}, r"reward_weights.lift must be a finite number"),
    ({"lift": "2"}, r"reward_weights.lift must be a finite number"),
    ([("lift", 2.0)], r"reward_weights must be a mapping"),
])
def test_bad_reward_weights_are_refused_naming_the_term(weights, match):
    with pytest.raises(ValueError, match=match):
        TaskConfig(reward_weights=weights)


@pytest.mark.parametrize("discount", [0.0, -0.5, 1.5])
def test_fill_discount_outside_its_range_is_refused(discount):
    with pytest.raises(ValueError, match=r"fill_discount must lie in \(0, 1\]"):
        TaskConfig(fill_discount=discount)


def test_every_reward_term_lies_in_zero_one_for_any_step_outcome():
    """What the success fill's per-step maximum rests on (rewards.dense_reward): each term in [0, 1]."""
    from hypothesis import given, settings
    from hypothesis import strategies as st

    unit = st.floats(0.0, 1.0)

    @settings(max_examples=300, deadline=None)
    @given(st.floats(0.0, 1.0), st.booleans(), unit, st.booleans(), st.booleans(), unit, st.floats(-1.0, 1.0))
    def check(distance, held, lift_fraction, success, touching, closing_descent, lift_command):
        outcome = rewards.StepOutcome(distance, held, lift_fraction, success, touching, closing_descent, lift_command)
        values = rewards.terms(outcome)
        assert set(values) == set(rewards.TERMS) and all(0.0 <= v <= 1.0 for v in values.values()), values

    check()


def test_touch_and_closing_descent_penalties_are_charged_per_step(make_env):
    """The oracle, made to keep descending at full speed while its jaws close (seed 120 also bumps the object with one
    pad before the hold): each penalty term reads what it names, and the reward charges them with their weights."""
    env = make_env(snapshot=False, randomize_physics=False,
                   reward_weights={"touch": -0.5, "closing_descent": -2.0, "lift_speed": 0.0, "grasp_precision": 0.0})
    controller = ScriptedController("fixed")
    env.reset(seed=120)
    controller.reset(env)
    rows, held, done = [], False, False
    while not done:
        action = controller.act(env).copy()
        if action[3] > 0 and not held:
            action[2] = -1.0  # closing while still descending
        _, reward, terminated, truncated, info = env.step(action)
        held, done = info["is_grasped"], terminated or truncated
        rows.append((action, reward, info["reward_terms"], held, any(env._pads_touching())))
    assert info["success"]
    for action, reward, terms, held, pads in rows:
        assert terms["touch"] == float(pads and not held)
        assert terms["closing_descent"] in ((0.0,) if held or action[3] <= 0 else (0.0, 1.0))
        expected = (terms["reach"] + terms["grasp"] + 2.0 * terms["lift"] + 10.0 * terms["success"]
                    - 0.5 * terms["touch"] - 2.0 * terms["closing_descent"])
        if terms["success"]:
            fill = sum(0.9 ** k for k in range(1, env.config.horizon - len(rows) + 1))
            expected += 4.0 * fill  # the fill: penalties are 0 at the per-step maximum
        assert reward == pytest.approx(expected, rel=1e-9, abs=1e-12)
    assert sum(r[2]["touch"] for r in rows) >= 2 and sum(r[2]["closing_descent"] for r in rows) >= 2


def test_lift_speed_is_charged_while_held_above_the_free_speed(make_env):
    """The fixed oracle lifts at full speed: every held step with z command 1 pays (1 - LIFT_SPEED_FREE) x the
    weight, the steps before the hold pay nothing."""
    env = make_env(snapshot=False, randomize_physics=False,
                   reward_weights={"touch": 0.0, "closing_descent": 0.0, "lift_speed": -1.5, "grasp_precision": 0.0})
    controller = ScriptedController("fixed")
    env.reset(seed=3)
    controller.reset(env)
    rows, done = [], False
    while not done:
        action = controller.act(env).copy()
        _, reward, terminated, truncated, info = env.step(action)
        done = terminated or truncated
        rows.append((action, reward, info["reward_terms"], info["is_grasped"]))
    assert info["success"]
    free = rewards.LIFT_SPEED_FREE
    for action, reward, terms, held in rows:
        assert terms["lift_speed"] == pytest.approx(float(held) * max(0.0, float(np.clip(action[2], -1, 1)) - free))
        expected = (terms["reach"] + terms["grasp"] + 2.0 * terms["lift"] + 10.0 * terms["success"]
                    - 1.5 * terms["lift_speed"])
        if terms["success"]:
            expected += 4.0 * sum(0.9 ** k for k in range(1, env.config.horizon - len(rows) + 1))
        assert reward == pytest.approx(expected, rel=1e-9, abs=1e-12)
    assert sum(r[2]["lift_speed"] > 0.6 for r in rows) >= 2  # full-speed held steps were charged


def test_sparse_reward_is_zero_until_success(make_env):
    env = make_env(snapshot=False, randomize_physics=False, reward_mode="sparse")
    _, steps = rollout(env, oracle_policy(ScriptedController("fixed")), seed=2)
    rewards = [s[1] for s in steps]
    assert steps[-1][4]["success"]
    assert rewards[:-1] == [0.0] * (len(rewards) - 1) and rewards[-1] == 1.0
    assert any(s[4]["reward_terms"]["reach"] > 0 for s in steps)  # the terms are still reported
    _, failed = rollout(env, lambda *_: np.array([0.0, 0.0, 0.0, -1.0]), seed=2)
    assert [s[1] for s in failed] == [0.0] * len(failed)


# ---------------------------------------------------------------------------------------------- 4. reset options
@pytest.mark.parametrize("forced", [
    {"mu_obj": 0.3},
    {"gravity_z": -8.0, "mass_scale": 1.2},
    {"mu_obj": 0.5, "mu_table": 0.4, "mu_gripper": 1.0, "mass_scale": 0.9, "gravity_z": -10.0, "restitution": 0.05,
     "damping_lin": 0.1, "damping_ang": 0.3},
])
def test_reset_forces_physics(make_env, forced):
    env = make_env(snapshot=False)
    _, free = env.reset(seed=5)
    _, info = env.reset(seed=5, options={"physics": forced})
    for name in phys.PARAM_NAMES:
        assert info["physics"][name] == forced.get(name, free["physics"][name])  # other draws are not shifted
    assert (info["object_id"], info["gripper_id"]) == (free["object_id"], free["gripper_id"])
    _check_common_info(info, env)
    m, h = env.model, env.handles
    assert m.opt.gravity[2] == pytest.approx(info["physics"]["gravity_z"])
    assert m.body_mass[h.target_body] == pytest.approx(env.target.nominal_mass * info["physics"]["mass_scale"])


@pytest.mark.parametrize("forced, index, value", [
    ({"gravity_z": 0.0}, 4, 1.0),
    ({"mass_scale": 3.0}, 3, 1.0),
    ({"mass_scale": 0.1}, 3, -1.0),
])
def test_out_of_distribution_physics_saturates_e(make_env, forced, index, value):
    env = make_env(snapshot=False)
    obs, info = env.reset(seed=0, options={"physics": forced})
    assert info["e_saturated"] is True
    assert info["e"][index] == value and obs["e"][index] == value
    assert env.observation_space.contains(obs)
    others = np.delete(info["e"], index)
    assert np.all(np.abs(others) <= 1)
    obs, reward, *_, step_info = env.step(np.zeros(4))
    assert step_info["e_saturated"] is True and math.isfinite(reward)


def test_in_range_physics_is_not_saturated(make_env):
    env = make_env(snapshot=False)
    _, info = env.reset(seed=0, options={"physics": {"gravity_z": -7.0, "mass_scale": 0.6}})  # range edges
    assert info["e_saturated"] is False and info["e"][4] == 1.0 and info["e"][3] == -1.0


def test_reset_forces_object_and_gripper(make_env):
    env = make_env(snapshot=False)
    _, free = env.reset(seed=3)
    _, info = env.reset(seed=3, options={"object": "box/3", "gripper": 7})
    assert info["object_id"] == "box/3" and info["gripper_id"] == 7
    assert info["physics"] == free["physics"]
    assert env.target.extents == target_from_id("box/3").extents
    assert env.gripper.max_aperture == make_gripper(7).max_aperture
    _, info = env.reset(seed=3, options={"object": "hex_prism/5"})  # any procedural id, even outside the pool
    assert info["object_id"] == "hex_prism/5"


def test_model_data_and_body_names(make_env):
    env = make_env(snapshot=False)
    env.reset(seed=0)
    assert isinstance(env.unwrapped.model, mujoco.MjModel) and isinstance(env.unwrapped.data, mujoco.MjData)
    target = mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_BODY, "target")
    gripper = mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_BODY, "gripper")
    assert target >= 0 and gripper >= 0 and target == env.handles.target_body


# ---------------------------------------------------------------------------------------------- 5. snapshot
def test_snapshot_rendered_once_per_reset_never_per_step(make_env, monkeypatch):
    calls = []
    original = SnapshotRenderer.render

    def spy(self, *args, **kwargs):
        calls.append(1)
        return original(self, *args, **kwargs)

    monkeypatch.setattr(SnapshotRenderer, "render", spy)
    env = make_env()
    env.action_space.seed(0)
    _, info = env.reset(seed=0)
    assert len(calls) == 1 and "snapshot" in info
    first = env.snapshot
    for _ in range(30):
        *_, terminated, truncated, step_info = env.step(env.action_space.sample())
        assert "snapshot" not in step_info
        if terminated or truncated:
            break
    assert len(calls) == 1 and env.snapshot is first
    env.reset()
    env.reset(seed=4)
    assert len(calls) == 3
    quiet = make_env(snapshot=False)
    _, info = quiet.reset(seed=0)
    quiet.step(np.zeros(4))
    assert len(calls) == 3 and "snapshot" not in info


def test_rgb_and_depth_noise(make_env):
    clean = make_env().reset(seed=9)[1]
    noisy_env = make_env(sensor=SensorConfig(rgb_noise=8.0))
    noisy_rgb = noisy_env.reset(seed=9)[1]
    noisy_depth = make_env(sensor=SensorConfig(depth_noise=0.005)).reset(seed=9)[1]
    assert noisy_rgb["physics"] == clean["physics"] and noisy_rgb["object_id"] == clean["object_id"]
    c, r, d = clean["snapshot"], noisy_rgb["snapshot"], noisy_depth["snapshot"]
    assert r["rgb"].dtype == np.uint8 and r["rgb"].shape == c["rgb"].shape
    changed = (r["rgb"] != c["rgb"]).mean()
    assert changed > 0.5
    assert np.abs(r["rgb"].astype(int) - c["rgb"].astype(int)).mean() < 12  # noise, not a different scene
    np.testing.assert_array_equal(r["depth"], c["depth"])
    np.testing.assert_array_equal(r["segmentation"], c["segmentation"])
    assert not np.array_equal(d["depth"], c["depth"]) and d["depth"].dtype == np.float32
    np.testing.assert_array_equal(d["rgb"], c["rgb"])
    # The noise is part of the episode's draw: reproducible from the seed, different for another seed.
    np.testing.assert_array_equal(noisy_env.reset(seed=9)[1]["snapshot"]["rgb"], r["rgb"])
    other = noisy_env.reset(seed=10)[1]["snapshot"]["rgb"].astype(int) - make_env().reset(seed=10)[1]["snapshot"]["rgb"]
    assert (other == r["rgb"].astype(int) - c["rgb"]).mean() < 0.5  # independent noise, not the same pattern


def test_image_size(make_env):
    _, info = make_env(sensor=SensorConfig(width=96, height=64)).reset(seed=0)
    snap = info["snapshot"]
    assert snap["rgb"].shape == (64, 96, 3) and snap["depth"].shape == (64, 96)
    assert snap["segmentation"].shape == (64, 96) and snap["segmentation"].any()
    assert snap["intrinsics"][0, 2] == pytest.approx(47.5) and snap["intrinsics"][1, 2] == pytest.approx(31.5)


def test_camera_jitter_changes_image_but_not_the_episode(make_env):
    plain = make_env().reset(seed=2)[1]
    jitter = SensorConfig(position_jitter=0.03, lookat_jitter=0.02, fovy_jitter=3.0)
    env = make_env(sensor=jitter)
    moved = env.reset(seed=2)[1]
    assert _fingerprint(moved) == _fingerprint(plain)
    assert not np.allclose(moved["snapshot"]["camera_position"], plain["snapshot"]["camera_position"])
    assert not np.array_equal(moved["snapshot"]["intrinsics"], plain["snapshot"]["intrinsics"])
    assert not np.array_equal(moved["snapshot"]["rgb"], plain["snapshot"]["rgb"])
    other = env.reset(seed=3)[1]
    assert not np.allclose(other["snapshot"]["camera_position"], moved["snapshot"]["camera_position"])
    again = env.reset(seed=2)[1]
    np.testing.assert_array_equal(again["snapshot"]["rgb"], moved["snapshot"]["rgb"])


# ---------------------------------------------------------------------------------------------- 6. outcomes
def test_oracle_succeeds_at_nominal_physics(make_env):
    env = make_env(snapshot=False, randomize_physics=False)
    records = run_episodes(env, ScriptedController("fixed"), episodes=30, seed=1000)
    successes = [r for r in records if r["success"]]
    assert len(successes) >= 27, [(r["object_id"], r["gripper_id"], r["failure"]) for r in records]
    assert all(r["failure"] == "none" and r["length"] < env.config.horizon for r in successes)
    assert all(r["object_id"].split("/")[0] in TRAIN_FAMILIES and r["gripper_id"] < 100 for r in records)
    assert len({r["object_id"] for r in records}) > 20 and len({r["gripper_id"] for r in records}) > 15


def test_open_gripper_random_motion_is_no_grasp(make_env):
    env = make_env(snapshot=False)
    rng = np.random.default_rng(0)

    def policy(env, obs, t):
        return np.array([*rng.uniform(-1, 1, 3), -1.0])

    for seed in range(3):
        _, steps = rollout(env, policy, seed)
        *_, terminated, truncated, info = steps[-1]
        assert len(steps) == env.config.horizon and truncated and not terminated
        assert info["failure"] == "no_grasp" and info["success"] is False
        assert all(s[4]["failure"] is None for s in steps[:-1])


def test_closing_in_the_air_then_rising_is_missed(make_env):
    env = make_env(snapshot=False)
    for seed in range(3):
        env.reset(seed=seed)
        heights, info = [], None
        for t in range(env.config.horizon):
            action = np.array([0.0, 0.0, 0.0 if t < 10 else 1.0, 1.0])  # close fully, then go up
            obs, _, terminated, truncated, info = env.step(action)
            heights.append(tcp_z(env))
            rise = heights[-1] - min(heights[:11])
            if terminated or truncated:
                break
            assert rise <= 0.03 + 1e-9, "must not continue once risen 3 cm with closed, empty fingers"
        assert terminated and not truncated and info["failure"] == "missed" and not info["success"]
        assert rise > 0.03 and t >= 10


@pytest.mark.parametrize("where", [(1.0, 0.0), (0.0, -1.0)])
def test_object_off_the_table_is_knocked_off(make_env, where):
    env = make_env(snapshot=False)
    env.reset(seed=0)
    adr = env.handles.target_qpos
    env.data.qpos[adr:adr + 2] = where
    *_, terminated, truncated, info = env.step(np.zeros(4))
    assert terminated and not truncated and info["failure"] == "knocked_off" and not info["success"]


def test_object_floating_out_of_the_workspace_is_knocked_off(make_env):
    env = make_env(snapshot=False)
    env.reset(seed=0, options={"physics": {"gravity_z": 0.0, "damping_lin": 0.0}})
    env.data.qvel[env.handles.target_qvel + 2] = 2.0  # drifts up 2 m/s: metres above the table by the horizon
    info, done = {}, False
    while not done:
        *_, terminated, truncated, info = env.step(np.array([0.0, 0.0, 0.0, -1.0]))
        done = terminated or truncated
    assert terminated and not truncated and info["failure"] == "knocked_off"
    assert env.data.xpos[env.handles.target_body][2] > 0.3  # it left upwards, far above any lift


@pytest.mark.parametrize("inject", ["qvel_huge", "qpos_nan_target", "qpos_nan_gripper", "qvel_nan"])
def test_unstable_simulation_terminates(make_env, monkeypatch, tmp_path, inject):
    monkeypatch.chdir(tmp_path)  # MuJoCo writes its warning log (MUJOCO_LOG.TXT) into the working directory
    env = make_env(snapshot=False)
    env.reset(seed=0)
    d, h = env.data, env.handles
    if inject == "qvel_huge":
        d.qvel[:] = 1e12
    elif inject == "qpos_nan_target":
        d.qpos[h.target_qpos + 2] = np.nan
    elif inject == "qpos_nan_gripper":
        d.qpos[h.arm_qpos[0]] = np.nan
    else:
        d.qvel[h.target_qvel] = np.nan
    obs, reward, terminated, truncated, info = env.step(np.zeros(4))
    assert terminated and not truncated and info["failure"] == "sim_unstable" and not info["success"]
    assert all(np.isfinite(v).all() for v in obs.values()) and math.isfinite(reward)
    with pytest.raises(RuntimeError):
        env.step(np.zeros(4))


def test_opening_after_lifting_is_slip(make_env):
    env = make_env(snapshot=False, randomize_physics=False)
    controller = ScriptedController("fixed")
    for seed in range(3):
        env.reset(seed=seed)
        controller.reset(env)
        lifted, done = False, False
        while not done:
            action = controller.act(env)
            if lifted:
                action[-1] = -1.0  # force the gripper open once the object is held and off the table
            obs, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
            lifted |= info["is_grasped"] and info["lift_height"] > 0.01
        assert lifted
        assert terminated and not truncated and info["failure"] == "slip" and not info["success"]


def test_releasing_an_unlifted_grasp_is_not_slip(make_env):
    env = make_env(snapshot=False, randomize_physics=False)
    controller = ScriptedController("fixed")
    env.reset(seed=0)
    controller.reset(env)
    held, max_lift, done = 0, 0.0, False
    while not done:
        action = controller.act(env)
        if held >= 2:
            action[:] = 0.0
            action[-1] = -1.0  # let go where it stands, on the table
        obs, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated
        held += info["is_grasped"]
        max_lift = max(max_lift, info["lift_height"] if info["is_grasped"] else 0.0)
    assert held >= 2 and max_lift < 0.005  # held, never lifted
    assert info["failure"] == "insufficient_lift" and truncated


def test_too_slow_a_lift_is_insufficient_lift(make_env):
    env = make_env(snapshot=False, randomize_physics=False)
    controller = ScriptedController("fixed", ScriptedSettings(lift_speed=0.02))
    for seed in range(3):
        _, steps = rollout(env, oracle_policy(controller), seed)
        *_, terminated, truncated, info = steps[-1]
        assert len(steps) == env.config.horizon and truncated and not terminated
        assert info["failure"] == "insufficient_lift" and not info["success"]
        assert any(s[4]["is_grasped"] for s in steps)
        assert max(s[4]["lift_height"] for s in steps) < env.config.lift_height


def test_the_oracle_aims_off_centre_along_the_fingers_width_when_told(make_env):
    env = make_env(snapshot=False, randomize_physics=False)
    for offset in (0.0, 0.006):
        controller = ScriptedController("fixed", ScriptedSettings(aim_offset=offset))
        env.reset(seed=0)
        controller.reset(env)
        while not env._last_state["grasped"]:
            env.step(controller.act(env))
        p = env._last_state["p"]  # object minus TCP; the fingers close along y, their width is along x
        assert abs(-p[0] - offset) < 0.002 and abs(p[1]) < 0.002
    with pytest.raises(ValueError, match="aim_offset"):
        ScriptedController("fixed", ScriptedSettings(aim_offset=0.2))


def test_the_oracle_grasps_higher_on_the_object_when_told(make_env):
    env = make_env(snapshot=False, randomize_physics=False)
    heights = {}
    for raise_ in (0.0, 0.01):
        controller = ScriptedController("fixed", ScriptedSettings(grasp_raise=raise_))
        env.reset(seed=0, options={"object": "box/3"})
        controller.reset(env)
        while not env._last_state["grasped"]:
            env.step(controller.act(env))
        heights[raise_] = env._last_state["tcp_z"]
    assert abs(heights[0.01] - heights[0.0] - 0.01) < 0.002
    with pytest.raises(ValueError, match="grasp_raise"):
        ScriptedController("fixed", ScriptedSettings(grasp_raise=-0.01))


# ---------------------------------------------------------------------------------------------- 7. bad input
@pytest.mark.parametrize("bad", [[np.nan, 0, 0, 0], [0, 0, 0, np.inf], [0, -np.inf, 0, 0]])
def test_non_finite_actions_raise_and_leave_the_state_alone(make_env, bad):
    env, ref = make_env(snapshot=False), make_env(snapshot=False)
    env.reset(seed=0)
    ref.reset(seed=0)
    with pytest.raises(ValueError):
        env.step(np.array(bad, dtype=np.float64))
    good = np.array([0.3, -0.2, -0.5, 0.5])
    np.testing.assert_array_equal(env.step(good)[0]["p"], ref.step(good)[0]["p"])


@pytest.mark.parametrize("mode, shape", [("pos", (3,)), ("pos", (5,)), ("pos", ()), ("pos", (0,)),
                                         ("pos_yaw", (4,)), ("pos_yaw", (6,))])
def test_wrong_action_length_raises(make_env, mode, shape):
    env = make_env(snapshot=False, action_mode=mode)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(shape))


@pytest.mark.parametrize("shape", [(2, 2), (1, 4)])
def test_misshaped_action_with_the_right_size_raises(make_env, shape):
    env = make_env(snapshot=False)
    env.reset(seed=0)
    with pytest.raises(ValueError):
        env.step(np.zeros(shape))


def test_out_of_range_actions_are_clipped(make_env):
    a, b = make_env(snapshot=False), make_env(snapshot=False)
    a.reset(seed=4)
    b.reset(seed=4)
    raw = np.random.default_rng(3).uniform(-5, 5, (15, 4))
    raw[0] = [5.0, 5.0, 5.0, 5.0]
    for act in raw:
        oa, ra, *_ = a.step(act)
        ob, rb, *_ = b.step(np.clip(act, -1, 1))
        np.testing.assert_array_equal(oa["p"], ob["p"])
        assert ra == rb
    np.testing.assert_array_equal(a.data.qpos, b.data.qpos)


def test_yaw_action_turns_the_gripper_only_in_pos_yaw_mode(make_env):
    for mode, action in (("pos_yaw", [0.0, 0.0, 0.0, 1.0, -1.0]), ("pos", [1.0, 0.0, 0.0, -1.0])):
        env = make_env(snapshot=False, action_mode=mode)
        env.reset(seed=0)
        yaws = []
        for _ in range(8):
            env.step(np.array(action))
            yaws.append(float(env.data.qpos[env.handles.arm_qpos[3]]))
        if mode == "pos_yaw":  # a full-scale yaw action turns the gripper max_yaw_step per step once under way
            assert yaws[-1] - yaws[-2] == pytest.approx(env.config.max_yaw_step, abs=0.01)
        else:
            assert max(abs(y) for y in yaws) < 1e-6


def test_step_before_reset_raises():
    with pytest.raises(RuntimeError):
        GraspLiftEnv(snapshot=False).step(np.zeros(4))


def test_step_after_the_episode_ended_raises(make_env):
    env = make_env(snapshot=False, horizon=3)
    env.reset(seed=0)
    for _ in range(3):
        *_, terminated, truncated, _info = env.step(np.zeros(4))
    assert truncated and not terminated
    with pytest.raises(RuntimeError):
        env.step(np.zeros(4))
    env.reset(seed=0)
    env.step(np.zeros(4))  # a reset re-arms the env
    success = make_env(snapshot=False, randomize_physics=False)
    _, steps = rollout(success, oracle_policy(ScriptedController("fixed")), seed=0)
    assert steps[-1][2] and steps[-1][4]["success"]
    with pytest.raises(RuntimeError):
        success.step(np.zeros(4))


INVALID_CONFIGS = [
    ({"horizon": 0}, "horizon"),
    ({"action_mode": "x"}, "action_mode"),
    ({"reward_mode": "x"}, "reward_mode"),
    ({"object_families": ("nope",)}, "object_families"),
    ({"object_seeds": (5, 2)}, "object_seeds"),
    ({"clutter": -1}, "clutter"),
    ({"tcp_start_z": (0.5, 0.1)}, "tcp_start_z"),
]


@pytest.mark.parametrize("overrides, field", INVALID_CONFIGS)
def test_invalid_config_is_rejected_naming_the_field(overrides, field):
    with pytest.raises(ValueError, match=field):
        TaskConfig(**overrides)
    with pytest.raises(ValueError, match=field):
        GraspLiftEnv(**overrides)
    with pytest.raises(ValueError, match=field):
        gymnasium.make(ENV_ID, **overrides)


@pytest.mark.parametrize("overrides, field", [
    ({"clutter": True}, "clutter"),
    ({"gripper_ids": (True,)}, "gripper_ids"),
    ({"horizon": True, "success_hold_steps": 1}, "horizon"),
])
def test_bools_for_integer_fields_are_rejected(overrides, field):
    with pytest.raises(ValueError, match=field):
        TaskConfig(**overrides)


def test_invalid_sensor_and_physics_ranges_are_rejected():
    with pytest.raises(ValueError, match="width"):
        GraspLiftEnv(sensor=SensorConfig(width=8))
    with pytest.raises(ValueError, match="mu_obj"):
        GraspLiftEnv(physics_ranges=phys.PhysicsRanges().with_bounds(mu_obj=(1.0, 0.5)))
    with pytest.raises(ValueError, match="mass_scale"):
        gymnasium.make(ENV_ID, physics_ranges=phys.PhysicsRanges().with_bounds(mass_scale=(2.0, 1.0)))


def test_unknown_config_field_is_rejected():
    with pytest.raises(ValueError, match="hroizon"):
        gymnasium.make(ENV_ID, hroizon=10)
    with pytest.raises(ValueError, match="hroizon"):
        GraspLiftEnv(hroizon=10)


@pytest.mark.parametrize("options, match", [
    ({"phyiscs": {}}, "phyiscs"),
    ({"physics": {"mass_scale": -1.0}}, "mass_scale"),
    ({"physics": {"restitution": 0.9}}, "restitution"),
    ({"physics": {"mu_typo": 1.0}}, "mu_typo"),
    ({"physics": {"gravity_z": float("nan")}}, "gravity_z"),
    ({"physics": [1.0]}, "physics"),
    ({"object": "nope/3"}, "nope"),
    ({"object": "box/abc"}, "box/abc"),
    ({"object": "box"}, "box"),
    ({"object": 123}, "123"),
    ({"gripper": -1}, "gripper"),
])
def test_bad_reset_options_raise_naming_the_problem(make_env, options, match):
    env = make_env(snapshot=False)
    with pytest.raises(ValueError, match=re.escape(match)):
        env.reset(seed=0, options=options)


@pytest.mark.parametrize("value", [None, "abc"])
def test_non_numeric_forced_physics_raises_value_error_naming_it(make_env, value):
    env = make_env(snapshot=False)
    with pytest.raises(ValueError, match="mu_obj"):
        env.reset(seed=0, options={"physics": {"mu_obj": value}})


# ---------------------------------------------------------------------------------------------- 8-11. variants
def test_clutter_adds_distractors(make_env):
    env = make_env(clutter=2)
    obs, info = env.reset(seed=0)
    names = [mujoco.mj_id2name(env.model, mujoco.mjtObj.mjOBJ_BODY, i) for i in range(env.model.nbody)]
    assert sorted(n for n in names if n.startswith("distractor")) == ["distractor_0", "distractor_1"]
    assert len(env.handles.distractor_bodies) == 2
    assert mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_BODY, "target") == env.handles.target_body
    free = [j for j in range(env.model.njnt) if env.model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE]
    assert len(free) == 3
    target_xy = env.data.xpos[env.handles.target_body][:2]
    for body in env.handles.distractor_bodies:
        assert np.linalg.norm(env.data.xpos[body][:2] - target_xy) >= 0.1 - 1e-3
    tcp = env.data.qpos[env.handles.arm_qpos[:3]]
    np.testing.assert_allclose(obs["p"], env.data.xpos[env.handles.target_body] - tcp, atol=1e-6)  # p is the target's
    assert info["object_id"] == env.target.id and info["snapshot"]["segmentation"].any()
    env.action_space.seed(1)
    _, steps = rollout(env, lambda e, o, t: e.action_space.sample(), seed=1)
    assert steps[-1][4]["failure"] in FAILURES or steps[-1][4]["success"]


def test_mesh_folder_targets(make_env, tmp_path):
    trimesh.creation.box(extents=(0.04, 0.03, 0.05)).export(tmp_path / "crate.obj")
    trimesh.creation.icosphere(subdivisions=2, radius=0.5).export(tmp_path / "ball.stl")  # 1 m: gets scaled down
    env = make_env(snapshot=False, mesh_folder=str(tmp_path))
    ids = set()
    for seed in range(8):
        _, info = env.reset(seed=seed)
        ids.add(info["object_id"])
        limits = SizeLimits()
        assert max(env.target.extents) <= limits.max_length + 1e-9
        assert min(env.target.extents[:2]) >= limits.min_width - 1e-9
    assert ids == {"mesh/crate", "mesh/ball"}
    _, info = env.reset(seed=0, options={"object": "mesh/ball"})
    assert info["object_id"] == "mesh/ball"
    _, info = make_env(snapshot=False).reset(seed=0, options={"object": str(tmp_path / "crate.obj")})  # a mesh path
    assert info["object_id"] == "mesh/crate"
    obs, reward, *_ = env.step(np.zeros(4))
    assert math.isfinite(reward) and env.observation_space.contains(obs)
    assert env.skipped_meshes == []
    (tmp_path / "broken.obj").write_text("garbage\n")  # one bad file leaves the rest of the folder usable
    env = make_env(snapshot=False, mesh_folder=str(tmp_path))
    assert [s["file"] for s in env.skipped_meshes] == ["broken.obj"] and len(env._object_pool) == 2
    with pytest.raises(ValueError, match="broken.obj"):
        make_env(snapshot=False, mesh_folder=str(tmp_path), mesh_folder_strict=True)


def test_held_out_grippers(make_env):
    env = make_env(snapshot=False, gripper_ids=(HELD_OUT_FIRST_ID, HELD_OUT_FIRST_ID + 1))
    seen = set()
    for seed in range(6):
        _, info = env.reset(seed=seed)
        seen.add(info["gripper_id"])
        assert make_gripper(info["gripper_id"]).held_out
        np.testing.assert_array_equal(info["gripper_params"], make_gripper(info["gripper_id"]).normalized())
    assert seen == {100000, 100001}
    assert not make_gripper(99).held_out


def test_start_yaw(make_env):
    env = make_env(snapshot=False, start_yaw=0.6)
    yaws = []
    for seed in range(5):
        _, info = env.reset(seed=seed)
        q0 = info["q0"]
        assert q0.shape == (4,) and np.linalg.norm(q0) == pytest.approx(1.0, abs=1e-12)
        assert q0[1] == 0.0 and q0[2] == 0.0  # a rotation about the vertical only
        yaw = 2 * math.atan2(q0[3], q0[0])
        assert abs(yaw) <= 0.6
        assert float(env.data.qpos[env.handles.arm_qpos[3]]) == pytest.approx(yaw, abs=2e-3)  # the gripper is turned
        yaws.append(yaw)
    assert all(abs(y) > 1e-6 for y in yaws) and len(set(yaws)) == 5
    flat = make_env(snapshot=False, start_yaw=0.0)
    for seed in range(3):
        np.testing.assert_array_equal(flat.reset(seed=seed)[1]["q0"], [1.0, 0.0, 0.0, 0.0])


def test_snapshot_works_when_mujoco_is_imported_first(monkeypatch):
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.delenv("DISPLAY", raising=False)
    code = ("import mujoco, adaptgrasp\n"
            "from adaptgrasp.sim.task import GraspLiftEnv\n"
            "GraspLiftEnv().reset(seed=0)\n")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                            env=dict(os.environ))
    assert result.returncode == 0, result.stderr[-2000:]


# ---------------------------------------------------------------------------------------------- reset hygiene
def test_a_rejected_reset_leaves_no_episode_and_consumes_no_seed(make_env):
    env, ref = make_env(snapshot=False), make_env(snapshot=False)
    env.reset(seed=3)
    ref.reset(seed=3)
    with pytest.raises(ValueError, match="mass_scale"):
        env.reset(options={"physics": {"mass_scale": -1.0}})
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(4))  # the old episode does not silently continue
    _, info = env.reset()
    _, ref_info = ref.reset()
    assert info["physics"] == ref_info["physics"] and info["object_id"] == ref_info["object_id"]


def test_physics_that_end_the_episode_while_settling_are_rejected_at_reset(make_env):
    env = make_env(snapshot=False)
    with pytest.raises(ValueError, match="settles"):
        env.reset(seed=0, options={"physics": {"gravity_z": -1e5}})
    with pytest.raises(RuntimeError):
        env.step(np.zeros(4))


def test_depth_is_zero_where_nothing_is_hit(make_env):
    env = make_env(camera=CameraPose(position=(0.0, 0.0, 0.3), lookat=(0.0, 2.0, 0.6), fovy=40.0))
    _, info = env.reset(seed=0)
    depth = info["snapshot"]["depth"]
    assert (depth == 0).any() and np.all((depth == 0) | (depth > 0.05))


def test_unstable_step_reports_the_last_finite_observation(make_env):
    env = make_env(snapshot=False)
    obs, _ = env.reset(seed=0)
    env.data.qvel[:] = 1e12
    after, *_ = env.step(np.zeros(4))
    np.testing.assert_array_equal(after["p"], obs["p"])


def test_the_oracle_pinches_a_flat_target_with_its_fingertips_on_the_table(tmp_path, make_env):
    """A coin-like box (1.1 cm tall once the importer scales it into the size limits): the oracle closes with its
    fingertips at the table (a pinch from the surface) and lifts it. A box 2.2 cm tall, whose centre lies lower
    than the tips may go with TIP_CLEARANCE, is closed on with the tips that far above the table."""
    from adaptgrasp.sim.scripted import FLAT_HEIGHT, TIP_CLEARANCE

    def close_height(path, seed):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # "no uniform scale fits every size limit": it stays flat
            env.reset(seed=seed, options={"object": str(path)})
        controller = ScriptedController("fixed", ScriptedSettings(lift_speed=0.3))
        controller.reset(env)
        done, closed_at = False, None
        while not done:
            action = controller.act(env)
            if controller._phase == "close" and closed_at is None:
                closed_at = float(env._setpoint[2])  # the set-point the descent reached
            *_, terminated, truncated, info = env.step(action)
            done = terminated or truncated
        return closed_at, info["success"]

    coin, low_box = tmp_path / "coin.stl", tmp_path / "low_box.stl"
    trimesh.creation.box((0.05, 0.035, 0.008)).export(coin)
    trimesh.creation.box((0.05, 0.05, 0.022)).export(low_box)
    env = make_env(snapshot=False, randomize_physics=False)
    successes = 0
    for seed in range(3):
        closed_at, success = close_height(coin, seed)
        assert env.target.extents[2] < FLAT_HEIGHT
        assert closed_at == pytest.approx(TIP_BELOW_TCP, abs=0.003)
        successes += success
    assert successes >= 2
    closed_at, _ = close_height(low_box, 0)
    assert env.target.extents[2] >= FLAT_HEIGHT and env._rest_z < TIP_BELOW_TCP + TIP_CLEARANCE
    assert closed_at == pytest.approx(TIP_BELOW_TCP + TIP_CLEARANCE, abs=0.002)
