"""PenTwirl on the raw muscle action: MyoSuite 3.0.0's ``myoHandPenTwirlRandom-v0``, unchanged.

:class:`~jose_gym.envs.myohand.JoSEPenTwirlEnv` adds only the Python-bool
``info["solved"]``; its constructor (``_PenTwirlMixin``) is shared with the fixed-target
variant (:mod:`jose_gym.envs.myohand_fixed`). Import it from :mod:`jose_gym.envs.myohand`,
which lists the MyoHand tasks.
"""

from __future__ import annotations

from typing import Any

from gymnasium.utils import EzPickle
from myosuite.envs.myo.tasks.basic.hand.pen import PenTwirlRandomEnvV0

from jose_gym.envs.myohand_common import _SolvedFlagMixin

__all__ = ["JoSEPenTwirlEnv"]


class _PenTwirlMixin(_SolvedFlagMixin):
    """The constructor the PenTwirl envs share (MyoSuite's ``myoHandPenTwirl*-v0`` settings)."""

    def __init__(
        self,
        *,
        model_recipe: str = "hand_pen",
        frame_skip: int = 5,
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


class JoSEPenTwirlEnv(_PenTwirlMixin, PenTwirlRandomEnvV0):
    """PenTwirl: turn a pen held in the hand to a random target orientation (MyoSuite defaults).

    ## Description

    MyoSuite 3.0.0 ``PenTwirlRandomEnvV0`` (``myoHandPenTwirlRandom-v0``) unchanged: a pen
    rests in the upturned hand and must be aligned with a target orientation drawn per
    episode (Euler x and y uniform in [-1, 1] rad). One step is 5 MuJoCo steps of 2 ms.

    ## Action Space

    | index | meaning | range |
    |---|---|---|
    | 0-38 | command of muscle ``i`` (actuator order, see ``jose_gym.envs.myohand``) | [-1, 1] |

    ## Observation Space

    ``Box(-inf, inf, (83,), float32)``; velocities are multiplied by the step length.

    | index | key | meaning |
    |---|---|---|
    | 0-22 | ``hand_jnt`` | 23 hand joint angles (rad) |
    | 23-25 | ``obj_pos`` | pen body position (m, world) |
    | 26-31 | ``obj_vel`` | pen joint velocities (3 slide, 3 hinge) x step length |
    | 32-34 | ``obj_rot`` | unit pen axis (bottom to top) |
    | 35-37 | ``obj_des_rot`` | unit target axis |
    | 38-40 | ``obj_err_pos`` | pen position minus the grasp-zone centre |
    | 41-43 | ``obj_err_rot`` | ``obj_rot - obj_des_rot`` |
    | 44-82 | ``act`` | 39 muscle activations |

    ## Rewards

    MyoSuite's dense reward, ``sum(weight * term)`` with ``p = ||obj_err_pos||`` and
    ``c = cos(obj_rot, obj_des_rot)``:

    | term | value | weight |
    |---|---|---|
    | ``pos_align`` | ``-p`` | 1 |
    | ``rot_align`` | ``c`` | 1 |
    | ``act_reg`` | ``-||act|| / 39`` | 5 |
    | ``drop`` | -1 if ``p > 0.075`` else 0 | 5 |
    | ``bonus`` | ``[c > 0.9 and p < 0.075] + 5 [c > 0.95 and p < 0.075]`` | 10 |
    | ``sparse`` | ``-p + c`` | 0 (logged) |

    ## Starting State

    All hand joints at 0 except ``pro_sup = -1.5`` (palm up); the pen at its model pose.

    ## Success

    ``info["solved"]`` is ``True`` when ``c > 0.95`` and the pen is not dropped (``p <= 0.075``).

    ## Episode End

    Terminated when the pen is dropped (``p > 0.075``) or MuJoCo goes unstable; truncated
    after 50 steps (0.5 s).

    ## Arguments

    Args:
        model_recipe: MyoSuite model recipe of the task.
        frame_skip: MuJoCo steps per env step.
        seed: Seed of the env's random generator.
        **kwargs: Further ``PenTwirlRandomEnvV0`` arguments (``obs_keys``,
            ``weighted_reward_keys``, ``render_mode``, ...).

    Example:
        >>> env = JoSEPenTwirlEnv()
        >>> obs, info = env.reset(seed=0)
        >>> obs.shape, type(info["solved"]).__name__
        ((83,), 'bool')
    """
