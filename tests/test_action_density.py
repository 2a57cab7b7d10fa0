"""Manifold action density against autograd Jacobians and Monte Carlo estimates."""

from __future__ import annotations

import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from jose_gym.math import action_density
from jose_gym.math.action_density import (
    linear_manifold_log_prob,
    log_det_gram,
    manifold_pre_activation,
    squashed_manifold_action,
    squashed_manifold_log_prob,
)
from jose_gym.math.grassmann import orthonormal_basis

F64 = torch.float64
SEEDS = st.integers(min_value=0, max_value=2**31 - 1)


@settings(max_examples=40, deadline=None)
@given(seed=SEEDS, m=st.integers(2, 8), data=st.data())
def test_squashed_log_prob_matches_autograd_jacobian(seed, m, data):
    k = data.draw(st.integers(1, m))
    gen = torch.Generator().manual_seed(seed)
    precoder = torch.randn(m, k, generator=gen, dtype=F64) * 0.7
    z = torch.randn(k, generator=gen, dtype=F64)
    jac = torch.autograd.functional.jacobian(lambda v: squashed_manifold_action(v, precoder), z)
    reference = -0.5 * torch.logdet(jac.T @ jac)
    u = manifold_pre_activation(z, precoder)
    got = squashed_manifold_log_prob(torch.tensor(0.0, dtype=F64), precoder, u, jitter=0.0)
    assert torch.isclose(got, reference, atol=1e-9)
    jac_lin = torch.autograd.functional.jacobian(lambda v: precoder @ v, z)
    got_lin = linear_manifold_log_prob(torch.tensor(0.0, dtype=F64), precoder)
    assert torch.isclose(got_lin, -0.5 * torch.logdet(jac_lin.T @ jac_lin), atol=1e-9)


def test_batched_shapes_and_float32_path():
    gen = torch.Generator().manual_seed(0)
    precoder = torch.randn(5, 7, 3, generator=gen)
    z = torch.randn(5, 3, generator=gen)
    log_pz = torch.distributions.Normal(0.0, 1.0).log_prob(z).sum(-1)
    u = manifold_pre_activation(z, precoder)
    got = squashed_manifold_log_prob(log_pz, precoder, u)
    assert got.shape == (5,) and got.dtype == torch.float32
    ref = squashed_manifold_log_prob(log_pz.double(), precoder.double(), u.double())
    assert torch.allclose(got.double(), ref, atol=1e-5)
    singles = torch.stack(
        [squashed_manifold_log_prob(log_pz[i], precoder[i], u[i]) for i in range(5)]
    )
    assert torch.allclose(singles, got)


def test_linear_density_equals_gaussian_density_in_manifold_coordinates():
    """a = theta z with z ~ N(0, I): in an orthonormal chart of range(theta) the coordinates are
    Gaussian with covariance B^T theta theta^T B, an independent formula for the density."""
    gen = torch.Generator().manual_seed(3)
    precoder = torch.randn(6, 3, generator=gen, dtype=F64)
    chart = orthonormal_basis(precoder)
    coords = torch.distributions.MultivariateNormal(
        torch.zeros(3, dtype=F64), covariance_matrix=chart.T @ precoder @ precoder.T @ chart
    )
    z = torch.randn(50, 3, generator=gen, dtype=F64)
    actions = z @ precoder.T
    log_pz = torch.distributions.Normal(0.0, 1.0).log_prob(z).sum(-1)
    got = linear_manifold_log_prob(log_pz, precoder.expand(50, 6, 3))
    assert torch.allclose(got, coords.log_prob(actions @ chart), atol=1e-10)


def triangle_area(p: torch.Tensor, q: torch.Tensor, r: torch.Tensor) -> torch.Tensor:
    u, v = q - p, r - p
    return 0.5 * torch.sqrt((u * u).sum(-1) * (v * v).sum(-1) - (u * v).sum(-1) ** 2)


