"""The JoSE MyoHand task ids (raw 39-d muscle action) against the paper's settings.

The expected values here are written from the paper's task settings (appendix F-A: MyoSuite's
defaults, the Lattice settings for BaodingBalls and DieReorient) and the docstring tables, not
read from ``jose_gym.envs.registration`` or ``jose_gym.envs.myohand``.
"""

from __future__ import annotations

import doctest
import pickle
import warnings

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from scipy.spatial.transform import Rotation

from jose_gym.envs import (
    myohand,
    myohand_baoding,
    myohand_die_reorient,
    myohand_key_turn,
    myohand_pen_twirl,
    myohand_reorient,
    registration,
)
from jose_gym.envs.registration import MYOHAND_TASKS, raw_env_id, register_jose_envs

ALL_IDS = register_jose_envs()
RAW_IDS = tuple(raw_env_id(task.name) for task in MYOHAND_TASKS)

# id -> (episode length of appendix F-A / MyoSuite's defaults, observation size of the docstring)
EXPECTED = {
    "JoSE-Baoding-Muscles-v0": (200, 86),
    "JoSE-DieReorient-Muscles-v0": (150, 102),
    "JoSE-PenTwirl-Muscles-v0": (50, 83),
    "JoSE-KeyTurn-Muscles-v0": (200, 93),
    "JoSE-Reorient8-Muscles-v0": (50, 200),
    "JoSE-Reorient8Sparse-Muscles-v0": (50, 200),
    "JoSE-Reorient100-Muscles-v0": (50, 200),
    "JoSE-ReorientID-Muscles-v0": (50, 200),
    "JoSE-ReorientOOD-Muscles-v0": (50, 200),
}

_REORIENT_LAYOUT = (
    ("hand_jnt", 23),
    ("obj_pos", 3),
    ("obj_vel", 6),
    ("obj_rot", 3),
    ("obj_des_rot", 3),
    ("obj_err_pos", 3),
    ("obj_err_rot", 3),
    ("mlen", 39),
    ("mvel", 39),
    ("mforce", 39),
    ("act", 39),
)
# The observation blocks of each docstring's table, in order, as (key, size).
LAYOUT = {
    "JoSE-Baoding-Muscles-v0": (
        ("hand_pos", 23),
        ("object1_pos", 3),
        ("object1_velp", 3),
        ("object2_pos", 3),
        ("object2_velp", 3),
        ("target1_pos", 3),
        ("target2_pos", 3),
        ("target1_err", 3),
        ("target2_err", 3),
        ("act", 39),
    ),
    "JoSE-DieReorient-Muscles-v0": (
        ("hand_qpos_noMD5", 22),
        ("hand_qvel", 23),
        ("obj_pos", 3),
        ("goal_pos", 3),
        ("pos_err", 3),
        ("obj_rot", 3),
        ("goal_rot", 3),
        ("rot_err", 3),
        ("act", 39),
    ),
    "JoSE-PenTwirl-Muscles-v0": (
        ("hand_jnt", 23),
        ("obj_pos", 3),
        ("obj_vel", 6),
        ("obj_rot", 3),
        ("obj_des_rot", 3),
        ("obj_err_pos", 3),
        ("obj_err_rot", 3),
        ("act", 39),
    ),
    "JoSE-KeyTurn-Muscles-v0": (
        ("hand_qpos", 23),
        ("hand_qvel", 23),
        ("key_qpos", 1),
        ("key_qvel", 1),
        ("IFtip_approach", 3),
        ("THtip_approach", 3),
        ("act", 39),
    ),
    **{
        f"JoSE-{name}-Muscles-v0": _REORIENT_LAYOUT
        for name in ("Reorient8", "Reorient8Sparse", "Reorient100", "ReorientID", "ReorientOOD")
    },
}

# Reward weights: BaodingBalls and DieReorient use the Lattice paper's configuration (the
# JoSE paper's reference [12], adopted in appendix F-A), the Reorient family MyoSuite's own.
BAODING_WEIGHTS = {
    "pos_dist_1": 1,
    "pos_dist_2": 1,
    "act_reg": 0,
    "alive": 1,
    "solved": 5,
    "done": 0,
    "sparse": 0,
}
DIE_WEIGHTS = {
    "pos_dist": 1,
    "rot_dist": 0.2,
    "pos_dist_diff": 100,
    "rot_dist_diff": 10,
    "alive": 1,
    "act_reg": 0,
    "solved": 2,
    "done": 0,
    "sparse": 0,
}
REORIENT_WEIGHTS = {"pos_align": 1, "rot_align": 1, "act_reg": 5, "drop": 5, "bonus": 10}
DENSE_REORIENT_IDS = [
    f"JoSE-{name}-Muscles-v0" for name in ("Reorient8", "Reorient100", "ReorientID", "ReorientOOD")
]

