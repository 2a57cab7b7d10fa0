"""MyoSuite's fixed-target manipulation tasks, for learning comparisons at CPU scale.

The paper's tasks draw a new goal or object pose every episode, and SAC shows no solved step on
them within the budget a 2-core machine affords. MyoSuite's ``Fixed`` variants keep the body,
the object and the reward, but start every episode the same way, so an agent meets one
manipulation problem many times: on ``myoHandKeyTurnFixed-v0`` a 30k-step pilot already
separates the JoSE latent action from the raw muscles (``benchmarks/RESULTS.md``,
"Manipulation"). Each class is MyoSuite 3.0.0's env of that id, unchanged apart from a
Python-bool ``info["solved"]``, and acts on the shipped manifold of its body (KeyTurn's and
PenTwirl's are the Random variant's: the same MuJoCo model, actuators and state layout;
ObjHold's, a body of its own, was played on the Fixed task itself):

| class | MyoSuite 3.0.0 id | shipped manifold | episode |
|---|---|---|---|
| :class:`JoSEKeyTurnFixedEnv` | ``myoHandKeyTurnFixed-v0`` | ``keyturn_rank15`` | 200 |
| :class:`JoSEPenTwirlFixedEnv` | ``myoHandPenTwirlFixed-v0`` | ``pentwirl_rank15`` | 50 |
| :class:`JoSEObjHoldFixedEnv` | ``myoHandObjHoldFixed-v0`` | ``objhold_rank15`` | 75 |

Fixed tasks reset deterministically (every seed gives the same first observation), so one
evaluation episode tells as much as ten.
"""

from __future__ import annotations

from typing import Any

from gymnasium.utils import EzPickle
from myosuite.envs.myo.tasks.basic.hand.obj_hold import ObjHoldFixedEnvV0
from myosuite.envs.myo.tasks.basic.hand.pen import PenTwirlFixedEnvV0

from jose_gym.envs.myohand import JoSEKeyTurnEnv, _PenTwirlMixin
from jose_gym.envs.myohand_common import _SolvedFlagMixin

__all__ = [
    "KEY_TURN_FIXED_GOAL",
    "JoSEKeyTurnFixedEnv",
    "JoSEObjHoldFixedEnv",
    "JoSEPenTwirlFixedEnv",
]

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


class JoSEObjHoldFixedEnv(_SolvedFlagMixin, ObjHoldFixedEnvV0):
    """ObjHoldFixed: hold a free object at a fixed point over the palm (``myoHandObjHoldFixed-v0``).

    ## Description

    MyoSuite 3.0.0 ``ObjHoldFixedEnvV0`` with the settings of ``myoHandObjHoldFixed-v0``: an
    ellipsoid (semi-axes 25 x 36 x 30 mm, 113 g, on a free joint) rests on the open, upturned
    hand and must be brought to and kept at a goal point 23 mm from its start (mostly above
    it). Goal, object and start are the same every episode. One step is 10 MuJoCo steps of
    2 ms = 20 ms.

    ## Action Space

    | index | meaning | range |
    |---|---|---|
    | 0-38 | command of muscle ``i`` (actuator order, see ``jose_gym.envs.myohand``) | [-1, 1] |

    ## Observation Space

    ``Box(-inf, inf, (91,), float32)``; velocities are multiplied by the step length.

    | index | key | meaning |
    |---|---|---|
    | 0-22 | ``hand_qpos`` | 23 hand joint angles (rad) |
    | 23-45 | ``hand_qvel`` | 23 hand joint velocities x step length |
    | 46-48 | ``obj_pos`` | object position (m, world) |
    | 49-51 | ``obj_err`` | goal minus object position (m) |
    | 52-90 | ``act`` | 39 muscle activations |

    ## Rewards

    MyoSuite's dense reward, ``sum(weight * term)`` with ``d = ||obj_err||``:

    | term | value | weight |
    |---|---|---|
    | ``goal_dist`` | ``-d`` | 100 |
    | ``bonus`` | ``[d < 0.02] + [d < 0.01]`` | 4 |
    | ``penalty`` | -1 if ``d > 0.3`` else 0 | 10 |
    | ``act_reg`` | ``-||act|| / 39`` | 0 (logged) |
    | ``sparse`` | ``-d`` | 0 (logged) |

    ## Starting State

    All hand joints at 0 except ``pro_sup = -1.5`` (palm up); the object at its model pose,
    ``d`` = 0.023 m. Every seed gives the same first observation.

    ## Success

    ``info["solved"]`` is ``True`` when ``d < 0.01``.

    ## Episode End

    Terminated when the object is dropped (``d > 0.3``) or MuJoCo goes unstable; truncated
    after 75 steps (1.5 s).

    ## Arguments

    Args:
        model_recipe: MyoSuite model recipe of the task.
        frame_skip: MuJoCo steps per env step.
        seed: Seed of the env's random generator.
        **kwargs: Further ``ObjHoldFixedEnvV0`` arguments (``obs_keys``,
            ``weighted_reward_keys``, ``render_mode``, ...).

    Example:
        >>> env = JoSEObjHoldFixedEnv()
        >>> obs, info = env.reset(seed=0)
        >>> obs.shape, type(info["solved"]).__name__
        ((91,), 'bool')
    """

    def __init__(
        self,
        *,
        model_recipe: str = "hand_hold",
        frame_skip: int = 10,
        seed: int | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(
            seed=seed,
            model_recipe=model_recipe,
            frame_skip=frame_skip,
            normalize_act=True,
            **kwargs,
        )
        EzPickle.__init__(
            self, model_recipe=model_recipe, frame_skip=frame_skip, seed=seed, **kwargs
        )
