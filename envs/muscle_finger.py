"""A small muscle-driven finger on Gymnasium's ``MujocoEnv``: jose_gym's own custom env."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from gymnasium import spaces
from gymnasium.envs.mujoco import MujocoEnv
from gymnasium.utils import EzPickle

from jose_gym.envs.keywords import StrictKeywordsMixin

__all__ = ["MuscleFingerReachEnv"]

ASSET = Path(__file__).resolve().parent / "assets" / "muscle_finger.xml"


class MuscleFingerReachEnv(StrictKeywordsMixin, MujocoEnv, EzPickle):
    """Move the tip of a planar three-joint finger, driven by seven muscles, to a target.

    ## Description

    A finger with three hinge joints (``mcp``, ``pip``, ``dip``) in the x-z plane, actuated by
    seven MuJoCo Hill-type muscles on fixed tendons: single-joint flexor and extensor of the
    ``mcp``, two biarticular flexors, a long extensor, an intrinsic muscle that flexes the
    ``mcp`` and extends the distal joints, and a distal extensor. Seven muscles move three
    joints, so the body is over-actuated like a hand: it is the smallest env on which a JoSE
    manifold (rank at most 3 of 7) is meaningful, and it runs thousands of steps per second.

    Each episode draws a reachable target (the fingertip at random joint angles) and starts
    from a random posture near the middle of the joint ranges with the muscles relaxed.

    ## Action space

    ``Box(0, 1, (7,), float32)``: the neural excitation of each muscle, in this order:

    | index | muscle | moves |
    |---|---|---|
    | 0 | ``flexor_mcp`` | mcp flexion |
    | 1 | ``extensor_mcp`` | mcp extension |
    | 2 | ``fds`` | mcp and pip flexion |
    | 3 | ``fdp`` | mcp, pip and dip flexion |
    | 4 | ``edc`` | mcp, pip and dip extension |
    | 5 | ``interosseous`` | mcp flexion, pip and dip extension |
    | 6 | ``extensor_distal`` | pip and dip extension |

    ## Observation space

    ``Box(-inf, inf, (19,), float64)``:

    | index | observation |
    |---|---|
    | 0-2 | joint angles ``mcp, pip, dip`` (rad) |
    | 3-5 | joint angular velocities (rad/s) |
    | 6-12 | muscle activations (0 to 1) |
    | 13-15 | fingertip position (m) |
    | 16-18 | target minus fingertip (m) |

    ## Rewards

    ``reward = -||target - fingertip|| / 0.01 - ctrl_cost_weight * mean(action^2)``: the distance
    is measured in centimetres so that the dense term is of order one.

    ## Success

    ``info["solved"]`` is true while the fingertip is within ``solve_threshold`` (default 8 mm)
    of the target. Episodes never terminate; the registered id truncates them at 100 steps.

    ## Arguments

    ``frame_skip`` (default 10, so one step is 20 ms), ``solve_threshold``,
    ``ctrl_cost_weight`` (0.1), ``reset_noise_scale`` (0.2 rad), ``render_mode``.

    Example:
        >>> env = MuscleFingerReachEnv()
        >>> obs, info = env.reset(seed=0)
        >>> obs.shape, env.action_space.shape
        ((19,), (7,))
        >>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        >>> sorted(info)
        ['distance', 'solved']
    """

    metadata = {  # noqa: RUF012  (Gymnasium's convention: a class-level dict)
        "render_modes": ["human", "rgb_array", "depth_array"],
    }
    """Without ``render_fps``, which depends on ``frame_skip``: each instance sets its own
    after ``MujocoEnv.__init__`` (as Gymnasium's v5 envs do). A class-level value made any
    ``frame_skip`` but 10 fail MujocoEnv's fps check, and writing it there changed it for
    every instance."""

    def __init__(
        self,
        frame_skip: int = 10,
        solve_threshold: float = 0.008,
        ctrl_cost_weight: float = 0.1,
        reset_noise_scale: float = 0.2,
        render_mode: str | None = None,
        **kwargs: Any,
    ) -> None:
        EzPickle.__init__(
            self,
            frame_skip=frame_skip,
            solve_threshold=solve_threshold,
            ctrl_cost_weight=ctrl_cost_weight,
            reset_noise_scale=reset_noise_scale,
            render_mode=render_mode,
            **kwargs,
        )
        if solve_threshold <= 0:
            raise ValueError(f"solve_threshold must be positive (metres), got {solve_threshold}")
        self.solve_threshold = solve_threshold
        self.ctrl_cost_weight = ctrl_cost_weight
        self.reset_noise_scale = reset_noise_scale
        observation_space = spaces.Box(-np.inf, np.inf, shape=(19,), dtype=np.float64)
        MujocoEnv.__init__(
            self, str(ASSET), frame_skip, observation_space, render_mode=render_mode, **kwargs
        )
        self.metadata = {**type(self).metadata, "render_fps": round(1.0 / self.dt)}
        self._tip = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, "fingertip")
        self._target_site = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, "target")
        self._low, self._high = self.model.jnt_range[:, 0].copy(), self.model.jnt_range[:, 1].copy()
        self._target = self.model.site_pos[self._target_site].copy()

    def _fingertip(self) -> np.ndarray:
        return self.data.site_xpos[self._tip].copy()

    def _get_obs(self) -> np.ndarray:
        tip = self._fingertip()
        return np.concatenate(
            [self.data.qpos, self.data.qvel, self.data.act, tip, self._target - tip]
        ).astype(np.float64)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        action = np.asarray(action, dtype=np.float64)
        self.do_simulation(action, self.frame_skip)
        distance = float(np.linalg.norm(self._target - self._fingertip()))
        reward = -distance / 0.01 - self.ctrl_cost_weight * float(np.mean(action**2))
        info = {"distance": distance, "solved": distance < self.solve_threshold}
        if self.render_mode == "human":
            self.render()
        return self._get_obs(), reward, False, False, info

    def _sample_target(self) -> np.ndarray:
        angles = self.np_random.uniform(self._low, self._high)
        data = mujoco.MjData(self.model)
        data.qpos[:] = angles
        mujoco.mj_kinematics(self.model, data)
        return data.site_xpos[self._tip].copy()

    def reset_model(self) -> np.ndarray:
        middle = 0.5 * (self._low + self._high)
        noise = self.np_random.uniform(-self.reset_noise_scale, self.reset_noise_scale, 3)
        qpos = np.clip(middle + noise, self._low, self._high)
        self.set_state(qpos, np.zeros(self.model.nv))
        self.data.act[:] = 0.0
        self._target = self._sample_target()
        self.model.site_pos[self._target_site] = self._target
        mujoco.mj_forward(self.model, self.data)
        return self._get_obs()
