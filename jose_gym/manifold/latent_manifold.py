"""The machinery both JoSE wrappers share: from latent actions at physics states to muscles.

:class:`LatentManifold` serves ``batch`` envs of one body (1 for
:class:`jose_gym.JoSEActionWrapper`, ``num_envs`` for the vector path): it owns the dynamics
model (new, loaded or given; :func:`build_dynamics_model`), its online learner
(:class:`~jose_gym.manifold.online.OnlineDynamics`), the latent-to-inner map
(:class:`~jose_gym.manifold.action_map.LatentActionMap`), the precoder guard
(:class:`~jose_gym.manifold.guard.PrecoderGuard`) and the MC-dropout Thompson sampling of the
precoder (per step, per episode or off), all set by one
:class:`~jose_gym.manifold.config.ManifoldConfig`. With ``precoder_every=N > 1`` (approximate,
opt-in) acting holds each env's precoder for ``N`` steps from the start of its episode
(:meth:`LatentManifold.act`).

Example:
    >>> import numpy as np
    >>> from gymnasium import spaces
    >>> from jose_gym.body.mujoco_access import BodyLayout
    >>> layout = BodyLayout((0, 1, 2), (0,), state_dim=4, target_dim=1, action_dim=3)
    >>> config = ManifoldConfig(rank=1, hidden_sizes=(8,), dropout=(0.1,), seed=0)
    >>> manifold = LatentManifold(layout, spaces.Box(0.0, 1.0, (3,)), config=config)
    >>> inner, unit = manifold.act(np.zeros((1, 1), np.float32), np.zeros((1, 4), np.float32))
    >>> inner.round(3).tolist()
    [[0.5, 0.5, 0.5]]
"""

from __future__ import annotations

import copy
import os
from typing import Any

import numpy as np
import torch
from gymnasium import spaces

from jose_gym.body.mujoco_access import BodyLayout
from jose_gym.dynamics import (
    ControlAffineDynamics,
    autograd_enabled,
    load_dynamics,
    save_dynamics,
)
from jose_gym.dynamics.rank_choice import choose_rank
from jose_gym.manifold.action_map import LatentActionMap, box_action
from jose_gym.manifold.basis import apply_basis
from jose_gym.manifold.config import ManifoldConfig, ThompsonMode
from jose_gym.manifold.guard import PrecoderGuard
from jose_gym.manifold.online import OnlineDynamics

__all__ = ["DynamicsSource", "LatentManifold", "build_dynamics_model", "recorded_dynamics"]

_AUTO_RANK_STATES = 1024  # states drawn from a model's normaliser statistics for rank="auto"

DynamicsSource = str | os.PathLike[str] | ControlAffineDynamics | None
"""What a manifold's model comes from: ``None`` (new), a checkpoint path, or a model."""


@autograd_enabled()
def build_dynamics_model(
    dynamics: DynamicsSource, layout: BodyLayout, config: ManifoldConfig
) -> ControlAffineDynamics:
    """The dynamics model a JoSE wrapper runs on: new, loaded from a path, or given.

    Args:
        dynamics: ``None`` (a new model of ``config``'s rank, hidden sizes and dropout,
            weights seeded by its ``seed``), a checkpoint path, or a model.
        layout: The body layout the model must fit (state, target and action sizes).
        config: The settings; a low-rank checkpoint or model must have its rank (a
            full-rank one serves any rank up to its sizes: its top-``rank`` row space).

    Returns:
        The model, in float32.

    Raises:
        DynamicsCheckpointError: If the checkpoint is unreadable or made for other sizes.
        ValueError: If a model's sizes or rank do not fit, or ``rank="auto"`` without a
            full-rank model to choose it from.
        TypeError: If ``dynamics`` is of another type.
    """
    sizes = {
        "state_dim": layout.state_dim,
        "target_dim": layout.target_dim,
        "action_dim": layout.action_dim,
    }
    rank = config.rank
    if rank == "auto" and dynamics is None:
        raise ValueError(
            'rank="auto" chooses k from a fitted full-rank model: pass dynamics=<path of a '
            "full-rank checkpoint> (jose pretrain with a full rank) or a fitted full-rank "
            "ControlAffineDynamics, or give rank as an int"
        )
    if dynamics is None:
        with torch.random.fork_rng(devices=[]):
            if config.seed is not None:
                torch.manual_seed(config.seed)
            return ControlAffineDynamics(
                **sizes, rank=rank, hidden_sizes=config.hidden_sizes, dropout=config.dropout
            )
    if isinstance(dynamics, str | os.PathLike):
        model = load_dynamics(dynamics, **sizes)
        where = f"checkpoint {os.fspath(dynamics)}"
    elif isinstance(dynamics, ControlAffineDynamics):
        model = dynamics
        where = "the given model"
        found = {name: getattr(model, name) for name in sizes}
        if found != sizes:
            raise ValueError(
                f"the given model has sizes {found} but this env needs {sizes}; pass a "
                "model made for this env's body layout"
            )
    else:
        raise TypeError(
            "dynamics must be None, a checkpoint path or a ControlAffineDynamics, got "
            f"{type(dynamics).__name__}"
        )
    if rank == "auto":
        if model.rank is not None:
            raise ValueError(
                f'rank="auto" needs a full-rank model, but {where} has rank {model.rank}: '
                f"pass rank={model.rank} to use it, or a full-rank checkpoint to choose k"
            )
    elif model.rank is None and rank is not None:  # its top-`rank` row space (see config)
        if rank > min(model.target_dim, model.action_dim):
            raise ValueError(
                f"{where} is a full-rank model of {model.target_dim} targets and "
                f"{model.action_dim} actions; rank={rank} must be at most "
                f"{min(model.target_dim, model.action_dim)}"
            )
    elif model.rank != rank:
        raise ValueError(
            f"{where} has rank {model.rank} but rank={rank} was asked for; pass "
            f"rank={model.rank} to use it"
        )
    return model.float()


