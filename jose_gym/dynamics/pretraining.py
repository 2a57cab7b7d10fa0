"""Fit a new dynamics model on a fixed set of transitions (the decoupled setting's pretraining).

``jose pretrain`` and the manifold benchmarks fit their models here, so that a benchmark's
model and the command's are the same computation: seed, then the model's initial weights, the
state normaliser set once from the whole training set (the data do not move, so a running
estimate would only lag), then ``updates`` Adam steps on uniform batches.

``device`` puts the model, its Adam state and the transitions on a GPU for the fit
(:func:`~jose_gym.dynamics.resolve_device`); the initial weights, the normaliser and the batch
indices are computed on the CPU whatever the device, and the fitted model comes back on the
CPU, so that :func:`~jose_gym.dynamics.save_dynamics` writes a file any machine reads. On a
GPU the dropout masks come from its own random stream, so a CUDA fit is not the CPU fit's
numbers, only as good.

Example:
    >>> import torch
    >>> states, actions = torch.randn(400, 4), torch.rand(400, 6) * 2 - 1
    >>> targets = actions[:, :3] + 0.1 * torch.randn(400, 3)
    >>> fit = pretrain_dynamics(states, actions, targets, rank=2, hidden_sizes=(16,),
    ...                         dropout=(0.1,), lr=3e-3, updates=50, batch_size=64, seed=0)
    >>> len(fit.losses), fit.model.rank, fit.losses[-1] < fit.losses[0]
    (50, 2, True)
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import torch

from jose_gym.dynamics.buffer import TransitionBuffer
from jose_gym.dynamics.device import resolve_device
from jose_gym.dynamics.network import ControlAffineDynamics
from jose_gym.dynamics.table_ii import TABLE_II
from jose_gym.dynamics.trainer import DynamicsTrainer

__all__ = ["PretrainResult", "pretrain_dynamics"]

Report = Callable[[int, list[float], float], None]
"""``report(updates_done, losses_so_far, seconds)``, called after each chunk of updates."""


@dataclass(frozen=True)
class PretrainResult:
    """A fitted model and how its fit went.

    Attributes:
        model: The model, in training mode (dropout on), on the CPU whatever device it was
            fitted on.
        losses: The NLL of every update (nats per transition; ``nan`` where skipped).
        skipped_steps: Updates skipped for a non-finite batch, loss or gradient.
        seconds: Wall time of the updates.
        device: The device the updates ran on.
    """

    model: ControlAffineDynamics
    losses: list[float]
    skipped_steps: int
    seconds: float
    device: torch.device = field(default_factory=lambda: torch.device("cpu"))


def pretrain_dynamics(
    states: np.ndarray | torch.Tensor,
    actions: np.ndarray | torch.Tensor,
    targets: np.ndarray | torch.Tensor,
    *,
    rank: int | None,
    hidden_sizes: Sequence[int] = TABLE_II.hidden_sizes,
    dropout: Sequence[float] = TABLE_II.dropout,
    lr: float,
    lr_schedule: str = "linear",
    updates: int,
    batch_size: int = 256,
    seed: int,
    progress: bool = False,
    report: Report | None = None,
    report_chunks: int = 5,
    device: str | torch.device = "cpu",
) -> PretrainResult:
    """Fit a new :class:`ControlAffineDynamics` on transitions ``(s, a, y')`` by maximum likelihood.

    Args:
        states: ``(N, state_dim)``.
        actions: ``(N, action_dim)``, the model's command space.
        targets: ``(N, target_dim)``.
        rank: Rank of ``G = L R``; ``None``: full rank.
        hidden_sizes: Hidden layers.
        dropout: MC-dropout rate of each hidden layer.
        lr: Adam's initial learning rate.
        lr_schedule: ``"linear"`` (to 0 over ``updates``) or ``"constant"``.
        updates: Adam steps.
        batch_size: Transitions per step.
        seed: Seeds the initial weights and dropout masks (torch's global RNG) and the batch
            draws (a generator of their own).
        progress: Show a progress bar with the running loss.
        report: Called after each of ``report_chunks`` chunks of updates (a long fit logs
            where no bar is shown); ``None``: one chunk, no calls.
        report_chunks: How many chunks ``report`` sees.
        device: Where the updates run: ``"cpu"`` (the default: the same numbers on every
            machine), ``"cuda"``, ``"cuda:N"`` or ``"auto"`` (CUDA when present); see the
            module docs. ``jose pretrain --device`` defaults to ``"auto"``.

    Returns:
        The model (on the CPU) and its losses.

    Raises:
        ValueError: For transitions of unequal counts, or none; for a device this machine
            lacks (before any work).
    """
    device = resolve_device(device)
    states, actions, targets = (torch.as_tensor(x) for x in (states, actions, targets))
    n = states.shape[0]
    if n == 0 or actions.shape[0] != n or targets.shape[0] != n:
        raise ValueError(
            f"need as many states, actions and targets, at least one: got {n}, "
            f"{actions.shape[0]}, {targets.shape[0]}"
        )
    torch.manual_seed(seed)
    model = ControlAffineDynamics(
        states.shape[1],
        targets.shape[1],
        actions.shape[1],
        rank=rank,
        hidden_sizes=tuple(hidden_sizes),
        dropout=tuple(dropout),
    )
    model.update_normalizer(states)
    model.to(device)
    buffer = TransitionBuffer(n, states.shape[1], actions.shape[1], targets.shape[1], device=device)
    buffer.add(states, actions, targets)
    trainer = DynamicsTrainer(
        model,
        lr=lr,
        lr_schedule=lr_schedule,
        total_steps=updates,
        batch_size=batch_size,
        update_normalizer=False,
    )
    generator = torch.Generator().manual_seed(seed)
    chunk = updates if report is None else max(1, updates // max(1, report_chunks))
    losses: list[float] = []
    start = time.perf_counter()
    while len(losses) < updates:
        steps = min(chunk, updates - len(losses))
        losses += trainer.fit(buffer, steps, progress=progress, generator=generator)
        if report is not None:
            report(len(losses), losses, time.perf_counter() - start)
    if device.type == "cuda":
        torch.cuda.synchronize(device)  # the wall time includes the queued work
    seconds = time.perf_counter() - start
    return PretrainResult(model.cpu(), losses, trainer.skipped_steps, seconds, device)
