"""GraspLiftSpace-v1: the context's log scales, the commanded squeeze, the hold it needs, crushing, floating away."""

import math

import gymnasium as gym
import numpy as np
import pytest

import adaptgrasp  # noqa: F401  (registers the tasks)
from adaptgrasp.sim import physics
from adaptgrasp.sim.scripted import ScriptedSettings, SpaceController
from adaptgrasp.sim.space import SPACE_TASK, TASK_ID, TASK_ID_V0
from adaptgrasp.sim.task import GraspLiftEnv

HOLD_STILL_STEPS = 10


def _space(**overrides):
    return gym.make(TASK_ID, snapshot=False, **overrides).unwrapped


def test_the_space_context_has_nine_entries_drawn_and_normalized_on_log_scales():
    ranges = physics.SPACE_RANGES
    assert ranges.names == (*physics.PARAM_NAMES, "crush_strength")
    env = _space()
    obs, info = env.reset(seed=0)
    assert obs["e"].shape == (9,) and env.action_space.shape == (5,)
    assert "crush_strength" in info["physics"]
    # log scale: the geometric middle of each log range is e = 0, and e round-trips
    middle = physics.NOMINAL.replace(gravity_z=-math.sqrt(9.81 * 0.1), mass_scale=1.0,
                                     crush_strength=math.sqrt(5.0 * 15.0))
    e, _ = physics.normalize(middle, ranges)
    assert e[physics.PARAM_NAMES.index("gravity_z")] == pytest.approx(0.0, abs=1e-6)
    assert e[-1] == pytest.approx(0.0, abs=1e-6)
    params = physics.sample(np.random.default_rng(3), ranges)
    back = physics.denormalize(physics.normalize(params, ranges)[0], ranges)
    assert np.allclose(back.as_array(ranges.names), params.as_array(ranges.names), rtol=1e-5)
    # drawn log-uniformly: half the episodes below the geometric middle of gravity, each decade as likely
    gravity = np.array([abs(physics.sample(np.random.default_rng(i), ranges).gravity_z) for i in range(2000)])
    assert np.mean(gravity < math.sqrt(9.81 * 0.1)) == pytest.approx(0.5, abs=0.04)
    assert np.mean(gravity < 1.0) == pytest.approx(math.log(10) / math.log(98.1), abs=0.04)
    env.close()


def test_the_paper_task_keeps_its_eight_entries_and_its_draws():
    env = GraspLiftEnv(snapshot=False)
    obs, info = env.reset(seed=5)
    assert obs["e"].shape == (8,) and env.action_space.shape == (4,) and "crush_strength" not in info["physics"]
    rng = np.random.default_rng([5, 0])
    drawn = rng.uniform(physics.PAPER_RANGES.lows(), physics.PAPER_RANGES.highs())
    assert np.allclose(env.params.as_array(), drawn)
    assert env.params.crushing_force == math.inf
    env.close()


def test_the_squeeze_command_sets_the_jaw_force_limit_on_a_log_scale():
    env = _space()
    env.reset(seed=0)
    low, high = SPACE_TASK.squeeze_range
    for command, force in ((-1.0, low), (0.0, math.sqrt(low * high)), (1.0, high)):
        env.step(np.array([0, 0, 0, -1, command]))
        assert np.allclose(env.model.actuator_forcerange[4:6], [[-force, force], [-force, force]])
    env.close()


def _grasp_and_hold(env, seed, forced, hold_force):
    """Grasp firmly and lift 3 cm with the scripted controller, then hold still with the jaws' force limit set to
    hold_force: whether the target is still held after HOLD_STILL_STEPS, and how far it slid down."""
    controller = SpaceController("fixed", ScriptedSettings(squeeze=20.0, lift_speed=0.3, close_speed=0.2))
    env.reset(seed=seed, options={"physics": {**forced, "crush_strength": 1e6}})
    controller.reset(env)
    info = {"lift_height": 0.0}
    while info["lift_height"] < 0.03:
        *_, terminated, truncated, info = env.step(controller.act(env))
        assert not (terminated or truncated), info["failure"]
    low, high = env.config.squeeze_range
    command = 2.0 * math.log(hold_force / low) / math.log(high / low) - 1.0
    lifted = info["lift_height"]
    for _ in range(HOLD_STILL_STEPS):
        *_, terminated, truncated, info = env.step(np.array([0.0, 0.0, 0.0, 1.0, command]))
        if terminated or truncated:
            break
    return info["is_grasped"] and info["failure"] is None, lifted - info["lift_height"]


