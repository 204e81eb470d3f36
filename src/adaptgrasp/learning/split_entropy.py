"""SAC with its entropy target split by action dimension and by task phase (TrainConfig.grip_target_entropy,
TrainConfig.held_target_entropy).

SAC's automatic tuning holds the summed entropy of all action dimensions at one target, in every state. Two ways that
costs the training episodes (under whose sampled actions success is counted):
- the grip: sampled as in training, its command while the object is held is noisy (its 5th percentile 0.6-0.7
  against 0.8-0.9 for the mean action), and a loosened grip is a slip. With a grip target, the grip dimension (the
  last) gets its own target and its own learned temperature, so it can be made precise without taking exploration
  from the motion.
- the phase: motion noise while the object is held shakes it loose (slips), but before the grasp the same noise finds
  the object (a lower target everywhere trades slips for episodes stuck to the horizon). With a held target, the
  transitions whose state holds the object (the environment's `is_grasped`, stored per transition by
  `HeldReplayBuffer`) get their own target and their own temperature for the dimensions SAC's temperature covers.

`SplitTemperatures` holds the temperatures and their losses, `HeldFlags` the replay buffer's flags; `SplitEntropySAC`
is SB3's update with them, and the visual variant's `SnapshotSAC` (with `HeldSnapshotReplayBuffer`) takes the held
target the same way (without it, SAC's one temperature).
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
    normal = actor.action_dist.proba_distribution(mean, log_std, **kwargs).distribution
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


class SplitTemperatures:
    """Mixin for SB3's SAC (before it in the bases): up to three temperatures, each learnt by SAC's temperature loss
    over its own samples, in one Adam (per-parameter, so the same as three):
    - `log_ent_coef` (SB3's): the dimensions SAC's temperature covers (all, or the motion's with a grip target),
      summed entropy held at `target_entropy`, on the states that do not hold the object (all, without a held target);
    - `log_held_ent_coef` (with `held_target_entropy`, summed over the same dimensions): the same dimensions on the
      states that hold the object; needs a `HeldFlags` replay buffer and one-step returns;
    - `log_grip_ent_coef` (with `grip_target_entropy`): the grip dimension (the last), in every state; needs
      log-probabilities per dimension.
    Without either target it is SAC's one temperature (the same arithmetic). The learner's `train` uses `_coefs`,
    `_entropy_term` and `_temperature_loss`."""

    def __init__(self, *args, grip_target_entropy: float | None = None, held_target_entropy: float | None = None,
                 **kwargs):
        # attributes, so they are saved with the model and a resumed run keeps them
        self.grip_target_entropy = None if grip_target_entropy is None else float(grip_target_entropy)
        self.held_target_entropy = None if held_target_entropy is None else float(held_target_entropy)
        if self.held_target_entropy is not None:
            kwargs.setdefault("replay_buffer_class", HeldReplayBuffer)
        super().__init__(*args, **kwargs)

    def _setup_model(self) -> None:
        super()._setup_model()
        if self.grip_target_entropy is None and self.held_target_entropy is None:
            return
        if self.ent_coef_optimizer is None:
            raise ValueError(f"{type(self).__name__} learns its temperatures: ent_coef must be 'auto'")
        if self.held_target_entropy is not None:
            if not isinstance(self.replay_buffer, HeldFlags):
                raise ValueError("held_target_entropy needs a HeldFlags replay buffer (it stores which states hold "
                                 "the object)")
            if self.n_steps != 1:
                raise ValueError(f"held_target_entropy needs one-step returns (n_steps = 1), got {self.n_steps}")
        temperatures = [self.log_ent_coef]
        if self.grip_target_entropy is not None:
            self.log_grip_ent_coef = torch.zeros(1, device=self.device).requires_grad_(True)
            temperatures.append(self.log_grip_ent_coef)
        if self.held_target_entropy is not None:
            self.log_held_ent_coef = torch.zeros(1, device=self.device).requires_grad_(True)
            temperatures.append(self.log_held_ent_coef)
        self.ent_coef_optimizer = torch.optim.Adam(temperatures, lr=self.lr_schedule(1))

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts, variables = super()._get_torch_save_params()
        return state_dicts, variables + [name for name, target in (("log_grip_ent_coef", self.grip_target_entropy),
                                                                   ("log_held_ent_coef", self.held_target_entropy))
                                         if target is not None]

    def _split(self, log_prob: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """(summed log-probability of the dimensions SAC's temperature covers, the grip's or None), per sample."""
        if self.grip_target_entropy is None:
            return log_prob.sum(dim=1, keepdim=True), None
        return log_prob[:, :-1].sum(dim=1, keepdim=True), log_prob[:, -1:]

    def _coefs(self, held: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor | None]:
        """(temperature of SAC's dimensions per sample, the grip's or None), detached."""
        coef = torch.exp(self.log_ent_coef.detach())
        if held is not None:
            coef = torch.where(held > 0.5, torch.exp(self.log_held_ent_coef.detach()), coef)
        grip = torch.exp(self.log_grip_ent_coef.detach()) if self.grip_target_entropy is not None else None
        return coef, grip

    def _entropy_term(self, log_prob: torch.Tensor, coefs: tuple[torch.Tensor, torch.Tensor | None]) -> torch.Tensor:
        """alpha log pi summed over the temperatures, per sample (column vector)."""
        main, grip = self._split(log_prob)
        return coefs[0] * main + (0.0 if grip is None else coefs[1] * grip)

    def _temperature_loss(self, log_prob: torch.Tensor, held: torch.Tensor | None) -> torch.Tensor:
        """SAC's temperature loss for each temperature over its own samples (a mean over them)."""
        main, grip = (x.detach() if x is not None else None for x in self._split(log_prob))
        if held is None:
            loss = -(self.log_ent_coef * (main + self.target_entropy)).mean()
        else:
            free = 1.0 - held
            loss = -(self.log_ent_coef * (main + self.target_entropy) * free).sum() / free.sum().clamp(min=1.0) \
                - (self.log_held_ent_coef * (main + self.held_target_entropy) * held).sum() / held.sum().clamp(min=1.0)
        if grip is not None:
            loss = loss - (self.log_grip_ent_coef * (grip + self.grip_target_entropy)).mean()
        return loss


class SplitEntropySAC(SplitTemperatures, SAC):
    """SB3's SAC update (the same losses, n-step discounts included) with the temperatures of `SplitTemperatures`
    (a grip target, a held target, or both) and log-probabilities per action dimension."""

    def _setup_model(self) -> None:
        if self.grip_target_entropy is None and self.held_target_entropy is None:
            raise ValueError("SplitEntropySAC needs grip_target_entropy or held_target_entropy (else use SAC)")
        super()._setup_model()

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        self.policy.set_training_mode(True)
        self._update_learning_rate([self.actor.optimizer, self.critic.optimizer, self.ent_coef_optimizer])
        logs: dict[str, list[float]] = {k: [] for k in ("ent_coef", "grip_ent_coef", "held_ent_coef", "held_fraction",
                                                        "ent_coef_loss", "actor_loss", "critic_loss")}
        for gradient_step in range(gradient_steps):
            data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
            discounts = data.discounts if data.discounts is not None else self.gamma
            held, next_held = (data.held, data.next_held) if self.held_target_entropy is not None else (None, None)

            actions_pi, log_prob = per_dimension_log_prob(self.actor, data.observations)
            # the temperatures before this step's update, as SB3's SAC uses them in the critic and actor losses
            coefs, next_coefs = self._coefs(held), self._coefs(next_held)
            ent_coef_loss = self._temperature_loss(log_prob, held)
            logs["ent_coef_loss"].append(ent_coef_loss.item())
            logs["ent_coef"].append(float(self.log_ent_coef.detach().exp()))
            if self.grip_target_entropy is not None:
                logs["grip_ent_coef"].append(float(self.log_grip_ent_coef.detach().exp()))
            if held is not None:
                logs["held_ent_coef"].append(float(self.log_held_ent_coef.detach().exp()))
                logs["held_fraction"].append(float(held.mean()))
            self.ent_coef_optimizer.zero_grad()
            ent_coef_loss.backward()
            self.ent_coef_optimizer.step()

            with torch.no_grad():
                next_actions, next_log_prob = per_dimension_log_prob(self.actor, data.next_observations)
                next_q = torch.min(torch.cat(self.critic_target(data.next_observations, next_actions), dim=1),
                                   dim=1, keepdim=True).values
                next_q = next_q - self._entropy_term(next_log_prob, next_coefs)
                target_q = data.rewards + (1 - data.dones) * discounts * next_q

            current_q = self.critic(data.observations, data.actions)
            critic_loss = 0.5 * sum(F.mse_loss(q, target_q) for q in current_q)
            logs["critic_loss"].append(critic_loss.item())
            self.critic.optimizer.zero_grad()
            critic_loss.backward()
            self.critic.optimizer.step()

            with frozen(*self.critic.q_networks):  # the actor's gradient only: the critics' would be discarded
                q_pi = torch.cat(self.critic(data.observations, actions_pi), dim=1)
            actor_loss = (self._entropy_term(log_prob, coefs) - torch.min(q_pi, dim=1, keepdim=True).values).mean()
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
