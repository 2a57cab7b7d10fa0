"""The batched vector path: one precoder pass for all sub-envs, same maps as the single wrapper."""

from __future__ import annotations

import numpy as np
import pytest

from jose_gym.envs.muscle_finger import MuscleFingerReachEnv
from jose_gym.manifold import apply_basis
from jose_gym.wrappers.action import JoSEActionWrapper
from jose_gym.wrappers.vector import JoSEVectorActionWrapper, make_jose_vector_env

SMALL = {"hidden_sizes": (32, 32), "dropout": (0.3, 0.3)}
FINGER = "JoSE-MuscleFinger-Muscles-v0"


def sub_envs(envs: JoSEVectorActionWrapper):
    return [e.unwrapped for e in envs.env.envs]


def test_batched_precoders_and_actions_match_the_single_env_maps():
    envs = make_jose_vector_env(
        FINGER, 3, pretrained=False, rank=2, thompson="off", learn=False, seed=0, **SMALL
    )
    envs.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(10):
        states = envs._states.copy()
        batched = envs.precoder()
        singles = np.stack(  # each sub-env's precoder, alone, in the configured basis
            [
                apply_basis(envs.manifold.online.snapshot(s[None]), envs.config.basis)[0]
                for s in states
            ]
        )
        np.testing.assert_allclose(batched, singles, atol=1e-6)
        z = rng.uniform(-1, 1, (3, 2)).astype(np.float32)
        expected = np.stack(
            [envs.manifold.action_map.to_inner(z[i], singles[i])[0] for i in range(3)]
        )
        _, _, _, _, info = envs.step(z)
        np.testing.assert_allclose(info["jose"]["muscle_action"], expected, atol=1e-6)
        for i, env in enumerate(sub_envs(envs)):  # the commands reached the simulations
            np.testing.assert_allclose(env.data.ctrl, expected[i], atol=1e-6)
    envs.close()


def test_vector_path_agrees_with_wrapped_sub_envs(tmp_path):
    envs = make_jose_vector_env(FINGER, 2, pretrained=False, rank=2, seed=0, **SMALL)
    path = tmp_path / "finger.pt"
    envs.save_dynamics(path)
    frozen = make_jose_vector_env(FINGER, 2, rank=2, dynamics=path, learn=False, thompson="off")
    single = JoSEActionWrapper(
        MuscleFingerReachEnv(), rank=2, dynamics=path, learn=False, thompson="off"
    )
    frozen.reset(seed=[7, 8])
    single.reset(seed=7)
    z = np.full((2, 2), 0.4, np.float32)
    _, _, _, _, info = frozen.step(z)
    _, _, _, _, single_info = single.step(z[0])
    np.testing.assert_allclose(
        info["jose"]["muscle_action"][0], single_info["jose"]["muscle_action"], atol=1e-6
    )


def test_online_learning_records_every_sub_env_but_not_autoresets():
    envs = make_jose_vector_env(
        FINGER,
        2,
        pretrained=False,
        rank=2,
        seed=0,
        learning_starts=40,
        train_every=20,
        gradient_steps=2,
        batch_size=16,
        **SMALL,
    )
    envs.reset(seed=0)
    steps = 130  # the finger truncates at 100 steps: one autoreset step per sub-env
    for _ in range(steps):
        _, _, _, _, info = envs.step(envs.action_space.sample())
    assert envs.manifold.online.diagnostics()["transitions"] == 2 * steps - 2
    assert info["jose"]["updates"] > 0 and np.isfinite(info["jose"]["model_loss"])
    envs.close()


def test_async_vector_env_and_bad_input():
    envs = make_jose_vector_env(
        FINGER,
        2,
        vectorization_mode="async",
        vector_kwargs={"context": "spawn"},
        pretrained=False,
        rank=2,
        seed=0,
        **SMALL,
    )
    try:
        envs.reset(seed=0)
        obs, *_, info = envs.step(envs.action_space.sample())
        assert obs.shape == (2, 19) and info["jose"]["muscle_action"].shape == (2, 7)
        with pytest.raises(ValueError, match="shape"):
            envs.step(np.zeros((3, 2), np.float32))
        with pytest.raises(ValueError, match="NaN"):
            envs.step(np.full((2, 2), np.nan, np.float32))
    finally:
        envs.close()
