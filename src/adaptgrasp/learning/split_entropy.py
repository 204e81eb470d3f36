"""The project's SAC update: SB3's losses, with the entropy target split by task phase (TrainConfig.held_target_entropy).

SAC's automatic tuning holds the summed entropy of the action at one target in every state. Motion noise while the
object is held shakes it loose (slips), but before the grasp the same noise finds the object (a lower target
everywhere trades slips for episodes stuck to the horizon). With a held target, the transitions whose state holds the
object (the environment's `is_grasped`, stored per transition by `HeldReplayBuffer`) get their own target and their
own learned temperature.

`SplitEntropySAC.train` is the one SAC update of the project: the MLP variants use it as it is, and the visual
variant's `SnapshotSAC` (`learning.visual`) overrides only how a batch becomes the networks' inputs (`_inputs`,
`_target_inputs`) and how the critics read them (`_q`).
"""

from typing import NamedTuple

import numpy as np
import torch
import torch.nn.functional as F
from stable_baselines3 import SAC
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.utils import polyak_update

from adaptgrasp.learning.frozen import frozen

SQUASH_EPS = 1e-6
"""SB3's SquashedDiagGaussianDistribution epsilon in log(1 - tanh(u)^2 + eps)."""


def per_dimension_log_prob(actor, observations) -> tuple[torch.Tensor, torch.Tensor]:
    """(squashed action, log-probability per action dimension) of one reparameterized draw of SB3's SAC actor; the
    log-probabilities sum to what `actor.action_log_prob` gives for the same draw."""
    mean, log_std, kwargs = actor.get_action_dist_params(observations)
    return squashed_sample(actor, mean, log_std)


