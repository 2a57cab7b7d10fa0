"""A Gymnasium ``VectorEnv`` as a Stable-Baselines3 ``VecEnv``, so that SB3 trains on it.

Stable-Baselines3's algorithms take their own ``VecEnv`` (``DummyVecEnv``, ``SubprocVecEnv``),
not a Gymnasium ``VectorEnv`` such as the batched JoSE path
(:func:`jose_gym.wrappers.vector.make_jose_vector_env`). :class:`SB3VecEnv` steps a
``VectorEnv`` with SB3's semantics, exactly those of a ``DummyVecEnv`` over the same sub-envs:

- **Same-step reset.** A sub-env whose episode ends at a step (terminated or truncated) comes
  back already reset: the step's observation is the first of its next episode, its info holds
  the last one as ``"terminal_observation"`` and the step's own info, and ``reset_infos`` the
  info of the reset. Each Gymnasium autoreset mode (https://farama.org/Vector-Autoreset-Mode)
  is turned into this one:

  - ``SAME_STEP``: already so; the last observation and info are taken from the vector env's
    ``info["final_obs"]`` and ``info["final_info"]``.
  - ``NEXT_STEP`` (Gymnasium's default): the ended sub-envs alone are reset at once,
    ``reset(options={"reset_mask": ended})`` (Gymnasium >= 1.1, sync and async vector envs),
    so that the next action of such a sub-env acts on its new episode instead of being dropped
    by the vector env's own autoreset (which never comes: the masked reset cancels it).
  - ``DISABLED``: the same masked reset.

  The batched JoSE wrapper (:class:`~jose_gym.wrappers.vector.JoSEVectorActionWrapper`, next-step
  autoreset) takes the same masked reset: it restarts those sub-envs' manifold state alone.

- **Infos as a list of dicts**, one per sub-env: a key with a Gymnasium mask ``"_key"`` appears
  where the mask holds, an array of one row per sub-env without a mask is split by rows (the
  JoSE wrapper's ``info["jose"]["muscle_action"]``), any other value is given to every
  sub-env; ``"TimeLimit.truncated"`` is ``truncated and not terminated``, as SB3 adds it.

- **Seeds and options at the next reset**: ``seed(s)`` gives sub-env ``i`` the seed ``s + i`` at
  the next :meth:`~SB3VecEnv.reset` (SB3's rule, which is also Gymnasium's for
  ``reset(seed=s)``), ``set_options`` one options dict for all of them.

- ``get_attr``, ``set_attr``, ``env_method`` and ``env_is_wrapped`` reach the sub-envs of a
  ``SyncVectorEnv`` (also under vector wrappers) one by one, as ``DummyVecEnv`` does; on other
  vector envs they go through the vector env's ``get_attr``/``set_attr``/``call`` on all
  sub-envs (one index at a time is refused there, and ``env_is_wrapped`` answers ``False``).

Observations are copied out of the vector env and rewards are ``float32``, as in
``DummyVecEnv``.

Example:
    >>> import gymnasium as gym
    >>> import numpy as np
    >>> envs = SB3VecEnv(gym.make_vec("CartPole-v1", 2, vectorization_mode="sync"))
    >>> envs.seed(0)
    [0, 1]
    >>> envs.reset().shape
    (2, 4)
    >>> for _ in range(30):  # random play ends episodes: each sub-env comes back reset
    ...     obs, rewards, dones, infos = envs.step(np.array([0, 1]))
    ...     if dones.any():
    ...         break
    >>> i = int(np.flatnonzero(dones)[0])
    >>> infos[i]["terminal_observation"].shape, bool(np.abs(obs[i]).max() <= 0.05)
    ((4,), True)
    >>> envs.close()

    With Stable-Baselines3, on the batched JoSE path (frozen shipped manifold):

    >>> from stable_baselines3 import PPO
    >>> from jose_gym.wrappers import make_jose_vector_env
    >>> envs = SB3VecEnv(make_jose_vector_env("JoSE-MuscleFinger-v0", 2, pretrained=True))
    >>> model = PPO("MlpPolicy", envs, n_steps=32, batch_size=32, n_epochs=1, seed=0)
    >>> model.learn(64).num_timesteps
    64
    >>> envs.close()
"""

