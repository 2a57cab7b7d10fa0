"""The latent envs in two real RL libraries besides Stable-Baselines3: skrl and TorchRL.

Each library is installed as a user installs it (the pins of ``requirements/interop.txt``, which
``make test`` installs into .venv, so CI runs these tests) and trains with its own default loop,
set up as its documentation shows, with nothing of ours between it and ``gymnasium.make``:

- skrl: its Gymnasium wrapper (``wrap_env``), SAC under ``SequentialTrainer`` (the models
  written as skrl's examples write them) and its config-driven ``Runner``;
- TorchRL: ``GymWrapper``, ``Collector`` and ``SACTrainer``, and its own vector env
  ``ParallelEnv``.

A short run on ``JoSE-MuscleFinger-v0`` (hundreds of steps) and a few dozen steps on
``JoSE-PenTwirl-v0`` with the shipped manifold (``pretrained=True``, fine-tuned with
``learn=True`` so that the online learner runs on a MyoHand body too) check the issue's items:

(a) both libraries step the env inside ``torch.no_grad()``: the online learner still trains
    (its update count grows on steps taken without autograd; neither steps inside
    ``torch.inference_mode()``, which tests/test_user_defaults.py covers);
(b) vector envs: skrl on Gymnasium's ``AsyncVectorEnv`` (default start method, fork) and on
    :func:`jose_gym.wrappers.vector.make_jose_vector_env`; TorchRL's ``ParallelEnv`` with spawn
    (what ``import torchrl`` makes the process-wide start method) and with fork; and Gymnasium's
    ``AsyncVectorEnv`` after ``import torchrl``, when it spawns;
(c) every ``info["jose"]`` of every step, from the first, holds the documented keys, each of its
    documented type and finite; stacked by Gymnasium's vector env into int and float arrays, and
    into typed tensors in TorchRL's replay buffer;
(d) the action space each library builds its policy for is the latent Box, as is
    ``env.unwrapped.action_space`` (a latent id's env is a latent task in its own right,
    :class:`jose_gym.envs.latent.LatentTaskEnv`; the raw muscles are
    ``env.unwrapped.raw_env.action_space``), and every action it sends has its shape;
(e) observation dtype: skrl casts to float32 as it reads (its ``Runner``'s models cannot be built
    on a float64 space); TorchRL keeps the env's float64 unless ``DoubleToFloat`` is added.

A library that is missing skips its tests, saying how to install it; with ``CI`` set (CI runs
``make test``, which installs them) it fails them instead.
"""

from __future__ import annotations

import ctypes.util
import dataclasses
import importlib
import math
import multiprocessing
import os
import subprocess
import sys
import textwrap
import warnings
from types import ModuleType
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch
from torch import nn

import jose_gym  # noqa: F401  (registers the ids)
from jose_gym.wrappers.vector import make_jose_vector_env

INSTALL = "pip install -r requirements/interop.txt -c requirements/lock.txt, as make test does"
FINGER = {  # a small model learned online from scratch trains within a few hundred steps
    "pretrained": False,
    "seed": 0,
    "hidden_sizes": (32, 32),
    "learning_starts": 50,
    "train_every": 25,
    "gradient_steps": 2,
    "batch_size": 32,
}
PEN = {  # the shipped manifold, fine-tuned within a few dozen steps
    "pretrained": True,
    "learn": True,
    "seed": 0,
    "learning_starts": 16,
    "train_every": 8,
    "gradient_steps": 1,
    "batch_size": 16,
}
COUNTERS = ("fallbacks", "updates", "skipped_updates", "dropped_transitions")
JOSE_KEYS = {"muscle_action", "model_loss", *COUNTERS}
TORCHRL_WARNINGS = pytest.mark.filterwarnings(  # SACTrainer's and TorchRL's announced changes
    "ignore:SACTrainer is an experimental:UserWarning",
    "ignore::FutureWarning",
    "ignore::DeprecationWarning",
)


def _require(name: str) -> ModuleType:
    """Import an interop library: skip where it is missing, but fail under CI."""
    if not os.environ.get("CI"):
        return pytest.importorskip(name, reason=f"{name} is not installed ({INSTALL})")
    try:
        return importlib.import_module(name)
    except ImportError as error:
        pytest.fail(f"CI runs the interop tests, but {name} is missing ({INSTALL}): {error}")


@pytest.fixture(scope="module")
def skrl() -> ModuleType:
    return _require("skrl")


