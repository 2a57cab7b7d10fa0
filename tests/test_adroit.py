"""The Adroit ids (Gymnasium-Robotics' Adroit hand on all its position actuators).

The expected values are written from Gymnasium-Robotics 1.4.2's registration and docstrings
(ids, episode lengths, action and observation sizes, arm joints), not read from
``jose_gym.envs.registration`` or ``jose_gym.envs.adroit``; the ranks from the measurement the
registration's docstring describes, which :func:`test_rank_is_the_measured_unit_free_rank`
repeats. The checks are those the MyoHand ids get (tests/test_myohand_tasks.py,
tests/test_registered_envs.py): ``check_env`` on every raw and latent id, spaces, seeded
determinism, ``info["jose"]``, pickling, ``gymnasium.make`` keywords; and the registry lists the
ids only where gymnasium-robotics is installed.

gymnasium-robotics is the ``robotics`` extra (in requirements/lock.txt): where it is missing,
the tests that need it skip, saying how to install it; with ``CI`` set they fail instead, as
tests/test_interop.py does for its libraries.
"""

from __future__ import annotations

import json
import math
import os
import pickle
import subprocess
import sys
import textwrap
import warnings
from types import ModuleType

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import jose_gym  # noqa: F401  (registers the ids)
from jose_gym.body.finite_difference import finite_difference_input_matrix, next_qvel
from jose_gym.body.mujoco_access import BodyLayout, dof_names
from jose_gym.envs import registration
from jose_gym.envs.registration import (
    ADROIT_TASKS,
    UnknownTaskError,
    raw_env_id,
    register_jose_envs,
    resolve_task,
    same_body_ids,
    split_latent_id,
    task_names,
)

INSTALL = "pip install 'jose_gym[robotics]' -c requirements/lock.txt (make setup installs it)"

_HAND = (
    *("WRJ1", "WRJ0"),
    *(f"{finger}J{j}" for finger in ("FF", "MF", "RF") for j in (3, 2, 1, 0)),
    *(f"LFJ{j}" for j in (4, 3, 2, 1, 0)),
    *(f"THJ{j}" for j in (4, 3, 2, 1, 0)),
)
# name -> (Gymnasium-Robotics id, observation size, arm joints before the 24 hand joints, rank)
EXPECTED = {
    "AdroitPen": ("AdroitHandPen-v1", 45, (), 23),
    "AdroitDoor": ("AdroitHandDoor-v1", 39, ("ARTz", "ARRx", "ARRy", "ARRz"), 25),
    "AdroitHammer": ("AdroitHandHammer-v1", 46, ("ARRx", "ARRy"), 25),
    "AdroitRelocate": (
        "AdroitHandRelocate-v1",
        39,
        ("ARTx", "ARTy", "ARTz", "ARRx", "ARRy", "ARRz"),
        26,
    ),
}
NAMES = list(EXPECTED)
RAW_IDS = [f"JoSE-{name}-Muscles-v0" for name in NAMES]
LATENT_IDS = [f"JoSE-{name}-v0" for name in NAMES]
SMALL = {"hidden_sizes": (32, 32), "dropout": (0.1, 0.1)}
JOSE_KEYS = {
    "muscle_action",
    "fallbacks",
    "model_loss",
    "updates",
    "skipped_updates",
    "dropped_transitions",
}
# check_env's notes on Gymnasium-Robotics' unbounded observation spaces and, on a latent id,
# on checking a wrapped env; any other warning fails the check.
KNOWN_CHECK_ENV_WARNINGS = (
    "observation space minimum",
    "observation space maximum",
    "is different from the unwrapped version",
)


def _require_robotics() -> ModuleType:
    """gymnasium_robotics: skip where it is missing, but fail under CI."""
    if not os.environ.get("CI"):
        return pytest.importorskip(
            "gymnasium_robotics", reason=f"gymnasium-robotics is not installed ({INSTALL})"
        )
    try:
        import gymnasium_robotics
    except ImportError as error:
        pytest.fail(
            f"CI runs the Adroit tests, but gymnasium-robotics is missing ({INSTALL}): {error}"
        )
    return gymnasium_robotics