from __future__ import annotations

from collections.abc import Sequence
from copy import deepcopy
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from stable_baselines3.common.env_util import is_wrapped
from stable_baselines3.common.vec_env.base_vec_env import (
    VecEnv,
    VecEnvIndices,
    VecEnvObs,
    VecEnvStepReturn,
)

__all__ = ["SB3VecEnv"]


def _split_infos(infos: dict[str, Any], num_envs: int) -> list[dict[str, Any]]:
    """A Gymnasium vector env's ``info`` dict as one dict per sub-env (module docs).

    Args:
        infos: The batched info, keys with their masks ``"_key"``; nested dicts alike.
        num_envs: Number of sub-envs.

    Example:
        >>> infos = {"k": np.array([0.0, 0.5]), "_k": np.array([False, True]),
        ...          "rows": np.array([[1, 2], [3, 4]]), "count": 3}
        >>> first, second = _split_infos(infos, 2)
        >>> sorted(first), sorted(second)
        (['count', 'rows'], ['count', 'k', 'rows'])
        >>> second["rows"].tolist(), float(second["k"]), first["count"]
        ([3, 4], 0.5, 3)
    """
    split: list[dict[str, Any]] = [{} for _ in range(num_envs)]
    for key, value in infos.items():
        if key.startswith("_") and key[1:] in infos:
            continue  # the mask of infos[key[1:]]
        mask = infos.get(f"_{key}")
        if isinstance(value, dict):
            parts = _split_infos(value, num_envs)
        elif isinstance(value, np.ndarray) and value.ndim > 0 and len(value) == num_envs:
            parts = [_copy(value[i]) for i in range(num_envs)]
        else:  # one value for all sub-envs (e.g. the JoSE wrapper's counters)
            parts = [value] * num_envs
        for i in range(num_envs):
            if mask is None or mask[i]:
                split[i][key] = parts[i]
    return split


def _copy(value: Any) -> Any:
    return value.copy() if isinstance(value, np.ndarray) else value


def _row(obs: VecEnvObs, i: int) -> Any:
    """Sub-env ``i``'s observation, copied, out of a batched one (an array or a dict)."""
    if isinstance(obs, dict):
        return {key: _row(value, i) for key, value in obs.items()}
    return np.array(obs[i])


def _copy_obs(obs: VecEnvObs) -> VecEnvObs:
    if isinstance(obs, dict):
        return {key: _copy_obs(value) for key, value in obs.items()}
    return np.array(obs)


