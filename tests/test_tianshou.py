"""tianshou's default loop on a latent id: ``DummyVectorEnv``, ``Collector`` and SAC.

tianshou's ``DummyVectorEnv`` builds each worker's action space from
``env.unwrapped.action_space`` (its ``SubprocVectorEnv`` from ``env.action_space``), so it acts
in the latent space only because a latent id's env is a latent task in its own right
(:class:`jose_gym.envs.latent.LatentTaskEnv`: its ``unwrapped`` is itself). Before that, its
first ``Collector.collect(random=True)`` stopped on sampling 7 muscles for a 3-d policy.

tianshou 2.0.1 needs pandas<3, so these tests run in their own venv (``make test-tianshou``,
which ``make test`` and CI run; requirements/tianshou.txt). Elsewhere they skip, saying so;
with ``CI`` set a missing tianshou fails them instead.
"""

from __future__ import annotations

import importlib
import os
from types import ModuleType

import gymnasium as gym
import numpy as np
import pytest
import torch

import jose_gym  # noqa: F401  (registers the ids)
from jose_gym.envs.latent import raw_task_env

FINGER = "JoSE-MuscleFinger-v0"
INSTALL = "make test-tianshou builds .venv-tianshou with it and runs these tests"


@pytest.fixture(scope="module")
def tianshou() -> ModuleType:
    if not os.environ.get("CI"):
        return pytest.importorskip("tianshou", reason=f"tianshou is not installed ({INSTALL})")
    try:
        return importlib.import_module("tianshou")
    except ImportError as error:
        pytest.fail(f"CI runs the tianshou tests, but tianshou is missing ({INSTALL}): {error}")


def make_recording_finger(received: list[np.ndarray]) -> gym.Env:
    """The finger on its shipped manifold; ``received`` collects every raw command it gets."""
    env = gym.make(FINGER, pretrained=True)
    raw = raw_task_env(env)
    step = raw.step

    def recording_step(action):
        received.append(np.array(action, copy=True))
        return step(action)

    raw.step = recording_step  # below the JoSE wrapper: what the physics is sent
    return env


def sac(env: gym.Env):
    """tianshou's SAC, set up as its MuJoCo examples set it up (small networks)."""
    from tianshou.algorithm.modelfree.sac import SAC, AutoAlpha, SACPolicy
    from tianshou.algorithm.optim import AdamOptimizerFactory
    from tianshou.utils.net.common import Net
    from tianshou.utils.net.continuous import ContinuousActorProbabilistic, ContinuousCritic

    obs_shape, action_shape = env.observation_space.shape, env.action_space.shape
    actor = ContinuousActorProbabilistic(
        preprocess_net=Net(state_shape=obs_shape, hidden_sizes=(32, 32)),
        action_shape=action_shape,
        unbounded=True,
        conditioned_sigma=True,
    )

    def critic() -> ContinuousCritic:
        net = Net(
            state_shape=obs_shape, action_shape=action_shape, hidden_sizes=(32, 32), concat=True
        )
        return ContinuousCritic(preprocess_net=net)

    policy = SACPolicy(actor=actor, action_space=env.action_space)
    return SAC(
        policy=policy,
        policy_optim=AdamOptimizerFactory(lr=1e-3),
        critic=critic(),
        critic_optim=AdamOptimizerFactory(lr=1e-3),
        critic2=critic(),
        critic2_optim=AdamOptimizerFactory(lr=1e-3),
        alpha=AutoAlpha(-float(np.prod(action_shape)), 0.0, AdamOptimizerFactory(lr=1e-3)),
    )


def test_sac_trains_on_a_latent_id_in_the_default_dummy_vector_env(tianshou, one_torch_thread):
    from tianshou.data import Collector, CollectStats, VectorReplayBuffer
    from tianshou.env import DummyVectorEnv
    from tianshou.trainer import OffPolicyTrainerParams

    received: list[np.ndarray] = []
    envs = DummyVectorEnv([lambda: make_recording_finger(received) for _ in range(2)])
    latent = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
    assert envs.action_space == [latent, latent]  # read from env.unwrapped.action_space
    envs.seed(0)
    torch.manual_seed(0)
    algorithm = sac(gym.make(FINGER, pretrained=True))
    buffer = VectorReplayBuffer(2000, len(envs))
    collector = Collector[CollectStats](algorithm, envs, buffer, exploration_noise=True)
    collector.reset()
    collector.collect(n_step=100, random=True)  # the call that failed on the muscles' box
    actor_before = [p.detach().clone() for p in algorithm.policy.actor.parameters()]

    stats = algorithm.run_training(
        OffPolicyTrainerParams(
            training_collector=collector,
            max_epochs=1,
            epoch_num_steps=300,
            collection_step_num_env_steps=10,
            update_step_num_gradient_steps_per_sample=0.2,
            batch_size=32,
            test_in_training=False,
            show_progress=False,
            verbose=False,
        )
    )

    assert stats.train_step >= 300 and stats.update_step >= 30  # one per 10 env steps
    actor_after = list(algorithm.policy.actor.parameters())
    assert any(not torch.equal(a, b) for a, b in zip(actor_before, actor_after, strict=True))
    actions = buffer.act[: len(buffer)]  # every action tianshou sent: latent-sized, in the box
    assert len(buffer) >= 400 and actions.shape == (len(buffer), 3)
    assert np.all(np.abs(actions) <= 1.0)
    muscles = gym.make("JoSE-MuscleFinger-Muscles-v0").action_space
    assert len(received) >= len(buffer)  # and the physics saw the muscle commands
    assert all(command.shape == (7,) and muscles.contains(command) for command in received)
    envs.close()
