"""Running input normalisation with float64 statistics.

The dynamics network sees ``clip((s - mean) / sqrt(var + eps), -clip, clip)``, where the mean
and (population) variance are running estimates over every state passed to
:meth:`RunningNormalizer.update`. Batches are merged with Chan et al.'s parallel form of
Welford's update, so the result equals the mean and variance of all batches concatenated.
The statistics live in buffers (saved in the ``state_dict``) and always stay in float64, also
after ``module.float()``: casting them to float32 would lose the precision that long runs need.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import Tensor, nn

_STAT_NAMES = ("mean", "var", "count")


class RunningNormalizer(nn.Module):
    """Running mean/variance normaliser for vectors of a fixed size.

    Before the first update the statistics are mean 0, variance 1 and count 0, so the
    normaliser only clips.

    Args:
        size: Length of the vectors (last dimension of the inputs).
        clip: Normalised values are clipped to ``[-clip, clip]``; ``None`` disables clipping.
        eps: Added to the variance before the square root, so constant inputs stay finite.

    Example:
        >>> norm = RunningNormalizer(2)
        >>> norm.update(torch.tensor([[0.0, 10.0], [2.0, 30.0]]))
        >>> norm.mean.tolist(), norm.var.tolist()
        ([1.0, 20.0], [1.0, 100.0])
        >>> norm(torch.tensor([[1.0, 30.0]])).tolist()
        [[0.0, 1.0]]
    """

    mean: Tensor
    var: Tensor
    count: Tensor

    def __init__(self, size: int, *, clip: float | None = 10.0, eps: float = 1e-8) -> None:
        super().__init__()
        if isinstance(size, bool) or not isinstance(size, int) or size < 1:
            raise ValueError(f"size must be a positive int, got {size!r}")
        if clip is not None and not clip > 0:
            raise ValueError(f"clip must be positive or None, got {clip!r}")
        if not eps >= 0:
            raise ValueError(f"eps must be non-negative, got {eps!r}")
        self.size = size
        self.clip = None if clip is None else float(clip)
        self.eps = float(eps)
        self.register_buffer("mean", torch.zeros(size, dtype=torch.float64))
        self.register_buffer("var", torch.ones(size, dtype=torch.float64))
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))

    def _check(self, x: Tensor) -> None:
        if not isinstance(x, Tensor):
            raise TypeError(
                f"expected a torch.Tensor, got {type(x).__name__}; wrap it in torch.as_tensor"
            )
        if x.shape[-1:] != (self.size,):
            raise ValueError(
                f"expected inputs with last dimension {self.size}, got shape {tuple(x.shape)}"
            )

    @torch.no_grad()
    def update(self, x: Tensor) -> None:
        """Merges a batch ``x[..., size]`` into the running statistics (Chan's parallel update).

        Args:
            x: Batch of vectors; all leading dimensions are treated as samples.

        Raises:
            ValueError: If the last dimension is not ``size`` or the batch has non-finite entries.
        """
        self._check(x)
        batch = x.detach().reshape(-1, self.size).to(device=self.mean.device, dtype=torch.float64)
        n_b = batch.shape[0]
        if n_b == 0:
            return
        if not torch.isfinite(batch).all():
            raise ValueError("normaliser update got non-finite values; drop those samples first")
        mean_b = batch.mean(dim=0)
        m2_b = ((batch - mean_b) ** 2).sum(dim=0)
        n_a = self.count
        total = n_a + n_b
        delta = mean_b - self.mean
        m2_a = self.var * n_a
        self.mean.add_(delta * (n_b / total))
        self.var.copy_((m2_a + m2_b + delta**2 * (n_a * n_b / total)) / total)
        self.count.copy_(total)

    def forward(self, x: Tensor) -> Tensor:
        """Normalises ``x[..., size]``; the result has the dtype and device of ``x``."""
        self._check(x)
        mean = self.mean.to(device=x.device, dtype=x.dtype)
        std = torch.sqrt(self.var + self.eps).to(device=x.device, dtype=x.dtype)
        out = (x - mean) / std
        if self.clip is not None:
            out = out.clamp(-self.clip, self.clip)
        return out

    def _apply(self, fn: Callable[[Tensor], Tensor], recurse: bool = True) -> RunningNormalizer:
        # Stats stay float64 under .float()/.half()/.to(dtype); device moves still apply.
        saved = {name: getattr(self, name) for name in _STAT_NAMES}
        super()._apply(fn, recurse)
        for name, old in saved.items():
            new = self._buffers[name]
            if new is not None and new.dtype != torch.float64:
                self._buffers[name] = old.to(device=new.device)
        return self

    def extra_repr(self) -> str:
        return f"size={self.size}, clip={self.clip}, eps={self.eps}"
