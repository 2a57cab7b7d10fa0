"""A batched JoSE latent action over a vector of envs: one precoder pass for all sub-envs.

:class:`JoSEActionWrapper` inside each sub-env of a vector env works (sync, async, SB3), but
every sub-env then evaluates its own precoder and keeps its own model. The vector path here
wraps a vector env of *raw* envs instead: one shared dynamics model, one
:class:`~jose_gym.dynamics.snapshot.PrecoderSnapshot` pass over the states of all sub-envs per
step, one replay memory fed by all of them. The sub-envs report their physics state and next
controlled velocities through ``info`` (:class:`PhysicsStateInfo`), so the path works for
Gymnasium's ``SyncVectorEnv`` and ``AsyncVectorEnv`` alike.

Example:
    >>> envs = make_jose_vector_env("JoSE-MuscleFinger-Muscles-v0", 3, rank=2, seed=0)
    >>> envs.action_space.shape
    (3, 2)
    >>> obs, info = envs.reset(seed=0)
    >>> obs, reward, terminated, truncated, info = envs.step(envs.action_space.sample())
    >>> info["jose"]["muscle_action"].shape
    (3, 7)
    >>> envs.close()
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any, Literal

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv, VectorWrapper

from jose_gym.body.mujoco_access import STATE_KEY, VELOCITY_KEY, BodyLayout, LayoutReader
from jose_gym.dynamics import ControlAffineDynamics
from jose_gym.envs.latent import resolve_manifold_settings
from jose_gym.envs.registration import pretrained_name, split_latent_id
from jose_gym.manifold import DynamicsSource, LatentManifold, ManifoldConfig

__all__ = ["JoSEVectorActionWrapper", "PhysicsStateInfo", "make_jose_vector_env"]


class PhysicsStateInfo(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Report the JoSE physics state (and, after a step, the controlled velocities) in ``info``.

    ``info["physics_state"]`` is ``concat(qpos, qvel, act)`` and ``info["joint_velocity"]``
    the ``qvel`` of the layout's DoFs, both float32, after ``reset`` and ``step``: the same
    capture, under the same keys, as :class:`jose_gym.agents.PhysicsStateObservation`
    (:meth:`~jose_gym.body.mujoco_access.LayoutReader.capture`). The layout is the attribute
    :attr:`jose_layout`.

    Args:
        env: A MuJoCo-based env.
        actuators: ``"muscles"`` or ``"all"``
            (see :class:`~jose_gym.body.mujoco_access.BodyLayout`).
        dofs: Controlled DoFs; default: all the actuators move.
    """

    def __init__(
        self,
        env: gym.Env,
        actuators: Literal["muscles", "all"] = "muscles",
        dofs: Sequence[int | str] | None = None,
    ) -> None:
        gym.utils.RecordConstructorArgs.__init__(
            self, actuators=actuators, dofs=None if dofs is None else list(dofs)
        )
        gym.Wrapper.__init__(self, env)
        self.jose_layout = BodyLayout.from_env(env, actuators=actuators, dofs=dofs)
        self._reader = LayoutReader(env, self.jose_layout)

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self._reader.attach()  # an env may rebuild its simulation at reset
        return obs, {**info, **self._reader.capture()}

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, terminated, truncated, {**info, **self._reader.capture()}


