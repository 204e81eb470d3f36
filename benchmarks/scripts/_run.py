"""What the diagnostic scripts share: a training run's config, its policy and its training environment, and the
policy's actions with its sampling noise on some dimensions only."""

import numpy as np
import torch

from adaptgrasp.learning.runs import load_policy, read_config
from adaptgrasp.learning.variants import make_variant_env, run_env_kwargs


def load_run(run: str, step: int | None = None):
    """(config, policy, env) of a run folder (the policy kept at `step`, default the newest); one torch thread, as the
    policy acts on one observation at a time."""
    torch.set_num_threads(1)
    config = read_config(run)
    env = make_variant_env(**run_env_kwargs(config))  # as in training
    return config, load_policy(run, step=step), env


def mixed_action(policy, obs, sample_motion: bool, sample_grip: bool) -> np.ndarray:
    """The policy's action with the motion dimensions (all but the last) and the grip (the last) each sampled, as in
    training, or at the mean. A mean pass draws no noise, so a sampled dimension gets what a plain sample draws."""
    action = np.array(policy.predict(obs, deterministic=not sample_motion)[0], dtype=np.float64)
    if sample_motion != sample_grip:
        action[-1] = policy.predict(obs, deterministic=not sample_grip)[0][-1]
    return action
