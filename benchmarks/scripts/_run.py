"""What the diagnostic scripts share: a training run's config, its policy and its training environment."""

import json

import torch

from adaptgrasp.learning.config import TrainConfig
from adaptgrasp.learning.train import load_policy, variant_env_kwargs
from adaptgrasp.learning.variants import make_variant_env


def load_run(run: str, step: int | None = None):
    """(config, policy, env) of a run folder (the policy kept at `step`, default the newest); one torch thread, as the
    policy acts on one observation at a time."""
    torch.set_num_threads(1)
    with open(f"{run}/config.json") as f:
        config = TrainConfig.from_dict(json.load(f))
    env = make_variant_env(**variant_env_kwargs(config))  # as in training: p_transform, e_observed, encoder
    return config, load_policy(run, step=step), env
