"""The basis a latent action is sent through: which vectors of the manifold ``z`` weights.

The manifold is a subspace (a point on the Grassmannian); the latent ``z`` also needs a basis
of it. The dynamics model gives the unit-norm rows of ``R(s)`` (:func:`~jose_gym.math.precoding.
normalized_row_basis`, the paper's basis), which are not orthogonal: through the box latent and
the squash of :class:`~jose_gym.manifold.action_map.LatentActionMap`, overlapping columns
waste reach. ``"symmetric"`` sends latents through the nearest orthonormal basis of the same
subspace instead (:func:`~jose_gym.math.precoding.symmetric_orthonormal_basis`), which is as
continuous along an episode as the rows. Measured by the manifold physics benchmark
(``benchmarks/manifold_physics.py``, PenTwirl, 20 held-out states, 120k play): the share of the
per-state oracle's reach above a random subspace rose from 0.71 to 0.85 with the same model,
and the basis moved step to step by 0.204 against 0.200 for the rows.

:func:`apply_basis` is the numpy view used while acting, equal to the torch definition up to
float32 rounding (checked in the tests).

Example:
    >>> import numpy as np
    >>> theta = np.array([[[1.0, 0.6], [0.0, 0.8], [0.0, 0.0]]], np.float32)
    >>> q = apply_basis(theta, "symmetric")
    >>> bool(np.allclose(q[0].T @ q[0], np.eye(2), atol=1e-6))
    True
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from scipy.linalg import lapack

__all__ = ["BASES", "Basis", "apply_basis"]

Basis = Literal["symmetric", "rows"]
BASES: tuple[str, ...] = ("symmetric", "rows")


def apply_basis(precoders: np.ndarray, basis: Basis) -> np.ndarray:
    """The latent basis of healthy precoders ``(batch, m, k)`` (unit-norm columns), float32.

    ``"rows"`` returns them as they are; ``"symmetric"`` orthonormalises each,
    ``theta (theta^T theta)^-1/2``, with the ``k x k`` Gram matrix in float64 (the guard has
    bounded its conditioning: :data:`~jose_gym.manifold.guard.RANK_COLLAPSE_TOL`).
    """
    if basis == "rows":
        return precoders
    if len(precoders) > 1:  # the vector path: numpy's batched eigh, one call for the batch
        wide = precoders.astype(np.float64)
        eigenvalues, vectors = np.linalg.eigh(wide.transpose(0, 2, 1) @ wide)
        inv_sqrt = (vectors / np.sqrt(eigenvalues)[:, None, :]) @ vectors.transpose(0, 2, 1)
        return precoders @ inv_sqrt.astype(np.float32)
    # Runs once per env step: LAPACK's symmetric eigensolver on the k x k Gram matrix, called
    # directly (about 40 us a state at k = 15 here, half of numpy's batched eigh at batch 1).
    out = np.empty_like(precoders)
    for i, theta in enumerate(precoders):
        wide = theta.astype(np.float64)
        eigenvalues, vectors, _ = lapack.dsyevd(wide.T @ wide, compute_v=1, lower=1)
        inv_sqrt = (vectors / np.sqrt(eigenvalues)) @ vectors.T
        out[i] = theta @ inv_sqrt.astype(np.float32)
    return out
