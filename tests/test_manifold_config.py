"""One configuration object for the manifold: defaults, validation, and keyword passing."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest

import jose_gym  # noqa: F401
from jose_gym import JoSEActionWrapper
from jose_gym.envs.muscle_finger import MuscleFingerReachEnv
from jose_gym.manifold import ManifoldConfig
from jose_gym.wrappers.vector import JoSEVectorActionWrapper, make_jose_vector_env

SMALL = {"hidden_sizes": (16,), "dropout": (0.1,)}


def test_defaults_are_the_documented_ones():
    config = ManifoldConfig()
    assert (config.rank, config.hidden_sizes, config.dropout) == (15, (400, 300), (0.5, 0.5))
    assert (config.learn, config.thompson, config.latent_scale) == (True, "step", None)
    assert (config.train_every, config.gradient_steps, config.lr) == (500, 10, 1e-3)
    for f in dataclasses.fields(ManifoldConfig):  # every setting has its reason documented
        assert f"{f.name}:" in ManifoldConfig.__doc__


@pytest.mark.parametrize(
    ("bad", "message"),
    [
        ({"rank": 0}, "rank must be an int >= 1"),
        ({"thompson": True}, "thompson must be one of"),
        ({"learn": "yes"}, "learn must be True or False"),
        ({"latent_scale": -1.0}, "latent_scale must be positive"),
        ({"train_every": 0}, "train_every must be an int >= 1"),
        ({"lr": 0.0}, "lr must be positive"),
        ({"seed": -3}, "seed must be an int >= 0"),
    ],
)
def test_bad_settings_are_named(bad, message):
    with pytest.raises(ValueError, match=message):
        ManifoldConfig(**bad)


@pytest.mark.parametrize(
    "make",
    [
        lambda **kw: JoSEActionWrapper(MuscleFingerReachEnv(), rank=2, **SMALL, **kw),
        lambda **kw: gym.make("JoSE-MuscleFinger-v0", pretrained=False, **SMALL, **kw),
        lambda **kw: make_jose_vector_env(
            "JoSE-MuscleFinger-v0", 1, pretrained=False, **SMALL, **kw
        ),
    ],
    ids=["wrapper", "gymnasium.make", "vector"],
)
def test_a_misspelt_setting_names_the_nearest(make):
    # the wrappers name a manifold setting; gymnasium.make any keyword of the id
    expected = r"unknown .*'lerning_starts' .*\(did you mean 'learning_starts'\?\)"
    with pytest.raises(TypeError, match=expected):
        make(lerning_starts=5)


def test_config_and_keywords_combine_and_reach_every_layer():
    base = ManifoldConfig(rank=2, learn=False, thompson="off", **SMALL, seed=1)
    env = JoSEActionWrapper(MuscleFingerReachEnv(), base, latent_scale=2.0)
    assert env.config == base.replace(latent_scale=2.0)
    assert env.manifold.online.learn is False and env.thompson == "off"
    assert env.manifold.action_map.latent_scale == 2.0
    with pytest.raises(TypeError, match="config must be a ManifoldConfig"):
        JoSEActionWrapper(MuscleFingerReachEnv(), {"rank": 2})


def test_gymnasium_make_records_a_rebuildable_spec():
    env = gym.make(
        "JoSE-MuscleFinger-v0", pretrained=False, learn=False, thompson="off", seed=3, **SMALL
    )
    again = gym.make(env.spec)
    assert again.get_wrapper_attr("config") == env.get_wrapper_attr("config")
    assert env.get_wrapper_attr("config").rank == 3  # the id's own rank


def test_vector_env_takes_the_latent_ids_rank():
    envs = make_jose_vector_env("JoSE-MuscleFinger-v0", 2, pretrained=False, **SMALL)
    assert isinstance(envs, JoSEVectorActionWrapper)
    assert envs.config.rank == 3 and envs.single_action_space.shape == (3,)
    envs.reset(seed=0)
    _, _, _, _, info = envs.step(np.zeros((2, 3), np.float32))
    assert info["jose"]["muscle_action"].shape == (2, 7)
    envs.close()
