"""Preallocated ring buffer of transitions ``(s, a, y')`` for dynamics training."""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from jose_gym.dynamics.device import resolve_device


def _positive_int(name: str, value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"{name} must be a positive int, got {value!r}")
    return value


class TransitionBuffer:
    """Fixed-capacity FIFO store of transitions, float32, sampled uniformly with replacement.

    When full, new transitions overwrite the oldest ones. The memory lives on ``device``, so
    that a model training there draws its batches without a copy from the host; the batch
    indices are drawn on the CPU (from a CPU generator), so a seed gives the same batches on
    every device.

    Args:
        capacity: Maximum number of transitions kept.
        state_dim: Size of a state.
        action_dim: Size of an action.
        target_dim: Size of a target ``y'``.
        device: Where the transitions are kept (:func:`~jose_gym.dynamics.resolve_device`);
            default the CPU.

    Attributes:
        device: That device, resolved.

    Example:
        >>> buf = TransitionBuffer(100, state_dim=3, action_dim=2, target_dim=4)
        >>> buf.add(np.zeros((10, 3)), np.zeros((10, 2)), np.zeros((10, 4)))
        >>> len(buf)
        10
        >>> s, a, y = buf.sample(5, torch.Generator().manual_seed(0))
        >>> s.shape, a.shape, y.shape, s.dtype
        (torch.Size([5, 3]), torch.Size([5, 2]), torch.Size([5, 4]), torch.float32)
    """

    def __init__(
        self,
        capacity: int,
        state_dim: int,
        action_dim: int,
        target_dim: int,
        *,
        device: str | torch.device = "cpu",
    ) -> None:
        self.capacity = _positive_int("capacity", capacity)
        self.state_dim = _positive_int("state_dim", state_dim)
        self.action_dim = _positive_int("action_dim", action_dim)
        self.target_dim = _positive_int("target_dim", target_dim)
        self.device = resolve_device(device)
        like = {"dtype": torch.float32, "device": self.device}
        self._states = torch.zeros(capacity, state_dim, **like)
        self._actions = torch.zeros(capacity, action_dim, **like)
        self._targets = torch.zeros(capacity, target_dim, **like)
        self._next = 0
        self._size = 0

    def __len__(self) -> int:
        return self._size

    def _as_rows(self, name: str, value: object, width: int) -> Tensor:
        if isinstance(value, Tensor):
            t = value.detach().to(device=self.device, dtype=torch.float32)
        elif isinstance(value, np.ndarray | list | tuple):
            t = torch.as_tensor(np.asarray(value, dtype=np.float32)).to(self.device)
        else:
            raise TypeError(
                f"{name} must be a numpy array or torch tensor, got {type(value).__name__}"
            )
        if t.ndim == 1:
            t = t.unsqueeze(0)
        if t.ndim != 2 or t.shape[1] != width:
            raise ValueError(
                f"{name} must have shape [batch, {width}] (or [{width}] for one transition), "
                f"got {tuple(t.shape)}"
            )
        return t

    def add(self, states: object, actions: object, targets: object) -> None:
        """Appends a batch of transitions (numpy arrays or tensors, one row per transition).

        Raises:
            ValueError: On wrong widths, unequal batch sizes or non-finite values.
        """
        s = self._as_rows("states", states, self.state_dim)
        a = self._as_rows("actions", actions, self.action_dim)
        y = self._as_rows("targets", targets, self.target_dim)
        if not (s.shape[0] == a.shape[0] == y.shape[0]):
            raise ValueError(
                "states, actions and targets need the same batch size, got "
                f"{s.shape[0]}, {a.shape[0]}, {y.shape[0]}"
            )
        for name, t in (("states", s), ("actions", a), ("targets", y)):
            if not torch.isfinite(t).all():
                raise ValueError(f"{name} contain non-finite values; drop those transitions")
        n = s.shape[0]
        if n > self.capacity:  # only the newest `capacity` rows survive
            s, a, y = s[-self.capacity :], a[-self.capacity :], y[-self.capacity :]
            n = self.capacity
        idx = ((self._next + torch.arange(n)) % self.capacity).to(self.device)
        self._states[idx] = s
        self._actions[idx] = a
        self._targets[idx] = y
        self._next = (self._next + n) % self.capacity
        self._size = min(self._size + n, self.capacity)

    def sample(
        self, batch_size: int, generator: torch.Generator | None = None
    ) -> tuple[Tensor, Tensor, Tensor]:
        """Draws ``batch_size`` transitions uniformly with replacement.

        Args:
            batch_size: Number of transitions.
            generator: Source of randomness (CPU generator); ``None`` uses torch's global one.

        Returns:
            ``(states, actions, targets)`` float32 tensors (copies) on :attr:`device`.
        """
        batch_size = _positive_int("batch_size", batch_size)
        if self._size == 0:
            raise ValueError("cannot sample from an empty TransitionBuffer; add transitions first")
        idx = torch.randint(self._size, (batch_size,), generator=generator).to(self.device)
        return self._states[idx], self._actions[idx], self._targets[idx]

    def contents(self) -> tuple[Tensor, Tensor, Tensor]:
        """Views ``(states, actions, targets)`` of all stored transitions (storage order)."""
        n = self._size
        return self._states[:n], self._actions[:n], self._targets[:n]

    def state_dict(self) -> dict[str, Tensor | int]:
        """The stored transitions and the write position, on the CPU (copies): what
        :meth:`load_state_dict` needs to give back this buffer exactly.

        Example:
            >>> buf = TransitionBuffer(4, state_dim=1, action_dim=1, target_dim=1)
            >>> for start in (0.0, 3.0):  # the second batch wraps around
            ...     rows = np.arange(start, start + 3)[:, None]
            ...     buf.add(rows, np.zeros((3, 1)), np.zeros((3, 1)))
            >>> twin = TransitionBuffer(4, state_dim=1, action_dim=1, target_dim=1)
            >>> twin.load_state_dict(buf.state_dict())
            >>> twin.contents()[0].flatten().tolist(), len(twin)
            ([4.0, 5.0, 2.0, 3.0], 4)
        """
        states, actions, targets = (t.detach().cpu().clone() for t in self.contents())
        return {
            "states": states,
            "actions": actions,
            "targets": targets,
            "next": self._next,
            "size": self._size,
        }

    def load_state_dict(self, state: dict[str, Tensor | int]) -> None:
        """Put back a :meth:`state_dict` (of a buffer of the same capacity and widths).

        Raises:
            ValueError: If its capacity or widths differ from this buffer's.
        """
        size, position = int(state["size"]), int(state["next"])
        widths = (self.state_dim, self.action_dim, self.target_dim)
        rows = [state[name] for name in ("states", "actions", "targets")]
        shapes = [tuple(t.shape) for t in rows]  # type: ignore[union-attr]
        fits = size <= self.capacity and 0 <= position < self.capacity
        if shapes != [(size, w) for w in widths] or not fits:
            raise ValueError(
                f"a saved buffer of {size} rows of widths {shapes} (write position {position}) "
                f"does not fit this one (capacity {self.capacity}, widths {widths}); load it "
                "into a buffer made with the same settings"
            )
        for target, saved in zip((self._states, self._actions, self._targets), rows, strict=True):
            target[:size] = saved.to(device=self.device, dtype=torch.float32)  # type: ignore[union-attr]
        self._next, self._size = position, size
