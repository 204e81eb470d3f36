"""The grip dimension's own entropy target and temperature (TrainConfig.grip_target_entropy, GripEntropySAC)."""

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces
from stable_baselines3 import SAC

from adaptgrasp.learning.config import TaskOptions, TrainConfig
from adaptgrasp.learning.grip_entropy import GripEntropySAC, per_dimension_log_prob
from adaptgrasp.learning.train import build_model, latest_checkpoint, load_policy, restore, train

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


def _model(grip_target_entropy: float, seed: int = 0) -> GripEntropySAC:
    return GripEntropySAC("MlpPolicy", _Noise(), grip_target_entropy=grip_target_entropy, target_entropy=-3.0,
                          learning_starts=64, batch_size=64, policy_kwargs={"net_arch": [32, 32]}, seed=seed,
                          device="cpu", learning_rate=3e-3)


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


def test_each_temperature_follows_its_own_target():
    """A grip target far above the grip's entropy raises its temperature while the motion's falls: the two are tuned
    apart. Against a grip target far below it, the grip's std ends smaller."""
    high, low = _model(grip_target_entropy=5.0), _model(grip_target_entropy=-8.0)
    for model in (high, low):
        model.learn(300)
    ent = lambda m: float(m.log_ent_coef.detach().exp())  # noqa: E731
    grip = lambda m: float(m.log_grip_ent_coef.detach().exp())  # noqa: E731
    assert grip(high) > 1.0 > ent(high)
    assert grip(low) < 1.0
    obs = torch.as_tensor(np.stack([high.observation_space.sample() for _ in range(64)]))
    grip_std = lambda m: float(m.actor.get_action_dist_params(obs)[1][:, -1].detach().exp().mean())  # noqa: E731
    assert grip_std(low) < grip_std(high)


def test_grip_temperature_and_target_survive_save_and_load(tmp_path):
    model = _model(grip_target_entropy=-2.5)
    model.learn(300)
    model.save(tmp_path / "model.zip")
    loaded = GripEntropySAC.load(tmp_path / "model.zip", env=_Noise(), device="cpu")
    assert loaded.grip_target_entropy == -2.5 and loaded.target_entropy == -3.0
    torch.testing.assert_close(loaded.log_grip_ent_coef, model.log_grip_ent_coef)
    torch.testing.assert_close(loaded.log_ent_coef, model.log_ent_coef)
    # the one optimizer steps the loaded tensors (the ones the update reads), with its saved moments
    assert loaded.ent_coef_optimizer.param_groups[0]["params"][1] is loaded.log_grip_ent_coef
    saved_step = model.ent_coef_optimizer.state_dict()["state"][1]["step"]
    assert loaded.ent_coef_optimizer.state_dict()["state"][1]["step"] == saved_step > 0


def test_training_run_uses_it_resumes_with_it_and_labels_it(tmp_path):
    out = tmp_path / "run"
    nstep = dict(n_steps=3)  # the update's n-step discounts too
    config = TrainConfig(variant="state", total_steps=300, grip_target_entropy=-3.0, **nstep, **TINY)
    assert config.label == "state (grip target entropy -3, 3-step returns)"
    train(out, config, progress=False)
    model = restore(latest_checkpoint(out))
    assert isinstance(model, GripEntropySAC)
    assert (model.grip_target_entropy, model.target_entropy) == (-3.0, -3.0)  # motion: -1 x 3 dimensions
    grip_coef = float(model.log_grip_ent_coef.detach())
    assert grip_coef != 0.0  # it learned
    train(out, TrainConfig(variant="state", total_steps=600, grip_target_entropy=-3.0, **nstep, **TINY), resume=True,
          progress=False)
    resumed = restore(latest_checkpoint(out))
    assert isinstance(resumed, GripEntropySAC) and resumed.num_timesteps == 600
    assert float(resumed.log_grip_ent_coef.detach()) != grip_coef
    assert isinstance(load_policy(out), GripEntropySAC)


def test_default_run_keeps_sb3s_sac_and_the_option_splits_the_entropy_target():
    config = TrainConfig(variant="state", **TINY)
    assert config.grip_target_entropy is None and "grip" not in config.label
    default = build_model(config, _Noise())
    assert type(default) is SAC and default.target_entropy == -4.0  # -1 x 4 dimensions, one temperature
    split = build_model(TrainConfig(variant="state", grip_target_entropy=-2.0, **TINY), _Noise())
    assert isinstance(split, GripEntropySAC)
    assert (split.target_entropy, split.grip_target_entropy) == (-3.0, -2.0)  # motion: -1 x 3; the grip its own


def test_entropy_schedule_moves_the_motion_target_and_leaves_the_grips(tmp_path):
    config = TrainConfig(variant="state", total_steps=300, grip_target_entropy=-3.0, target_entropy_final=-2.0,
                         target_entropy_from=100, **TINY)
    assert config.label == "state (target entropy -1 to -2 from 0.1k, grip target entropy -3)"
    train(tmp_path / "run", config, progress=False)
    model = restore(latest_checkpoint(tmp_path / "run"))
    assert (model.target_entropy, model.grip_target_entropy) == (pytest.approx(-6.0), -3.0)  # motion: -2 x 3


@pytest.mark.parametrize("options, match", [
    ({"grip_target_entropy": 11.0}, r"grip_target_entropy must lie in \[-50, 10\]"),
    ({"grip_target_entropy": float("nan")}, "grip_target_entropy must lie in"),
    ({"grip_target_entropy": -2.0, "variant": "visual"}, "grip_target_entropy is not for the visual variant"),
])
def test_bad_grip_target_entropy_is_refused(options, match):
    with pytest.raises(ValueError, match=match):
        TrainConfig(**options)
