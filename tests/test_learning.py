"""SAC training runs: configuration errors, the run folder and its logs, checkpoint/resume, the snapshot replay
buffer, and loaded policies."""

import csv
import json
import shutil

import numpy as np
import pytest
import torch
from gymnasium import spaces

from adaptgrasp.learning import visual
from adaptgrasp.learning.config import TaskOptions, TrainConfig, VisualOptions
from adaptgrasp.learning.runs import latest_checkpoint, load_policy, model_at, policy_steps
from adaptgrasp.learning.train import restore, train
from adaptgrasp.learning.visual import SnapshotReplayBuffer, random_shift

EASY = TaskOptions(randomize_physics=False, object_ids=("box/0",), gripper_ids=(0,))
TINY = dict(n_envs=2, gradient_steps=1, learning_starts=100, batch_size=32, buffer_size=2_000, net_arch=(32, 32),
            eval_every=300, eval_episodes=2, checkpoint_every=300, demo_episodes=3, task=EASY)


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.parametrize("field, value, match", [
    ("variant", "pixels", "variant must be one of"),
    ("total_steps", 0, "total_steps"),
    ("gamma", 1.0, "gamma"),
    ("n_envs", 100, "n_envs"),
    ("net_arch", (), "net_arch"),
    ("target_entropy", float("nan"), "target_entropy"),
    ("e_scale", 0.0, "e_scale"),
    ("e_scale", float("nan"), "e_scale"),
    ("learning_rate_final", 1e-3, r"learning_rate_final must lie in \(0, learning_rate = 0.0003\]"),
    ("learning_rate_final", 0.0, "learning_rate_final"),
    ("anneal_from", 1.0, r"anneal_from must lie in \[0, 1\)"),
    ("anneal_from", -0.1, "anneal_from"),
    ("target_entropy_final", 11.0, r"target_entropy_final \(per action dimension\) must lie in \[-50, 10\]"),
    ("target_entropy_final", float("nan"), "target_entropy_final"),
    ("held_target_entropy", -60.0, r"held_target_entropy \(per action dimension\) must lie in \[-50, 10\]"),
    ("reward", {"touhc": -1.0}, r"train.reward: unknown reward term\(s\) \['touhc'\]; accepted: \['reach'"),
    ("reward", {"touch": float("inf")}, r"train.reward.touch must be a finite number in \[-100, 100\]"),
    ("visual", VisualOptions(image_shift=17), r"visual.image_shift must lie in \[0, 16\]"),
    ("visual", VisualOptions(snapshot_group=5), r"snapshot_group must lie in \[1, 64\] and divide train.batch_size"),
    ("task", TaskOptions(object_region=0.5), r"train.task.object_region must lie in \[0, 0.2\] m"),
])
def test_bad_training_config_names_the_field(field, value, match):
    with pytest.raises(ValueError, match=match):
        TrainConfig(**{field: value})


def test_e_scale_is_for_the_variants_that_observe_e():
    for variant in ("latent", "visual"):
        with pytest.raises(ValueError, match="e_scale 0.25 is for the latent_env and state variants only"):
            TrainConfig(variant=variant, e_scale=0.25)
    assert TrainConfig(variant="state", e_scale=0.25).label == "state (e_scale=0.25)"


def test_state_variant_scales_e_where_its_vector_holds_it():
    from adaptgrasp.learning.context import ScaledContext
    from adaptgrasp.learning.train import build_model, make_vec_env
    from adaptgrasp.learning.variants import StateObservation

    config = TrainConfig(variant="state", e_scale=0.25, **TINY)
    env = make_vec_env(config, seed=0, n_envs=1, subprocess=False)
    try:
        extractor = build_model(config, env).policy.actor.features_extractor
        size = env.observation_space.shape[0]
    finally:
        env.close()
    assert isinstance(extractor, ScaledContext) and size in (StateObservation.SIZE, StateObservation.SIZE + 3)
    expected = torch.ones(size)
    expected[StateObservation.E_START:StateObservation.E_START + 8] = 0.25
    assert torch.equal(extractor.scale, expected)


def test_settings_that_change_learning_name_their_arm_and_bookkeeping_does_not():
    # a report must never average a run with other learning settings with the default runs as seeds of one arm
    assert TrainConfig().label == "latent_env"
    assert TrainConfig(gradient_steps=8).label == "latent_env (gradient_steps=8)"
    assert TrainConfig(variant="latent", target_entropy=-2).label == "latent (target_entropy=-2)"
    assert TrainConfig(reward={"touch": 0.0}).label == "latent_env (reward.touch=0)"
    assert TrainConfig(variant="visual", visual=VisualOptions(image_shift=0)).label == "visual (visual.image_shift=0)"
    assert TrainConfig(visual=VisualOptions(image_shift=0)).label == "latent_env"  # read by visual only
    assert TrainConfig(seed=3, total_steps=1000, eval_every=10, grammar="elsewhere").label == "latent_env"


