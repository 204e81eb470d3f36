"""How e enters the latent_env networks: flattened like SB3's FlattenExtractor, the e block (the last entries of
[z_0 || p_t || e]) multiplied by a constant.

Why: e holds 8 entries of std ~0.58, z_0 32 entries of std ~0.26 (measured over 150 resets): summed, e carries 44 %
of the input variance (2.56; z_0 1.80, p_t 1.43), more than z_0, though most of its entries barely change what a
good grasp is. A factor below 1 starts the networks close to the latent variant's and makes the e weights grow
(Adam moves every weight by about the same step) only as far as the losses ask for.

`CriticOnlyContextPolicy` is the asymmetric ablation: the critics read the e block (scaled as above), the actor reads
it multiplied by 0, so its policy is a function of [z_0 || p_t] alone (a zero input gets zero gradient, so the actor's
e weights never move from their initialisation and never matter). latent_env's own z_0 still carries e (its fusion
model had e injected), so only with the e-free encoder (TrainConfig.z_encoder = 'latent') is the actor's input
exactly latent's and e the critics' alone.
"""

from __future__ import annotations

import torch
from gymnasium import spaces
from stable_baselines3.common.preprocessing import get_flattened_obs_dim
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.sac.policies import Actor, SACPolicy


class ScaledContext(BaseFeaturesExtractor):
    """obs.flatten() with its last `e_dims` entries multiplied by `e_scale` (a fixed buffer, saved with the policy)."""

    def __init__(self, observation_space: spaces.Box, e_dims: int = 8, e_scale: float = 1.0):
        size = get_flattened_obs_dim(observation_space)
        if not 0 < e_dims <= size:
            raise ValueError(f"e_dims must lie in [1, {size}], got {e_dims}")
        super().__init__(observation_space, size)
        scale = torch.ones(size)
        scale[size - e_dims:] = e_scale
        self.register_buffer("scale", scale)

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        return observations.flatten(1).float() * self.scale


class CriticOnlyContextPolicy(SACPolicy):
    """SB3's SAC policy whose actor gets a ScaledContext with e_scale 0 (e hidden from it) and whose critics get the
    configured one. Needs ScaledContext as features_extractor_class and separate extractors."""

    def __init__(self, *args, **kwargs):
        if kwargs.get("share_features_extractor"):
            raise ValueError("CriticOnlyContextPolicy needs share_features_extractor=False (the actor's extractor "
                             "hides e, the critics' does not)")
        if kwargs.get("features_extractor_class") is not ScaledContext:
            raise ValueError("CriticOnlyContextPolicy needs features_extractor_class=ScaledContext")
        super().__init__(*args, **kwargs)

    def make_actor(self, features_extractor: BaseFeaturesExtractor | None = None) -> Actor:
        if features_extractor is None:
            kwargs = dict(self.features_extractor_kwargs, e_scale=0.0)
            features_extractor = ScaledContext(self.observation_space, **kwargs)
        return super().make_actor(features_extractor)
