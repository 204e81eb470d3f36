"""E_T / D_T and E_G / D_G: 3-D convolutional autoencoders over occupancy grids, with a side vector
(the target's nominal physical parameters, or the gripper's normalized morphology parameters) encoded beside the
voxels and reconstructed by its own head (paper Sec. 5.1, Eq. modality_enc).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn
from torch.nn import functional as F

LATENT_SIZES = (8, 16, 32)
"""The paper's target latent sizes d_T (it uses 32)."""


@dataclass(frozen=True)
class AutoencoderConfig:
    """Shape of one voxel autoencoder."""

    latent_dim: int = 32
    """Size of the code z (d_T or d_G)."""
    resolution: int = 32
    """Voxel grid side; a power of two >= 8 (three stride-2 stages)."""
    side_dim: int = 1
    """Length of the side vector encoded with the voxels (1: the target's nominal mass; 6: gripper parameters)."""
    width: int = 16
    """Channels of the first convolution; doubled at each stage."""

    def __post_init__(self):
        if not isinstance(self.latent_dim, int) or not 1 <= self.latent_dim <= 1024:
            raise ValueError(f"latent_dim must be an integer in [1, 1024], got {self.latent_dim!r}")
        r = self.resolution
        if not isinstance(r, int) or r < 8 or r & (r - 1):
            raise ValueError(f"resolution must be a power of two >= 8, got {r!r}")
        if not isinstance(self.side_dim, int) or self.side_dim < 0:
            raise ValueError(f"side_dim must be an integer >= 0, got {self.side_dim!r}")
        if not isinstance(self.width, int) or not 1 <= self.width <= 256:
            raise ValueError(f"width must be an integer in [1, 256], got {self.width!r}")


class VoxelAutoencoder(nn.Module):
    """Encoder: three stride-2 3-D convolutions (r -> r/8), flatten, concatenate the side vector, linear -> z.
    Decoder: linear -> three transposed convolutions -> occupancy logits (r^3), plus a linear side-vector head."""

    def __init__(self, config: AutoencoderConfig = AutoencoderConfig()):
        super().__init__()
        self.config = config
        w, r = config.width, config.resolution
        self._bottleneck = (4 * w, r // 8, r // 8, r // 8)
        flat = 4 * w * (r // 8) ** 3
        self.encoder_conv = nn.Sequential(
            nn.Conv3d(1, w, 4, stride=2, padding=1), nn.ReLU(),
            nn.Conv3d(w, 2 * w, 4, stride=2, padding=1), nn.ReLU(),
            nn.Conv3d(2 * w, 4 * w, 4, stride=2, padding=1), nn.ReLU(),
        )
        self.encoder_head = nn.Linear(flat + config.side_dim, config.latent_dim)
        self.decoder_head = nn.Sequential(nn.Linear(config.latent_dim, flat), nn.ReLU())
        self.decoder_conv = nn.Sequential(
            nn.ConvTranspose3d(4 * w, 2 * w, 4, stride=2, padding=1), nn.ReLU(),
            nn.ConvTranspose3d(2 * w, w, 4, stride=2, padding=1), nn.ReLU(),
            nn.ConvTranspose3d(w, 1, 4, stride=2, padding=1),
        )
        self.side_head = nn.Linear(config.latent_dim, config.side_dim) if config.side_dim else None
        # The occupancy threshold on sigmoid(logits). The loss up-weights occupied voxels ~20x, which moves the
        # posterior-0.5 point to sigmoid ~ w / (1 + w); `calibrate_threshold` picks it on training samples.
        self.register_buffer("threshold", torch.tensor(0.5))

    def _check(self, voxels: torch.Tensor, side: torch.Tensor | None) -> None:
        r = self.config.resolution
        if voxels.ndim != 5 or tuple(voxels.shape[1:]) != (1, r, r, r):
            raise ValueError(f"voxels must have shape (B, 1, {r}, {r}, {r}), got {tuple(voxels.shape)}")
        if self.config.side_dim and (side is None or tuple(side.shape) != (voxels.shape[0], self.config.side_dim)):
            got = None if side is None else tuple(side.shape)
            raise ValueError(f"side vector must have shape (B, {self.config.side_dim}), got {got}")

    def encode(self, voxels: torch.Tensor, side: torch.Tensor | None = None) -> torch.Tensor:
        self._check(voxels, side)
        features = self.encoder_conv(voxels.float()).flatten(1)
        if self.config.side_dim:
            features = torch.cat([features, side.float()], dim=1)
        return self.encoder_head(features)

    def decode(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """(occupancy logits (B, 1, r, r, r), side-vector reconstruction (B, side_dim) or None)."""
        grid = self.decoder_conv(self.decoder_head(z).view(z.shape[0], *self._bottleneck))
        return grid, (self.side_head(z) if self.side_head is not None else None)

    def occupancy(self, logits: torch.Tensor) -> torch.Tensor:
        """Boolean occupancy from decoder logits, at the calibrated threshold."""
        return torch.sigmoid(logits) > self.threshold

    @torch.no_grad()
    def calibrate_threshold(self, voxels: torch.Tensor, side: torch.Tensor | None, target: torch.Tensor,
                            candidates=tuple(float(t) for t in torch.linspace(0.3, 0.98, 35))) -> float:
        """Set `threshold` to the candidate with the best mean IoU on (training) samples; returns it."""
        was_training = self.training
        self.eval()
        logits, _ = self.decode(self.encode(voxels, side))
        scores = [float(iou(logits, target, t).mean()) for t in candidates]
        self.threshold.fill_(candidates[int(torch.tensor(scores).argmax())])
        self.train(was_training)
        return float(self.threshold)

    def forward(self, voxels: torch.Tensor, side: torch.Tensor | None = None):
        z = self.encode(voxels, side)
        logits, side_hat = self.decode(z)
        return z, logits, side_hat


def reconstruction_loss(logits: torch.Tensor, target: torch.Tensor, side_hat: torch.Tensor | None = None,
                        side: torch.Tensor | None = None, side_weight: float = 1.0) -> torch.Tensor:
    """Occupancy cross-entropy, positives weighted by the empty/occupied ratio of the batch (the grids are mostly
    empty, and unweighted cross-entropy settles on predicting nothing), plus the side vector's squared error."""
    target = target.float()
    occupied = target.sum().clamp(min=1.0)
    pos_weight = ((target.numel() - occupied) / occupied).clamp(max=50.0)
    loss = F.binary_cross_entropy_with_logits(logits, target, pos_weight=pos_weight)
    if side_hat is not None and side is not None:
        loss = loss + side_weight * F.mse_loss(side_hat, side.float())
    return loss


@torch.no_grad()
def iou(logits: torch.Tensor, target: torch.Tensor, threshold: float = 0.5) -> torch.Tensor:
    """Per-sample intersection over union of the predicted (sigmoid > threshold) and target occupancy."""
    predicted = torch.sigmoid(logits) > threshold
    target = target > 0.5
    dims = tuple(range(1, target.ndim))
    intersection = (predicted & target).sum(dims).float()
    union = (predicted | target).sum(dims).float()
    return torch.where(union > 0, intersection / union.clamp(min=1.0), torch.ones_like(union))
