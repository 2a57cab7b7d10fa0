"""DieReorient on the raw muscle action: MyoSuite 3.0.0's task with the Lattice settings.

:class:`~jose_gym.envs.myohand.JoSEDieReorientEnv` is MyoSuite's ``ReorientEnv`` (the
challenge die) with the Lattice goals, progress terms and weights the JoSE paper uses
(:data:`DIE_REORIENT_REWARD_WEIGHTS`). Import it from
:mod:`jose_gym.envs.myohand`, which lists the MyoHand tasks.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

import numpy as np
from gymnasium.utils import EzPickle
from myosuite.envs.myo.tasks.challenge.reorient import ReorientEnv

from jose_gym.envs.myohand_common import (
    _checked_weights,
    _myosuite_hand_asset,
    _myosuite_weighted_keys,
    _SolvedFlagMixin,
    _weighted_sum,
)

__all__ = ["DIE_REORIENT_REWARD_WEIGHTS", "JoSEDieReorientEnv"]

DIE_REORIENT_REWARD_WEIGHTS: Mapping[str, float] = MappingProxyType(
    {
        "pos_dist": 1.0,
        "rot_dist": 0.2,
        "pos_dist_diff": 100.0,
        "rot_dist_diff": 10.0,
        "alive": 1.0,
        "act_reg": 0.0,
        "solved": 2.0,
        "done": 0.0,
        "sparse": 0.0,
    }
)
"""Lattice / JoSE reward weights of DieReorient (paper appendix F-A; the Lattice settings)."""

_DIE_TERMS = frozenset(
    {
        "pos_dist",
        "rot_dist",
        "pos_dist_diff",
        "rot_dist_diff",
        "alive",
        "bonus",
        "act_reg",
        "penalty",
        "sparse",
        "solved",
        "done",
    }
)


class JoSEDieReorientEnv(_SolvedFlagMixin, ReorientEnv):
    """DieReorient: turn a die on the palm to a target orientation (Lattice settings).

    ## Description

    MyoSuite 3.0.0 ``ReorientEnv`` (``myoChallengeDieReorientP2-v0``) with the Lattice
    settings the JoSE paper uses: the die lies on the upturned palm and must be rotated to a
    target orientation drawn per episode from uniform Euler angles in ``goal_rot`` =
    (-0.785, 0.785) rad per axis, at the goal position offset ``goal_pos`` = (0, 0) (no
    position change). Unlike the P2 id, the die's size, friction and mass are not randomised
    (the mass is held at the model's nominal 0.108 kg). The reward adds the Lattice progress
    terms ``pos_dist_diff`` / ``rot_dist_diff``, which need the previous step's errors: the
    env keeps them across steps and resets them to the reset state's errors on ``reset``.
    One step is 5 MuJoCo steps of 2 ms = 10 ms.

    ## Action Space

    | index | meaning | range |
    |---|---|---|
    | 0-38 | command of muscle ``i`` (actuator order, see ``jose_gym.envs.myohand``) | [-1, 1] |

    ## Observation Space

    ``Box(-inf, inf, (102,), float32)``; velocities are multiplied by the step length.

    | index | key | meaning |
    |---|---|---|
    | 0-21 | ``hand_qpos_noMD5`` | hand joint angles except the last (``md5_flexion``) |
    | 22-44 | ``hand_qvel`` | 23 hand joint velocities x step length |
    | 45-47 | ``obj_pos`` | die centre position (m, world) |
    | 48-50 | ``goal_pos`` | target die position |
    | 51-53 | ``pos_err`` | ``goal_pos - obj_pos -`` (their offset at construction) |
    | 54-56 | ``obj_rot`` | die orientation, XYZ Euler angles (rad) |
    | 57-59 | ``goal_rot`` | target orientation, XYZ Euler angles |
    | 60-62 | ``rot_err`` | ``goal_rot - obj_rot`` |
    | 63-101 | ``act`` | 39 muscle activations |

    ## Rewards

    ``reward = sum(weight * term)`` with ``p = ||pos_err||``, ``r = ||rot_err||``; every term
    is in ``info`` and ``info["rwd_dict"]``.

    | term | value | weight |
    |---|---|---|
    | ``pos_dist`` | ``-p`` | 1 |
    | ``rot_dist`` | ``-r`` | 0.2 |
    | ``pos_dist_diff`` | ``p_prev - p`` (previous step's minus this step's) | 100 |
    | ``rot_dist_diff`` | ``r_prev - r`` | 10 |
    | ``alive`` | 1 while not dropped, else 0 | 1 |
    | ``act_reg`` | ``-||act|| / 39`` | 0 |
    | ``solved`` | 1 in a solved state (below) | 2 |
    | ``done`` | 1 once dropped (``p > drop_th``) | 0 |
    | ``sparse`` | ``-r - 10 p`` | 0 |
    | ``bonus``, ``penalty`` | MyoSuite's terms, kept for logging | 0 |

    ## Starting State

    All hand joints at 0 (fully open) except ``pro_sup = -1.5`` (palm up); the die at its
    model pose at rest. No reset-state initialisation and no guided trajectory.

    ## Success

    ``info["solved"]`` is ``True`` when ``p < pos_th`` = 0.025 m, ``r < rot_th`` = 0.262 rad
    and the die is not dropped.

    ## Episode End

    Terminated when the die is dropped, ``p > drop_th`` = 0.2 m (``done``), or when MuJoCo
    goes unstable (``MjInstabilityTerminationWrapper``). Truncated after 150 steps (1.5 s).

    ## Arguments

    Pass them to the class or as ``gymnasium.make("JoSE-DieReorient-Muscles-v0", **kwargs)``;
    the defaults are the paper's settings.

    Args:
        model_path: MJCF model; ``None`` takes MyoSuite's ``myohand_die.xml``.
        reward_weights: Weight per reward term; ``None`` takes
            :data:`~jose_gym.envs.myohand_die_reorient.DIE_REORIENT_REWARD_WEIGHTS`.
        frame_skip: MuJoCo steps per env step.
        goal_pos: ``(low, high)`` range of the goal position offset per axis (m).
        goal_rot: ``(low, high)`` range of the goal Euler angles per axis (rad).
        obj_size_change: Half-width of the die size change per episode (m).
        obj_mass_range: ``(low, high)`` range of the die mass (kg).
        obj_friction_change: Half-widths of the die friction change per episode.
        pos_th: Position error (m) under which the die counts as placed.
        rot_th: Rotation error (rad) under which the die counts as turned.
        drop_th: Position error (m) over which the die counts as dropped.
        seed: Seed of the env's random generator.
        **kwargs: Further ``ReorientEnv`` arguments (``obs_keys``, ``render_mode``, ...).

    Example:
        >>> env = JoSEDieReorientEnv()
        >>> obs, info = env.reset(seed=0)
        >>> obs.shape, round(float(env.unwrapped.data.qpos[0]), 2)
        ((102,), -1.5)
        >>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        >>> type(info["solved"]).__name__, "pos_dist_diff" in info
        ('bool', True)
    """

    def __init__(
        self,
        model_path: str | os.PathLike[str] | None = None,
        *,
        reward_weights: Mapping[str, float] | None = None,
        frame_skip: int = 5,
        goal_pos: tuple[float, float] = (0.0, 0.0),
        goal_rot: tuple[float, float] = (-0.785, 0.785),
        obj_size_change: float = 0.0,
        obj_mass_range: tuple[float, float] = (0.108, 0.108),
        obj_friction_change: tuple[float, float, float] = (0.0, 0.0, 0.0),
        pos_th: float = 0.025,
        rot_th: float = 0.262,
        drop_th: float = 0.2,
        seed: int | None = None,
        **kwargs: Any,
    ) -> None:
        weights = _checked_weights(
            DIE_REORIENT_REWARD_WEIGHTS if reward_weights is None else reward_weights,
            _DIE_TERMS,
            type(self).__name__,
        )
        path = _myosuite_hand_asset("myohand_die.xml") if model_path is None else model_path
        super().__init__(
            model_path=str(path),
            seed=seed,
            frame_skip=frame_skip,
            goal_pos=tuple(goal_pos),
            goal_rot=tuple(goal_rot),
            obj_size_change=obj_size_change,
            obj_mass_range=tuple(obj_mass_range),
            obj_friction_change=np.asarray(obj_friction_change, dtype=np.float64),
            pos_th=pos_th,
            rot_th=rot_th,
            drop_th=drop_th,
            normalize_act=True,
            # MyoSuite weights its own terms only; the reward is recomputed below.
            weighted_reward_keys=_myosuite_weighted_keys(weights),
            **kwargs,
        )
        self.reward_weights = weights
        self._prev_pos_dist, self._prev_rot_dist = self._errors(self.get_obs_dict(self._accessor))
        EzPickle.__init__(
            self,
            model_path,
            reward_weights=dict(weights),
            frame_skip=frame_skip,
            goal_pos=goal_pos,
            goal_rot=goal_rot,
            obj_size_change=obj_size_change,
            obj_mass_range=obj_mass_range,
            obj_friction_change=obj_friction_change,
            pos_th=pos_th,
            rot_th=rot_th,
            drop_th=drop_th,
            seed=seed,
            **kwargs,
        )

    @staticmethod
    def _errors(obs_dict: Mapping[str, np.ndarray]) -> tuple[float, float]:
        """``(||pos_err||, ||rot_err||)`` of an observation dict."""
        return (
            float(np.linalg.norm(obs_dict["pos_err"])),
            float(np.linalg.norm(obs_dict["rot_err"])),
        )

    def get_reward_dict(self, obs_dict: dict[str, np.ndarray]) -> dict[str, Any]:
        """MyoSuite's die terms plus the Lattice progress and ``alive`` terms.

        Pure given the env state: the previous errors are updated by ``step`` and ``reset``.

        Args:
            obs_dict: Observation dict of the current state.

        Returns:
            The reward dict (terms, ``dense``, ``done``, boolean ``solved``).
        """
        rwd_dict = super().get_reward_dict(obs_dict)
        pos_dist, rot_dist = self._errors(obs_dict)
        rwd_dict["pos_dist_diff"] = self._prev_pos_dist - pos_dist
        rwd_dict["rot_dist_diff"] = self._prev_rot_dist - rot_dist
        rwd_dict["alive"] = 0.0 if rwd_dict["done"] else 1.0
        rwd_dict["dense"] = _weighted_sum(rwd_dict, self.reward_weights)
        return rwd_dict

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset the episode and start the progress terms from the reset state's errors.

        Args:
            seed: Seed of the env's random generator.
            options: Unused.

        Returns:
            ``(obs, info)``.
        """
        obs, info = super().reset(seed=seed, options=options)
        self._prev_pos_dist, self._prev_rot_dist = self._errors(self.get_obs_dict(self._accessor))
        return obs, info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Advance one step, then remember this step's errors for the next progress terms.

        Args:
            action: Muscle commands in ``[-1, 1]``.

        Returns:
            ``(obs, reward, terminated, truncated, info)``.
        """
        obs, reward, terminated, truncated, info = super().step(action)
        self._prev_pos_dist, self._prev_rot_dist = self._errors(info["obs_dict"])
        return obs, reward, terminated, truncated, info
