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
from adaptgrasp.sim.task import TaskConfig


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


@pytest.mark.parametrize("proprioception, d_p", [(False, 3), (True, 5)])
@pytest.mark.parametrize("variant, d_e", [("latent", 0), ("latent_env", 8)])
def test_latent_variants_sizes_and_only_p_changes(grammar_dir, variant, d_e, proprioception, d_p):
    size = 32 + d_p + d_e  # 35 / 43 with the displacement alone, 37 / 45 with finger gap and TCP height
    env = make_variant_env(variant, TaskConfig(proprioception=proprioception), grammar_dir=str(grammar_dir))
    assert env.observation_space.shape == (size,)
    trace = np.stack(_rollout(env, seed=3))
    assert trace.shape[1] == size and np.all(np.isfinite(trace))
    changing = np.flatnonzero(np.ptp(trace, axis=0) > 0)
    assert set(changing) <= set(range(32, 32 + d_p)) and len(changing) > 0  # p_t sits right after z_0 (32)
    _, info = env.reset(seed=3)
    base = env.unwrapped
    p_t = trace[0][32:32 + d_p] / P_SCALE
    assert np.allclose(p_t[:3], base.data.xpos[base.handles.target_body] - base.data.qpos[base._arm_slice][:3],
                       atol=1e-5)
    if proprioception:  # finger gap and TCP height, as the simulator has them
        assert np.allclose(p_t[3:], [base._last_state["gap"], base._last_state["tcp_z"]], atol=1e-5)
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


def test_latent_env_with_the_e_free_encoder_is_latent_plus_e(grammar_dir):
    """The z_encoder ablation: z_0 of the latent variant's encoder, then p_t and e as in latent_env."""
    from adaptgrasp.learning.config import TrainConfig

    latent = make_variant_env("latent", grammar_dir=str(grammar_dir))
    ablated = make_variant_env("latent_env", grammar_dir=str(grammar_dir), encoder="latent")
    own = make_variant_env("latent_env", grammar_dir=str(grammar_dir))
    a, _ = latent.reset(seed=11)
    b, info = ablated.reset(seed=11)
    c, _ = own.reset(seed=11)
    assert b.shape == c.shape and np.array_equal(b[: a.shape[0]], a)
    assert np.allclose(b[a.shape[0]:], info["e"]) and not np.array_equal(b[:32], c[:32])
    for env in (latent, ablated, own):
        env.close()
    assert TrainConfig(variant="latent_env", z_encoder="latent").encoder_artifact == "latent"
    assert TrainConfig(variant="latent_env", z_encoder="latent").label == "latent_env (z_encoder latent)"
    assert TrainConfig(variant="latent_env", z_encoder="latent", e_scale=0.1).label == \
        "latent_env (z_encoder latent, e_scale 0.1)"
    assert TrainConfig(variant="latent").label == "latent"
    assert TrainConfig(variant="latent").encoder_artifact == "latent"
    assert TrainConfig(variant="state").encoder_artifact is None
    with pytest.raises(ValueError, match="latent_env variant only"):
        TrainConfig(variant="latent", z_encoder="latent")


def test_stale_e_shows_each_episode_the_previous_episodes_e(grammar_dir):
    """The e_observed control: the e block (and the encoder's e) of episode k is episode k-1's true e."""
    from adaptgrasp.learning.config import TrainConfig

    env = make_variant_env("latent_env", grammar_dir=str(grammar_dir), e_observed="stale")
    true_e = []
    for k in range(3):
        obs, info = env.reset(seed=20 + k)
        true_e.append(info["e_true"])
        assert np.allclose(obs[-8:], true_e[k - 1] if k else true_e[0])
        assert np.array_equal(info["e"], obs[-8:])
        obs, *_, info = env.step(np.zeros(env.action_space.shape, np.float32))
        assert np.allclose(obs[-8:], true_e[k - 1] if k else true_e[0])
    assert not np.allclose(true_e[1], true_e[2])
    env.close()
    # the encoder reads the stale e too: latent_env's z_0 (its fusion model takes e) differs from the true-e one
    stale, plain = (make_variant_env("latent_env", grammar_dir=str(grammar_dir), e_observed=mode)
                    for mode in ("stale", "true"))
    stale.reset(seed=20)
    a, _ = stale.reset(seed=21)
    b, _ = plain.reset(seed=21)
    assert not np.allclose(a[:32], b[:32])  # z_0 encoded with episode 20's e
    assert np.array_equal(a[32:-8], b[32:-8])  # same episode: same p_t
    stale.close()
    plain.close()
    assert TrainConfig(variant="latent_env", e_observed="stale").label == "latent_env (stale e)"
    with pytest.raises(ValueError, match="e_observed 'stale' is for the latent_env variant only"):
        TrainConfig(variant="latent", e_observed="stale")
    with pytest.raises(ValueError, match="e_observed must be 'true' or 'stale'"):
        make_variant_env("latent_env", grammar_dir=str(grammar_dir), e_observed="noise")


