"""The precoder guard: one test of a healthy manifold basis, and what replaces a sick one.

A diverged or untrained dynamics model can give a precoder with non-finite entries or with
columns that have collapsed onto each other (rank loss); a latent action sent through it would
be NaN, or would lose dimensions without a word. Every path that acts on the manifold (the
wrappers in numpy, JoSEPi in torch) uses the same test, :func:`precoder_is_healthy` and its
batched torch view :func:`healthy_precoders`, and the same replacement,
:func:`fallback_basis`; the wrappers' :class:`PrecoderGuard` prefers an env's last healthy
precoder (nearer the manifold than a random basis), which replay batches do not have.

Example:
    >>> guard = PrecoderGuard(1, action_dim=3, latent_dim=2, seed=0)
    >>> sick = np.full((1, 3, 2), np.nan, np.float32)
    >>> bool(np.isfinite(guard(sick)).all()), guard.fallbacks
    (True, 1)
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.linalg import lapack

__all__ = [
    "RANK_COLLAPSE_TOL",
    "PrecoderGuard",
    "fallback_basis",
    "healthy_precoders",
    "precoder_is_healthy",
    "precoders_are_healthy",
]

RANK_COLLAPSE_TOL = 1e-6
"""A precoder counts as collapsed when a column's squared distance from the span of the
columns before it (a squared diagonal entry of the Cholesky factor of the Gram matrix, the
columns having unit norm) falls below this value."""


def precoder_is_healthy(precoder: np.ndarray, tol: float = RANK_COLLAPSE_TOL) -> bool:
    """Whether a precoder with unit-norm columns is finite and of full column rank.

    Runs once per env step, so it calls LAPACK's Cholesky directly (a few microseconds,
    against tens for ``numpy.linalg``); a non-finite entry makes the factor non-finite and
    the test false.

    Example:
        >>> precoder_is_healthy(np.eye(3, dtype=np.float32)[:, :2])
        True
        >>> precoder_is_healthy(np.ones((3, 2), dtype=np.float32))
        False
    """
    gram = precoder.T @ precoder
    factor, info = (
        lapack.spotrf(gram, lower=1, clean=0)
        if gram.dtype == np.float32
        else (lapack.dpotrf(gram, lower=1, clean=0))
    )
    return info == 0 and bool(factor.diagonal().min() ** 2 > tol)


def precoders_are_healthy(precoders: np.ndarray, tol: float = RANK_COLLAPSE_TOL) -> np.ndarray:
    """:func:`precoder_is_healthy` for a numpy batch ``(batch, m, k)``: a bool mask ``(batch,)``.

    For the vector path's one precoder per sub-env: one stacked Gram product and one batched
    Cholesky (numpy's, LAPACK's ``potrf`` as above) instead of a Python loop over the batch.
    Non-finite Gram matrices are swapped for the identity before the factorisation and marked
    unhealthy; should the factorisation still fail on one of them (numpy raises for the whole
    batch), the batch is tested precoder by precoder.

    Example:
        >>> batch = np.stack([np.eye(3, dtype=np.float32)[:, :2], np.ones((3, 2), np.float32)])
        >>> precoders_are_healthy(batch).tolist()
        [True, False]
    """
    with np.errstate(over="ignore", invalid="ignore"):
        gram = precoders.transpose(0, 2, 1) @ precoders
    finite = np.isfinite(gram).all(axis=(1, 2))
    gram[~finite] = np.eye(gram.shape[-1], dtype=gram.dtype)
    try:
        factor = np.linalg.cholesky(gram)
    except np.linalg.LinAlgError:
        return np.array([precoder_is_healthy(theta, tol) for theta in precoders], bool)
    return finite & (np.diagonal(factor, axis1=1, axis2=2).min(axis=1) ** 2 > tol)


def healthy_precoders(precoders: torch.Tensor, tol: float = RANK_COLLAPSE_TOL) -> torch.Tensor:
    """:func:`precoder_is_healthy` for a torch batch ``(..., m, k)``: a bool mask ``(...)``.

    The same test (finite, and every squared Cholesky diagonal of the Gram matrix above
    ``tol``), batched for JoSEPi's replay batches; it agrees with the numpy test entry by
    entry (checked in the tests). The Gram matrix is formed and factorised in float64.

    It runs twice in every JoSEPi gradient step, so it reads the batch once: finiteness is
    read off the Gram matrices, whose entries are all finite exactly when the precoder's are
    (a non-finite entry reaches its column's diagonal; a float32 precoder cannot overflow a
    float64 Gram matrix; one that does is sick anyway), and only the non-finite ``k x k``
    Gram matrices are swapped for the identity before the factorisation. Testing the
    ``(batch, m, k)`` precoders entry by entry and masking them with ``torch.where`` took
    2.5 ms of a 62 ms round on PenTwirl's replay batches.

    Example:
        >>> batch = torch.stack([torch.eye(3)[:, :2], torch.ones(3, 2)])
        >>> healthy_precoders(batch).tolist()
        [True, False]
    """
    theta = precoders.detach().to(torch.float64)
    gram = theta.mT @ theta
    finite = torch.isfinite(gram.sum((-2, -1)))  # NaN or inf in any entry: NaN or inf here
    if not bool(finite.all()):
        eye = torch.eye(gram.shape[-1], dtype=gram.dtype, device=gram.device)
        gram = torch.where(finite[..., None, None], gram, eye)
    factor, info = torch.linalg.cholesky_ex(gram)
    diagonal = torch.diagonal(factor, dim1=-2, dim2=-1)
    return finite & (info == 0) & (diagonal.square().amin(-1) > tol)


def fallback_basis(action_dim: int, latent_dim: int, seed: int | None) -> np.ndarray:
    """The fixed random orthonormal basis ``(m, k)`` a guard falls back to, drawn from ``seed``.

    Example:
        >>> basis = fallback_basis(5, 2, seed=0)
        >>> bool(np.allclose(basis.T @ basis, np.eye(2), atol=1e-6))
        True
    """
    draws = np.random.default_rng(seed).normal(size=(action_dim, latent_dim))
    return np.linalg.qr(draws)[0].astype(np.float32)


class PrecoderGuard:
    """Replace non-finite or rank-collapsed precoders by a fallback, and count it.

    The fallback of each of ``batch`` envs is its last healthy precoder; before the first one,
    :func:`fallback_basis` of ``seed``. (JoSEPi guards replay batches, whose rows have no
    "last" precoder, with the same test and the same basis: :func:`healthy_precoders`.)

    Args:
        batch: Number of envs guarded (1 for a single env).
        action_dim: Rows ``m`` of the precoders.
        latent_dim: Columns ``k``.
        seed: Seed of the initial fallback basis.

    Attributes:
        fallbacks: Number of precoders replaced so far.

    Example:
        >>> guard = PrecoderGuard(1, action_dim=3, latent_dim=2, seed=0)
        >>> bad = np.full((1, 3, 2), np.nan, np.float32)
        >>> bool(np.isfinite(guard(bad)).all()), guard.fallbacks
        (True, 1)
    """

    def __init__(self, batch: int, *, action_dim: int, latent_dim: int, seed: int | None) -> None:
        basis = fallback_basis(action_dim, latent_dim, seed)
        self._last = np.repeat(basis[None], batch, axis=0)
        self.fallbacks = 0

    def __call__(self, precoders: np.ndarray) -> np.ndarray:
        """Guard precoders ``(batch, m, k)``; returns them with bad ones replaced."""
        # One env, at every step: a healthy precoder builds no mask arrays (with the method
        # diagonal() above, not np.diagonal: 14 -> 11 us a call on PenTwirl's 39 x 15).
        if len(precoders) == 1:
            if precoder_is_healthy(precoders[0]):
                self._last[...] = precoders
                return precoders
            healthy = np.zeros(1, bool)
        else:
            healthy = precoders_are_healthy(precoders)
        if healthy.all():
            self._last[...] = precoders
            return precoders
        sick = ~healthy
        self._last[healthy] = precoders[healthy]
        precoders[sick] = self._last[sick]
        self.fallbacks += int(sick.sum())
        return precoders