@pytest.fixture(scope="module")
def robotics() -> ModuleType:
    module = _require_robotics()
    gym.register_envs(module)  # the AdroitHand*-v1 ids to compare with
    return module


def _unexpected_warnings(env: gym.Env) -> list[str]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=True)
    return [
        str(w.message)
        for w in caught
        if not any(known in str(w.message) for known in KNOWN_CHECK_ENV_WARNINGS)
    ]


def _actions(size: int, n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1, 1, size=(n, size)).astype(np.float32)


def test_registers_the_adroit_ids_with_gymnasium_robotics_settings(robotics):
    assert [task.name for task in ADROIT_TASKS] == NAMES
    assert task_names()[-4:] == NAMES
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ids = register_jose_envs()
        assert register_jose_envs() == ids
    for name, raw_id, latent_id in zip(NAMES, RAW_IDS, LATENT_IDS, strict=True):
        base_id, _, _, rank = EXPECTED[name]
        assert raw_id in ids and latent_id in ids and raw_env_id(name) == raw_id
        base = gym.spec(base_id)
        assert base.max_episode_steps == 200
        assert gym.spec(raw_id).max_episode_steps == base.max_episode_steps
        assert gym.spec(latent_id).max_episode_steps == base.max_episode_steps
        assert gym.spec(raw_id).kwargs == {} and base.kwargs == {"reward_type": "dense"}
        assert split_latent_id(latent_id) == (raw_id, {"actuators": "all", "rank": rank})


@pytest.mark.parametrize("name", NAMES)
def test_every_jose_verb_resolves_the_ids(robotics, name):
    raw_id, latent_id, base_id = f"JoSE-{name}-Muscles-v0", f"JoSE-{name}-v0", EXPECTED[name][0]
    assert resolve_task(name) == resolve_task(latent_id) == resolve_task(raw_id) == raw_id
    assert same_body_ids(latent_id) == (raw_id, latent_id, base_id)
    assert same_body_ids(base_id) == (base_id, raw_id, latent_id)
    from jose_gym.experiments.factory import default_rank, latent_task

    assert default_rank(name) == EXPECTED[name][3]
    assert latent_task(latent_id, "sac") == latent_id and latent_task(name, "sac") is None


@pytest.mark.parametrize("env_id", RAW_IDS)
def test_check_env_raw(robotics, env_id):
    assert not _unexpected_warnings(gym.make(env_id).unwrapped)


@pytest.mark.parametrize("env_id", LATENT_IDS)
def test_check_env_latent(robotics, env_id):
    assert not _unexpected_warnings(gym.make(env_id, seed=0, **SMALL))


@pytest.mark.parametrize("name", NAMES)
def test_spaces_are_gymnasium_robotics_and_the_position_actuators(robotics, name):
    base_id, obs_size, arm, rank = EXPECTED[name]
    base, raw = gym.make(base_id), gym.make(f"JoSE-{name}-Muscles-v0")
    latent = gym.make(f"JoSE-{name}-v0", seed=0, **SMALL)
    n = len(arm) + 24
    assert isinstance(raw.unwrapped, type(base.unwrapped))
    assert raw.action_space == base.action_space == gym.spaces.Box(-1.0, 1.0, (n,), np.float32)
    assert raw.observation_space == base.observation_space == latent.observation_space
    assert raw.observation_space.shape == (obs_size,)
    assert latent.action_space == gym.spaces.Box(-1.0, 1.0, (rank,), np.float32)
    model = raw.unwrapped.model
    assert model.nu == n and model.na == 0
    assert np.all(model.actuator_trntype == mujoco.mjtTrn.mjTRN_JOINT)
    assert np.all(model.actuator_dyntype == mujoco.mjtDyn.mjDYN_NONE)
    assert np.all(model.actuator_gaintype == mujoco.mjtGain.mjGAIN_FIXED)
    assert np.all(model.actuator_biastype == mujoco.mjtBias.mjBIAS_AFFINE)  # position servos
    layout = latent.get_wrapper_attr("layout")
    assert layout.actuator_ids == tuple(range(n)) and layout.action_dim == n
    assert dof_names(model, layout.dof_ids) == [*arm, *_HAND]  # the object's DoFs left out
    assert layout.state_dim == model.nq + model.nv