def _resolve_auto_rank(model: ControlAffineDynamics, config: ManifoldConfig) -> ManifoldConfig:
    """``config`` with ``rank="auto"`` replaced by the rank chosen from ``model``.

    The states are 1024 draws from ``N(mean, var)`` of the model's
    normaliser statistics (per dimension, independent: the training states' marginals, which a
    checkpoint keeps; their correlations it does not), seeded by ``config.seed`` (0 if
    ``None``, so a checkpoint always gives the same ``k``); the rank is
    :func:`~jose_gym.dynamics.rank_choice.choose_rank` at its default share (95% of the
    capacity) and power (``m / 3``). Any other ``config`` is returned as it is.

    Raises:
        ValueError: If the model is low rank or its normaliser has seen no states.

    Example:
        >>> model = ControlAffineDynamics(3, 2, 4, rank=None, hidden_sizes=(8,), dropout=(0.0,))
        >>> model.update_normalizer(torch.randn(64, 3))
        >>> _resolve_auto_rank(model, ManifoldConfig(rank="auto")).rank in (1, 2)
        True
    """
    if config.rank != "auto":
        return config
    if model.rank is not None:
        raise ValueError(
            f'rank="auto" needs a full-rank model, not one of rank {model.rank}; pass '
            f"rank={model.rank}"
        )
    normalizer = model.normalizer
    if not float(normalizer.count) > 0:
        raise ValueError(
            'rank="auto" draws states from the model\'s normaliser statistics, but this model '
            "has seen no states; pass a fitted checkpoint, or give rank as an int"
        )
    generator = torch.Generator().manual_seed(0 if config.seed is None else config.seed)
    noise = torch.randn(_AUTO_RANK_STATES, model.state_dim, generator=generator)
    states = normalizer.mean + noise.double() * normalizer.var.sqrt()
    return config.replace(rank=choose_rank(model, states).rank)


def recorded_dynamics(dynamics: object) -> str | None:
    """What a wrapper records of its ``dynamics`` argument: a path, never a model object."""
    return os.fspath(dynamics) if isinstance(dynamics, str | os.PathLike) else None


