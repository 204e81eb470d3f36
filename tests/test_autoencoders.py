"""The voxel autoencoders: shapes, validation, and a learning check that runs in seconds."""

import numpy as np
import pytest
import torch

from adaptgrasp.grammar.autoencoders import AutoencoderConfig, VoxelAutoencoder, iou, reconstruction_loss
from adaptgrasp.sim.grippers import make_gripper


def boxes(n: int, r: int, seed: int) -> torch.Tensor:
    """Random axis-aligned solid boxes: a fixed batch with real shape variety."""
    rng = np.random.default_rng(seed)
    grids = np.zeros((n, 1, r, r, r), dtype=np.float32)
    for g in grids:
        lo = rng.integers(2, r // 2, 3)
        hi = lo + rng.integers(3, r // 2, 3)
        g[0, lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]] = 1.0
    return torch.from_numpy(grids)


@pytest.mark.parametrize("latent", [8, 16, 32])
def test_shapes(latent):
    model = VoxelAutoencoder(AutoencoderConfig(latent_dim=latent, resolution=16, side_dim=1, width=4))
    x, side = boxes(3, 16, 0), torch.rand(3, 1)
    z, logits, side_hat = model(x, side)
    assert z.shape == (3, latent) and logits.shape == (3, 1, 16, 16, 16) and side_hat.shape == (3, 1)


def test_bad_input_is_rejected():
    with pytest.raises(ValueError, match="resolution"):
        AutoencoderConfig(resolution=24)
    with pytest.raises(ValueError, match="latent_dim"):
        AutoencoderConfig(latent_dim=0)
    model = VoxelAutoencoder(AutoencoderConfig(resolution=16, side_dim=2, width=4))
    with pytest.raises(ValueError, match="voxels must have shape"):
        model.encode(torch.zeros(2, 16, 16, 16), torch.zeros(2, 2))
    with pytest.raises(ValueError, match="side vector"):
        model.encode(torch.zeros(2, 1, 16, 16, 16), torch.zeros(2, 3))


def test_iou_on_hand_computed_grids():
    target = torch.zeros(1, 1, 4, 4, 4)
    target[0, 0, :2] = 1  # 32 voxels
    logits = torch.full_like(target, -10.0)
    logits[0, 0, :1] = 10.0  # 16 predicted, all inside
    assert iou(logits, target).item() == pytest.approx(0.5)
    assert iou(torch.full_like(target, -10.0), torch.zeros_like(target)).item() == 1.0  # both empty


def test_learning_check_loss_falls_and_iou_rises():
    torch.manual_seed(0)
    x, side = boxes(16, 16, 1), torch.rand(16, 1)
    model = VoxelAutoencoder(AutoencoderConfig(latent_dim=16, resolution=16, side_dim=1, width=8))
    optimizer = torch.optim.Adam(model.parameters(), lr=3e-3)
    with torch.no_grad():
        _, logits, side_hat = model(x, side)
        loss0, iou0 = reconstruction_loss(logits, x, side_hat, side).item(), iou(logits, x).mean().item()
    for _ in range(150):
        _, logits, side_hat = model(x, side)
        loss = reconstruction_loss(logits, x, side_hat, side)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    with torch.no_grad():
        _, logits, side_hat = model(x, side)
        loss1, iou1 = reconstruction_loss(logits, x, side_hat, side).item(), iou(logits, x).mean().item()
        side_error = (side_hat - side).abs().max().item()
    assert loss1 < 0.3 * loss0
    assert iou1 > 0.7 and iou1 > iou0 + 0.4
    assert side_error < 0.2


def test_gripper_descriptor_fits_the_gripper_autoencoder():
    config = AutoencoderConfig(latent_dim=8, resolution=16, side_dim=6, width=4)
    g = make_gripper(3).descriptor(resolution=16)
    voxels = torch.from_numpy(g["voxels"][None, None].astype(np.float32))
    z = VoxelAutoencoder(config).encode(voxels, torch.from_numpy(g["params"][None]))
    assert z.shape == (1, 8)


def test_calibrated_threshold_recovers_the_shape_from_biased_logits():
    """The occupancy-weighted loss biases sigmoid outputs upwards; calibration must find the threshold that undoes it
    (here: logits shifted by +3, so everything near the shape reads > 0.5) and `occupancy` must apply it."""
    x = boxes(4, 16, 2)
    model = VoxelAutoencoder(AutoencoderConfig(latent_dim=4, resolution=16, side_dim=0, width=2))
    biased = torch.where(x > 0.5, 6.0, 1.0)  # empty voxels at sigmoid(1) = 0.73, occupied at sigmoid(6)
    model.decode = lambda z: (biased, None)
    assert iou(biased, x).mean().item() < 0.5
    threshold = model.calibrate_threshold(x, None, x)
    assert 0.73 < threshold < 0.998 and float(model.threshold) == threshold
    assert torch.equal(model.occupancy(biased), x > 0.5)
    assert "threshold" in model.state_dict()  # saved with the weights, so a loaded encoder keeps it