@pytest.fixture(scope="module")
def torchrl() -> ModuleType:
    method = multiprocessing.get_start_method(allow_none=True)
    module = _require("torchrl")
    # `import torchrl` sets the process-wide start method to spawn (torchrl/__init__.py): give
    # the rest of this test process (AsyncVectorEnv, SB3) the platform's default back.
    multiprocessing.set_start_method(method, force=True)
    return module


@dataclasses.dataclass
class Step:
    grad: bool  # torch.is_grad_enabled() in the step
    action: Any  # what the library sent
    info: dict[str, Any]
    done: Any  # terminated or truncated

    @property
    def jose(self) -> dict[str, Any]:
        return self.info["jose"]


def record_steps(env: Any, monkeypatch: pytest.MonkeyPatch) -> list[Step]:
    """Record every step that the library takes on ``env`` (the object it is handed)."""
    steps: list[Step] = []
    step = env.step

    def recording_step(action):
        grad = torch.is_grad_enabled()
        result = step(action)
        steps.append(Step(grad, action, result[-1], np.logical_or(result[2], result[3])))
        return result

    monkeypatch.setattr(env, "step", recording_step)
    return steps


def assert_jose_info(jose: dict[str, Any], muscles: tuple[int, ...], stacked: int = 0) -> None:
    """(c) The documented keys, types and finite values; ``stacked``: a Gymnasium vector env of
    that many sub-envs stacked the values of its sub-envs into arrays."""
    assert {key for key in jose if not key.startswith("_")} == JOSE_KEYS  # "_": Gymnasium's masks
    action = jose["muscle_action"]
    assert isinstance(action, np.ndarray) and action.dtype == np.float32
    assert action.shape == ((stacked,) if stacked else ()) + muscles
    assert np.isfinite(action).all()
    for key in COUNTERS:
        if stacked:
            assert jose[key].dtype == np.int64 and jose[key].shape == (stacked,), key
            assert (jose[key] >= 0).all(), key
        else:
            assert type(jose[key]) is int and jose[key] >= 0, key
    if stacked:
        assert jose["model_loss"].dtype == np.float64 and np.isfinite(jose["model_loss"]).all()
    else:
        assert type(jose["model_loss"]) is float and math.isfinite(jose["model_loss"])


def assert_trained_without_autograd(steps: list[Step]) -> None:
    """(a) The learner's update count grew on a step that the library took without autograd."""
    assert any(not step.grad for step in steps), "the library never stepped without autograd"
    updates = [int(np.max(step.jose["updates"])) for step in steps]
    grown = [now > before for before, now in zip([0, *updates], updates, strict=False)]
    assert any(g and not step.grad for g, step in zip(grown, steps, strict=True)), updates[-1]


def latent_box(k: int) -> gym.spaces.Box:
    return gym.spaces.Box(-1.0, 1.0, (k,), np.float32)


# skrl ---------------------------------------------------------------------------------------


def skrl_sac(env: Any, directory: Any, *, learning_starts: int) -> Any:
    """skrl's SAC on a wrapped env, with the actor and critics of skrl's own SAC examples."""
    from skrl.agents.torch.sac import SAC, SAC_CFG
    from skrl.memories.torch import RandomMemory
    from skrl.models.torch import DeterministicMixin, GaussianMixin, Model

    class Actor(GaussianMixin, Model):
        def __init__(self, observation_space, action_space, device):
            Model.__init__(
                self, observation_space=observation_space, action_space=action_space, device=device
            )
            GaussianMixin.__init__(self, clip_actions=False)
            self.net = nn.Sequential(
                nn.Linear(self.num_observations, 64), nn.ReLU(), nn.Linear(64, self.num_actions)
            )
            self.log_std_parameter = nn.Parameter(torch.zeros(self.num_actions))

        def compute(self, inputs, role):
            return self.net(inputs["observations"]), {"log_std": self.log_std_parameter}

    class Critic(DeterministicMixin, Model):
        def __init__(self, observation_space, action_space, device):
            Model.__init__(
                self, observation_space=observation_space, action_space=action_space, device=device
            )
            DeterministicMixin.__init__(self)
            inputs = self.num_observations + self.num_actions
            self.net = nn.Sequential(nn.Linear(inputs, 64), nn.ReLU(), nn.Linear(64, 1))

        def compute(self, inputs, role):
            both = torch.cat([inputs["observations"], inputs["taken_actions"]], dim=1)
            return self.net(both), {}

    spaces = {"observation_space": env.observation_space, "action_space": env.action_space}
    models = {"policy": Actor(**spaces, device=env.device)}
    for role in ("critic_1", "critic_2", "target_critic_1", "target_critic_2"):
        models[role] = Critic(**spaces, device=env.device)
    cfg = SAC_CFG(batch_size=64, learning_starts=learning_starts, experiment=_skrl_quiet(directory))
    memory = RandomMemory(memory_size=10_000, num_envs=env.num_envs, device=env.device)
    return SAC(models=models, memory=memory, **spaces, device=env.device, cfg=cfg)


