"""The project's SAC update and its entropy target split by phase (TrainConfig.held_target_entropy;
`learning.split_entropy`)."""

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.buffers import ReplayBuffer

from adaptgrasp.learning.config import TaskOptions, TrainConfig
from adaptgrasp.learning.split_entropy import HeldReplayBuffer, SplitEntropySAC, per_dimension_log_prob
from adaptgrasp.learning.runs import latest_checkpoint, load_policy
from adaptgrasp.learning.train import build_model, restore, train

EASY = TaskOptions(randomize_physics=False, object_ids=("box/0",), gripper_ids=(0,))
TINY = dict(n_envs=2, gradient_steps=1, learning_starts=100, batch_size=32, buffer_size=2_000, net_arch=(32, 32),
            eval_every=300, eval_episodes=2, checkpoint_every=300, demo_episodes=3, task=EASY)


@pytest.fixture(autouse=True)
def one_torch_thread():
    """Tiny networks: a second thread only contends (3x slower updates on 2 busy cores)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


class _Noise(gym.Env):
    """4-D actions, 6-D observations, a reward that prefers the grip dimension near +1: enough for SAC to update."""

    observation_space = spaces.Box(-1.0, 1.0, (6,), np.float32)
    action_space = spaces.Box(-1.0, 1.0, (4,), np.float32)

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        return self.observation_space.sample(), {}

    def step(self, action):
        return self.observation_space.sample(), float(action[-1]), False, self.np_random.random() < 0.05, {}


class _HeldNoise(_Noise):
    """_Noise whose state holds the object when its first coordinate is positive (info["is_grasped"])."""

    def step(self, action):
        obs, reward, terminated, truncated, _ = super().step(action)
        return obs, reward, terminated, truncated, {"is_grasped": bool(obs[0] > 0)}


class _HeldQuiet(_HeldNoise):
    """_HeldNoise whose reward is minus the action's squared size: every dimension's noise costs."""

    def step(self, action):
        obs, _, terminated, truncated, info = super().step(action)
        return obs, -float(np.sum(np.square(action))), terminated, truncated, info


def _model(held_target_entropy: float | None = None, seed: int = 0, env: gym.Env | None = None,
           target_entropy: float = -3.0, learner=SplitEntropySAC, **options) -> SplitEntropySAC:
    if held_target_entropy is not None:
        options["held_target_entropy"] = held_target_entropy
    return learner("MlpPolicy", env or _Noise(), target_entropy=target_entropy, learning_starts=64, batch_size=64,
                   policy_kwargs={"net_arch": [32, 32]}, seed=seed, device="cpu", learning_rate=3e-3, **options)


def test_with_one_temperature_the_update_is_sb3s_sac():
    """The project's update (which the visual variant's shares) computes SB3's SAC losses: from the same weights
    and replay buffer, the same draws give the same updates (up to the float rounding of summing the
    log-probability per dimension first)."""
    from stable_baselines3.common.logger import configure

    import copy

    ours, sb3 = _model(), _model(learner=SAC)
    ours.learn(64)  # a buffer filled before any update
    sb3.replay_buffer = copy.deepcopy(ours.replay_buffer)  # the same transitions in both
    for model in (ours, sb3):
        model.set_logger(configure(None, []))
    assert type(ours.replay_buffer) is ReplayBuffer and not hasattr(ours, "log_held_ent_coef")
    for a, b in zip(ours.policy.state_dict().values(), sb3.policy.state_dict().values()):
        assert torch.equal(a, b)  # the same seed: the same initial weights
    for model in (ours, sb3):
        np.random.seed(5)
        torch.manual_seed(5)
        model.train(gradient_steps=20, batch_size=64)
    for a, b in zip(ours.policy.state_dict().values(), sb3.policy.state_dict().values()):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(ours.log_ent_coef, sb3.log_ent_coef, rtol=1e-4, atol=1e-6)
    assert float(ours.log_ent_coef.detach()) != 0.0  # it moved: the comparison is of 20 real updates


def test_per_dimension_log_probs_sum_to_sb3s_for_the_same_draw():
    model = SAC("MlpPolicy", _Noise(), policy_kwargs={"net_arch": [32, 32]}, seed=0, device="cpu")
    obs = torch.as_tensor(np.stack([model.observation_space.sample() for _ in range(16)]))
    torch.manual_seed(3)
    actions, per_dim = per_dimension_log_prob(model.actor, obs)
    torch.manual_seed(3)
    sb3_actions, sb3_log_prob = model.actor.action_log_prob(obs)
    assert per_dim.shape == (16, 4)
    torch.testing.assert_close(actions, sb3_actions)
    torch.testing.assert_close(per_dim.sum(dim=1), sb3_log_prob)


def _held_buffer(n_envs: int = 2) -> HeldReplayBuffer:
    return HeldReplayBuffer(50, spaces.Box(-np.inf, np.inf, (1,), np.float32), spaces.Box(-1, 1, (1,), np.float32),
                            device="cpu", n_envs=n_envs)


def test_held_buffer_flags_each_state_by_the_previous_steps_info_and_clears_them_at_episode_ends():
    buffer = _held_buffer()
    steps = [((0, 0), (1, 0), (False, False)), ((1, 0), (1, 1), (False, True)), ((1, 1), (0, 1), (False, False))]
    for t, (_, next_held, done) in enumerate(steps):
        obs = np.array([[t], [t]], np.float32)
        buffer.add(obs, obs + 1, np.zeros((2, 1)), np.zeros(2), np.array(done),
                   [{"is_grasped": bool(h)} for h in next_held])
    # column 0: held after steps 0 and 1; column 1: held after step 1, which ended its episode
    assert buffer.next_held[:3].tolist() == [[1, 0], [1, 1], [0, 1]]
    assert buffer.held[:3].tolist() == [[0, 0], [1, 0], [1, 0]]  # column 1 starts its next episode unheld
    assert buffer.current_held.tolist() == [0, 1]
    buffer.restart_episodes()
    assert buffer.current_held.tolist() == [0, 0]
    with pytest.raises(KeyError, match="is_grasped"):
        buffer.add(obs, obs, np.zeros((2, 1)), np.zeros(2), np.zeros(2, bool), [{}, {}])


def test_held_buffer_samples_what_sb3s_samples_and_the_flags_of_those_rows():
    """The same transitions and the same RNG draws as SB3's ReplayBuffer, plus each sampled row's own flags."""
    plain = ReplayBuffer(90, spaces.Box(-np.inf, np.inf, (1,), np.float32), spaces.Box(-1, 1, (1,), np.float32),
                         device="cpu", n_envs=3)
    held = HeldReplayBuffer(90, plain.observation_space, plain.action_space, device="cpu", n_envs=3)
    rng = np.random.default_rng(0)
    for t in range(20):  # 30 rows of 3 columns: none overwritten
        obs = (10 * t + np.arange(3, dtype=np.float32))[:, None]  # row t, column c holds 10 t + c
        flags = rng.random(3) < 0.5
        for buffer in (plain, held):
            buffer.add(obs, obs, np.zeros((3, 1)), np.zeros(3), np.zeros(3, bool),
                       [{"is_grasped": bool(f)} for f in flags])
    np.random.seed(4)
    a = plain.sample(64)
    after_plain = np.random.random()
    np.random.seed(4)
    b = held.sample(64)
    assert np.random.random() == after_plain  # the RNG left where SB3's sampling leaves it
    torch.testing.assert_close(b.observations, a.observations)
    rows, columns = (b.observations[:, 0] // 10).long().numpy(), (b.observations[:, 0] % 10).long().numpy()
    assert b.held[:, 0].tolist() == held.held[rows, columns].tolist()
    assert b.next_held[:, 0].tolist() == held.next_held[rows, columns].tolist()
    assert 0 < float(b.next_held.mean()) < 1


def test_held_states_get_their_own_temperature_and_their_own_policy_noise():
    """A held target far below the free one, on a reward that penalizes every action's size (so a low temperature
    lets the critic shrink the noise): the held temperature ends below the free one, and on held states (which the
    actor can tell apart: the first coordinate) the actor's std and its sampled entropy end below those on free
    states. (A held target above the free one is no test: past the tanh-squashed maximum, near log std -0.1, a
    higher temperature cannot widen the std further.)"""
    model = _model(held_target_entropy=-12.0, target_entropy=2.0, env=_HeldQuiet())
    assert isinstance(model.replay_buffer, HeldReplayBuffer)
    model.learn(1200)
    assert float(model.log_held_ent_coef.detach()) < float(model.log_ent_coef.detach()) - 1.0
    obs = torch.as_tensor(np.random.default_rng(0).uniform(-1, 1, (256, 6)).astype(np.float32))
    held = obs[:, 0] > 0
    with torch.no_grad():
        log_std = model.actor.get_action_dist_params(obs)[1].mean(dim=1)
        entropy = -torch.stack([per_dimension_log_prob(model.actor, obs)[1].sum(dim=1) for _ in range(32)]).mean(0)
    assert float(log_std[held].mean()) < float(log_std[~held].mean()) - 0.5
    assert float(entropy[held].mean()) < float(entropy[~held].mean()) - 1.5


def test_the_default_run_has_a_held_target_resumes_with_it_and_without_it_is_sb3s_sac(tmp_path):
    out = tmp_path / "run"
    config = TrainConfig(variant="state", total_steps=300, **TINY)
    assert config.held_target_entropy == -3.0 and config.label.startswith("state (")
    assert "held_target_entropy" not in config.label  # the default
    train(out, config, progress=False)
    model = restore(latest_checkpoint(out))
    assert isinstance(model, SplitEntropySAC)
    # at the end of the run: the free target has fallen from -1 to -3 per dimension, the held one is -3 (x 4 each)
    assert (model.target_entropy, model.held_target_entropy) == (-12.0, -12.0)
    buffer = model.replay_buffer
    assert buffer.next_held[:buffer.pos].any()  # the oracle's grasps (and the policy's contacts) are flagged
    assert buffer.current_held.tolist() == [0.0, 0.0]  # restored: the environments start fresh episodes
    held_coef = float(model.log_held_ent_coef.detach())
    assert held_coef != 0.0
    train(out, TrainConfig(variant="state", total_steps=600, **TINY), resume=True, progress=False)
    resumed = load_policy(out)
    assert isinstance(resumed, SplitEntropySAC) and resumed.num_timesteps == 600
    assert float(resumed.log_held_ent_coef.detach()) != held_coef
    plain = build_model(TrainConfig(variant="state", held_target_entropy=None, **TINY), _Noise())
    assert type(plain) is SAC and plain.target_entropy == -4.0  # -1 x 4 dimensions, one temperature


def test_held_snapshot_buffer_samples_what_the_snapshot_buffer_samples_and_the_flags_of_those_rows():
    from adaptgrasp.learning.visual import HeldSnapshotReplayBuffer, SnapshotReplayBuffer

    space = spaces.Dict({"image": spaces.Box(0, 255, (1, 4, 4), np.uint8), "p": spaces.Box(-1, 1, (1,), np.float32)})
    plain = SnapshotReplayBuffer(90, space, spaces.Box(-1, 1, (1,), np.float32), device="cpu", n_envs=3)
    held = HeldSnapshotReplayBuffer(90, space, plain.action_space, device="cpu", n_envs=3)
    rng = np.random.default_rng(1)
    for t in range(20):  # row t, column c: p = 10 t + c, the image its episode's number (episodes of 4 steps)
        obs = {"image": np.full((3, 1, 4, 4), t // 4, np.uint8),
               "p": (10 * t + np.arange(3, dtype=np.float32))[:, None]}
        flags, done = rng.random(3) < 0.5, np.full(3, t % 4 == 3)
        for buffer in (plain, held):
            buffer.add(obs, obs, np.zeros((3, 1)), np.zeros(3), done, [{"is_grasped": bool(f)} for f in flags])
    assert held.held[4].tolist() == [0, 0, 0]  # each column's episode starts unheld
    np.random.seed(4)
    a = plain.sample(64)
    after_plain = np.random.random()
    np.random.seed(4)
    b = held.sample(64)
    assert np.random.random() == after_plain
    for key in ("image", "p"):
        torch.testing.assert_close(b.observations[key], a.observations[key])
    p = b.observations["p"][:, 0]
    rows, columns = (p // 10).long().numpy(), (p % 10).long().numpy()
    assert b.held[:, 0].tolist() == held.held[rows, columns].tolist()
    assert b.next_held[:, 0].tolist() == held.next_held[rows, columns].tolist()
    assert 0 < float(b.next_held.mean()) < 1


def test_visual_variant_takes_a_held_target_trains_each_temperature_on_its_own_states_and_resumes(tmp_path):
    from stable_baselines3.common.logger import configure

    from adaptgrasp.learning.visual import HeldSnapshotReplayBuffer, SnapshotSAC

    out = tmp_path / "run"
    options = {**TINY, "learning_starts": 50}
    config = TrainConfig(variant="visual", total_steps=200, **options)  # held target -3 by default
    train(out, config, progress=False)
    model = restore(latest_checkpoint(out))
    assert isinstance(model, SnapshotSAC) and isinstance(model.replay_buffer, HeldSnapshotReplayBuffer)
    # at the end of the run: the free target has fallen from -1 to -3 per dimension, the held one is -3 (x 4 each)
    assert (model.target_entropy, model.held_target_entropy) == (-12.0, -12.0)
    buffer = model.replay_buffer
    assert buffer.next_held[:buffer.pos].any()  # the oracle's grasps are flagged
    held_coef = float(model.log_held_ent_coef.detach())
    assert held_coef != 0.0

    # each temperature learns from its own states only: with none held the held one stays, with all held the other
    # (Adam's moments cleared first, so that only this update's gradients move them)
    model.set_logger(configure(None, []))
    for flag, moves, stays in ((0.0, "log_ent_coef", "log_held_ent_coef"), (1.0, "log_held_ent_coef", "log_ent_coef")):
        buffer.held[:], buffer.next_held[:] = flag, flag
        model.ent_coef_optimizer.state.clear()
        before = {name: float(getattr(model, name).detach()) for name in (moves, stays)}
        model.train(gradient_steps=3, batch_size=16)
        assert float(getattr(model, moves).detach()) != before[moves], moves
        assert float(getattr(model, stays).detach()) == before[stays], stays

    train(out, TrainConfig(variant="visual", total_steps=300, **options), resume=True, progress=False)
    resumed = load_policy(out)
    assert isinstance(resumed, SnapshotSAC) and resumed.num_timesteps == 300
    assert resumed.held_target_entropy == -12.0 and float(resumed.log_held_ent_coef.detach()) != held_coef


def _critic_gradient_counts(model) -> dict[int, int]:
    """Per critic Q-network parameter, how many gradients autograd accumulates into it (counted from now on)."""
    counts: dict[int, int] = {}
    for q_net in model.critic.q_networks:
        for p in q_net.parameters():
            counts[id(p)] = 0
            p.register_post_accumulate_grad_hook(lambda p: counts.__setitem__(id(p), counts[id(p)] + 1))
    return counts


def test_actor_loss_takes_no_critic_weight_gradients_and_still_trains_the_actor():
    """The critics' weights get one gradient per update (their own loss's), none from the actor loss, whose gradient
    reaches the actor through the critics' inputs; the critics are trainable again after the update."""
    from stable_baselines3.common.logger import configure

    model = _model(held_target_entropy=-3.0, env=_HeldNoise())
    model.learn(100)  # fills the replay past learning_starts
    model.set_logger(configure(None, []))
    counts = _critic_gradient_counts(model)
    actor_before = [p.detach().clone() for p in model.actor.parameters()]
    model.train(gradient_steps=3, batch_size=32)
    assert counts and set(counts.values()) == {3}
    assert all(p.requires_grad for q_net in model.critic.q_networks for p in q_net.parameters())
    assert all(not torch.equal(a, b) for a, b in zip(actor_before, model.actor.parameters()))


def test_frozen_restores_only_what_it_froze_even_on_error():
    from adaptgrasp.learning.frozen import frozen

    a, b = torch.nn.Linear(2, 2), torch.nn.Linear(2, 2)
    b.bias.requires_grad_(False)
    with pytest.raises(RuntimeError, match="inside"):
        with frozen(a, b):
            assert not any(p.requires_grad for p in [*a.parameters(), *b.parameters()])
            raise RuntimeError("inside")
    assert all(p.requires_grad for p in a.parameters()) and b.weight.requires_grad and not b.bias.requires_grad
