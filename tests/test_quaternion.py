"""The unit projection P (Eq. unitproj), its local Lipschitz bound (the paper's Lemma), and d_geo (Eq. geodesic)."""

import math
import re

import numpy as np
import pytest
import torch
from hypothesis import example, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from adaptgrasp.grammar.quaternion import EPS, geodesic, project, yaw_quaternion

torch.manual_seed(0)
SETTINGS = settings(max_examples=200, deadline=None)

coord = st.floats(-100.0, 100.0, allow_nan=False, allow_subnormal=False)
raw_quat = arrays(np.float64, 4, elements=coord)
unit_quat = arrays(np.float64, 4, elements=st.floats(-1.0, 1.0)).filter(lambda v: np.linalg.norm(v) > 1e-3).map(
    lambda v: v / np.linalg.norm(v))


# --- P: unit norm, sign continuity, the zero case --------------------------------------------------------------------

@SETTINGS
@given(raw_quat, unit_quat)
def test_project_has_unit_norm_up_to_eps(q_hat, q_ref):
    p = project(q_hat, q_ref)
    n = np.linalg.norm(q_hat)
    if np.all(q_hat == 0):
        np.testing.assert_array_equal(p, q_ref)
        return
    # The formula itself, +-q_hat / (||q_hat|| + eps) (hypothesis also finds inputs whose norm underflows to 0) ...
    np.testing.assert_allclose(np.abs(p), np.abs(q_hat) / (n + EPS), rtol=1e-12)
    # ... so ||P(q)|| = ||q|| / (||q|| + eps), which is 1 up to eps / ||q||.
    if n >= 1e-3:
        assert np.linalg.norm(p) == pytest.approx(n / (n + EPS), rel=1e-12)
        assert abs(np.linalg.norm(p) - 1.0) <= 1e-5


def _dot_rounding(p, q):
    """The rounding bound of a 4-term dot product, 4 u sum |p_i q_i|. Where q_hat . q_ref is exactly 0 (sign +1),
    the computed p . q_ref is a rounding residue of either sign: -5.1e-54 for the example below, whose two nonzero
    terms cancel exactly but are summed with a fused multiply-add."""
    return 4 * np.finfo(np.float64).eps * float(np.abs(np.asarray(p)) @ np.abs(np.asarray(q)))


@SETTINGS
@given(raw_quat, unit_quat)
@example(np.array([2.0 ** -149, -(2.0 ** -149), 0.0, 0.0]),  # found by hypothesis in CI
         np.array([-0.4999999999999999, -0.4999999999999999, -0.4999999999999999, -0.5000000000000003]))
def test_project_sign_agrees_with_reference(q_hat, q_ref):
    p = project(q_hat, q_ref)
    assert float(p @ q_ref) >= -_dot_rounding(p, q_ref)
    p_t = project(torch.as_tensor(q_hat), torch.as_tensor(q_ref))
    assert float(p_t @ torch.as_tensor(q_ref)) >= -_dot_rounding(p_t.numpy(), q_ref)
    np.testing.assert_allclose(p_t.numpy(), p, rtol=1e-12, atol=0)
    # P only rescales and possibly flips q_hat: it stays on q_hat's line (checked after dividing both by their largest
    # entry, so that hypothesis's tiny inputs do not underflow the products).
    if np.any(q_hat != 0):
        u, v = q_hat / np.max(np.abs(q_hat)), p / np.max(np.abs(p))
        np.testing.assert_allclose(np.abs(v @ u), np.linalg.norm(v) * np.linalg.norm(u), rtol=1e-9)


def test_project_flips_antipodal_input_and_keeps_aligned_input():
    q_ref = yaw_quaternion(0.3)
    np.testing.assert_allclose(project(-2.0 * q_ref, q_ref), q_ref, atol=1e-8)
    np.testing.assert_allclose(project(2.0 * q_ref, q_ref), q_ref, atol=1e-8)
    # A zero dot product counts as +1: q_hat is kept as it is, not flipped.
    ortho = np.array([0.0, 1.0, 0.0, 0.0])
    np.testing.assert_allclose(project(ortho, np.array([1.0, 0, 0, 0])), ortho, atol=1e-7)