# check_env warnings that MyoSuite 3.0's design causes (unbounded observations; a legacy
# ``seed()`` shim); any other warning fails the check.
KNOWN_CHECK_ENV_WARNINGS = ("observation space minimum", "observation space maximum", "`seed`")


def _actions(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1, 1, size=(n, 39)).astype(np.float32)


def _weighted(terms: dict, weights: dict) -> float:
    return sum(w * float(terms[k]) for k, w in weights.items())


def test_registers_exactly_the_papers_ids_idempotently():
    assert set(RAW_IDS) == set(EXPECTED) and set(RAW_IDS) <= set(ALL_IDS)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert register_jose_envs() == ALL_IDS
    assert raw_env_id("KeyTurn") == "JoSE-KeyTurn-Muscles-v0"
    with pytest.raises(ValueError, match="Keyturn"):
        raw_env_id("Keyturn")


@pytest.mark.parametrize("env_id", RAW_IDS)
def test_spec_episode_length(env_id):
    assert gym.spec(env_id).max_episode_steps == EXPECTED[env_id][0]


@pytest.mark.parametrize("env_id", RAW_IDS)
def test_check_env(env_id):
    env = gym.make(env_id).unwrapped
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=True)
    unexpected = [
        str(w.message)
        for w in caught
        if not any(known in str(w.message) for known in KNOWN_CHECK_ENV_WARNINGS)
    ]
    assert not unexpected


@pytest.mark.parametrize("env_id", RAW_IDS)
def test_action_space_is_39_muscle_commands(env_id):
    env = gym.make(env_id)
    space = env.action_space
    assert isinstance(space, gym.spaces.Box)
    assert space.shape == (39,) and space.dtype == np.float32
    np.testing.assert_array_equal(space.low, -1.0)
    np.testing.assert_array_equal(space.high, 1.0)
    model = env.unwrapped.model
    assert model.nu == 39
    assert np.all(model.actuator_dyntype == mujoco.mjtDyn.mjDYN_MUSCLE)


@pytest.mark.parametrize("env_id", RAW_IDS)
def test_seeded_determinism(env_id):
    env_a, env_b = gym.make(env_id), gym.make(env_id)
    obs_a, _ = env_a.reset(seed=7)
    obs_b, _ = env_b.reset(seed=7)
    np.testing.assert_array_equal(obs_a, obs_b)
    for action in _actions(20):
        obs_a, rew_a, term_a, trunc_a, _ = env_a.step(action)
        obs_b, rew_b, term_b, trunc_b, _ = env_b.step(action)
        np.testing.assert_array_equal(obs_a, obs_b)
        assert (rew_a, term_a, trunc_a) == (rew_b, term_b, trunc_b)
        if term_a or trunc_a:
            break
    # Another seed draws another task, except on Baoding, whose Lattice settings fix the
    # task completely (one orbit, no object randomisation).
    env_b.reset(seed=8)
    obs_a, _ = env_a.reset(seed=7)
    traj_a = [env_a.step(a)[0] for a in _actions(3)]
    traj_b = [env_b.step(a)[0] for a in _actions(3)]
    same = all(np.array_equal(x, y) for x, y in zip(traj_a, traj_b, strict=True))
    assert same == (env_id == "JoSE-Baoding-Muscles-v0")


@pytest.mark.parametrize("env_id", RAW_IDS)
def test_observation_matches_the_documented_layout(env_id):
    env = gym.make(env_id)
    obs, info = env.reset(seed=1)
    assert type(info["solved"]) is bool
    assert env.observation_space.shape == (EXPECTED[env_id][1],) == obs.shape
    obs, *_, info = env.step(_actions(1)[0])
    start = 0
    for key, size in LAYOUT[env_id]:
        block = np.atleast_1d(info["obs_dict"][key]).astype(np.float32)
        assert block.shape == (size,), key
        np.testing.assert_array_equal(obs[start : start + size], block, err_msg=key)
        start += size
    assert start == obs.size


@pytest.mark.parametrize("env_id", RAW_IDS)
def test_solved_is_a_bool_at_every_step(env_id):
    env = gym.make(env_id)
    _, info = env.reset(seed=2)
    assert type(info["solved"]) is bool
    for action in _actions(10, seed=2):
        *_, terminated, truncated, info = env.step(action)
        assert type(info["solved"]) is bool
        assert type(info["rwd_dict"]["solved"]) is bool
        if terminated or truncated:
            break


def test_baoding_starts_open_palm_up():
    env = gym.make("JoSE-Baoding-Muscles-v0")
    obs, _ = env.reset(seed=3)
    qpos = env.unwrapped.data.qpos
    assert qpos[0] == pytest.approx(-1.57)
    np.testing.assert_array_equal(qpos[1:23], 0.0)
    np.testing.assert_allclose(obs[:23], qpos[:23], atol=1e-6)