def _skrl_quiet(directory: Any) -> dict[str, Any]:
    """skrl's experiment settings with nothing written (no TensorBoard, no checkpoints)."""
    return {"directory": str(directory), "write_interval": 0, "checkpoint_interval": 0}


def _skrl_trainer(timesteps: int) -> dict[str, Any]:
    """``SequentialTrainer`` settings: no render call per step (``headless=False``, skrl's
    default, renders every step: see the rendering test) and no close at interpreter exit."""
    return {
        "timesteps": timesteps,
        "headless": True,
        "disable_progressbar": True,
        "close_environment_at_exit": False,
    }


def skrl_runner_cfg(directory: Any, *, timesteps: int, learning_starts: int) -> dict[str, Any]:
    """A ``Runner`` configuration for SAC, as skrl's YAML files give it."""
    policy = [{"name": "net", "input": "OBSERVATIONS", "layers": [64, 64], "activations": "relu"}]
    critic = [{**policy[0], "input": "concatenate([OBSERVATIONS, ACTIONS])"}]
    critics = ("critic_1", "critic_2", "target_critic_1", "target_critic_2")
    return {
        "seed": 0,
        "models": {
            "separate": True,
            "policy": {"class": "GaussianMixin", "network": policy, "output": "ACTIONS"},
            **{
                r: {"class": "DeterministicMixin", "network": critic, "output": "ONE"}
                for r in critics
            },
        },
        "memory": {"class": "RandomMemory", "memory_size": 10_000},
        "agent": {
            "class": "SAC",
            "batch_size": 16,
            "learning_starts": learning_starts,
            "experiment": _skrl_quiet(directory),
        },
        "trainer": {"class": "SequentialTrainer", **_skrl_trainer(timesteps)},
    }


def test_skrl_sac_trains_on_the_finger(skrl, one_torch_thread, tmp_path, monkeypatch):
    from skrl.envs.wrappers.torch import wrap_env
    from skrl.trainers.torch import SequentialTrainer

    env = gym.make("JoSE-MuscleFinger-v0", **FINGER)
    steps = record_steps(env, monkeypatch)
    wrapped = wrap_env(env, verbose=False)  # "auto": skrl picks its Gymnasium wrapper
    assert type(wrapped).__name__ == "GymnasiumWrapper"
    agent = skrl_sac(wrapped, tmp_path, learning_starts=100)
    SequentialTrainer(env=wrapped, agents=agent, cfg=_skrl_trainer(600)).train()

    assert len(steps) == 600
    # (d) skrl's Gymnasium wrapper reads env.action_space; env.unwrapped's is the same box
    assert wrapped.action_space == agent.action_space == latent_box(3)
    assert agent.policy.num_actions == 3 and env.unwrapped.action_space == latent_box(3)
    assert env.unwrapped.raw_env.action_space.shape == (7,)
    assert all(np.shape(step.action) == (3,) for step in steps)
    assert_trained_without_autograd(steps)  # (a)
    for step in steps:  # (c)
        assert_jose_info(step.jose, (7,))
    # (e) float64 observations, stored and fed to the networks as float32
    assert env.observation_space.dtype == np.float64
    assert agent.memory.get_tensor_by_name("observations").dtype == torch.float32


def test_skrl_runner_trains_on_pen_twirl(skrl, one_torch_thread, tmp_path, monkeypatch):
    from skrl.envs.wrappers.torch import wrap_env
    from skrl.utils.runner.torch import Runner

    env = gym.make("JoSE-PenTwirl-v0", **PEN)
    steps = record_steps(env, monkeypatch)
    cfg = skrl_runner_cfg(tmp_path, timesteps=48, learning_starts=16)
    runner = Runner(wrap_env(env, verbose=False), cfg)
    runner.run()

    assert len(steps) == 48
    assert runner.agent.action_space == latent_box(15)  # (d)
    assert env.unwrapped.raw_env.action_space.shape == (39,)
    assert all(np.shape(step.action) == (15,) for step in steps)
    assert_trained_without_autograd(steps)  # (a)
    for step in steps:  # (c)
        assert_jose_info(step.jose, (39,))
    assert env.observation_space.dtype == np.float32  # (e) MyoHand: float32 throughout


