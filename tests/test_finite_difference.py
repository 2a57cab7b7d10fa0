"""Tests of jose_gym.body.finite_difference: exact replay of env.step, d y'/d u, env left unchanged.

References that do not use the module's replay: an analytic input matrix of two sliders driven
by motors (Euler, no gravity, no damping: ``qvel' = qvel + T M^-1 gear ctrl``), a least-squares
fit of small random perturbations applied through ``env.step`` itself (the env's MjData copied
back between steps with ``mj_copyData``), and on MyoSuite the chain rule through the sigmoid
with the derivative with respect to ``ctrl`` measured by perturbing ``ctrl`` directly.
"""

from __future__ import annotations

from typing import ClassVar

import gymnasium as gym
import mujoco
import numpy as np
import pytest
import torch
from gymnasium import spaces
from gymnasium.envs.mujoco import MujocoEnv

import jose_gym  # noqa: F401  (registers the JoSE ids)
from jose_gym.body.finite_difference import (
    STATE_SPEC,
    finite_difference_input_matrix,
    least_squares_input_matrix,
    next_qvel,
    top_row_space,
)
from jose_gym.body.mujoco_access import BodyLayout, find_mujoco
from jose_gym.envs.muscle_finger import MuscleFingerReachEnv
from jose_gym.math.grassmann import normalized_chordal_distance

PEN = "JoSE-PenTwirl-Muscles-v0"

# Two free sliders (masses 0.5 and 2) and three motors; motor 1's ctrl range [0, 4] has half
# range 2, so d y'/d u = 2 d y'/d ctrl for it.
SLIDERS_XML = """
<mujoco model="sliders">
  <option timestep="0.01" gravity="0 0 0" integrator="Euler"/>
  <default><geom contype="0" conaffinity="0"/></default>
  <worldbody>
    <body name="a"><joint name="x" type="slide" axis="1 0 0"/>
      <geom type="sphere" size="0.05" mass="0.5"/></body>
    <body name="b" pos="0 1 0"><joint name="y" type="slide" axis="0 1 0"/>
      <geom type="sphere" size="0.05" mass="2"/></body>
  </worldbody>
  <actuator>
    <motor joint="x" gear="2" ctrllimited="true" ctrlrange="-1 1"/>
    <motor joint="y" gear="3" ctrllimited="true" ctrlrange="0 4"/>
    <motor joint="x" gear="-1" ctrllimited="true" ctrlrange="-1 1"/>
  </actuator>
</mujoco>
"""


class _SlidersEnv(MujocoEnv):
    """The smallest MujocoEnv around SLIDERS_XML (frame_skip 5)."""

    metadata: ClassVar[dict] = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(self, path: str) -> None:
        obs_space = spaces.Box(-np.inf, np.inf, (4,), np.float64)
        super().__init__(path, 5, observation_space=obs_space)

    def step(self, action):
        self.do_simulation(action, self.frame_skip)
        return self._get_obs(), 0.0, False, False, {}

    def _get_obs(self):
        return np.concatenate([self.data.qpos, self.data.qvel])

    def reset_model(self):
        self.set_state(self.init_qpos, self.init_qvel + np.array([0.3, -0.2]))
        return self._get_obs()


@pytest.fixture
def sliders(tmp_path):
    path = tmp_path / "sliders.xml"
    path.write_text(SLIDERS_XML)
    env = _SlidersEnv(str(path))
    env.reset(seed=0)
    return env


@pytest.fixture
def finger():
    env = MuscleFingerReachEnv()
    env.reset(seed=3)
    rng = np.random.default_rng(3)
    for _ in range(5):
        env.step(rng.uniform(0, 1, 7))
    return env


@pytest.fixture(scope="module")
def pen():
    """PenTwirl (raw muscles) a few random steps into an episode, its layout and an action."""
    env = gym.make(PEN)
    env.reset(seed=7)
    rng = np.random.default_rng(7)
    for _ in range(12):
        env.step(rng.uniform(-1, 1, 39).astype(np.float32))
    yield env, BodyLayout.from_env(env), rng
    env.close()