def squashed_sample(actor, mean: torch.Tensor, log_std: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(tanh-squashed action, log-probability per dimension) of one reparameterized draw from the actor's Gaussian."""
    normal = actor.action_dist.proba_distribution(mean, log_std).distribution
    gaussian = normal.rsample()
    actions = torch.tanh(gaussian)
    return actions, normal.log_prob(gaussian) - torch.log(1 - actions**2 + SQUASH_EPS)


class HeldSamples(NamedTuple):
    """SB3's ReplayBufferSamples plus whether each transition's state and next state hold the object (0/1)."""

    observations: torch.Tensor
    actions: torch.Tensor
    next_observations: torch.Tensor
    dones: torch.Tensor
    rewards: torch.Tensor
    discounts: torch.Tensor | None
    held: torch.Tensor
    next_held: torch.Tensor


class HeldFlags:
    """Mixin for an SB3 replay buffer (before it in the bases) that also stores, per transition, whether its state
    and its next state hold the object, and appends both to each sample (as `samples_class`).

    The next state's flag is the step's `info["is_grasped"]`; the state's is the previous step's of the same
    environment column (0 at an episode's first step, since SB3's vector envs reset on done)."""

    samples_class: type = HeldSamples

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.held = np.zeros((self.buffer_size, self.n_envs), dtype=np.float32)
        self.next_held = np.zeros((self.buffer_size, self.n_envs), dtype=np.float32)
        self.current_held = np.zeros(self.n_envs, dtype=np.float32)

    def restart_episodes(self) -> None:
        """The environments start fresh episodes (a resumed run): no column's state holds the object."""
        self.current_held[:] = 0.0

    def add(self, obs, next_obs, action, reward, done, infos) -> None:
        if any("is_grasped" not in info for info in infos):
            raise KeyError(f"{type(self).__name__} needs info['is_grasped'] for every transition")
        next_held = np.array([float(info["is_grasped"]) for info in infos], dtype=np.float32)
        self.held[self.pos], self.next_held[self.pos] = self.current_held, next_held
        self.current_held = next_held * (1.0 - np.asarray(done, dtype=np.float32))
        super().add(obs, next_obs, action, reward, done, infos)

    def _get_samples(self, batch_inds: np.ndarray, env=None):
        # the buffer draws the environment column of each sample first thing inside _get_samples; the same draw
        # again, from the same RNG state, gives the same columns without copying its sampling (and leaves the RNG
        # as it would)
        state = np.random.get_state()
        samples = super()._get_samples(batch_inds, env)
        after = np.random.get_state()
        np.random.set_state(state)
        env_indices = np.random.randint(0, high=self.n_envs, size=(len(batch_inds),))
        np.random.set_state(after)
        return self._attach(samples, batch_inds, env_indices)

    def _attach(self, samples, batch_inds: np.ndarray, env_indices: np.ndarray):
        """`samples` of these rows and columns with their held flags (also for the visual buffer's grouped batches)."""
        flags = (self.held[batch_inds, env_indices, None], self.next_held[batch_inds, env_indices, None])
        return self.samples_class(*samples, *map(self.to_torch, flags))


class HeldReplayBuffer(HeldFlags, ReplayBuffer):
    """SB3's ReplayBuffer with the held flags of `HeldFlags`."""

    def __init__(self, buffer_size, observation_space, action_space, device="auto", n_envs=1,
                 optimize_memory_usage=False, handle_timeout_termination=True):
        if optimize_memory_usage:
            raise ValueError("HeldReplayBuffer does not support optimize_memory_usage")
        super().__init__(buffer_size, observation_space, action_space, device, n_envs=n_envs,
                         handle_timeout_termination=handle_timeout_termination)


class SplitEntropySAC(SAC):
    """SB3's SAC with an optional second temperature: `log_ent_coef` (SB3's) holds the summed entropy at
    `target_entropy` on the states that do not hold the object (all, without a held target), `log_held_ent_coef`
    (with `held_target_entropy`, summed over the dimensions too) on those that do; both learnt by SAC's temperature
    loss over their own samples, in one Adam (per-parameter, so the same as two). Needs ent_coef 'auto'; a held
    target needs a `HeldFlags` replay buffer (the default then)."""

    def __init__(self, *args, held_target_entropy: float | None = None, **kwargs):
        # an attribute, so it is saved with the model and a resumed run keeps it
        self.held_target_entropy = None if held_target_entropy is None else float(held_target_entropy)
        if self.held_target_entropy is not None:
            kwargs.setdefault("replay_buffer_class", HeldReplayBuffer)
        super().__init__(*args, **kwargs)

    def _setup_model(self) -> None:
        super()._setup_model()
        if self.ent_coef_optimizer is None:
            raise ValueError(f"{type(self).__name__} learns its temperatures: ent_coef must be 'auto'")
        if self.held_target_entropy is None:
            return
        if not isinstance(self.replay_buffer, HeldFlags):
            raise ValueError("held_target_entropy needs a HeldFlags replay buffer (it stores which states hold "
                             "the object)")
        self.log_held_ent_coef = torch.zeros(1, device=self.device).requires_grad_(True)
        self.ent_coef_optimizer = torch.optim.Adam([self.log_ent_coef, self.log_held_ent_coef], lr=self.lr_schedule(1))

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts, variables = super()._get_torch_save_params()
        return state_dicts, variables + (["log_held_ent_coef"] if self.held_target_entropy is not None else [])

    def _coefs(self, held: torch.Tensor | None) -> torch.Tensor:
        """The temperature of each sample (a column; one for all without held flags), detached."""
        coef = torch.exp(self.log_ent_coef.detach())
        if held is not None:
            coef = torch.where(held > 0.5, torch.exp(self.log_held_ent_coef.detach()), coef)
        return coef

    def _temperature_loss(self, log_prob: torch.Tensor, held: torch.Tensor | None) -> torch.Tensor:
        """SAC's temperature loss for each temperature over its own samples (a mean over them)."""
        summed = log_prob.sum(dim=1, keepdim=True).detach()
        if held is None:
            return -(self.log_ent_coef * (summed + self.target_entropy)).mean()
        free = 1.0 - held
        return -(self.log_ent_coef * (summed + self.target_entropy) * free).sum() / free.sum().clamp(min=1.0) \
            - (self.log_held_ent_coef * (summed + self.held_target_entropy) * held).sum() / held.sum().clamp(min=1.0)

    # ---- how a batch reaches the networks (SnapshotSAC overrides these three)
    def _inputs(self, data) -> tuple:
        """(the actor's input for the observations, for the next observations, the critics' input for the
        observations, with gradient where the critic loss trains an encoder)."""
        return data.observations, data.next_observations, data.observations

    def _target_inputs(self, data, inputs: tuple):
        """The target critics' input for the next observations (called under no_grad, after the next actions)."""
        return data.next_observations

    def _pi(self, actor_input) -> tuple[torch.Tensor, torch.Tensor]:
        """(action, log-probability per dimension) of one reparameterized draw."""
        return per_dimension_log_prob(self.actor, actor_input)

    def _q(self, critic, critic_input, actions: torch.Tensor) -> list[torch.Tensor]:
        return list(critic(critic_input, actions))

    def _sample(self, batch_size: int):
        return self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        self.policy.set_training_mode(True)
        self._update_learning_rate([self.actor.optimizer, self.critic.optimizer, self.ent_coef_optimizer])
        logs: dict[str, list[float]] = {k: [] for k in ("ent_coef", "held_ent_coef", "held_fraction",
                                                        "ent_coef_loss", "actor_loss", "critic_loss")}
        for gradient_step in range(gradient_steps):
            data = self._sample(batch_size)
            held, next_held = (data.held, data.next_held) if self.held_target_entropy is not None else (None, None)
            actor_input, next_actor_input, critic_input = self._inputs(data)

            actions_pi, log_prob = self._pi(actor_input)
            # the temperatures before this step's update, as SB3's SAC uses them in the critic and actor losses
            coef, next_coef = self._coefs(held), self._coefs(next_held)
            ent_coef_loss = self._temperature_loss(log_prob, held)
            logs["ent_coef_loss"].append(ent_coef_loss.item())
            logs["ent_coef"].append(float(self.log_ent_coef.detach().exp()))  # the free states'
            if held is not None:
                logs["held_ent_coef"].append(float(self.log_held_ent_coef.detach().exp()))
                logs["held_fraction"].append(float(held.mean()))
            self.ent_coef_optimizer.zero_grad()
            ent_coef_loss.backward()
            self.ent_coef_optimizer.step()

            with torch.no_grad():
                next_actions, next_log_prob = self._pi(next_actor_input)
                target_input = self._target_inputs(data, (actor_input, next_actor_input, critic_input))
                next_q = torch.min(torch.cat(self._q(self.critic_target, target_input, next_actions), dim=1),
                                   dim=1, keepdim=True).values
                next_q = next_q - next_coef * next_log_prob.sum(dim=1, keepdim=True)
                target_q = data.rewards + (1 - data.dones) * self.gamma * next_q

            current_q = self._q(self.critic, critic_input, data.actions)
            critic_loss = 0.5 * sum(F.mse_loss(q, target_q) for q in current_q)
            logs["critic_loss"].append(critic_loss.item())
            self.critic.optimizer.zero_grad()
            critic_loss.backward()
            self.critic.optimizer.step()

            with frozen(*self.critic.q_networks):  # the actor's gradient only: the critics' would be discarded
                q_pi = torch.cat(self._q(self.critic, actor_input, actions_pi), dim=1)
            actor_loss = (coef * log_prob.sum(dim=1, keepdim=True) - torch.min(q_pi, dim=1, keepdim=True).values).mean()
            logs["actor_loss"].append(actor_loss.item())
            self.actor.optimizer.zero_grad()
            actor_loss.backward()
            self.actor.optimizer.step()

            if gradient_step % self.target_update_interval == 0:
                polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
                polyak_update(self.batch_norm_stats, self.batch_norm_stats_target, 1.0)
        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        for key, values in logs.items():
            if values:
                self.logger.record(f"train/{key}", np.mean(values))
