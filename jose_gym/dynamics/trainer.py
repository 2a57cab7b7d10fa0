"""Maximum-likelihood training of the dynamics model with Adam (paper appendix E-B4)."""

from __future__ import annotations

import contextlib
import copy
import math
from collections.abc import Iterator, Sequence
from typing import Any, NamedTuple

import torch
from torch import Tensor

from jose_gym.dynamics.buffer import TransitionBuffer
from jose_gym.dynamics.loss import gaussian_nll
from jose_gym.dynamics.network import ControlAffineDynamics, DynamicsParams
from jose_gym.dynamics.table_ii import TABLE_II
from jose_gym.progress import progress_bar

_SCHEDULES = ("constant", "linear")


@contextlib.contextmanager
def autograd_enabled() -> Iterator[None]:
    """Autograd on, whatever the caller's context, and the caller's context back on exit.

    RL libraries often step their envs inside ``torch.no_grad()`` or
    ``torch.inference_mode()``; a dynamics model that trains (or is built, or stores
    transitions) during such a step would otherwise lose its graph ("element 0 of tensors does
    not require grad") or turn its weights and buffers into inference tensors that no later
    update may touch. Usable as a decorator.

    Example:
        >>> with torch.inference_mode():
        ...     with autograd_enabled():
        ...         x = torch.ones(1, requires_grad=True)
        ...         (2 * x).sum().backward()
        ...     print(torch.is_grad_enabled(), x.grad.tolist())
        False [2.0]
    """
    with torch.inference_mode(False), torch.enable_grad():
        yield


class NLLUpdate(NamedTuple):
    """Outcome of :func:`nll_update`.

    Attributes:
        loss: Batch NLL in nats per transition (``nan`` for a skipped non-finite batch).
        applied: Whether the parameters were updated.
        params: The channel parameters of the training pass (one MC dropout sample per
            state, before the update), detached; ``None`` for a skipped non-finite batch.
    """

    loss: float
    applied: bool
    params: DynamicsParams | None


class NLLForward(NamedTuple):
    """The forward half of :func:`nll_update` (see :func:`nll_forward`)."""

    loss: Tensor | None
    params: DynamicsParams | None


@autograd_enabled()
def nll_forward(
    model: ControlAffineDynamics,
    states: Tensor,
    actions: Tensor,
    targets: Tensor,
    *,
    masks: Sequence[Tensor | None] | None = None,
    update_normalizer: bool = True,
) -> NLLForward:
    """The training pass of :func:`nll_update`: loss (with graph) and detached parameters.

    A batch with a non-finite entry gives ``NLLForward(None, None)``.
    """
    device, dtype = model.head.weight.device, model.dtype
    s, a, y = (
        torch.as_tensor(t).to(device=device, dtype=dtype) for t in (states, actions, targets)
    )
    if not (torch.isfinite(s).all() and torch.isfinite(a).all() and torch.isfinite(y).all()):
        return NLLForward(None, None)
    if update_normalizer:
        model.update_normalizer(s)
    params = model(s, stochastic=True, masks=masks)
    detached = DynamicsParams(*(None if t is None else t.detach() for t in params))
    return NLLForward(gaussian_nll(params, a, y), detached)


@autograd_enabled()
def nll_step(
    model: ControlAffineDynamics,
    optimizer: torch.optim.Optimizer,
    forward: NLLForward,
    *,
    max_grad_norm: float | None = None,
) -> NLLUpdate:
    """The backward half of :func:`nll_update`: gradient, clipping, optimiser step."""
    if forward.loss is None:
        return NLLUpdate(math.nan, False, None)
    value = float(forward.loss.detach())
    if not math.isfinite(value):
        return NLLUpdate(value, False, forward.params)
    optimizer.zero_grad(set_to_none=True)
    forward.loss.backward()
    if max_grad_norm is None:  # the norm alone: clipping at inf would rescale every gradient by 1
        grads = [p.grad for p in model.parameters() if p.grad is not None]
        grad_norm = torch.nn.utils.get_total_norm(grads)
    else:
        grad_norm = torch.nn.utils.clip_grad_norm_(model.parameters(), max_grad_norm)
    if not torch.isfinite(grad_norm):
        optimizer.zero_grad(set_to_none=True)
        return NLLUpdate(value, False, forward.params)
    optimizer.step()
    return NLLUpdate(value, True, forward.params)