@pytest.mark.parametrize("name", NAMES)
def test_raw_id_steps_as_gymnasium_robotics_with_a_bool_solved(robotics, name):
    base, raw = gym.make(EXPECTED[name][0]), gym.make(f"JoSE-{name}-Muscles-v0")
    obs_b, _ = base.reset(seed=3)
    obs_r, info = raw.reset(seed=3)
    np.testing.assert_array_equal(obs_b, obs_r)
    assert info["solved"] is False
    for action in _actions(raw.action_space.shape[0], 10):
        obs_b, rew_b, term_b, trunc_b, info_b = base.step(action)
        obs_r, rew_r, term_r, trunc_r, info = raw.step(action)
        np.testing.assert_array_equal(obs_b, obs_r)
        assert (rew_b, term_b, trunc_b, info_b["success"]) == (
            rew_r,
            term_r,
            trunc_r,
            info["success"],
        )
        assert info["solved"] is bool(info["success"])
        assert raw.unwrapped._solved() is info["solved"]  # the reset test is the step's


def _solved_state(env) -> dict[str, np.ndarray]:
    """An ``initial_state_dict`` (Gymnasium-Robotics' reset option) of a solved task."""
    data, model = env.data, env.model
    state = {"qpos": data.qpos.copy(), "qvel": np.zeros_like(data.qvel)}
    name = type(env).__name__
    if name == "JoSEAdroitPenEnv":  # the target turned to the pen, which lies in its place
        state["desired_orien"] = data.xquat[env.obj_body_id].copy()
    elif name == "JoSEAdroitDoorEnv":  # the door swung open
        state["qpos"][env.door_hinge_addrs] = 1.5
        state["door_body_pos"] = model.body_pos[env.door_body_id].copy()
    elif name == "JoSEAdroitHammerEnv":  # the nail driven in
        nail = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "nail_dir")
        state["qpos"][model.jnt_qposadr[nail]] = model.jnt_range[nail][1]
        state["board_pos"] = model.body_pos[env.target_body_id].copy()
    else:  # Relocate: the target at the ball
        state["obj_pos"] = model.body_pos[env.obj_body_id].copy()
        state["target_pos"] = data.xpos[env.obj_body_id].copy()
    return state


@pytest.mark.parametrize("name", NAMES)
def test_solved_is_gymnasium_robotics_success_on_a_solved_state(robotics, name):
    env = gym.make(f"JoSE-{name}-Muscles-v0")
    env.reset(seed=0)
    _, info = env.reset(seed=0, options={"initial_state_dict": _solved_state(env.unwrapped)})
    assert info["solved"] is True
    _, _, _, _, info = env.step(np.zeros(env.action_space.shape, np.float32))
    assert info["success"] and info["solved"] is True and env.unwrapped._solved() is True


@pytest.mark.parametrize("env_id", RAW_IDS)
def test_raw_seeded_determinism(robotics, env_id):
    env_a, env_b = gym.make(env_id), gym.make(env_id)
    obs_a, _ = env_a.reset(seed=7)
    obs_b, _ = env_b.reset(seed=7)
    np.testing.assert_array_equal(obs_a, obs_b)
    for action in _actions(env_a.action_space.shape[0], 20):
        obs_a, rew_a, term_a, trunc_a, _ = env_a.step(action)
        obs_b, rew_b, term_b, trunc_b, _ = env_b.step(action)
        np.testing.assert_array_equal(obs_a, obs_b)
        assert (rew_a, term_a, trunc_a) == (rew_b, term_b, trunc_b)
    other, _ = env_b.reset(seed=8)  # another seed draws another goal or object placement
    assert not np.array_equal(env_a.reset(seed=7)[0], other)


