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

`GatedContextPolicy` lets the actor earn its use of e: its e block passes through a learned scalar gate that starts
at 0 (ReZero-style), so the actor starts as a function of [z_0 || p_t] alone, like latent's, and e enters only as far
as the actor loss pushes the gate consistently one way (Adam's step on a gate whose gradient keeps changing sign
stays small). Measured: e at the actor's input slows learning whatever e says (a stale e as much as the true one),
while only the actor can turn e into better grasps in the corners where e matters.
"""

from __future__ import annotations

import torch
from gymnasium import spaces
from stable_baselines3.common.preprocessing import get_flattened_obs_dim
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.sac.policies import Actor, SACPolicy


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


class GatedContext(ScaledContext):
    """ScaledContext whose e block is further multiplied by `gate`, a learned scalar initialised at 0."""

    def __init__(self, observation_space: spaces.Box, e_dims: int = 8, e_scale: float = 1.0):
        super().__init__(observation_space, e_dims, e_scale)
        self.gate = torch.nn.Parameter(torch.zeros(()))

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        x = super().forward(observations)
        return torch.cat([x[:, :-self.e_dims], x[:, -self.e_dims:] * self.gate], dim=1)


def _require_separate_scaled_extractors(kwargs: dict, name: str) -> None:
    if kwargs.get("share_features_extractor"):
        raise ValueError(f"{name} needs share_features_extractor=False (the actor's extractor differs from the "
                         "critics')")
    if kwargs.get("features_extractor_class") is not ScaledContext:
        raise ValueError(f"{name} needs features_extractor_class=ScaledContext")


class CriticOnlyContextPolicy(SACPolicy):
    """SB3's SAC policy whose actor gets a ScaledContext with e_scale 0 (e hidden from it) and whose critics get the
    configured one. Needs ScaledContext as features_extractor_class and separate extractors."""

    def __init__(self, *args, **kwargs):
        _require_separate_scaled_extractors(kwargs, "CriticOnlyContextPolicy")
        super().__init__(*args, **kwargs)

    def make_actor(self, features_extractor: BaseFeaturesExtractor | None = None) -> Actor:
        if features_extractor is None:
            kwargs = dict(self.features_extractor_kwargs, e_scale=0.0)
            features_extractor = ScaledContext(self.observation_space, **kwargs)
        return super().make_actor(features_extractor)


class GatedContextPolicy(SACPolicy):
    """SB3's SAC policy whose actor reads the e block through a GatedContext (gate 0 at the start, trained with the
    actor) and whose critics read it through the configured ScaledContext. Needs ScaledContext as
    features_extractor_class and separate extractors."""

    def __init__(self, *args, **kwargs):
        _require_separate_scaled_extractors(kwargs, "GatedContextPolicy")
        super().__init__(*args, **kwargs)

    def make_actor(self, features_extractor: BaseFeaturesExtractor | None = None) -> Actor:
        if features_extractor is None:
            features_extractor = GatedContext(self.observation_space, **self.features_extractor_kwargs)
        return super().make_actor(features_extractor)
