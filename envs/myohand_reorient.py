"""The Reorient family on the raw muscle action: MyoSuite 3.0.0's SAR reorient tasks.

Four object sets on one body: 8 objects (:class:`~jose_gym.envs.myohand.JoSEReorient8Env`),
the 100 training objects (:class:`~jose_gym.envs.myohand.JoSEReorient100Env`) and two
zero-shot test sets (:class:`~jose_gym.envs.myohand.JoSEReorientIDEnv`,
:class:`~jose_gym.envs.myohand.JoSEReorientOODEnv`), with the paper's dense weights pinned
(:data:`REORIENT_REWARD_WEIGHTS`) and a ``reward_type="sparse"``
option; ``_ReorientTaskMixin`` holds their shared constructor and reward switch. Import them
from :mod:`jose_gym.envs.myohand`, which lists the MyoHand tasks.
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

import numpy as np
from gymnasium.utils import EzPickle
from myosuite.envs.myo.tasks.basic.arm.reorient_sar import (
    Geometries8EnvV0Gymnasium,
    Geometries100EnvV0Gymnasium,
    InDistribution,
    OutofDistribution,
)

from jose_gym.envs.myohand_common import _SolvedFlagMixin

__all__ = [
    "REORIENT_REWARD_WEIGHTS",
    "JoSEReorient8Env",
    "JoSEReorient100Env",
    "JoSEReorientIDEnv",
    "JoSEReorientOODEnv",
]

REORIENT_REWARD_WEIGHTS: Mapping[str, float] = MappingProxyType(
    {"pos_align": 1.0, "rot_align": 1.0, "act_reg": 5.0, "drop": 5.0, "bonus": 10.0}
)
"""Dense reward weights of the Reorient family (paper appendix F-A = MyoSuite's own keys)."""

_REWARD_TYPES = ("dense", "sparse")


class _ReorientTaskMixin(_SolvedFlagMixin):
    """Shared constructor and sparse-reward switch of the Reorient family."""

    def __init__(
        self,
        *,
        reward_type: str = "dense",
        model_recipe: str = "hand_sar",
        frame_skip: int = 5,
        seed: int | None = None,
        **kwargs: Any,
    ) -> None:
        if reward_type not in _REWARD_TYPES:
            raise ValueError(
                f"{type(self).__name__}: reward_type must be one of {_REWARD_TYPES}, "
                f"got {reward_type!r}"
            )
        self.reward_type = reward_type
        super().__init__(
            seed=seed,
            model_recipe=model_recipe,
            frame_skip=frame_skip,
            normalize_act=True,
            **kwargs,
        )
        # MyoSuite hard-codes these weights; pin the paper's so a MyoSuite change shows here.
        self.rwd_keys_wt = dict(REORIENT_REWARD_WEIGHTS)
        EzPickle.__init__(
            self,
            reward_type=reward_type,
            model_recipe=model_recipe,
            frame_skip=frame_skip,
            seed=seed,
            **kwargs,
        )

    def get_reward_dict(self, obs_dict: dict[str, np.ndarray]) -> dict[str, Any]:
        rwd_dict = super().get_reward_dict(obs_dict)
        if self.reward_type == "sparse":
            rwd_dict["dense"] = 1.0 if rwd_dict["solved"] else 0.0
        else:
            rwd_dict["dense"] = float(rwd_dict["dense"])
        return rwd_dict


class JoSEReorient8Env(_ReorientTaskMixin, Geometries8EnvV0Gymnasium):
    """Reorient8: turn one of 8 objects to a target orientation (paper weights, MyoSuite task).

    ## Description

    MyoSuite 3.0.0 ``Geometries8EnvV0Gymnasium`` (``myoHandReorient8-v0``, the SAR reorient
    task): each episode draws an object, one of four geometry classes (ellipsoid, box,
    capsule, cylinder; the paper says sphere where MyoSuite has cylinder) with two sizes
    each, placed on the upturned palm, and a target
    orientation (Euler x in [-1, 1], y in [-0.8, 1.2] rad). The dense reward is MyoSuite's
    with the paper's weights, which are MyoSuite's own keys (``pos_align``, ``rot_align``,
    ``act_reg``, ``drop``, ``bonus``), pinned here. ``reward_type="sparse"`` (registered as
    ``JoSE-Reorient8Sparse-Muscles-v0``) gives reward 1.0 in solved states and 0.0
    otherwise, with the same success definition. One step is 5 MuJoCo steps of 2 ms.

    ## Action Space

    | index | meaning | range |
    |---|---|---|
    | 0-38 | command of muscle ``i`` (actuator order, names with ``_r``) | [-1, 1] |

    ## Observation Space

    ``Box(-inf, inf, (200,), float32)``; ``obj_vel`` is multiplied by the step length.

    | index | key | meaning |
    |---|---|---|
    | 0-22 | ``hand_jnt`` | 23 hand joint angles (rad) |
    | 23-25 | ``obj_pos`` | object body position (m, world) |
    | 26-31 | ``obj_vel`` | object joint velocities (3 slide, 3 hinge) x step length |
    | 32-34 | ``obj_rot`` | unit object axis (bottom to top marker) |
    | 35-37 | ``obj_des_rot`` | unit target axis |
    | 38-40 | ``obj_err_pos`` | object position minus the target ball centre |
    | 41-43 | ``obj_err_rot`` | ``obj_rot - obj_des_rot`` |
    | 44-82 | ``mlen`` | 39 muscle-tendon lengths (m) |
    | 83-121 | ``mvel`` | 39 muscle-tendon velocities (m/s) |
    | 122-160 | ``mforce`` | 39 muscle forces (N, negative = pulling) |
    | 161-199 | ``act`` | 39 muscle activations |

    ## Rewards

    ``reward_type="dense"``: ``sum(weight * term)`` with ``p = ||obj_err_pos||`` and
    ``c = cos(obj_rot, obj_des_rot)``. ``reward_type="sparse"``: ``1.0 if solved else 0.0``;
    the terms stay in ``info`` for logging (MyoSuite's own ``sparse`` term is unrelated).

    | term | value | weight |
    |---|---|---|
    | ``pos_align`` | ``-p`` | 1 |
    | ``rot_align`` | ``c`` | 1 |
    | ``act_reg`` | ``-||act|| / 39`` | 5 |
    | ``drop`` | -1 if ``p > 0.075`` else 0 | 5 |
    | ``bonus`` | ``[c > 0.9 and p < 0.075] + 5 [c > 0.95 and p < 0.075]`` | 10 |
    | ``sparse`` | ``-p + c`` | 0 (logged) |

    ## Starting State

    All hand joints at 0 except ``pro_sup = -1.5`` (palm up); the drawn object at rest.

    ## Success

    ``info["solved"]`` is ``True`` when ``c > 0.95`` and the object is not dropped
    (``p <= 0.075``): MyoSuite's definition (the paper names only the cosine threshold).

    ## Episode End

    Terminated when the object is dropped (``p > 0.075``) or MuJoCo goes unstable;
    truncated after 50 steps (0.5 s).

    ## Arguments

    Args:
        reward_type: ``"dense"`` (weighted terms) or ``"sparse"`` (1.0 when solved).
        model_recipe: MyoSuite model recipe of the task.
        frame_skip: MuJoCo steps per env step.
        seed: Seed of the env's random generator.
        **kwargs: Further MyoSuite arguments (``obs_keys``, ``render_mode``).

    Example:
        >>> env = JoSEReorient8Env(reward_type="sparse")
        >>> obs, info = env.reset(seed=0)
        >>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        >>> obs.shape, reward == float(info["solved"])
        ((200,), True)
    """


class JoSEReorient100Env(_ReorientTaskMixin, Geometries100EnvV0Gymnasium):
    """Reorient100: turn one of 100 objects to a target orientation (the training set).

    ## Description

    MyoSuite 3.0.0 ``Geometries100EnvV0Gymnasium`` (``myoHandReorient100-v0``): as
    :class:`JoSEReorient8Env`, but each episode draws one of the four geometry classes with
    25 sizes each. Trained on it, policies are tested zero-shot on
    :class:`JoSEReorientIDEnv` and :class:`JoSEReorientOODEnv`.

    ## Action Space

    | index | meaning | range |
    |---|---|---|
    | 0-38 | command of muscle ``i`` (actuator order, names with ``_r``) | [-1, 1] |

    ## Observation Space

    ``Box(-inf, inf, (200,), float32)``, the layout of :class:`JoSEReorient8Env` (its table:
    hand joints, object pose and error, then the 39 muscles' lengths, velocities, forces and
    activations).

    ## Rewards

    As :class:`JoSEReorient8Env`: weights ``pos_align`` 1, ``rot_align`` 1, ``act_reg`` 5,
    ``drop`` 5, ``bonus`` 10 (``reward_type="sparse"``: 1.0 when solved).

    ## Starting State

    All hand joints at 0 except ``pro_sup = -1.5`` (palm up); the drawn object at rest.

    ## Success

    ``info["solved"]``: cosine between object and target axes above 0.95, not dropped.

    ## Episode End

    Terminated when the object is dropped (``p > 0.075`` m) or MuJoCo goes unstable;
    truncated after 50 steps.

    ## Arguments

    Args:
        reward_type: ``"dense"`` (weighted terms) or ``"sparse"`` (1.0 when solved).
        model_recipe: MyoSuite model recipe of the task.
        frame_skip: MuJoCo steps per env step.
        seed: Seed of the env's random generator.
        **kwargs: Further MyoSuite arguments (``obs_keys``, ``render_mode``).

    Example:
        >>> env = JoSEReorient100Env()
        >>> obs, info = env.reset(seed=0)
        >>> obs.shape, env.action_space.shape
        ((200,), (39,))
    """


class JoSEReorientIDEnv(_ReorientTaskMixin, InDistribution):
    """ReorientID: zero-shot test objects drawn from the training distribution.

    ## Description

    MyoSuite 3.0.0 ``InDistribution`` (``myoHandReorientID-v0``): as
    :class:`JoSEReorient100Env`, but each episode draws one of 1000 novel objects (250 per
    geometry class) with sizes from about the training objects' ranges (the paper's
    in-domain test set).

    ## Action Space

    | index | meaning | range |
    |---|---|---|
    | 0-38 | command of muscle ``i`` (actuator order, names with ``_r``) | [-1, 1] |

    ## Observation Space

    ``Box(-inf, inf, (200,), float32)``, the layout of :class:`JoSEReorient8Env` (its table:
    hand joints, object pose and error, then the 39 muscles' lengths, velocities, forces and
    activations).

    ## Rewards

    As :class:`JoSEReorient8Env`: weights ``pos_align`` 1, ``rot_align`` 1, ``act_reg`` 5,
    ``drop`` 5, ``bonus`` 10 (``reward_type="sparse"``: 1.0 when solved).

    ## Starting State

    All hand joints at 0 except ``pro_sup = -1.5`` (palm up); the drawn object at rest.

    ## Success

    ``info["solved"]``: cosine between object and target axes above 0.95, not dropped.

    ## Episode End

    Terminated when the object is dropped (``p > 0.075`` m) or MuJoCo goes unstable;
    truncated after 50 steps.

    ## Arguments

    Args:
        reward_type: ``"dense"`` (weighted terms) or ``"sparse"`` (1.0 when solved).
        model_recipe: MyoSuite model recipe of the task.
        frame_skip: MuJoCo steps per env step.
        seed: Seed of the env's random generator.
        **kwargs: Further MyoSuite arguments (``obs_keys``, ``render_mode``).

    Example:
        >>> env = JoSEReorientIDEnv()
        >>> obs, info = env.reset(seed=0)
        >>> obs.shape, type(info["solved"]).__name__
        ((200,), 'bool')
    """


class JoSEReorientOODEnv(_ReorientTaskMixin, OutofDistribution):
    """ReorientOOD: zero-shot test objects drawn outside the training distribution.

    ## Description

    MyoSuite 3.0.0 ``OutofDistribution`` (``myoHandReorientOOD-v0``): as
    :class:`JoSEReorient100Env`, but each episode draws one of 1000 novel objects (250 per
    geometry class) with sizes from wider ranges than the training objects' (box
    half-sizes 1-3 cm instead of 1.5-2.5 cm, for example; the paper's out-of-domain test
    set).

    ## Action Space

    | index | meaning | range |
    |---|---|---|
    | 0-38 | command of muscle ``i`` (actuator order, names with ``_r``) | [-1, 1] |

    ## Observation Space

    ``Box(-inf, inf, (200,), float32)``, the layout of :class:`JoSEReorient8Env` (its table:
    hand joints, object pose and error, then the 39 muscles' lengths, velocities, forces and
    activations).

    ## Rewards

    As :class:`JoSEReorient8Env`: weights ``pos_align`` 1, ``rot_align`` 1, ``act_reg`` 5,
    ``drop`` 5, ``bonus`` 10 (``reward_type="sparse"``: 1.0 when solved).

    ## Starting State

    All hand joints at 0 except ``pro_sup = -1.5`` (palm up); the drawn object at rest.

    ## Success

    ``info["solved"]``: cosine between object and target axes above 0.95, not dropped.

    ## Episode End

    Terminated when the object is dropped (``p > 0.075`` m) or MuJoCo goes unstable;
    truncated after 50 steps.

    ## Arguments

    Args:
        reward_type: ``"dense"`` (weighted terms) or ``"sparse"`` (1.0 when solved).
        model_recipe: MyoSuite model recipe of the task.
        frame_skip: MuJoCo steps per env step.
        seed: Seed of the env's random generator.
        **kwargs: Further MyoSuite arguments (``obs_keys``, ``render_mode``).

    Example:
        >>> env = JoSEReorientOODEnv()
        >>> obs, info = env.reset(seed=0)
        >>> obs.shape, env.spec is None
        ((200,), True)
    """