def nll_update(
    model: ControlAffineDynamics,
    optimizer: torch.optim.Optimizer,
    states: Tensor,
    actions: Tensor,
    targets: Tensor,
    *,
    max_grad_norm: float | None = None,
    update_normalizer: bool = True,
) -> NLLUpdate:
    """One optimiser step on the Gaussian NLL of a batch, skipping non-finite trouble.

    Inputs are cast to the model's dtype and device. A batch with a non-finite entry is left
    untouched (loss ``nan``); a non-finite loss or gradient norm (overflow) skips the parameter
    update. The running input normaliser takes the batch's states first (if
    ``update_normalizer``, and only for a finite batch). The two halves,
    :func:`nll_forward` and :func:`nll_step`, can run apart (JoSEPi overlaps the second with
    its SAC update).

    Args:
        model: The dynamics model (trained in place, MC dropout on).
        optimizer: Optimiser over ``model``'s parameters.
        states, actions, targets: The batch ``(s, a, y')``.
        max_grad_norm: Clip of the global gradient norm; ``None`` = no clipping.
        update_normalizer: Merge the batch's states into the input statistics.

    Returns:
        :class:`NLLUpdate`: the loss, whether it was applied, and the pass's parameters (an
        agent reuses them as a posterior sample of the channel at ``states``).
    """
    forward = nll_forward(model, states, actions, targets, update_normalizer=update_normalizer)
    return nll_step(model, optimizer, forward, max_grad_norm=max_grad_norm)


class _LinearDecay:
    """Learning-rate factor ``max(0, 1 - step / horizon)``; a class, so trainers pickle."""

    def __init__(self, horizon: float) -> None:
        self.horizon = horizon

    def __call__(self, step: int) -> float:
        return max(0.0, 1.0 - step / self.horizon)


