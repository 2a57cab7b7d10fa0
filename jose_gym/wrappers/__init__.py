"""The Gymnasium wrappers that put an agent on the JoSE manifold.

- :class:`JoSEActionWrapper` (:mod:`jose_gym.wrappers.action`): one env, a k-dimensional latent
  action space over its muscles; :func:`find_jose_wrapper` finds it in a wrapper chain.
- :class:`JoSEVectorActionWrapper` and :func:`make_jose_vector_env`
  (:mod:`jose_gym.wrappers.vector`): a vector of raw envs with one shared model and one precoder
  pass for all of them.
- :class:`SB3VecEnv` (:mod:`jose_gym.wrappers.sb3_vec_env`): a Gymnasium vector env, such as the
  batched path, as a Stable-Baselines3 ``VecEnv``; imported on first use, so that
  ``import jose_gym`` does not import Stable-Baselines3.

The two JoSE wrappers act through :class:`jose_gym.manifold.LatentManifold`, the one place
``theta(s)`` is computed and guarded.

Example:
    >>> from jose_gym.wrappers import JoSEActionWrapper, SB3VecEnv, make_jose_vector_env
"""

import importlib
from typing import Any

from jose_gym.wrappers.action import JoSEActionWrapper, find_jose_wrapper
from jose_gym.wrappers.vector import JoSEVectorActionWrapper, PhysicsStateInfo, make_jose_vector_env

__all__ = [
    "JoSEActionWrapper",
    "JoSEVectorActionWrapper",
    "PhysicsStateInfo",
    "SB3VecEnv",
    "find_jose_wrapper",
    "make_jose_vector_env",
]

_LAZY = {"SB3VecEnv": "jose_gym.wrappers.sb3_vec_env"}
"""Exports imported on first access (module ``__getattr__``): they need Stable-Baselines3."""


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *_LAZY})