def test_scaled_context_multiplies_only_the_e_block():
    from adaptgrasp.learning.context import ScaledContext

    extractor = ScaledContext(spaces.Box(-np.inf, np.inf, (45,), np.float32), e_dims=8, e_scale=0.25)
    obs = torch.arange(2 * 45, dtype=torch.float32).reshape(2, 45)
    out = extractor(obs)
    assert extractor.features_dim == 45
    assert torch.equal(out[:, :37], obs[:, :37])
    assert torch.equal(out[:, 37:], 0.25 * obs[:, 37:])
    with pytest.raises(ValueError, match="e_dims"):
        ScaledContext(spaces.Box(-1, 1, (4,), np.float32), e_dims=5)
    middle = ScaledContext(spaces.Box(-np.inf, np.inf, (45,), np.float32), e_dims=8, e_scale=0.5, e_start=10)
    assert torch.equal(middle(obs)[:, 10:18], 0.5 * obs[:, 10:18])
    assert torch.equal(middle(obs)[:, :10], obs[:, :10]) and torch.equal(middle(obs)[:, 18:], obs[:, 18:])
    with pytest.raises(ValueError, match=r"e_start must lie in \[0, 37\]"):
        ScaledContext(spaces.Box(-np.inf, np.inf, (45,), np.float32), e_dims=8, e_start=38)


def test_latent_variant_without_grammar_fails_before_any_work(tmp_path):
    with pytest.raises(ValueError, match="grammar fit"):
        train(tmp_path / "run", TrainConfig(variant="latent", grammar=str(tmp_path / "none"), **TINY))
    assert not (tmp_path / "run").exists()


def test_run_folder_logs_and_resume(tmp_path, grammar_dir):
    out = tmp_path / "run"
    plain = {**TINY, "demo_episodes": 0}  # buffer sizes below count environment steps only (oracle rows: see below)
    config = TrainConfig(variant="latent_env", total_steps=600, grammar=str(grammar_dir), **plain)
    summary = train(out, config, progress=False)
    assert summary["steps"] == 600
    for name in ("config.json", "episodes.csv", "eval.csv", "summary.json", "final/model.zip"):
        assert (out / name).exists(), name
    assert list((out / "tensorboard").rglob("events.out.tfevents.*"))
    episodes = _rows(out / "episodes.csv")
    assert len(episodes) >= 600 // 50 and all(int(r["length"]) <= 50 for r in episodes)
    assert [int(r["step"]) for r in _rows(out / "eval.csv")] == [300, 600]

    with pytest.raises(ValueError, match="--resume"):
        train(out, config, progress=False)
    with pytest.raises(ValueError, match="different"):
        train(out, TrainConfig(variant="latent_env", total_steps=900, grammar=str(grammar_dir),
                               **{**plain, "batch_size": 16}), resume=True, progress=False)

    checkpoint = latest_checkpoint(out)
    assert checkpoint.name == "step_600"
    before = restore(checkpoint)
    final = load_policy(out)
    assert before.num_timesteps == 600
    # the checkpoint holds the learner as it ended: same entropy coefficient and weights as the final policy
    assert torch.equal(before.log_ent_coef, final.log_ent_coef)
    for a, b in zip(before.policy.state_dict().values(), final.policy.state_dict().values()):
        assert torch.equal(a, b)
    stored = before.replay_buffer.size()
    old_obs = before.replay_buffer.observations[: before.replay_buffer.pos].copy()
    assert stored == 600 // 2

    summary = train(out, TrainConfig(variant="latent_env", total_steps=900, grammar=str(grammar_dir), **plain),
                    resume=True, progress=False)
    assert summary["steps"] == 900
    after = restore(latest_checkpoint(out))
    assert after.num_timesteps == 900 and after.replay_buffer.size() == 900 // 2
    assert np.array_equal(after.replay_buffer.observations[: len(old_obs)], old_obs)  # the old transitions kept
    steps = [int(r["step"]) for r in _rows(out / "episodes.csv")]
    assert steps == sorted(steps) and steps[-1] <= 900 and any(s > 600 for s in steps)
    assert [int(r["step"]) for r in _rows(out / "eval.csv")] == [300, 600, 900]
    assert json.loads((out / "config.json").read_text())["total_steps"] == 900


