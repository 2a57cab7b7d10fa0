"""The default manifold of the latent ids: the shipped one where one ships (REFERENCE.md §9).

``gymnasium.make("JoSE-<task>-v0")`` acts on the body's shipped manifold, frozen and
deterministic, as ``pretrained=True`` does; ``pretrained=False`` learns a new model online from
scratch; ``dynamics=PATH`` is the user's checkpoint; settings of a new model without
``pretrained=False`` are an error naming that fix. :func:`make_jose_vector_env` follows the
same resolution, and the Adroit ids (no shipped manifold) still learn online.
"""

from __future__ import annotations

import importlib.util
import pickle

import gymnasium as gym
import numpy as np
import pytest
import torch

import jose_gym  # noqa: F401  (registers the ids)
from jose_gym.dynamics import ControlAffineDynamics, load_dynamics, save_dynamics
from jose_gym.envs.latent import (
    NEW_MODEL_SETTINGS,
    ONLINE_LEARNING_SETTINGS,
    resolve_manifold_settings,
    uses_shipped_manifold,
)
from jose_gym.manifold import ManifoldConfig
from jose_gym.pretrained import pretrained_path
from jose_gym.wrappers.vector import make_jose_vector_env

FINGER = "JoSE-MuscleFinger-v0"
FINGER_RAW = "JoSE-MuscleFinger-Muscles-v0"
SHIPPED = "musclefinger_rank3"
SMALL = {"hidden_sizes": (16,), "dropout": (0.1,)}
ROBOTICS = importlib.util.find_spec("gymnasium_robotics") is not None


def _weights(model: ControlAffineDynamics) -> dict[str, torch.Tensor]:
    return {name: value.detach().cpu().float() for name, value in model.state_dict().items()}


def _is_shipped(model: ControlAffineDynamics) -> bool:
    shipped = _weights(load_dynamics(pretrained_path(SHIPPED)))
    ours = _weights(model)
    return ours.keys() == shipped.keys() and all(
        torch.equal(ours[name], shipped[name]) for name in shipped
    )


def _precoder_after_steps(env: gym.Env, steps: int = 3) -> np.ndarray:
    env.reset(seed=0)
    for _ in range(steps):
        env.step(np.full(env.action_space.shape, 0.3, np.float32))
    return env.get_wrapper_attr("precoder")()


def test_the_default_latent_id_acts_on_the_shipped_manifold_frozen_and_deterministic():
    env = gym.make(FINGER)
    config = env.get_wrapper_attr("config")
    assert (config.learn, config.thompson, config.rank) == (False, "off", 3)
    assert _is_shipped(env.get_wrapper_attr("dynamics"))
    assert "pretrained" not in env.spec.kwargs  # nothing recorded beyond the registration
    explicit = gym.make(FINGER, pretrained=True)
    assert explicit.get_wrapper_attr("config") == config
    np.testing.assert_array_equal(_precoder_after_steps(env), _precoder_after_steps(explicit))
    env.reset(seed=0)
    *_, info = env.step(env.action_space.sample())
    assert info["jose"]["updates"] == 0


def test_pretrained_false_learns_a_new_model_online_from_scratch():
    env = gym.make(FINGER, pretrained=False, seed=0, **SMALL)
    config = env.get_wrapper_attr("config")
    assert config.learn is True and config.thompson == "step"
    assert config.hidden_sizes == (16,)
    assert not _is_shipped(env.get_wrapper_attr("dynamics"))
    plain = gym.make(FINGER, pretrained=False, seed=0)  # the ManifoldConfig defaults
    assert plain.get_wrapper_attr("config").hidden_sizes == ManifoldConfig().hidden_sizes


def test_learn_true_fine_tunes_the_shipped_model_with_or_without_pretrained_true():
    for kwargs in ({"learn": True}, {"pretrained": True, "learn": True}):
        env = gym.make(FINGER, train_every=50, learning_starts=10, batch_size=8, **kwargs)
        config = env.get_wrapper_attr("config")
        assert config.learn is True and config.thompson == "off" and config.train_every == 50
        assert _is_shipped(env.get_wrapper_attr("dynamics"))  # before any update


def test_a_dynamics_path_is_the_users_checkpoint_without_pretrained_false(tmp_path):
    torch.manual_seed(0)
    model = ControlAffineDynamics(13, 3, 7, rank=2, hidden_sizes=(8,), dropout=(0.1,))
    path = save_dynamics(model, tmp_path / "finger.pt", metadata={"task": FINGER_RAW})
    env = gym.make(FINGER, dynamics=str(path), rank=2, learn=False)
    ours = env.get_wrapper_attr("dynamics")
    assert not _is_shipped(ours) and ours.rank == 2
    assert env.get_wrapper_attr("config").thompson == "step"  # the ManifoldConfig default
    rebuilt = gym.make(env.spec)
    assert rebuilt.get_wrapper_attr("dynamics").rank == 2
    with pytest.raises(TypeError, match="pretrained=True or dynamics=PATH, not both"):
        gym.make(FINGER, pretrained=True, dynamics=str(path))


