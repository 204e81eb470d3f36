# adaptgrasp must be imported before mujoco: it selects the EGL offscreen backend, which mujoco reads on first import.
import adaptgrasp  # noqa: F401  (isort: skip)

import pytest
import torch


@pytest.fixture
def tiny_state_run():
    """Trains a few hundred steps of the state variant into a run folder, checkpointed every 200:
    `tiny_state_run(run, total_steps, **other TrainConfig fields)`."""
    from adaptgrasp.learning.config import TaskOptions, TrainConfig
    from adaptgrasp.learning.train import train

    def make(run, total_steps, **options):
        train(run, TrainConfig(variant="state", total_steps=total_steps, n_envs=2, gradient_steps=1,
                               learning_starts=100, batch_size=32, buffer_size=1_000, net_arch=(16, 16),
                               eval_every=200, eval_episodes=1, checkpoint_every=200, demo_episodes=0,
                               task=TaskOptions(randomize_physics=False), **options),
              progress=False)
        return run

    return make


@pytest.fixture(scope="session")
def grammar_dir(tmp_path_factory):
    """A `grammar fit`-shaped folder with untrained, seeded encoders for both latent variants (API tests only)."""
    from adaptgrasp.grammar.encoder import GrammarEncoder
    from adaptgrasp.grammar.fusion import FusionAutoencoder, FusionConfig

    root = tmp_path_factory.mktemp("grammar")
    for variant, inject in (("latent_env", True), ("latent", False)):
        torch.manual_seed(0)
        GrammarEncoder(fusion=FusionAutoencoder(FusionConfig(inject_env=inject))).save(root / "artifacts" / variant)
    return root
