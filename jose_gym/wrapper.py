"""``JoSEActionWrapper``: a k-dimensional latent action space on the JoSE manifold of a body."""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any, Literal

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces

from jose_gym.dynamics import ControlAffineDynamics, load_dynamics, save_dynamics
from jose_gym.latent_action import LatentActionMap, PrecoderGuard
from jose_gym.mujoco_access import BodyLayout, activation_slots, find_mujoco
from jose_gym.online import OnlineDynamics

__all__ = [
    "JoSEActionWrapper",
    "build_dynamics_model",
    "recorded_dynamics",
    "save_online_dynamics",
]

ThompsonMode = Literal["step", "episode", "off"]
_THOMPSON_MODES = ("step", "episode", "off")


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


def save_online_dynamics(
    path: str | os.PathLike[str], online: OnlineDynamics, layout: BodyLayout, env_id: str | None
) -> None:
    """Save a wrapper's model with metadata: env id, layout, updates and last loss."""
    metadata = {
        "env_id": env_id,
        "dof_ids": list(layout.dof_ids),
        "actuator_ids": list(layout.actuator_ids),
        "updates": online.updates,
        "model_loss": online.diagnostics()["model_loss"],
    }
    save_dynamics(online.model, path, metadata=metadata)


def recorded_dynamics(dynamics: object) -> str | None:
    """What a wrapper records of its ``dynamics`` argument: a path, never a model object."""
    return os.fspath(dynamics) if isinstance(dynamics, str | os.PathLike) else None