def test_baoding_reward_is_the_lattice_weighted_sum():
    env = gym.make("JoSE-Baoding-Muscles-v0")
    obs, _ = env.reset(seed=4)
    for action in _actions(15, seed=4):
        obs, reward, terminated, _, info = env.step(action)
        d1, d2 = np.linalg.norm(obs[41:44]), np.linalg.norm(obs[44:47])
        assert info["pos_dist_1"] == pytest.approx(-d1, abs=1e-6)
        assert info["pos_dist_2"] == pytest.approx(-d2, abs=1e-6)
        assert info["alive"] == (0.0 if terminated else 1.0)
        assert reward == pytest.approx(_weighted(info["rwd_dict"], BAODING_WEIGHTS), abs=1e-12)
    # Solved and fallen states on hand-made observations.
    base = env.unwrapped
    on_target = {
        "target1_err": np.zeros(3),
        "target2_err": np.array([0.01, 0.0, 0.0]),
        "object1_pos": np.array([0.0, 0.0, 1.4]),
        "object2_pos": np.array([0.0, 0.0, 1.4]),
        "act": np.zeros(39),
    }
    rwd = base.get_reward_dict(on_target)
    assert rwd["solved"] is True and rwd["alive"] == 1.0 and not rwd["done"]
    assert rwd["dense"] == pytest.approx(-0.01 + 1.0 + 5.0)
    fallen = {**on_target, "object2_pos": np.array([0.0, 0.0, 1.2])}
    rwd = base.get_reward_dict(fallen)
    assert rwd["solved"] is False and rwd["alive"] == 0.0 and rwd["done"]
    assert rwd["dense"] == pytest.approx(-0.01)


def test_baoding_terminates_when_a_ball_drops():
    env = gym.make("JoSE-Baoding-Muscles-v0")
    env.reset(seed=5)
    zero = np.zeros(39, dtype=np.float32)
    *_, terminated, _, info = env.step(zero)
    assert not terminated and info["alive"] == 1.0
    base = env.unwrapped
    ball1_z = base.model.jnt_qposadr[base.model.body_jntadr[base.object1_bid]] + 2
    base.data.qpos[ball1_z] = 1.0  # below drop_th = 1.25 m
    base.data.qvel[:] = 0.0
    mujoco.mj_forward(base.model, base.data)
    obs, _, terminated, truncated, info = env.step(zero)
    assert obs[25] < 1.25
    assert terminated and not truncated
    assert info["alive"] == 0.0 and info["solved"] is False


def test_die_reorient_progress_terms_and_reward():
    env = gym.make("JoSE-DieReorient-Muscles-v0")
    for seed in (6, 16):  # the second reset must restart the progress terms
        obs, _ = env.reset(seed=seed)
        prev_pos, prev_rot = np.linalg.norm(obs[51:54]), np.linalg.norm(obs[60:63])
        for action in _actions(12, seed=seed):
            obs, reward, terminated, _, info = env.step(action)
            pos, rot = np.linalg.norm(obs[51:54]), np.linalg.norm(obs[60:63])
            assert info["pos_dist_diff"] == pytest.approx(prev_pos - pos, abs=1e-6)
            assert info["rot_dist_diff"] == pytest.approx(prev_rot - rot, abs=1e-6)
            assert info["pos_dist"] == pytest.approx(-pos, abs=1e-6)
            assert reward == pytest.approx(_weighted(info["rwd_dict"], DIE_WEIGHTS), abs=1e-12)
            prev_pos, prev_rot = pos, rot
            if terminated:
                break


def test_die_reorient_has_the_lattice_task_settings():
    env = gym.make("JoSE-DieReorient-Muscles-v0")
    base = env.unwrapped
    assert base.frame_skip == 5
    goal_positions, masses, sizes, frictions, goal_angles = [], set(), set(), set(), []
    for seed in range(4):
        obs, _ = env.reset(seed=seed)
        assert base.data.qpos[0] == pytest.approx(-1.5)  # palm up, hand open
        np.testing.assert_array_equal(base.data.qpos[1:23], 0.0)
        goal_positions.append(obs[48:51])
        masses.add(float(base.model.body_mass[base.object_bid]))
        sizes.add(base.model.geom_size[base.object_gid0 : base.object_gidn].tobytes())
        frictions.add(base.model.geom_friction[base.object_gid0 : base.object_gidn].tobytes())
        w, x, y, z = base.model.body_quat[base.goal_bid]
        goal_angles.append(Rotation.from_quat([x, y, z, w]).as_euler("XYZ"))
    np.testing.assert_allclose(np.ptp(goal_positions, axis=0), 0.0, atol=1e-6)  # goal_pos (0, 0)
    assert masses == {0.108} and len(sizes) == 1 and len(frictions) == 1
    goal_angles = np.array(goal_angles)
    assert np.all(np.abs(goal_angles) <= 0.785 + 1e-9)  # goal_rot (-0.785, 0.785)
    assert np.ptp(goal_angles, axis=0).min() > 0.05  # and drawn anew each episode


