"""MC-dropout predictions of the next joint velocities: error and uncertainty per transition.

The definitions of paper appendix G. At each transition ``(s, a, y')`` the model draws ``K``
MC-dropout samples of its parameters (``K = 50`` in the paper), each a Gaussian
``N(mu_k, diag(sigma_k^2))`` with ``mu_k = f_k(s) + G_k(s) a``; the predictive distribution is
their equal mixture. With ``J`` the number of joint velocities:

- prediction error ``e = 1/J ||mean_k mu_k - y'||^2``: the squared error of the mixture mean,
  averaged over the ``J`` joint velocities (so it is in (rad/s)^2 per joint for hinges);
- predictive uncertainty ``u = 1/J sum_d Var_mix[y'_d]``: the trace of the mixture's
  covariance over ``J`` (the paper's formula, item 2), which by the law of total variance is
  ``1/J sum_d (mean_k sigma_k,d^2 + Var_k[mu_k,d])``: the predicted noise of the samples plus
  the spread of their means (what :meth:`ControlAffineDynamics.predict
  <jose_gym.dynamics.ControlAffineDynamics.predict>` returns, averaged over ``d``);
- its epistemic part ``1/J sum_d Var_k[mu_k,d]`` alone, the spread of the samples'
  predictions, which the paper's prose describes (zero under a bias all samples share; Fig. 7:
  "variance of dynamics predictions across 50 MC dropout samples"). The analyses report it
  beside ``u``: the paper's formula and its words differ, and on the shipped models the two
  correlate with the error very differently (``benchmarks/results/analysis/README.md``).

Example:
    >>> import torch
    >>> from jose_gym.dynamics import ControlAffineDynamics
    >>> model = ControlAffineDynamics(4, 3, 5, rank=2, hidden_sizes=(16,), dropout=(0.2,))
    >>> s, a, y = torch.randn(10, 4), torch.rand(10, 5), torch.randn(10, 3)
    >>> stats = predictive_stats(model, s.numpy(), a.numpy(), y.numpy(), n_samples=8)
    >>> stats.error.shape, bool((stats.uncertainty > stats.epistemic).all())
    ((10,), True)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from jose_gym.dynamics import ControlAffineDynamics
from jose_gym.math.grassmann import frechet_variance
from jose_gym.math.precoding import symmetric_orthonormal_basis
from jose_gym.progress import progress_bar

__all__ = [
    "PAPER_SAMPLES",
    "PredictiveStats",
    "manifold_bases",
    "predictive_stats",
    "subspace_uncertainty",
]

PAPER_SAMPLES = 50
"""MC-dropout samples per transition in the paper's analyses (appendix G)."""


@dataclass(frozen=True, eq=False)
class PredictiveStats:
    """Per-transition prediction error and uncertainty (float64 arrays ``[N]``).

    Attributes:
        error: ``e``, squared error of the mixture mean averaged over the joint velocities.
        epistemic: Variance of the samples' means averaged over the joint velocities.
        aleatoric: Mean over samples and joint velocities of the predicted noise variance.
        n_samples: ``K``.
    """

    error: np.ndarray
    epistemic: np.ndarray
    aleatoric: np.ndarray
    n_samples: int

    @property
    def uncertainty(self) -> np.ndarray:
        """``u``: the mixture's variance averaged over the joint velocities, ``epistemic +
        aleatoric``."""
        return self.epistemic + self.aleatoric


def _tensor(model: ControlAffineDynamics, name: str, value: np.ndarray, width: int) -> torch.Tensor:
    array = np.asarray(value)
    if array.ndim != 2 or array.shape[1] != width:
        raise ValueError(f"{name} must have shape [N, {width}], got {array.shape}")
    return torch.as_tensor(array).to(model.dtype)


def _check_samples(n_samples: int) -> int:
    if isinstance(n_samples, bool) or not isinstance(n_samples, int) or n_samples < 2:
        raise ValueError(f"n_samples must be an int >= 2 (a variance needs two), got {n_samples!r}")
    return n_samples


