"""Latent envs under the defaults a user has: any autograd context, default torch threads, fork.

RL libraries step envs inside ``torch.no_grad()`` or ``torch.inference_mode()``, and
Gymnasium's ``AsyncVectorEnv`` forks its workers by default. The fork tests run in a fresh
interpreter with torch's default thread count (never the suite's one-thread fixture) and a
time limit, so a deadlock fails the test instead of hanging the suite.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap

import gymnasium as gym
import numpy as np
import pytest
import torch

import jose_gym  # noqa: F401  (registers the ids)

FAST_LEARNING = {  # a small model learned online from scratch
    "pretrained": False,
    "hidden_sizes": (32, 32),
    "learning_starts": 20,
    "train_every": 10,
    "gradient_steps": 2,
    "batch_size": 16,
}
CONTEXTS = {"no_grad": torch.no_grad, "inference_mode": torch.inference_mode}


def _run_online(env: gym.Env, steps: int) -> dict:
    env.reset(seed=0)
    info: dict = {}
    for _ in range(steps):
        *_, info = env.step(env.action_space.sample())
    return info["jose"]


@pytest.mark.parametrize("context", CONTEXTS)
def test_online_learning_inside_an_autograd_free_context(context):
    with CONTEXTS[context]():
        env = gym.make("JoSE-MuscleFinger-v0", seed=0, **FAST_LEARNING)
        info = _run_online(env, 60)
        # the caller's context is back after every step that trained
        assert not torch.is_grad_enabled()
        assert torch.is_inference_mode_enabled() == (context == "inference_mode")
    assert info["updates"] == 2 * 5 and info["skipped_updates"] == 0
    assert np.isfinite(info["model_loss"])


@pytest.mark.parametrize("context", CONTEXTS)
def test_env_built_in_an_autograd_free_context_trains_outside_it(context):
    with CONTEXTS[context]():
        env = gym.make("JoSE-MuscleFinger-v0", seed=0, **FAST_LEARNING)
    model = env.get_wrapper_attr("dynamics")
    before = [p.detach().clone() for p in model.parameters()]
    info = _run_online(env, 60)
    assert info["updates"] == 10 and np.isfinite(info["model_loss"])
    assert not any(p.is_inference() for p in model.parameters())
    assert any(not torch.equal(a, b) for a, b in zip(before, model.parameters(), strict=True))


def test_the_same_run_in_and_out_of_no_grad():
    runs = []
    for context in (torch.enable_grad, torch.no_grad):
        with context():
            env = gym.make("JoSE-MuscleFinger-v0", seed=3, **FAST_LEARNING)
            env.action_space.seed(3)
            runs.append(_run_online(env, 40)["model_loss"])
    assert runs[0] == runs[1]


_FORKED_VECTOR_ENV = textwrap.dedent(
    """
    import gymnasium as gym, torch, jose_gym
    if torch.get_num_threads() < 2:
        raise SystemExit("one thread: nothing to deadlock")  # one core
    torch.randn(1500, 1500) @ torch.randn(1500, 1500)  # the parent's pool has run
    kwargs = dict(pretrained=False, hidden_sizes=(32, 32), learning_starts=20, train_every=10,
                  batch_size=16)
    if "{how}" == "AsyncVectorEnv":
        envs = gym.vector.AsyncVectorEnv(
            [lambda: gym.make("JoSE-MuscleFinger-v0", **kwargs)] * 2)
    else:
        envs = gym.make_vec("JoSE-MuscleFinger-v0", 2, vectorization_mode="async", **kwargs)
    envs.reset(seed=0)
    for _ in range(40):  # past the first online updates in each worker
        *_, info = envs.step(envs.action_space.sample())
    envs.close()
    print("updates", info["jose"]["updates"].tolist())
    """
)


@pytest.mark.skipif(sys.platform == "win32", reason="fork is POSIX-only")
@pytest.mark.parametrize("how", ["AsyncVectorEnv", "make_vec"])
def test_async_vector_env_with_the_default_fork_context(how):
    script = _FORKED_VECTOR_ENV.format(how=how)
    try:
        done = subprocess.run(
            [sys.executable, "-c", script], capture_output=True, text=True, timeout=120
        )
    except subprocess.TimeoutExpired:
        pytest.fail(f"{how} with the fork context hung (torch thread pool forked into workers)")
    if "nothing to deadlock" in done.stderr:
        pytest.skip("one core: torch's default pool has one thread, no deadlock to test")
    assert done.returncode == 0, done.stderr[-3000:]
    updates = [int(n) for n in done.stdout.split("[")[1].split("]")[0].split(",")]
    assert updates == [30, 30]  # 3 rounds of 10 updates in each worker
