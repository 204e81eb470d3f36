"""How e enters the latent_env networks: flattened like SB3's FlattenExtractor, the e block (the last entries of
[z_0 || p_t || e]) multiplied by a constant.

Why: e holds 8 entries of std ~0.58, z_0 32 entries of std ~0.26 (measured over 150 resets): summed, e carries 44 %
of the input variance (2.56; z_0 1.80, p_t 1.43), more than z_0, though most of its entries barely change what a
good grasp is. A factor below 1 starts the networks close to the latent variant's and makes the e weights grow
(Adam moves every weight by about the same step) only as far as the losses ask for.
"""

from __future__ import annotations

import torch
from gymnasium import spaces
from stable_baselines3.common.preprocessing import get_flattened_obs_dim
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor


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