def test_linear_decay_holds_then_falls_to_its_final_rate():
    from adaptgrasp.learning.train import LinearDecay

    decay = LinearDecay(3e-4, 3e-5, decay_from=100_000, total_steps=300_000)
    at = lambda step: decay(1 - step / 300_000)  # noqa: E731  (SB3 passes the progress remaining)
    assert at(0) == pytest.approx(3e-4) and at(100_000) == pytest.approx(3e-4)
    assert at(200_000) == pytest.approx(1.65e-4) and at(300_000) == pytest.approx(3e-5)
    from adaptgrasp.learning.train import anneal_start, learning_rate_schedule

    default = learning_rate_schedule(TrainConfig())  # the recommended run: 3e-4, falling from a third of the way
    assert (default.initial, default.final, default.decay_from) == (3e-4, 3e-5, 100_000)
    assert anneal_start(TrainConfig(total_steps=1_200)) == 400
    assert learning_rate_schedule(TrainConfig(learning_rate_final=None)) == 3e-4  # constant, as in the paper
    assert TrainConfig(learning_rate_final=None).label == "latent_env (learning_rate_final=None)"


def test_decayed_learning_rate_reaches_the_optimizers_and_follows_an_extended_run(tmp_path):
    out = tmp_path / "run"
    options = dict(variant="state", learning_rate_final=1e-4, **TINY)
    train(out, TrainConfig(total_steps=300, anneal_from=2 / 3, **options), progress=False)
    model = restore(latest_checkpoint(out))
    # the last update ran at step 300 (progress remaining 0): the final rate, in all three optimizers
    optimizers = (model.actor.optimizer, model.critic.optimizer, model.ent_coef_optimizer)
    assert [o.param_groups[0]["lr"] for o in optimizers] == pytest.approx([1e-4] * 3)
    train(out, TrainConfig(total_steps=600, anneal_from=2 / 3, **options), resume=True, progress=False)
    resumed = restore(latest_checkpoint(out))
    assert resumed.critic.optimizer.param_groups[0]["lr"] == pytest.approx(1e-4)
    # extended to 600 the schedule stretches with the run (a share of it, like SB3's progress): the decay spans
    # 400-600, halfway at 500, and runs at the initial rate up to 400 (the saved 300-step schedule had ended at 300)
    assert resumed.lr_schedule(1 - 500 / 600) == pytest.approx(2e-4)
    assert resumed.lr_schedule(1 - 350 / 600) == pytest.approx(3e-4)


def test_entropy_target_holds_then_moves_to_its_final_value():
    from adaptgrasp.learning.train import target_entropy_at

    config = TrainConfig()  # the recommended run: -1 per dimension, falling to -3 from a third of the way
    assert [target_entropy_at(config, s) for s in (0, 100_000, 200_000, 300_000, 400_000)] == \
        pytest.approx([-1.0, -1.0, -2.0, -3.0, -3.0])
    constant = TrainConfig(target_entropy=-2.0, target_entropy_final=None)
    assert target_entropy_at(constant, 250_000) == -2.0
    assert TrainConfig.from_dict(constant.to_dict()).target_entropy_final is None  # saved with the run


def test_entropy_schedule_reaches_the_temperature_update_and_follows_an_extended_run(tmp_path):
    # a target raised to +5 per dimension from step 100 lies above the policy's entropy, so the temperature must
    # rise where the constant -1 target (below it) lowers it: the schedule reaches SAC's update, not just a field
    one = dict(variant="state", held_target_entropy=None, **TINY)  # one temperature, so log_ent_coef is all
    runs = {"constant": TrainConfig(total_steps=300, target_entropy_final=None, **one),
            "raised": TrainConfig(total_steps=300, target_entropy_final=5.0, **one)}
    for name, config in runs.items():
        train(tmp_path / name, config, progress=False, threads=1)
    constant, raised = (restore(latest_checkpoint(tmp_path / name)) for name in runs)
    assert constant.target_entropy == -4.0 and raised.target_entropy == pytest.approx(20.0)  # +5 x 4 at step 300
    assert float(raised.log_ent_coef.detach()) > 0.0 > float(constant.log_ent_coef.detach())
    # extended to 900 steps the ramp stretches with the run, to 300-900: the policy kept at 600 was updated under
    # -1 + 6 x 1/2 = 2 per dimension, not the +5 the checkpoint it resumed from holds, and the run ends at +5 again
    extended = TrainConfig(total_steps=900, target_entropy_final=5.0, **one)
    train(tmp_path / "raised", extended, resume=True, progress=False, threads=1)
    assert load_policy(tmp_path / "raised", step=600).target_entropy == pytest.approx(2.0 * 4)
    resumed = restore(latest_checkpoint(tmp_path / "raised"))
    assert resumed.num_timesteps == 900 and resumed.target_entropy == pytest.approx(20.0)