class JoSEActionWrapper(gym.ActionWrapper, gym.utils.RecordConstructorArgs):
    """Expose a latent action ``z`` in ``[-1, 1]^k`` on the JoSE manifold of a muscle-driven env.

    At the current physics state ``s`` the wrapper evaluates the empowerment-optimal precoder
    ``theta(s)`` (``m x k``, the normalised rows of ``R(s)`` of the low-rank dynamics model) and
    sends the inner env ``tanh(latent_scale * theta(s) z)``, rescaled from ``[-1, 1]`` to the
    inner action bounds of the muscle actuators (see :mod:`jose_gym.latent_action`), in the
    inner action dtype. Any RL library can then learn on the manifold.

    The dynamics model ``p(qvel'[dofs] | s, u)`` is either learned online from the wrapper's
    own transitions (``dynamics=None``, the default: usable from the first step, where the
    manifold is random but valid), or loaded from a checkpoint (``dynamics="model.pt"``) and
    frozen (``learn=False``) or fine-tuned (``learn=True``). MC dropout gives a posterior over
    manifolds; ``thompson`` chooses a fresh sample every step, one per episode, or none (the
    deterministic manifold, for evaluation).

    If the model yields a non-finite or rank-collapsed precoder at some state, the wrapper
    uses the last healthy one (or, before any, a fixed random orthonormal basis drawn from
    ``seed``) and counts it in ``info["jose"]["fallbacks"]``.

    Args:
        env: A MuJoCo-based env whose action entry ``i`` drives actuator ``i``.
        rank: Manifold dimension ``k`` (low-rank model ``G = L R``); ``None`` for the
            full-rank model, whose manifold has one dimension per controlled DoF. With a
            checkpoint it must match the checkpoint's rank.
        dynamics: ``None`` (new model), a checkpoint path written by
            :func:`jose_gym.dynamics.save_dynamics` or :meth:`save_dynamics`, or a model.
            Only a path is recorded in the constructor arguments (``env.spec``), so that
            ``gymnasium.make(env.spec)`` can rebuild the env.
        learn: Train the model online (``False`` freezes it).
        thompson: ``"step"``, ``"episode"`` or ``"off"`` (see above).
        latent_scale: Gain before the squashing; ``None`` gives ``sqrt(3 m / k)``.
        actuators: ``"muscles"`` (muscle actuators only) or ``"all"`` (every actuator: motor-
            or tendon-driven bodies such as the Adroit hand).
        dofs: The controlled DoFs (ids or joint names); default: all the actuators move.
        hidden_sizes: Hidden layers of a new model (paper: ``(400, 300)``).
        dropout: Dropout rates of a new model (paper: ``(0.5, 0.5)``).
        buffer_size: Replay memory of online learning.
        learning_starts: Transitions before the first update.
        train_every: Env steps between training rounds.
        gradient_steps: Updates per training round.
        batch_size: Transitions per update.
        lr: Learning rate of online learning (constant).
        seed: Seeds a new model's weights, the fallback basis, the dropout samples and the
            batch draws; ``reset(seed=...)`` reseeds the latter two.

    Example:
        >>> import gymnasium as gym
        >>> from jose_gym.envs.muscle_finger import MuscleFingerReachEnv
        >>> env = JoSEActionWrapper(MuscleFingerReachEnv(), rank=2, hidden_sizes=(32, 32), seed=0)
        >>> env.action_space
        Box(-1.0, 1.0, (2,), float32)
        >>> obs, info = env.reset(seed=0)
        >>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        >>> info["jose"]["muscle_action"].shape, env.precoder().shape
        ((7,), (7, 2))
    """

    def __init__(
        self,
        env: gym.Env,
        rank: int | None = 15,
        dynamics: str | os.PathLike[str] | ControlAffineDynamics | None = None,
        learn: bool = True,
        *,
        thompson: ThompsonMode = "step",
        latent_scale: float | None = None,
        actuators: Literal["muscles", "all"] = "muscles",
        dofs: Sequence[int | str] | None = None,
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
        gym.utils.RecordConstructorArgs.__init__(
            self,
            rank=rank,
            dynamics=recorded_dynamics(dynamics),
            learn=learn,
            thompson=thompson,
            latent_scale=latent_scale,
            actuators=actuators,
            dofs=None if dofs is None else list(dofs),
            hidden_sizes=list(hidden_sizes),
            dropout=list(dropout),
            buffer_size=buffer_size,
            learning_starts=learning_starts,
            train_every=train_every,
            gradient_steps=gradient_steps,
            batch_size=batch_size,
            lr=lr,
            seed=seed,
        )
        gym.ActionWrapper.__init__(self, env)
        if thompson not in _THOMPSON_MODES:
            raise ValueError(f"thompson must be one of {_THOMPSON_MODES}, got {thompson!r}")
        inner_space = env.action_space
        if not isinstance(inner_space, spaces.Box) or len(inner_space.shape) != 1:
            raise TypeError(
                "JoSEActionWrapper needs a 1-d Box action space (one command per actuator), "
                f"got {inner_space}"
            )
        self.layout = BodyLayout.from_env(env, actuators=actuators, dofs=dofs)
        self.dynamics = build_dynamics_model(
            dynamics,
            self.layout,
            rank=rank,
            hidden_sizes=hidden_sizes,
            dropout=dropout,
            seed=seed,
        )
        self.latent_dim = self.dynamics.rank or self.dynamics.target_dim
        self.thompson = thompson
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
            actuator_ids=self.layout.actuator_ids,
            latent_dim=self.latent_dim,
            latent_scale=latent_scale,
            dtype=inner_space.dtype,
        )
        self.action_space = spaces.Box(-1.0, 1.0, (self.latent_dim,), np.float32, seed=seed)
        self._rng = np.random.default_rng(seed)
        self.guard = PrecoderGuard(
            1, action_dim=self.layout.action_dim, latent_dim=self.latent_dim, seed=seed
        )
        self._dofs = np.asarray(self.layout.dof_ids)
        self._episode_masks: list[np.ndarray | None] | None = None
        self._attach_simulation()

    def _attach_simulation(self) -> None:
        self._model, self._data = find_mujoco(self.env)
        self._act_slots = activation_slots(self._model, np.asarray(self.layout.actuator_ids))

    # -- state and precoder -----------------------------------------------------------------

    def _physics_state(self) -> np.ndarray:
        data = self._data
        return np.concatenate([data.qpos, data.qvel, data.act[self._act_slots]]).astype(np.float32)

    def _masks(self) -> list[np.ndarray | None] | None:
        if self.thompson == "off":
            return None
        if self.thompson == "episode":
            if self._episode_masks is None:
                self._episode_masks = self.online.snapshot.sample_masks(1, self._rng)
            return self._episode_masks
        return self.online.snapshot.sample_masks(1, self._rng)

    def precoder(self) -> np.ndarray:
        """The current manifold basis ``theta(s)``, ``(n_actuators, k)``, without dropout."""
        return self.online.snapshot(self._physics_state()[None])[0]

    # -- gymnasium API ------------------------------------------------------------------------

    def _latent(self, action: Any) -> np.ndarray:
        z = np.asarray(action)
        if not np.issubdtype(z.dtype, np.floating):
            raise TypeError(
                f"the latent action must be a float array of shape {self.action_space.shape}, "
                f"got dtype {z.dtype}"
            )
        if z.shape != self.action_space.shape:
            raise ValueError(
                f"the latent action must have shape {self.action_space.shape} (the manifold "
                f"rank), got {z.shape}; for a batch of envs use a vector env"
            )
        if not np.isfinite(z).all():
            raise ValueError(f"the latent action has NaN or inf entries: {z}")
        return z.astype(np.float32)

    def action(self, action: Any) -> np.ndarray:
        """The inner action for latent ``action`` at the current state."""
        return self._inner_and_unit(self._latent(action), self._physics_state())[0]

    def _inner_and_unit(self, z: np.ndarray, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        theta = self.guard(self.online.snapshot(state[None], self._masks()))[0]
        return self.action_map.to_inner(z, theta)

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        state = self._physics_state()
        inner, unit = self._inner_and_unit(self._latent(action), state)
        obs, reward, terminated, truncated, info = self.env.step(inner)
        target = self._data.qvel[self._dofs].astype(np.float32)
        self.online.record(state, unit, target)
        info = dict(info)
        info["jose"] = self._step_info(inner)
        return obs, reward, terminated, truncated, info

    def diagnostics(self) -> dict[str, Any]:
        """Counters of the manifold: fallbacks, model loss, updates, stored/dropped transitions."""
        return {"fallbacks": self.guard.fallbacks, **self.online.diagnostics()}

    def _step_info(self, inner: np.ndarray) -> dict[str, Any]:
        # The replay-memory size is left out of the step info: it grows across episodes, and
        # seeded resets must give equal infos (Gymnasium's determinism check).
        info = self.diagnostics()
        del info["transitions"]
        return {"muscle_action": inner, **info}

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        if seed is not None:
            self._rng = np.random.default_rng(seed)
            self.online.seed(seed)
            self.action_space.seed(seed)
        self._attach_simulation()
        self._episode_masks = None
        return obs, info

    # -- persistence --------------------------------------------------------------------------

    def save_dynamics(self, path: str | os.PathLike[str]) -> None:
        """Write the dynamics model to ``path`` (atomically), loadable as ``dynamics=path``."""
        save_online_dynamics(path, self.online, self.layout, getattr(self.env.spec, "id", None))
