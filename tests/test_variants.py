"""Observation variants: sizes, what changes within an episode, and that they come from the reset's snapshot."""

import numpy as np
import pytest

from adaptgrasp.learning.variants import (
    P_SCALE,
    P_SYMLOG_UNIT,
    StateObservation,
    execution_state,
    make_variant_env,
    snapshot_image,
)
from adaptgrasp.sim.config import TaskConfig


def _rollout(env, seed, steps=6):
    obs, info = env.reset(seed=seed)
    trace = [obs]
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        obs, _, terminated, truncated, _ = env.step(rng.uniform(-1, 1, env.action_space.shape))
        trace.append(obs)
        if terminated or truncated:
            break
    return trace


def _unsymlog(x):
    return np.sign(x) * np.expm1(np.abs(x)) * P_SYMLOG_UNIT


@pytest.mark.parametrize("task, d_p", [({"proprioception": False, "setpoint_error": False}, 3),
                                       ({"setpoint_error": False}, 5), ({}, 8)])
@pytest.mark.parametrize("variant, d_e", [("latent", 0), ("latent_env", 8)])
def test_latent_variants_sizes_and_only_p_changes(grammar_dir, variant, d_e, task, d_p):
    size = 32 + d_p + d_e  # 35 / 43 with the displacement alone (the paper's example), 40 / 48 by default
    env = make_variant_env(variant, TaskConfig(**task), grammar_dir=str(grammar_dir))
    assert env.observation_space.shape == (size,)
    trace = np.stack(_rollout(env, seed=3))
    assert trace.shape[1] == size and np.all(np.isfinite(trace))
    changing = np.flatnonzero(np.ptp(trace, axis=0) > 0)
    assert set(changing) <= set(range(32, 32 + d_p)) and len(changing) > 0  # p_t sits right after z_0 (32)
    _, info = env.reset(seed=3)
    base = env.unwrapped
    p_t = trace[0][32:32 + d_p]
    assert np.allclose(_unsymlog(p_t[:3]), base.data.xpos[base.handles.target_body] - base.data.qpos[base._arm_slice][:3],
                       atol=1e-5)
    if d_p > 3:  # finger gap and TCP height, as the simulator has them, in decimetres
        assert np.allclose(p_t[3:5] / P_SCALE, [base._last_state["gap"], base._last_state["tcp_z"]], atol=1e-5)
    if variant == "latent_env":
        assert np.allclose(trace[0][32 + d_p:], info["e"])
    env.close()


def test_latent_code_differs_between_episodes(grammar_dir):
    env = make_variant_env("latent_env", grammar_dir=str(grammar_dir))
    a, _ = env.reset(seed=0)
    b, _ = env.reset(seed=1)
    assert not np.allclose(a[:32], b[:32])
    again, _ = env.reset(seed=0)
    assert np.array_equal(a, again)
    env.close()


def test_e_scale_defaults_per_variant():
    from adaptgrasp.learning.config import TrainConfig

    assert TrainConfig(variant="latent_env").input_e_scale == 0.25 and TrainConfig(variant="latent_env").label == \
        "latent_env"
    assert TrainConfig(variant="latent_env", e_scale=1.0).label == "latent_env (e_scale=1)"
    assert TrainConfig(variant="latent").input_e_scale == 1.0 and TrainConfig(variant="state").input_e_scale == 1.0
    assert TrainConfig.from_dict(TrainConfig(variant="latent_env", e_scale=0.5).to_dict()).input_e_scale == 0.5


def test_visual_variant_holds_the_first_snapshot():
    env = make_variant_env("visual", TaskConfig(setpoint_error=False))
    trace = _rollout(env, seed=2)
    assert env.observation_space["image"].shape == (4, 64, 64)
    first = trace[0]["image"]
    assert first.dtype == np.uint8 and first.shape == (4, 64, 64)
    assert env.observation_space["p"].shape == (5,)  # displacement, finger gap, TCP height
    assert all(np.array_equal(o["image"], first) for o in trace)
    assert not all(np.array_equal(o["p"], trace[0]["p"]) for o in trace)
    assert env.observation_space.contains(trace[-1])
    env.close()


def test_snapshot_image_downsamples_rgb_and_scales_depth():
    rgb = np.zeros((128, 128, 3), np.uint8)
    rgb[:64] = 200
    depth = np.full((128, 128), 0.5, np.float32)
    image = snapshot_image({"rgb": rgb, "depth": depth}, 64)
    assert image.shape == (4, 64, 64)
    assert image[0, :32].min() == 200 and image[0, 32:].max() == 0
    assert np.all(image[3] == 128)  # 0.5 m of the 1 m depth range
    with pytest.raises(ValueError, match="multiple"):
        snapshot_image({"rgb": rgb, "depth": depth}, 60)