def test_e_scale_defaults_per_variant_and_is_saved_resolved():
    from adaptgrasp.learning.config import TrainConfig

    assert TrainConfig(variant="latent_env").e_scale == 0.25 and TrainConfig(variant="latent_env").label == "latent_env"
    assert TrainConfig(variant="latent_env", e_scale=1.0).label == "latent_env (e_scale 1)"
    assert TrainConfig(variant="latent").e_scale == 1.0 and TrainConfig(variant="state").e_scale == 1.0
    assert TrainConfig(variant="latent_env").to_dict()["e_scale"] == 0.25
    # a config saved before the option existed ran with e unscaled
    assert TrainConfig.from_dict({"variant": "latent_env"}).e_scale == 1.0
    assert TrainConfig.from_dict({"variant": "latent"}).e_scale == 1.0


def test_visual_variant_holds_the_first_snapshot():
    env = make_variant_env("visual", TaskConfig(proprioception=True))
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
    env = make_variant_env("state")
    assert env.observation_space.shape == (StateObservation.SIZE,)
    trace = np.stack(_rollout(env, seed=1))
    assert trace.shape[1] == StateObservation.SIZE and np.all(np.isfinite(trace))
    static = slice(7, 7 + 3 + 1 + 6 + 8)  # extents, mass, gripper, e
    assert np.ptp(trace[:, static], axis=0).max() == 0
    # Lengths in decimetres, as every other variant's p_t: the displacement, gap and TCP height, and the velocity as
    # the displacement's change per control step.
    inner = env.unwrapped
    obs, info = env.reset(seed=1)
    # e where TrainConfig.e_scale scales it (adaptgrasp.learning.context.ScaledContext's e_start)
    assert np.allclose(obs[StateObservation.E_START:StateObservation.E_START + 8], info["e"])
    tcp = inner.data.qpos[inner.handles.arm_qpos[:3]]
    assert np.allclose(obs[:3], P_SCALE * (inner.data.xpos[inner.handles.target_body] - tcp), atol=1e-5)
    gap = inner.gripper.max_aperture - inner.data.qpos[inner._finger_slice].sum()
    assert np.allclose(obs[25:27], P_SCALE * np.array([gap, tcp[2]]), atol=1e-5)
    after, *_ = env.step(np.array([0.5, 0.0, -0.5, -1.0]))
    assert np.allclose(after[-3:], after[:3] - obs[:3], atol=1e-6) and np.abs(after[-3:]).max() > 0.05
    env.close()


def test_symlog_p_transform_resolves_millimetres_and_leaves_the_rest_of_p_t_linear():
    obs = {"p": np.array([0.001, -0.003, 0.3]), "proprio": np.array([0.02, 0.1, 0.004, 0.0, -0.002])}
    linear, symlog = execution_state(obs), execution_state(obs, "symlog")
    assert np.allclose(linear, P_SCALE * np.concatenate([obs["p"], obs["proprio"]]))
    # sign(p) ln(1 + |p| / 5 mm): 1 mm -> 0.182, -3 mm -> -0.470, 30 cm -> 4.111
    assert np.allclose(symlog[:3], [np.log(1.2), -np.log(1.6), np.log(61.0)], atol=1e-6)
    assert np.array_equal(symlog[3:], linear[3:])  # gap, height and set-point error stay in decimetres
    assert P_SYMLOG_UNIT == 0.005
    # monotone and odd, so it keeps every ordering and the sign of each axis
    grid = np.linspace(-0.4, 0.4, 801)
    values = [execution_state({"p": np.array([x, -x, 0.0])}, "symlog") for x in grid]
    assert np.all(np.diff([v[0] for v in values]) > 0) and np.allclose([v[1] for v in values], [-v[0] for v in values])
    with pytest.raises(ValueError, match=r"p_transform must be one of \['linear', 'symlog'\], got 'cm'"):
        execution_state(obs, "cm")


