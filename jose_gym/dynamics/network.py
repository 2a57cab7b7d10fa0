"""Control-affine Gaussian dynamics network ``p(y'|s, a) = N(f(s) + G(s) a, Q(s))``.

A multilayer perceptron ``psi`` maps the (running-normalised) state to the channel
parameters: the drift ``f(s)``, the input matrix ``G(s)`` (directly, or as low-rank factors
``L(s) R(s)``) and the diagonal noise ``Q(s) = diag(noise_std^2)`` with
``noise_std = softplus(q~) + min_std``. The small floor ``min_std`` (default 1e-6) keeps the
whitened channel ``Q^-1/2 G`` and the Gaussian log-density finite when ``softplus(q~)``
underflows; it is far below any physical velocity noise.

Dropout is Monte Carlo dropout (Gal and Ghahramani, 2016) and is controlled only by the
``stochastic`` argument, never by ``module.train()`` / ``module.eval()``: each stochastic pass
draws a fresh dropout mask per state, i.e. one sample of the dynamics parameters from the
implicit posterior. Masks are drawn per sample in order, so ``sample_params(states, K)`` uses
exactly the masks of ``K`` successive stochastic passes under the same random state, but
evaluates the network in one batched pass over ``K * batch`` rows.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from jose_gym.dynamics.normalizer import RunningNormalizer
from jose_gym.dynamics.table_ii import TABLE_II
from jose_gym.math import precoding


class DynamicsParams(NamedTuple):
    """Parameters of the Gaussian channel at a batch of states.

    Attributes:
        drift: ``f(s)``, shape ``[..., n]``.
        input_matrix: ``G(s)``, shape ``[..., n, m]`` (``L @ R`` in the low-rank variant).
        noise_std: Square root of the diagonal of ``Q(s)``, shape ``[..., n]``.
        left: ``L(s)``, shape ``[..., n, k]``, or ``None`` for a full-rank model.
        right: ``R(s)``, shape ``[..., k, m]``, or ``None`` for a full-rank model.

    Example:
        >>> p = DynamicsParams(torch.zeros(2), torch.eye(2, 3), torch.full((2,), 0.5))
        >>> p.predict_mean(torch.tensor([1.0, 2.0, 3.0])).tolist(), p.noise_var.tolist()
        ([1.0, 2.0], [0.25, 0.25])
    """

    drift: Tensor
    input_matrix: Tensor
    noise_std: Tensor
    left: Tensor | None = None
    right: Tensor | None = None

    def predict_mean(self, actions: Tensor) -> Tensor:
        """Mean next target ``f + G a`` for actions of shape ``[..., m]``.

        In the low-rank variant it is computed as ``f + L (R a)``: the same value, without
        the ``n x m`` product in the gradient.
        """
        a = actions.unsqueeze(-1)
        if self.left is not None and self.right is not None:
            return self.drift + (self.left @ (self.right @ a)).squeeze(-1)
        return self.drift + (self.input_matrix @ a).squeeze(-1)

    @property
    def noise_var(self) -> Tensor:
        """Diagonal of ``Q(s)``, shape ``[..., n]``."""
        return self.noise_std**2


@dataclass(frozen=True)
class HeadLayout:
    """Where each channel parameter lies in the output of the model's linear head.

    The one definition of the head's layout: the torch model splits its head with it and the
    numpy :class:`~jose_gym.dynamics.snapshot.PrecoderSnapshot` copies the rows it needs with
    it. The head is ``f (n)``, then ``L (n x k)`` and ``R (k x m)`` (low rank) or ``G (n x m)``
    (full rank), each row-major, then ``q~ (n)``.

    Attributes:
        drift: ``f``. left: ``L`` (``None`` for full rank). right: ``R`` (``None`` for full
        rank). gain: ``G`` (``None`` for low rank). noise: ``q~``.
        size: Width of the head.

    Example:
        >>> layout = HeadLayout.of(target_dim=2, action_dim=3, rank=1)
        >>> layout.drift, layout.left, layout.right, layout.noise, layout.size
        (slice(0, 2, None), slice(2, 4, None), slice(4, 7, None), slice(7, 9, None), 9)
    """

    drift: slice
    left: slice | None
    right: slice | None
    gain: slice | None
    noise: slice
    size: int

    @classmethod
    def of(cls, target_dim: int, action_dim: int, rank: int | None) -> HeadLayout:
        """The layout for ``n = target_dim``, ``m = action_dim`` and ``rank`` (``None``: full)."""
        n, m, k = target_dim, action_dim, rank
        if k is None:
            return cls(slice(0, n), None, None, slice(n, n + n * m), *_tail(n + n * m, n))
        left = slice(n, n + n * k)
        right = slice(left.stop, left.stop + k * m)
        return cls(slice(0, n), left, right, None, *_tail(right.stop, n))

    @property
    def part_sizes(self) -> list[int]:
        """Widths of the head's parts in head order (``f, L, R, q~`` or ``f, G, q~``).

        ``torch.split`` of the head by these sizes gives the parts that slicing by the fields
        gives, the same values; its backward pass is one concatenation of the parts'
        gradients, where four slices of a ``(256, 976)`` head cost four zero-filled
        ``(256, 976)`` gradients and three sums of them in every JoSEPi update.
        """
        parts = (self.drift, self.left, self.right, self.gain, self.noise)
        return [part.stop - part.start for part in parts if part is not None]

    @property
    def precoder_rows(self) -> slice:
        """The head rows whose row space is the manifold: ``R`` (low rank), else ``G``."""
        return self.right if self.right is not None else self.gain  # type: ignore[return-value]


def _tail(start: int, n: int) -> tuple[slice, int]:
    return slice(start, start + n), start + n


def precoder_of(
    params: DynamicsParams, rank: int | None = None, reference: Tensor | None = None
) -> Tensor:
    """The manifold basis of channel parameters.

    Low rank: unit-norm rows of ``R``. Full rank: with ``rank=None`` unit-norm rows of
    ``Q^-1/2 G`` (one direction per target); with an int ``rank`` the top-``rank`` row space
    of ``G`` in the basis nearest ``reference``
    (:func:`jose_gym.math.precoding.aligned_top_subspace`).

    Returns:
        ``[..., m, k]``.
    """
    if params.right is not None:
        return precoding.normalized_row_basis(params.right)
    if rank is not None:
        if reference is None:
            raise ValueError("a full-rank model's top-rank manifold needs its reference basis")
        return precoding.aligned_top_subspace(params.input_matrix, rank, reference)
    whitened = precoding.whiten(params.input_matrix, params.noise_var)
    return precoding.normalized_row_basis(whitened)


MASK_SAMPLERS = ("uniform", "bits")
"""The ways :class:`ControlAffineDynamics` draws its MC dropout masks (its ``mask_sampler``)."""


def _mask_bits(p: float) -> int:
    """The fewest bits ``b`` in (1, 2, 4, 8) with ``p 2^b`` an integer (0 for ``p = 0``).

    Raises:
        ValueError: No 8 bits give the rate exactly (``p = 0.1``: use ``"uniform"``).
    """
    if p == 0.0:
        return 0
    for bits in (1, 2, 4, 8):
        if (p * 2**bits).is_integer():
            return bits
    raise ValueError(
        f"mask_sampler='bits' draws dropout rates that are multiples of 1/256 (0.5, 0.25, "
        f"...), got {p}; use mask_sampler='uniform'"
    )


def _bit_mask(rows: int, width: int, p: float, like: Tensor) -> Tensor:
    """An inverted-dropout mask ``[rows, width]`` from random bits (``mask_sampler="bits"``).

    ``b`` bits per unit (:func:`_mask_bits`) read as an integer ``c``, uniform on
    ``0 .. 2^b - 1``; the unit is kept where ``c >= p 2^b``, with probability exactly ``1 - p``,
    and scaled by ``1 / (1 - p)``. The bits come from int32 words of torch's generator
    (``random_`` over the whole int32 range), ``32 / b`` units a word, where the uniform
    sampler's ``torch.rand`` takes one generator output per unit: on PenTwirl's batch (256
    states, 700 hidden units, ``p = 0.5``) a draw of the masks took 0.54 ms of CPU time
    against 0.85 ms (medians of interleaved rounds on a loaded machine).
    """
    bits = _mask_bits(p)
    per_word = 32 // bits
    n = rows * width
    words = torch.empty((-(-n // per_word), 1), dtype=torch.int32, device=like.device).random_(
        -(2**31), 2**31
    )
    shifts = torch.arange(0, 32, bits, dtype=torch.int32, device=like.device)
    codes = ((words >> shifts) & (2**bits - 1)).view(-1)[:n]  # >> keeps the sign: masked off
    kept = codes >= round(p * 2**bits)
    return kept.view(rows, width).to(like.dtype).div_(1.0 - p)  # the uniform masks' values


def _as_int(name: str, value: Any, minimum: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"{name} must be an int >= {minimum}, got {value!r}")
    return value


class ControlAffineDynamics(nn.Module):
    """Learned control-affine Gaussian dynamics with MC dropout (paper appendix E-B).

    Each hidden layer is ``Linear -> LayerNorm -> ReLU -> dropout``. The head outputs
    ``f (n)``, then ``L (n x k)`` and ``R (k x m)`` when ``rank`` is an int (``G = L R``) or
    ``G (n x m)`` when ``rank`` is ``None``, then ``q~ (n)``.

    Args:
        state_dim: Size of the state input ``s``.
        target_dim: Size ``n`` of the predicted target ``y'`` (e.g. 23 joint velocities).
        action_dim: Size ``m`` of the action ``a`` (e.g. 39 muscles).
        rank: Rank ``k`` of the factorised input matrix, ``1 <= k <= min(n, m)``; ``None``
            gives a full ``n x m`` input matrix.
        hidden_sizes: Widths of the hidden layers (paper: ``(400, 300)``).
        dropout: Dropout rate after each hidden layer, one per layer (paper: ``(0.5, 0.5)``).
        clip: Clip of the normalised state (see :class:`RunningNormalizer`).
        min_std: Floor added to ``softplus(q~)``.
        mask_sampler: How MC dropout masks are drawn: ``"uniform"`` (a float uniform per unit,
            kept where ``u >= p``) or ``"bits"`` (``b`` random bits per unit, ``b`` the fewest
            of 1, 2, 4 or 8 that make ``p 2^b`` an integer, kept where they read at least
            ``p 2^b``): the same Bernoulli masks in distribution, from another random stream,
            with 32 / ``b`` units to one 32-bit draw instead of one (:data:`MASK_SAMPLERS`).
            A sampling choice, not part of the architecture: not in :attr:`config`.

    Example:
        >>> model = ControlAffineDynamics(4, 6, 10, rank=3, hidden_sizes=(32, 32))
        >>> s, a = torch.randn(5, 4), torch.rand(5, 10) * 2 - 1
        >>> params = model(s, stochastic=False)
        >>> params.input_matrix.shape, params.right.shape
        (torch.Size([5, 6, 10]), torch.Size([5, 3, 10]))
        >>> model.sample_params(s, 7).drift.shape
        torch.Size([7, 5, 6])
        >>> model.precoder(s).shape
        torch.Size([5, 10, 3])
        >>> mean, var = model.predict(s, a, n_samples=20)
        >>> mean.shape, bool((var > 0).all())
        (torch.Size([5, 6]), True)
    """

    mask_sampler: str = "uniform"  # models pickled before the setting existed

    def __init__(
        self,
        state_dim: int,
        target_dim: int,
        action_dim: int,
        *,
        rank: int | None = TABLE_II.rank,
        hidden_sizes: Sequence[int] = TABLE_II.hidden_sizes,
        dropout: Sequence[float] = TABLE_II.dropout,
        clip: float | None = 10.0,
        min_std: float = 1e-6,
        mask_sampler: str = "uniform",
    ) -> None:
        super().__init__()
        self.state_dim = _as_int("state_dim", state_dim)
        self.target_dim = _as_int("target_dim", target_dim)
        self.action_dim = _as_int("action_dim", action_dim)
        if rank is not None:
            rank = _as_int("rank", rank)
            if rank > min(target_dim, action_dim):
                raise ValueError(
                    f"rank must be at most min(target_dim, action_dim) = "
                    f"{min(target_dim, action_dim)}, got {rank}; use a smaller rank or rank=None "
                    "for a full-rank input matrix"
                )
        self.rank = rank
        hidden = [_as_int("hidden_sizes entry", h) for h in hidden_sizes]
        rates = [float(p) for p in dropout]
        if len(rates) != len(hidden):
            raise ValueError(
                f"dropout needs one rate per hidden layer: got {len(rates)} rates for "
                f"{len(hidden)} layers {hidden}"
            )
        for p in rates:
            if not 0.0 <= p < 1.0:
                raise ValueError(f"dropout rates must lie in [0, 1), got {rates}")
        if not min_std >= 0:
            raise ValueError(f"min_std must be non-negative, got {min_std!r}")
        self.hidden_sizes = tuple(hidden)
        self.dropout = tuple(rates)
        self.min_std = float(min_std)
        if mask_sampler not in MASK_SAMPLERS:
            raise ValueError(f"mask_sampler must be one of {MASK_SAMPLERS}, got {mask_sampler!r}")
        if mask_sampler == "bits":
            for p in rates:
                _mask_bits(p)  # raises for a rate no 8 bits can draw
        self.mask_sampler = mask_sampler

        self.normalizer = RunningNormalizer(state_dim, clip=clip)
        self.linears = nn.ModuleList()
        self.norms = nn.ModuleList()
        width = state_dim
        for h in hidden:
            self.linears.append(nn.Linear(width, h))
            self.norms.append(nn.LayerNorm(h))
            width = h
        self.head_layout = HeadLayout.of(target_dim, action_dim, rank)
        self.head = nn.Linear(width, self.head_layout.size)

    @property
    def config(self) -> dict[str, Any]:
        """Constructor kwargs as a JSON-able dict: ``ControlAffineDynamics(**config)`` rebuilds."""
        return {
            "state_dim": self.state_dim,
            "target_dim": self.target_dim,
            "action_dim": self.action_dim,
            "rank": self.rank,
            "hidden_sizes": list(self.hidden_sizes),
            "dropout": list(self.dropout),
            "clip": self.normalizer.clip,
            "min_std": self.min_std,
        }

    @property
    def dtype(self) -> torch.dtype:
        """Floating dtype of the network weights."""
        return self.head.weight.dtype

    def _check_states(self, states: Tensor) -> None:
        if not isinstance(states, Tensor):
            raise TypeError(
                f"states must be a torch.Tensor, got {type(states).__name__}; use torch.as_tensor"
            )
        if states.ndim < 1 or states.shape[-1] != self.state_dim:
            raise ValueError(
                f"states must have shape [..., {self.state_dim}], got {tuple(states.shape)}"
            )
        if states.dtype != self.dtype:
            raise TypeError(
                f"states are {states.dtype} but the model is {self.dtype}; cast the states with "
                f".to({self.dtype}) or the model with .to({states.dtype})"
            )

    def update_normalizer(self, states: Tensor) -> None:
        """Merges ``states[..., state_dim]`` into the running input statistics."""
        if not isinstance(states, Tensor):
            raise TypeError(
                f"states must be a torch.Tensor, got {type(states).__name__}; use torch.as_tensor"
            )
        self.normalizer.update(states)

    def _masks(self, n_passes: int, rows: int, like: Tensor) -> list[Tensor | None]:
        """Inverted-dropout masks ``[n_passes * rows, h]`` per layer, drawn pass by pass.

        On the CPU each pass draws the uniforms of all its layers in one ``torch.rand`` call,
        split into the layers' masks: the same numbers as one call per layer (the CPU
        generator fills a tensor element by element, so one draw of ``a + b`` numbers is a
        draw of ``a`` and then of ``b``; ``tests/test_josepi_exact_savings.py`` checks it), one
        call fewer a layer. CUDA's generator advances by a per-launch offset, so there each
        layer keeps its own call (the same stream as before). One pass needs no
        concatenation (it copied both masks in every JoSEPi update).
        """
        layers = [i for i, p in enumerate(self.dropout) if p > 0.0]
        sizes = [(rows, self.hidden_sizes[i]) for i in layers]
        per_pass: list[list[Tensor]] = [[] for _ in self.dropout]
        for _ in range(n_passes if layers else 0):
            if self.mask_sampler == "bits":
                for i, (r, h) in zip(layers, sizes, strict=True):
                    per_pass[i].append(_bit_mask(r, h, self.dropout[i], like))
                continue
            if like.device.type == "cpu":
                widths = [r * h for r, h in sizes]
                uniforms = torch.rand(sum(widths), dtype=like.dtype, device=like.device)
                parts = uniforms.split(widths)
                draws = [u.view(size) for u, size in zip(parts, sizes, strict=True)]
            else:
                draws = [torch.rand(size, dtype=like.dtype, device=like.device) for size in sizes]
            for i, u in zip(layers, draws, strict=True):
                p = self.dropout[i]
                per_pass[i].append(u.ge_(p).div_(1.0 - p))  # (u >= p).to(dtype) / (1 - p)
        return [
            None if not ms else ms[0] if len(ms) == 1 else torch.cat(ms, dim=0) for ms in per_pass
        ]

    def _hidden(self, flat: Tensor, masks: Sequence[Tensor | None]) -> Tensor:
        h = self.normalizer(flat)
        for linear, norm, mask in zip(self.linears, self.norms, masks, strict=True):
            h = F.relu(norm(linear(h)))
            if mask is not None:
                h = h * mask
        return h

    def _right_factor(self, flat: Tensor, masks: Sequence[Tensor | None]) -> Tensor:
        """Only ``R`` (``[rows, k, m]``) of a low-rank model: the head rows of ``R`` alone."""
        rows = self.head_layout.right
        h = self._hidden(flat, masks)
        right = F.linear(h, self.head.weight[rows], self.head.bias[rows])
        return right.reshape(-1, self.rank, self.action_dim)

    def _params(self, flat: Tensor, masks: Sequence[Tensor | None]) -> DynamicsParams:
        out = self.head(self._hidden(flat, masks))
        n, m, k = self.target_dim, self.action_dim, self.rank
        parts = out.split(self.head_layout.part_sizes, dim=1)  # HeadLayout.part_sizes
        if k is None:
            f, gain, q = parts
            return DynamicsParams(f, gain.reshape(-1, n, m), F.softplus(q) + self.min_std)
        f, left, right, q = parts
        left = left.reshape(-1, n, k)
        right = right.reshape(-1, k, m)
        return DynamicsParams(f, left @ right, F.softplus(q) + self.min_std, left, right)

    @staticmethod
    def _reshape(params: DynamicsParams, lead: Sequence[int]) -> DynamicsParams:
        return DynamicsParams(
            *(None if t is None else t.reshape(*lead, *t.shape[1:]) for t in params)
        )

    def draw_masks(self, rows: int) -> list[Tensor | None]:
        """MC dropout masks for ``rows`` states: what ``forward(stochastic=True)`` would draw.

        Drawing them first lets another thread run the pass without touching the RNG
        (``forward(states, masks=...)``).
        """
        like = self.head.weight
        return self._masks(1, rows, torch.empty(0, dtype=like.dtype, device=like.device))

    def forward(
        self,
        states: Tensor,
        *,
        stochastic: bool = True,
        masks: Sequence[Tensor | None] | None = None,
    ) -> DynamicsParams:
        """Channel parameters at ``states[..., state_dim]``.

        Args:
            states: States with any leading dimensions; dtype must match the model.
            stochastic: Draw one MC dropout mask per state (a posterior sample of the
                parameters). ``False`` turns dropout off: the deterministic mode.
            masks: Masks from :meth:`draw_masks` (for the flattened states) to use instead
                of drawing them; implies ``stochastic``.

        Returns:
            :class:`DynamicsParams` with the leading dimensions of ``states``.
        """
        self._check_states(states)
        lead = states.shape[:-1]
        flat = states.reshape(-1, self.state_dim)
        if masks is None:
            masks = (
                self._masks(1, flat.shape[0], flat) if stochastic else [None] * len(self.dropout)
            )
        return self._reshape(self._params(flat, masks), lead)

    def sample_params(self, states: Tensor, n_samples: int) -> DynamicsParams:
        """``n_samples`` MC dropout samples of the parameters per state, in one batched pass.

        Sample ``i`` uses the same masks as the ``i``-th of ``n_samples`` successive calls of
        ``forward(states, stochastic=True)`` from the same random state.

        Returns:
            :class:`DynamicsParams` with shape ``[n_samples, *states.shape[:-1], ...]``.
        """
        n_samples = _as_int("n_samples", n_samples)
        self._check_states(states)
        lead = states.shape[:-1]
        flat = states.reshape(-1, self.state_dim)
        rows = flat.shape[0]
        masks = self._masks(n_samples, rows, flat)
        tiled = (
            flat.unsqueeze(0).expand(n_samples, rows, self.state_dim).reshape(-1, self.state_dim)
        )
        return self._reshape(self._params(tiled, masks), (n_samples, *lead))

    def precoder(
        self,
        states: Tensor,
        *,
        n_samples: int | None = None,
        stochastic: bool = False,
        rank: int | None = None,
    ) -> Tensor:
        """Manifold basis ``theta(s)`` (:func:`precoder_of`).

        Args:
            states: States ``[..., state_dim]``.
            n_samples: ``None`` for one precoder per state; an int for that many MC dropout
                samples per state (Thompson sampling of the manifold), in a leading dimension.
            stochastic: With ``n_samples=None``: draw one MC dropout sample per state
                (``True``) or use the deterministic network (``False``).
            rank: Full-rank models only: the manifold's dimension ``k`` (the top-``k`` row
                space of ``G``, aligned to :meth:`reference_subspace`); ``None``: one
                direction per target (rows of ``Q^-1/2 G``).

        Returns:
            ``[..., m, k]`` (``k = n`` for a full-rank model without ``rank``), with a leading
            ``n_samples`` dimension when sampling.

        Raises:
            ValueError: If ``rank`` is given for a low-rank model.
        """
        if rank is not None and self.rank is not None:
            raise ValueError(
                f"rank= picks the manifold of a full-rank model; this model has rank {self.rank}"
            )
        if self.rank is not None and n_samples is None:  # R alone: the cheap path for agents
            self._check_states(states)
            flat = states.reshape(-1, self.state_dim)
            masks = (
                self._masks(1, flat.shape[0], flat) if stochastic else [None] * len(self.dropout)
            )
            right = self._right_factor(flat, masks)
            basis = precoding.normalized_row_basis(right)
            return basis.reshape(*states.shape[:-1], *basis.shape[1:])
        if n_samples is None:
            params = self(states, stochastic=stochastic)
        else:
            params = self.sample_params(states, n_samples)
        reference = None if rank is None else self.reference_subspace(rank).to(self.dtype)
        return precoder_of(params, rank, reference)

    @torch.no_grad()
    def reference_subspace(self, rank: int) -> Tensor:
        """The basis a full-rank model's top-``rank`` manifold is aligned to, float64 ``(m, k)``.

        The top-``rank`` right singular vectors of the deterministic ``G`` at the input
        normaliser's mean state: a fixed frame of this model's own manifold, so that latent
        directions keep their meaning across states (it moves only when the model is trained).
        """
        if self.rank is not None:
            raise ValueError(f"only a full-rank model has a reference subspace (rank {self.rank})")
        centre = self.normalizer.mean.to(self.dtype)[None]
        g = self(centre, stochastic=False).input_matrix[0].double()
        if not torch.isfinite(g).all():
            raise ValueError("the model's input matrix at its mean state is not finite")
        return torch.linalg.svd(g, full_matrices=False).Vh[:rank].mT.contiguous()

    def predict(
        self, states: Tensor, actions: Tensor, *, n_samples: int | None = 50
    ) -> tuple[Tensor, Tensor]:
        """Predictive mean and variance of ``y'`` under the MC dropout mixture.

        With ``K`` samples ``mu_i = f_i + G_i a`` and ``sigma_i^2``: mean ``= mean_i mu_i``,
        variance ``= mean_i sigma_i^2 + mean_i (mu_i - mean)^2`` (aleatoric + epistemic).
        ``n_samples=None`` uses the deterministic parameters (variance ``= sigma^2``).

        Args:
            states: ``[..., state_dim]``.
            actions: ``[..., action_dim]``, same leading dimensions as ``states``.
            n_samples: Number ``K`` of dropout samples, or ``None``.

        Returns:
            ``(mean, variance)``, each ``[..., target_dim]``.
        """
        if actions.shape[:-1] != states.shape[:-1] or actions.shape[-1:] != (self.action_dim,):
            raise ValueError(
                f"actions must have shape {(*states.shape[:-1], self.action_dim)} to match the "
                f"states, got {tuple(actions.shape)}"
            )
        if n_samples is None:
            params = self(states, stochastic=False)
            return params.predict_mean(actions), params.noise_var
        params = self.sample_params(states, n_samples)
        means = params.predict_mean(actions.unsqueeze(0))
        mean = means.mean(dim=0)
        variance = params.noise_var.mean(dim=0) + ((means - mean) ** 2).mean(dim=0)
        return mean, variance

    def extra_repr(self) -> str:
        return (
            f"state_dim={self.state_dim}, target_dim={self.target_dim}, "
            f"action_dim={self.action_dim}, rank={self.rank}, dropout={self.dropout}, "
            f"min_std={self.min_std}"
        )
