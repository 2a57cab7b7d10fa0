"""The machinery both JoSE wrappers share: from latent actions at physics states to muscles.

:class:`LatentManifold` serves ``batch`` envs of one body (1 for
:class:`jose_gym.JoSEActionWrapper`, ``num_envs`` for the vector path): it owns the dynamics
model (new, loaded or given; :func:`build_dynamics_model`), its online learner
(:class:`~jose_gym.online.OnlineDynamics`), the latent-to-inner map
(:class:`~jose_gym.latent_action.LatentActionMap`), the precoder guard
(:class:`~jose_gym.latent_action.PrecoderGuard`) and the MC-dropout Thompson sampling of the
precoder (per step, per episode or off).

Example:
    >>> import numpy as np
    >>> from gymnasium import spaces
    >>> from jose_gym.mujoco_access import BodyLayout
    >>> layout = BodyLayout((0, 1, 2), (0,), state_dim=4, target_dim=1, action_dim=3)
    >>> manifold = LatentManifold(layout, spaces.Box(0.0, 1.0, (3,)), rank=1,
    ...                           hidden_sizes=(8,), dropout=(0.1,), seed=0)
    >>> inner, unit = manifold.act(np.zeros((1, 1), np.float32), np.zeros((1, 4), np.float32))
    >>> inner.round(3).tolist()
    [[0.5, 0.5, 0.5]]
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any, Literal

import numpy as np
import torch
from gymnasium import spaces

from jose_gym.dynamics import (
    ControlAffineDynamics,
    autograd_enabled,
    load_dynamics,
    save_dynamics,
)
from jose_gym.latent_action import LatentActionMap, PrecoderGuard
from jose_gym.mujoco_access import BodyLayout
from jose_gym.online import OnlineDynamics

__all__ = [
    "THOMPSON_MODES",
    "LatentManifold",
    "ThompsonMode",
    "build_dynamics_model",
    "recorded_dynamics",
]

ThompsonMode = Literal["step", "episode", "off"]
THOMPSON_MODES = ("step", "episode", "off")


@autograd_enabled()
def build_dynamics_model(
    dynamics: str | os.PathLike[str] | ControlAffineDynamics | None,
    layout: BodyLayout,
    *,
    rank: int | None,
    hidden_sizes: Sequence[int],
    dropout: Sequence[float],
    seed: int | None,
) -> ControlAffineDynamics:
    """The dynamics model a JoSE wrapper runs on: new, loaded from a path, or given.

    Args:
        dynamics: ``None`` (a new model, weights seeded by ``seed``), a checkpoint path, or a
            model.
        layout: The body layout the model must fit (state, target and action sizes).
        rank: The rank asked for; a checkpoint or model must have it.
        hidden_sizes: Hidden layers of a new model.
        dropout: Dropout rates of a new model.
        seed: Seed of a new model's weights (``None``: torch's global RNG).

    Returns:
        The model, in float32.

    Raises:
        DynamicsCheckpointError: If the checkpoint is unreadable or made for other sizes.
        ValueError: If a model's sizes or rank do not fit.
        TypeError: If ``dynamics`` is of another type.
    """
    sizes = {
        "state_dim": layout.state_dim,
        "target_dim": layout.target_dim,
        "action_dim": layout.action_dim,
    }
    if dynamics is None:
        with torch.random.fork_rng(devices=[]):
            if seed is not None:
                torch.manual_seed(seed)
            return ControlAffineDynamics(
                **sizes, rank=rank, hidden_sizes=hidden_sizes, dropout=dropout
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
    if model.rank != rank:
        raise ValueError(
            f"{where} has rank {model.rank} but rank={rank} was asked for; pass "
            f"rank={model.rank} to use it"
        )
    return model.float()


def recorded_dynamics(dynamics: object) -> str | None:
    """What a wrapper records of its ``dynamics`` argument: a path, never a model object."""
    return os.fspath(dynamics) if isinstance(dynamics, str | os.PathLike) else None


class LatentManifold:
    """Latent actions to inner actions on the JoSE manifold, for ``batch`` envs of one body.

    Args:
        layout: The body layout (actuators, DoFs, sizes).
        inner_space: The inner env's (single) action space, a 1-d Box.
        batch: Number of envs served.
        rank, dynamics, learn, thompson, latent_scale, hidden_sizes, dropout, buffer_size,
        learning_starts, train_every, gradient_steps, batch_size, lr, seed: As for
            :class:`jose_gym.JoSEActionWrapper`.

    Attributes:
        dynamics: The model. ``online``: its learner. ``action_map``, ``guard``: see above.
        latent_dim: ``k``.
    """

    def __init__(
        self,
        layout: BodyLayout,
        inner_space: spaces.Space,
        batch: int = 1,
        *,
        rank: int | None = 15,
        dynamics: str | os.PathLike[str] | ControlAffineDynamics | None = None,
        learn: bool = True,
        thompson: ThompsonMode = "step",
        latent_scale: float | None = None,
        hidden_sizes: Sequence[int] = (400, 300),
        dropout: Sequence[float] = (0.5, 0.5),
        buffer_size: int = 100_000,
        learning_starts: int = 1_000,
        train_every: int = 500,
        gradient_steps: int = 10,
        batch_size: int = 256,
        lr: float = 1e-3,
        seed: int | None = None,
    ) -> None:
        if thompson not in THOMPSON_MODES:
            raise ValueError(f"thompson must be one of {THOMPSON_MODES}, got {thompson!r}")
        if not isinstance(inner_space, spaces.Box) or len(inner_space.shape) != 1:
            raise TypeError(
                "a JoSE manifold needs a 1-d Box inner action space (one command per "
                f"actuator), got {inner_space}"
            )
        self.layout = layout
        self.batch = batch
        self.thompson = thompson
        self.dynamics = build_dynamics_model(
            dynamics, layout, rank=rank, hidden_sizes=hidden_sizes, dropout=dropout, seed=seed
        )
        self.latent_dim = self.dynamics.rank or self.dynamics.target_dim
        self.online = OnlineDynamics(
            self.dynamics,
            learn=learn,
            buffer_size=buffer_size,
            learning_starts=learning_starts,
            train_every=train_every,
            gradient_steps=gradient_steps,
            batch_size=batch_size,
            lr=lr,
            seed=seed,
        )
        self.action_map = LatentActionMap(
            inner_space.low,
            inner_space.high,
            actuator_ids=layout.actuator_ids,
            latent_dim=self.latent_dim,
            latent_scale=latent_scale,
            dtype=inner_space.dtype,
        )
        self.guard = PrecoderGuard(
            batch, action_dim=layout.action_dim, latent_dim=self.latent_dim, seed=seed
        )
        self._rng = np.random.default_rng(seed)
        self._masks: list[np.ndarray | None] | None = None

    def seed(self, seed: int | None) -> None:
        """Reseed the dropout samples and the batch draws."""
        self._rng = np.random.default_rng(seed)
        self.online.seed(seed)

    def new_episode(self, rows: np.ndarray | None = None) -> None:
        """Mark envs (all when ``rows`` is None) as starting an episode: with
        ``thompson="episode"`` they draw a new manifold sample at their next step."""
        if rows is None or self._masks is None:
            self._masks = None
            return
        fresh = self.online.snapshot.sample_masks(self.batch, self._rng)
        for mask, new in zip(self._masks, fresh, strict=True):
            if mask is not None:
                mask[rows] = new[rows]

    def _draw_masks(self) -> list[np.ndarray | None] | None:
        if self.thompson == "off":
            return None
        if self.thompson == "step" or self._masks is None:
            self._masks = self.online.snapshot.sample_masks(self.batch, self._rng)
        return self._masks

    def check_latents(self, latents: Any, shape: tuple[int, ...]) -> np.ndarray:
        """Validate latent actions of the given shape; returns them as float32.

        Raises:
            TypeError: If they are not a float array.
            ValueError: On a wrong shape or a NaN/inf entry.
        """
        z = np.asarray(latents)
        if not np.issubdtype(z.dtype, np.floating):
            raise TypeError(
                f"the latent action must be a float array of shape {shape}, got dtype {z.dtype}"
            )
        if z.shape != shape:
            raise ValueError(
                f"the latent action must have shape {shape} (the manifold rank {self.latent_dim}"
                f"), got {z.shape}"
            )
        if not np.isfinite(z).all():
            raise ValueError(f"the latent action has NaN or inf entries: {z}")
        return z.astype(np.float32)

    def precoders(self, states: np.ndarray, *, sample: bool = True) -> np.ndarray:
        """Guarded precoders ``(batch, m, k)`` at ``states``; ``sample=False``: no dropout."""
        masks = self._draw_masks() if sample else None
        return self.guard(self.online.snapshot(states, masks))

    def act(self, latents: np.ndarray, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Inner and unit actions ``(batch, ...)`` for float32 latents ``(batch, k)``."""
        return self.action_map.to_inner(latents, self.precoders(states))

    def diagnostics(self) -> dict[str, Any]:
        """Counters of the manifold: fallbacks, model loss, updates, stored/dropped transitions."""
        return {"fallbacks": self.guard.fallbacks, **self.online.diagnostics()}

    def step_info(self, inner: np.ndarray) -> dict[str, Any]:
        """The ``info["jose"]`` of a step: the muscle action sent and the counters.

        The replay-memory size is left out: it grows across episodes, and seeded resets must
        give equal infos (Gymnasium's determinism check).
        """
        info = self.diagnostics()
        del info["transitions"]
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