def _least_squares_input_matrix(env, layout, base, scale, n, rng):
    """d y'/d u fitted to n random perturbations stepped by env.step itself (then undone)."""
    model, data = find_mujoco(env)
    saved = mujoco.MjData(model)
    mujoco.mj_copyData(saved, model, data)
    actuators, dofs = list(layout.actuator_ids), list(layout.dof_ids)
    half = (env.action_space.high - env.action_space.low)[actuators] / 2.0
    units = rng.uniform(-scale, scale, (n, len(actuators)))
    targets = []
    for unit in units:
        action = base.copy()
        action[actuators] += half * unit
        env.step(action)
        targets.append(data.qvel[dofs].copy())
        mujoco.mj_copyData(data, model, saved)
    design = np.column_stack([np.ones(n), units])
    coef = np.linalg.lstsq(design, np.array(targets), rcond=None)[0]
    return coef[1:].T


def _assert_replay_equals_env_step(env, actions):
    """Each action's replayed next qvel is what env.step then reaches, to 1e-9."""
    _, data = find_mujoco(env)
    for action in actions:
        predicted = next_qvel(env, action)
        env.step(action)
        np.testing.assert_allclose(predicted, data.qvel, rtol=0, atol=1e-9)


def _integration_state(env):
    model, data = find_mujoco(env)
    state = np.empty(mujoco.mj_stateSize(model, STATE_SPEC))
    mujoco.mj_getState(model, data, state, STATE_SPEC)
    return state


def test_linear_sliders_match_the_analytic_matrix(sliders):
    layout = BodyLayout.from_env(sliders, actuators="all")
    duration = 5 * 0.01  # frame_skip x timestep
    expected = duration * np.array([[2 / 0.5, 0.0, -1 / 0.5], [0.0, 2 * 3 / 2.0, 0.0]])
    base = np.array([0.2, 1.5, -0.4])
    matrix = finite_difference_input_matrix(sliders, layout, eps=0.05, base_action=base)
    np.testing.assert_allclose(matrix, expected, rtol=1e-9, atol=1e-12)


def test_least_squares_is_exact_on_the_linear_sliders(sliders):
    layout = BodyLayout.from_env(sliders, actuators="all")
    expected = 5 * 0.01 * np.array([[2 / 0.5, 0.0, -1 / 0.5], [0.0, 2 * 3 / 2.0, 0.0]])
    units = np.random.default_rng(2).uniform(-1, 1, (10, 3))  # large commands: still linear
    fitted = least_squares_input_matrix(sliders, units, layout)
    np.testing.assert_allclose(fitted, expected, rtol=1e-9, atol=1e-12)


def test_least_squares_over_large_commands_differs_from_the_local_slope(pen):
    """MyoSuite's sigmoid: the affine fit over play-like commands is not the slope at 0."""
    env, layout, rng = pen
    units = np.clip(0.6 * rng.standard_normal((200, 39)), -1, 1)
    fitted = least_squares_input_matrix(env, units, layout)
    local = finite_difference_input_matrix(env, layout)
    small = least_squares_input_matrix(env, 1e-4 * units, layout)
    assert np.linalg.norm(small - local) / np.linalg.norm(local) < 1e-2
    assert np.linalg.norm(fitted - local) / np.linalg.norm(local) > 0.2


def test_finger_matrix_matches_least_squares_through_env_step(finger):
    layout = BodyLayout.from_env(finger)
    base = np.random.default_rng(0).uniform(0.2, 0.8, 7)
    matrix = finite_difference_input_matrix(finger, layout, eps=1e-3, base_action=base)
    fitted = _least_squares_input_matrix(finger, layout, base, 1e-3, 60, np.random.default_rng(1))
    assert np.abs(matrix).max() > 1e-3  # the muscles do move the joints
    relative = np.linalg.norm(matrix - fitted) / np.linalg.norm(matrix)
    assert relative < 1e-3, relative


