"""KeyTurn on the raw muscle action: MyoSuite 3.0.0's ``myoHandKeyTurnRandom-v0``, unchanged.

:class:`~jose_gym.envs.myohand.JoSEKeyTurnEnv` adds only the Python-bool
``info["solved"]``. Import it from :mod:`jose_gym.envs.myohand`, which lists the MyoHand
tasks.
"""

from __future__ import annotations

import math
from typing import Any

from gymnasium.utils import EzPickle
from myosuite.envs.myo.tasks.basic.arm.key_turn import KeyTurnEnvV0

from jose_gym.envs.myohand_common import _SolvedFlagMixin

__all__ = ["JoSEKeyTurnEnv"]


class JoSEKeyTurnEnv(_SolvedFlagMixin, KeyTurnEnvV0):
    """KeyTurn: turn a key between index finger and thumb (MyoSuite defaults).

    ## Description

    MyoSuite 3.0.0 ``KeyTurnEnvV0`` with the settings of ``myoHandKeyTurnRandom-v0``: a key
    (one hinge) sits between the open hand's index finger and thumb and must be turned more
    than ``goal_th`` = 2 pi rad. Each episode draws the initial key angle in
    ``key_init_range`` = (-pi/2, pi/2) and shifts the key by up to 1 cm per axis.
    One step is 10 MuJoCo steps of 2 ms = 20 ms.

    ## Action Space

    | index | meaning | range |
    |---|---|---|
    | 0-38 | command of muscle ``i`` (actuator order, see ``jose_gym.envs.myohand``) | [-1, 1] |

    ## Observation Space

    ``Box(-inf, inf, (93,), float32)``; velocities are multiplied by the step length.

    | index | key | meaning |
    |---|---|---|
    | 0-22 | ``hand_qpos`` | 23 hand joint angles (rad) |
    | 23-45 | ``hand_qvel`` | 23 hand joint velocities x step length |
    | 46 | ``key_qpos`` | key angle (rad) |
    | 47 | ``key_qvel`` | key angular velocity x step length |
    | 48-50 | ``IFtip_approach`` | key head minus index fingertip (m) |
    | 51-53 | ``THtip_approach`` | key head minus thumb tip (m) |
    | 54-92 | ``act`` | 39 muscle activations |

    ## Rewards

    MyoSuite's dense reward, ``sum(weight * term)`` with ``k`` the key angle and
    ``e_F = | ||F_approach|| - 0.03 |`` for F in IF, TH:

    | term | value | weight |
    |---|---|---|
    | ``key_turn`` | ``k`` | 1 |
    | ``IFtip_approach`` | ``-e_IF`` | 10 |
    | ``THtip_approach`` | ``-e_TH`` | 10 |
    | ``act_reg`` | ``-||act|| / 39`` | 1 |
    | ``bonus`` | ``[k > pi/2] + [k > pi]`` | 4 |
    | ``penalty`` | ``-[e_IF > 0.05] - [e_TH > 0.05]`` | 25 |
    | ``sparse`` | ``k`` | 0 (logged) |

    ## Starting State

    All hand joints at 0 (open hand, MyoSuite's default ``pro_sup`` of 0); key angle and
    position drawn as above.

    ## Success

    ``info["solved"]`` is ``True`` when ``k > goal_th`` = 2 pi.

    ## Episode End

    Terminated when a fingertip leaves the key (``e_IF > 0.1`` or ``e_TH > 0.1``) or MuJoCo
    goes unstable; truncated after 200 steps (4 s).

    ## Arguments

    Args:
        model_recipe: MyoSuite model recipe of the task.
        key_init_range: ``(low, high)`` range of the initial key angle (rad); a non-zero
            range also shifts the key position.
        goal_th: Key angle (rad) over which the task counts as solved.
        frame_skip: MuJoCo steps per env step.
        seed: Seed of the env's random generator.
        **kwargs: Further ``KeyTurnEnvV0`` arguments (``obs_keys``, ``weighted_reward_keys``,
            ``render_mode``, ...).

    Example:
        >>> env = JoSEKeyTurnEnv()
        >>> obs, info = env.reset(seed=0)
        >>> obs.shape, abs(float(obs[46])) <= math.pi / 2
        ((93,), True)
    """

    def __init__(
        self,
        *,
        model_recipe: str = "hand_keyturn",
        key_init_range: tuple[float, float] = (-math.pi / 2, math.pi / 2),
        goal_th: float = 2 * math.pi,
        frame_skip: int = 10,
        seed: int | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(
            seed=seed,
            model_recipe=model_recipe,
            key_init_range=tuple(key_init_range),
            goal_th=goal_th,
            frame_skip=frame_skip,
            normalize_act=True,
            **kwargs,
        )
        EzPickle.__init__(
            self,
            model_recipe=model_recipe,
            key_init_range=key_init_range,
            goal_th=goal_th,
            frame_skip=frame_skip,
            seed=seed,
            **kwargs,
        )
