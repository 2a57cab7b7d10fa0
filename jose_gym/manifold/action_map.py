"""Latent actions on the manifold to inner env actions, and to the model's unit coordinates.

The dynamics model and the precoder work in *unit* action coordinates: the layout's actuator
commands rescaled from the inner action bounds to ``[-1, 1]`` (for MyoSuite, whose actions are
already in ``[-1, 1]``, the two coincide). A latent ``z`` in ``[-1, 1]^k`` maps to

``u = tanh(latent_scale * theta(s) z)``  (unit action, the squashed map JoSEPi uses),

and ``u`` to the inner action by the affine map of the bounds. ``latent_scale`` defaults to
``sqrt(3 m / k)``: for ``z`` uniform in the box and unit-norm precoder columns, the
pre-activations then have unit root-mean-square, so the manifold reaches strong but not
saturated muscle patterns. Actuators outside the layout are held at the middle of their bounds.

Example:
    >>> import numpy as np
    >>> amap = LatentActionMap(np.zeros(3), np.ones(3), actuator_ids=[0, 1, 2], latent_dim=1)
    >>> theta = np.array([[1.0], [0.0], [-1.0]], dtype=np.float32)
    >>> inner, unit = amap.to_inner(np.zeros(1, np.float32), theta)
    >>> inner.tolist()
    [0.5, 0.5, 0.5]
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch
from scipy.linalg import lapack

__all__ = [
    "RANK_COLLAPSE_TOL",
    "LatentActionMap",
    "PrecoderGuard",
    "fallback_basis",
    "healthy_precoders",
    "precoder_is_healthy",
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
    return info == 0 and bool(np.diagonal(factor).min() ** 2 > tol)


def healthy_precoders(precoders: torch.Tensor, tol: float = RANK_COLLAPSE_TOL) -> torch.Tensor:
    """:func:`precoder_is_healthy` for a torch batch ``(..., m, k)``: a bool mask ``(...)``.

    The same test (finite, and every squared Cholesky diagonal of the Gram matrix above
    ``tol``), batched for JoSEPi's replay batches; it agrees with the numpy test entry by
    entry (checked in the tests). The Gram matrix is factorised in float64.

    Example:
        >>> batch = torch.stack([torch.eye(3)[:, :2], torch.ones(3, 2)])
        >>> healthy_precoders(batch).tolist()
        [True, False]
    """
    theta = precoders.detach().to(torch.float64)
    finite = torch.isfinite(theta).flatten(-2).all(-1)
    theta = torch.where(finite[..., None, None], theta, torch.zeros_like(theta))
    factor, info = torch.linalg.cholesky_ex(theta.mT @ theta)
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
        for i, precoder in enumerate(precoders):
            if precoder_is_healthy(precoder):
                self._last[i] = precoder
            else:
                precoders[i] = self._last[i]
                self.fallbacks += 1
        return precoders


class LatentActionMap:
    """The affine and squashing maps between latent, unit and inner actions.

    Args:
        low: Lower bounds of the inner action space.
        high: Upper bounds of the inner action space.
        actuator_ids: Indices of the inner action that the manifold drives (the layout's).
        latent_dim: Size ``k`` of the latent action.
        latent_scale: Gain before the ``tanh``; ``None`` gives ``sqrt(3 m / k)``.
        dtype: Dtype of the inner actions returned.
    """

    def __init__(
        self,
        low: np.ndarray,
        high: np.ndarray,
        *,
        actuator_ids: Sequence[int],
        latent_dim: int,
        latent_scale: float | None = None,
        dtype: np.dtype | type = np.float32,
    ) -> None:
        low, high = np.asarray(low, np.float64), np.asarray(high, np.float64)
        if not (np.isfinite(low).all() and np.isfinite(high).all() and (high > low).all()):
            raise ValueError(
                "the inner action space needs finite bounds with high > low; a JoSE manifold "
                "is squashed into the bounds of the actuators"
            )
        self.actuator_ids = np.asarray(actuator_ids, dtype=np.int64)
        self.action_dim = int(self.actuator_ids.size)
        self.latent_dim = int(latent_dim)
        if latent_scale is None:
            latent_scale = math.sqrt(3.0 * self.action_dim / self.latent_dim)
        if not latent_scale > 0:
            raise ValueError(f"latent_scale must be positive, got {latent_scale}")
        self.latent_scale = float(latent_scale)
        self.dtype = np.dtype(dtype)
        self._centre = (low + high) / 2.0
        self._half = (high - low) / 2.0
        self._idle = self._centre.astype(self.dtype)
        self._drives_all = np.array_equal(self.actuator_ids, np.arange(low.size))
        self._centre_cast = self._centre.astype(np.float32)
        self._half_cast = self._half.astype(np.float32)

    def to_inner(self, latent: np.ndarray, precoder: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Map latents ``(..., k)`` through precoders ``(..., m, k)``.

        Returns:
            ``(inner, unit)``: the inner actions ``(..., inner_dim)`` in the inner dtype, and
            the unit actions ``(..., m)`` of the layout's actuators (float32, model units).
        """
        if latent.ndim == 1:
            pre = precoder @ latent
        else:
            pre = (precoder @ latent[..., None])[..., 0]
        pre *= np.float32(self.latent_scale)
        unit = np.tanh(pre, dtype=np.float32)
        if self._drives_all:
            inner = self._centre_cast + self._half_cast * unit
            return inner.astype(self.dtype, copy=False), unit
        inner = np.broadcast_to(self._idle, (*unit.shape[:-1], self._idle.size)).copy()
        ids = self.actuator_ids
        inner[..., ids] = (self._centre[ids] + self._half[ids] * unit).astype(self.dtype)
        return inner, unit
