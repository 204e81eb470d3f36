# adaptgrasp must be imported before mujoco: it selects the EGL offscreen backend, which mujoco reads on first import.
import adaptgrasp  # noqa: F401  (isort: skip)

import pytest
import torch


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
