"""Shared test set-up."""

from __future__ import annotations

import gymnasium as gym
import pytest
import torch
from stable_baselines3.common.vec_env import DummyVecEnv

import jose_gym  # noqa: F401  (registers the ids)
from jose_gym.agents import JoSEPi, PhysicsStateObservation

SMALL_FINGER_JOSEPI = {
    "rank": 2,
    "seed": 0,
    "learning_starts": 64,
    "batch_size": 32,
    "policy_kwargs": {"net_arch": [32, 32]},
    "dynamics_hidden_sizes": (32, 32),
}
"""A small JoSEPi on the seven-muscle finger (:func:`finger_josepi`'s defaults)."""


@pytest.fixture
def one_torch_thread():
    """One torch thread for the test (the CLI sets it process-wide); restored afterwards."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="session")
def finger_josepi():
    """Builds a small JoSEPi on the finger: ``finger_josepi(**overrides)``, a fresh env each."""

    def build(**overrides) -> JoSEPi:
        env = DummyVecEnv(
            [lambda: PhysicsStateObservation(gym.make("JoSE-MuscleFinger-Muscles-v0"))]
        )
        return JoSEPi(env, **{**SMALL_FINGER_JOSEPI, **overrides})

    return build
