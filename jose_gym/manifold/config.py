"""``ManifoldConfig``: the one set of settings of a JoSE manifold and its online learner.

The single wrapper, the vector wrapper, :class:`~jose_gym.manifold.LatentManifold` and
:class:`~jose_gym.manifold.OnlineDynamics` all read their settings from one frozen
:class:`ManifoldConfig`; the wrappers also take its fields as keyword arguments, which is how
``gymnasium.make("JoSE-PenTwirl-v0", rank=15, learn=False)`` reaches it. Each default below
carries its reason.

Example:
    >>> config = ManifoldConfig(rank=3, learn=False)
    >>> config.thompson, config.replace(thompson="off").thompson
    ('step', 'off')
    >>> ManifoldConfig.from_kwargs({"rnak": 3})
    Traceback (most recent call last):
    ...
    TypeError: unknown JoSE manifold setting 'rnak' (did you mean 'rank'?); the settings are: ...
"""

from __future__ import annotations

import dataclasses
import difflib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from jose_gym.dynamics.device import device_name
from jose_gym.dynamics.table_ii import TABLE_II
from jose_gym.manifold.basis import BASES, Basis

__all__ = ["THOMPSON_MODES", "ManifoldConfig", "ThompsonMode", "unknown_setting_error"]

ThompsonMode = Literal["step", "episode", "off"]
THOMPSON_MODES: tuple[str, ...] = ("step", "episode", "off")


