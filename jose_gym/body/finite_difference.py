"""The true input matrix of a MuJoCo body, by finite differences of one exact env step.

A learned control-affine model claims ``y' = f(s) + G(s) u + noise``, with ``y'`` the next
velocities of the layout's DoFs and ``u`` the layout actuators' command in *unit* coordinates
(the env action rescaled from its bounds to ``[-1, 1]``; for MyoSuite the env action itself).
This module measures the simulator's own ``d y' / d u`` at the env's current state, to check a
learned manifold against: :func:`finite_difference_input_matrix` perturbs each command by
``±eps`` and differences the next velocities (central differences);
:func:`least_squares_input_matrix` fits the best affine map over a spread of commands instead
(what a control-affine model can learn where the body is non-linear in ``u``); and
:func:`top_row_space` gives the subspace of commands that move the joints most.

How a step is reproduced, and why it is exact: the env's full integration state is read with
``mujoco.mj_getState(..., mjSTATE_INTEGRATION)`` (in MuJoCo 4.0.1 ``mjSTATE_FULLPHYSICS``
lacks the solver warm start ``qacc_warmstart``, which changes the constraint solution in the
last digits, as well as ``ctrl`` and applied forces) and written into a private
:class:`mujoco.MjData`; each perturbed command is turned into ``ctrl`` by the env's own action
map, then ``mujoco.mj_step(model, scratch, nstep=frame_skip)`` runs the substeps one
``env.step`` runs. This is what ``env.step`` does to the simulation: MyoSuite 3.0's CPU envs
clip the action, map it with their ``_apply_action`` or ``apply_action`` (``ctrl =
sigmoid(5 (a - 0.5))`` on the muscles) and call ``mj_step`` then ``mj_forward``; Gymnasium's
``MujocoEnv`` writes ``ctrl = action`` and calls ``mj_step`` then ``mj_rnePostConstraint``;
an env whose step maps its action otherwise (Gymnasium-Robotics' Adroit hand:
``ctrl = act_mean + clip(a, -1, 1) act_rng``) says so with a side-effect-free method
``action_to_ctrl(action) -> ctrl``, which is then used before either rule.
Neither trailing call changes ``qvel``, so the next velocities agree with ``env.step`` to the
last bit (checked on every JoSE task). Calling ``env.step`` itself would also be exact but has
side effects outside ``MjData`` (episode counters, Baoding's goal clock, wrappers' step counts,
observation and reward work); the scratch data leaves the env untouched.

Actions here are always those of ``env.unwrapped`` (one command per actuator), so a wrapped
env works too, a latent :class:`jose_gym.JoSEActionWrapper` included (pass its ``layout``).

The matrix is the derivative with respect to the *unit command*: for MyoSuite it includes the
slope ``5 s (1 - s)``, ``s = sigmoid(5 (u - 0.5))``, of the map to the muscle excitation, so
it depends on the base command as well as on the state (a muscle commanded near -1 has a slope
near 0.003 and an almost zero column).

Example:
    >>> from jose_gym.envs.muscle_finger import MuscleFingerReachEnv
    >>> env = MuscleFingerReachEnv()
    >>> _ = env.reset(seed=0)
    >>> matrix = finite_difference_input_matrix(env)
    >>> matrix.shape, top_row_space(matrix, 2).shape
    ((3, 7), (7, 2))
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import mujoco
import numpy as np
import torch
from gymnasium.envs.mujoco import MujocoEnv

from jose_gym.body.mujoco_access import BodyLayout, find_mujoco
from jose_gym.math.precoding import optimal_precoder

__all__ = [
    "STATELESS_STAGES",
    "STATE_SPEC",
    "actuator_env",
    "finite_difference_input_matrix",
    "least_squares_input_matrix",
    "next_qvel",
    "top_row_space",
]

STATE_SPEC = mujoco.mjtState.mjSTATE_INTEGRATION
"""The MuJoCo state read from the env and replayed: everything ``mj_step`` reads (time, qpos,
qvel, act, history, warm start, ctrl, applied forces, equality flags, mocap, user and plugin
state). ``mjSTATE_FULLPHYSICS`` omits the warm start, so it does not reproduce a step exactly."""

DEFAULT_EPS = 1e-3
"""Default half-step of the central differences, in unit command coordinates."""

STATELESS_STAGES = frozenset({"reroute"})
"""MyoSuite muscle stages that keep one step a function of state and action alone, so the
input matrix is still a derivative: ``reroute``, the tendon transfer of the ``myoReaf*`` ids
(``ReafferentationWrapper``: EIP's command drives EPL, EIP is silenced), which runs inside the
env's action map and so is differenced with it. Noise and fatigue stages are refused."""


def actuator_env(env: Any) -> Any:
    """The env whose action drives the actuators: ``env.unwrapped``, or for a latent id (whose
    ``unwrapped`` is the latent task, :class:`jose_gym.envs.latent.LatentTaskEnv`) its
    ``raw_env``. An action wrapper's action does not drive them.

    Example:
        >>> import gymnasium as gym, jose_gym
        >>> latent = gym.make("JoSE-MuscleFinger-v0", seed=0)
        >>> latent.action_space.shape, actuator_env(latent).action_space.shape
        ((3,), (7,))
    """
    base = getattr(env, "unwrapped", env)
    return getattr(base, "raw_env", base)


def _ctrl_map(env: Any, data: mujoco.MjData) -> Callable[[np.ndarray], np.ndarray]:
    """The env's action-to-``ctrl`` map, as ``env.step`` applies it, leaving ``data`` as it was."""
    unwrapped = actuator_env(env)
    space = unwrapped.action_space
    low, high = space.low, space.high  # in their dtype, as MyoSuite clips
    own_map = getattr(unwrapped, "action_to_ctrl", None)
    if callable(own_map):  # an env that says how its step maps the action (jose_gym's Adroit)
        return lambda action: np.asarray(own_map(action), dtype=np.float64)
    # MyoSuite 3.0 CPU envs: ``_apply_action`` (basic tasks, Baoding) or ``apply_action``
    # (the other challenge tasks) maps a clipped action to ctrl and writes ``data.ctrl``.
    apply_action = getattr(unwrapped, "_apply_action", None) or getattr(
        unwrapped, "apply_action", None
    )
    if callable(apply_action) and hasattr(unwrapped, "normalize_act"):
        stages = tuple(getattr(unwrapped, "ctrl_stages", ()))
        if set(stages) - STATELESS_STAGES:
            raise ValueError(
                f"the env runs MyoSuite muscle stages {stages} (noise, fatigue, ...) after its "
                "action map, so one step is random or depends on hidden state and its input "
                "matrix is not a derivative; difference the env without those wrappers (of "
                f"the stages only {', '.join(sorted(STATELESS_STAGES))} is supported)."
            )

        def myosuite_ctrl(action: np.ndarray) -> np.ndarray:
            saved = data.ctrl.copy()
            try:
                apply_action(np.clip(action, low, high))  # MyoSuite's step clips first
                return data.ctrl.copy()
            finally:
                data.ctrl[:] = saved

        return myosuite_ctrl
    if isinstance(unwrapped, MujocoEnv):  # do_simulation writes the action as ctrl
        return lambda action: np.array(action, dtype=np.float64)
    raise TypeError(
        f"finite differences need to know how {type(unwrapped).__name__} turns its action into "
        "MuJoCo ctrl; supported are MyoSuite 3.0 envs, Gymnasium MujocoEnv subclasses that write "
        "the action as ctrl, and envs with an action_to_ctrl(action) method: add one."
    )


class _Stepper:
    """Replays one env step from a frozen copy of the env's current simulation state."""

    def __init__(self, env: Any) -> None:
        self.model, data = find_mujoco(env)
        frame_skip = getattr(actuator_env(env), "frame_skip", None)
        if isinstance(frame_skip, bool) or not isinstance(frame_skip, int | np.integer):
            raise TypeError(
                f"{type(actuator_env(env)).__name__} has no integer frame_skip, so the number of "
                "MuJoCo substeps per env step is unknown."
            )
        self.frame_skip = int(frame_skip)
        self.ctrl = _ctrl_map(env, data)
        self.start = np.empty(mujoco.mj_stateSize(self.model, STATE_SPEC))
        mujoco.mj_getState(self.model, data, self.start, STATE_SPEC)
        self.scratch = mujoco.MjData(self.model)

    def qvel_after(self, action: np.ndarray) -> np.ndarray:
        ctrl = self.ctrl(action)
        mujoco.mj_setState(self.model, self.scratch, self.start, STATE_SPEC)
        self.scratch.ctrl[:] = ctrl
        mujoco.mj_step(self.model, self.scratch, nstep=self.frame_skip)
        return self.scratch.qvel.copy()


def _env_action(env: Any, action: Any, name: str) -> np.ndarray:
    """The action as ``env.step`` would get it: float dtype kept (MyoSuite maps float32
    actions in float32), anything else as float64."""
    shape = actuator_env(env).action_space.shape
    value = np.asarray(action)
    if not np.issubdtype(value.dtype, np.floating):
        value = value.astype(np.float64)
    if value.shape != shape:
        raise ValueError(f"{name} must be an env action of shape {shape}, got shape {value.shape}.")
    if not np.isfinite(value).all():
        raise ValueError(f"{name} has non-finite entries.")
    return value


def next_qvel(env: Any, actions: Any) -> np.ndarray:
    """The full ``qvel`` one ``env.step(action)`` would reach from the current state, per action.

    The env is not stepped and not changed; see the module docstring for why this equals
    ``env.step`` exactly.

    Args:
        env: A (wrapped) MyoSuite 3.0 env or Gymnasium ``MujocoEnv``.
        actions: One action of ``env.unwrapped`` ``[action_dim]`` or a batch
            ``[N, action_dim]``, in env coordinates, as passed to ``env.step`` (the dtype
            matters: MyoSuite computes its sigmoid in the action's dtype).

    Returns:
        Float64 ``[nv]`` or ``[N, nv]``.

    Raises:
        TypeError: If the env's action map or frame skip is unknown.
        ValueError: On a wrong action shape or MyoSuite muscle stages other than
            :data:`STATELESS_STAGES` (noise, fatigue).

    Example:
        >>> from jose_gym.envs.muscle_finger import MuscleFingerReachEnv
        >>> env = MuscleFingerReachEnv()
        >>> _ = env.reset(seed=0)
        >>> qvel = next_qvel(env, np.full(7, 0.5))
        >>> _ = env.step(np.full(7, 0.5))
        >>> bool(np.array_equal(qvel, env.data.qvel))
        True
    """
    batch = np.asarray(actions)
    single = batch.ndim == 1
    batch = batch[None] if single else batch
    if batch.ndim != 2:
        raise ValueError(f"actions must be [action_dim] or [N, action_dim], got {batch.shape}.")
    stepper = _Stepper(env)
    out = np.stack([stepper.qvel_after(_env_action(env, a, "actions")) for a in batch])
    return out[0] if single else out


def _unit_frame(
    env: Any, layout: BodyLayout | None, base_action: Any
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Validated ``(actuator ids, dof ids, base env action, centre, half range)``."""
    model, _ = find_mujoco(env)
    layout = BodyLayout.from_env(actuator_env(env)) if layout is None else layout
    if not isinstance(layout, BodyLayout):
        raise TypeError(f"layout must be a BodyLayout or None, got {type(layout).__name__}.")
    actuators, dofs = np.asarray(layout.actuator_ids), np.asarray(layout.dof_ids)
    space = actuator_env(env).action_space
    low = np.asarray(space.low, dtype=np.float64)
    high = np.asarray(space.high, dtype=np.float64)
    if actuators.max() >= low.size or dofs.max() >= model.nv:
        raise ValueError(
            f"the layout ({layout.action_dim} actuators, {layout.target_dim} DoFs) does not fit "
            f"this env ({low.size} actions, nv {model.nv}); build it with BodyLayout.from_env(env)."
        )
    if not (np.isfinite(low[actuators]).all() and np.isfinite(high[actuators]).all()):
        raise ValueError("unit coordinates need finite action bounds on the layout's actuators.")
    base = (low + high) / 2.0
    if base_action is not None:
        base = _env_action(env, base_action, "base_action").astype(np.float64)
    centre = (low[actuators] + high[actuators]) / 2.0
    half = (high[actuators] - low[actuators]) / 2.0
    return actuators, dofs, base, centre, half


def finite_difference_input_matrix(
    env: Any,
    layout: BodyLayout | None = None,
    *,
    eps: float = DEFAULT_EPS,
    base_action: Any = None,
) -> np.ndarray:
    """``d y' / d u`` at the env's current state by central differences of one exact env step.

    Row ``i``, column ``j`` is ``(y'_i(u + eps e_j) - y'_i(u - eps e_j)) / (2 eps)``: ``y'`` the
    next ``qvel[layout.dof_ids]`` after one env step, ``u`` the command of the layout's
    actuators in unit coordinates (``u = (a - centre) / half_range`` of the env action
    bounds). For MyoSuite (bounds ``[-1, 1]``) ``u`` is the env action and the matrix includes
    the sigmoid slope of MyoSuite's map to the excitation; it is what the ``input_matrix`` of
    :class:`jose_gym.dynamics.ControlAffineDynamics` estimates. The env (its ``MjData`` and
    anything else) is left unchanged.

    Args:
        env: A (wrapped) MyoSuite 3.0 env or Gymnasium ``MujocoEnv``, at the state to measure.
        layout: Actuators and DoFs; default ``BodyLayout.from_env(env.unwrapped)`` (the
            muscles).
        eps: Half-step in unit coordinates, in ``(0, 0.5]``.
        base_action: The action of ``env.unwrapped`` to differentiate around (env
            coordinates, shape of its action space); default the middle of the bounds.
            Each perturbed command must stay within the bounds, which the env would clip.

    Returns:
        Float64 ``[layout.target_dim, layout.action_dim]``.

    Raises:
        TypeError: If the env's action map or frame skip is unknown.
        ValueError: On a bad ``eps`` or ``base_action``, a layout of another body, a command
            within ``eps`` of its bound, or MyoSuite muscle stages other than
            :data:`STATELESS_STAGES` (noise, fatigue).

    Example:
        >>> from jose_gym.envs.muscle_finger import MuscleFingerReachEnv
        >>> env = MuscleFingerReachEnv()
        >>> _ = env.reset(seed=1)
        >>> g = finite_difference_input_matrix(env, eps=1e-3)
        >>> bool(g[0, 0] > 0 and g[0, 1] < 0)  # mcp flexor and extensor pull opposite ways
        True
    """
    if isinstance(eps, bool) or not isinstance(eps, int | float) or not 0 < eps <= 0.5:
        raise ValueError(f"eps must be a number in (0, 0.5] (unit coordinates), got {eps!r}.")
    actuators, dofs, base, centre, half = _unit_frame(env, layout, base_action)
    unit = (base[actuators] - centre) / half
    outside = np.flatnonzero(np.abs(unit) > 1.0 - eps + 1e-12)
    if outside.size:
        raise ValueError(
            f"base_action puts actuators {actuators[outside].tolist()} within eps={eps} of their "
            "bounds (unit commands "
            f"{np.round(unit[outside], 4).tolist()}), where the env would clip a perturbation; "
            "move them inside, e.g. np.clip(unit, -1 + eps, 1 - eps), or use a smaller eps."
        )
    stepper = _Stepper(env)
    matrix = np.empty((dofs.size, actuators.size))
    for column, actuator in enumerate(actuators):
        step = np.zeros_like(base)
        step[actuator] = eps * half[column]
        plus = stepper.qvel_after(base + step)[dofs]
        minus = stepper.qvel_after(base - step)[dofs]
        matrix[:, column] = (plus - minus) / (2.0 * eps)
    return matrix


def least_squares_input_matrix(
    env: Any,
    units: Any,
    layout: BodyLayout | None = None,
    *,
    base_action: Any = None,
) -> np.ndarray:
    """``G`` of the best affine fit ``y' = f + G u`` over given commands from the current state.

    Each row of ``units`` is one command of the layout's actuators in unit coordinates; the
    next ``qvel[layout.dof_ids]`` it reaches in one exact env step (:func:`next_qvel`) is
    regressed on ``[1, u]`` by least squares. Where the true map is non-linear in ``u`` (for
    MyoSuite, its sigmoid), this is the input matrix a control-affine model fitted to commands
    drawn like ``units`` can reach at this state, whereas
    :func:`finite_difference_input_matrix` is the local slope at one command. The env is left
    unchanged.

    Args:
        env: A (wrapped) MyoSuite 3.0 env or Gymnasium ``MujocoEnv``, at the state to measure.
        units: ``[N, layout.action_dim]`` unit commands in ``[-1, 1]``, ``N > action_dim``.
        layout: Actuators and DoFs; default ``BodyLayout.from_env(env.unwrapped)``.
        base_action: Action of ``env.unwrapped`` giving the actuators outside the layout;
            default the middle of the bounds.

    Returns:
        Float64 ``[layout.target_dim, layout.action_dim]``.

    Raises:
        ValueError: On a bad shape, commands outside ``[-1, 1]`` or too few commands.

    Example:
        >>> from jose_gym.envs.muscle_finger import MuscleFingerReachEnv
        >>> env = MuscleFingerReachEnv()
        >>> _ = env.reset(seed=1)
        >>> units = np.random.default_rng(0).uniform(-1e-3, 1e-3, (20, 7))
        >>> fitted = least_squares_input_matrix(env, units)
        >>> bool(np.allclose(fitted, finite_difference_input_matrix(env), rtol=1e-2, atol=1e-4))
        True
    """
    actuators, dofs, base, centre, half = _unit_frame(env, layout, base_action)
    units = np.asarray(units, dtype=np.float64)
    if units.ndim != 2 or units.shape[1] != actuators.size:
        raise ValueError(
            f"units must be [N, {actuators.size}] (one unit command per layout actuator), "
            f"got shape {units.shape}."
        )
    if units.shape[0] <= actuators.size:
        raise ValueError(
            f"an affine fit of {actuators.size} actuators needs more than {actuators.size} "
            f"commands, got {units.shape[0]}."
        )
    if not np.isfinite(units).all() or np.abs(units).max() > 1.0:
        raise ValueError("units must be finite and in [-1, 1] (the env would clip them).")
    actions = np.repeat(base[None], units.shape[0], axis=0)
    actions[:, actuators] = centre + half * units
    targets = next_qvel(env, actions)[:, dofs]
    design = np.column_stack([np.ones(units.shape[0]), units])
    return np.linalg.lstsq(design, targets, rcond=None)[0][1:].T


def top_row_space(matrix: Any, k: int) -> np.ndarray:
    """Orthonormal basis of the top-``k`` row space: the leading right singular vectors.

    Uses :func:`jose_gym.math.precoding.optimal_precoder` (for a whitened matrix this is the
    empowerment-optimal precoder; the row space of ``G`` and of ``Q^-1/2 G`` coincide only
    when ``k`` reaches the rank, so pass the whitened matrix if noise levels differ).

    Args:
        matrix: ``[n, m]`` input matrix (numpy or torch).
        k: Number of directions, ``1 <= k <= min(n, m)``.

    Returns:
        Float64 ``[m, k]`` with orthonormal columns, ordered by decreasing singular value.

    Example:
        >>> np.abs(top_row_space(np.array([[0.0, 3.0, 0.0], [0.0, 0.0, 1.0]]), 1)).tolist()
        [[0.0], [1.0], [0.0]]
    """
    value = torch.as_tensor(np.asarray(matrix, dtype=np.float64))
    if value.ndim != 2:
        raise ValueError(f"matrix must be 2-d [n, m], got shape {tuple(value.shape)}.")
    limit = min(value.shape)
    if isinstance(k, bool) or not isinstance(k, int | np.integer) or not 1 <= k <= limit:
        raise ValueError(f"k must be an int in [1, min(n, m) = {limit}], got {k!r}.")
    return optimal_precoder(value, rank=int(k)).numpy()
