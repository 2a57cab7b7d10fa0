"""Action density on a state-dependent manifold (paper, appendix E-A).

A latent action ``z`` with density ``pi_z`` is pushed through an injective map ``g(z)`` onto a
k-dimensional manifold in the m-dimensional action space. Its density with respect to the
k-dimensional area on the manifold is

``log pi_a(a) = log pi_z(z) - 1/2 logdet(J^T J)``,  ``J = dg/dz``  (m x k).

Two maps are supported: the linear map ``a = theta z`` (``J = theta``) and the squashed map
JoSEPi uses, ``a = tanh(theta z)`` (``J = diag(1 - a^2) theta``).

Numerics: the Gram matrix ``J^T J`` is formed and factorised in float64 whatever the input
dtype; ``jitter * I`` is added before a Cholesky factorisation (default 1e-6, the value the
official implementation uses on MyoHand), which floors each eigenvalue of the Gram matrix at
``jitter`` and so bounds the log-determinant below by ``k log(jitter)`` where ``tanh``
saturates. If the factorisation still fails (a non-finite Jacobian), the log-determinant is
computed from eigenvalues clamped at ``jitter``. ``1 - a^2`` is computed from the
pre-activation ``u = theta z`` as ``sech(u)^2 = 4 t / (1 + t)^2`` with ``t = exp(-2|u|)``,
never from the rounded ``a``: finite, with a finite gradient, for any ``u`` (``1 / cosh(u)^2``
has a ``0 * inf`` gradient beyond ``|u| = 710``, which once turned a long JoSEPi run's
networks to NaN). Results are cast back to the dtype of ``log_prob_z``. The squashed
density's gradient is taken in closed form from the forward's Cholesky factor
(``_SquashedLogDet``), not by autograd through the factorisation: the same value, a gradient
equal to float64 rounding, and less than half the time in JoSEPi's actor update.

Example:
    >>> import torch
    >>> theta = torch.eye(3)[:, :2]
    >>> z = torch.zeros(2)
    >>> log_pz = torch.distributions.Normal(0.0, 1.0).log_prob(z).sum()
    >>> u = manifold_pre_activation(z, theta)
    >>> float(squashed_manifold_log_prob(log_pz, theta, u, jitter=0.0) - log_pz)
    0.0
"""

from __future__ import annotations

import torch
from torch import Tensor

__all__ = [
    "DEFAULT_JITTER",
    "linear_manifold_log_prob",
    "log_det_gram",
    "manifold_pre_activation",
    "squashed_manifold_action",
    "squashed_manifold_log_prob",
]

DEFAULT_JITTER = 1e-6
"""Jitter added to the diagonal of ``J^T J`` before factorisation (official MyoHand value)."""


def log_det_gram(jacobian: Tensor, jitter: float = DEFAULT_JITTER) -> Tensor:
    """``logdet(J^T J + jitter I)`` in float64, batched.

    Args:
        jacobian: ``J`` with shape ``(..., m, k)``, ``k <= m``.
        jitter: Non-negative value added to the diagonal of the Gram matrix.

    Returns:
        Float64 tensor of shape ``(...)``.

    Example:
        >>> float(log_det_gram(2.0 * torch.eye(2), jitter=0.0))  # log det(4 I) = 2 log 4
        2.772588722239781
    """
    if jitter < 0:
        raise ValueError(f"jitter must be non-negative, got {jitter}")
    if jacobian.ndim < 2 or jacobian.shape[-1] > jacobian.shape[-2]:
        raise ValueError(
            f"jacobian must have shape (..., m, k) with k <= m, got {tuple(jacobian.shape)}"
        )
    j64 = jacobian.to(torch.float64)
    k = j64.shape[-1]
    gram = j64.mT @ j64 + jitter * torch.eye(k, dtype=torch.float64, device=j64.device)
    chol, info = torch.linalg.cholesky_ex(gram)
    logdet = 2.0 * torch.log(torch.diagonal(chol, dim1=-2, dim2=-1)).sum(-1)
    failed = info != 0
    if bool(failed.any()):
        floor = max(jitter, torch.finfo(torch.float64).tiny)
        eig = torch.linalg.eigvalsh(torch.nan_to_num(gram[failed])).clamp_min(floor)
        logdet = logdet.clone()
        logdet[failed] = torch.log(eig).sum(-1)
    return logdet


def _sech_squared(u: Tensor) -> Tensor:
    """``sech(u)^2 = 1 - tanh(u)^2`` as ``4 t / (1 + t)^2``, ``t = exp(-2|u|)``.

    Exact where ``1 - tanh^2`` would round to 0, and with a finite gradient for any ``u``
    (``1 / cosh(u)^2`` overflows for ``|u| > 710`` and its gradient becomes ``0 * inf``).
    """
    t = torch.exp(-2.0 * u.abs())
    return 4.0 * t / (1.0 + t).square()


def manifold_pre_activation(z: Tensor, precoder: Tensor) -> Tensor:
    """``u = theta z``, batched: ``z`` is ``(..., k)``, ``precoder`` is ``(..., m, k)``.

    Example:
        >>> manifold_pre_activation(torch.ones(2), torch.ones(3, 2))
        tensor([2., 2., 2.])
    """
    if precoder.shape[-1] != z.shape[-1]:
        raise ValueError(
            f"latent z has {z.shape[-1]} entries but the precoder has {precoder.shape[-1]} "
            "columns; the precoder is (..., n_actions, k) and z is (..., k)"
        )
    return (precoder @ z.unsqueeze(-1)).squeeze(-1)