def _int_at_least(name: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < minimum:
        raise ValueError(f"{name} must be an int >= {minimum}, got {value!r}")
    return int(value)


def unknown_setting_error(name: str, valid: Sequence[str], what: str) -> TypeError:
    """A ``TypeError`` for an unknown keyword ``name`` that names the nearest valid one.

    Example:
        >>> print(unknown_setting_error("leran", ["learn", "lr"], "JoSE manifold setting"))
        unknown JoSE manifold setting 'leran' (did you mean 'learn'?); the settings are: learn, lr
    """
    close = difflib.get_close_matches(name, valid, n=1, cutoff=0.5)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    return TypeError(f"unknown {what} {name!r}{hint}; the settings are: {', '.join(valid)}")


@dataclass(frozen=True, kw_only=True)
class ManifoldConfig:
    """Settings of a JoSE latent action manifold and of the online learning of its model.

    Attributes:
        rank: Manifold dimension ``k``. A new model is the low-rank ``G = L R`` of this rank
            (``None``: a full-rank model, one dimension per controlled DoF). A full-rank
            checkpoint serves any ``k``: its manifold is the top-``k`` row space of ``G(s)``
            (:func:`jose_gym.math.precoding.aligned_top_subspace`). Default 15: the paper's
            (Table II), and the effective rank of the MyoHand input matrix measured by finite
            differences (normalised singular values under 0.02 beyond the 15th). ``"auto"``:
            chosen from a full-rank pretrained model (``dynamics=`` a checkpoint path or a
            model): the smallest ``k`` that keeps 95% of its channel capacity at states drawn
            from its normaliser statistics (:func:`jose_gym.dynamics.rank_choice.choose_rank`,
            :mod:`jose_gym.math.rank_selection`); a new or low-rank model raises ``ValueError``.
        learn: Train the model online from the env's own transitions. Default ``True``, so
            that a wrapper around an env with no checkpoint gives a manifold that improves
            with no pretraining step. A registered latent id on its body's shipped manifold
            (its default) acts with ``learn=False`` instead, unless given
            (:func:`jose_gym.envs.latent.make_latent_env`).
        thompson: ``"step"`` (a fresh MC-dropout sample of the manifold every step, as
            JoSEPi acts), ``"episode"`` (one per episode) or ``"off"`` (the deterministic
            manifold, for evaluation). Default ``"step"``: the paper's Thompson sampling (a
            latent id on its shipped manifold: ``"off"`` unless given).
        basis: The basis of the manifold that latents weight: ``"symmetric"`` (the nearest
            orthonormal basis of the model's subspace) or ``"rows"`` (the unit-norm rows of
            ``R(s)``, the paper's). Default ``"symmetric"``: with the same model and the same
            continuity along episodes it reaches more of the simulator's per-state spread
            (:mod:`jose_gym.manifold.basis`).
        latent_scale: Gain before the squash ``tanh``. Default ``None``, i.e.
            ``sqrt(3 m / k)``: for a latent uniform in the box and unit-norm precoder
            columns, pre-activations have unit root-mean-square (strong, unsaturated muscles).
        hidden_sizes: Hidden layers of a new model. Default ``(400, 300)``: Table II. (A latent
            id makes a new model only with ``pretrained=False``; on its shipped manifold this
            setting is an error that says so.)
        dropout: MC-dropout rate after each hidden layer of a new model. Default
            ``(0.5, 0.5)``: Table II.
        buffer_size: Replay memory of online learning. Default 100 000 transitions (about
            10 MB of float32 on MyoHand).
        learning_starts: Transitions stored before the first update. Default 1000: a few
            episodes, so the first batches are not all from one.
        train_every: Env steps between training rounds. Default 500: see ``gradient_steps``.
        gradient_steps: Updates per round. Default 10: one update at batch 256 costs about
            ten MyoHand steps on a CPU, so the paper's one update per step inside ``step``
            would make a plain ``gymnasium.make`` user ten times slower; 10 every 500 steps
            costs about 20 %.
        batch_size: Transitions per update. Default 256: Table I.
        lr: Adam learning rate of online learning, constant. Default 1e-3, not the paper's
            1e-5: at this cadence the model sees thousands of updates, not millions.
        seed: Seeds a new model's weights, the fallback basis, the dropout samples and the
            batch draws. Default ``None``: fresh entropy.
        device: Where the online learner trains: the model, its Adam state and the replay
            memory (``"cpu"``, ``"cuda"``, ``"cuda:N"`` or ``"auto"``: CUDA if
            present; :func:`jose_gym.dynamics.resolve_device`). Acting always reads the numpy
            copy of the model on the CPU (refreshed after each round), and a saved checkpoint
            holds CPU tensors. A model passed as ``dynamics=`` is moved there in place. A device
            this machine lacks is an error when the wrapper is built. Default ``"cpu"``: 10
            updates of a small model every 500 steps gain little from a GPU, and the numbers
            stay the same on every machine (a GPU draws its own dropout masks).
        precoder_every: Env steps between evaluations of ``theta(s)`` for acting: 1 (exact)
            computes a fresh precoder at every step; ``N > 1`` (approximate, opt-in): each env
            computes it at the first step of every episode and then every ``N`` steps, and
            holds it in between (per env in the vector path, where a sub-env that resets gets
            a fresh one at its next step), so the manifold lags the state by up to ``N - 1``
            steps. A held step skips all the precoder work (the network pass, the MC-dropout
            masks, the guard, the basis and the top-``k`` subspace); only the map
            ``tanh(scale * theta z)`` remains. With ``thompson="step"`` each refresh is a
            fresh MC-dropout sample and a held precoder is not resampled. Online learning
            keeps the schedule: a training round (or ``refresh()``) reaches acting at each
            env's next refresh, at most ``N - 1`` steps later. Default 1: exact, and issue 9
            admits approximate modes only opt-in. Measured on PenTwirl with the shipped
            manifold (``benchmarks/RESULTS.md``, "Held precoder (opt-in)"): the distance of
            the acting manifold to the simulator's per-state input matrix rises from 0.291
            (exact) to 0.307, 0.341 and 0.395 at ``N`` = 2, 4 and 8 (the best static subspace:
            0.449), while the frozen overhead over a raw step falls from +59 % to +35 % and
            +26 % at ``N`` = 4 and 8 for one env, and from +28 % to +21 % and +18 % batched
            over 8 envs: most of the precoder's cost goes, but no ``N`` meets issue 9's +10 %
            and +5 %, since the rest of the wrapper's step costs about +16 % by itself there.
    """

    rank: int | Literal["auto"] | None = TABLE_II.rank
    learn: bool = True
    thompson: ThompsonMode = "step"
    basis: Basis = "symmetric"
    latent_scale: float | None = None
    hidden_sizes: tuple[int, ...] = TABLE_II.hidden_sizes
    dropout: tuple[float, ...] = TABLE_II.dropout
    buffer_size: int = 100_000
    learning_starts: int = 1_000
    train_every: int = 500
    gradient_steps: int = 10
    batch_size: int = 256
    lr: float = 1e-3
    seed: int | None = None
    device: str = "cpu"
    precoder_every: int = 1

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        if isinstance(self.rank, str) and self.rank != "auto":
            raise ValueError(f"rank must be an int >= 1, 'auto' or None, got {self.rank!r}")
        if self.rank is not None and self.rank != "auto":
            set_(self, "rank", _int_at_least("rank", self.rank, 1))
        if not isinstance(self.learn, bool | np.bool_):
            raise ValueError(f"learn must be True or False, got {self.learn!r}")
        set_(self, "learn", bool(self.learn))
        if self.thompson not in THOMPSON_MODES:
            raise ValueError(f"thompson must be one of {THOMPSON_MODES}, got {self.thompson!r}")
        if self.basis not in BASES:
            raise ValueError(f"basis must be one of {BASES}, got {self.basis!r}")
        if self.latent_scale is not None and not (
            isinstance(self.latent_scale, int | float) and self.latent_scale > 0
        ):
            raise ValueError(f"latent_scale must be positive or None, got {self.latent_scale!r}")
        set_(self, "hidden_sizes", tuple(self.hidden_sizes))
        set_(self, "dropout", tuple(float(p) for p in self.dropout))
        set_(self, "buffer_size", _int_at_least("buffer_size", self.buffer_size, 1))
        set_(self, "learning_starts", _int_at_least("learning_starts", self.learning_starts, 0))
        set_(self, "train_every", _int_at_least("train_every", self.train_every, 1))
        set_(self, "gradient_steps", _int_at_least("gradient_steps", self.gradient_steps, 0))
        set_(self, "batch_size", _int_at_least("batch_size", self.batch_size, 1))
        if not (isinstance(self.lr, int | float) and self.lr > 0):
            raise ValueError(f"lr must be positive, got {self.lr!r}")
        if self.seed is not None:
            set_(self, "seed", _int_at_least("seed", self.seed, 0))
        set_(self, "device", device_name(self.device))  # the name: the machine is checked later
        set_(self, "precoder_every", _int_at_least("precoder_every", self.precoder_every, 1))

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """The setting names, in order."""
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def from_kwargs(
        cls, kwargs: Mapping[str, Any], base: ManifoldConfig | None = None
    ) -> ManifoldConfig:
        """``base`` (default: the defaults) with the settings in ``kwargs`` replaced.

        Raises:
            TypeError: For a name that is not a setting; the message names the nearest one.
        """
        names = cls.names()
        for name in kwargs:
            if name not in names:
                raise unknown_setting_error(name, names, "JoSE manifold setting")
        return dataclasses.replace(base or cls(), **kwargs)

    def replace(self, **changes: Any) -> ManifoldConfig:
        """A copy with ``changes`` (unknown names raise as in :meth:`from_kwargs`)."""
        return ManifoldConfig.from_kwargs(changes, base=self)

    def as_kwargs(self) -> dict[str, Any]:
        """The settings as plain keyword arguments (tuples as lists: JSON-able, for specs)."""
        return {
            name: list(value) if isinstance(value, tuple) else value
            for name, value in dataclasses.asdict(self).items()
        }
