"""AE3: the block structure of Eq. fusion_enc, the losses on hand-computed cases, A kept invertible, a learning
check."""

import math

import pytest
import torch

from adaptgrasp.grammar.fusion import FusionAutoencoder, FusionConfig, ae3_loss, conditioning_penalty, range_loss


def test_range_loss_matches_the_equation():
    e_hat = torch.tensor([[0.5, -1.0, 1.5, -2.0], [0.0, 0.0, 0.0, 1.2]])
    # row 0: 0 + 0 + 0.25 + 1.0; row 1: 0.04 -> mean 0.645
    assert range_loss(e_hat).item() == pytest.approx((1.25 + 0.04) / 2)


def test_conditioning_penalty_is_zero_for_rotations_and_grows_with_distortion():
    theta = 0.7
    rotation = torch.eye(4)
    rotation[:2, :2] = torch.tensor([[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]])
    assert conditioning_penalty(rotation).item() == pytest.approx(0.0, abs=1e-10)
    assert conditioning_penalty(torch.diag(torch.tensor([1.0, 1.0, 1.0, math.e]))).item() == pytest.approx(1.0)


def test_z_q_is_affine_in_q_only_and_z_s_ignores_q():
    torch.manual_seed(0)
    model = FusionAutoencoder(FusionConfig(d_T=6, d_G=3, d_s=5))
    z_T, z_G, e = torch.randn(4, 6), torch.randn(4, 3), torch.rand(4, 8) * 2 - 1
    q1 = torch.nn.functional.normalize(torch.randn(4, 4), dim=-1)
    q2 = torch.nn.functional.normalize(torch.randn(4, 4), dim=-1)
    zq1, zs1 = model.encode(z_T, z_G, q1, e)
    zq2, zs2 = model.encode(z_T + 1.0, z_G, q2, e)
    torch.testing.assert_close(zq1, q1 @ model.A.T + model.c)
    torch.testing.assert_close(zq2 - zq1, (q2 - q1) @ model.A.T)  # shape inputs never reach z_q
    zs3 = model.encode(z_T, z_G, q2, e)[1]
    torch.testing.assert_close(zs1, zs3)  # q never reaches z_s


def test_latent_only_model_ignores_e():
    torch.manual_seed(0)
    model = FusionAutoencoder(FusionConfig(d_T=6, d_G=3, d_s=5, inject_env=False))
    z_T, z_G, q = torch.randn(4, 6), torch.randn(4, 3), torch.randn(4, 4)
    _, zs_a = model.encode(z_T, z_G, q, torch.zeros(4, 8))
    _, zs_b = model.encode(z_T, z_G, q, torch.ones(4, 8))
    torch.testing.assert_close(zs_a, zs_b)


def test_training_reconstructs_and_keeps_A_invertible():
    torch.manual_seed(0)
    n = 256
    z_T, z_G = torch.randn(n, 8), torch.randn(n, 4)
    yaw = torch.rand(n) * 2 * math.pi - math.pi
    q = torch.stack([torch.cos(yaw / 2), torch.zeros(n), torch.zeros(n), torch.sin(yaw / 2)], dim=-1)
    e = torch.rand(n, 8) * 2 - 1
    model = FusionAutoencoder(FusionConfig(d_T=8, d_G=4, d_s=20, hidden=128))
    optimizer = torch.optim.Adam(model.parameters(), lr=3e-3)
    first, _ = ae3_loss(model, z_T, z_G, q, e)
    conditions = []
    for _ in range(400):
        loss, terms = ae3_loss(model, z_T, z_G, q, e)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        conditions.append(model.condition_number())
    _, terms = ae3_loss(model, z_T, z_G, q, e)
    assert loss.item() < 0.2 * first.item()
    assert math.sqrt(terms["e"] / 8) < 0.1  # e RMSE
    assert max(conditions) < 10.0  # A stays invertible and well-conditioned throughout