def test_state_variant_is_privileged_and_sized():
    env = make_variant_env("state", TaskConfig(setpoint_error=False))
    assert env.observation_space.shape == (StateObservation.SIZE,)
    trace = np.stack(_rollout(env, seed=1))
    assert trace.shape[1] == StateObservation.SIZE and np.all(np.isfinite(trace))
    static = slice(7, 7 + 3 + 1 + 6 + 8)  # extents, mass, gripper, e
    assert np.ptp(trace[:, static], axis=0).max() == 0
    # As every other variant's p_t: the displacement on its log scale, gap and TCP height in decimetres, and the
    # velocity as the (transformed) displacement's change per control step.
    inner = env.unwrapped
    obs, info = env.reset(seed=1)
    # e where TrainConfig.e_scale scales it (adaptgrasp.learning.context.ScaledContext's e_start)
    assert np.allclose(obs[StateObservation.E_START:StateObservation.E_START + 8], info["e"])
    tcp = inner.data.qpos[inner.handles.arm_qpos[:3]]
    assert np.allclose(_unsymlog(obs[:3]), inner.data.xpos[inner.handles.target_body] - tcp, atol=1e-5)
    gap = inner.gripper.max_aperture - inner.data.qpos[inner._finger_slice].sum()
    assert np.allclose(obs[25:27], P_SCALE * np.array([gap, tcp[2]]), atol=1e-5)
    after, *_ = env.step(np.array([0.5, 0.0, -0.5, -1.0]))
    assert np.allclose(after[-3:], after[:3] - obs[:3], atol=1e-6) and np.abs(after[-3:]).max() > 0.05
    env.close()


def test_p_t_resolves_millimetres_on_a_log_scale_and_keeps_the_rest_in_decimetres():
    obs = {"p": np.array([0.001, -0.003, 0.3]), "proprio": np.array([0.02, 0.1, 0.004, 0.0, -0.002])}
    p_t = execution_state(obs)
    # sign(p) ln(1 + |p| / 5 mm): 1 mm -> 0.182, -3 mm -> -0.470, 30 cm -> 4.111
    assert np.allclose(p_t[:3], [np.log(1.2), -np.log(1.6), np.log(61.0)], atol=1e-6)
    assert np.allclose(p_t[3:], P_SCALE * obs["proprio"])  # gap, height and set-point error in decimetres
    assert P_SYMLOG_UNIT == 0.005
    # monotone and odd, so it keeps every ordering and the sign of each axis
    grid = np.linspace(-0.4, 0.4, 801)
    values = [execution_state({"p": np.array([x, -x, 0.0])}) for x in grid]
    assert np.all(np.diff([v[0] for v in values]) > 0) and np.allclose([v[1] for v in values], [-v[0] for v in values])


def test_bad_variant_and_missing_grammar_raise(tmp_path):
    with pytest.raises(ValueError, match="variant must be one of"):
        make_variant_env("pixels")
    with pytest.raises(ValueError, match="needs grammar_dir"):
        make_variant_env("latent")
    with pytest.raises(ValueError, match="grammar fit"):
        make_variant_env("latent", grammar_dir=str(tmp_path))


def test_training_trains_on_the_task_gym_make_gives(grammar_dir):
    """One recommended configuration: gym.make's GraspLift-v0 is exactly the task `adaptgrasp train` trains on by
    default (reward weights, success fill discounted by the learner's gamma, proprioception with set-point error),
    and an option given to train reaches the task."""
    import gymnasium as gym

    from adaptgrasp.learning.config import TrainConfig
    from adaptgrasp.learning.variants import variant_task_config
    from adaptgrasp.sim.rewards import DEFAULT_WEIGHTS

    env = gym.make("adaptgrasp/GraspLift-v0")
    made = env.unwrapped.config
    env.close()
    for variant in ("latent_env", "latent", "visual"):
        assert variant_task_config(variant, TrainConfig(variant=variant).task_config()) == made
    assert made.reward_weights == DEFAULT_WEIGHTS and made.fill_discount == TrainConfig().gamma
    assert made.proprioception and made.setpoint_error
    other = TrainConfig(gamma=0.95, reward={"touch": 0.0}).task_config()
    assert other.fill_discount == 0.95 and other.reward_weights == {**DEFAULT_WEIGHTS, "touch": 0.0}
    observed = make_variant_env("latent_env", TrainConfig().task_config(), grammar_dir=str(grammar_dir))
    assert observed.observation_space.shape == (32 + 8 + 8,)
    obs, info = observed.reset(seed=3)
    assert np.allclose(obs[-8:], info["e"])  # e stays last: ScaledContext scales the last 8 entries
    state = make_variant_env("state", TrainConfig().task_config())
    assert state.observation_space.shape == (StateObservation.SIZE + 3,) == state.reset(seed=3)[0].shape
    for e in (observed, state):
        e.close()