def test_zero_input_gives_reference_numpy_and_torch():
    q_ref = yaw_quaternion(np.array([0.1, -2.0, 3.0]))  # (3, 4)
    q_hat = np.array([[0.0, 0.0, 0.0, 0.0], [0.5, 0.0, 0.0, 0.0], [-0.0, 0.0, 0.0, 0.0]])
    p = project(q_hat, q_ref)
    np.testing.assert_array_equal(p[0], q_ref[0])
    np.testing.assert_array_equal(p[2], q_ref[2])  # -0.0 == 0: still the zero case
    assert not np.array_equal(p[1], q_ref[1])
    pt = project(torch.as_tensor(q_hat), torch.as_tensor(q_ref))
    assert torch.equal(pt[0], torch.as_tensor(q_ref[0]))
    # A tiny but nonzero input is not the zero case: it keeps its own direction.
    tiny = project(np.array([0.0, 1e-30, 0.0, 0.0]), np.array([1.0, 0, 0, 0]))
    assert tiny[1] > 0 and tiny[0] == 0


# --- numpy and torch, types, broadcasting ----------------------------------------------------------------------------

def test_numpy_and_torch_agree_and_keep_types():
    q_hat = np.random.default_rng(0).normal(size=(7, 4))
    q_ref = yaw_quaternion(0.7)
    p_np = project(q_hat, q_ref)
    p_t = project(torch.as_tensor(q_hat), torch.as_tensor(q_ref))
    assert isinstance(p_np, np.ndarray) and isinstance(p_t, torch.Tensor)
    assert p_t.dtype == torch.float64
    np.testing.assert_allclose(p_t.numpy(), p_np, rtol=1e-12, atol=1e-15)
    # float32 stays float32; a numpy reference is converted to the tensor's dtype.
    p32 = project(torch.as_tensor(q_hat, dtype=torch.float32), q_ref)
    assert p32.dtype == torch.float32
    np.testing.assert_allclose(p32.numpy(), p_np, rtol=1e-5, atol=1e-6)
    assert project(q_hat.astype(np.float32), q_ref.astype(np.float32)).dtype == np.float32
    g_np = geodesic(p_np, q_ref)
    g_t = geodesic(p_t, torch.as_tensor(q_ref))
    assert isinstance(g_np, np.ndarray) and isinstance(g_t, torch.Tensor)
    np.testing.assert_allclose(g_t.numpy(), g_np, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("ref_shape", [(4,), (3, 4), (5, 1, 4), (5, 3, 4)])
def test_batched_broadcasting(ref_shape):
    rng = np.random.default_rng(1)
    q_hat = rng.normal(size=(5, 3, 4))
    q_hat[2, 1] = 0.0
    q_ref = rng.normal(size=ref_shape)
    q_ref /= np.linalg.norm(q_ref, axis=-1, keepdims=True)
    p = project(q_hat, q_ref)
    assert p.shape == (5, 3, 4)
    ref_full = np.broadcast_to(q_ref, (5, 3, 4))
    for i in range(5):
        for j in range(3):  # each row equals the single-quaternion call
            np.testing.assert_allclose(p[i, j], project(q_hat[i, j], ref_full[i, j]), rtol=1e-12)
    pt = project(torch.as_tensor(q_hat), torch.as_tensor(q_ref))
    np.testing.assert_allclose(pt.numpy(), p, rtol=1e-12)
    assert geodesic(p, q_ref).shape == (5, 3)


@pytest.mark.parametrize("bad", [np.zeros(3), np.zeros((2, 5)), np.zeros(()), np.zeros((4, 3))])
def test_bad_shape_raises_and_names_it(bad):
    ok = np.array([1.0, 0, 0, 0])
    with pytest.raises(ValueError, match=re.escape(str(tuple(bad.shape)))):
        project(bad, ok)
    with pytest.raises(ValueError, match="last axis"):
        project(torch.as_tensor(bad), torch.as_tensor(ok))
    with pytest.raises(ValueError, match="q_ref"):
        project(ok, bad)
    with pytest.raises(ValueError, match="q_star"):
        geodesic(ok, bad)
    with pytest.raises(ValueError, match="eps"):
        project(ok, ok, eps=-1.0)


# --- gradients -------------------------------------------------------------------------------------------------------

def test_gradients_finite_at_zero_and_elsewhere():
    q_ref = torch.tensor([0.5, 0.5, 0.5, 0.5], dtype=torch.float64)
    q_hat = torch.tensor([[0.0, 0.0, 0.0, 0.0], [0.3, -0.2, 0.9, 0.1], [-1.0, 0.0, 0.0, 0.0],
                          [0.0, 1e-30, 0.0, 0.0]], dtype=torch.float64, requires_grad=True)
    out = project(q_hat, q_ref)
    weights = torch.arange(1.0, 17.0, dtype=torch.float64).reshape(4, 4)
    (out * weights).sum().backward()
    assert torch.isfinite(q_hat.grad).all()
    assert torch.equal(q_hat.grad[0], torch.zeros(4, dtype=torch.float64))  # the zero branch is constant in q_hat
    assert q_hat.grad[1].abs().sum() > 0 and q_hat.grad[2].abs().sum() > 0
    # The reference receives gradient only through the zero case.
    q_ref_t = q_ref.clone().requires_grad_(True)
    project(q_hat.detach(), q_ref_t).sum().backward()
    assert torch.equal(q_ref_t.grad, torch.ones(4, dtype=torch.float64))


def test_gradient_matches_finite_differences_away_from_zero_and_hyperplane():
    q_ref = torch.tensor([1.0, 0.0, 0.0, 0.0], dtype=torch.float64)
    q_hat = torch.tensor([[0.3, -0.2, 0.9, 0.1], [-0.7, 0.4, 0.1, -0.5]], dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda x: project(x, q_ref), (q_hat,))


# --- the Lemma: local Lipschitzness of unitisation -------------------------------------------------------------------

@SETTINGS
@given(raw_quat, raw_quat, unit_quat)
def test_lipschitz_bound_of_the_lemma_on_one_side_of_the_reference(x, y, q_ref):
    """||P(x) - P(y)|| <= 2 / (rho + eps) ||x - y|| whenever ||x||, ||y|| >= rho.

    The Lemma is about x -> x / (||x|| + eps), without the sign term; on one side of the hyperplane q . q_ref = 0
    the sign is constant and P is that map (up to a global sign), so the bound must hold there. rho is the tightest
    admissible value, min(||x||, ||y||).
    """
    if x @ q_ref < 0:
        x = -x
    if y @ q_ref < 0:
        y = -y
    rho = min(np.linalg.norm(x), np.linalg.norm(y))
    if rho < 1e-6 or x @ q_ref == 0 or y @ q_ref == 0:
        return
    lhs = np.linalg.norm(project(x, q_ref) - project(y, q_ref))
    rhs = 2.0 / (rho + EPS) * np.linalg.norm(x - y)
    assert lhs <= rhs * (1 + 1e-9) + 1e-15


def test_lipschitz_bound_on_a_random_batch_in_torch():
    torch.manual_seed(0)
    q_ref = torch.tensor([1.0, 0.0, 0.0, 0.0], dtype=torch.float64)
    x = torch.randn(20000, 4, dtype=torch.float64)
    y = x + torch.randn(20000, 4, dtype=torch.float64) * torch.logspace(-6, 0, 20000, dtype=torch.float64)[:, None]
    x[:, 0], y[:, 0] = x[:, 0].abs() + 1e-3, y[:, 0].abs() + 1e-3  # same side of the hyperplane
    rho = torch.minimum(x.norm(dim=-1), y.norm(dim=-1))
    lhs = (project(x, q_ref) - project(y, q_ref)).norm(dim=-1)
    ratio = lhs / ((x - y).norm(dim=-1) * 2.0 / (rho + EPS))
    assert ratio.max() <= 1.0 + 1e-9
    assert ratio.max() > 0.4  # and the bound is not vacuous: some pairs come within a factor ~2 of it


def test_the_sign_term_breaks_continuity_across_the_hyperplane():
    """The Lemma does not extend to the full P: straddling q_hat . q_ref = 0, P jumps by ~2 for an arbitrarily small
    step. That is the price of sign continuity in time (no 180-degree flips against q_ref); the bound holds only
    where the sign is constant."""
    q_ref = np.array([1.0, 0.0, 0.0, 0.0])
    u = np.array([0.0, 0.6, 0.8, 0.0])  # a unit vector on the hyperplane
    for delta in (1e-3, 1e-6, 1e-9):
        x, y = u + delta * q_ref, u - delta * q_ref
        jump = np.linalg.norm(project(x, q_ref) - project(y, q_ref))
        assert jump == pytest.approx(2.0, abs=1e-2)  # P(x) ~ u, P(y) ~ -u
        rho = min(np.linalg.norm(x), np.linalg.norm(y))
        assert jump > 2.0 / (rho + EPS) * np.linalg.norm(x - y) * 100  # the Lemma's bound fails badly
    # Without the sign term (x / (||x|| + eps)) the same step moves the output by only ~2 delta.
    x, y = u + 1e-6 * q_ref, u - 1e-6 * q_ref
    plain = np.linalg.norm(x / (np.linalg.norm(x) + EPS) - y / (np.linalg.norm(y) + EPS))
    assert plain < 3e-6


# --- d_geo -----------------------------------------------------------------------------------------------------------

@SETTINGS
@given(unit_quat, unit_quat)
def test_geodesic_bounded_by_pi_times_euclidean(q, q_star):
    d = geodesic(q, q_star)
    assert 0.0 <= d <= math.pi
    assert d <= math.pi * np.linalg.norm(q - q_star) + 1e-7
    # And by the closer of the two representatives too (the bound holds for +-q alike).
    assert d <= math.pi * min(np.linalg.norm(q - q_star), np.linalg.norm(q + q_star)) + 1e-7


@SETTINGS
@given(unit_quat, unit_quat)
def test_geodesic_is_sign_invariant_and_symmetric(q, q_star):
    d = geodesic(q, q_star)
    assert geodesic(-q, q_star) == d
    assert geodesic(q, -q_star) == d
    assert geodesic(-q, -q_star) == d
    assert geodesic(q_star, q) == d


@SETTINGS
@given(unit_quat)
def test_geodesic_to_itself_is_zero(q):
    assert geodesic(q, q) < 1e-7  # arccos near 1 resolves only ~4e-8 rad in float64
    assert geodesic(q, -q) < 1e-7


def test_geodesic_known_values():
    identity = np.array([1.0, 0.0, 0.0, 0.0])
    assert geodesic(identity, identity) == 0.0
    assert geodesic(yaw_quaternion(math.pi / 2), identity) == pytest.approx(math.pi / 2, abs=1e-12)
    assert geodesic(yaw_quaternion(math.pi), identity) == pytest.approx(math.pi, abs=1e-7)
    # 90 degrees about x: (cos 45, sin 45, 0, 0); and the 360-degree rotation (-1, 0, 0, 0) is the identity.
    assert geodesic(np.array([math.sqrt(0.5), math.sqrt(0.5), 0, 0]), identity) == pytest.approx(math.pi / 2)
    assert geodesic(-identity, identity) == 0.0
    # Slightly non-unit input stays in arccos's domain instead of giving NaN.
    assert geodesic(1.0000001 * identity, identity) == 0.0
    assert torch.isfinite(geodesic(torch.tensor([1.0 + 1e-6, 0, 0, 0]), torch.tensor([1.0, 0, 0, 0])))


def test_yaw_quaternion_geodesic_equals_the_yaw():
    yaws = np.linspace(-math.pi, math.pi, 37)
    q = yaw_quaternion(yaws)
    assert q.shape == (37, 4)
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0)
    np.testing.assert_allclose(geodesic(q, np.array([1.0, 0, 0, 0])), np.abs(yaws), atol=1e-7)
    # Relative yaw between two yaw rotations.
    np.testing.assert_allclose(geodesic(yaw_quaternion(0.4), yaw_quaternion(-0.3)), 0.7, atol=1e-12)
    qt = yaw_quaternion(torch.tensor(yaws))
    assert isinstance(qt, torch.Tensor)
    np.testing.assert_allclose(qt.numpy(), q, atol=1e-15)
