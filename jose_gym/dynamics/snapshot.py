"""A frozen numpy copy of a dynamics model's precoder path, for acting step by step.

Acting needs ``theta(s)`` for one state (or one per sub-env) at every env step. Through torch
that costs hundreds of microseconds of per-operation overhead, a large share of a MyoHand step
(about 1.4 ms here); the same arithmetic in numpy float32 costs a fraction of that. A
:class:`PrecoderSnapshot` copies the weights once (again after each training round) and
evaluates only what the precoder needs: the normaliser, the hidden layers and the ``R`` rows of
the head (low rank), or the ``G`` and noise rows (full rank). It computes the same function as
:meth:`ControlAffineDynamics.precoder`, checked against it in the tests.

Example:
    >>> import numpy as np, torch
    >>> from jose_gym.dynamics import ControlAffineDynamics
    >>> model = ControlAffineDynamics(5, 4, 8, rank=2, hidden_sizes=(16, 16))
    >>> snap = PrecoderSnapshot.from_model(model)
    >>> s = np.random.default_rng(0).normal(size=(3, 5)).astype(np.float32)
    >>> ref = model.precoder(torch.from_numpy(s)).detach().numpy()
    >>> bool(np.allclose(snap(s), ref, atol=1e-5))
    True
"""

from __future__ import annotations

import contextlib
import functools
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np
import torch
from scipy.linalg import blas, lapack

from jose_gym.dynamics.network import ControlAffineDynamics

__all__ = ["PrecoderSnapshot", "one_blas_thread"]

_ROW_NORM_FLOOR = 1e-12  # as jose_gym.math.precoding.normalized_row_basis
_EIGH_QR_MAX = 25  # LAPACK's dstedc (inside dsyevd) runs dsteqr up to this size (SMLSIZ)


@functools.cache
def _blas_libraries() -> tuple:
    """threadpoolctl's controllers of the BLAS libraries loaded in this process (found once)."""
    from threadpoolctl import ThreadpoolController

    return tuple(ThreadpoolController().select(user_api="blas").lib_controllers)


@contextlib.contextmanager
def one_blas_thread() -> Iterator[None]:
    """Run the enclosed numpy products on one BLAS thread, then restore the previous limit.

    Why: a batched pass (one state per sub-env) makes numpy call OpenBLAS's threaded
    ``sgemm``, whose worker threads spin and wait for each other. On a 2-core machine with the
    other core busy (a second run, the vector env's workers), a pass over 8 MyoHand states
    took 5.3 ms instead of 0.3 ms on one thread: the batched vector path cost 3.4x a raw
    step. Products this small gain nothing from a second thread. The limit is set through
    threadpoolctl's controllers (found once per process) and put back on exit; a one-state
    pass uses ``sgemv``, which OpenBLAS does not thread, and skips this.

    Example:
        >>> with one_blas_thread():
        ...     product = np.ones((8, 4), np.float32) @ np.ones((4, 3), np.float32)
        >>> product.shape
        (8, 3)
    """
    libraries = _blas_libraries()
    saved = [library.num_threads for library in libraries]
    for library in libraries:
        library.set_num_threads(1)
    try:
        yield
    finally:
        for library, threads in zip(libraries, saved, strict=True):
            library.set_num_threads(threads)


def _numpy(tensor: torch.Tensor) -> np.ndarray:
    return tensor.detach().to("cpu", torch.float32).numpy().copy()


@dataclass(frozen=True, eq=False)
class _Layer:
    weight: np.ndarray  # (in, out), transposed for x @ W
    bias: np.ndarray
    ln_weight: np.ndarray
    ln_bias: np.ndarray
    ln_eps: float
    dropout: float
    averager: np.ndarray  # (out, 1) column of 1 / out


