"""Defects a new user's probe found: each test failed before its fix."""

from __future__ import annotations

import copy
import pickle

import gymnasium as gym
import numpy as np
import pytest
import torch

import jose_gym  # noqa: F401
from jose_gym import JoSEActionWrapper
from jose_gym.envs.muscle_finger import MuscleFingerReachEnv
from jose_gym.wrappers import find_jose_wrapper

SMALL = {"hidden_sizes": (16,), "dropout": (0.1,)}


class EchoFinger(gym.Wrapper):
    """The finger, recording the action that reached it."""

    def __init__(self) -> None:
        super().__init__(MuscleFingerReachEnv())
        self.received: list[np.ndarray] = []

    def step(self, action):
        self.received.append(np.array(action, copy=True))
        return self.env.step(action)


@pytest.mark.parametrize("how", ["pickle", "deepcopy"])
def test_a_copied_env_reads_its_own_live_physics(how):
    env = gym.make("JoSE-MuscleFinger-v0", pretrained=False, seed=0, **SMALL)
    env.reset(seed=0)
    for _ in range(3):
        env.step(env.action_space.sample())
    clone = pickle.loads(pickle.dumps(env)) if how == "pickle" else copy.deepcopy(env)
    wrapper = find_jose_wrapper(clone)
    states = []
    for _ in range(5):
        clone.step(clone.action_space.sample())
        states.append(wrapper._reader.state().tobytes())
    assert len(set(states)) == 5  # 1 before: the copy read a frozen copy of the simulation
    np.testing.assert_array_equal(
        wrapper._reader.state()[: wrapper.env.unwrapped.data.qpos.size],
        wrapper.env.unwrapped.data.qpos.astype(np.float32),
    )


def test_latents_beyond_float32_or_the_box_are_clipped_not_infinite():
    inner = EchoFinger()
    env = JoSEActionWrapper(inner, rank=3, thompson="off", seed=0, **SMALL)
    env.reset(seed=0)
    saturated = env.action(np.ones(3))
    np.testing.assert_array_equal(env.action(np.full(3, 1e300)), saturated)
    np.testing.assert_array_equal(env.action(np.full(3, 7.0, np.float32)), saturated)
    env.step(np.full(3, 1e300))  # float64, beyond float32's range
    np.testing.assert_array_equal(inner.received[0], saturated)
    assert np.isfinite(saturated).all()
    with pytest.raises(ValueError, match="NaN or inf"):
        env.step(np.array([np.inf, 0.0, 0.0]))
    assert len(inner.received) == 1  # nothing reached the env


def test_a_seed_past_64_bits_reseeds_without_error():
    env = gym.make("JoSE-MuscleFinger-v0", pretrained=False, **SMALL)
    runs = []
    for _ in range(2):
        env.reset(seed=2**70)
        env.action_space.seed(1)
        runs.append([env.step(env.action_space.sample())[0] for _ in range(3)])
    np.testing.assert_array_equal(np.array(runs[0]), np.array(runs[1]))


def test_a_frozen_wrapper_acts_on_the_model_after_refresh():
    env = JoSEActionWrapper(MuscleFingerReachEnv(), rank=3, learn=False, seed=0, **SMALL)
    env.reset(seed=0)
    before = env.precoder()
    with torch.no_grad():
        env.dynamics.head.bias.add_(1.0)
    np.testing.assert_array_equal(env.precoder(), before)  # the copy acting reads
    env.refresh()
    assert not np.allclose(env.precoder(), before)


def test_every_info_value_is_typed_and_finite_from_the_first_step():
    env = gym.make("JoSE-MuscleFinger-v0", pretrained=False, seed=0, **SMALL)
    env.reset(seed=0)
    _, _, _, _, info = env.step(env.action_space.sample())
    jose = info["jose"]
    assert set(jose) == {
        "muscle_action",
        "fallbacks",
        "model_loss",
        "updates",
        "skipped_updates",
        "dropped_transitions",
    }
    assert jose["updates"] == 0 and jose["model_loss"] == 0.0  # before any update
    for key, value in jose.items():
        assert value is not None and np.isfinite(value).all(), key
        assert isinstance(value, np.ndarray if key == "muscle_action" else (int, float)), key