@torch.no_grad()
def predictive_stats(
    model: ControlAffineDynamics,
    states: np.ndarray,
    actions: np.ndarray,
    targets: np.ndarray,
    *,
    n_samples: int = PAPER_SAMPLES,
    seed: int = 0,
    batch_size: int = 256,
    progress: bool = False,
) -> PredictiveStats:
    """Error and uncertainty of ``model`` at each transition (module docs for definitions).

    The dropout masks are drawn from a torch generator state seeded with ``seed`` (the global
    state is restored afterwards), so the result is reproducible.

    Args:
        model: The dynamics model.
        states: ``[N, state_dim]``.
        actions: ``[N, action_dim]`` unit commands.
        targets: ``[N, target_dim]`` true next joint velocities.
        n_samples: MC-dropout samples ``K`` per transition (>= 2).
        seed: Seed of the dropout masks.
        batch_size: Transitions per batched pass.
        progress: Show a progress bar.

    Returns:
        :class:`PredictiveStats`.
    """
    n_samples = _check_samples(n_samples)
    s = _tensor(model, "states", states, model.state_dim)
    a = _tensor(model, "actions", actions, model.action_dim)
    y = _tensor(model, "targets", targets, model.target_dim)
    if not s.shape[0] == a.shape[0] == y.shape[0]:
        raise ValueError("states, actions and targets need the same number of rows")
    error, epistemic, aleatoric = [], [], []
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        for start in progress_bar(
            range(0, s.shape[0], batch_size), desc="MC dropout", unit="batch", disable=not progress
        ):
            rows = slice(start, start + batch_size)
            params = model.sample_params(s[rows], n_samples)
            means = params.predict_mean(a[rows].unsqueeze(0)).double()  # [K, B, J]
            mixture = means.mean(dim=0)
            error.append(((mixture - y[rows].double()) ** 2).mean(dim=-1))
            epistemic.append(means.var(dim=0, unbiased=False).mean(dim=-1))
            aleatoric.append(params.noise_var.double().mean(dim=(0, -1)))

    def cat(parts: list[torch.Tensor]) -> np.ndarray:
        return torch.cat(parts).numpy() if parts else np.zeros(0)

    return PredictiveStats(cat(error), cat(epistemic), cat(aleatoric), n_samples)


def _bases(
    model: ControlAffineDynamics, states: torch.Tensor, rank: int | None, **kw
) -> torch.Tensor:
    if model.rank is None:
        if rank is None:
            raise ValueError(
                "a full-rank model's manifold needs its rank: pass rank=K (the task's latent "
                "rank, 15 on the MyoHand; jose_gym.experiments.factory.default_rank)"
            )
        return model.precoder(states, rank=rank, **kw)
    if rank is not None and rank != model.rank:
        raise ValueError(f"the model has rank {model.rank}; pass rank={model.rank} or None")
    return model.precoder(states, **kw)


@torch.no_grad()
def manifold_bases(
    model: ControlAffineDynamics, states: np.ndarray, *, rank: int | None = None
) -> np.ndarray:
    """The manifold basis ``theta(s)`` the wrappers act on, dropout off, float64 ``[N, m, k]``.

    A full-rank model: its top-``rank`` row space of ``G(s)`` in the basis nearest its fixed
    frame (:func:`~jose_gym.math.precoding.aligned_top_subspace`); a low-rank model: the
    orthonormal basis nearest the unit rows of ``R(s)``
    (:func:`~jose_gym.math.precoding.symmetric_orthonormal_basis`, the wrappers' default
    ``basis="symmetric"``). Both have orthonormal columns, so ``|theta|`` reads as how much
    each muscle loads on each latent direction.

    Args:
        model: The dynamics model.
        states: ``[N, state_dim]``.
        rank: ``k`` for a full-rank model (``None`` for a low-rank one: its rank).

    Returns:
        ``[N, m, k]``.
    """
    s = _tensor(model, "states", states, model.state_dim)
    theta = _bases(model, s, rank).double()
    if model.rank is not None:
        theta = symmetric_orthonormal_basis(theta)
    return theta.numpy()


@torch.no_grad()
def subspace_uncertainty(
    model: ControlAffineDynamics,
    states: np.ndarray,
    *,
    rank: int | None = None,
    n_samples: int = PAPER_SAMPLES,
    seed: int = 0,
    batch_size: int = 64,
    progress: bool = False,
) -> np.ndarray:
    """Fréchet variance of ``K`` MC-dropout manifolds at each state (paper appendix G-C).

    Each dropout sample gives a subspace of ``Gr(k, m)``: the row space of ``R`` (low rank)
    or the top-``rank`` row space of ``G`` (full rank); the value at a state is
    ``1/(2K) sum_k ||P_k - P_mean||_F^2`` (:func:`~jose_gym.math.grassmann.frechet_variance`),
    between 0 (all samples agree) and ``min(k, m - k)``.

    Args:
        model: The dynamics model.
        states: ``[N, state_dim]``.
        rank: ``k`` for a full-rank model.
        n_samples: ``K`` (>= 2).
        seed: Seed of the dropout masks.
        batch_size: States per batched pass.
        progress: Show a progress bar.

    Returns:
        Float64 ``[N]``.
    """
    n_samples = _check_samples(n_samples)
    s = _tensor(model, "states", states, model.state_dim)
    out = []
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        for start in progress_bar(
            range(0, s.shape[0], batch_size), desc="subspaces", unit="batch", disable=not progress
        ):
            spans = _bases(model, s[start : start + batch_size], rank, n_samples=n_samples)
            out.append(frechet_variance(spans.double().transpose(0, 1)))  # [B, K, m, k] -> [B]
    return torch.cat(out).numpy() if out else np.zeros(0)
