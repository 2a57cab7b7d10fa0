"""Where the dynamics models train: JoSEPi, ``pretrain_dynamics`` and the wrappers' learner.

The first part runs anywhere: the device resolver, ``device="cpu"`` given explicitly giving
bitwise the default's results (a short wrapper run, a short pretrain, a short JoSEPi learn),
a device this machine lacks failing at construction with the fix in the message, and
checkpoints that record no device. The tests marked ``needs_cuda`` run only on a machine
with a CUDA device; elsewhere they are reported as skipped, with that reason.
"""

from __future__ import annotations

import contextlib
import io
import json
import zipfile

import gymnasium as gym
import numpy as np
import pytest
import torch

import jose_gym  # noqa: F401  (registers the ids)
from jose_gym import JoSEActionWrapper
from jose_gym.agents import STATE_KEY, JoSEPi, josepi_manifold
from jose_gym.cli import main
from jose_gym.dynamics import (
    ControlAffineDynamics,
    TransitionBuffer,
    device_name,
    load_dynamics,
    resolve_device,
    save_dynamics,
)
from jose_gym.dynamics.pretraining import pretrain_dynamics
from jose_gym.envs.muscle_finger import MuscleFingerReachEnv
from jose_gym.manifold import ManifoldConfig, OnlineDynamics
from jose_gym.wrappers.vector import make_jose_vector_env

CUDA = torch.cuda.is_available()
needs_cuda = pytest.mark.skipif(
    not CUDA,
    reason=(
        "needs a CUDA device: torch.cuda.is_available() is False on this machine (torch "
        f"{torch.__version__}); run tests/test_device.py on a GPU machine with a CUDA build"
    ),
)
no_cuda = pytest.mark.skipif(
    CUDA, reason="checks the error on a machine without CUDA; this one has a CUDA device"
)
CUDA_FIX = (
    r"torch.cuda.is_available\(\) is False.*install a CUDA build of torch or pass device='cpu'"
)

SMALL_WRAPPER = {
    "rank": 2,
    "hidden_sizes": (16, 16),
    "dropout": (0.1, 0.1),
    "learning_starts": 20,
    "train_every": 10,
    "gradient_steps": 2,
    "batch_size": 16,
    "seed": 0,
}
SMALL_AGENT = {
    "rank": 2,
    "seed": 0,
    "learning_starts": 40,
    "batch_size": 16,
    "policy_kwargs": {"net_arch": [16, 16]},
    "dynamics_hidden_sizes": (16, 16),
    "dynamics_learning_rate": 1e-3,
}

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture
def finger_agent(finger_josepi):
    """conftest's small finger JoSEPi at this module's smaller sizes: ``finger_agent(**kw)``."""
    return lambda **overrides: finger_josepi(**{**SMALL_AGENT, **overrides})


def wrapper_run(steps: int = 60, **settings) -> tuple[JoSEActionWrapper, list[np.ndarray]]:
    """A short seeded run of the single wrapper; the muscle commands it sent."""
    env = JoSEActionWrapper(MuscleFingerReachEnv(), **{**SMALL_WRAPPER, **settings})
    env.reset(seed=0)
    sent = []
    for _ in range(steps):
        _, _, terminated, truncated, info = env.step(env.action_space.sample())
        sent.append(info["jose"]["muscle_action"])
        if terminated or truncated:
            env.reset()
    return env, sent