def test_squashed_density_matches_monte_carlo_mass_over_mesh_area():
    """Estimate the density of a = tanh(theta z) on its curved 2-d manifold in R^4 as
    (Monte-Carlo fraction of samples whose z falls in a small cell) / (area of the cell's image,
    from a fine triangle mesh in action space). Neither uses the Jacobian."""
    gen = torch.Generator().manual_seed(11)
    precoder = torch.tensor([[0.9, 0.2], [-0.4, 1.1], [0.6, 0.5], [0.3, -0.8]], dtype=F64)
    n_samples = 4_000_000
    z = torch.randn(n_samples, 2, generator=gen, dtype=F64)
    width = 0.2
    for centre in ([0.0, 0.0], [0.8, -0.5], [-1.0, 1.2]):
        c = torch.tensor(centre, dtype=F64)
        inside = ((z - c).abs() < width / 2).all(-1).double().mean()
        grid = torch.linspace(-width / 2, width / 2, 41, dtype=F64)
        gz = torch.stack(torch.meshgrid(grid, grid, indexing="ij"), -1) + c
        ga = squashed_manifold_action(gz, precoder)
        area = (
            triangle_area(ga[:-1, :-1], ga[1:, :-1], ga[1:, 1:]).sum()
            + triangle_area(ga[:-1, :-1], ga[:-1, 1:], ga[1:, 1:]).sum()
        )
        estimate = math.log(inside / area)
        log_pz = torch.distributions.Normal(0.0, 1.0).log_prob(c).sum()
        density = squashed_manifold_log_prob(
            log_pz, precoder, manifold_pre_activation(c, precoder), jitter=0.0
        )
        # Cell averaging and Monte-Carlo noise (about 0.3 % relative here) bound the agreement.
        assert density.item() == pytest.approx(estimate, abs=0.02)


def test_saturation_is_floored_by_jitter_not_infinite():
    precoder = torch.eye(3, dtype=F64)[:, :2]
    u = torch.tensor([400.0, -400.0, 0.0], dtype=F64)  # sech^2 underflows to 0
    got = squashed_manifold_log_prob(torch.tensor(0.0, dtype=F64), precoder, u, jitter=1e-6)
    assert torch.isfinite(got)
    assert got.item() == pytest.approx(-0.5 * 2 * math.log(1e-6))


def test_failed_factorisation_falls_back_to_clamped_eigenvalues():
    bad = torch.full((2, 3, 2), float("nan"), dtype=F64)
    bad[1] = torch.eye(3, dtype=F64)[:, :2]
    got = log_det_gram(bad, jitter=1e-6)
    assert torch.isfinite(got).all()
    assert got[1].item() == pytest.approx(2 * math.log(1 + 1e-6))


def test_bad_inputs_name_the_problem():
    with pytest.raises(ValueError, match="columns"):
        manifold_pre_activation(torch.ones(3), torch.ones(4, 2))
    with pytest.raises(ValueError, match="k <= m"):
        log_det_gram(torch.ones(2, 3))
    with pytest.raises(ValueError, match="non-negative"):
        log_det_gram(torch.ones(3, 2), jitter=-1.0)
    with pytest.raises(ValueError, match="rows"):
        squashed_manifold_log_prob(torch.tensor(0.0), torch.ones(4, 2), torch.ones(3))


def test_saturated_pre_activations_keep_a_finite_log_density_and_gradient():
    # 1/cosh(u)^2 overflows beyond |u| = 710 and its gradient is then 0 * inf = nan: a JoSEPi
    # actor whose latent mean drifts far out once turned every network to NaN this way.
    theta = torch.tensor([[1.0, 0.0], [0.0, 1.0], [0.6, 0.8]], dtype=torch.float64)
    z = torch.tensor([800.0, -2000.0], dtype=torch.float64, requires_grad=True)
    log_pz = -0.5 * (z**2).sum()
    u = manifold_pre_activation(z, theta)
    log_prob = squashed_manifold_log_prob(log_pz, theta, u)
    log_prob.backward()
    assert torch.isfinite(log_prob) and torch.isfinite(z.grad).all()
    # where nothing saturates, the stable form equals 1 - tanh^2
    u = torch.linspace(-20, 20, 101, dtype=torch.float64)
    torch.testing.assert_close(action_density._sech_squared(u), 1 - torch.tanh(u) ** 2)