class SB3VecEnv(VecEnv):
    """A Stable-Baselines3 ``VecEnv`` over a Gymnasium ``VectorEnv`` (module docs).

    Args:
        vector_env: The vector env, any autoreset mode; the attribute :attr:`vector_env`.
    """

    def __init__(self, vector_env: VectorEnv) -> None:
        self.vector_env = vector_env
        mode = vector_env.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP)
        self.autoreset_mode = AutoresetMode(mode)
        sub_envs = getattr(vector_env.unwrapped, "envs", None)
        self._sub_envs: list[gym.Env] | None = None if sub_envs is None else list(sub_envs)
        self._actions: np.ndarray | None = None
        super().__init__(
            vector_env.num_envs, vector_env.single_observation_space, vector_env.single_action_space
        )

    def reset(self) -> VecEnvObs:
        """Reset every sub-env, with the seeds of :meth:`seed` and the options of
        :meth:`set_options` if they were set since the last reset."""
        seeds: int | list[int | None] | None = list(self._seeds)
        first = self._seeds[0]
        if all(seed is None for seed in self._seeds):
            seeds = None
        elif isinstance(first, int) and self._seeds == list(range(first, first + self.num_envs)):
            seeds = first  # the same seeds, and what a vector env of its own kind takes
        options = None
        if any(self._options):
            if any(option != self._options[0] for option in self._options):
                raise ValueError("SB3VecEnv passes one options dict to all sub-envs")
            options = deepcopy(self._options[0])
        obs, infos = self.vector_env.reset(seed=seeds, options=options)
        self.reset_infos = _split_infos(infos, self.num_envs)
        self._reset_seeds()
        self._reset_options()
        return _copy_obs(obs)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        obs, rewards, terminated, truncated, infos = self.vector_env.step(self._actions)
        terminated = np.asarray(terminated, bool)
        truncated = np.asarray(truncated, bool)
        dones = terminated | truncated
        step_infos = _split_infos(infos, self.num_envs)
        ended = np.flatnonzero(dones)
        terminal: dict[int, Any] = {}
        if self.autoreset_mode == AutoresetMode.SAME_STEP:
            for i in ended:  # obs and info are the reset's; the episode's end is in final_*
                info = step_infos[i]
                terminal[i] = info.pop("final_obs")
                final_info = info.pop("final_info", {})
                self.reset_infos[i] = info
                step_infos[i] = final_info
        elif ended.size:  # NEXT_STEP or DISABLED: reset the ended sub-envs now
            terminal = {i: _row(obs, i) for i in ended}
            obs, reset_info = self.vector_env.reset(options={"reset_mask": dones.copy()})
            reset_infos = _split_infos(reset_info, self.num_envs)
            for i in ended:
                self.reset_infos[i] = reset_infos[i]
        for i, info in enumerate(step_infos):
            info["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
            if i in terminal:
                info["terminal_observation"] = terminal[i]
        return _copy_obs(obs), np.asarray(rewards, np.float32), dones, step_infos

    def close(self) -> None:
        self.vector_env.close()

    def get_images(self) -> Sequence[np.ndarray | None]:
        return list(self.vector_env.call("render"))

    def _indices(self, indices: VecEnvIndices) -> list[int]:
        return list(self._get_indices(indices))

    def _all(self, indices: list[int]) -> bool:
        return sorted(indices) == list(range(self.num_envs))

    def _refuse(self, what: str) -> NotImplementedError:
        return NotImplementedError(
            f"{what} on some sub-envs alone needs a SyncVectorEnv "
            f"({type(self.vector_env.unwrapped).__name__} calls all of them at once)"
        )

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The attribute ``attr_name`` of the sub-envs (as ``env.get_wrapper_attr``)."""
        indices = self._indices(indices)
        if self._sub_envs is not None:
            return [self._sub_envs[i].get_wrapper_attr(attr_name) for i in indices]
        if attr_name == "render_mode":  # the vector env renders them (SB3 asks at __init__)
            return [self.vector_env.render_mode] * len(indices)
        values = self.vector_env.get_attr(attr_name)
        return [values[i] for i in indices]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set ``attr_name`` to ``value`` on the sub-envs (as ``env.set_wrapper_attr``)."""
        indices = self._indices(indices)
        if self._sub_envs is not None:
            for i in indices:
                self._sub_envs[i].set_wrapper_attr(attr_name, value)
        elif self._all(indices):
            self.vector_env.set_attr(attr_name, [value] * self.num_envs)
        else:
            raise self._refuse("set_attr")

    def env_method(
        self,
        method_name: str,
        *method_args: Any,
        indices: VecEnvIndices = None,
        **method_kwargs: Any,
    ) -> list[Any]:
        """Call the sub-envs' method ``method_name`` and return what each returned."""
        indices = self._indices(indices)
        if self._sub_envs is not None:
            return [
                self._sub_envs[i].get_wrapper_attr(method_name)(*method_args, **method_kwargs)
                for i in indices
            ]
        if not self._all(indices):
            raise self._refuse("env_method")
        return list(self.vector_env.call(method_name, *method_args, **method_kwargs))

    def env_is_wrapped(
        self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None
    ) -> list[bool]:
        """Whether each sub-env is wrapped in ``wrapper_class`` (``False`` where the sub-envs
        are not in this process)."""
        indices = self._indices(indices)
        if self._sub_envs is None:
            return [False] * len(indices)
        return [is_wrapped(self._sub_envs[i], wrapper_class) for i in indices]
