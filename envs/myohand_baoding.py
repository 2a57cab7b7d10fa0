"""BaodingBalls on the raw muscle action: MyoSuite 3.0.0's task with the Lattice settings.

:class:`~jose_gym.envs.myohand.JoSEBaodingEnv` is MyoSuite's ``BaodingEnv`` with the
``alive`` reward term and the Lattice weights the JoSE paper uses
(:data:`BAODING_REWARD_WEIGHTS`). Import it from
:mod:`jose_gym.envs.myohand`, which lists the MyoHand tasks.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

import numpy as np
from gymnasium.utils import EzPickle
from myosuite.envs.myo.tasks.challenge.baoding import BaodingEnv

from jose_gym.envs.myohand_common import (
    _checked_weights,
    _myosuite_hand_asset,
    _myosuite_weighted_keys,
    _SolvedFlagMixin,
    _weighted_sum,
)

__all__ = ["BAODING_REWARD_WEIGHTS", "JoSEBaodingEnv"]

BAODING_REWARD_WEIGHTS: Mapping[str, float] = MappingProxyType(
    {
        "pos_dist_1": 1.0,
        "pos_dist_2": 1.0,
        "act_reg": 0.0,
        "alive": 1.0,
        "solved": 5.0,
        "done": 0.0,
        "sparse": 0.0,
    }
)
"""Lattice / JoSE reward weights of BaodingBalls (paper appendix F-A; the Lattice settings)."""

_BAODING_TERMS = frozenset(
    {"pos_dist_1", "pos_dist_2", "act_reg", "alive", "sparse", "solved", "done"}
)


class JoSEBaodingEnv(_SolvedFlagMixin, BaodingEnv):
    """BaodingBalls: rotate two balls around each other in the palm (Lattice settings).

    ## Description

    MyoSuite 3.0.0 ``BaodingEnv`` (``myoChallengeBaodingP1-v1``): two free balls lie on the
    upturned palm of the 39-muscle MyoHand and must follow two targets that orbit the palm
    centre counter-clockwise (x radius 0.025 m, y radius 0.028 m, period 5 s) half a turn
    apart. The settings and reward are those of Lattice (Chiappa et al.) used by the JoSE
    paper. MyoSuite 3.0.0 already defaults to the Lattice physics settings (frame_skip 10,
    drop_th 1.25, proximity_th 0.015, fixed goal ranges, hand open and palm up); this class
    passes them explicitly and adds the ``alive`` reward term with the Lattice weights.
    One step is 10 MuJoCo steps of 2.5 ms = 25 ms.

    ## Action Space

    | index | meaning | range |
    |---|---|---|
    | 0-38 | command of muscle ``i`` (actuator order, see ``jose_gym.envs.myohand``) | [-1, 1] |

    ## Observation Space

    ``Box(-inf, inf, (86,), float32)``; velocities are multiplied by the step length (m/step).

    | index | key | meaning |
    |---|---|---|
    | 0-22 | ``hand_pos`` | 23 hand joint angles (rad), ``pro_sup`` first |
    | 23-25 | ``object1_pos`` | ball 1 position (m, world) |
    | 26-28 | ``object1_velp`` | ball 1 linear velocity x step length |
    | 29-31 | ``object2_pos`` | ball 2 position |
    | 32-34 | ``object2_velp`` | ball 2 linear velocity x step length |
    | 35-37 | ``target1_pos`` | target of ball 1 |
    | 38-40 | ``target2_pos`` | target of ball 2 |
    | 41-43 | ``target1_err`` | ``target1_pos - object1_pos`` |
    | 44-46 | ``target2_err`` | ``target2_pos - object2_pos`` |
    | 47-85 | ``act`` | 39 muscle activations |

    ## Rewards

    ``reward = sum(weight * term)`` over the terms below (``d_i = ||target_i_err||``); every
    term is in ``info`` and in ``info["rwd_dict"]`` (whose ``"dense"`` is the reward).

    | term | value | weight |
    |---|---|---|
    | ``pos_dist_1`` | ``-d_1`` | 1 |
    | ``pos_dist_2`` | ``-d_2`` | 1 |
    | ``act_reg`` | ``-||act|| / 39`` | 0 |
    | ``alive`` | 1 while neither ball is below ``drop_th``, else 0 | 1 |
    | ``solved`` | 1 in a solved state (below) | 5 |
    | ``done`` | 1 once a ball fell | 0 |
    | ``sparse`` | ``-(d_1 + d_2)`` | 0 |

    ## Starting State

    All hand joints at 0 (fully open) except ``pro_sup = -1.57`` (palm up); the balls at
    their model positions at rest; the targets start at 45 and 225 degrees on the orbit.

    ## Success

    ``info["solved"]`` is ``True`` when ``d_1 < 0.015`` and ``d_2 < 0.015`` and no ball fell.

    ## Episode End

    Terminated when a ball's height drops below ``drop_th`` = 1.25 m (``done``), or when
    MuJoCo goes unstable (MyoSuite's ``MjInstabilityTerminationWrapper``, applied by
    ``gymnasium.make``). Truncated after 200 steps (5 s) by ``TimeLimit``.

    ## Arguments

    Pass them to the class or as ``gymnasium.make("JoSE-Baoding-Muscles-v0", **kwargs)``;
    the defaults are the paper's settings.

    Args:
        model_path: MJCF model; ``None`` takes MyoSuite's ``myohand_baoding.xml``.
        reward_weights: Weight per reward term; ``None`` takes
            :data:`~jose_gym.envs.myohand_baoding.BAODING_REWARD_WEIGHTS`.
        frame_skip: MuJoCo steps per env step.
        drop_th: Ball height (m) below which a ball counts as dropped.
        proximity_th: Ball-target distance (m) under which a ball counts as on target.
        goal_time_period: ``(low, high)`` range of the orbit period in seconds.
        goal_xrange: ``(low, high)`` range of the orbit's x radius in metres.
        goal_yrange: ``(low, high)`` range of the orbit's y radius in metres.
        seed: Seed of the env's random generator.
        **kwargs: Further ``BaodingEnv`` arguments (``obs_keys``, ``render_mode``, ...).

    Example:
        >>> env = JoSEBaodingEnv()
        >>> obs, info = env.reset(seed=0)
        >>> obs.shape, env.action_space.shape, round(float(obs[0]), 2)
        ((86,), (39,), -1.57)
        >>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        >>> info["solved"], sorted(env.reward_weights) == sorted(BAODING_REWARD_WEIGHTS)
        (False, True)
    """

    def __init__(
        self,
        model_path: str | os.PathLike[str] | None = None,
        *,
        reward_weights: Mapping[str, float] | None = None,
        frame_skip: int = 10,
        drop_th: float = 1.25,
        proximity_th: float = 0.015,
        goal_time_period: tuple[float, float] = (5.0, 5.0),
        goal_xrange: tuple[float, float] = (0.025, 0.025),
        goal_yrange: tuple[float, float] = (0.028, 0.028),
        seed: int | None = None,
        **kwargs: Any,
    ) -> None:
        weights = _checked_weights(
            BAODING_REWARD_WEIGHTS if reward_weights is None else reward_weights,
            _BAODING_TERMS,
            type(self).__name__,
        )
        path = _myosuite_hand_asset("myohand_baoding.xml") if model_path is None else model_path
        super().__init__(
            model_path=str(path),
            seed=seed,
            frame_skip=frame_skip,
            drop_th=drop_th,
            proximity_th=proximity_th,
            goal_time_period=tuple(goal_time_period),
            goal_xrange=tuple(goal_xrange),
            goal_yrange=tuple(goal_yrange),
            task_choice="fixed",
            normalize_act=True,
            # MyoSuite weights its own terms only; the reward is recomputed below.
            weighted_reward_keys=_myosuite_weighted_keys(weights),
            **kwargs,
        )
        self.reward_weights = weights
        EzPickle.__init__(
            self,
            model_path,
            reward_weights=dict(weights),
            frame_skip=frame_skip,
            drop_th=drop_th,
            proximity_th=proximity_th,
            goal_time_period=goal_time_period,
            goal_xrange=goal_xrange,
            goal_yrange=goal_yrange,
            seed=seed,
            **kwargs,
        )

    def get_reward_dict(self, obs_dict: dict[str, np.ndarray]) -> dict[str, Any]:
        """MyoSuite's Baoding terms plus ``alive``; ``dense`` is their weighted sum.

        Args:
            obs_dict: Observation dict of the current state.

        Returns:
            The reward dict (terms, ``dense``, ``done``, boolean ``solved``).
        """
        rwd_dict = super().get_reward_dict(obs_dict)
        rwd_dict["alive"] = 0.0 if rwd_dict["done"] else 1.0
        rwd_dict["dense"] = _weighted_sum(rwd_dict, self.reward_weights)
        return rwd_dict
