"""Gymnasium-Robotics' Adroit hand tasks as JoSE raw envs (the ``robotics`` extra).

Each class is the Gymnasium-Robotics 1.4.2 env of its task (``-v1``, dense reward by default)
with three changes, none to the physics, observation or reward:

- ``info["solved"]`` is a Python ``bool`` after every ``step`` (a copy of Gymnasium-Robotics'
  ``info["success"]``) and after every ``reset`` (the same test on the reset state), the
  source of the fraction-solved metric of ``jose train`` / ``jose eval``, as on the MyoHand ids;
- pickling keeps ``reward_type`` (Gymnasium-Robotics 1.4.2 records only the ``MujocoEnv``
  keywords for ``EzPickle``, so a pickled sparse env came back dense);
- the action-to-``ctrl`` map is also exposed as ``action_to_ctrl``, through which
  :mod:`jose_gym.body.finite_difference` replays a step (without it, it takes a Gymnasium
  ``MujocoEnv``'s action as ``ctrl`` itself, which the Adroit envs do not do).

| class | Gymnasium-Robotics id | actuators (arm + hand) | observation | episode |
|---|---|---|---|---|
| ``JoSEAdroitPenEnv`` | ``AdroitHandPen-v1`` | 24 (0 + 24) | 45 | 200 |
| ``JoSEAdroitDoorEnv`` | ``AdroitHandDoor-v1`` | 28 (4 + 24) | 39 | 200 |
| ``JoSEAdroitHammerEnv`` | ``AdroitHandHammer-v1`` | 26 (2 + 24) | 46 | 200 |
| ``JoSEAdroitRelocateEnv`` | ``AdroitHandRelocate-v1`` | 30 (6 + 24) | 39 | 200 |

The hand is driven by *position* actuators, one per joint (joint transmission, no activation
state: ``model.na == 0``), not muscles. The action ``a`` in ``Box(-1, 1, (nu,), float32)`` is
Gymnasium-Robotics' own: ``ctrl = act_mean + clip(a, -1, 1) * act_rng`` is a joint target
anywhere in the actuator's ``ctrlrange`` (``a = 0``: the middle of every range), which a servo
of stiffness ``kp`` pulls the joint to (``kp`` 500 on the arm, 10 on the wrist, 1 on the
fingers). The arm joints are ``ARTz, ARRx, ARRy, ARRz`` (Door), ``ARRx, ARRy`` (Hammer) and
``ARTx, ARTy, ARTz, ARRx, ARRy, ARRz`` (Relocate; ``ART*`` slide in metres, the rest are hinges).
:class:`jose_gym.JoSEActionWrapper` with ``actuators="all"`` drives every actuator and models
the ``qvel`` of every actuated DoF, arm included; the object's DoFs (pen, hammer, ball, door,
latch, nail) are unactuated and left out. Its physics state is ``(qpos, qvel)``: the task's
randomised goal and object placement live in the MuJoCo model (``body_quat``, ``body_pos``,
``site_pos``), not in ``qpos``.

The classes are built on first access, so this module imports without gymnasium-robotics;
then accessing a class raises ``ImportError`` naming the extra. The ids are registered by
:func:`jose_gym.envs.registration.register_jose_envs` when gymnasium-robotics is installed.

Example:
    >>> import numpy as np
    >>> from jose_gym.envs.adroit import JoSEAdroitPenEnv
    >>> env = JoSEAdroitPenEnv()
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape, env.action_space.shape, info["solved"]
    ((45,), (24,), False)
    >>> info = env.step(np.zeros(24, np.float32))[-1]
    >>> type(info["solved"]).__name__
    'bool'
"""

from __future__ import annotations

import functools
import importlib
from typing import Any

import numpy as np
from gymnasium.utils import EzPickle

from jose_gym.envs.keywords import StrictKeywordsMixin

# The classes are built on first access by the module's __getattr__ (below).
__all__ = [
    "JoSEAdroitDoorEnv",  # noqa: F822
    "JoSEAdroitHammerEnv",  # noqa: F822
    "JoSEAdroitPenEnv",  # noqa: F822
    "JoSEAdroitRelocateEnv",  # noqa: F822
]

_INSTALL = "pip install 'jose_gym[robotics]' (gymnasium-robotics)"