class LatentManifold:
    """Latent actions to inner actions on the JoSE manifold, for ``batch`` envs of one body.

    Args:
        layout: The body layout (actuators, DoFs, sizes).
        inner_space: The inner env's (single) action space, a 1-d Box.
        batch: Number of envs served.
        config: The settings (default: :class:`ManifoldConfig`'s defaults).
        dynamics: Where the model comes from (:func:`build_dynamics_model`).

    Attributes:
        config: The settings.
        dynamics: The model. ``online``: its learner. ``action_map``, ``guard``: see above.
        latent_dim: ``k``.
        acting_precoders: The precoders ``(batch, m, k)`` the last :meth:`act` sent latents
            through (``None`` before the first); with ``precoder_every > 1``, the held ones.
            Treat it as read-only.
    """

    def __init__(
        self,
        layout: BodyLayout,
        inner_space: spaces.Space,
        batch: int = 1,
        *,
        config: ManifoldConfig | None = None,
        dynamics: DynamicsSource = None,
    ) -> None:
        config = ManifoldConfig() if config is None else config
        if not isinstance(inner_space, spaces.Box) or len(inner_space.shape) != 1:
            raise TypeError(
                "a JoSE manifold needs a 1-d Box inner action space (one command per "
                f"actuator), got {inner_space}"
            )
        self.layout = layout
        self.batch = batch
        self.dynamics = build_dynamics_model(dynamics, layout, config)
        config = _resolve_auto_rank(self.dynamics, config)
        self.config = config
        self.online = OnlineDynamics(self.dynamics, config)
        self.latent_dim = self.online.snapshot.latent_dim
        self.action_map = LatentActionMap(
            inner_space.low,
            inner_space.high,
            actuator_ids=layout.actuator_ids,
            latent_dim=self.latent_dim,
            latent_scale=config.latent_scale,
            dtype=inner_space.dtype,
        )
        self.guard = PrecoderGuard(
            batch, action_dim=layout.action_dim, latent_dim=self.latent_dim, seed=config.seed
        )
        self._rng = np.random.default_rng(config.seed)
        self._masks: list[np.ndarray | None] | None = None
        # The held precoder (precoder_every > 1), on the count of acts so far: per env, the
        # act of its last refresh (-every: due, as at an episode start) and that of the
        # precoder it last acted through; the first act at which any env is due (a held step
        # compares two ints and does nothing else); the guarded precoders before the basis
        # (what the guard holds as each env's last healthy one).
        self._every = config.precoder_every
        self._acts = 0
        self._refreshed = np.full(batch, -self._every, np.int64)
        self._source = np.zeros(batch, np.int64)
        self._next_due = 0
        self._held_raw: np.ndarray | None = None
        self.acting_precoders: np.ndarray | None = None

    @property
    def thompson(self) -> ThompsonMode:
        """How the precoder is sampled (the configured ``thompson``)."""
        return self.config.thompson

    def seed(self, seed: int | None) -> None:
        """Reseed the dropout samples and the batch draws."""
        self._rng = np.random.default_rng(seed)
        self.online.seed(seed)

    def new_episode(self, rows: np.ndarray | None = None) -> None:
        """Mark envs (all when ``rows`` is None; else indices or a bool mask) as starting an
        episode: with ``thompson="episode"`` they draw a new manifold sample at their next
        step, and with ``precoder_every > 1`` they compute a fresh precoder there."""
        if self._every > 1:
            self._refreshed[slice(None) if rows is None else rows] = -self._every
            self._next_due = self._acts
        if rows is None or self._masks is None:
            self._masks = None
            return
        fresh = self.online.snapshot.sample_masks(self.batch, self._rng)
        for mask, new in zip(self._masks, fresh, strict=True):
            if mask is not None:
                mask[rows] = new[rows]

    def _draw_masks(self, rows: np.ndarray | None = None) -> list[np.ndarray | None] | None:
        """The dropout masks of a pass over all envs, or over the envs ``rows`` (indices)."""
        if self.thompson == "off":
            return None
        if rows is not None and self.thompson == "step":  # a fresh sample for these envs only
            return self.online.snapshot.sample_masks(len(rows), self._rng)
        if self.thompson == "step" or self._masks is None:
            self._masks = self.online.snapshot.sample_masks(self.batch, self._rng)
        if rows is None:
            return self._masks
        return [None if mask is None else mask[rows] for mask in self._masks]

    def check_latents(self, latents: Any, shape: tuple[int, ...]) -> np.ndarray:
        """Validate latent actions of the given shape; returns them clipped to the box, float32.

        Entries outside ``[-1, 1]`` are clipped to it, before the cast (so that a float64
        latent beyond float32's range, such as ``1e300``, is a saturated command, not an
        infinite one): the action space is the box, as Gymnasium's ``ClipAction`` and
        Stable-Baselines3 treat Box bounds, and libraries whose Gaussian policies sample past
        the bounds keep working.

        Raises:
            TypeError: If they are not a float array.
            ValueError: On a wrong shape or a NaN/inf entry (nothing is sent to the env then).
        """
        layout = f"(the manifold rank {self.latent_dim})"
        z = box_action(latents, shape, what="the latent action", layout=layout, integers=False)
        return z.astype(np.float32)

    def precoders(self, states: np.ndarray, *, sample: bool = True) -> np.ndarray:
        """The latent bases ``(batch, m, k)`` at ``states``: guarded, then in the configured
        basis (:mod:`~jose_gym.manifold.basis`); ``sample=False``: no dropout.

        Always computed at ``states``, whatever ``precoder_every`` (acting's held precoders
        are :attr:`acting_precoders`).
        """
        masks = self._draw_masks() if sample else None
        return self._in_basis(self.guard(self.online.snapshot(states, masks)))

    def _in_basis(self, theta: np.ndarray) -> np.ndarray:
        # a full-rank model's top-k manifold is orthonormal already: no basis to choose
        return theta if self.online.snapshot.orthonormal else apply_basis(theta, self.config.basis)

    def act(self, latents: np.ndarray, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Inner and unit actions ``(batch, ...)`` for float32 latents ``(batch, k)``.

        With ``precoder_every=1`` (the default) the precoders are :meth:`precoders` at
        ``states``. With ``N > 1`` an env whose precoder is due (the first step of its
        episode, or ``N`` acts since its last refresh) gets a fresh one at its state, guarded
        and in the basis as above (with ``thompson="step"``, from a fresh dropout sample);
        the others keep theirs, with no precoder work at all. Where only some envs of the
        vector path are due, the network pass, the masks and the basis run on those alone;
        the guard tests the whole batch (the held rows pass unchanged, uncounted).

        Example:
            >>> from gymnasium import spaces
            >>> from jose_gym.body.mujoco_access import BodyLayout
            >>> layout = BodyLayout((0, 1, 2), (0,), state_dim=4, target_dim=1, action_dim=3)
            >>> config = ManifoldConfig(rank=1, hidden_sizes=(8,), dropout=(0.1,), precoder_every=3)
            >>> manifold = LatentManifold(layout, spaces.Box(0.0, 1.0, (3,)), config=config)
            >>> z, states = np.ones((1, 1), np.float32), np.zeros((1, 4), np.float32)
            >>> ages = []
            >>> for _ in range(4):
            ...     _ = manifold.act(z, states)
            ...     ages.append(int(manifold.precoder_age[0]))
            >>> ages
            [0, 1, 2, 0]
        """
        if self._every == 1:
            precoders = self.precoders(states)
        else:
            precoders = self._held_precoders(states)
        self.acting_precoders = precoders
        return self.action_map.to_inner(latents, precoders)

    @property
    def precoder_age(self) -> np.ndarray:
        """Per env, the steps between the last :meth:`act` and the refresh of the precoder it
        used (0: computed for it; always 0 with ``precoder_every=1``), int64 ``(batch,)``."""
        if self._every == 1:
            return np.zeros(self.batch, np.int64)
        return np.maximum(self._acts - 1 - self._source, 0)

    def _held_precoders(self, states: np.ndarray) -> np.ndarray:
        """Acting's precoders with ``precoder_every > 1``: refresh the due envs, hold the rest."""
        act = self._acts
        self._acts = act + 1
        if act < self._next_due:  # no env is due: hold them all
            return self.acting_precoders
        due = self._refreshed + self._every <= act
        if due.all():  # one env, or a vector whose envs are in step: one pass as in precoders
            self._held_raw = self.guard(self.online.snapshot(states, self._draw_masks()))
            held = self._in_basis(self._held_raw)
        else:
            rows = np.flatnonzero(due)
            raw = self._held_raw.copy()
            raw[rows] = self.online.snapshot(states[rows], self._draw_masks(rows))
            # The held rows are the guard's last healthy precoders of their envs: they pass.
            self._held_raw = self.guard(raw)
            held = self.acting_precoders.copy()
            held[rows] = self._in_basis(self._held_raw[rows])
        self._refreshed[due] = act
        self._source[due] = act
        self._next_due = int(self._refreshed.min()) + self._every
        return held

    def acting_state(self) -> dict[str, Any]:
        """The state of acting beside the model (copies, as tensors and numbers): the dropout
        generator and masks, the held precoders of ``precoder_every``, the guard's last healthy
        precoders and its count, the precoders of the last act.

        With the learner's :meth:`OnlineDynamics.state_dict
        <jose_gym.manifold.online.OnlineDynamics.state_dict>` it is what a resumed run needs
        to act on as this manifold would (:meth:`load_acting_state`).

        Example:
            >>> from gymnasium import spaces
            >>> from jose_gym.body.mujoco_access import BodyLayout
            >>> layout = BodyLayout((0, 1, 2), (0,), state_dim=4, target_dim=1, action_dim=3)
            >>> config = ManifoldConfig(rank=1, hidden_sizes=(8,), dropout=(0.1,), seed=0)
            >>> a = LatentManifold(layout, spaces.Box(0.0, 1.0, (3,)), config=config)
            >>> b = LatentManifold(layout, spaces.Box(0.0, 1.0, (3,)), config=config)
            >>> z, s = np.ones((1, 1), np.float32), np.ones((1, 4), np.float32)
            >>> _ = a.act(z, s)
            >>> b.load_acting_state(a.acting_state())
            >>> bool((a.act(z, s)[0] == b.act(z, s)[0]).all())
            True
        """
        return {
            "rng": copy.deepcopy(self._rng.bit_generator.state),
            "masks": None if self._masks is None else [_tensor(m) for m in self._masks],
            "acts": self._acts,
            "refreshed": _tensor(self._refreshed),
            "source": _tensor(self._source),
            "next_due": self._next_due,
            "held_raw": _tensor(self._held_raw),
            "acting_precoders": _tensor(self.acting_precoders),
            "guard_last": _tensor(self.guard._last),
            "guard_fallbacks": self.guard.fallbacks,
        }

    def load_acting_state(self, state: dict[str, Any]) -> None:
        """Put back an :meth:`acting_state` (of a manifold of the same settings)."""
        self._rng.bit_generator.state = copy.deepcopy(state["rng"])
        masks = state["masks"]
        self._masks = None if masks is None else [_array(m) for m in masks]
        self._acts = int(state["acts"])
        self._refreshed = _array(state["refreshed"])
        self._source = _array(state["source"])
        self._next_due = int(state["next_due"])
        self._held_raw = _array(state["held_raw"])
        self.acting_precoders = _array(state["acting_precoders"])
        self.guard._last = _array(state["guard_last"])
        self.guard.fallbacks = int(state["guard_fallbacks"])

    def diagnostics(self) -> dict[str, Any]:
        """Counters of the manifold: fallbacks, model loss, updates, stored/dropped transitions."""
        return {"fallbacks": self.guard.fallbacks, **self.online.diagnostics()}

    def step_info(self, inner: np.ndarray) -> dict[str, Any]:
        """The ``info["jose"]`` of a step, every value present, typed and finite from step 0.

        | key | value |
        |---|---|
        | ``muscle_action`` | the inner action sent (the inner dtype) |
        | ``fallbacks`` | precoders replaced by the guard so far (int) |
        | ``model_loss`` | mean NLL of the last round, nats (float; 0.0 until ``updates`` > 0) |
        | ``updates`` | applied model updates (int) |
        | ``skipped_updates`` | updates skipped on a non-finite batch, loss or gradient (int) |
        | ``dropped_transitions`` | non-finite transitions not stored (int) |

        Libraries that validate their buffers reject a ``None``, hence the 0.0. The
        replay-memory size is left out: it grows across episodes, and seeded resets must give
        equal infos (Gymnasium's determinism check).
        """
        info = self.diagnostics()
        del info["transitions"]
        loss = info["model_loss"]
        info["model_loss"] = 0.0 if loss is None else float(loss)
        return {"muscle_action": inner, **info}

    def save(self, path: str | os.PathLike[str], env_id: str | None) -> None:
        """Save the model (atomically) with metadata: env id, layout, updates and last loss."""
        metadata = {
            "env_id": env_id,
            "dof_ids": list(self.layout.dof_ids),
            "actuator_ids": list(self.layout.actuator_ids),
            "updates": self.online.updates,
            "model_loss": self.online.diagnostics()["model_loss"],
        }
        save_dynamics(self.dynamics, path, metadata=metadata)


def _tensor(array: np.ndarray | None) -> torch.Tensor | None:
    """A CPU tensor copy of a numpy array (``None`` stays): a state ``weights_only`` reads."""
    return None if array is None else torch.from_numpy(np.array(array, copy=True))


def _array(tensor: torch.Tensor | None) -> np.ndarray | None:
    """The numpy array of :func:`_tensor`'s copy (``None`` stays)."""
    return None if tensor is None else tensor.numpy().copy()
