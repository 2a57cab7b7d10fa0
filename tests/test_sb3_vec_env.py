"""SB3VecEnv: a Gymnasium vector env steps as SB3's own DummyVecEnv over the same sub-envs."""

from __future__ import annotations

import functools

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from gymnasium.wrappers import TimeLimit
from gymnasium.wrappers.vector import RecordEpisodeStatistics
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.vec_env import DummyVecEnv

from jose_gym.envs.latent import pretrained_settings
from jose_gym.envs.registration import pretrained_name, split_latent_id
from jose_gym.wrappers import SB3VecEnv
from jose_gym.wrappers.action import JoSEActionWrapper
from jose_gym.wrappers.vector import JoSEVectorActionWrapper, PhysicsStateInfo, make_jose_vector_env

FINGER = "JoSE-MuscleFinger-v0"
FINGER_RAW = "JoSE-MuscleFinger-Muscles-v0"


def step_both(ours, theirs, actions, *, atol=0.0):
    """Step both VecEnvs through ``actions``; check every output alike. Returns the dones."""
    np.testing.assert_allclose(ours.reset(), theirs.reset(), atol=atol, rtol=0)
    all_dones = []
    for action in actions:
        obs, rewards, dones, infos = ours.step(action)
        their_obs, their_rewards, their_dones, their_infos = theirs.step(action)
        np.testing.assert_allclose(obs, their_obs, atol=atol, rtol=0)
        np.testing.assert_allclose(rewards, their_rewards, atol=atol, rtol=0)
        assert rewards.dtype == their_rewards.dtype == np.float32
        np.testing.assert_array_equal(dones, their_dones)
        assert len(infos) == ours.num_envs
        for info, their_info in zip(infos, their_infos, strict=True):
            assert info["TimeLimit.truncated"] == their_info["TimeLimit.truncated"]
            assert ("terminal_observation" in info) == ("terminal_observation" in their_info)
            if "terminal_observation" in info:
                np.testing.assert_allclose(
                    info["terminal_observation"],
                    their_info["terminal_observation"],
                    atol=atol,
                    rtol=0,
                )
        all_dones.append(dones)
    return np.array(all_dones)


def short_cartpole(limit: int) -> gym.Env:
    return gym.make("CartPole-v1", max_episode_steps=limit)


@pytest.mark.parametrize("mode", list(AutoresetMode))
def test_every_autoreset_mode_steps_as_dummy_vec_env(mode):
    """CartPole falls at various steps and is cut at 25: terminations and truncations, some
    sub-envs ending while the others go on."""
    fns = [functools.partial(short_cartpole, 25)] * 3
    ours = SB3VecEnv(SyncVectorEnv(fns, autoreset_mode=mode))
    theirs = DummyVecEnv(fns)
    assert ours.seed(3) == theirs.seed(3) == [3, 4, 5]
    actions = np.random.default_rng(0).integers(0, 2, (200, 3))
    dones = step_both(ours, theirs, actions)
    partial = dones.any(axis=1) & ~dones.all(axis=1)
    assert partial.sum() > 5  # masked resets of some sub-envs alone
    assert ours.reset_infos == theirs.reset_infos
    ours.close()


def test_raw_finger_next_step_autoreset_matches_dummy_vec_env():
    """Gymnasium's default vector env (next-step autoreset) over the raw MuscleFinger: two
    truncations at 100 steps, exactly the same numbers."""
    fns = [functools.partial(gym.make, FINGER_RAW)] * 2
    ours = SB3VecEnv(gym.make_vec(FINGER_RAW, 2, vectorization_mode="sync"))
    theirs = DummyVecEnv(fns)
    assert ours.seed(0) == theirs.seed(0)
    actions = np.random.default_rng(1).uniform(0, 1, (210, 2, 7)).astype(np.float32)
    dones = step_both(ours, theirs, actions)
    assert dones.sum() == 4 and dones[99].all() and dones[199].all()
    ours.close()


def finger_settings() -> dict:
    raw, defaults = split_latent_id(FINGER)
    return pretrained_settings(raw, pretrained_name(raw), defaults)


