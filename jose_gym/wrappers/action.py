"""``JoSEActionWrapper``: a k-dimensional latent action space on the JoSE manifold of a body."""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any, Literal

import gymnasium as gym
import numpy as np
import torch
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

__all__ = ["JoSEActionWrapper", "find_jose_wrapper"]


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
        # An online manifold's episode so far, in inner commands, and those left to replay
        self._episode_actions: list[np.ndarray] = []
        self._replay: list[np.ndarray] = []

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
        if self._replay:  # rebuilding an episode: the commands it sent, nothing learned
            inner = self._replay.pop(0)[None]
            obs, reward, terminated, truncated, info = self.env.step(inner[0])
        else:
            state = self._reader.state()
            inner, unit = self.manifold.act(z[None], state[None])
            obs, reward, terminated, truncated, info = self.env.step(inner[0])
            target = self._reader.target()
            self.manifold.online.record(state, unit[0], target)
        if self.manifold.online.learn:
            self._episode_actions.append(np.array(inner[0], copy=True))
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
        self._episode_actions = []
        return obs, info

    def save_dynamics(self, path: str | os.PathLike[str]) -> None:
        """Write the dynamics model to ``path`` (atomically), loadable as ``dynamics=path``."""
        self.manifold.save(path, getattr(self.env.spec, "id", None))

    def manifold_state(self) -> dict[str, Any]:
        """The whole state of an online manifold (``learn=True``), as CPU copies: the
        learner's (:meth:`OnlineDynamics.state_dict
        <jose_gym.manifold.online.OnlineDynamics.state_dict>`: weights, normaliser, optimiser,
        transitions, generator, counters), acting's
        (:meth:`~jose_gym.manifold.LatentManifold.acting_state`) and the inner commands of
        the episode so far (``episode_actions``), with which :meth:`replay_inner_actions`
        rebuilds the episode though the model changed during it.

        ``jose train`` checkpoints it with a run (:mod:`jose_gym.experiments.online_manifold`).

        Raises:
            ValueError: For a frozen manifold (``learn=False``), which its checkpoint and
                settings rebuild.

        Example:
            >>> from jose_gym.envs.muscle_finger import MuscleFingerReachEnv
            >>> def make():
            ...     return JoSEActionWrapper(MuscleFingerReachEnv(), rank=2, hidden_sizes=(16,),
            ...                              dropout=(0.1,), train_every=4, learning_starts=4,
            ...                              batch_size=4, gradient_steps=1, seed=0)
            >>> env, twin = make(), make()
            >>> _ = env.reset(seed=1)
            >>> for _ in range(6):
            ...     _ = env.step(env.action_space.sample())
            >>> state = env.manifold_state()
            >>> twin.replay_inner_actions(state["episode_actions"])  # then rebuild the episode
            >>> _ = twin.reset(seed=1)
            >>> for _ in range(6):
            ...     _ = twin.step(np.zeros(2, np.float32))  # the latents are not looked at
            >>> twin.load_manifold_state(state)
            >>> z = np.full(2, 0.5, np.float32)
            >>> bool((env.step(z)[0] == twin.step(z)[0]).all()), twin.diagnostics()["updates"]
            (True, 1)
        """
        if not self.manifold.online.learn:
            raise ValueError(
                "this manifold is frozen (learn=False): its checkpoint and settings rebuild it, "
                "so it has no online state to save; pass learn=True to fine-tune it online"
            )
        actions = self._episode_actions
        return {
            "learner": self.manifold.online.state_dict(),
            "acting": self.manifold.acting_state(),
            "episode_actions": torch.from_numpy(
                np.array(actions, dtype=self.env.action_space.dtype).reshape(
                    len(actions), *self.env.action_space.shape
                )
            ),
        }

    def replay_inner_actions(self, actions: Any) -> None:
        """Send ``actions`` (inner commands, a ``manifold_state()["episode_actions"]``) in
        place of the next steps' own, learning nothing from them: the episode a
        :meth:`manifold_state` was taken in, rebuilt from its reset exactly, whatever the
        model did during it. Then :meth:`load_manifold_state`."""
        self._replay = [np.asarray(a, dtype=self.env.action_space.dtype) for a in actions]

    def load_manifold_state(self, state: dict[str, Any]) -> None:
        """Put back a :meth:`manifold_state` (after its episode is rebuilt, if it had steps).

        Raises:
            ValueError: If the manifold is frozen or of other settings, or the replay of
                :meth:`replay_inner_actions` has steps left.
        """
        if not self.manifold.online.learn:
            raise ValueError("a frozen manifold (learn=False) takes no online state")
        if self._replay:
            raise ValueError(
                f"{len(self._replay)} replayed commands were not sent: rebuild the episode "
                "(reset, then one step per command) before loading the manifold's state"
            )
        self.manifold.online.load_state_dict(state["learner"])
        self.manifold.load_acting_state(state["acting"])
        self._episode_actions = list(state["episode_actions"].numpy().copy())

    def manifold_weights(self) -> dict[str, torch.Tensor]:
        """The model's weights and normaliser now (CPU copies): what acting reads."""
        return {k: v.detach().cpu().clone() for k, v in self.dynamics.state_dict().items()}

    def load_manifold_weights(self, weights: dict[str, torch.Tensor]) -> None:
        """Act on ``weights`` (a :meth:`manifold_weights`): e.g. an evaluation env, frozen,
        acting on the manifold an online one has learned so far."""
        self.dynamics.load_state_dict(weights)
        self.refresh()


def find_jose_wrapper(env: Any) -> JoSEActionWrapper | None:
    """The outermost :class:`JoSEActionWrapper` in ``env``'s wrapper chain, or ``None``.

    Gymnasium reaches a wrapper's attributes (``env.get_wrapper_attr``) but not the wrapper
    itself; this walks ``.env`` down from ``env`` (itself included).

    Example:
        >>> import gymnasium as gym, jose_gym
        >>> type(find_jose_wrapper(gym.make("JoSE-MuscleFinger-v0"))).__name__
        'JoSEActionWrapper'
        >>> find_jose_wrapper(gym.make("JoSE-MuscleFinger-Muscles-v0")) is None
        True
    """
    level = env
    while level is not None:
        if isinstance(level, JoSEActionWrapper):
            return level
        level = getattr(level, "env", None)
    return None