def test_pen_matrix_includes_the_sigmoid_slope(pen):
    """d y'/d u = (d y'/d ctrl) diag(5 s (1 - s)), d y'/d ctrl by perturbing ctrl itself."""
    env, layout, rng = pen
    base = rng.uniform(-0.9, 0.9, 39)
    matrix = finite_difference_input_matrix(env, layout, eps=1e-4, base_action=base)
    model, data = find_mujoco(env)
    excitation = 1.0 / (1.0 + np.exp(-5.0 * (base - 0.5)))
    scratch = mujoco.MjData(model)
    h = 1e-5
    by_ctrl = np.empty_like(matrix)
    for j in range(39):
        ends = []
        for sign in (1.0, -1.0):
            mujoco.mj_copyData(scratch, model, data)
            scratch.ctrl[:] = excitation
            scratch.ctrl[j] += sign * h
            mujoco.mj_step(model, scratch, nstep=env.unwrapped.frame_skip)
            ends.append(scratch.qvel[list(layout.dof_ids)].copy())
        by_ctrl[:, j] = (ends[0] - ends[1]) / (2 * h)
    chain = by_ctrl * (5.0 * excitation * (1.0 - excitation))
    relative = np.linalg.norm(matrix - chain) / np.linalg.norm(chain)
    assert relative < 1e-3, relative


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_pen_replay_equals_env_step(pen, dtype):
    env, _, rng = pen
    _assert_replay_equals_env_step(env, rng.uniform(-1.2, 1.2, (3, 39)).astype(dtype))  # clipped


@pytest.mark.parametrize("task", ["Baoding", "DieReorient"])
def test_challenge_replay_equals_env_step(task):
    """Baoding updates its goal sites before physics; DieReorient maps by apply_action."""
    env = gym.make(f"JoSE-{task}-Muscles-v0")
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, (4, 39)).astype(np.float32)
    _assert_replay_equals_env_step(env, actions)
    env.close()


def test_finger_replay_batch_equals_env_step(finger):
    actions = np.random.default_rng(5).uniform(0, 1, (3, 7))
    predicted = next_qvel(finger, actions)
    assert predicted.shape == (3, finger.model.nv)
    for action, expected in zip(actions, predicted, strict=True):
        model, data = finger.model, finger.data
        saved = mujoco.MjData(model)
        mujoco.mj_copyData(saved, model, data)
        finger.step(action)
        np.testing.assert_allclose(data.qvel, expected, rtol=0, atol=1e-9)
        mujoco.mj_copyData(data, model, saved)


def test_env_is_left_unchanged():
    """Same state, derived quantities and next step as a twin env that was never differenced."""
    envs = [gym.make(PEN) for _ in range(2)]
    rng = np.random.default_rng(11)
    actions = rng.uniform(-1, 1, (8, 39)).astype(np.float32)
    for env in envs:
        env.reset(seed=11)
        for action in actions[:5]:
            env.step(action)
    probed, twin = envs
    _, data = find_mujoco(probed)
    before = {k: getattr(data, k).copy() for k in ("ctrl", "qacc", "xpos", "actuator_force")}
    state = _integration_state(probed)
    finite_difference_input_matrix(probed, base_action=rng.uniform(-0.9, 0.9, 39))
    next_qvel(probed, actions[5])
    np.testing.assert_array_equal(_integration_state(probed), state)
    for key, value in before.items():
        np.testing.assert_array_equal(getattr(data, key), value)
    for action in actions[5:]:
        obs_p, rew_p, *_ = probed.step(action)
        obs_t, rew_t, *_ = twin.step(action)
        np.testing.assert_array_equal(obs_p, obs_t)
        assert rew_p == rew_t
    for env in envs:
        env.close()


def test_default_layout_and_base(finger):
    layout = BodyLayout.from_env(finger)
    default = finite_difference_input_matrix(finger)
    explicit = finite_difference_input_matrix(finger, layout, base_action=np.full(7, 0.5))
    np.testing.assert_array_equal(default, explicit)
    assert default.shape == (layout.target_dim, layout.action_dim)


def test_top_row_space_spans_the_leading_right_singular_vectors():
    rng = np.random.default_rng(0)
    matrix = rng.normal(size=(6, 10)) * np.array([5.0, 4, 3, 0.1, 0.05, 0.01])[:, None]
    basis = top_row_space(matrix, 3)
    assert basis.shape == (10, 3)
    np.testing.assert_allclose(basis.T @ basis, np.eye(3), atol=1e-12)
    _, _, vt = np.linalg.svd(matrix)
    np.testing.assert_allclose(basis @ basis.T, vt[:3].T @ vt[:3], atol=1e-10)
    distance = normalized_chordal_distance(torch.as_tensor(basis), torch.as_tensor(vt[:3].T))
    assert float(distance) < 1e-6