def _jaw_force_while_holding(task_id, seed, squeeze):
    """Each jaw's force (its motor's reading, N) on a target held still 3 cm up with the force limit at `squeeze`,
    and the target's width across the jaws (m)."""
    env = gym.make(task_id, snapshot=False, horizon=200, force_sensing=True).unwrapped
    controller = SpaceController("fixed", ScriptedSettings(squeeze=squeeze, lift_speed=0.3, close_speed=0.2))
    obs, _ = env.reset(seed=seed, options={"physics": {"crush_strength": 1e6, "gravity_z": -1.62, "mu_obj": 1.0}})
    controller.reset(env)
    info = {"lift_height": 0.0}
    while info["lift_height"] < 0.03:
        obs, _, terminated, truncated, info = env.step(controller.act(env))
        assert not (terminated or truncated), info["failure"]
    for _ in range(HOLD_STILL_STEPS):
        obs, *_ = env.step(controller.act(env) * np.array([0.0, 0.0, 0.0, 1.0, 1.0]))
    width = float(env.gripper.max_aperture - 2.0 * env.data.qpos[env._finger_slice][0])
    env.close()
    return obs["force"][6:8], width


def test_the_commanded_squeeze_is_delivered_by_stiff_jaws_and_capped_by_soft_ones():
    # A position servo aimed at its closed end presses with at most stiffness x the travel left (half the target's
    # width): v1's 5,000 N/m deliver the 20 N commanded, v0's 500 N/m only 250 N/m x the width (17 N on 6.7 cm).
    capped = 0
    for seed in (0, 1):
        force, _ = _jaw_force_while_holding(TASK_ID, seed, 20.0)
        assert np.allclose(force, 20.0, rtol=0.05), (seed, force)
        force, width = _jaw_force_while_holding(TASK_ID_V0, seed, 20.0)
        assert np.allclose(force, min(20.0, 500.0 * width / 2.0), rtol=0.1), (seed, force, width)
        capped += bool(force.max() < 0.9 * 20.0)
    assert capped  # seed 0's 6.7 cm target: 17 N


def test_the_squeeze_that_holds_grows_with_weight_over_friction():
    # a 0.3 kg target between pads of pair friction 0.4 weighs 2.94 N at Earth: the static two-pad hold needs
    # m |g| / (2 mu) = 3.68 N; on the Moon 0.61 N
    env = _space(horizon=200)
    forced = {"mass_scale": 3.0, "mu_obj": 0.3, "mu_gripper": 0.5}
    need = {g: 0.3 * abs(g) / (2 * 0.4) for g in (-9.81, -1.62)}
    for seed in (2, 3):
        held, _ = _grasp_and_hold(env, seed, {**forced, "gravity_z": -9.81}, 3.0 * need[-9.81])
        assert held
        held, slid = _grasp_and_hold(env, seed, {**forced, "gravity_z": -9.81}, 0.3 * need[-9.81])
        assert not held or slid > 0.01
        # the squeeze that lets it slip at Earth (1.1 N) holds it on the Moon, 1.8x the six times smaller need there
        held, slid = _grasp_and_hold(env, seed, {**forced, "gravity_z": -1.62}, 0.3 * need[-9.81])
        assert held and slid < 0.005
    env.close()


def test_a_pad_pressing_past_the_crushing_force_breaks_the_target():
    env = _space()
    squeeze = ScriptedSettings(squeeze=5.0, lift_speed=1.0, close_speed=0.2)
    outcomes = {}
    for strength in (1.0, 1000.0):  # crushing force = strength x mass_scale: 1 N and 1,000 N
        for seed in range(3):
            env.reset(seed=seed, options={"physics": {"crush_strength": strength, "mass_scale": 1.0,
                                                      "gravity_z": -1.62}})
            controller = SpaceController("fixed", squeeze)
            controller.reset(env)
            done = False
            while not done:
                *_, terminated, truncated, info = env.step(controller.act(env))
                done = terminated or truncated
            outcomes.setdefault(strength, []).append(info["failure"])
    assert outcomes[1.0] == ["crushed"] * 3
    assert "crushed" not in outcomes[1000.0] and outcomes[1000.0].count(None) >= 2
    env.close()