def test_a_seed_trains_the_same_run_twice(tmp_path):
    # the README's paired forks rest on this: one torch thread, one machine, the same episodes and weights
    config = TrainConfig(variant="state", total_steps=600, **TINY)
    for name in ("a", "b"):
        train(tmp_path / name, config, progress=False, threads=1)
    assert _rows(tmp_path / "a" / "episodes.csv") == _rows(tmp_path / "b" / "episodes.csv")
    a, b = (restore(latest_checkpoint(tmp_path / name)).policy.state_dict() for name in ("a", "b"))
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_loaded_policy_gives_identical_deterministic_actions(tmp_path):
    out = tmp_path / "run"
    train(out, TrainConfig(variant="state", total_steps=300, **TINY), progress=False)
    a, b = load_policy(out), load_policy(out)
    obs = np.random.default_rng(0).normal(size=(16, a.observation_space.shape[0])).astype(np.float32)
    actions_a, _ = a.predict(obs, deterministic=True)
    actions_b, _ = b.predict(obs, deterministic=True)
    assert np.array_equal(actions_a, actions_b)
    stochastic, _ = a.predict(obs, deterministic=False)
    assert not np.array_equal(actions_a, stochastic)


def test_a_run_resumed_to_more_steps_is_loaded_from_its_newest_checkpoint(tmp_path):
    # A run trained to 300 steps, then resumed towards more and stopped at its 600-step checkpoint: its final/ still
    # holds the 300-step policy, which must not stand in for the newer one (an evaluation would silently use it).
    out, longer = tmp_path / "run", tmp_path / "longer"
    train(out, TrainConfig(variant="state", total_steps=300, **TINY), progress=False)
    train(longer, TrainConfig(variant="state", total_steps=600, **TINY), progress=False)
    assert load_policy(out).num_timesteps == 300
    shutil.copytree(latest_checkpoint(longer), out / "checkpoints" / "step_600")
    (out / "checkpoints" / "latest").write_text("step_600")
    assert load_policy(out).num_timesteps == 600
    shutil.rmtree(out / "final")
    assert load_policy(out).num_timesteps == 600


def test_every_checkpoint_keeps_its_policy_so_a_run_can_be_evaluated_at_that_step(tmp_path):
    out = tmp_path / "run"
    train(out, TrainConfig(variant="state", total_steps=600, **TINY), progress=False)
    # the 300-step checkpoint was replaced by the 600-step one; its policy stays, sharing the checkpoint's bytes
    assert [p.name for p in (out / "checkpoints").glob("step_*")] == ["step_600"]
    assert policy_steps(out) == [300, 600]
    assert (out / "policies" / "step_600.zip").stat().st_ino == (latest_checkpoint(out) / "model.zip").stat().st_ino
    early, late = load_policy(out, 300), load_policy(out, 600)
    assert (early.num_timesteps, late.num_timesteps) == (300, 600)
    assert not all(torch.equal(a, b) for a, b in zip(early.policy.state_dict().values(),
                                                     late.policy.state_dict().values()))
    assert load_policy(out).num_timesteps == 600
    with pytest.raises(ValueError, match=r"no policy at step 450; it has steps \[300, 600\]"):
        model_at(out, 450)

    # a run checkpointed before policies/ existed: a resume keeps the policy of the checkpoint it starts from
    shutil.rmtree(out / "policies")
    train(out, TrainConfig(variant="state", total_steps=900, **TINY), resume=True, progress=False)
    assert policy_steps(out) == [600, 900]


def test_e_scale_reaches_actor_and_critics_and_survives_save_and_load(tmp_path, grammar_dir):
    out = tmp_path / "run"
    config = TrainConfig(variant="latent_env", total_steps=300, e_scale=0.25, grammar=str(grammar_dir),
                         **{**TINY, "demo_episodes": 0})
    train(out, config, progress=False)
    model = load_policy(out)
    for extractor in (model.actor.features_extractor, model.critic.features_extractor,
                      model.critic_target.features_extractor):
        assert torch.equal(extractor.scale[-8:], torch.full((8,), 0.25))
        assert torch.equal(extractor.scale[:-8], torch.ones(extractor.scale.numel() - 8))
    # the actor sees e through the factor: the trained policy on obs acts as the same weights with the factor
    # removed acting on obs whose e block was scaled down beforehand
    obs = np.random.default_rng(1).normal(size=(8, model.observation_space.shape[0])).astype(np.float32)
    plain = load_policy(out)
    plain.actor.features_extractor.scale[-8:] = 1.0
    prescaled = obs.copy()
    prescaled[:, -8:] *= 0.25
    assert np.allclose(model.predict(obs, deterministic=True)[0], plain.predict(prescaled, deterministic=True)[0],
                       atol=1e-6)
    assert not np.allclose(model.predict(obs, deterministic=True)[0], plain.predict(obs, deterministic=True)[0],
                           atol=1e-6)


