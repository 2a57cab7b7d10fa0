"""``JoSEActionWrapper``: a k-dimensional latent action space on the JoSE manifold of a body."""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any, Literal

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from jose_gym.body.mujoco_access import BodyLayout, LayoutReader
from jose_gym.dynamics import ControlAffineDynamics
from jose_gym.manifold import (
    DynamicsSource,
    LatentManifold,
    ManifoldConfig,
    ThompsonMode,
    recorded_dynamics,
)

__all__ = ["JoSEActionWrapper"]


class JoSEActionWrapper(gym.ActionWrapper, gym.utils.RecordConstructorArgs):
    """Expose a latent action ``z`` in ``[-1, 1]^k`` on the JoSE manifold of a muscle-driven env.

    At the current physics state ``s`` the wrapper evaluates the empowerment-optimal precoder
    ``theta(s)`` (``m x k``: in the chosen ``basis`` of the rows of ``R(s)`` for the low-rank
    dynamics model; for the full-rank one, the top-``k`` row space of ``G(s)`` itself, not of
    the whitened ``Q^-1/2 G``, in the orthonormal basis nearest a fixed frame,
    :func:`jose_gym.math.precoding.aligned_top_subspace`) and sends the inner env
    ``tanh(latent_scale * theta(s) z)``, rescaled from ``[-1, 1]`` to the inner action bounds
    of the muscle actuators (see :mod:`jose_gym.manifold.action_map`), in the inner action
    dtype. Any RL library can then learn on the manifold.

    The dynamics model ``p(qvel'[dofs] | s, u)`` is either learned online from the wrapper's
    own transitions (``dynamics=None``, the default: usable from the first step, where the
    manifold is random but valid), or loaded from a checkpoint (``dynamics="model.pt"``) and
    frozen (``learn=False``) or fine-tuned (``learn=True``). The registered latent ids pass
    their body's shipped checkpoint, frozen, unless given ``pretrained=False``
    (:func:`jose_gym.envs.latent.make_latent_env`). MC dropout gives a posterior over
    manifolds; ``thompson`` chooses a fresh sample every step, one per episode, or none (the
    deterministic manifold, for evaluation).

    If the model yields a non-finite or rank-collapsed precoder at some state, the wrapper
    uses the last healthy one (or, before any, a fixed random orthonormal basis drawn from
    ``seed``) and counts it in ``info["jose"]["fallbacks"]`` (:mod:`jose_gym.manifold.guard`).
    ``info["jose"]`` also holds the muscle action sent and the online learner's counters, all
    typed and finite from the first step
    (:meth:`~jose_gym.manifold.LatentManifold.step_info`).

    ``precoder_every=N > 1`` (approximate, opt-in) computes ``theta(s)`` at the first step of
    each episode and every ``N`` steps after, and holds it in between: a held step costs only
    the map. :meth:`precoder` is still ``theta`` at the current state; the precoder the last
    step acted through is ``manifold.acting_precoders[0]``, computed
    ``manifold.precoder_age[0]`` steps earlier.

    Args:
        env: A MuJoCo-based env whose action entry ``i`` drives actuator ``i``.
        config: The manifold's settings, a :class:`~jose_gym.manifold.ManifoldConfig`
            (default: its defaults, the reason for each given there).
        dynamics: ``None`` (new model), a checkpoint path written by
            :func:`jose_gym.dynamics.save_dynamics` or :meth:`save_dynamics`, or a model.
            Only a path is recorded in the constructor arguments (``env.spec``), so that
            ``gymnasium.make(env.spec)`` can rebuild the env. A checkpoint or model must have
            the configured ``rank``.
        actuators: ``"muscles"`` (muscle actuators only) or ``"all"`` (every actuator: motor-
            or tendon-driven bodies such as the Adroit hand).
        dofs: The controlled DoFs (ids or joint names); default: all the actuators move.
        **settings: Any :class:`~jose_gym.manifold.ManifoldConfig` field, replacing the
            one of ``config``: ``rank`` (``None``: full rank), ``learn``, ``thompson``
            (``"step"``, ``"episode"`` or ``"off"``), ``latent_scale``, ``hidden_sizes``,
            ``dropout``, ``buffer_size``, ``learning_starts``, ``train_every``,
            ``gradient_steps``, ``batch_size``, ``lr``, ``device`` (where the online model
            trains; acting reads a CPU copy), ``precoder_every`` (steps a precoder is held;
            1, the default, is exact) and ``seed`` (a new model's weights,
            the fallback basis, the dropout samples and the batch draws;
            ``reset(seed=...)`` reseeds the latter two).

    Raises:
        TypeError: For a keyword that is not a setting (the message names the nearest).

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
        config: ManifoldConfig | None = None,
        *,
        dynamics: DynamicsSource = None,
        actuators: Literal["muscles", "all"] = "muscles",
        dofs: Sequence[int | str] | None = None,
        **settings: Any,
    ) -> None:
        if config is not None and not isinstance(config, ManifoldConfig):
            raise TypeError(
                f"config must be a ManifoldConfig, got {type(config).__name__}; pass settings "
                "by keyword (rank=..., learn=...) or as ManifoldConfig(...)"
            )
        config = ManifoldConfig.from_kwargs(settings, base=config)
        gym.utils.RecordConstructorArgs.__init__(
            self,
            dynamics=recorded_dynamics(dynamics),
            actuators=actuators,
            dofs=None if dofs is None else list(dofs),
            **config.as_kwargs(),
        )
        gym.ActionWrapper.__init__(self, env)
        self.config = config
        self.layout = BodyLayout.from_env(env, actuators=actuators, dofs=dofs)
        self.manifold = LatentManifold(
            self.layout, env.action_space, config=config, dynamics=dynamics
        )
        self.latent_dim = self.manifold.latent_dim
        self.action_space = spaces.Box(-1.0, 1.0, (self.latent_dim,), np.float32, seed=config.seed)
        self._reader = LayoutReader(env, self.layout)

    @property
    def dynamics(self) -> ControlAffineDynamics:
        """The dynamics model behind the manifold.

        Acting reads a numpy copy of its weights, taken at construction and after every
        online training round; after changing the model yourself, call :meth:`refresh`.
        """
        return self.manifold.dynamics

    def refresh(self) -> None:
        """Act on the model's current weights (see :attr:`dynamics`)."""
        self.manifold.online.refresh()

    @property
    def thompson(self) -> ThompsonMode:
        """How the precoder is sampled: ``"step"``, ``"episode"`` or ``"off"``."""
        return self.manifold.thompson

    def precoder(self) -> np.ndarray:
        """The current manifold basis ``theta(s)``, ``(n_actuators, k)``, without dropout."""
        return self.manifold.precoders(self._reader.state()[None], sample=False)[0]

    def diagnostics(self) -> dict[str, Any]:
        """Counters of the manifold: fallbacks, model loss, updates, stored/dropped transitions."""
        return self.manifold.diagnostics()

    def action(self, action: Any) -> np.ndarray:
        """The inner action for latent ``action`` at the current state."""
        z = self.manifold.check_latents(action, self.action_space.shape)
        return self.manifold.act(z[None], self._reader.state()[None])[0][0]

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        z = self.manifold.check_latents(action, self.action_space.shape)
        state = self._reader.state()
        inner, unit = self.manifold.act(z[None], state[None])
        obs, reward, terminated, truncated, info = self.env.step(inner[0])
        target = self._reader.target()
        self.manifold.online.record(state, unit[0], target)
        info = dict(info)
        info["jose"] = self.manifold.step_info(inner[0])
        return obs, reward, terminated, truncated, info

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        if seed is not None:
            self.manifold.seed(seed)
            self.action_space.seed(seed)
        self._reader.attach()
        self.manifold.new_episode()
        return obs, info

    def save_dynamics(self, path: str | os.PathLike[str]) -> None:
        """Write the dynamics model to ``path`` (atomically), loadable as ``dynamics=path``."""
        self.manifold.save(path, getattr(self.env.spec, "id", None))
