"""MyoSuite's fixed-target manipulation tasks, for learning comparisons at CPU scale.

The paper's tasks draw a new goal or object pose every episode, and SAC shows no solved step on
them within the budget a 2-core machine affords. MyoSuite's ``Fixed`` variants keep the body,
the object and the reward, but start every episode the same way, so an agent meets one
manipulation problem many times: on ``myoHandKeyTurnFixed-v0`` a 30k-step pilot already
separates the JoSE latent action from the raw muscles (``benchmarks/RESULTS.md``,
"Manipulation"). Each class is MyoSuite 3.0.0's env of that id, unchanged apart from a
Python-bool ``info["solved"]``, and acts on the shipped manifold of its body (the Random
variant's: the same MuJoCo model, actuators and state layout):

| class | MyoSuite 3.0.0 id | shipped manifold | episode |
|---|---|---|---|
| :class:`JoSEKeyTurnFixedEnv` | ``myoHandKeyTurnFixed-v0`` | ``keyturn_rank15`` | 200 |
| :class:`JoSEPenTwirlFixedEnv` | ``myoHandPenTwirlFixed-v0`` | ``pentwirl_rank15`` | 50 |

Fixed tasks reset deterministically (every seed gives the same first observation), so one
evaluation episode tells as much as ten.
"""

from __future__ import annotations

from typing import Any

from myosuite.envs.myo.tasks.basic.hand.pen import PenTwirlFixedEnvV0

from jose_gym.envs.myohand import JoSEKeyTurnEnv, _PenTwirlMixin

__all__ = ["KEY_TURN_FIXED_GOAL", "JoSEKeyTurnFixedEnv", "JoSEPenTwirlFixedEnv"]

KEY_TURN_FIXED_GOAL = 3.14
"""Key angle (rad) that solves ``myoHandKeyTurnFixed-v0`` (MyoSuite 3.0.0's ``KeyTurnEnvV0``
default ``goal_th``; the Random variant asks for 2 pi)."""


class JoSEKeyTurnFixedEnv(JoSEKeyTurnEnv):
    """KeyTurnFixed: turn a key half a turn from one fixed start (``myoHandKeyTurnFixed-v0``).

    As :class:`~jose_gym.envs.myohand.JoSEKeyTurnEnv` (same model, observation and reward
    terms) with MyoSuite's fixed settings: the key starts at angle 0 in its model position
    every episode (``key_init_range=(0, 0)``), and the task is solved once the key is past
    ``goal_th`` = 3.14 rad. 200 steps of 20 ms per episode.

    Args:
        key_init_range: ``(low, high)`` range of the initial key angle (rad).
        goal_th: Key angle (rad) over which the task counts as solved.
        **kwargs: Further :class:`~jose_gym.envs.myohand.JoSEKeyTurnEnv` arguments.

    Example:
        >>> env = JoSEKeyTurnFixedEnv()
        >>> first = [env.reset(seed=seed)[0][46] for seed in (0, 1)]
        >>> bool(first[0] == first[1] == 0.0)
        True
    """

    def __init__(
        self,
        *,
        key_init_range: tuple[float, float] = (0.0, 0.0),
        goal_th: float = KEY_TURN_FIXED_GOAL,
        **kwargs: Any,
    ) -> None:
        super().__init__(key_init_range=key_init_range, goal_th=goal_th, **kwargs)


class JoSEPenTwirlFixedEnv(_PenTwirlMixin, PenTwirlFixedEnvV0):
    """PenTwirlFixed: turn a pen to one fixed target orientation (``myoHandPenTwirlFixed-v0``).

    As :class:`~jose_gym.envs.myohand.JoSEPenTwirlEnv` (same model, observation, reward,
    success test and arguments) with MyoSuite's fixed target: the target body keeps its model
    orientation instead of one drawn per episode. 50 steps of 10 ms per episode.

    Args:
        model_recipe: MyoSuite model recipe of the task.
        frame_skip: MuJoCo steps per env step.
        seed: Seed of the env's random generator.
        **kwargs: Further ``PenTwirlFixedEnvV0`` arguments.

    Example:
        >>> env = JoSEPenTwirlFixedEnv()
        >>> obs, info = env.reset(seed=0)
        >>> obs.shape, type(info["solved"]).__name__
        ((83,), 'bool')
    """