class DynamicsTrainer:
    """Adam on the Gaussian NLL, with MC dropout on during training.

    Paper defaults (Table II): lr 1e-5, linearly decayed to 0 when learned alongside the
    policy (``lr_schedule="linear"``, ``total_steps`` = planned updates), constant when
    learned from a static play buffer. A step whose batch, loss or gradient norm is not finite
    is skipped (no parameter or schedule update) and counted in :attr:`skipped_steps`.

    Args:
        model: The dynamics model to train (in place).
        lr: Adam learning rate (the initial one for the linear schedule).
        lr_schedule: ``"constant"`` or ``"linear"`` (decay to 0 at ``total_steps`` updates).
        total_steps: Number of updates of the linear schedule; required for ``"linear"``.
        batch_size: Batch size of :meth:`fit`.
        max_grad_norm: Clip the global gradient norm to this value; ``None`` = no clipping.
        update_normalizer: Merge each training batch's states into the model's running input
            normaliser before the update. Set ``False`` to manage it yourself with
            ``model.update_normalizer``.

    Attributes:
        skipped_steps: Number of skipped non-finite steps.
        num_updates: Number of applied updates.

    Example:
        >>> model = ControlAffineDynamics(3, 2, 4, rank=2, hidden_sizes=(16,), dropout=(0.0,))
        >>> buf = TransitionBuffer(100, state_dim=3, action_dim=4, target_dim=2)
        >>> buf.add(torch.randn(100, 3), torch.rand(100, 4), torch.randn(100, 2))
        >>> trainer = DynamicsTrainer(model, lr=1e-3, batch_size=32)
        >>> losses = trainer.fit(buf, 5, generator=torch.Generator().manual_seed(0))
        >>> len(losses), trainer.num_updates
        (5, 5)
    """

    def __init__(
        self,
        model: ControlAffineDynamics,
        *,
        lr: float = TABLE_II.learning_rate,
        lr_schedule: str = "constant",
        total_steps: int | None = None,
        batch_size: int = 256,
        max_grad_norm: float | None = None,
        update_normalizer: bool = True,
    ) -> None:
        if not isinstance(model, ControlAffineDynamics):
            raise TypeError(f"model must be a ControlAffineDynamics, got {type(model).__name__}")
        if not lr > 0:
            raise ValueError(f"lr must be positive, got {lr!r}")
        if lr_schedule not in _SCHEDULES:
            raise ValueError(f"lr_schedule must be one of {_SCHEDULES}, got {lr_schedule!r}")
        if lr_schedule == "linear" and (
            isinstance(total_steps, bool) or not isinstance(total_steps, int) or total_steps < 1
        ):
            raise ValueError(
                f"lr_schedule='linear' needs total_steps, a positive int, got {total_steps!r}"
            )
        if isinstance(batch_size, bool) or not isinstance(batch_size, int) or batch_size < 1:
            raise ValueError(f"batch_size must be a positive int, got {batch_size!r}")
        if max_grad_norm is not None and not max_grad_norm > 0:
            raise ValueError(f"max_grad_norm must be positive or None, got {max_grad_norm!r}")
        self.model = model
        self.lr_schedule = lr_schedule
        self.total_steps = total_steps
        self.batch_size = batch_size
        self.max_grad_norm = max_grad_norm
        self.update_normalizer = update_normalizer
        self.skipped_steps = 0
        self.num_updates = 0
        self.optimizer = torch.optim.Adam(model.parameters(), lr=lr)
        horizon = float(total_steps) if lr_schedule == "linear" else math.inf  # type: ignore[arg-type]
        factor = _LinearDecay(horizon)
        self.scheduler = torch.optim.lr_scheduler.LambdaLR(self.optimizer, factor)

    @property
    def lr(self) -> float:
        """Current learning rate."""
        return float(self.optimizer.param_groups[0]["lr"])

    def step(self, states: Tensor, actions: Tensor, targets: Tensor) -> float:
        """One Adam update on a batch; returns the batch NLL (nats per transition).

        Inputs are cast to the model's dtype and device. A batch with a non-finite entry is
        skipped untouched (returns ``nan``); a non-finite loss or gradient norm (overflow)
        skips the parameter update (returns that loss). Skips are counted in
        :attr:`skipped_steps`.
        """
        loss, applied, _ = nll_update(
            self.model,
            self.optimizer,
            states,
            actions,
            targets,
            max_grad_norm=self.max_grad_norm,
            update_normalizer=self.update_normalizer,
        )
        if not applied:
            self.skipped_steps += 1
            return loss
        self.scheduler.step()
        self.num_updates += 1
        return loss

    def fit(
        self,
        buffer: TransitionBuffer,
        n_steps: int,
        *,
        progress: bool = False,
        generator: torch.Generator | None = None,
    ) -> list[float]:
        """Runs ``n_steps`` updates on batches drawn uniformly from ``buffer``.

        Args:
            buffer: Source of transitions.
            n_steps: Number of batches (skipped steps included).
            progress: Show a tqdm progress bar with the running loss.
            generator: Randomness of the batch draws (dropout masks use torch's global RNG).

        Returns:
            The loss of every step.
        """
        if isinstance(n_steps, bool) or not isinstance(n_steps, int) or n_steps < 0:
            raise ValueError(f"n_steps must be a non-negative int, got {n_steps!r}")
        losses: list[float] = []
        bar = progress_bar(total=n_steps, desc="dynamics", disable=not progress, leave=False)
        try:
            for i in range(n_steps):
                losses.append(self.step(*buffer.sample(self.batch_size, generator)))
                bar.update(1)
                if progress and (i % 50 == 0 or i == n_steps - 1):
                    bar.set_postfix(nll=f"{losses[-1]:.3f}", lr=f"{self.lr:.2e}")
        finally:
            bar.close()
        return losses

    def state_dict(self) -> dict[str, Any]:
        """The optimiser's and the schedule's states and the counters (copies), for
        :meth:`load_state_dict`; the model's weights are the model's own ``state_dict``.

        Example:
            >>> model = ControlAffineDynamics(3, 2, 4, rank=2, hidden_sizes=(8,), dropout=(0.0,))
            >>> buf = TransitionBuffer(16, state_dim=3, action_dim=4, target_dim=2)
            >>> buf.add(torch.randn(16, 3), torch.rand(16, 4), torch.randn(16, 2))
            >>> trainer = DynamicsTrainer(model, lr=1e-3, batch_size=8)
            >>> _ = trainer.fit(buf, 3, generator=torch.Generator().manual_seed(0))
            >>> twin = DynamicsTrainer(model, lr=1e-3, batch_size=8)
            >>> twin.load_state_dict(trainer.state_dict())
            >>> twin.num_updates, int(twin.optimizer.state_dict()["state"][0]["step"])
            (3, 3)
        """
        return copy.deepcopy(
            {
                "optimizer": self.optimizer.state_dict(),
                "scheduler": self.scheduler.state_dict(),
                "num_updates": self.num_updates,
                "skipped_steps": self.skipped_steps,
            }
        )

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Put back a :meth:`state_dict` (of a trainer of the same model layout)."""
        self.optimizer.load_state_dict(state["optimizer"])
        self.scheduler.load_state_dict(state["scheduler"])
        self.num_updates = int(state["num_updates"])
        self.skipped_steps = int(state["skipped_steps"])