def test_errors(finger, sliders):
    layout = BodyLayout.from_env(finger)
    with pytest.raises(ValueError, match="eps must be a number in"):
        finite_difference_input_matrix(finger, layout, eps=0.0)
    with pytest.raises(ValueError, match=r"within eps=0\.01 of their bounds"):
        finite_difference_input_matrix(finger, layout, eps=0.01, base_action=np.full(7, 0.999))
    with pytest.raises(ValueError, match=r"env action of shape \(7,\)"):
        finite_difference_input_matrix(finger, layout, base_action=np.zeros(5))
    with pytest.raises(ValueError, match="does not fit this env"):
        finite_difference_input_matrix(sliders, layout)
    with pytest.raises(TypeError, match="layout must be a BodyLayout"):
        finite_difference_input_matrix(finger, "muscles")
    with pytest.raises(ValueError, match=r"\[N, action_dim\]"):
        next_qvel(finger, np.zeros((1, 2, 7)))
    with pytest.raises(ValueError, match=r"units must be \[N, 7\]"):
        least_squares_input_matrix(finger, np.zeros((20, 6)), layout)
    with pytest.raises(ValueError, match="needs more than 7 commands"):
        least_squares_input_matrix(finger, np.zeros((7, 7)), layout)
    with pytest.raises(ValueError, match=r"in \[-1, 1\]"):
        least_squares_input_matrix(finger, np.full((9, 7), 1.5), layout)
    with pytest.raises(ValueError, match="k must be an int in"):
        top_row_space(np.ones((3, 7)), 4)
    with pytest.raises(TypeError, match="no MuJoCo model and data"):
        finite_difference_input_matrix(gym.make("CartPole-v1"))


def test_myosuite_muscle_stages_are_refused(pen):
    env, layout, _ = pen
    unwrapped = env.unwrapped
    unwrapped.add_ctrl_stage("test_identity", lambda host, ctrl: ctrl)
    try:
        with pytest.raises(ValueError, match="muscle stages"):
            finite_difference_input_matrix(env, layout)
    finally:
        unwrapped.remove_ctrl_stage("test_identity")


def test_the_tendon_transfer_stage_is_differenced_with_the_action_map():
    """myoReaf's reroute (EIP's command drives EPL, EIP silenced) keeps a step a function of
    state and action: the matrix agrees with a fit through env.step, EPL's column is zero and
    EIP's carries about EPL's healthy one (not exactly: EIP's own excitation is now 0, which
    changes the base), and the replay still equals env.step."""
    from myosuite.envs.wrappers import ReafferentationWrapper

    env = gym.make(PEN)
    env.reset(seed=3)
    model, _ = find_mujoco(env)
    epl, eip = model.actuator("EPL").id, model.actuator("EIP").id
    layout = BodyLayout.from_env(env)
    healthy = finite_difference_input_matrix(env, layout)
    transferred = ReafferentationWrapper(env)
    assert env.unwrapped.ctrl_stages == ("reroute",)
    moved = finite_difference_input_matrix(transferred, layout)
    base = np.zeros(39, np.float32)  # the middle of the bounds, as the matrix's default
    fitted = _least_squares_input_matrix(
        transferred, layout, base, 1e-3, 60, np.random.default_rng(4)
    )
    assert np.linalg.norm(moved - fitted) / np.linalg.norm(moved) < 1e-2  # 1.2e-3 measured
    np.testing.assert_array_equal(moved[:, epl], 0.0)
    column = np.linalg.norm(healthy[:, epl])
    assert np.linalg.norm(moved[:, eip] - healthy[:, epl]) < 0.05 * column
    assert np.linalg.norm(moved[:, eip] - healthy[:, eip]) > 0.5 * column
    actions = np.random.default_rng(3).uniform(-1, 1, (3, 39)).astype(np.float32)
    _assert_replay_equals_env_step(transferred, actions)
    env.close()
