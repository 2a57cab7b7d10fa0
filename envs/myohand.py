"""The JoSE paper's MyoHand tasks on the raw 39-d muscle action, built on MyoSuite 3.0.0.

Each class subclasses the MyoSuite 3.0.0 env of its task and changes only what the paper
(appendix F-A) changes; everything else (model, observation, physics) is MyoSuite's:

| class | MyoSuite 3.0.0 id it builds on | changes |
|---|---|---|
| ``JoSEBaodingEnv`` | ``myoChallengeBaodingP1-v1`` | ``alive`` term, Lattice weights |
| ``JoSEDieReorientEnv`` | ``myoChallengeDieReorientP2-v0`` | Lattice goals, terms, weights |
| ``JoSEPenTwirlEnv`` | ``myoHandPenTwirlRandom-v0`` | none |
| ``JoSEKeyTurnEnv`` | ``myoHandKeyTurnRandom-v0`` | none |
| ``JoSEReorient8Env`` | ``myoHandReorient8-v0`` | ``reward_type="sparse"`` option |
| ``JoSEReorient100Env`` | ``myoHandReorient100-v0`` | ``reward_type="sparse"`` option |
| ``JoSEReorientIDEnv`` | ``myoHandReorientID-v0`` | ``reward_type="sparse"`` option |
| ``JoSEReorientOODEnv`` | ``myoHandReorientOOD-v0`` | ``reward_type="sparse"`` option |

Every env also guarantees ``info["solved"]`` is a Python ``bool`` after every ``step`` and
``reset`` (MyoSuite 3.0.0 returns ``int`` on PenTwirl and ``numpy.bool`` on the Reorient
family, and puts nothing in the reset info): it is the source of the fraction-solved metric.

All tasks share the action: ``Box(-1, 1, (39,), float32)``, one command per muscle in MuJoCo
actuator order ``ECRL, ECRB, ECU, FCR, FCU, PL, PT, PQ, FDS5, FDS4, FDS3, FDS2, FDP5, FDP4,
FDP3, FDP2, EDC5, EDC4, EDC3, EDC2, EDM, EIP, EPL, EPB, FPL, APL, OP, RI2, LU_RB2, UI_UB2,
RI3, LU_RB3, UI_UB3, RI4, LU_RB4, UI_UB4, RI5, LU_RB5, UI_UB5`` (with an ``_r`` suffix on the
Reorient family's model). MyoSuite maps a command ``a`` to the muscle excitation
``ctrl = 1 / (1 + exp(-5 (a - 0.5)))``, so excitations span about ``[0.0006, 0.92]``. In every
model the first 23 ``qpos`` / ``qvel`` entries are the 23 hand joints (``pro_sup, deviation,
flexion, cmc_abduction, cmc_flexion, mp_flexion, ip_flexion``, then ``mcpN_flexion,
mcpN_abduction, pmN_flexion, mdN_flexion`` for N = 2..5). ``env.unwrapped.model`` and
``env.unwrapped.data`` are the MuJoCo objects (``mj_model`` / ``mj_data`` are deprecated aliases).

The ids are registered by :func:`jose_gym.envs.registration.register_jose_envs`.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from importlib.resources import files
from types import MappingProxyType
from typing import Any

import numpy as np
from gymnasium.utils import EzPickle
from myosuite.envs.myo.tasks.basic.arm.key_turn import KeyTurnEnvV0
from myosuite.envs.myo.tasks.basic.arm.reorient_sar import (
    Geometries8EnvV0Gymnasium,
    Geometries100EnvV0Gymnasium,
    InDistribution,
    OutofDistribution,
)
from myosuite.envs.myo.tasks.basic.hand.pen import PenTwirlRandomEnvV0
from myosuite.envs.myo.tasks.challenge.baoding import BaodingEnv
from myosuite.envs.myo.tasks.challenge.reorient import ReorientEnv

from jose_gym.envs.keywords import StrictKeywordsMixin

__all__ = [
    "BAODING_REWARD_WEIGHTS",
    "DIE_REORIENT_REWARD_WEIGHTS",
    "REORIENT_REWARD_WEIGHTS",
    "JoSEBaodingEnv",
    "JoSEDieReorientEnv",
    "JoSEKeyTurnEnv",
    "JoSEPenTwirlEnv",
    "JoSEReorient8Env",
    "JoSEReorient100Env",
    "JoSEReorientIDEnv",
    "JoSEReorientOODEnv",
]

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

REORIENT_REWARD_WEIGHTS: Mapping[str, float] = MappingProxyType(
    {"pos_align": 1.0, "rot_align": 1.0, "act_reg": 5.0, "drop": 5.0, "bonus": 10.0}
)
"""Dense reward weights of the Reorient family (paper appendix F-A = MyoSuite's own keys)."""

_BAODING_TERMS = frozenset(
    {"pos_dist_1", "pos_dist_2", "act_reg", "alive", "sparse", "solved", "done"}
)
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
# Terms this module adds to MyoSuite's reward dicts (MyoSuite cannot weight them itself).
_ADDED_TERMS = frozenset({"alive", "pos_dist_diff", "rot_dist_diff"})
_REWARD_TYPES = ("dense", "sparse")


def _myosuite_hand_asset(filename: str) -> str:
    """Path of a MyoSuite 3.0 hand task model (the file MyoSuite's own registration uses)."""
    return str(files("myosuite.envs.myo") / "assets" / "hand" / filename)


def _checked_weights(
    weights: Mapping[str, float], available: frozenset[str], owner: str
) -> dict[str, float]:
    """Validate reward weights against the terms a task computes.

    Args:
        weights: Weight per reward term.
        available: Names of the terms the task computes.
        owner: Class name for the error message.

    Returns:
        A plain ``dict`` of float weights.

    Raises:
        TypeError: If ``weights`` is not a mapping or a weight is not a real number.
        ValueError: If a key names no reward term of the task.
    """
    if not isinstance(weights, Mapping):
        raise TypeError(
            f"{owner}: reward_weights must be a mapping {{term: weight}}, "
            f"got {type(weights).__name__}"
        )
    unknown = sorted(set(weights) - available)
    if unknown:
        raise ValueError(
            f"{owner}: reward_weights names unknown reward terms {unknown}; "
            f"use a subset of {sorted(available)}"
        )
    checked = {}
    for key, weight in weights.items():
        if isinstance(weight, bool) or not isinstance(weight, (int, float, np.floating)):
            raise TypeError(
                f"{owner}: reward weight of {key!r} must be a real number, "
                f"got {type(weight).__name__}"
            )
        checked[key] = float(weight)
    return checked


def _weighted_sum(terms: Mapping[str, Any], weights: Mapping[str, float]) -> float:
    """``sum_k weights[k] * terms[k]`` as a float (bool terms count as 0 / 1)."""
    return float(sum(w * float(np.asarray(terms[k]).item()) for k, w in weights.items()))


class _SolvedFlagMixin(StrictKeywordsMixin):
    """Make ``solved`` a Python ``bool`` in the reward dict and put it in the reset info too."""

    def get_reward_dict(self, obs_dict: dict[str, np.ndarray]) -> dict[str, Any]:
        rwd_dict = super().get_reward_dict(obs_dict)
        rwd_dict["solved"] = bool(np.asarray(rwd_dict["solved"]).item())
        return rwd_dict

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = super().reset(seed=seed, options=options)
        reset_rwd = self.get_reward_dict(self.get_obs_dict(self._accessor))
        info["solved"] = reset_rwd["solved"]
        return obs, info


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
    | 0-38 | command of muscle ``i`` (actuator order, see module docs) | [-1, 1] |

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
        reward_weights: Weight per reward term; ``None`` takes :data:`BAODING_REWARD_WEIGHTS`.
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
            weighted_reward_keys={k: w for k, w in weights.items() if k not in _ADDED_TERMS},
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
    | 0-38 | command of muscle ``i`` (actuator order, see module docs) | [-1, 1] |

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
            :data:`DIE_REORIENT_REWARD_WEIGHTS`.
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
            weighted_reward_keys={k: w for k, w in weights.items() if k not in _ADDED_TERMS},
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
    | 0-38 | command of muscle ``i`` (actuator order, see module docs) | [-1, 1] |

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
    | 0-38 | command of muscle ``i`` (actuator order, see module docs) | [-1, 1] |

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

    ``Box(-inf, inf, (200,), float32)``, the layout of :class:`JoSEReorient8Env`:

    | index | key | meaning |
    |---|---|---|
    | 0-22 | ``hand_jnt`` | 23 hand joint angles (rad) |
    | 23-25 | ``obj_pos`` | object body position (m, world) |
    | 26-31 | ``obj_vel`` | object joint velocities x step length |
    | 32-34 | ``obj_rot`` | unit object axis |
    | 35-37 | ``obj_des_rot`` | unit target axis |
    | 38-40 | ``obj_err_pos`` | object position minus the target ball centre |
    | 41-43 | ``obj_err_rot`` | ``obj_rot - obj_des_rot`` |
    | 44-82 | ``mlen`` | 39 muscle-tendon lengths |
    | 83-121 | ``mvel`` | 39 muscle-tendon velocities |
    | 122-160 | ``mforce`` | 39 muscle forces |
    | 161-199 | ``act`` | 39 muscle activations |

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

    ``Box(-inf, inf, (200,), float32)``, the layout of :class:`JoSEReorient8Env`:

    | index | key | meaning |
    |---|---|---|
    | 0-22 | ``hand_jnt`` | 23 hand joint angles (rad) |
    | 23-25 | ``obj_pos`` | object body position (m, world) |
    | 26-31 | ``obj_vel`` | object joint velocities x step length |
    | 32-34 | ``obj_rot`` | unit object axis |
    | 35-37 | ``obj_des_rot`` | unit target axis |
    | 38-40 | ``obj_err_pos`` | object position minus the target ball centre |
    | 41-43 | ``obj_err_rot`` | ``obj_rot - obj_des_rot`` |
    | 44-82 | ``mlen`` | 39 muscle-tendon lengths |
    | 83-121 | ``mvel`` | 39 muscle-tendon velocities |
    | 122-160 | ``mforce`` | 39 muscle forces |
    | 161-199 | ``act`` | 39 muscle activations |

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

    ``Box(-inf, inf, (200,), float32)``, the layout of :class:`JoSEReorient8Env`:

    | index | key | meaning |
    |---|---|---|
    | 0-22 | ``hand_jnt`` | 23 hand joint angles (rad) |
    | 23-25 | ``obj_pos`` | object body position (m, world) |
    | 26-31 | ``obj_vel`` | object joint velocities x step length |
    | 32-34 | ``obj_rot`` | unit object axis |
    | 35-37 | ``obj_des_rot`` | unit target axis |
    | 38-40 | ``obj_err_pos`` | object position minus the target ball centre |
    | 41-43 | ``obj_err_rot`` | ``obj_rot - obj_des_rot`` |
    | 44-82 | ``mlen`` | 39 muscle-tendon lengths |
    | 83-121 | ``mvel`` | 39 muscle-tendon velocities |
    | 122-160 | ``mforce`` | 39 muscle forces |
    | 161-199 | ``act`` | 39 muscle activations |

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