class JoSEVectorActionWrapper(VectorWrapper):
    """The latent JoSE action over a vector env whose sub-envs carry :class:`PhysicsStateInfo`.

    Same arguments and behaviour as :class:`jose_gym.JoSEActionWrapper` (a
    :class:`~jose_gym.manifold.ManifoldConfig` and/or its fields as keywords, and
    ``dynamics``; the online-learning cadence counts env steps of all sub-envs together), with
    one model shared by every sub-env.
    Transitions across an autoreset are not recorded (the vector env ignores the action of
    that step). ``info["jose"]`` holds the batched ``muscle_action`` and the counters. With
    ``precoder_every=N > 1`` each sub-env holds its own precoder for ``N`` steps from the
    start of its episode: a sub-env that resets gets a fresh one at its next step, and the
    pass runs on the due sub-envs alone (``manifold.acting_precoders`` and
    ``manifold.precoder_age`` per sub-env).

    Args:
        env: A vector env (``"next_step"`` autoreset) of raw envs wrapped in
            :class:`PhysicsStateInfo`; see :func:`make_jose_vector_env`.
        config: As for :class:`jose_gym.JoSEActionWrapper`.
        dynamics: As for :class:`jose_gym.JoSEActionWrapper`.
        **settings: As for :class:`jose_gym.JoSEActionWrapper`.
    """

    def __init__(
        self,
        env: VectorEnv,
        config: ManifoldConfig | None = None,
        *,
        dynamics: DynamicsSource = None,
        **settings: Any,
    ) -> None:
        config = ManifoldConfig.from_kwargs(settings, base=config)
        super().__init__(env)
        if env.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP) != AutoresetMode.NEXT_STEP:
            raise ValueError("JoSEVectorActionWrapper needs a vector env with next-step autoreset")
        layouts = env.get_attr("jose_layout")
        if any(layout != layouts[0] for layout in layouts):
            raise ValueError("all sub-envs must share one body layout (the same env)")
        self.layout: BodyLayout = layouts[0]
        self.config = config
        self.manifold = LatentManifold(
            self.layout, env.single_action_space, self.num_envs, config=config, dynamics=dynamics
        )
        self.latent_dim = self.manifold.latent_dim
        self.single_action_space = spaces.Box(-1.0, 1.0, (self.latent_dim,), np.float32)
        self.action_space = spaces.Box(
            -1.0, 1.0, (self.num_envs, self.latent_dim), np.float32, seed=config.seed
        )
        self._states = np.zeros((self.num_envs, self.layout.state_dim), np.float32)
        self._autoreset_next = np.zeros(self.num_envs, bool)  # sub-envs whose next step resets

    @property
    def dynamics(self) -> ControlAffineDynamics:
        """The dynamics model shared by all sub-envs (after changing it: :meth:`refresh`)."""
        return self.manifold.dynamics

    def refresh(self) -> None:
        """Act on the model's current weights (as :meth:`jose_gym.JoSEActionWrapper.refresh`)."""
        self.manifold.online.refresh()

    def precoder(self) -> np.ndarray:
        """Current precoders of all sub-envs, ``(num_envs, n_actuators, k)``, without dropout."""
        return self.manifold.precoders(self._states, sample=False)

    def save_dynamics(self, path: str | os.PathLike[str]) -> None:
        """Write the shared dynamics model to ``path`` (atomically)."""
        self.manifold.save(path, getattr(self.env.spec, "id", None))

    def reset(
        self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """Reset the sub-envs: all of them, or with ``options={"reset_mask": mask}`` (Gymnasium's
        partial reset) those of ``mask`` alone, whose physics state, pending autoreset and
        manifold episode (held precoder, Thompson sample) start anew while the others go on."""
        mask = None if options is None else options.get("reset_mask")
        obs, info = self.env.reset(seed=seed, options=options)
        if seed is not None:
            first = seed if isinstance(seed, int) else seed[0]
            self.manifold.seed(first)
            self.action_space.seed(first)
        states = np.asarray(info[STATE_KEY], np.float32)
        if mask is None:
            self._states = states
            self._autoreset_next[:] = False
            self.manifold.new_episode()
        else:
            mask = np.asarray(mask, bool)
            self._states[mask] = states[mask]
            self._autoreset_next[mask] = False
            self.manifold.new_episode(mask)
        return obs, info

    def step(self, actions: Any) -> tuple[Any, Any, Any, Any, dict[str, Any]]:
        z = self.manifold.check_latents(actions, self.action_space.shape)
        inner, unit = self.manifold.act(z, self._states)
        obs, reward, terminated, truncated, info = self.env.step(inner)
        states = np.asarray(info[STATE_KEY], np.float32)
        targets = np.asarray(info[VELOCITY_KEY], np.float32)
        autoreset = self._autoreset_next  # these sub-envs ignored the action and reset
        for i in np.flatnonzero(~autoreset):
            self.manifold.online.record(self._states[i], unit[i], targets[i])
        if autoreset.any():
            self.manifold.new_episode(autoreset)
        self._autoreset_next = np.logical_or(terminated, truncated)
        self._states = states
        info = dict(info)
        info["jose"] = self.manifold.step_info(inner)
        return obs, reward, terminated, truncated, info


def make_jose_vector_env(
    env_id: str,
    num_envs: int,
    *,
    vectorization_mode: Literal["sync", "async"] = "sync",
    vector_kwargs: dict[str, Any] | None = None,
    actuators: Literal["muscles", "all"] | None = None,
    dofs: Sequence[int | str] | None = None,
    env_kwargs: dict[str, Any] | None = None,
    pretrained: bool | None = None,
    **wrapper_kwargs: Any,
) -> JoSEVectorActionWrapper:
    """A vector of ``num_envs`` raw envs ``env_id`` behind one batched JoSE latent action.

    The manifold follows the latent ids' default (:func:`jose_gym.envs.latent.make_latent_env`,
    through the same :func:`~jose_gym.envs.latent.resolve_manifold_settings`): the one that
    ships for the task's body, frozen and deterministic, unless ``pretrained=False`` (a new
    model learned online from scratch) or ``dynamics=PATH`` is given, or none ships.

    Args:
        env_id: A raw (muscle-action) id, e.g. ``"JoSE-PenTwirl-Muscles-v0"``, or a latent id
            ``JoSE-<task>-v0``, mapped to its raw id. The latent id's own wrapper settings
            (such as ``JoSE-MuscleFinger-v0``'s rank 3) are the defaults either way.
        num_envs: Number of sub-envs.
        vectorization_mode: ``"sync"`` or ``"async"``.
        vector_kwargs: Passed to the vector env (e.g. ``{"context": "spawn"}``).
        actuators: As for :class:`PhysicsStateInfo`; ``None``: the latent id's (the Adroit
            ids': ``"all"``), else ``"muscles"``.
        dofs: As for :class:`PhysicsStateInfo`.
        env_kwargs: Keyword arguments of the raw env.
        pretrained: ``None`` (default): the task's shipped manifold where one ships and no
            ``dynamics`` is given; ``True``: that manifold (an error where none ships);
            ``False``: not (a new model, or ``dynamics``). As ``gymnasium.make(latent_id,
            pretrained=...)``.
        **wrapper_kwargs: Keyword arguments of :class:`JoSEVectorActionWrapper`.

    Raises:
        ValueError: If ``pretrained=True`` but no manifold ships for the task.
        TypeError: If a setting does not apply to the shipped manifold (a new model's, such
            as ``hidden_sizes``, or online learning's without ``learn``); the message names
            the fix, ``pretrained=False``.

    Example:
        >>> envs = make_jose_vector_env("JoSE-MuscleFinger-v0", 2)  # the shipped manifold
        >>> envs.config.learn, envs.config.thompson
        (False, 'off')
        >>> make_jose_vector_env("JoSE-MuscleFinger-v0", 2, pretrained=False).config.learn
        True
    """
    env_id, latent_defaults = split_latent_id(env_id)
    latent_defaults = dict(latent_defaults)
    default_actuators = latent_defaults.pop("actuators", "muscles")
    layout = {"actuators": default_actuators if actuators is None else actuators, "dofs": dofs}
    settings = resolve_manifold_settings(
        env_id, pretrained_name(env_id), pretrained, {**latent_defaults, **wrapper_kwargs, **layout}
    )
    actuators, dofs = settings.pop("actuators"), settings.pop("dofs")
    envs = gym.make_vec(
        env_id,
        num_envs=num_envs,
        vectorization_mode=vectorization_mode,
        vector_kwargs=vector_kwargs,
        wrappers=[lambda env: PhysicsStateInfo(env, actuators=actuators, dofs=dofs)],
        **(env_kwargs or {}),
    )
    return JoSEVectorActionWrapper(envs, **settings)