def test_visual_update_trains_one_shared_cnn_through_the_critic_loss(tmp_path):
    from stable_baselines3.common.logger import configure

    from adaptgrasp.learning.visual import SnapshotSAC

    out = tmp_path / "run"
    train(out, TrainConfig(variant="visual", total_steps=200, **{**TINY, "learning_starts": 50}), progress=False)
    model = restore(latest_checkpoint(out))
    assert isinstance(model, SnapshotSAC) and isinstance(load_policy(out), SnapshotSAC)
    encoder = model.critic.features_extractor
    assert model.actor.features_extractor is encoder and model.critic_target.features_extractor is not encoder
    cnn = {id(p) for p in encoder.parameters()}
    assert not cnn & {id(p) for group in model.actor.optimizer.param_groups for p in group["params"]}
    assert cnn <= {id(p) for group in model.critic.optimizer.param_groups for p in group["params"]}

    # the update's hand-made forward pass is the policy's own: same [0, 1] image scaling, same action
    sample = model.replay_buffer.sample(4)
    obs = {k: v.numpy() for k, v in sample.observations.items()}
    with torch.no_grad():
        v = encoder.encode(sample.observations["image"].float() / 255.0)
        latent = model.actor.latent_pi(encoder.join(v, sample.observations["p"]))
        by_hand = torch.tanh(model.actor.mu(latent)).numpy()
    assert np.allclose(model.predict(obs, deterministic=True)[0], by_hand, atol=1e-5)

    modules = {"cnn": encoder.cnn, "target cnn": model.critic_target.features_extractor.cnn,
               "actor": model.actor.latent_pi}
    before = {k: [p.detach().clone() for p in m.parameters()] for k, m in modules.items()}
    model.set_logger(configure(None, []))
    critic_gradients = {id(p): 0 for q_net in model.critic.q_networks for p in q_net.parameters()}
    for q_net in model.critic.q_networks:
        for p in q_net.parameters():
            p.register_post_accumulate_grad_hook(
                lambda p: critic_gradients.__setitem__(id(p), critic_gradients[id(p)] + 1))
    model.train(gradient_steps=3, batch_size=16)
    for key, module in modules.items():  # the target CNN follows by Polyak averaging
        assert all(not torch.equal(a, b) for a, b in zip(before[key], module.parameters())), key
    # the Q networks' weights take the critic loss's gradient only: the actor loss reads them frozen
    assert set(critic_gradients.values()) == {3}


def test_random_shift_crops_each_edge_padded_image_at_its_own_offset():
    images = torch.arange(64 * 2 * 6 * 6, dtype=torch.float32).reshape(64, 2, 6, 6)
    assert random_shift(images, 0) is images
    shifted = random_shift(images, 2)
    assert shifted.shape == images.shape
    padded = np.pad(images.numpy(), ((0, 0), (0, 0), (2, 2), (2, 2)), mode="edge")
    offsets = []
    for b in range(len(images)):
        found = [(dy, dx) for dy in range(5) for dx in range(5)
                 if np.array_equal(shifted[b].numpy(), padded[b, :, dy:dy + 6, dx:dx + 6])]
        assert len(found) == 1, b  # a crop of its own padded image, both channels shifted alike
        offsets.append(found[0])
    assert len(set(offsets)) > 5  # drawn per image: 64 images share one offset with probability 25^-63
    # SnapshotSAC shifts the replay's uint8 snapshots before scaling them: the same crop for the same draws
    torch.manual_seed(3)
    as_float = random_shift(images, 2)
    torch.manual_seed(3)
    as_uint8 = random_shift((images % 256).to(torch.uint8), 2)
    assert as_uint8.dtype == torch.uint8 and torch.equal(as_uint8.float(), as_float % 256)


def test_snapshot_cnn_convolves_nhwc_images_to_the_same_features_and_gradients():
    space = spaces.Dict({"image": spaces.Box(0, 255, (4, 64, 64), np.uint8),
                         "p": spaces.Box(-np.inf, np.inf, (5,), np.float32)})
    torch.manual_seed(0)
    nhwc, nchw = visual.SnapshotCNN(space), visual.SnapshotCNN(space, channels_last=False)
    nchw.load_state_dict(nhwc.state_dict())
    layouts = []
    nhwc.cnn[0].register_forward_hook(lambda m, i, out: layouts.append(out.is_contiguous(
        memory_format=torch.channels_last) and not out.is_contiguous()))
    images = torch.rand(16, 4, 64, 64)
    features = [cnn.encode(images) for cnn in (nhwc, nchw)]
    assert layouts == [True]  # the convolutions ran on NHWC
    assert torch.allclose(*features, atol=1e-5)
    for f in features:
        (f ** 2).sum().backward()
    for (name, a), b in zip(nhwc.named_parameters(), nchw.parameters()):
        # weights and gradients keep the checkpoints' layout, which the fused Adam's moments share
        assert a.is_contiguous() and a.grad.is_contiguous(), name
        assert torch.allclose(a.grad, b.grad, rtol=1e-4, atol=1e-4 * b.grad.abs().max().item()), name