def _autograd_reference(log_pz, precoder, pre_activation, jitter):
    """The squashed log-density written out for autograd: no closed-form backward."""
    sech_sq = action_density._sech_squared(pre_activation.to(F64))
    jacobian = sech_sq.unsqueeze(-1) * precoder.to(F64)
    return log_pz.to(F64) - 0.5 * log_det_gram(jacobian, jitter)


@settings(max_examples=40, deadline=None)
@given(seed=SEEDS, m=st.integers(2, 9), batch=st.integers(1, 4), data=st.data())
def test_squashed_log_prob_gradient_equals_autograds(seed, m, batch, data):
    """The closed-form backward pass against autograd through the Cholesky factorisation, for
    the latent, the precoder and the pre-activation, with saturated muscles among them."""
    k = data.draw(st.integers(1, m))
    jitter = data.draw(st.sampled_from([0.0, 1e-6, 1e-2]))
    gen = torch.Generator().manual_seed(seed)
    precoder = (torch.randn(batch, m, k, generator=gen, dtype=F64) * 0.7).requires_grad_()
    z = (torch.randn(batch, k, generator=gen, dtype=F64) * 2.0).requires_grad_()
    log_pz = torch.randn(batch, generator=gen, dtype=F64)

    def grads(density):
        u = manifold_pre_activation(z, precoder)
        return torch.autograd.grad(density(log_pz, precoder, u, jitter).sum(), (z, precoder))

    ours = grads(squashed_manifold_log_prob)
    theirs = grads(_autograd_reference)
    # both are exact up to rounding amplified by the Gram matrix's condition number (saturated
    # muscles and no jitter make it large): compare each row to that precision
    with torch.no_grad():
        u = manifold_pre_activation(z, precoder)
        jacobian = action_density._sech_squared(u).unsqueeze(-1) * precoder
        gram = jacobian.mT @ jacobian + jitter * torch.eye(k, dtype=F64)
        tolerance = 1e-12 * torch.linalg.cond(gram).clamp_min(1.0)
    for got, want in zip(ours, theirs, strict=True):
        error = (got - want).flatten(1).abs().amax(1) / want.flatten(1).abs().amax(1).clamp_min(1)
        assert (error <= tolerance).all(), (error, tolerance)


def test_squashed_log_prob_closed_form_gradient_passes_gradcheck():
    gen = torch.Generator().manual_seed(3)
    precoder = torch.randn(2, 6, 3, generator=gen, dtype=F64).requires_grad_()
    u = torch.randn(2, 6, generator=gen, dtype=F64).requires_grad_()
    log_pz = torch.zeros(2, dtype=F64)
    for shared in (precoder, precoder[0].detach().requires_grad_()):  # batched and broadcast
        assert torch.autograd.gradcheck(
            lambda p, v: squashed_manifold_log_prob(log_pz, p, v, 1e-6), (shared, u)
        )


def test_squashed_log_prob_value_is_the_log_det_gram_path_bitwise():
    gen = torch.Generator().manual_seed(4)
    precoder = torch.randn(256, 39, 15, generator=gen)
    u = torch.randn(256, 39, generator=gen) * 3.0
    log_pz = torch.randn(256, generator=gen)
    sech_sq = action_density._sech_squared(u.to(F64))
    direct = log_pz.to(F64) - 0.5 * log_det_gram(sech_sq.unsqueeze(-1) * precoder.to(F64))
    assert torch.equal(squashed_manifold_log_prob(log_pz, precoder, u), direct.float())


def test_squashed_log_prob_of_a_non_finite_jacobian_takes_the_eigenvalue_path():
    precoder = torch.eye(3, 2, dtype=F64).repeat(2, 1, 1)
    precoder[1, 0, 0] = math.nan
    u = torch.zeros(2, 3, dtype=F64, requires_grad=True)
    got = squashed_manifold_log_prob(torch.zeros(2, dtype=F64), precoder, u)
    assert float(got[0].detach()) == pytest.approx(-0.5 * math.log((1.0 + 1e-6) ** 2))
    got[0].backward()  # the finite row still has a gradient
    assert torch.isfinite(u.grad[0]).all()