def test_skrl_runner_needs_a_float32_observation_space(skrl, one_torch_thread, tmp_path):
    """(e) The Runner's models (skrl's model instantiators, lazy layers) are first run on a sample
    of the observation space in its own dtype: float64 spaces fail, Gymnasium's own MuJoCo envs
    as well as the finger. Gymnasium's ``DtypeObservation`` is the one-line answer
    (docs/guide/interop.md)."""
    from skrl.envs.wrappers.torch import wrap_env
    from skrl.utils.runner.torch import Runner

    cfg = skrl_runner_cfg(tmp_path, timesteps=1, learning_starts=0)
    for env in (gym.make("JoSE-MuscleFinger-v0", **FINGER), gym.make("InvertedPendulum-v5")):
        assert env.observation_space.dtype == np.float64
        with pytest.raises(RuntimeError, match="dtype"):
            Runner(wrap_env(env, verbose=False), cfg)
    with warnings.catch_warnings():  # that the infinite bounds are cast to float32
        warnings.simplefilter("ignore", UserWarning)
        env = gym.wrappers.DtypeObservation(gym.make("JoSE-MuscleFinger-v0", **FINGER), np.float32)
    Runner(wrap_env(env, verbose=False), cfg).run()


@pytest.mark.parametrize("vector", ["AsyncVectorEnv", "make_jose_vector_env"])
def test_skrl_trains_on_a_vector_env(skrl, vector, tmp_path, monkeypatch):
    """(b) Default torch threads and, on Linux, the default fork start method."""
    from skrl.envs.wrappers.torch import wrap_env
    from skrl.trainers.torch import SequentialTrainer

    if sys.platform == "linux":
        assert multiprocessing.get_start_method(allow_none=True) in (None, "fork")
    if vector == "AsyncVectorEnv":  # a JoSEActionWrapper in each worker process
        envs = gym.make_vec("JoSE-MuscleFinger-v0", 2, vectorization_mode="async", **FINGER)
    else:  # one shared manifold in this process over raw envs in worker processes
        envs = make_jose_vector_env("JoSE-MuscleFinger-v0", 2, vectorization_mode="async", **FINGER)
    try:
        steps = record_steps(envs, monkeypatch)
        wrapped = wrap_env(envs, verbose=False)
        agent = skrl_sac(wrapped, tmp_path, learning_starts=50)
        SequentialTrainer(env=wrapped, agents=agent, cfg=_skrl_trainer(150)).train()
        workers = envs.call("diagnostics") if vector == "AsyncVectorEnv" else None
    finally:
        envs.close()

    assert wrapped.num_envs == 2 and len(steps) == 150
    assert wrapped.action_space == agent.action_space == latent_box(3)  # (d)
    assert all(np.shape(step.action) == (2, 3) for step in steps)
    if vector == "AsyncVectorEnv":  # (a, c) each worker's learner; infos stacked by Gymnasium
        assert all(diagnostics["updates"] > 0 for diagnostics in workers), workers
        done = np.zeros(2, bool)
        for step in steps:
            # A sub-env that ended reset in this step (Gymnasium's next-step autoreset): its info
            # is its reset info, with no "jose" (the wrapper was not stepped); the mask says so.
            assert (step.info.get("_jose", np.zeros(2, bool)) == ~done).all()
            if not done.all():
                assert_jose_info(step.jose, (7,), stacked=2)
            done = step.done
        assert any(step.done.all() for step in steps)  # an autoreset step was among them
    else:  # (a, c) the shared learner trains here, under skrl's no_grad
        assert_trained_without_autograd(steps)
        for step in steps:
            assert_jose_info(step.jose, (2, 7))