@pytest.mark.parametrize("env_id", LATENT_IDS)
def test_latent_seeded_determinism_and_jose_info(robotics, env_id):
    runs = []
    for _ in range(2):
        env = gym.make(env_id, seed=4, **SMALL)
        env.reset(seed=4)
        env.action_space.seed(4)
        run = []
        for _ in range(10):
            obs, reward, _, _, info = env.step(env.action_space.sample())
            jose = info["jose"]
            assert set(jose) == JOSE_KEYS and isinstance(info["solved"], bool)
            assert jose["muscle_action"].dtype == np.float32
            assert env.unwrapped.raw_env.action_space.contains(jose["muscle_action"])
            assert all(
                type(jose[key]) is int for key in JOSE_KEYS - {"muscle_action", "model_loss"}
            )
            assert type(jose["model_loss"]) is float and math.isfinite(jose["model_loss"])
            run.append((obs, reward, jose["muscle_action"]))
        runs.append(run)
    for (obs_a, rew_a, act_a), (obs_b, rew_b, act_b) in zip(*runs, strict=True):
        np.testing.assert_array_equal(obs_a, obs_b)
        np.testing.assert_array_equal(act_a, act_b)
        assert rew_a == rew_b


@pytest.mark.parametrize("name", NAMES)
def test_pickling_keeps_the_reward_type_and_the_live_physics(robotics, name):
    sparse = gym.make(f"JoSE-{name}-Muscles-v0", reward_type="sparse").unwrapped
    clone = pickle.loads(pickle.dumps(sparse))
    assert type(clone) is type(sparse) and clone.sparse_reward is True
    latent = gym.make(f"JoSE-{name}-v0", seed=0, **SMALL)
    latent.reset(seed=0)
    latent.step(latent.action_space.sample())
    copy = pickle.loads(pickle.dumps(latent))
    reader = copy.get_wrapper_attr("_reader")
    states = []
    for _ in range(3):
        copy.step(copy.action_space.sample())
        states.append(reader.state().tobytes())
    assert len(set(states)) == 3  # it reads the copy's own simulation, not a frozen one
    qpos = copy.unwrapped.data.qpos
    np.testing.assert_array_equal(reader.state()[: qpos.size], qpos.astype(np.float32))


def test_make_keywords_reach_the_wrapper_and_the_env(robotics):
    env = gym.make("JoSE-AdroitDoor-v0", rank=5, thompson="off", reward_type="sparse", **SMALL)
    assert env.action_space.shape == (5,) and env.get_wrapper_attr("thompson") == "off"
    assert env.unwrapped.sparse_reward is True
    assert gym.make(env.spec).action_space.shape == (5,)  # the spec rebuilds it
    with pytest.raises(TypeError, match="rank"):
        gym.make("JoSE-AdroitPen-v0", rnak=5)
    with pytest.raises(ValueError, match="no pretrained manifold ships"):
        gym.make("JoSE-AdroitPen-v0", pretrained=True)
    with pytest.raises(ValueError, match="at most"):
        gym.make("JoSE-AdroitPen-v0", rank=25, **SMALL)


@pytest.mark.parametrize("name", NAMES)
def test_finite_differences_replay_the_adroit_action_map(robotics, name):
    env = gym.make(f"JoSE-{name}-Muscles-v0").unwrapped
    env.reset(seed=0)
    action = _actions(env.model.nu, 1)[0]
    qvel = next_qvel(env, action)
    env.step(action)
    np.testing.assert_array_equal(qvel, env.data.qvel)  # ctrl = act_mean + a act_rng, exactly


