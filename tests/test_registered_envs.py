"""Every registered latent id makes, resets, steps and passes the checkers; RL libs train on it."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.env_checker import check_env as sb3_check_env
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv

import jose_gym
from jose_gym.envs import CUSTOM_TASKS, MYOHAND_TASKS, latent_env_id, raw_env_id
from jose_gym.envs.registration import (
    CONDITION_TASKS,
    FIXED_MANIPULATION_TASKS,
    SMALL_BUDGET_TASKS,
)

LATENT_IDS = [latent_env_id(task.name) for task in MYOHAND_TASKS + CUSTOM_TASKS]
SMALL = {"pretrained": False, "hidden_sizes": (64, 64)}  # a small model learned online


def test_import_registers_every_id():
    registered = set(gym.registry)
    tasks = MYOHAND_TASKS + CUSTOM_TASKS + SMALL_BUDGET_TASKS + FIXED_MANIPULATION_TASKS
    for task in tasks + CONDITION_TASKS:
        assert raw_env_id(task.name) in registered and latent_env_id(task.name) in registered
    assert {"JoSE-ObjHoldFixed-v0", "JoSE-ObjHoldFixed-Muscles-v0"} <= registered
    assert jose_gym.JoSEActionWrapper is not None


@pytest.mark.parametrize("env_id", LATENT_IDS)
def test_latent_id_passes_check_env_and_steps(env_id):
    env = gym.make(env_id, seed=0, **SMALL)
    raw = gym.spec(env.spec.kwargs["raw_id"])
    assert env.spec.max_episode_steps == raw.max_episode_steps
    assert isinstance(env.unwrapped.raw_env, type(gym.make(raw.id).unwrapped))
    rank = env.get_wrapper_attr("latent_dim")
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (rank,), np.float32)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env(env, skip_render_check=True)
    obs, info = env.reset(seed=1)
    for _ in range(5):
        obs, _reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert env.observation_space.contains(obs) or np.isfinite(obs).all()
        assert isinstance(info["solved"], bool) or env_id.startswith("JoSE-MuscleFinger")
        muscles = info["jose"]["muscle_action"]
        assert gym.make(raw.id).action_space.contains(muscles)
        if terminated or truncated:
            env.reset()


def test_wrapper_kwargs_pass_through_make_and_spec_rebuilds(tmp_path):
    env = gym.make("JoSE-PenTwirl-v0", rank=5, thompson="off", seed=0, **SMALL)
    assert env.action_space.shape == (5,)
    assert env.get_wrapper_attr("thompson") == "off"
    path = tmp_path / "pen.pt"
    env.get_wrapper_attr("save_dynamics")(path)
    frozen = gym.make("JoSE-PenTwirl-v0", rank=5, dynamics=str(path), learn=False, **SMALL)
    rebuilt = gym.make(frozen.spec)
    frozen.reset(seed=0)
    rebuilt.reset(seed=0)
    np.testing.assert_allclose(
        rebuilt.get_wrapper_attr("precoder")(), frozen.get_wrapper_attr("precoder")()
    )
    with pytest.raises(TypeError, match="checkpoint path"):
        gym.make("JoSE-PenTwirl-v0", dynamics=env.get_wrapper_attr("dynamics"))


def test_seeded_latent_env_is_deterministic():
    runs = []
    for _ in range(2):
        env = gym.make("JoSE-PenTwirl-v0", seed=4, **SMALL)
        env.reset(seed=4)
        env.action_space.seed(4)
        runs.append([env.step(env.action_space.sample())[0] for _ in range(10)])
    np.testing.assert_array_equal(np.array(runs[0]), np.array(runs[1]))


def test_stable_baselines3_check_env_on_a_latent_env():
    sb3_check_env(gym.make("JoSE-PenTwirl-v0", seed=0, **SMALL), warn=False)


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_gymnasium_vector_envs(mode):
    envs = gym.make_vec(
        "JoSE-MuscleFinger-v0",
        num_envs=2,
        vectorization_mode=mode,
        vector_kwargs={} if mode == "sync" else {"context": "spawn"},
        **SMALL,
    )
    try:
        envs.reset(seed=0)
        for _ in range(5):
            obs, _reward, _terminated, _truncated, info = envs.step(envs.action_space.sample())
        assert obs.shape == (2, 19) and info["jose"]["muscle_action"].shape == (2, 7)
    finally:
        envs.close()


@pytest.mark.parametrize("algo", [PPO, SAC])
def test_unmodified_sb3_trains_on_a_latent_env(algo):
    venv = make_vec_env(
        "JoSE-MuscleFinger-v0", n_envs=2, vec_env_cls=DummyVecEnv, env_kwargs={"seed": 0, **SMALL}
    )
    kwargs = (
        {"n_steps": 32, "batch_size": 32}
        if algo is PPO
        else {"learning_starts": 32, "batch_size": 32}
    )
    model = algo("MlpPolicy", venv, seed=0, device="cpu", **kwargs)
    model.learn(96)
    action, _ = model.predict(venv.reset(), deterministic=True)
    assert action.shape == (2, 3)


def test_resolving_a_myohand_task_leaves_gymnasium_robotics_and_its_notice_out():
    """Importing gymnasium_robotics prints its Adroit reward notice on stderr; a run that never
    touches Adroit must not start with it (it headed every jose command's output)."""
    import subprocess
    import sys

    code = (
        "import sys; from jose_gym.envs.registration import resolve_task; "
        "print(resolve_task('PenTwirl'), resolve_task('myoHandKeyTurnFixed-v0')); "
        "print('gymnasium_robotics' in sys.modules)"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.split() == ["JoSE-PenTwirl-Muscles-v0", "myoHandKeyTurnFixed-v0", "False"]
    assert "reward functions were updated" not in done.stderr


@pytest.mark.parametrize("frame_skip", [5, 10, 20])
def test_muscle_finger_takes_any_frame_skip_and_keeps_its_fps_to_itself(frame_skip):
    from jose_gym.envs.muscle_finger import MuscleFingerReachEnv

    env = MuscleFingerReachEnv(frame_skip=frame_skip)
    assert env.dt == pytest.approx(0.002 * frame_skip)
    assert env.metadata["render_fps"] == round(1 / env.dt)
    assert "render_fps" not in MuscleFingerReachEnv.metadata  # no instance writes the class's
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env(env, skip_render_check=True)
    assert gym.make("JoSE-MuscleFinger-Muscles-v0", frame_skip=frame_skip).unwrapped.dt == env.dt