@pytest.mark.parametrize("variant", ["latent_env", "state"])
def test_each_variant_feeds_its_displacement_through_the_p_transform(grammar_dir, variant):
    envs = {t: make_variant_env(variant, TaskConfig(proprioception=True), grammar_dir=str(grammar_dir), p_transform=t)
            for t in ("linear", "symlog")}
    start = 32 if variant == "latent_env" else 0
    obs = {t: env.reset(seed=4)[0] for t, env in envs.items()}
    p = obs["linear"][start:start + 3] / P_SCALE
    assert np.allclose(obs["symlog"][start:start + 3], np.sign(p) * np.log1p(np.abs(p) / P_SYMLOG_UNIT), atol=1e-5)
    rest = np.r_[0:start, start + 3:obs["linear"].size]
    assert np.array_equal(obs["symlog"][rest], obs["linear"][rest])  # same episode, only the displacement differs
    for env in envs.values():
        env.close()
    with pytest.raises(ValueError, match="p_transform must be one of"):
        make_variant_env(variant, grammar_dir=str(grammar_dir), p_transform="cm")


def test_bad_variant_and_missing_grammar_raise(tmp_path):
    with pytest.raises(ValueError, match="variant must be one of"):
        make_variant_env("pixels")
    with pytest.raises(ValueError, match="needs grammar_dir"):
        make_variant_env("latent")
    with pytest.raises(ValueError, match="grammar fit"):
        make_variant_env("latent", grammar_dir=str(tmp_path))


def test_setpoint_error_is_the_default_p_t_and_runs_without_it_are_their_own_arm(grammar_dir):
    from adaptgrasp.learning.config import TaskOptions, TrainConfig

    config = TrainConfig(variant="latent_env")
    assert config.task.setpoint_error and config.label == "latent_env"
    assert TrainConfig(variant="latent", task=TaskOptions(setpoint_error=False)).label == "latent (no setpoint_error)"
    assert TrainConfig.from_dict(config.to_dict()).task.setpoint_error
    saved_before = TrainConfig.from_dict({"variant": "latent_env", "task": {}})  # written while it defaulted to off
    assert not saved_before.task.setpoint_error and \
        saved_before.label == "latent_env (e_scale 1, no setpoint_error, gamma 0.8, undiscounted fill)"
    with pytest.raises(ValueError, match="setpoint_error needs task.proprioception"):
        TaskOptions(proprioception=False)
    assert not TaskOptions(proprioception=False, setpoint_error=False).task_config().proprioception
    env = make_variant_env("latent_env", config.task.task_config(), grammar_dir=str(grammar_dir))
    assert env.observation_space.shape == (32 + 8 + 8,)
    obs, info = env.reset(seed=3)
    assert np.allclose(obs[-8:], info["e"])  # e stays last: ScaledContext scales the last 8 entries
    state = make_variant_env("state", config.task.task_config())
    assert state.observation_space.shape == (StateObservation.SIZE + 3,) == state.reset(seed=3)[0].shape
    for e in (env, state):
        e.close()


def test_the_fill_discount_follows_gamma_and_older_runs_read_as_undiscounted():
    from adaptgrasp.learning.config import TaskOptions, TrainConfig

    config = TrainConfig(variant="latent_env")
    assert (config.gamma, config.task.fill_discount, config.label) == (0.9, 0.9, "latent_env")
    assert config.task.task_config().reward_weights.fill_discount == 0.9
    longer = TrainConfig(gamma=0.95)
    assert longer.task.fill_discount == 0.95 and longer.label == "latent_env (gamma 0.95)"
    assert TrainConfig(task=TaskOptions(fill_discount=1.0)).label == "latent_env (undiscounted fill)"
    other = TrainConfig(gamma=0.8, task=TaskOptions(fill_discount=0.5))
    assert other.label == "latent_env (gamma 0.8, fill_discount 0.5)"
    assert TrainConfig.from_dict(config.to_dict()) == config
    saved_12_14 = config.to_dict()  # a config saved before fill_discount existed, when gamma defaulted to 0.8
    del saved_12_14["task"]["fill_discount"]
    saved_12_14["gamma"] = 0.8
    before = TrainConfig.from_dict(saved_12_14)
    assert (before.gamma, before.task.fill_discount) == (0.8, 1.0)
    assert before.label == "latent_env (gamma 0.8, undiscounted fill)"
    assert TaskOptions().task_config().reward_weights.fill_discount == 1.0  # on its own: the env's default reward
    for bad in (0, 1.2, "0.9"):
        with pytest.raises(ValueError, match=r"task.fill_discount must lie in \(0, 1\]"):
            TaskOptions(fill_discount=bad)
