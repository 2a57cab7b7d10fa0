"""Entry point of the latent ``JoSE-<name>-v0`` ids: the raw task inside a JoSEActionWrapper."""

from __future__ import annotations

import dataclasses
import inspect
from typing import Any

import gymnasium as gym

__all__ = ["make_latent_env"]


def make_latent_env(raw_id: str, **kwargs: Any) -> gym.Env:
    """Make the raw task ``raw_id`` and wrap it in :class:`jose_gym.JoSEActionWrapper`.

    Keyword arguments that :class:`~jose_gym.JoSEActionWrapper` accepts (``rank``,
    ``dynamics``, ``learn``, ``thompson``, ...) configure the wrapper; the others go to the raw
    env. The raw env is made without its time limit: the latent id carries the episode length
    (``gymnasium.make`` puts the ``TimeLimit`` outside the wrapper).

    Args:
        raw_id: A raw id, e.g. ``"JoSE-PenTwirl-Muscles-v0"``.
        **kwargs: Wrapper and env keyword arguments, as given to ``gymnasium.make``.

    Returns:
        The latent env.

    Raises:
        TypeError: If ``dynamics`` is a model object: ``gymnasium.make`` records its kwargs in
            ``env.spec``, which must stay rebuildable; save the model and pass its path.

    Example:
        >>> import gymnasium as gym, jose_gym
        >>> env = gym.make("JoSE-MuscleFinger-v0", hidden_sizes=(32, 32), seed=0)
        >>> env.action_space.shape, env.unwrapped.__class__.__name__
        ((3,), 'MuscleFingerReachEnv')
    """
    from jose_gym.wrapper import JoSEActionWrapper

    accepted = set(inspect.signature(JoSEActionWrapper).parameters) - {"env"}
    wrapper_kwargs = {name: kwargs.pop(name) for name in list(kwargs) if name in accepted}
    dynamics = wrapper_kwargs.get("dynamics")
    if (
        dynamics is not None
        and not isinstance(dynamics, str | bytes)
        and not hasattr(dynamics, "__fspath__")
    ):
        raise TypeError(
            "gymnasium.make records its keyword arguments in env.spec, so dynamics= must be a "
            "checkpoint path here: save the model with jose_gym.dynamics.save_dynamics and "
            "pass the path, or wrap the raw env yourself: JoSEActionWrapper(env, dynamics=model)"
        )
    spec = dataclasses.replace(gym.spec(raw_id), max_episode_steps=None)
    env = gym.make(spec, disable_env_checker=True, **kwargs)
    return JoSEActionWrapper(env, **wrapper_kwargs)