def _unit_free_rank(env_id: str, layout_of, *, states: int, smooth: float, share=0.998):
    """Median over ``states`` states of random play of the smallest k whose top-k row space
    keeps ``share`` of ``|G|_F^2``, ``G`` the finite-difference ``d qvel' / d a`` with each
    DoF's row scaled to unit norm (unit-free: slides in m/s and hinges in rad/s alike)."""
    env = gym.make(env_id).unwrapped
    layout = layout_of(env)
    rng = np.random.default_rng(1)
    ranks, episode = [], 0
    while len(ranks) < states:
        env.reset(seed=100 + episode)
        episode += 1
        command = rng.uniform(-1, 1, env.model.nu)
        for step in range(50):
            noise = rng.uniform(-1, 1, env.model.nu)
            command = np.clip(smooth * command + (1 - smooth) * noise, -1, 1)
            env.step(command.astype(np.float32))
            if step % 10 == 9 and len(ranks) < states:
                base = np.clip(rng.uniform(-1, 1, env.model.nu), -0.99, 0.99)
                g = finite_difference_input_matrix(env, layout, base_action=base)
                s = np.linalg.svd(g / np.linalg.norm(g, axis=1, keepdims=True), compute_uv=False)
                ranks.append(int(np.searchsorted(np.cumsum(s**2) / np.sum(s**2), share)) + 1)
    return math.ceil(np.median(ranks))


@pytest.mark.parametrize("name", NAMES)
def test_rank_is_the_measured_unit_free_rank(robotics, name):
    def all_actuators(env):
        return BodyLayout.from_env(env, actuators="all")

    measured = _unit_free_rank(f"JoSE-{name}-Muscles-v0", all_actuators, states=40, smooth=0.8)
    assert measured == EXPECTED[name][3] == gym.spec(f"JoSE-{name}-v0").kwargs["rank"]


def test_the_rank_criterion_gives_the_papers_15_on_the_myohand():
    assert (
        _unit_free_rank("JoSE-PenTwirl-Muscles-v0", BodyLayout.from_env, states=20, smooth=0.0)
        == 15
    )


def test_without_gymnasium_robotics_no_adroit_id_is_listed(monkeypatch):
    monkeypatch.setitem(sys.modules, "gymnasium_robotics", None)  # `import` raises ImportError
    assert not registration._robotics_available()
    assert not set(NAMES) & set(task_names())
    ids = register_jose_envs()
    assert not any("Adroit" in env_id for env_id in ids) and "JoSE-PenTwirl-v0" in ids
    with pytest.raises(ValueError, match=r"AdroitPen.*jose_gym\[robotics\]"):
        raw_env_id("AdroitPen")
    with pytest.raises(UnknownTaskError, match=r"jose_gym\[robotics\]"):
        resolve_task("AdroitHammer")


_PROBE = textwrap.dedent(
    """
    import json, sys
    if sys.argv[1] == "absent":
        sys.modules["gymnasium_robotics"] = None  # `import gymnasium_robotics` raises ImportError
    import gymnasium as gym
    import jose_gym
    import jose_gym.envs.adroit as adroit
    out = {
        "imported": "gymnasium_robotics" in sys.modules and sys.modules["gymnasium_robotics"],
        "adroit": sorted(i for i in gym.registry if i.startswith("JoSE-Adroit")),
        "myohand": "JoSE-PenTwirl-v0" in gym.registry,
    }
    try:
        adroit.JoSEAdroitPenEnv
    except ImportError as error:
        out["error"] = str(error)
    print(json.dumps(out, default=bool))
    """
)


@pytest.mark.parametrize("case", ["present", "absent"])
def test_import_registers_the_adroit_ids_only_with_gymnasium_robotics_cheaply(case):
    if case == "present":
        _require_robotics()
    result = subprocess.run(
        [sys.executable, "-c", _PROBE, case], capture_output=True, text=True, check=True
    )
    out = json.loads(result.stdout.splitlines()[-1])
    assert out["myohand"] and not out["imported"]  # registering did not import it
    if case == "present":
        assert out["adroit"] == sorted(RAW_IDS + LATENT_IDS) and "error" not in out
    else:
        assert out["adroit"] == []
        assert "jose_gym[robotics]" in out["error"]