class _AdroitTask(StrictKeywordsMixin):
    """What the JoSE raw ids change on a Gymnasium-Robotics Adroit env (module docstring)."""

    def __init__(self, reward_type: str = "dense", **kwargs: Any) -> None:
        super().__init__(reward_type=reward_type, **kwargs)
        EzPickle.__init__(self, reward_type=reward_type, **kwargs)

    def action_to_ctrl(self, action: np.ndarray) -> np.ndarray:
        """The ``ctrl`` that ``step(action)`` simulates (Gymnasium-Robotics' map), pure."""
        return self.act_mean + np.clip(action, -1.0, 1.0) * self.act_rng

    def _solved(self) -> bool:  # pragma: no cover - every task class overrides it
        raise NotImplementedError

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = super().step(action)
        info["solved"] = bool(info["success"])
        return obs, reward, terminated, truncated, info

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = super().reset(seed=seed, options=options)
        return obs, {**info, "solved": self._solved()}


class _PenTask(_AdroitTask):
    """AdroitPen: turn the pen in the fixed hand to a random target orientation.

    Gymnasium-Robotics' ``AdroitHandPenEnv`` (``AdroitHandPen-v1``): 24 hand actuators, the
    base fixed, 45 observations, 5 MuJoCo steps of 2 ms per step, 200 steps per episode.
    ``info["solved"]``: the pen within 0.075 m of its place and its axis within a cosine of
    0.95 of the target's. ``reward_type="sparse"`` gives Gymnasium-Robotics' sparse reward.
    """

    def _solved(self) -> bool:
        xpos = self.data.site_xpos
        distance = np.linalg.norm(self.data.xpos[self.obj_body_id] - xpos[self.eps_ball_site_id])
        pen = (xpos[self.obj_t_site_id] - xpos[self.obj_b_site_id]) / self.pen_length
        target = (xpos[self.tar_t_site_id] - xpos[self.tar_b_site_id]) / self.tar_length
        return bool(distance < 0.075 and np.dot(pen, target) > 0.95)


class _DoorTask(_AdroitTask):
    """AdroitDoor: undo the latch and swing the door open.

    Gymnasium-Robotics' ``AdroitHandDoorEnv`` (``AdroitHandDoor-v1``): 28 actuators (4 arm,
    24 hand), 39 observations, 200 steps per episode. ``info["solved"]``: the door hinge at
    1.35 rad or more.
    """

    def _solved(self) -> bool:
        return bool(self.data.qpos[self.door_hinge_addrs] >= 1.35)


class _HammerTask(_AdroitTask):
    """AdroitHammer: pick up the hammer and drive the nail into the board.

    Gymnasium-Robotics' ``AdroitHandHammerEnv`` (``AdroitHandHammer-v1``): 26 actuators (2 arm,
    24 hand), 46 observations, 200 steps per episode. ``info["solved"]``: the nail within
    0.01 m of its goal.
    """

    def _solved(self) -> bool:
        xpos = self.data.site_xpos
        return bool(np.linalg.norm(xpos[self.target_obj_site_id] - xpos[self.goal_site_id]) < 0.01)


class _RelocateTask(_AdroitTask):
    """AdroitRelocate: grasp the ball and carry it to a random target in the air.

    Gymnasium-Robotics' ``AdroitHandRelocateEnv`` (``AdroitHandRelocate-v1``): 30 actuators
    (6 arm, 24 hand), 39 observations, 200 steps per episode. ``info["solved"]``: the ball
    within 0.1 m of the target.
    """

    def _solved(self) -> bool:
        ball = self.data.xpos[self.obj_body_id]
        return bool(np.linalg.norm(ball - self.data.site_xpos[self.target_obj_site_id]) < 0.1)


# class name -> (its changes, Gymnasium-Robotics module under envs.adroit_hand, base class)
_CLASSES: dict[str, tuple[type, str, str]] = {
    "JoSEAdroitPenEnv": (_PenTask, "adroit_pen", "AdroitHandPenEnv"),
    "JoSEAdroitDoorEnv": (_DoorTask, "adroit_door", "AdroitHandDoorEnv"),
    "JoSEAdroitHammerEnv": (_HammerTask, "adroit_hammer", "AdroitHandHammerEnv"),
    "JoSEAdroitRelocateEnv": (_RelocateTask, "adroit_relocate", "AdroitHandRelocateEnv"),
}


@functools.cache
def _adroit_class(name: str) -> type:
    """Build (once) the class ``name`` on its Gymnasium-Robotics base class."""
    changes, module, base = _CLASSES[name]
    try:
        robotics = importlib.import_module(f"gymnasium_robotics.envs.adroit_hand.{module}")
    except ImportError as error:
        raise ImportError(f"jose_gym.envs.adroit.{name} needs {_INSTALL}: {error}") from error
    namespace = {"__module__": __name__, "__qualname__": name, "__doc__": changes.__doc__}
    return type(name, (changes, getattr(robotics, base)), namespace)


def __getattr__(name: str) -> type:
    if name in _CLASSES:
        return _adroit_class(name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *_CLASSES})