def test_batched_jose_path_resets_one_sub_env_alone_as_wrapped_sub_envs_do():
    """The batched JoSE wrapper against a DummyVecEnv of one JoSEActionWrapper per sub-env, on
    the frozen shipped finger manifold; episodes cut at 10 and 15 steps, so that one sub-env
    resets while the other goes on (its next precoder must still see its own state). The
    batched precoder pass agrees with the single one to float rounding, hence the tolerance."""
    settings, limits = finger_settings(), (10, 15)
    batched = JoSEVectorActionWrapper(
        SyncVectorEnv(
            [
                lambda n=n: PhysicsStateInfo(gym.make(FINGER_RAW, max_episode_steps=n))
                for n in limits
            ]
        ),
        **settings,
    )
    ours = SB3VecEnv(batched)
    theirs = DummyVecEnv(
        [
            lambda n=n: JoSEActionWrapper(gym.make(FINGER_RAW, max_episode_steps=n), **settings)
            for n in limits
        ]
    )
    assert ours.seed(0) == theirs.seed(0)
    actions = np.random.default_rng(2).uniform(-1, 1, (40, 2, 3)).astype(np.float32)
    dones = step_both(ours, theirs, actions, atol=1e-5)
    assert dones[9].tolist() == [True, False] and dones[14].tolist() == [False, True]
    assert dones.sum() == 4 + 2  # at 10, 20, 30, 40 and 15, 30
    # the unmasked info["jose"] is split by sub-env: each gets its own muscle action
    _, _, _, infos = ours.step(actions[0])
    _, _, _, their_infos = theirs.step(actions[0])
    for info, their_info in zip(infos, their_infos, strict=True):
        np.testing.assert_allclose(
            info["jose"]["muscle_action"], their_info["jose"]["muscle_action"], atol=1e-5
        )
        assert info["jose"]["updates"] == 0
    ours.close()


def test_a_masked_reset_of_the_jose_wrapper_restarts_those_sub_envs_alone():
    envs = make_jose_vector_env(FINGER, 2, pretrained=True)
    envs.reset(seed=0)
    for _ in range(3):
        obs, *_ = envs.step(envs.action_space.sample())
    going_on = envs.precoder()[1].copy()
    reset_obs, _ = envs.reset(options={"reset_mask": np.array([True, False])})
    np.testing.assert_array_equal(reset_obs[1], obs[1])  # sub-env 1 goes on
    np.testing.assert_array_equal(envs.precoder()[1], going_on)
    assert not np.array_equal(reset_obs[0], obs[0])
    envs.close()


def test_a_jose_vector_wrapper_below_another_wrapper_resets_the_same():
    """The masked reset passes through a Gymnasium vector wrapper to the JoSE wrapper."""
    runs = []
    for wrap in (False, True):
        inner = make_jose_vector_env(
            FINGER, 2, pretrained=True, env_kwargs={"max_episode_steps": 10}
        )
        envs = SB3VecEnv(RecordEpisodeStatistics(inner) if wrap else inner)
        envs.seed(0)
        obs = [envs.reset()]
        rng = np.random.default_rng(0)
        for _ in range(25):
            envs.step_async(rng.uniform(-1, 1, (2, 3)).astype(np.float32))
            obs.append(envs.step_wait()[0])
        runs.append(np.array(obs))
        envs.close()
    np.testing.assert_array_equal(runs[0], runs[1])


def test_ppo_and_sac_learn_through_the_batched_path(one_torch_thread):
    envs = SB3VecEnv(make_jose_vector_env(FINGER, 2, pretrained=True))
    assert envs.action_space.shape == (3,) and envs.observation_space.shape == (19,)
    ppo = PPO("MlpPolicy", envs, n_steps=32, batch_size=32, n_epochs=2, seed=0)
    ppo.learn(128)
    assert ppo.num_timesteps == 128 and ppo._n_updates == 2 * 2
    sac = SAC(
        "MlpPolicy",
        envs,
        learning_starts=100,
        batch_size=32,
        policy_kwargs={"net_arch": [32, 32]},
        seed=0,
    )
    sac.learn(210)  # 105 steps a sub-env: each truncated once, at 100
    assert sac.num_timesteps == 210 and sac._n_updates > 0
    buffer = sac.replay_buffer
    assert buffer.timeouts.sum() == 2 and buffer.dones.sum() == 2  # "TimeLimit.truncated"
    end = int(np.flatnonzero(buffer.timeouts[:, 0])[0])
    # the stored next observation of the last step is the episode's, not the reset one
    assert not np.allclose(buffer.next_observations[end], buffer.observations[end + 1])
    envs.close()


def test_attributes_methods_and_wrappers_reach_the_sub_envs():
    envs = SB3VecEnv(gym.make_vec("CartPole-v1", 3, vectorization_mode="sync"))
    assert envs.get_attr("render_mode") == [None] * 3 and envs.render_mode is None
    envs.set_attr("label", "b", indices=[1])
    assert envs.get_attr("label", indices=1) == ["b"]
    assert envs.env_method("get_wrapper_attr", "label", indices=[1]) == ["b"]
    envs.set_attr("label", "all")
    assert envs.get_attr("label") == ["all"] * 3
    assert envs.env_is_wrapped(TimeLimit) == [True] * 3
    envs.set_options({"low": -0.01, "high": 0.01})
    assert np.abs(envs.reset()).max() <= 0.01
    envs.close()
    # a vector env of its own kind (no sub-envs): its render mode; calls on all sub-envs only
    native = SB3VecEnv(gym.make_vec("CartPole-v1", 2, vectorization_mode="vector_entry_point"))
    assert native.render_mode is None and native.env_is_wrapped(TimeLimit) == [False] * 2
    native.seed(0)
    assert native.reset().shape == (2, 4)
    with pytest.raises(NotImplementedError, match="SyncVectorEnv"):
        native.env_method("reset", indices=[0])
    native.close()