def test_die_reorient_terminates_when_dropped():
    env = gym.make("JoSE-DieReorient-Muscles-v0")
    env.reset(seed=7)
    zero = np.zeros(39, dtype=np.float32)
    *_, terminated, _, info = env.step(zero)
    assert not terminated and info["alive"] == 1.0
    base = env.unwrapped
    obj_tx = base.model.jnt_qposadr[base.model.joint("OBJTx").id]
    base.data.qpos[obj_tx] += 0.3  # moves the die 0.3 m: |pos_err| > drop_th = 0.2
    mujoco.mj_forward(base.model, base.data)
    obs, _, terminated, _, info = env.step(zero)
    assert np.linalg.norm(obs[51:54]) > 0.2
    assert terminated
    assert info["alive"] == 0.0 and info["solved"] is False


@pytest.mark.parametrize("env_id", DENSE_REORIENT_IDS)
def test_reorient_dense_reward_uses_the_paper_weights(env_id):
    env = gym.make(env_id)
    env.reset(seed=8)
    for action in _actions(10, seed=8):
        _, reward, terminated, _, info = env.step(action)
        assert reward == pytest.approx(_weighted(info["rwd_dict"], REORIENT_WEIGHTS), abs=1e-12)
        if terminated:
            break


def test_reorient8_sparse_reward_is_one_iff_solved():
    sparse = gym.make("JoSE-Reorient8Sparse-Muscles-v0")
    dense = gym.make("JoSE-Reorient8-Muscles-v0")
    sparse.reset(seed=9)
    dense.reset(seed=9)
    for action in _actions(15, seed=9):
        _, reward, term, _, info = sparse.step(action)
        _, _, dense_term, _, dense_info = dense.step(action)
        assert reward == (1.0 if info["solved"] else 0.0)
        # Same dynamics and success definition as the dense task.
        assert info["solved"] == dense_info["solved"] and term == dense_term
        assert info["rot_align"] == dense_info["rot_align"]
        if term:
            break
    base = sparse.unwrapped
    axis = np.array([0.0, 0.0, 1.0])
    aligned = {"obj_err_pos": np.full(3, 0.01), "obj_rot": axis, "obj_des_rot": axis}
    rwd = base.get_reward_dict({**aligned, "act": np.zeros(39)})
    assert rwd["solved"] is True and rwd["dense"] == 1.0
    tilted = {**aligned, "obj_des_rot": np.array([0.0, 0.6, 0.8])}  # cosine 0.8 < 0.95
    rwd = base.get_reward_dict({**tilted, "act": np.zeros(39)})
    assert rwd["solved"] is False and rwd["dense"] == 0.0
    dropped = {**aligned, "obj_err_pos": np.array([0.08, 0.0, 0.0])}
    rwd = base.get_reward_dict({**dropped, "act": np.zeros(39)})
    assert rwd["solved"] is False and rwd["dense"] == 0.0
    assert dense.unwrapped.get_reward_dict({**aligned, "act": np.zeros(39)})["dense"] > 1.0


def test_bad_arguments_name_the_problem():
    with pytest.raises(ValueError, match="bogus"):
        myohand.JoSEBaodingEnv(reward_weights={"bogus": 1.0})
    with pytest.raises(ValueError, match="pos_dist_diff"):
        myohand.JoSEBaodingEnv(reward_weights={"pos_dist_diff": 1.0})
    with pytest.raises(TypeError, match="solved"):
        myohand.JoSEDieReorientEnv(reward_weights={"solved": "2"})
    with pytest.raises(ValueError, match="reward_type"):
        myohand.JoSEReorient8Env(reward_type="shaped")


def test_custom_weights_and_pickling_keep_the_settings():
    env = myohand.JoSEBaodingEnv(reward_weights={"solved": 1.0})
    clone = pickle.loads(pickle.dumps(env))
    assert clone.reward_weights == {"solved": 1.0}
    env.reset(seed=0)
    _, reward, *_, info = env.step(np.zeros(39, dtype=np.float32))
    assert reward == float(info["solved"])
    sparse = pickle.loads(pickle.dumps(gym.make("JoSE-Reorient8Sparse-Muscles-v0").unwrapped))
    assert sparse.reward_type == "sparse"


@pytest.mark.parametrize(
    "module",
    [
        myohand,
        myohand_baoding,
        myohand_die_reorient,
        myohand_key_turn,
        myohand_pen_twirl,
        myohand_reorient,
        registration,
    ],
)
def test_docstring_examples_run(module):
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0
