"""Take no weight gradients where they would be thrown away.

SAC's actor loss reads the critics; SB3's update back-propagates it into the critics' weights too, and those
gradients are cleared, unused, by the next critic step. Freezing the Q networks for the actor loss (as Spinning Up's
SAC does) skips those weight-gradient products and changes no number of the update: the actor's gradient flows
through the critics' inputs, not their weights. Measured on the MLP update: ~6 % less time per update, parameters
bit-identical (benchmarks/results/sac_update_frozen_critic.json)."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

from torch import nn


@contextlib.contextmanager
def frozen(*modules: nn.Module) -> Iterator[None]:
    """Inside, the modules' trainable parameters take no gradient; afterwards they are trainable again."""
    parameters = [p for module in modules for p in module.parameters() if p.requires_grad]
    for p in parameters:
        p.requires_grad_(False)
    try:
        yield
    finally:
        for p in parameters:
            p.requires_grad_(True)
