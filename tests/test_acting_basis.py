"""The acting basis of a full-rank model, one state at a time (issue 20): the numpy path that
the wrappers run at every env step, :meth:`PrecoderSnapshot._aligned_one`, against the
version it replaced (kept here only, as the reference) and against numpy's SVD.

Tolerances. Both versions read the same float32 ``G`` and compute in float64, so they differ
by float64 rounding, amplified where the top-``k`` span is ill-determined (a small gap at the
``k``-th singular value, squared by the Gram matrix) and where the reference is nearly
orthogonal to a direction of the span (``sigma_min(V_k^T reference)`` small: the rotation
is ill-conditioned). The bounds below carry both factors. Where the gap is near-degenerate
the bases are not compared; the spans are, by their projection matrices, and the basis is
checked to be the aligned one of its own span. On the shipped PenTwirl model along a seeded
episode the two versions' bases and muscle actions agree to 1e-6 (measured: 5e-10 for the
bases).
"""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.linalg import lapack

import jose_gym  # noqa: F401  (registers the ids)
from jose_gym.dynamics.snapshot import PrecoderSnapshot
from jose_gym.wrappers import find_jose_wrapper

EPS = np.finfo(np.float64).eps


def _previous_aligned(gain: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """The one-state path before issue 20 (commit 7700599), verbatim but for its arguments:
    float32 ``G`` ``(batch, n, m)`` and the float32 reference ``(m, k)``."""
    k = reference.shape[1]
    reference = reference.astype(np.float64)
    out = np.empty((gain.shape[0], reference.shape[0], k), np.float32)
    with np.errstate(divide="ignore", invalid="ignore"):
        for i, g in enumerate(gain.astype(np.float64)):
            values, vectors, _ = lapack.dsyevd(g @ g.T, compute_v=1, lower=1)  # ascending
            top = (g.T @ vectors[:, : -k - 1 : -1]) / np.sqrt(values[: -k - 1 : -1])
            c = top.T @ reference
            gram, rotation, _ = lapack.dsyevd(c.T @ c, compute_v=1, lower=1)
            out[i] = top @ (c @ ((rotation / np.sqrt(gram)) @ rotation.T))
    return out


def _snapshot_of(gains: np.ndarray, reference: np.ndarray) -> PrecoderSnapshot:
    """A snapshot whose precoder pass reads ``gains[i]`` (float32 ``(batch, n, m)``) exactly at
    the one-hot state ``e_i``: no hidden layers, the head's weights are the flattened gains."""
    batch, n, m = gains.shape
    return PrecoderSnapshot(
        mean=np.zeros(batch, np.float32),
        std=np.ones(batch, np.float32),
        clip=None,
        layers=[],
        rows_weight=gains.reshape(batch, n * m),
        rows_bias=np.zeros(n * m, np.float32),
        noise_weight=None,
        noise_bias=None,
        min_std=0.0,
        latent_dim=reference.shape[1],
        action_dim=m,
        reference=reference,
    )


def _one_state(snapshot: PrecoderSnapshot, i: int) -> np.ndarray:
    return snapshot(np.eye(snapshot.state_dim, dtype=np.float32)[i : i + 1])[0]


def _aligned(basis: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """``basis`` ``(m, k)`` (any basis of the span) turned nearest ``reference`` by numpy's SVD."""
    u, _, wh = np.linalg.svd(basis.T @ reference)
    return basis @ (u @ wh)


def _top_rows(g: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Numpy's float64 SVD of ``G``: the top-``k`` right singular vectors ``(m, k)`` and all
    singular values."""
    _, s, vh = np.linalg.svd(g, full_matrices=False)
    return vh[:k].T, s


def _projection_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Spectral norm of ``P_a - P_b`` for orthonormal bases ``a``, ``b``: the sine of the
    largest principal angle between the spans."""
    return float(np.linalg.norm(a @ a.T - b @ b.T, 2))


def _random_orthonormal(rng: np.random.Generator, rows: int, cols: int) -> np.ndarray:
    return np.linalg.qr(rng.normal(size=(rows, cols)))[0]


@st.composite
def _cases(draw):
    """``(G float32 (n, m), reference float32 (m, k), k)``: random sizes around PenTwirl's
    (n = 23, m = 39, k = 15, on both sides of LAPACK's QR/divide-and-conquer cutoff at 25),
    singular values decaying by up to 6 decades, a gap at the k-th of 1/2 down to 1e-9
    (which float32 rounding of G leaves at about 1e-7), and a reference turned up to nearly
    orthogonal to one direction of the span."""
    k = draw(st.integers(1, 15))
    n = draw(st.integers(k, 30))
    m = draw(st.integers(k, 45))
    r = min(n, m)
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    s_k = 10.0 ** -draw(st.sampled_from([0.0, 0.5, 2.0, 4.0]))
    gap = draw(st.sampled_from([0.5, 1e-3, 1e-6, 1e-9]))
    tail = s_k * (1.0 - gap) * np.geomspace(1.0, 1e-2, r - k) if r > k else np.empty(0)
    s = np.concatenate([np.geomspace(1.0, s_k, k), tail])
    u, v = _random_orthonormal(rng, n, r), _random_orthonormal(rng, m, r)
    g = ((u * s) @ v.T).astype(np.float32)
    # reference: the span's own directions, the last turned out of it down to cos = tilt
    tilt = draw(st.sampled_from([1.0, 0.3, 1e-2, 1e-3]))
    inside = v[:, :k] @ _random_orthonormal(rng, k, k)
    outside = _random_orthonormal(rng, m, m)[:, :1]
    outside -= v[:, :k] @ (v[:, :k].T @ outside)
    if np.linalg.norm(outside) > 1e-6 and k < m:
        outside /= np.linalg.norm(outside)
        inside[:, -1] = tilt * inside[:, -1] + np.sqrt(1.0 - tilt**2) * outside[:, 0]
    reference = np.linalg.qr(inside)[0].astype(np.float32)
    return g, reference, k


@settings(max_examples=300, deadline=None)
@given(_cases())
def test_the_acting_basis_is_the_aligned_top_k_row_space(case):
    g, reference, k = case
    snapshot = _snapshot_of(g[None], reference)
    basis = _one_state(snapshot, 0).astype(np.float64)
    g64, ref64 = g.astype(np.float64), reference.astype(np.float64)
    top, s = _top_rows(g64, k)
    sigma_c = np.linalg.svd(top.T @ ref64, compute_uv=False)[-1]
    # float64 rounding through the Gram matrix, over the gap at k (and at k + 1)
    n = g.shape[0]
    s_next = s[k] if k < len(s) else 0.0
    span_error = 50 * n * EPS * s[0] ** 2 / (s[k - 1] ** 2 - s_next**2)
    assert np.abs(basis.T @ basis - np.eye(k)).max() < 1e-5 + 10 * span_error / sigma_c
    if span_error < 1e-3:  # a determined span: the same as numpy's SVD's
        assert _projection_distance(basis, top) < 1e-5 + span_error
    if k < len(s):  # always within the top k + 1 directions
        s_after = s[k + 1] if k + 1 < len(s) else 0.0
        cluster_error = 50 * n * EPS * s[0] ** 2 / (s[k] ** 2 - s_after**2)
        wider, _ = _top_rows(g64, k + 1)
        if cluster_error < 1e-3:
            assert np.linalg.norm(basis - wider @ (wider.T @ basis), 2) < 1e-5 + cluster_error
    # the basis of its own span nearest the reference (float32 rounding: 1e-7 over sigma_c)
    own = np.linalg.qr(basis)[0]
    assert np.abs(basis - _aligned(own, ref64)).max() < 1e-6 + 1e-6 / sigma_c
    if span_error < 1e-3:  # ... and the previous version's, and numpy's, to the same bound
        bound = 1e-6 + 1e-6 / sigma_c + 2 * span_error / sigma_c
        assert np.abs(basis - _aligned(top, ref64)).max() < bound
        assert np.abs(basis - _previous_aligned(g[None], reference)[0]).max() < bound
    else:  # an ill-determined span: the previous version's span within the same cluster
        previous = _previous_aligned(g[None], reference)[0].astype(np.float64)
        wider, _ = _top_rows(g64, k + 1)
        assert np.linalg.norm(previous - wider @ (wider.T @ previous), 2) < 1e-4


@pytest.mark.parametrize("seed", range(3))
def test_one_state_and_batched_paths_and_the_previous_version_agree(seed):
    rng = np.random.default_rng(seed)
    n, m, k = 23, 39, 15
    gains = rng.normal(size=(6, n, m)).astype(np.float32)
    reference = _random_orthonormal(rng, m, k).astype(np.float32)
    snapshot = _snapshot_of(gains, reference)
    one_by_one = np.stack([_one_state(snapshot, i) for i in range(6)])
    previous = _previous_aligned(gains, reference)
    np.testing.assert_allclose(one_by_one, previous, atol=1e-6)
    batched = snapshot(np.eye(6, dtype=np.float32))
    np.testing.assert_allclose(batched, one_by_one, atol=1e-6)


def test_a_sick_gain_gives_nans_without_warnings():
    """Non-finite or rank-deficient G: NaNs for the guard to replace, and none of numpy's
    floating-point warnings (the previous version ran under ``numpy.errstate``)."""
    rng = np.random.default_rng(0)
    n, m, k = 23, 39, 15
    gains = rng.normal(size=(4, n, m)).astype(np.float32)
    gains[0, 3, 5] = np.nan
    gains[1, 0, 0], gains[1, 1, 0] = np.inf, -np.inf
    gains[1, 2:, 0] = 0.0  # inf * 0 in the Gram matrix
    gains[2, k - 1 :] = 0.0  # rank k - 1: the k-th eigenvalue is exactly 0
    reference = _random_orthonormal(rng, m, k).astype(np.float32)
    snapshot = _snapshot_of(gains, reference)
    top_subspace = snapshot._aligned_top_subspace  # G itself (the head's matmul would warn)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for i in range(3):
            assert np.isnan(top_subspace(gains[i : i + 1])).all()
            assert not np.isfinite(_previous_aligned(gains[i : i + 1], reference)).all()
        batched = top_subspace(gains)  # numpy's batched eigh raises: state by state
    assert np.isnan(batched[:3]).all() and np.isfinite(batched[3]).all()
    np.testing.assert_allclose(batched[3], top_subspace(gains[3:])[0], atol=1e-6)


def test_a_seeded_pentwirl_episode_acts_as_the_previous_version():
    """The shipped full-rank PenTwirl manifold along a seeded episode (with resets): at each
    visited state the muscle action of the latent, and the basis, through the previous
    version of the one-state path equal this one's to 1e-6."""
    env = gym.make("JoSE-PenTwirl-v0")  # the shipped checkpoint, frozen, thompson off
    jose = find_jose_wrapper(env)
    manifold = jose.manifold
    snapshot = manifold.online.snapshot
    assert snapshot.orthonormal and snapshot.latent_dim == 15
    reference = snapshot._reference.astype(np.float32)  # the float32 frame, exactly
    env.reset(seed=0)
    env.action_space.seed(0)
    worst_action = worst_basis = 0.0
    for _ in range(120):
        z = env.action_space.sample()
        action = jose.action(z)
        basis = manifold.acting_precoders[0].copy()
        snapshot._aligned_top_subspace = lambda gain: _previous_aligned(gain, reference)
        try:
            previous_action = jose.action(z)
            previous_basis = manifold.acting_precoders[0].copy()
        finally:
            del snapshot._aligned_top_subspace
        worst_action = max(worst_action, float(np.abs(action - previous_action).max()))
        worst_basis = max(worst_basis, float(np.abs(basis - previous_basis).max()))
        _, _, terminated, truncated, _ = env.step(z)
        if terminated or truncated:
            env.reset()
    env.close()
    assert worst_basis < 1e-6 and worst_action < 1e-6