def test_visual_image_shift_is_saved_with_the_run_and_used_for_both_cnns(tmp_path, monkeypatch):
    from stable_baselines3.common.logger import configure

    config = TrainConfig(variant="visual", total_steps=200, visual=VisualOptions(image_shift=2, snapshot_group=1),
                         **{**TINY, "learning_starts": 50})
    out = tmp_path / "run"
    train(out, config, progress=False)
    model = restore(latest_checkpoint(out))
    assert model.image_shift == 2 and load_policy(out).image_shift == 2
    from stable_baselines3.common.preprocessing import preprocess_obs

    images = torch.randint(0, 256, (3, *model.observation_space["image"].shape), dtype=torch.uint8)
    assert torch.equal(model._scaled(images), preprocess_obs(images, model.observation_space["image"]))  # SB3's values

    calls = []
    original = visual.random_shift

    def spy(images, pad):
        calls.append((images, original(images, pad), pad))
        return calls[-1][1]

    monkeypatch.setattr(visual, "random_shift", spy)
    model.set_logger(configure(None, []))
    model.train(gradient_steps=2, batch_size=16)
    assert len(calls) == 4 and all(pad == 2 for _, _, pad in calls)  # online and target CNN, each update
    for (image, online, _), (same, target, _) in zip(calls[::2], calls[1::2]):
        assert torch.equal(image, same) and not torch.equal(online, image) and not torch.equal(online, target)
        assert image.dtype == torch.uint8  # shifted before scaling, a quarter of the bytes to gather


def test_visual_snapshot_group_runs_each_cnn_on_one_snapshot_per_episode(tmp_path, monkeypatch):
    from stable_baselines3.common.logger import configure

    config = TrainConfig(variant="visual", total_steps=200, **{**TINY, "learning_starts": 50})  # 4 by default
    out = tmp_path / "run"
    train(out, config, progress=False)
    model = restore(latest_checkpoint(out))
    assert model.snapshot_group == 4 and load_policy(out).snapshot_group == 4

    shapes = []
    for extractor in (model.critic.features_extractor, model.critic_target.features_extractor):
        original = extractor.encode
        monkeypatch.setattr(extractor, "encode", lambda image, original=original: (
            shapes.append(tuple(image.shape)), original(image))[1])
    model.set_logger(configure(None, []))
    model.train(gradient_steps=2, batch_size=32)
    assert [s[0] for s in shapes] == [8, 8, 8, 8]  # online and target CNN, 32 / 4 snapshots each, each update


def _space(size=8):
    return spaces.Dict({"image": spaces.Box(0, 255, (4, size, size), np.uint8),
                        "p": spaces.Box(-np.inf, np.inf, (3,), np.float32)})


def test_snapshot_buffer_keeps_one_image_per_episode_and_returns_the_right_one():
    space = _space()
    buffer = SnapshotReplayBuffer(128, space, spaces.Box(-1, 1, (4,), np.float32), device="cpu", n_envs=2,
                                  initial_slots=2)
    assert buffer.buffer_size == 64  # SB3 splits the 128 transitions over the 2 environments
    rng = np.random.default_rng(0)
    images = {}
    episode = [0, 0]
    for t in range(200):
        obs = {"image": np.stack([np.full((4, 8, 8), (10 * env + episode[env]) % 256, np.uint8) for env in (0, 1)]),
               "p": rng.normal(size=(2, 3)).astype(np.float32)}
        done = np.array([t % 5 == 4, t % 7 == 6])
        buffer.add(obs, obs, rng.uniform(-1, 1, (2, 4)), np.zeros(2), done, [{}, {}])
        for env in (0, 1):
            images[(t % 64, env)] = obs["image"][env, 0, 0, 0]
            if done[env]:
                episode[env] += 1
    assert buffer.full
    # one image per live episode, not per transition: 64 steps x 2 envs hold ~13 + ~10 episodes
    assert buffer.stored_images <= 64 // 5 + 64 // 7 + 4
    for pos in range(64):
        for env in (0, 1):
            assert buffer.images[buffer.slot_of[pos, env]][0, 0, 0] == images[(pos, env)]
    sample = buffer.sample(32)
    assert sample.observations["image"].shape == (32, 4, 8, 8)
    assert torch.equal(sample.observations["image"], sample.next_observations["image"])
    assert set(sample.observations) == {"image", "p"}


