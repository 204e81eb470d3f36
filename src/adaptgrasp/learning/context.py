"""How e enters the latent_env (and state) networks: the observation flattened like SB3's FlattenExtractor, its e block
multiplied by a constant (TrainConfig.e_scale; 0.25 for latent_env by default).

Why: e holds 8 entries of std ~0.58, z_0 32 entries of std ~0.26 (measured over 150 resets): summed, e carries 44 %
of the input variance, more than z_0, though most of its entries barely change what a good grasp is. A factor below
1 starts the networks close to the latent variant's and makes the e weights grow (Adam moves every weight by about
the same step) only as far as the losses ask for.
"""

from __future__ import annotations

import torch
from gymnasium import spaces
from stable_baselines3.common.preprocessing import get_flattened_obs_dim
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor


class ScaledContext(BaseFeaturesExtractor):
    """obs.flatten() with its e block, `e_dims` entries from `e_start` (None: the last ones), multiplied by `e_scale`
    (a fixed buffer, saved with the policy). The state variant's e sits mid-vector (StateObservation.E_START)."""

    def __init__(self, observation_space: spaces.Box, e_dims: int = 8, e_scale: float = 1.0,
                 e_start: int | None = None):
        size = get_flattened_obs_dim(observation_space)
        if not 0 < e_dims <= size:
            raise ValueError(f"e_dims must lie in [1, {size}], got {e_dims}")
        start = size - e_dims if e_start is None else e_start
        if not 0 <= start <= size - e_dims:
            raise ValueError(f"e_start must lie in [0, {size - e_dims}] for {e_dims} e entries of {size}, "
                             f"got {e_start}")
        super().__init__(observation_space, size)
        self.e_dims = e_dims
        scale = torch.ones(size)
        scale[start:start + e_dims] = e_scale
        self.register_buffer("scale", scale)

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        return observations.flatten(1).float() * self.scale