def assert_same_state(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for key in a:
        torch.testing.assert_close(a[key].cpu(), b[key].cpu(), rtol=0, atol=0, msg=key)


def tensors_of(optimizer: torch.optim.Optimizer) -> list[torch.Tensor]:
    return [
        value
        for state in optimizer.state.values()
        for name, value in state.items()
        if isinstance(value, torch.Tensor) and name != "step"  # Adam keeps its step on the CPU
    ]


def play_data(n: int = 300, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    generator = torch.Generator().manual_seed(seed)
    states = torch.randn(n, 5, generator=generator)
    actions = torch.rand(n, 6, generator=generator) * 2 - 1
    targets = actions[:, :3] + 0.1 * torch.randn(n, 3, generator=generator)
    return states, actions, targets


PRETRAIN = {"rank": 2, "hidden_sizes": (16,), "dropout": (0.1,), "lr": 3e-3, "updates": 30}


# ----------------------------------------------------------------------------- the resolver


def test_device_names_are_checked_as_names_only():
    assert [device_name(d) for d in ("auto", "CPU", "cpu:0", "cuda", "cuda:3")] == [
        "auto",
        "cpu",
        "cpu",
        "cuda",
        "cuda:3",
    ]
    assert device_name(torch.device("cuda", 1)) == "cuda:1"
    for bad in ("gpu", "cuda:x", "meta", "", "cpu:1"):
        with pytest.raises(ValueError, match="is not a device name; use 'auto', 'cpu'"):
            device_name(bad)
    with pytest.raises(TypeError, match=r"device must be a str or torch\.device"):
        device_name(0)


def test_auto_means_cuda_if_present():
    expected = torch.device("cuda", torch.cuda.current_device()) if CUDA else torch.device("cpu")
    assert resolve_device("auto") == resolve_device() == expected
    assert resolve_device("cpu") == resolve_device(torch.device("cpu")) == torch.device("cpu")


@no_cuda
@pytest.mark.parametrize("name", ["cuda", "cuda:0", "cuda:1"])
def test_cuda_without_cuda_is_one_clear_error(name):
    with pytest.raises(ValueError, match=rf"device '{name}' was asked for but {CUDA_FIX}"):
        resolve_device(name)


# ------------------------------------------------------------------- the wrapper's learner


def test_the_manifold_config_keeps_the_device_as_a_name():
    assert ManifoldConfig().device == "cpu"
    assert ManifoldConfig(device=torch.device("cuda", 0)).device == "cuda:0"  # no GPU needed
    config = ManifoldConfig(device="auto", rank=2)
    assert ManifoldConfig.from_kwargs(config.as_kwargs()) == config
    with pytest.raises(ValueError, match="device 'gpu' is not a device name"):
        ManifoldConfig(device="gpu")


def test_an_explicit_cpu_wrapper_run_is_bitwise_the_default():
    default, sent_default = wrapper_run()
    explicit, sent_cpu = wrapper_run(device="cpu")
    assert explicit.config.device == "cpu" and explicit.manifold.online.device.type == "cpu"
    assert default.manifold.online.updates == explicit.manifold.online.updates > 0
    np.testing.assert_array_equal(np.stack(sent_default), np.stack(sent_cpu))
    assert_same_state(default.dynamics.state_dict(), explicit.dynamics.state_dict())
    assert default.diagnostics() == explicit.diagnostics()
    np.testing.assert_array_equal(default.precoder(), explicit.precoder())


def test_the_vector_wrapper_takes_the_device_too():
    runs = []
    for extra in ({}, {"device": "cpu"}):
        envs = make_jose_vector_env(
            "JoSE-MuscleFinger-v0", 2, pretrained=False, **SMALL_WRAPPER, **extra
        )
        envs.reset(seed=0)
        envs.action_space.seed(0)
        for _ in range(20):
            envs.step(envs.action_space.sample())
        runs.append(envs)
    assert runs[0].manifold.online.updates == runs[1].manifold.online.updates > 0
    assert_same_state(
        runs[0].manifold.dynamics.state_dict(), runs[1].manifold.dynamics.state_dict()
    )
    for envs in runs:
        envs.close()


@no_cuda
def test_a_wrapper_on_a_missing_gpu_fails_when_it_is_built():
    with pytest.raises(ValueError, match=CUDA_FIX):
        JoSEActionWrapper(MuscleFingerReachEnv(), **SMALL_WRAPPER, device="cuda")
    with pytest.raises(ValueError, match=CUDA_FIX):
        gym.make(
            "JoSE-MuscleFinger-v0",
            pretrained=False,
            hidden_sizes=(16,),
            dropout=(0.1,),
            device="cuda",
        )


def test_gymnasium_make_records_the_device_in_a_rebuildable_spec():
    env = gym.make(
        "JoSE-MuscleFinger-v0", pretrained=False, hidden_sizes=(16,), dropout=(0.1,), device="cpu"
    )
    assert env.spec.kwargs["device"] == "cpu"
    assert gym.make(env.spec).get_wrapper_attr("config") == env.get_wrapper_attr("config")


def test_a_wrapper_checkpoint_records_no_device(tmp_path):
    env, _ = wrapper_run(device="cpu")
    path = tmp_path / "online.pt"
    env.save_dynamics(path)
    payload = torch.load(path, weights_only=True)  # no map_location: where they were saved
    assert {t.device.type for t in payload["state_dict"].values()} == {"cpu"}
    assert "device" not in payload["config"] and "device" not in payload["metadata"]
    loaded = load_dynamics(path, map_location="cpu")
    assert_same_state(loaded.state_dict(), env.dynamics.state_dict())


def test_the_online_learner_gathers_rows_and_copies_them_once_a_round():
    model = ControlAffineDynamics(4, 2, 5, rank=2, hidden_sizes=(8,), dropout=(0.1,))
    config = ManifoldConfig(learning_starts=6, train_every=4, gradient_steps=1, batch_size=4)
    online = OnlineDynamics(model, config)
    rng = np.random.default_rng(0)
    rows = [(rng.normal(size=4), rng.uniform(-1, 1, 5), rng.normal(size=2)) for _ in range(7)]
    trained = [online.record(*row) for row in rows]
    assert trained == [False] * 5 + [True, False]  # 6 stored (learning_starts): a round
    assert online.stored == 7 and len(online.buffer) == 6  # the 7th waits for the next copy
    assert online.diagnostics()["transitions"] == 7
    online.flush()
    states, actions, _ = online.buffer.contents()
    np.testing.assert_array_equal(states.numpy(), np.stack([r[0] for r in rows]).astype(np.float32))
    np.testing.assert_array_equal(actions[-1].numpy(), rows[-1][1].astype(np.float32))
    with pytest.raises(ValueError, match=r"sizes \(4, 5, 2\)"):
        online.record(np.zeros(3), np.zeros(5), np.zeros(2))


def test_an_explicit_cpu_buffer_is_the_default():
    buffers = [TransitionBuffer(50, 3, 2, 4), TransitionBuffer(50, 3, 2, 4, device="cpu")]
    for buffer in buffers:
        buffer.add(np.ones((10, 3)), torch.ones(10, 2, dtype=torch.float64), np.zeros((10, 4)))
    draws = [b.sample(8, torch.Generator().manual_seed(1)) for b in buffers]
    for a, b in zip(*draws, strict=True):
        assert torch.equal(a, b) and a.device.type == "cpu"
    assert buffers[1].device == torch.device("cpu")


# -------------------------------------------------------------------------------- pretrain


def test_an_explicit_cpu_pretrain_is_bitwise_the_default():
    data = play_data()
    default = pretrain_dynamics(*data, **PRETRAIN, seed=0)
    explicit = pretrain_dynamics(*data, **PRETRAIN, seed=0, device="cpu")
    assert default.losses == explicit.losses and explicit.device == torch.device("cpu")
    assert_same_state(default.model.state_dict(), explicit.model.state_dict())


@no_cuda
def test_a_pretrain_on_a_missing_gpu_fails_before_any_work():
    with pytest.raises(ValueError, match=CUDA_FIX):
        pretrain_dynamics(*play_data(), **PRETRAIN, seed=0, device="cuda")


FINGER_PRETRAIN = [
    "pretrain",
    "JoSE-MuscleFinger-Muscles-v0",
    "--play-steps",
    "200",
    "--train-steps",
    "20",
    "--hidden",
    "16,16",
    "--rank",
    "2",
    "--no-progress",
]


def test_jose_pretrain_on_cpu_is_the_default_and_records_no_device(tmp_path):
    paths = {}
    for name, extra in (("default", []), ("cpu", ["--device", "cpu"])):
        paths[name] = tmp_path / f"{name}.pt"
        with contextlib.redirect_stdout(io.StringIO()) as text:
            assert main([*FINGER_PRETRAIN, *extra, "--out", str(paths[name])]) == 0
        assert f"on {resolve_device('auto')} in" in text.getvalue()
    payloads = {name: torch.load(path, weights_only=True) for name, path in paths.items()}
    if not CUDA:  # "auto" is the CPU here: the same fit
        assert_same_state(payloads["default"]["state_dict"], payloads["cpu"]["state_dict"])
    for payload in payloads.values():
        assert {t.device.type for t in payload["state_dict"].values()} == {"cpu"}
        assert "device" not in payload["config"]
        recorded = {k: v for k, v in payload["metadata"].items() if k != "command"}
        assert "cuda" not in repr(recorded) and "device" not in recorded


@no_cuda
def test_jose_pretrain_on_a_missing_gpu_is_a_usage_error(capsys):
    assert main([*FINGER_PRETRAIN, "--device", "cuda"]) == 2
    assert "install a CUDA build of torch or pass device='cpu'" in capsys.readouterr().err


# --------------------------------------------------------------------------------- JoSEPi


def test_an_explicit_cpu_josepi_learn_is_bitwise_the_default(finger_agent):
    default = finger_agent().learn(80)  # each constructor seeds the global RNGs
    explicit = finger_agent(device="cpu").learn(80)
    assert explicit.device == torch.device("cpu")
    assert default.dynamics_updates == explicit.dynamics_updates > 0
    assert_same_state(default.policy.state_dict(), explicit.policy.state_dict())
    for a, b in zip(
        tensors_of(default.dynamics_optimizer), tensors_of(explicit.dynamics_optimizer), strict=True
    ):
        assert torch.equal(a, b)


def assert_on_the_agents_device(agent: JoSEPi) -> None:
    """The dynamics model, its Adam state, a replay batch and the precoders: agent.device."""
    device = agent.device
    policy = agent.policy
    for name, tensor in [*policy.named_parameters(), *policy.named_buffers()]:
        assert tensor.device == device, name
    assert {t.device for t in tensors_of(agent.dynamics_optimizer)} == {device}
    assert {t.device for t in tensors_of(agent.critic.optimizer)} == {device}
    batch = agent.replay_buffer.sample(8)
    assert batch.actions.device == device and batch.observations[STATE_KEY].device == device
    theta = agent.actor.precoder(batch.observations, stochastic=True)
    assert theta.device == device
    # the actor counts fallbacks in the policy's own buffer, wherever it lives
    assert agent.actor._fallback_counter is policy.precoder_fallbacks
    assert agent.actor._fallback is policy.fallback_basis
    assert agent.actor._dynamics is policy.dynamics


def test_josepi_keeps_its_tensors_on_its_device_across_save_and_load(tmp_path, finger_agent):
    agent = finger_agent(device="cpu")
    agent.learn(60)
    assert_on_the_agents_device(agent)
    agent.save(tmp_path / "agent.zip")
    with zipfile.ZipFile(tmp_path / "agent.zip") as archive:
        data = json.loads(archive.read("data"))
    assert "device" not in data  # the agent records none (Stable-Baselines3 leaves it out)
    assert data["manifold"]["device"] == "cpu"  # the manifold's, always the CPU for JoSEPi
    env = agent.get_env()
    loaded = JoSEPi.load(tmp_path / "agent.zip", env=env, device="cpu")
    loaded.learn(20, reset_num_timesteps=False)
    assert_on_the_agents_device(loaded)


def test_a_device_move_rebinds_the_actors_fallback_state(finger_agent):
    agent = finger_agent(device="cpu")
    policy = agent.policy.to("meta")  # a move that replaces every buffer, on any machine
    assert agent.actor._fallback_counter is policy.precoder_fallbacks
    assert agent.actor._fallback is policy.fallback_basis
    assert policy.precoder_fallbacks.device.type == "meta"


@no_cuda
def test_josepi_on_a_missing_gpu_fails_when_it_is_built(tmp_path, finger_agent):
    with pytest.raises(ValueError, match=CUDA_FIX):
        finger_agent(device="cuda")
    agent = finger_agent(device="cpu")
    agent.save(tmp_path / "agent.zip")
    with pytest.raises(ValueError, match=CUDA_FIX):
        JoSEPi.load(tmp_path / "agent.zip", device="cuda")


def test_josepi_takes_its_device_not_the_manifolds():
    with pytest.raises(ValueError, match="pass device='auto' to JoSEPi itself"):
        josepi_manifold(device="auto")
    assert josepi_manifold(device="cpu").device == "cpu"


# ------------------------------------------------------------------------- on a GPU machine


@needs_cuda
def test_josepi_learns_on_cuda_and_its_tensors_stay_there(tmp_path, finger_agent):
    agent = finger_agent(device="cuda", learning_starts=100, batch_size=64)
    assert agent.device == torch.device("cuda", torch.cuda.current_device())
    agent.learn(400)
    assert agent.dynamics_updates > 0
    assert_on_the_agents_device(agent)
    agent.save(tmp_path / "agent.zip")
    on_cpu = JoSEPi.load(tmp_path / "agent.zip", device="cpu")  # a CPU machine reads it
    assert_same_state(on_cpu.policy.state_dict(), agent.policy.state_dict())
    again = JoSEPi.load(tmp_path / "agent.zip", env=agent.get_env(), device="cuda")
    again.learn(100, reset_num_timesteps=False)  # what --resume does
    assert_on_the_agents_device(again)
    assert again.dynamics_updates > agent.dynamics_updates


@needs_cuda
def test_a_cuda_pretrain_loads_on_cpu_with_the_same_precoders(tmp_path):
    states, actions, targets = play_data(2000)
    fit = pretrain_dynamics(
        states, actions, targets, **{**PRETRAIN, "updates": 300}, seed=0, device="cuda"
    )
    assert fit.device.type == "cuda" and fit.losses[-1] < fit.losses[0]
    assert {t.device.type for t in fit.model.state_dict().values()} == {"cpu"}
    path = save_dynamics(fit.model, tmp_path / "cuda.pt")
    payload = torch.load(path, weights_only=True)
    assert {t.device.type for t in payload["state_dict"].values()} == {"cpu"}
    on_cpu = load_dynamics(path, map_location="cpu")
    on_gpu = load_dynamics(path, map_location="cuda")
    probe = states[:64]
    torch.testing.assert_close(
        on_gpu.precoder(probe.cuda()).cpu(), on_cpu.precoder(probe), rtol=1e-4, atol=1e-4
    )


@needs_cuda
def test_the_wrapper_trains_online_on_cuda(tmp_path):
    cuda_rng = torch.cuda.get_rng_state()
    env, sent = wrapper_run(steps=120, device="cuda")
    online = env.manifold.online
    assert online.device.type == "cuda" and online.updates > 0
    assert {p.device.type for p in env.dynamics.parameters()} == {"cuda"}
    assert online.buffer.contents()[0].device.type == "cuda"
    assert {t.device.type for t in tensors_of(online.trainer.optimizer)} == {"cuda"}
    assert torch.equal(torch.cuda.get_rng_state(), cuda_rng)  # a round gives the state back
    assert np.isfinite(np.stack(sent)).all()
    # acting reads the CPU snapshot of the trained weights; the checkpoint loads on the CPU
    env.save_dynamics(tmp_path / "online.pt")
    cpu_model = load_dynamics(tmp_path / "online.pt", map_location="cpu")
    assert_same_state(cpu_model.state_dict(), env.dynamics.state_dict())
    state = torch.as_tensor(env._reader.state()[None].astype(np.float32))
    np.testing.assert_allclose(
        online.snapshot(state.numpy()),
        cpu_model.precoder(state).numpy(),
        rtol=1e-4,
        atol=1e-5,
    )
