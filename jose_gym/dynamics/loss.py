"""Gaussian negative log-likelihood of transitions under the control-affine channel.

All values are in nats per transition, summed over the target dimensions:
``NLL = sum_j [ log sigma_j + (y_j - mu_j)^2 / (2 sigma_j^2) + log(2 pi) / 2 ]`` with
``mu = f + G a``. Under the true channel its expectation is the noise entropy
``sum_j log(sigma_j sqrt(2 pi e))``.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from jose_gym.dynamics.network import ControlAffineDynamics, DynamicsParams

_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)


def transition_nll(params: DynamicsParams, actions: Tensor, targets: Tensor) -> Tensor:
    """Per-transition NLL in nats, shape ``params.drift.shape[:-1]`` (broadcast with actions).

    Args:
        params: Channel parameters, leading dimensions ``[...]``.
        actions: ``[..., m]``.
        targets: Observed next targets ``y'``, ``[..., n]``.

    Example:
        >>> p = DynamicsParams(torch.zeros(1, 2), torch.zeros(1, 2, 3), torch.ones(1, 2))
        >>> round(transition_nll(p, torch.zeros(1, 3), torch.zeros(1, 2)).item(), 4)
        1.8379
    """
    if targets.shape[-1:] != params.drift.shape[-1:]:
        raise ValueError(
            f"targets must have last dimension {params.drift.shape[-1]}, "
            f"got shape {tuple(targets.shape)}"
        )
    if actions.shape[-1:] != params.input_matrix.shape[-1:]:
        raise ValueError(
            f"actions must have last dimension {params.input_matrix.shape[-1]}, "
            f"got shape {tuple(actions.shape)}"
        )
    z = (targets - params.predict_mean(actions)) / params.noise_std
    return (0.5 * z**2 + torch.log(params.noise_std) + _HALF_LOG_2PI).sum(dim=-1)


def gaussian_nll(params: DynamicsParams, actions: Tensor, targets: Tensor) -> Tensor:
    """Mean over the batch of the per-transition diagonal-Gaussian NLL (nats), a scalar.

    This is the maximum-likelihood training loss of the dynamics model.

    Example:
        >>> p = DynamicsParams(torch.zeros(4, 2), torch.zeros(4, 2, 3), torch.ones(4, 2))
        >>> round(gaussian_nll(p, torch.zeros(4, 3), torch.ones(4, 2)).item(), 4)
        2.8379
    """
    return transition_nll(params, actions, targets).mean()


@torch.no_grad()
def evaluate_nll(
    model: ControlAffineDynamics,
    states: Tensor,
    actions: Tensor,
    targets: Tensor,
    *,
    n_samples: int | None = None,
    batch_size: int = 4096,
) -> float:
    """Held-out NLL per transition (nats), averaged over the given transitions.

    With ``n_samples=None`` the deterministic model (dropout off) is scored. With
    ``n_samples=K`` the predictive density is the MC dropout mixture
    ``1/K sum_i N(y'; mu_i, Q_i)`` (paper appendix G), scored exactly with ``logsumexp``.

    Args:
        model: The dynamics model; inputs are cast to its dtype and device.
        states: ``[N, state_dim]``.
        actions: ``[N, action_dim]``.
        targets: ``[N, target_dim]``.
        n_samples: ``None`` or the number of dropout samples of the mixture.
        batch_size: Transitions per forward pass.

    Example:
        >>> model = ControlAffineDynamics(3, 2, 4, rank=2, hidden_sizes=(8,), dropout=(0.1,))
        >>> s, a, y = torch.randn(10, 3), torch.rand(10, 4), torch.randn(10, 2)
        >>> isinstance(evaluate_nll(model, s, a, y, n_samples=5), float)
        True
    """
    if not (states.shape[0] == actions.shape[0] == targets.shape[0]):
        raise ValueError(
            "states, actions and targets need the same number of transitions, got "
            f"{states.shape[0]}, {actions.shape[0]}, {targets.shape[0]}"
        )
    if isinstance(batch_size, bool) or not isinstance(batch_size, int) or batch_size < 1:
        raise ValueError(f"batch_size must be a positive int, got {batch_size!r}")
    n = states.shape[0]
    if n == 0:
        raise ValueError("evaluate_nll needs at least one transition")
    device, dtype = model.head.weight.device, model.dtype
    total = 0.0
    for start in range(0, n, batch_size):
        s, a, y = (
            t[start : start + batch_size].to(device=device, dtype=dtype)
            for t in (states, actions, targets)
        )
        if n_samples is None:
            nll = transition_nll(model(s, stochastic=False), a, y)
        else:
            params = model.sample_params(s, n_samples)
            log_p = -transition_nll(params, a.unsqueeze(0), y.unsqueeze(0))
            nll = math.log(n_samples) - torch.logsumexp(log_p, dim=0)
        total += float(nll.sum())
    return total / n
