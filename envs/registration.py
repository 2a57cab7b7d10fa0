"""Gymnasium registration of the JoSE MyoHand tasks on the raw 39-d muscle action.

:data:`MYOHAND_TASKS` lists the paper's tasks (name, entry point, episode length, kwargs);
:func:`register_jose_envs` registers each as ``JoSE-<name>-Muscles-v0``. Entry points are
strings, so registering imports neither MyoSuite nor MuJoCo; ``gymnasium.make`` does.
Like MyoSuite's own ids, each id ends in MyoSuite's ``MjInstabilityTerminationWrapper``
(MuJoCo divergence terminates the episode).

Example:
    >>> import gymnasium as gym
    >>> from jose_gym.envs.registration import raw_env_id, register_jose_envs
    >>> ids = register_jose_envs()
    >>> ids[0], raw_env_id("Baoding")
    ('JoSE-Baoding-Muscles-v0', 'JoSE-Baoding-Muscles-v0')
    >>> gym.spec("JoSE-PenTwirl-Muscles-v0").max_episode_steps
    50
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType
from typing import Any, NamedTuple

import gymnasium as gym
from gymnasium.envs.registration import WrapperSpec

__all__ = [
    "INSTABILITY_WRAPPER",
    "MYOHAND_TASKS",
    "MyoHandTask",
    "raw_env_id",
    "register_jose_envs",
]

_MODULE = "jose_gym.envs.myohand"

INSTABILITY_WRAPPER = WrapperSpec(
    name="MjInstabilityTerminationWrapper",
    entry_point="myosuite.envs.wrappers:MjInstabilityTerminationWrapper",
    kwargs={},
)
"""The outermost wrapper MyoSuite 3.0 gives each of its ids; the raw JoSE ids keep it."""


class MyoHandTask(NamedTuple):
    """One paper task: what ``gymnasium.register`` needs besides the id.

    Attributes:
        name: Task name in the id, ``JoSE-<name>-Muscles-v0`` (the latent id the JoSE wrapper
            registers is meant to be ``JoSE-<name>-v0``).
        entry_point: ``"module:Class"`` of the env.
        max_episode_steps: Episode length (REFERENCE §3 / paper appendix F-A).
        kwargs: Constructor kwargs of the id (the class defaults are the paper's settings).
        base_id: The MyoSuite 3.0.0 id the task is built on.
    """

    name: str
    entry_point: str
    max_episode_steps: int
    kwargs: Mapping[str, Any]
    base_id: str


def _task(name: str, cls: str, steps: int, base_id: str, **kwargs: Any) -> MyoHandTask:
    return MyoHandTask(name, f"{_MODULE}:{cls}", steps, MappingProxyType(kwargs), base_id)


MYOHAND_TASKS: tuple[MyoHandTask, ...] = (
    _task("Baoding", "JoSEBaodingEnv", 200, "myoChallengeBaodingP1-v1"),
    _task("DieReorient", "JoSEDieReorientEnv", 150, "myoChallengeDieReorientP2-v0"),
    _task("PenTwirl", "JoSEPenTwirlEnv", 50, "myoHandPenTwirlRandom-v0"),
    _task("KeyTurn", "JoSEKeyTurnEnv", 200, "myoHandKeyTurnRandom-v0"),
    _task("Reorient8", "JoSEReorient8Env", 50, "myoHandReorient8-v0"),
    _task("Reorient8Sparse", "JoSEReorient8Env", 50, "myoHandReorient8-v0", reward_type="sparse"),
    _task("Reorient100", "JoSEReorient100Env", 50, "myoHandReorient100-v0"),
    _task("ReorientID", "JoSEReorientIDEnv", 50, "myoHandReorientID-v0"),
    _task("ReorientOOD", "JoSEReorientOODEnv", 50, "myoHandReorientOOD-v0"),
)
"""The paper's MyoHand tasks, in the paper's order."""


def raw_env_id(name: str) -> str:
    """Gymnasium id of a task on the raw 39-d muscle action.

    Args:
        name: A task name of :data:`MYOHAND_TASKS`, e.g. ``"Baoding"``.

    Returns:
        ``"JoSE-<name>-Muscles-v0"``.

    Raises:
        ValueError: If ``name`` is not a task name.

    Example:
        >>> raw_env_id("Reorient8Sparse")
        'JoSE-Reorient8Sparse-Muscles-v0'
    """
    names = [task.name for task in MYOHAND_TASKS]
    if name not in names:
        raise ValueError(f"unknown MyoHand task {name!r}; use one of {names}")
    return f"JoSE-{name}-Muscles-v0"


def register_jose_envs() -> tuple[str, ...]:
    """Register every task of :data:`MYOHAND_TASKS` with Gymnasium, once.

    Idempotent: an id already registered with the same entry point, episode length and
    kwargs is left alone, so repeated calls (and repeated imports) warn about nothing.

    Returns:
        The raw ids, in the order of :data:`MYOHAND_TASKS`.

    Example:
        >>> register_jose_envs() == register_jose_envs()
        True
    """
    ids = []
    for task in MYOHAND_TASKS:
        env_id = raw_env_id(task.name)
        kwargs = dict(task.kwargs)
        existing = gym.registry.get(env_id)
        if not (
            existing is not None
            and existing.entry_point == task.entry_point
            and existing.max_episode_steps == task.max_episode_steps
            and existing.kwargs == kwargs
        ):
            gym.register(
                id=env_id,
                entry_point=task.entry_point,
                max_episode_steps=task.max_episode_steps,
                kwargs=kwargs,
                additional_wrappers=(INSTABILITY_WRAPPER,),
            )
        ids.append(env_id)
    return tuple(ids)
