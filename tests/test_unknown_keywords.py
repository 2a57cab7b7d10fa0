"""Unknown keyword arguments are errors that name the nearest valid one (issue 12, item 3).

``gymnasium.make("JoSE-Baoding-v0", pretraind=True)`` and ``frame_skp=3`` were passed on to
MyoSuite, which dropped them without a word; on MuscleFinger, Gymnasium's ``MujocoEnv`` raised a
bare ``TypeError``. Now every registered JoSE id, latent and raw, refuses them before anything is
built (:mod:`jose_gym.envs.keywords`), and so does the wrapper. The ``jose`` command line's
options are tested in tests/test_cli.py.
"""

from __future__ import annotations

import pickle

import gymnasium as gym
import pytest

from jose_gym import JoSEActionWrapper
from jose_gym.envs.keywords import StrictKeywordsMixin, env_keywords
from jose_gym.envs.registration import register_jose_envs

IDS = register_jose_envs()
RAW_IDS = [env_id for env_id in IDS if env_id.endswith("-Muscles-v0")]
LATENT_IDS = [env_id for env_id in IDS if env_id not in RAW_IDS]


def _refused(env_id: str, **kwargs) -> str:
    with pytest.raises(TypeError) as error:
        gym.make(env_id, **kwargs)
    return str(error.value)


@pytest.mark.parametrize(
    ("env_id", "keyword", "nearest"),
    [
        ("JoSE-Baoding-v0", "pretraind", "pretrained"),
        ("JoSE-Baoding-v0", "frame_skp", "frame_skip"),
        ("JoSE-Baoding-v0", "rnak", "rank"),
        ("JoSE-MuscleFinger-v0", "pretraind", "pretrained"),
        ("JoSE-MuscleFinger-v0", "solve_treshold", "solve_threshold"),
        ("JoSE-Baoding-Muscles-v0", "frame_skp", "frame_skip"),
        ("JoSE-Baoding-Muscles-v0", "drop_thr", "drop_th"),
        ("JoSE-MuscleFinger-Muscles-v0", "frame_skp", "frame_skip"),
        ("JoSE-PenTwirl-Muscles-v0", "obs_keyz", "obs_keys"),
        ("JoSE-PenTwirl-Muscles-v0", "model_recipie", "model_recipe"),  # read from **kwargs
        ("JoSE-Reorient8-Muscles-v0", "reward_tpye", "reward_type"),
        ("JoSE-MuscleFinger-v0", "max_episode_step", "max_episode_steps"),  # gymnasium.make's
    ],
)
def test_a_misspelt_keyword_names_the_nearest_valid_one(env_id, keyword, nearest):
    message = _refused(env_id, **{keyword: 3})
    assert f"unknown keyword argument {keyword!r}" in message
    assert f"(did you mean {nearest!r}?)" in message


@pytest.mark.parametrize("env_id", IDS)
def test_every_registered_id_refuses_an_unknown_keyword(env_id):
    message = _refused(env_id, no_such_keyword=1)
    assert "unknown keyword argument 'no_such_keyword'" in message


def test_a_latent_id_names_the_wrapper_and_the_env_keywords_it_takes():
    message = _refused("JoSE-Baoding-v0", frame_skp=3)
    assert message.startswith("unknown keyword argument 'frame_skp' for JoSE-Baoding-v0 ")
    assert "the JoSE wrapper's settings and JoSE-Baoding-Muscles-v0's keywords" in message
    for name in ("rank", "learn", "frame_skip", "drop_th", "model_recipe"):
        assert f" {name}," in message or message.endswith(f" {name}")


def test_valid_keywords_still_reach_the_env_and_the_wrapper():
    env = gym.make("JoSE-MuscleFinger-v0", ctrl_cost_weight=0.2, solve_threshold=0.01, rank=2)
    assert env.unwrapped.ctrl_cost_weight == 0.2 and env.unwrapped.solve_threshold == 0.01
    assert env.action_space.shape == (2,)
    env.close()
    raw = gym.make("JoSE-Baoding-Muscles-v0", frame_skip=5, render_mode="rgb_array")
    assert raw.unwrapped.frame_skip == 5 and raw.unwrapped.render_mode == "rgb_array"
    raw.close()
    pretrained = gym.make("JoSE-PenTwirl-v0", pretrained=True)
    assert pretrained.action_space.shape == (15,)
    pretrained.close()


def test_myosuite_keywords_read_from_kwargs_are_accepted():
    """MyoSuite 3's envs read a few names out of ``**kwargs``: they are valid keywords."""
    from jose_gym.envs.myohand import JoSEPenTwirlEnv, JoSEReorient8Env
    from jose_gym.envs.myohand_basic import JoSEHandReachEnv

    assert {"render_mode", "model_recipe", "obs_keys"} <= env_keywords(JoSEPenTwirlEnv)
    assert {"model_recipe", "obs_keys", "reward_type"} <= env_keywords(JoSEReorient8Env)
    assert "edit_fn" in env_keywords(JoSEHandReachEnv)


def test_the_wrapper_refuses_a_misspelt_setting():
    env = gym.make("JoSE-MuscleFinger-Muscles-v0")
    with pytest.raises(
        TypeError, match=r"unknown JoSE manifold setting 'rnak' \(did you mean 'rank'\?\)"
    ):
        JoSEActionWrapper(env, rnak=3)
    env.close()


def test_a_strict_env_still_pickles():
    from jose_gym.envs.muscle_finger import MuscleFingerReachEnv

    env = MuscleFingerReachEnv(solve_threshold=0.02)
    copy = pickle.loads(pickle.dumps(env))
    assert isinstance(copy, MuscleFingerReachEnv) and copy.solve_threshold == 0.02
    env.close()
    copy.close()


def test_a_class_whose_keywords_cannot_be_read_is_not_checked():
    def anything(**kwargs):
        return kwargs

    assert env_keywords(anything) is None

    class Free(StrictKeywordsMixin):
        pass

    # an __init__ taking **kwargs whose source inspect cannot find (so what it reads is unknown)
    Free.__init__ = eval("lambda self, **kwargs: setattr(self, 'kwargs', kwargs)")
    assert env_keywords(Free) is None
    assert Free(whatever=1).kwargs == {"whatever": 1}