def test_a_sustained_press_crushes_and_a_first_contacts_spike_does_not():
    """A light target (crushing force 1.5 N): a 1 N squeeze whose 100 Hz pad force spikes past 1.5 N at first contact
    lifts it; a 2 N squeeze, sustained past 1.5 N, crushes it."""
    env = _space()
    samples = []
    read = env._target_contacts

    def sampled():  # the pad force at every 100 Hz check, to show the spike the criterion ignores
        force, touching = read()
        samples.append(force)
        return force, touching

    env._target_contacts = sampled
    forced = {"mass_scale": 0.2, "crush_strength": 7.5, "gravity_z": -1.62, "mu_obj": 1.0}
    spiked = 0
    for squeeze, crushed, seeds in ((1.0, False, range(8)), (2.0, True, range(3))):
        for seed in seeds:
            env.reset(seed=seed, options={"physics": forced})
            assert env.params.crushing_force == pytest.approx(1.5)
            controller = SpaceController("fixed", ScriptedSettings(squeeze=squeeze, lift_speed=1.0, close_speed=0.2))
            controller.reset(env)
            samples.clear()
            done = False
            while not done:
                *_, terminated, truncated, info = env.step(controller.act(env))
                done = terminated or truncated
            assert (info["failure"] == "crushed") == crushed, (squeeze, seed, info["failure"])
            if not crushed:
                assert info["success"]
                spiked += max(samples) > 1.5
    assert spiked >= 2  # the first touch does knock past the crushing force, for a few milliseconds (3 of 8)
    env.close()


def _push(env, forced, steps=60):
    """With open jaws, come down 3 cm beside the target and sweep the near finger 4.5 cm towards it along the closing
    axis (its outer face, 6-14 mm outside its pad, ends up to 3 cm past the target's near face), then stay still:
    the episode's failure and how far the target moved from its rest position."""
    env.reset(seed=4, options={"physics": {**forced, "mass_scale": 1.0, "crush_strength": 1e6}})
    target = env.data.xpos[env.handles.target_body].copy()
    pad = env.gripper.max_aperture / 2.0  # the +y pad's offset from the TCP when open
    face = target[1] - env._grasp_width / 2.0  # the target's near face (its narrow side lies along y)
    low = max(env._rest_z, 0.02)
    start = np.array([target[0], face - pad - 0.03, low])
    waypoints = [start + [0, 0, 0.12], start, start + [0, 0.045, 0]]
    info = {"failure": None}
    for _ in range(steps):
        if waypoints[1:] and np.linalg.norm(env.data.qpos[env._arm_slice][:3] - waypoints[0]) < 0.003:
            waypoints.pop(0)
        action = np.zeros(5)
        action[:3] = np.clip((waypoints[0] - env._setpoint[:3]) / env.config.max_displacement, -1, 1)
        action[3], action[4] = -1.0, -1.0
        *_, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    return info["failure"], float(np.linalg.norm(env.data.xpos[env.handles.target_body] - env._rest_pos))


def test_a_pushed_target_floats_away_in_microgravity_but_stays_near_on_earth():
    env = _space(horizon=120)
    still = {"restitution": 0.0, "damping_lin": 0.0, "damping_ang": 0.0, "mu_obj": 0.5}
    failure, moved = _push(env, {**still, "gravity_z": -9.81, "mu_table": 1.0})
    assert failure is None and 0.005 < moved < 0.03  # pushed along, stopped by the table's friction
    failure, moved = _push(env, {**still, "gravity_z": -0.1, "mu_table": 0.05})
    assert failure == "floated_away" and moved >= 0.05
    env.close()


def test_bad_space_settings_are_refused():
    with pytest.raises(ValueError, match="squeeze_range"):
        SPACE_TASK.replace(squeeze_range=(0.0, 30.0))
    with pytest.raises(ValueError, match="float_away must be None or lie in"):
        SPACE_TASK.replace(float_away=2.0)
    with pytest.raises(ValueError, match="same entries of e"):
        SPACE_TASK.replace(physics_ranges=physics.PAPER_RANGES)
    with pytest.raises(ValueError, match="crush_strength must be > 0"):
        physics.check_params(physics.NOMINAL.replace(crush_strength=0.0))