@pytest.mark.parametrize(
    "settings",
    [
        {"hidden_sizes": (32, 32)},
        {"dropout": (0.2, 0.2)},
        {"dofs": [0, 1]},
        {"actuators": "all"},
    ],
    ids=lambda settings: next(iter(settings)),
)
@pytest.mark.parametrize("pretrained", [None, True], ids=["default", "pretrained=True"])
def test_new_model_settings_with_the_shipped_manifold_name_the_fix(settings, pretrained):
    kwargs = {} if pretrained is None else {"pretrained": True}
    with pytest.raises(TypeError, match="pass pretrained=False to learn a new model from scratch"):
        gym.make(FINGER, **settings, **kwargs)
    name = next(iter(settings))
    with pytest.raises(TypeError, match=name):
        make_jose_vector_env(FINGER, 1, **settings, **kwargs)


def test_online_settings_with_the_frozen_default_name_both_fixes():
    with pytest.raises(TypeError, match=r"pass learn=True to fine-tune .* pretrained=False"):
        gym.make(FINGER, train_every=10)
    with pytest.raises(TypeError, match="lr"):
        make_jose_vector_env(FINGER, 1, lr=1e-4)
    frozen = gym.make(FINGER, learn=False, lr=1e-4)  # said explicitly: frozen on purpose
    assert frozen.get_wrapper_attr("config").learn is False


def test_the_settings_that_work_with_the_shipped_model_still_do():
    for rank in (1, 2, None, "auto"):
        env = gym.make(FINGER, rank=rank)
        assert _is_shipped(env.get_wrapper_attr("dynamics"))
        assert env.action_space.shape[0] == (
            3 if rank is None else env.get_wrapper_attr("latent_dim")
        )
    env = gym.make(
        FINGER, seed=3, thompson="step", basis="rows", latent_scale=1.5, precoder_every=4
    )
    config = env.get_wrapper_attr("config")
    assert (config.thompson, config.basis, config.precoder_every) == ("step", "rows", 4)
    assert config.learn is False and config.seed == 3
    with pytest.raises(ValueError, match="rank=4 must be at most 3"):
        gym.make(FINGER, rank=4)


def test_resolution_is_one_function_for_both_paths():
    shipped = resolve_manifold_settings(FINGER_RAW, SHIPPED, None, {"rank": 2})
    assert shipped["dynamics"].endswith(f"{SHIPPED}.pt") and shipped["learn"] is False
    assert resolve_manifold_settings(FINGER_RAW, SHIPPED, False, SMALL) == SMALL
    assert resolve_manifold_settings(FINGER_RAW, None, None, SMALL) == SMALL  # none ships
    assert uses_shipped_manifold(None, SHIPPED, {"dynamics": "x.pt"}) is False
    assert set(NEW_MODEL_SETTINGS) | set(ONLINE_LEARNING_SETTINGS) <= set(ManifoldConfig.names())
    with pytest.raises(TypeError, match="pretrained must be True, False or None"):
        gym.make(FINGER, pretrained="yes")


def test_the_default_env_rebuilds_from_its_spec_and_pickles():
    env = gym.make(FINGER, rank=2)
    rebuilt = gym.make(env.spec)
    assert rebuilt.get_wrapper_attr("config") == env.get_wrapper_attr("config")
    np.testing.assert_array_equal(_precoder_after_steps(rebuilt), _precoder_after_steps(env))
    copy = pickle.loads(pickle.dumps(env))
    assert copy.get_wrapper_attr("config") == env.get_wrapper_attr("config")
    np.testing.assert_array_equal(_precoder_after_steps(copy), _precoder_after_steps(env))
    online = gym.make(FINGER, pretrained=False, seed=0, **SMALL)
    assert gym.make(online.spec).get_wrapper_attr("config").learn is True


def test_the_vector_env_follows_the_same_default():
    for env_id in (FINGER, FINGER_RAW):
        envs = make_jose_vector_env(env_id, 2)
        assert (envs.config.learn, envs.config.thompson, envs.config.rank) == (False, "off", 3)
        assert _is_shipped(envs.dynamics)
        envs.close()
    single = gym.make(FINGER)
    envs = make_jose_vector_env(FINGER, 1)
    envs.reset(seed=0)
    single.reset(seed=0)
    np.testing.assert_allclose(envs.precoder()[0], single.get_wrapper_attr("precoder")(), atol=1e-6)
    envs.close()
    online = make_jose_vector_env(FINGER, 2, pretrained=False, seed=0, **SMALL)
    assert online.config.learn is True and not _is_shipped(online.dynamics)
    online.close()


@pytest.mark.skipif(not ROBOTICS, reason="needs gymnasium-robotics (the robotics extra)")
def test_an_adroit_id_without_a_shipped_manifold_still_learns_online():
    env = gym.make("JoSE-AdroitPen-v0", seed=0, **SMALL)
    config = env.get_wrapper_attr("config")
    assert config.learn is True and config.thompson == "step" and config.rank == 23
    envs = make_jose_vector_env("JoSE-AdroitPen-v0", 1, seed=0, **SMALL)
    assert envs.config.learn is True and envs.single_action_space.shape == (23,)
    envs.close()
    with pytest.raises(ValueError, match="no pretrained manifold ships"):
        gym.make("JoSE-AdroitPen-v0", pretrained=True)


def test_a_static_subspace_refuses_pretrained_false():
    with pytest.raises(ValueError, match="drop pretrained=False"):
        gym.make("JoSE-PenTwirl-v0", subspace="frechet", pretrained=False)