def _tagged_buffer(lengths: tuple[int, int], steps: int, held: bool = False):
    """A 2-env snapshot buffer of 64 rows, wrapped, whose episodes in column j all last lengths[j] steps; p holds
    (episode id, step, 0) and the image the episode id, so a sample names the transitions it drew."""
    from adaptgrasp.learning.visual import HeldSnapshotReplayBuffer

    kind = HeldSnapshotReplayBuffer if held else SnapshotReplayBuffer
    buffer = kind(128, _space(), spaces.Box(-1, 1, (4,), np.float32), device="cpu", n_envs=2, initial_slots=2)
    episode, step = [0, 1], [0, 0]  # ids: even in column 0, odd in column 1
    for _ in range(steps):
        p = np.array([[episode[j], step[j], 0] for j in (0, 1)], np.float32)
        obs = {"image": np.stack([np.full((4, 8, 8), episode[j] % 256, np.uint8) for j in (0, 1)]), "p": p}
        done = np.array([step[j] == lengths[j] - 1 for j in (0, 1)])
        buffer.add(obs, obs, np.zeros((2, 4)), np.zeros(2), done, [{"is_grasped": bool(j)} for j in (0, 1)])
        for j in (0, 1):
            episode[j], step[j] = (episode[j] + 2, 0) if done[j] else (episode[j], step[j] + 1)
    return buffer


def test_snapshot_buffer_samples_whole_episodes_with_every_transition_equally_likely():
    """sample_episodes: k transitions of one stored episode per group, its one snapshot, and (columns of 3-step and
    30-step episodes, a buffer that has wrapped) each stored transition drawn as often as under uniform sampling:
    choosing episodes uniformly instead would draw the short episodes' transitions 10x as often."""
    buffer = _tagged_buffer((3, 30), 200)
    assert buffer.full
    stored = {(int(buffer.observations["p"][r, j, 0]), int(buffer.observations["p"][r, j, 1]))
              for r in range(64) for j in (0, 1)}
    counts = dict.fromkeys(stored, 0)
    np.random.seed(0)
    for _ in range(400):
        sample = buffer.sample_episodes(8, 4)
        p, image = sample.observations["p"], sample.observations["image"]
        assert image.shape == (8, 4, 8, 8) and p.shape == (32, 3)
        assert torch.equal(sample.next_observations["image"], image)
        ids = p[:, 0].reshape(8, 4)
        assert torch.equal(ids, ids[:, :1].expand(8, 4))  # a group is one episode
        assert torch.equal(image[:, 0, 0, 0].float(), ids[:, 0] % 256)  # and its snapshot
        for e, t in p[:, :2].int().tolist():
            counts[(e, t)] += 1  # KeyError: a transition the buffer no longer (or never) held
    short = [c for (e, _), c in counts.items() if e % 2 == 0]
    long = [c for (e, _), c in counts.items() if e % 2 == 1]
    expected = 400 * 32 / len(stored)
    assert abs(np.mean(short) / expected - 1) < 0.1 and abs(np.mean(long) / expected - 1) < 0.1
    with pytest.raises(ValueError, match="per_episode >= 1"):
        buffer.sample_episodes(8, 0)


def test_snapshot_buffer_grouped_samples_keep_held_flags_and_survive_a_reload_from_before_the_option():
    import pickle

    buffer = _tagged_buffer((5, 7), 150, held=True)
    sample = buffer.sample_episodes(4, 3)
    column = sample.observations["p"][:, 0] % 2  # the test's info: column 1's states hold the object
    assert torch.equal(sample.next_held[:, 0], column)
    # a buffer pickled before grouped sampling existed lacks oldest_row / column: recovered from slot_of
    state = dict(buffer.__dict__)
    oldest, columns = state.pop("oldest_row"), state.pop("column")
    old = buffer.__class__.__new__(buffer.__class__)
    old.__setstate__(pickle.loads(pickle.dumps(state)))
    live = old.references > 0
    assert np.array_equal(old.oldest_row[live], oldest[live]) and np.array_equal(old.column[live], columns[live])