class PrecoderSnapshot:
    """Numpy float32 evaluator of ``model.precoder``, batched over states.

    Build it with :meth:`from_model` (from a model on any device); it does not follow later
    changes of the model's weights, so rebuild it after training.

    Attributes:
        state_dim: Size of the state.
        action_dim: Rows of the precoder (``m``).
        latent_dim: Columns of the precoder: ``k`` (the model's rank, or the ``rank`` asked of a
            full-rank model), else ``n`` for a full-rank model.
    """

    def __init__(
        self,
        *,
        mean: np.ndarray,
        std: np.ndarray,
        clip: float | None,
        layers: Sequence[_Layer],
        rows_weight: np.ndarray,
        rows_bias: np.ndarray,
        noise_weight: np.ndarray | None,
        noise_bias: np.ndarray | None,
        min_std: float,
        latent_dim: int,
        action_dim: int,
        reference: np.ndarray | None = None,
    ) -> None:
        self._mean, self._inv_std, self._clip = mean, (1.0 / std).astype(np.float32), clip
        self._row_summer = np.ones((action_dim, 1), np.float32)
        self._layers = tuple(layers)
        self._rows_weight, self._rows_bias = rows_weight, rows_bias
        self._noise_weight, self._noise_bias = noise_weight, noise_bias
        self._min_std = min_std
        # float64 once here, not at every step (the values are the float32 frame's)
        self._reference = None if reference is None else reference.astype(np.float64)
        self.state_dim = mean.shape[0]
        self.latent_dim = latent_dim
        self.action_dim = action_dim

    @classmethod
    def from_model(cls, model: ControlAffineDynamics, rank: int | None = None) -> PrecoderSnapshot:
        """Copy the weights the precoder needs out of ``model``.

        Args:
            model: The model.
            rank: As for :meth:`ControlAffineDynamics.precoder`: for a full-rank model, the
                manifold of its top-``rank`` row space (``None``: one direction per target).
        """
        if rank is not None and model.rank is not None:
            raise ValueError(
                f"rank= picks the manifold of a full-rank model; this model has rank {model.rank}"
            )
        norm = model.normalizer
        layers = [
            _Layer(
                weight=_numpy(linear.weight).T.copy(),
                bias=_numpy(linear.bias),
                ln_weight=_numpy(ln.weight),
                ln_bias=_numpy(ln.bias),
                ln_eps=float(ln.eps),
                dropout=p,
                averager=np.full((linear.out_features, 1), 1.0 / linear.out_features, np.float32),
            )
            for linear, ln, p in zip(model.linears, model.norms, model.dropout, strict=True)
        ]
        head = model.head_layout
        weight, bias = _numpy(model.head.weight).T, _numpy(model.head.bias)
        rows = head.precoder_rows
        reference = None
        if model.rank is None and rank is not None:  # rows: G, then its top-rank subspace
            noise_weight = noise_bias = None
            reference = _numpy(model.reference_subspace(rank))
            latent = rank
        elif model.rank is None:  # precoder rows: G, whitened by the noise rows
            noise_weight, noise_bias = weight[:, head.noise].copy(), bias[head.noise].copy()
            latent = model.target_dim
        else:  # precoder rows: R
            noise_weight = noise_bias = None
            latent = model.rank
        return cls(
            mean=_numpy(norm.mean),
            std=_numpy(torch.sqrt(norm.var + norm.eps)),
            clip=norm.clip,
            layers=layers,
            rows_weight=weight[:, rows].copy(),
            rows_bias=bias[rows].copy(),
            noise_weight=noise_weight,
            noise_bias=noise_bias,
            min_std=model.min_std,
            latent_dim=latent,
            action_dim=model.action_dim,
            reference=reference,
        )

    def sample_masks(self, batch: int, rng: np.random.Generator) -> list[np.ndarray | None]:
        """Inverted-dropout masks for ``batch`` states: one MC-dropout parameter sample each.

        Returns:
            One ``(batch, width)`` float32 array per hidden layer (``None`` where the rate is 0).
        """
        widths = [layer.bias.shape[0] for layer in self._layers]
        uniform = rng.random((batch, sum(widths)), dtype=np.float32)  # one draw for all layers
        masks: list[np.ndarray | None] = []
        start = 0
        for layer, width in zip(self._layers, widths, strict=True):
            u = uniform[:, start : start + width]
            start += width
            if layer.dropout > 0.0:
                masks.append((u >= layer.dropout) * np.float32(1.0 / (1.0 - layer.dropout)))
            else:
                masks.append(None)
        return masks

    def __call__(
        self, states: np.ndarray, masks: Sequence[np.ndarray | None] | None = None
    ) -> np.ndarray:
        """Precoders at ``states`` of shape ``(batch, state_dim)``.

        Args:
            states: Float array ``(batch, state_dim)``.
            masks: Dropout masks from :meth:`sample_masks` (a parameter sample), or ``None``
                for the deterministic precoder (dropout off).

        Returns:
            Float32 ``(batch, action_dim, latent_dim)`` with unit-norm columns.
        """
        states = np.asarray(states, dtype=np.float32)
        if states.shape[0] == 1:
            return self._precoders(states, masks)
        with one_blas_thread():
            return self._precoders(states, masks)

    def _precoders(
        self, states: np.ndarray, masks: Sequence[np.ndarray | None] | None
    ) -> np.ndarray:
        # Written op by op with in-place updates: at one state per call, numpy's per-call
        # overhead (not arithmetic) dominates, so every temporary and reduction counts.
        h = states - self._mean
        h *= self._inv_std
        if self._clip is not None:
            np.minimum(h, self._clip, out=h)
            np.maximum(h, -self._clip, out=h)
        for i, layer in enumerate(self._layers):
            h = h @ layer.weight
            h += layer.bias
            # LayerNorm, with means as products with a column of 1 / width (numpy's mean()
            # costs several microseconds per call at these sizes).
            h -= h @ layer.averager
            scale = np.square(h) @ layer.averager
            scale += layer.ln_eps
            np.sqrt(scale, out=scale)
            h /= scale
            h *= layer.ln_weight
            h += layer.ln_bias
            np.maximum(h, 0.0, out=h)
            if masks is not None and masks[i] is not None:
                h *= masks[i]
        rows = h @ self._rows_weight
        rows += self._rows_bias
        if self._reference is not None:
            return self._aligned_top_subspace(rows.reshape(h.shape[0], -1, self.action_dim))
        rows = rows.reshape(h.shape[0], self.latent_dim, self.action_dim)
        if self._noise_weight is not None:
            q = h @ self._noise_weight + self._noise_bias
            std = np.logaddexp(np.float32(0.0), q) + np.float32(self._min_std)  # softplus
            rows /= std[:, :, None]
        norms = np.square(rows) @ self._row_summer
        np.sqrt(norms, out=norms)
        np.maximum(norms, np.float32(_ROW_NORM_FLOOR), out=norms)
        rows /= norms
        return rows.transpose(0, 2, 1)

    @property
    def orthonormal(self) -> bool:
        """Whether the precoders are orthonormal already (a full-rank model's top-``k``)."""
        return self._reference is not None

    def _aligned_top_subspace(self, gain: np.ndarray) -> np.ndarray:
        """:func:`jose_gym.math.precoding.aligned_top_subspace` of ``G`` ``(batch, n, m)``.

        One state (acting's one env) goes through :meth:`_aligned_one`; a batch through
        numpy's batched ``eigh`` (:meth:`_aligned_top_subspaces`), or state by state where a
        non-finite ``G`` makes that raise. A rank-deficient ``G`` or a span orthogonal to the
        reference gives non-finite entries, which the manifold's guard replaces.
        """
        if gain.shape[0] == 1:
            return self._aligned_one(gain[0])[None]
        try:
            return self._aligned_top_subspaces(gain.astype(np.float64))
        except np.linalg.LinAlgError:  # a non-finite G: state by state
            return np.stack([self._aligned_one(g) for g in gain])

    def _aligned_one(self, gain: np.ndarray) -> np.ndarray:
        """The aligned top-``k`` basis ``(m, k)`` float32 of one float32 ``G`` ``(n, m)``.

        ``V_k = G^T U_k Lambda_k^-1/2`` from the top ``k`` eigenpairs of ``G G^T`` (``n x n``,
        smaller than the SVD of ``G``), then ``V_k C (C^T C)^-1/2`` with ``C = V_k^T
        reference`` (the polar factor of ``C``, through the eigenpairs of ``C^T C``), all in
        float64. It is computed as ``T D (C^T C)^-1/2`` with ``T = G^T U_k = V_k
        Lambda_k^1/2``, ``B = T^T reference``, ``D = Lambda_k^-1 B = Lambda_k^-1/2 C`` and
        ``C^T C = B^T D``: no square root of the eigenvalues, one scaling instead of two. The
        span, and so the basis, does not depend on the order or the signs of the
        eigenvectors, so ``U_k`` keeps LAPACK's ascending order.

        Runs once per env step (PenTwirl: ``n = 23``, ``m = 39``, ``k = 15``), where the two
        eigensolves take about 65 us and numpy's per-call overhead most of the rest. Measured
        by CPU time per call over 400 states of a seeded PenTwirl episode, interleaved with
        the version before (``benchmarks/acting_basis_cpu_time.py``), this costs about 0.8
        of its time (about 110 against 136 us on a loaded 2-core machine). Hence:

        - LAPACK's ``dsyev`` (implicit QL/QR), called directly: ``dsyevd`` runs the same
          iteration below its divide-and-conquer cutoff (``n <= 25``) and cost about 7 us a
          state more here for its larger workspace; beyond that, ``dsyevd``.
        - The Gram matrices from BLAS's ``dsyrk``, read off transposed views so that no
          operand is copied to the Fortran order, and written in the order and triangle
          LAPACK reads and then overwrites in place. BLAS raises none of numpy's
          floating-point warnings: a non-finite ``G`` gives non-finite eigenvalues (or a
          LAPACK error), tested before numpy arithmetic touches it, instead of a
          ``numpy.errstate`` around the whole pass.
        - ``(C^T C)^-1/2 = S S^T`` with ``S = W E^-1/4`` (``C^T C = W E W^T``): one product
          fewer than ``W E^-1/2 W^T``, the rotation scaled in place.

        A rank-deficient ``G`` (the ``k``-th eigenvalue not positive), a span orthogonal to a
        reference direction (``C^T C`` singular) or a failed eigensolve gives NaNs.
        """
        k, n = self.latent_dim, gain.shape[0]
        gt = gain.T.astype(np.float64)  # (m, n), Fortran order for BLAS
        eigh = lapack.dsyev if n <= _EIGH_QR_MAX else lapack.dsyevd
        values, vectors, info = eigh(
            blas.dsyrk(1.0, gt, trans=1), compute_v=1, lower=0, overwrite_a=1
        )
        top_values = values[n - k :]
        if info != 0 or not top_values[0] > 0.0:  # also False for NaN
            return np.full((self.action_dim, k), np.nan, np.float32)
        top = gt @ vectors[:, n - k :]  # T = V_k Lambda_k^1/2
        b = top.T @ self._reference
        d = b / top_values[:, None]
        eigh = lapack.dsyev if k <= _EIGH_QR_MAX else lapack.dsyevd
        gram, rotation, info = eigh((b.T @ d).T, compute_v=1, lower=0, overwrite_a=1)
        if info != 0 or not gram[0] > 0.0:
            return np.full((self.action_dim, k), np.nan, np.float32)
        rotation *= gram**-0.25
        return (top @ (d @ (rotation @ rotation.T))).astype(np.float32)

    def _aligned_top_subspaces(self, gain: np.ndarray) -> np.ndarray:
        """:meth:`_aligned_one` of a float64 batch ``(batch, n, m)``, with numpy's batched
        ``eigh`` (one call per stage for the vector path's states)."""
        reference = self._reference
        k = self.latent_dim
        transposed = gain.transpose(0, 2, 1)
        with np.errstate(divide="ignore", invalid="ignore"):
            values, vectors = np.linalg.eigh(gain @ transposed)  # ascending
            top = (transposed @ vectors[:, :, : -k - 1 : -1]) / np.sqrt(
                values[:, None, : -k - 1 : -1]
            )
            c = top.transpose(0, 2, 1) @ reference
            gram, rotation = np.linalg.eigh(c.transpose(0, 2, 1) @ c)
            polar = (rotation / np.sqrt(gram)[:, None, :]) @ rotation.transpose(0, 2, 1)
            return (top @ (c @ polar)).astype(np.float32)