def squashed_manifold_action(z: Tensor, precoder: Tensor) -> Tensor:
    """The squashed manifold map ``a = tanh(theta z)``, in ``(-1, 1)^m``.

    Example:
        >>> squashed_manifold_action(torch.zeros(2), torch.ones(3, 2))
        tensor([0., 0., 0.])
    """
    return torch.tanh(manifold_pre_activation(z, precoder))


def squashed_manifold_log_prob(
    log_prob_z: Tensor, precoder: Tensor, pre_activation: Tensor, jitter: float = DEFAULT_JITTER
) -> Tensor:
    """Density of ``a = tanh(theta z)`` on its manifold.

    Args:
        log_prob_z: ``log pi_z(z)``, shape ``(...)``.
        precoder: ``theta``, shape ``(..., m, k)``.
        pre_activation: ``u = theta z`` (from :func:`manifold_pre_activation`), shape ``(..., m)``.
        jitter: See the module docstring.

    Returns:
        ``log pi_a(a)``, shape ``(...)``, dtype of ``log_prob_z``.

    Example:
        >>> theta = torch.tensor([[1.0], [0.0]])
        >>> float(squashed_manifold_log_prob(torch.tensor(0.0), theta, torch.zeros(2), 0.0))
        0.0
    """
    if pre_activation.shape[-1] != precoder.shape[-2]:
        raise ValueError(
            f"pre_activation has {pre_activation.shape[-1]} entries but the precoder has "
            f"{precoder.shape[-2]} rows (actions)"
        )
    if jitter < 0:
        raise ValueError(f"jitter must be non-negative, got {jitter}")
    sech_sq = _sech_squared(pre_activation.to(torch.float64))
    theta = precoder.to(torch.float64)
    log_det, info = _SquashedLogDet.apply(sech_sq, theta, jitter)
    if bool((info != 0).any()):  # a non-finite Jacobian: the eigenvalue path of log_det_gram
        log_det = log_det_gram(sech_sq.unsqueeze(-1) * theta, jitter)
    return (log_prob_z.to(torch.float64) - 0.5 * log_det).to(log_prob_z.dtype)


class _SquashedLogDet(torch.autograd.Function):
    """``logdet(J^T J + jitter I)`` for ``J = diag(w) theta``, with its gradient in closed form.

    The forward pass is :func:`log_det_gram`'s, operation for operation (the same value). The
    backward pass uses ``d logdet / dJ = 2 J G^-1`` with ``G = J^T J + jitter I``, so that
    ``d logdet / dw_m = 2 w_m (theta G^-1 theta^T)_mm = 2 w_m |L^-1 theta_m|^2`` (``L`` the
    forward's Cholesky factor): one batched triangular solve, instead of autograd's way back
    through the factorisation, the Gram product and the broadcast. In JoSEPi's actor update
    (batch 256, ``m = 39``, ``k = 15``) the log-density's forward and backward passes took
    8 ms of a 57 ms round autograd's way. Equal to autograd's gradient to float64 rounding
    (``tests/test_action_density.py``). A failed factorisation is reported in ``info`` (not
    differentiable); the caller then takes the eigenvalue path.
    """

    @staticmethod
    def forward(ctx, weights: Tensor, theta: Tensor, jitter: float) -> tuple[Tensor, Tensor]:
        jacobian = weights.unsqueeze(-1) * theta
        k = theta.shape[-1]
        eye = torch.eye(k, dtype=theta.dtype, device=theta.device)
        chol, info = torch.linalg.cholesky_ex(jacobian.mT @ jacobian + jitter * eye)
        log_det = 2.0 * torch.log(torch.diagonal(chol, dim1=-2, dim2=-1)).sum(-1)
        ctx.save_for_backward(weights, theta, chol)
        ctx.mark_non_differentiable(info)
        return log_det, info

    @staticmethod
    def backward(ctx, grad_log_det: Tensor, _grad_info: Tensor) -> tuple[Tensor | None, ...]:
        weights, theta, chol = ctx.saved_tensors
        scale = 2.0 * grad_log_det.unsqueeze(-1)
        grad_weights = grad_theta = None
        if ctx.needs_input_grad[0]:  # |L^-1 theta_m|^2 = (theta G^-1 theta^T)_mm
            whitened = torch.linalg.solve_triangular(chol, theta.mT, upper=False)
            grad_weights = scale * weights * whitened.square().sum(-2)
        if ctx.needs_input_grad[1]:  # dtheta = w dJ = 2 w^2 theta G^-1
            solved = torch.cholesky_solve(theta.mT, chol).mT
            grad_theta = (scale * weights.square()).unsqueeze(-1) * solved
        return grad_weights, grad_theta, None


def linear_manifold_log_prob(log_prob_z: Tensor, precoder: Tensor, jitter: float = 0.0) -> Tensor:
    """Density of ``a = theta z`` on ``range(theta)``: ``log pi_z - 1/2 logdet(theta^T theta)``.

    Example:
        >>> round(float(linear_manifold_log_prob(torch.tensor(0.0), 2.0 * torch.eye(3)[:, :1])), 4)
        -0.6931
    """
    return (log_prob_z.to(torch.float64) - 0.5 * log_det_gram(precoder, jitter)).to(
        log_prob_z.dtype
    )
