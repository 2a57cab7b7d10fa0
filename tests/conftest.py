"""Shared test set-up."""

from __future__ import annotations

import importlib.util
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from types import ModuleType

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


BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


@pytest.fixture(scope="module")
def benchmark_script() -> Iterator[Callable[[str], ModuleType]]:
    """Imports a script of ``benchmarks/`` (not a package) by name: ``benchmark_script("soak")``.

    Each loaded script sits in ``sys.modules`` while the test module runs (a dataclass looks its
    module up there) and is removed afterwards.
    """
    loaded: list[str] = []

    def load(stem: str) -> ModuleType:
        name = f"benchmarks_{stem}"
        if name in sys.modules:
            return sys.modules[name]
        spec = importlib.util.spec_from_file_location(name, BENCHMARKS / f"{stem}.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        loaded.append(name)
        spec.loader.exec_module(module)
        return module

    yield load
    for name in loaded:
        sys.modules.pop(name, None)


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