def test_snapshot_buffer_memory_at_500k_transitions_is_bounded():
    """The issue's budget: <= 4 GB resident at 500k transitions with 64 x 64 RGB-D snapshots (50-step episodes)."""
    space = _space(64)
    buffer = SnapshotReplayBuffer(500_000, space, spaces.Box(-1, 1, (4,), np.float32), device="cpu", n_envs=8)
    vectors = sum(a.nbytes for a in buffer.observations.values()) * 2 + buffer.actions.nbytes + buffer.slot_of.nbytes
    images_for_full_buffer = (500_000 // 50 + 8) * int(np.prod(space["image"].shape))
    assert vectors + images_for_full_buffer < 4e9
    assert buffer.buffer_size * buffer.n_envs == 500_000
    assert buffer.images.nbytes <= 2 * images_for_full_buffer  # the initial table is sized to ~1 image / 40 steps


def test_oracle_episodes_seed_the_replay_buffer(tmp_path):
    from adaptgrasp.learning.demos import _columns, scripted_transitions
    from adaptgrasp.learning.train import DEMO_SEED
    from adaptgrasp.learning.variants import make_variant_env

    config = TrainConfig(variant="state", total_steps=100, **TINY)
    train(tmp_path / "run", config, progress=False)
    buffer = restore(latest_checkpoint(tmp_path / "run")).replay_buffer
    demo = scripted_transitions(make_variant_env("state", config.task_config()), 3, DEMO_SEED)
    columns = _columns(demo, config.n_envs)  # the layout itself is tested in test_demos
    rows = len(columns[0])
    assert sum(len(e) for e in columns) >= len(demo) and buffer.pos == rows + 100 // config.n_envs  # oracle rows first
    for j, column in enumerate(columns):
        assert np.allclose(buffer.actions[:rows, j], [t["action"] for t in column])
        assert np.allclose(buffer.observations[:rows, j], [t["obs"] for t in column])


def test_sac_learns_the_easy_state_task(tmp_path):
    """The learning check that fits CI: nominal physics, one box, one gripper, object right under the gripper.
    After 6k steps SAC's deterministic policy must earn at least 3x the return of a random policy on the same
    evaluation seeds (it learns to reach and close; lifting to success takes longer). Plain SAC on the shaping
    terms alone: no oracle episodes, a constant learning rate of 1e-3, one entropy target, and no grasp-precision
    term or penalties, whose charges (a random policy's bumps cost it 15 per episode) would make the bar lower
    than chance. Measured at 6k steps: returns of 34.2 / 34.9 / 70.5 on seeds 0 / 1 / 2 against a bar of 16.0
    (a random policy's 5.3; an idle one's 4.5).
    The recommended configuration's schedules and penalties are tuned for 300k steps of the randomized task."""
    from adaptgrasp.learning.train import evaluate
    from adaptgrasp.learning.variants import make_variant_env

    task = TaskOptions(randomize_physics=False, object_ids=("box/0",), gripper_ids=(0,), object_region=0.0,
                       tcp_start_xy=0.0)
    config = TrainConfig(variant="state", total_steps=6_000, n_envs=4, gradient_steps=2, learning_starts=1_000,
                         learning_rate=1e-3, learning_rate_final=None, target_entropy_final=None,
                         held_target_entropy=None,
                         reward={"grasp_precision": 0.0, "touch": 0.0, "closing_descent": 0.0, "lift_speed": 0.0},
                         net_arch=(128, 128), eval_every=6_000, eval_episodes=20, checkpoint_every=6_000,
                         demo_episodes=0, task=task)

    class Random:
        def __init__(self, space):
            self.space = space
            self.space.seed(0)

        def predict(self, obs, deterministic=True):
            return self.space.sample(), None

    chance = evaluate(Random(make_variant_env("state", config.task_config()).action_space), config, 20)
    summary = train(tmp_path / "run", config, progress=False)
    assert chance["success_rate"] == 0.0
    assert summary["final_eval"]["mean_return"] >= 3 * chance["mean_return"], (summary, chance)


def _recording_vec_env(events, num_envs=4):
    """A VecEnv stand-in that records when the wrapper sends actions and reads results."""
    from stable_baselines3.common.vec_env import VecEnv

    class Recording(VecEnv):
        def reset(self):
            return np.zeros((num_envs, 1), np.float32)

        def step_async(self, actions):
            events.append("send actions")

        def step_wait(self):
            events.append("read results")
            return np.zeros((num_envs, 1), np.float32), np.zeros(num_envs), np.zeros(num_envs, bool), \
                [{} for _ in range(num_envs)]

        def close(self):
            pass

        def get_attr(self, attr_name, indices=None):
            return [None] * num_envs

        def set_attr(self, attr_name, value, indices=None):
            pass

        def env_method(self, method_name, *args, indices=None, **kwargs):
            return [None] * num_envs

        def env_is_wrapped(self, wrapper_class, indices=None):
            return [False] * num_envs

    return Recording(num_envs, spaces.Box(-1, 1, (1,), np.float32), spaces.Box(-1, 1, (4,), np.float32))


