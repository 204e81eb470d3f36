"""SAC with a temperature of its own for the grip dimension (TrainConfig.grip_target_entropy).

SAC's automatic tuning holds the summed entropy of all action dimensions at one target. Sampled as in training, the
policy's grip command while it holds the object is noisy (its 5th percentile 0.6-0.7 against 0.8-0.9 for the mean
action), and a loosened grip is a slip. Here the motion dimensions keep SAC's target and temperature, and the grip
dimension (the last) gets its own target and its own learned temperature, so the grip can be made precise without
taking exploration from the motion.
"""

import numpy as np
import torch
import torch.nn.functional as F
from stable_baselines3 import SAC
from stable_baselines3.common.utils import polyak_update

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


class GripEntropySAC(SAC):
    """SB3's SAC update (the same losses, n-step discounts included) with two temperatures: `log_ent_coef` for the
    motion dimensions, whose summed entropy is held at `target_entropy`, and `log_grip_ent_coef` for the grip
    dimension, held at `grip_target_entropy`. Both learn by SAC's temperature loss, in one Adam (per-parameter, so
    the same as two)."""

    def __init__(self, *args, grip_target_entropy: float = -1.0, **kwargs):
        self.grip_target_entropy = float(grip_target_entropy)  # saved with the model, so a resumed run keeps it
        super().__init__(*args, **kwargs)

    def _setup_model(self) -> None:
        super()._setup_model()
        if self.ent_coef_optimizer is None:
            raise ValueError("GripEntropySAC learns its temperatures: ent_coef must be 'auto'")
        self.log_grip_ent_coef = torch.zeros(1, device=self.device).requires_grad_(True)
        self.ent_coef_optimizer = torch.optim.Adam([self.log_ent_coef, self.log_grip_ent_coef], lr=self.lr_schedule(1))

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts, variables = super()._get_torch_save_params()
        return state_dicts, variables + ["log_grip_ent_coef"]

    def _entropy_term(self, log_prob: torch.Tensor, coefs: tuple[torch.Tensor, torch.Tensor]) -> torch.Tensor:
        """alpha_motion log pi(motion) + alpha_grip log pi(grip), per sample (column vector)."""
        return coefs[0] * log_prob[:, :-1].sum(dim=1, keepdim=True) + coefs[1] * log_prob[:, -1:]

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        self.policy.set_training_mode(True)
        self._update_learning_rate([self.actor.optimizer, self.critic.optimizer, self.ent_coef_optimizer])
        ent_coefs, grip_ent_coefs, ent_coef_losses, actor_losses, critic_losses = [], [], [], [], []
        for gradient_step in range(gradient_steps):
            data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
            discounts = data.discounts if data.discounts is not None else self.gamma

            actions_pi, log_prob = per_dimension_log_prob(self.actor, data.observations)
            coefs = (torch.exp(self.log_ent_coef.detach()), torch.exp(self.log_grip_ent_coef.detach()))
            motion, grip = log_prob[:, :-1].sum(dim=1, keepdim=True).detach(), log_prob[:, -1:].detach()
            ent_coef_loss = -(self.log_ent_coef * (motion + self.target_entropy)).mean() \
                - (self.log_grip_ent_coef * (grip + self.grip_target_entropy)).mean()
            ent_coef_losses.append(ent_coef_loss.item())
            ent_coefs.append(coefs[0].item())
            grip_ent_coefs.append(coefs[1].item())
            self.ent_coef_optimizer.zero_grad()
            ent_coef_loss.backward()
            self.ent_coef_optimizer.step()

            with torch.no_grad():
                next_actions, next_log_prob = per_dimension_log_prob(self.actor, data.next_observations)
                next_q = torch.min(torch.cat(self.critic_target(data.next_observations, next_actions), dim=1),
                                   dim=1, keepdim=True).values
                next_q = next_q - self._entropy_term(next_log_prob, coefs)
                target_q = data.rewards + (1 - data.dones) * discounts * next_q

            current_q = self.critic(data.observations, data.actions)
            critic_loss = 0.5 * sum(F.mse_loss(q, target_q) for q in current_q)
            critic_losses.append(critic_loss.item())
            self.critic.optimizer.zero_grad()
            critic_loss.backward()
            self.critic.optimizer.step()

            q_pi = torch.cat(self.critic(data.observations, actions_pi), dim=1)
            actor_loss = (self._entropy_term(log_prob, coefs) - torch.min(q_pi, dim=1, keepdim=True).values).mean()
            actor_losses.append(actor_loss.item())
            self.actor.optimizer.zero_grad()
            actor_loss.backward()
            self.actor.optimizer.step()

            if gradient_step % self.target_update_interval == 0:
                polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
                polyak_update(self.batch_norm_stats, self.batch_norm_stats_target, 1.0)
        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/ent_coef", np.mean(ent_coefs))
        self.logger.record("train/grip_ent_coef", np.mean(grip_ent_coefs))
        self.logger.record("train/ent_coef_loss", np.mean(ent_coef_losses))
        self.logger.record("train/actor_loss", np.mean(actor_losses))
        self.logger.record("train/critic_loss", np.mean(critic_losses))