_SKRL_RENDERING = textwrap.dedent(
    """
    import tempfile
    import gymnasium as gym, numpy as np, jose_gym
    from skrl.envs.wrappers.torch import wrap_env
    from skrl.utils.runner.torch import Runner

    net = [{"name": "net", "input": "OBSERVATIONS", "layers": [16], "activations": "relu"}]
    critic = [{**net[0], "input": "concatenate([OBSERVATIONS, ACTIONS])"}]
    critics = ("critic_1", "critic_2", "target_critic_1", "target_critic_2")
    cfg = {  # skrl's SequentialTrainer defaults: headless=False renders every step
        "models": {"separate": True,
                   "policy": {"class": "GaussianMixin", "network": net, "output": "ACTIONS"},
                   **{r: {"class": "DeterministicMixin", "network": critic, "output": "ONE"}
                      for r in critics}},
        "memory": {"class": "RandomMemory", "memory_size": 100},
        "agent": {"class": "SAC", "experiment": {"directory": tempfile.mkdtemp(),
                                                 "write_interval": 0, "checkpoint_interval": 0}},
        "trainer": {"class": "SequentialTrainer", "timesteps": 10, "disable_progressbar": True},
    }
    frames, raised = [], []
    for mode in (None, "rgb_array"):
        env = gym.wrappers.DtypeObservation(
            gym.make("JoSE-MuscleFinger-v0", render_mode=mode), np.float32
        )
        render = env.render
        env.render = lambda: frames.append(render())
        try:
            Runner(wrap_env(env, verbose=False), cfg).run()
        except AttributeError as error:  # Gymnasium's MujocoEnv renders in no mode of None
            assert mode is None and "Unexpected mode: None" in str(error), error
            raised.append(mode)
    assert raised == [None] and len(frames) == 10, (raised, len(frames))
    assert all(f.shape == (480, 480, 3) and f.dtype == np.uint8 and f.std() > 0 for f in frames)
    print("rendered", len(frames))
    """
)


