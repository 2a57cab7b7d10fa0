"""SD-SAR's state-dependent synergy decoder (paper, appendix F-C2).

PCA as a linear autoencoder with an orthonormal decoder ``D`` minimises
``<||x - D D^T x||^2>``; SD-SAR makes the decoder a function of the state: an MLP outputs a raw
``d x k`` matrix, whose columns the modified Gram–Schmidt procedure orthonormalises into
``D(s)``, trained on ``L = <||x - D(s) D(s)^T x||^2>`` over pairs of states and muscle
activations from a play phase.

Example:
    >>> import torch
    >>> decoder = StateDependentDecoder(state_dim=4, data_dim=6, k=2, hidden_sizes=(16,))
    >>> d = decoder(torch.randn(3, 4))
    >>> d.shape, bool(torch.allclose(d.mT @ d, torch.eye(2).expand(3, 2, 2), atol=1e-5))
    (torch.Size([3, 6, 2]), True)
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor, nn

from jose_gym.progress import progress_bar

__all__ = [
    "StateDependentDecoder",
    "fit_state_dependent_decoder",
    "modified_gram_schmidt",
    "reconstruction_loss",
]


def modified_gram_schmidt(matrix: Tensor, eps: float = 1e-8) -> Tensor:
    """Orthonormalise the columns of ``matrix`` (``(..., d, k)``, ``k <= d``) in order.

    Modified Gram–Schmidt: each column is normalised, then removed from every later column,
    which is numerically steadier than the classical form. Differentiable; ``eps`` floors the
    column norms so that a dependent column yields a finite (if arbitrary) result.

    Example:
        >>> q = modified_gram_schmidt(torch.tensor([[3.0, 1.0], [4.0, 1.0]]))
        >>> q[:, 0]
        tensor([0.6000, 0.8000])
    """
    if matrix.ndim < 2 or matrix.shape[-1] > matrix.shape[-2]:
        raise ValueError(f"matrix must be (..., d, k) with k <= d, got {tuple(matrix.shape)}")
    columns = list(matrix.unbind(-1))
    for i in range(len(columns)):
        norm = torch.linalg.vector_norm(columns[i], dim=-1, keepdim=True).clamp_min(eps)
        columns[i] = columns[i] / norm
        for j in range(i + 1, len(columns)):
            overlap = (columns[i] * columns[j]).sum(-1, keepdim=True)
            columns[j] = columns[j] - overlap * columns[i]
    return torch.stack(columns, dim=-1)


def reconstruction_loss(decoder_basis: Tensor, data: Tensor) -> Tensor:
    """Mean of ``||x - D D^T x||^2`` over a batch: ``D`` is ``(B, d, k)``, ``x`` is ``(B, d)``.

    Example:
        >>> basis = torch.eye(3)[:, :1].expand(2, 3, 1)
        >>> float(reconstruction_loss(basis, torch.tensor([[1.0, 2.0, 0.0], [0.0, 0.0, 3.0]])))
        6.5
    """
    coded = decoder_basis.mT @ data.unsqueeze(-1)
    residual = data - (decoder_basis @ coded).squeeze(-1)
    return residual.square().sum(-1).mean()


class StateDependentDecoder(nn.Module):
    """``s -> D(s)``: an MLP (paper Table III: [400, 300]) and modified Gram–Schmidt.

    Args:
        state_dim: Size of the state.
        data_dim: Size ``d`` of the data (the muscle activations).
        k: Number of synergies (columns of ``D``).
        hidden_sizes: Hidden layers, ReLU.
    """

    def __init__(
        self, state_dim: int, data_dim: int, k: int, hidden_sizes: Sequence[int] = (400, 300)
    ) -> None:
        super().__init__()
        if not 1 <= k <= data_dim:
            raise ValueError(f"k must be in [1, data_dim={data_dim}], got {k}")
        layers: list[nn.Module] = []
        width = state_dim
        for hidden in hidden_sizes:
            layers += [nn.Linear(width, hidden), nn.ReLU()]
            width = hidden
        layers.append(nn.Linear(width, data_dim * k))
        self.net = nn.Sequential(*layers)
        self.data_dim, self.k = data_dim, k

    def forward(self, states: Tensor) -> Tensor:
        """Orthonormal decoders ``(..., data_dim, k)`` at ``states`` ``(..., state_dim)``."""
        raw = self.net(states).reshape(*states.shape[:-1], self.data_dim, self.k)
        return modified_gram_schmidt(raw)


def fit_state_dependent_decoder(
    decoder: StateDependentDecoder,
    states: Tensor,
    data: Tensor,
    n_steps: int,
    *,
    batch_size: int = 256,
    lr: float = 3e-4,
    generator: torch.Generator | None = None,
    progress: bool = False,
) -> list[float]:
    """Train ``decoder`` on ``(state, data)`` pairs by Adam on :func:`reconstruction_loss`.

    Paper settings: lr 3e-4, batch 256, 50k iterations of 20 steps. Returns the batch losses.
    """
    if states.shape[0] != data.shape[0]:
        raise ValueError(
            f"states and data need the same rows, got {states.shape[0]}, {data.shape[0]}"
        )
    optimizer = torch.optim.Adam(decoder.parameters(), lr=lr)
    losses = []
    for _ in progress_bar(range(n_steps), desc="sd-sar decoder", disable=not progress, leave=False):
        index = torch.randint(states.shape[0], (batch_size,), generator=generator)
        loss = reconstruction_loss(decoder(states[index]), data[index])
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        losses.append(float(loss.detach()))
    return losses