def test_skrl_renders_headless_with_egl(skrl):
    """skrl's trainer calls ``env.render()`` every step by default: on a machine without a
    display, an env made with ``render_mode="rgb_array"`` renders there under ``MUJOCO_GL=egl``
    (set before MuJoCo is imported: a fresh interpreter); with no render mode, Gymnasium's MuJoCo
    envs raise, so headless training sets ``headless=True`` (the other tests here)."""
    if ctypes.util.find_library("EGL") is None and not os.environ.get("CI"):
        pytest.skip("no libEGL on this machine (apt-get install libegl1) for MUJOCO_GL=egl")
    run = subprocess.run(
        [sys.executable, "-c", _SKRL_RENDERING],
        env={**os.environ, "MUJOCO_GL": "egl"},
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert run.returncode == 0 and "rendered 10" in run.stdout, run.stderr[-3000:]


# TorchRL ------------------------------------------------------------------------------------


def torchrl_sac(env: Any, *, total_frames: int, frames_per_batch: int, random_frames: int) -> Any:
    """TorchRL's ``SACTrainer`` on ``env``, built as its docstring example builds it."""
    from tensordict.nn import NormalParamExtractor, TensorDictModule
    from torchrl.collectors import Collector
    from torchrl.data import LazyTensorStorage, ReplayBuffer
    from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
    from torchrl.objectives import SACLoss, SoftUpdate
    from torchrl.trainers.algorithms import SACTrainer

    n_actions = env.action_spec.shape[-1]
    body = nn.Sequential(
        MLP(out_features=2 * n_actions, num_cells=[64, 64]), NormalParamExtractor()
    )
    actor = ProbabilisticActor(
        TensorDictModule(body, in_keys=["observation"], out_keys=["loc", "scale"]),
        in_keys=["loc", "scale"],
        spec=env.action_spec,
        distribution_class=TanhNormal,
        return_log_prob=True,
    )
    qvalue = ValueOperator(
        MLP(out_features=1, num_cells=[64, 64]), in_keys=["observation", "action"]
    )
    qvalue(actor(env.reset()))  # the lazy layers' sizes, as TorchRL's examples set them
    loss = SACLoss(actor_network=actor, qvalue_network=qvalue)
    collector = Collector(
        env,
        actor,
        frames_per_batch=frames_per_batch,
        total_frames=total_frames,
        init_random_frames=random_frames,
    )
    return SACTrainer(
        collector=collector,
        total_frames=total_frames,
        frame_skip=1,
        optim_steps_per_batch=4,
        loss_module=loss,
        optimizer=torch.optim.Adam(loss.parameters(), lr=3e-4),
        replay_buffer=ReplayBuffer(storage=LazyTensorStorage(10_000), batch_size=64),
        target_net_updater=SoftUpdate(loss, eps=0.995),
        logger=None,
        save_trainer_file=None,
        progress_bar=False,
        episode_reward_key="episode_reward",  # where RewardSum writes (the default is reward_sum)
    )


def train(trainer: Any) -> Any:
    """Run the trainer (which shuts its collector down); returns everything it stored."""
    try:
        trainer.train()
    finally:
        trainer.collector.shutdown()
    return trainer.replay_buffer[:]


@TORCHRL_WARNINGS
def test_torchrl_sac_trainer_trains_on_the_finger(torchrl, one_torch_thread, monkeypatch):
    from torchrl.envs import Compose, DoubleToFloat, GymWrapper, RewardSum, TransformedEnv
    from torchrl.envs.utils import check_env_specs

    env = gym.make("JoSE-MuscleFinger-v0", **FINGER)
    steps = record_steps(env, monkeypatch)
    base = GymWrapper(env)
    assert base.observation_spec["observation"].dtype == torch.float64  # (e) kept as it is
    wrapped = TransformedEnv(base, Compose(DoubleToFloat(), RewardSum()))
    check_env_specs(wrapped)  # TorchRL's own validation of what reset and step return
    data = train(torchrl_sac(wrapped, total_frames=600, frames_per_batch=50, random_frames=100))

    assert len(steps) >= 600 and 550 <= len(data) <= 600  # the last batch may end the run
    assert data["observation"].dtype == torch.float32  # (e)
    spec = wrapped.action_spec  # (d) from env.action_space (env.unwrapped's is the same)
    assert spec.shape == (3,) and spec.dtype == torch.float32
    assert (spec.space.low == -1).all() and (spec.space.high == 1).all()
    assert env.unwrapped.raw_env.action_space.shape == (7,)
    assert all(np.shape(step.action) == (3,) for step in steps)
    assert_trained_without_autograd(steps)  # (a) the collector steps under no_grad
    for step in steps:  # (c)
        assert_jose_info(step.jose, (7,))


@TORCHRL_WARNINGS
def test_torchrl_sac_trainer_trains_on_pen_twirl(torchrl, one_torch_thread, monkeypatch):
    from torchrl.envs import GymWrapper, RewardSum, TransformedEnv

    env = gym.make("JoSE-PenTwirl-v0", **PEN)
    steps = record_steps(env, monkeypatch)
    wrapped = TransformedEnv(GymWrapper(env), RewardSum())  # float32 already: no DoubleToFloat
    data = train(torchrl_sac(wrapped, total_frames=48, frames_per_batch=16, random_frames=16))

    assert len(steps) == 48 and 32 <= len(data) <= 48
    assert data["observation"].dtype == torch.float32  # (e)
    assert wrapped.action_spec.shape == (15,)  # (d)
    assert env.unwrapped.raw_env.action_space.shape == (39,)
    assert all(np.shape(step.action) == (15,) for step in steps)
    assert_trained_without_autograd(steps)  # (a)
    for step in steps:  # (c)
        assert_jose_info(step.jose, (39,))


COUNTER_DTYPES = {**dict.fromkeys(COUNTERS, torch.int64), "model_loss": torch.float32}


def jose_info_reader() -> Any:
    """A TorchRL info reader that puts ``info["jose"]``'s counters into the tensordicts.

    TorchRL reads no info unless given a reader, and its own (``default_info_dict_reader``,
    ``auto_register_info_dict``) takes only values with a ``dtype``: no nested dict such as
    ``info["jose"]`` (or Gymnasium's own ``info["episode"]``), no Python float.
    """
    from torchrl.data import Composite, Unbounded
    from torchrl.envs.gym_like import BaseInfoDictReader

    class JoseCounters(BaseInfoDictReader):
        def __init__(self) -> None:
            counters = {key: Unbounded((), dtype=dtype) for key, dtype in COUNTER_DTYPES.items()}
            self._spec = Composite({"jose": Composite(counters, shape=())}, shape=())

        def __call__(self, info, tensordict):
            jose = info.get("jose", {})  # none after a reset
            for key, dtype in COUNTER_DTYPES.items():
                tensordict.set(("jose", key), torch.tensor(jose.get(key, 0), dtype=dtype))
            return tensordict

        @property
        def info_spec(self):
            return self._spec

    return JoseCounters()


def torchrl_finger() -> Any:
    """The finger as a TorchRL env with the counters read, made in each ``ParallelEnv`` worker
    (a module-level function: a spawned worker imports it by name)."""
    from torchrl.envs import Compose, DoubleToFloat, GymWrapper, RewardSum, TransformedEnv

    fast = {**FINGER, "learning_starts": 20, "train_every": 10, "gradient_steps": 1}
    env = GymWrapper(gym.make("JoSE-MuscleFinger-v0", **fast))
    env.set_info_dict_reader(jose_info_reader())
    return TransformedEnv(env, Compose(DoubleToFloat(), RewardSum()))


@TORCHRL_WARNINGS
@pytest.mark.parametrize("start_method", ["spawn", "fork"])
def test_torchrl_sac_trainer_on_a_parallel_env(torchrl, start_method, one_torch_thread):
    """(b) TorchRL's own vector env: each sub-env, with its learner, in a worker process.

    Spawn is what a TorchRL user gets (``import torchrl`` makes it the process-wide start method;
    the last test here checks that); named here, since this test process has its own back."""
    from torchrl.envs import EnvCreator, ParallelEnv

    envs = ParallelEnv(2, EnvCreator(torchrl_finger), mp_start_method=start_method)
    trainer = torchrl_sac(envs, total_frames=240, frames_per_batch=60, random_frames=60)
    kind = f"{start_method.capitalize()}Process"  # the workers, started by its reset
    assert kind in {type(child).__name__ for child in multiprocessing.active_children()}
    data = train(trainer)

    assert 180 <= len(data) <= 240 and data["observation"].dtype == torch.float32
    assert envs.action_spec.shape == (2, 3) and data["action"].shape[1:] == (3,)  # (d)
    jose = data["next", "jose"]  # (c) typed tensors in the replay buffer, finite
    assert {key: jose[key].dtype for key in COUNTER_DTYPES} == COUNTER_DTYPES
    assert torch.isfinite(jose["model_loss"]).all() and (jose["skipped_updates"] == 0).all()
    # (a) each worker's learner trained: its first episode (trajectory 0 or 1) saw updates
    first = data["collector", "traj_ids"]
    assert all(jose["updates"][first == worker].max() > 0 for worker in (0, 1))


@TORCHRL_WARNINGS
def test_torchrl_gym_wrapper_refuses_next_step_vector_envs(torchrl):
    """TorchRL's ``GymWrapper`` takes a Gymnasium vector env only with same-step or no
    autoreset; Gymnasium's default and :func:`~jose_gym.wrappers.vector.make_jose_vector_env`
    reset on the next step, so TorchRL users take its ``ParallelEnv`` (docs/guide/interop.md)."""
    from torchrl.envs import GymWrapper

    kwargs = {**FINGER, "vectorization_mode": "sync"}
    for envs in (
        gym.make_vec("JoSE-MuscleFinger-v0", 2, **kwargs),
        make_jose_vector_env("JoSE-MuscleFinger-v0", 2, **kwargs),
    ):
        with pytest.raises((RuntimeError, AttributeError), match=r"auto-?reset"):
            GymWrapper(envs)
        envs.close()


_GYMNASIUM_AFTER_TORCHRL = textwrap.dedent(
    """
    import multiprocessing
    import gymnasium as gym, jose_gym
    import torchrl  # noqa: F401  (sets the process-wide start method to spawn)

    assert multiprocessing.get_start_method() == "spawn", multiprocessing.get_start_method()
    envs = gym.make_vec("JoSE-MuscleFinger-v0", 2, vectorization_mode="async", seed=0,
                        pretrained=False, hidden_sizes=(32, 32), learning_starts=20,
                        train_every=10, batch_size=16)
    envs.reset(seed=0)
    for _ in range(40):
        *_, info = envs.step(envs.action_space.sample())
    updates = [diagnostics["updates"] for diagnostics in envs.call("diagnostics")]
    envs.close()
    assert min(updates) > 0 and (info["jose"]["updates"] > 0).all(), updates
    print("updates", updates)
    """
)


def test_gymnasium_async_vector_env_after_import_torchrl(torchrl):
    """(b) After ``import torchrl`` Gymnasium's ``AsyncVectorEnv`` spawns its workers, which
    import jose_gym afresh (a fresh interpreter: this one has its start method back)."""
    run = subprocess.run(
        [sys.executable, "-c", _GYMNASIUM_AFTER_TORCHRL],
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert run.returncode == 0 and "updates" in run.stdout, run.stderr[-3000:]


# The convention that lets tianshou's DummyVectorEnv act in the latent space (it builds its
# action space from env.unwrapped.action_space; tests/test_tianshou.py trains with it in
# .venv-tianshou): a latent id's env is a latent task in its own right.


def test_a_latent_ids_unwrapped_is_the_latent_task_over_the_raw_env():
    from jose_gym.envs.latent import LatentTaskEnv, raw_task_env
    from jose_gym.envs.muscle_finger import MuscleFingerReachEnv

    env = gym.make("JoSE-MuscleFinger-v0", pretrained=True)
    task = env.unwrapped
    assert isinstance(task, LatentTaskEnv) and task.unwrapped is task
    assert task.action_space == env.action_space == latent_box(3)
    raw = task.raw_env
    assert isinstance(raw, MuscleFingerReachEnv) and raw_task_env(env) is raw
    assert raw.action_space.shape == (7,) and raw.unwrapped is raw
    assert task.spec.id == env.spec.id == "JoSE-MuscleFinger-v0"
    assert raw.spec.id == "JoSE-MuscleFinger-Muscles-v0"
    # the raw env's attributes read and write through env.unwrapped as on the raw id
    assert task.model is raw.model and task.data is raw.data and task.dt == raw.dt
    task.frame_skip = raw.frame_skip
    assert "frame_skip" not in vars(task)
    with pytest.raises(AttributeError, match="nor has its raw env MuscleFingerReachEnv"):
        task.no_such_setting  # noqa: B018
    # the JoSE wrapper's, from outside, as from any wrapper
    assert env.get_wrapper_attr("latent_dim") == 3 and env.get_wrapper_attr("raw_env") is raw
    assert raw_task_env(gym.make("JoSE-MuscleFinger-Muscles-v0")).action_space.shape == (7,)


def test_mujoco_access_and_the_analysis_read_the_raw_body_of_a_latent_id():
    from jose_gym.body.mujoco_access import BodyLayout, find_mujoco, physics_state
    from jose_gym.envs.latent import raw_task_env

    env = gym.make("JoSE-MuscleFinger-v0", pretrained=True)
    env.reset(seed=0)
    model, data = find_mujoco(env)
    assert model is env.unwrapped.raw_env.model and data is env.unwrapped.raw_env.data
    layout = BodyLayout.from_env(raw_task_env(env))
    assert (
        layout.action_dim == 7
        and layout.actuator_ids == env.get_wrapper_attr("layout").actuator_ids
    )
    assert np.isfinite(physics_state(model, data, layout.actuator_ids)).all()
    with pytest.raises(ValueError, match="env action has shape"):  # the latent is not muscles
        BodyLayout.from_env(env.unwrapped)


def test_a_latent_task_keeps_gymnasiums_checks_spec_copies_and_static_subspaces():
    import copy
    import pickle

    from gymnasium.utils.env_checker import check_env

    env = gym.make("JoSE-MuscleFinger-v0", pretrained=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # MuJoCo's float64 observations, its render modes
        check_env(env.unwrapped, skip_render_check=True)  # no "different from unwrapped" case
    again = gym.make(env.spec)  # the spec rebuilds it, the wrapper once
    assert again.spec.additional_wrappers == () and again.unwrapped.spec.id == env.spec.id
    assert again.get_wrapper_attr("config") == env.get_wrapper_attr("config")
    env.reset(seed=0)
    for clone in (pickle.loads(pickle.dumps(env)), copy.deepcopy(env)):
        assert clone.unwrapped.action_space == latent_box(3)
        assert clone.unwrapped.data is not env.unwrapped.data
        clone.reset(seed=1)
        assert clone.step(np.zeros(3, np.float32))[-1]["jose"]["muscle_action"].shape == (7,)
    frechet = gym.make("JoSE-PenTwirl-v0", subspace="frechet")
    assert frechet.unwrapped.action_space == latent_box(15)
    assert frechet.unwrapped.raw_env.action_space.shape == (39,)


def test_a_wrapper_put_around_an_env_by_hand_keeps_its_env_as_unwrapped():
    from jose_gym.envs.latent import LatentTaskEnv
    from jose_gym.envs.muscle_finger import MuscleFingerReachEnv
    from jose_gym.wrappers.action import JoSEActionWrapper

    body = MuscleFingerReachEnv()
    wrapped = JoSEActionWrapper(body, rank=2, hidden_sizes=(32, 32), seed=0)
    assert wrapped.unwrapped is body and wrapped.unwrapped.action_space.shape == (7,)
    task = LatentTaskEnv(wrapped)  # the latent ids' convention, for a custom env
    assert task.unwrapped is task and task.unwrapped.action_space == latent_box(2)
    assert task.raw_env is body and task.spec is None
    task.reset(seed=0)
    _, _, _, _, info = task.step(np.zeros(2, np.float32))
    assert info["jose"]["muscle_action"].shape == (7,)
