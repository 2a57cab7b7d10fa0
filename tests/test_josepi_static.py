"""JoSEPi's static control: one fixed basis at every state, and the script that makes it."""

from __future__ import annotations

import contextlib
import io
import json
import shutil

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3.common.vec_env import DummyVecEnv

import jose_gym  # noqa: F401  (registers the ids)
from jose_gym.agents import JoSEPi, PhysicsStateObservation
from jose_gym.baselines.static_subspace import mean_subspace_basis
from jose_gym.cli import main
from jose_gym.math.grassmann import projection
from jose_gym.pretrained import pretrained_path

pytestmark = pytest.mark.usefixtures("one_torch_thread")

SMALL = {
    "rank": 3,
    "learning_starts": 64,
    "batch_size": 32,
    "policy_kwargs": {"net_arch": [32, 32]},
    "dynamics_hidden_sizes": (32, 32),
    "seed": 0,
}


def unit_columns(matrix: np.ndarray) -> np.ndarray:
    return matrix / np.linalg.norm(matrix, axis=0)


def finger_basis(k: int = 2, seed: int = 0) -> np.ndarray:
    """A unit-column, non-orthogonal (m=7, k) basis: the kind of the paper's precoder."""
    return unit_columns(np.random.default_rng(seed).normal(size=(7, k)))


def finger_env() -> DummyVecEnv:
    return DummyVecEnv([lambda: PhysicsStateObservation(gym.make("JoSE-MuscleFinger-Muscles-v0"))])


def static_agent(basis: np.ndarray, **overrides) -> JoSEPi:
    return JoSEPi(finger_env(), static_precoder=basis, learn_dynamics=False, **SMALL, **overrides)


def unit_command(env: DummyVecEnv, action: np.ndarray) -> np.ndarray:
    """The policy's squashed command in ``(-1, 1)^m``, from the env's action bounds."""
    low, high = env.action_space.low, env.action_space.high
    return 2 * (action - low) / (high - low) - 1


def test_the_agent_acts_in_the_span_of_its_basis_at_every_state_and_never_trains_the_model():
    basis = finger_basis()
    agent = static_agent(basis)
    before = [p.detach().clone() for p in agent.policy.dynamics.parameters()]
    agent.learn(agent.learning_starts + 64)  # SAC updates on the fixed basis
    assert agent.latent_dim == 2 and agent.target_entropy == -2.0
    assert agent.dynamics_updates == 0
    assert all(
        torch.equal(a, b) for a, b in zip(before, agent.policy.dynamics.parameters(), strict=True)
    )
    env = agent.get_env()
    obs = env.reset()
    pinv = np.linalg.pinv(basis)
    for step in range(20):  # deterministic and stochastic acting, at different states
        action, _ = agent.predict(obs, deterministic=step % 2 == 0)
        pre = np.arctanh(np.clip(unit_command(env, action[0]), -1 + 1e-7, 1 - 1e-7))
        np.testing.assert_allclose(pre, basis @ (pinv @ pre), atol=1e-4)
        obs, *_ = env.step(action)
    batch = agent.replay_buffer.sample(16).observations  # the update's precoder too
    theta = agent.actor.precoder(batch, stochastic=True)
    np.testing.assert_allclose(theta.numpy(), np.broadcast_to(basis, (16, 7, 2)), atol=1e-7)


def test_the_state_dependent_agent_does_not_act_in_one_fixed_span():
    """The check above can fail: the model's own theta(s) moves between states."""
    agent = JoSEPi(finger_env(), **SMALL)
    agent.learn(agent.learning_starts + 8)
    batch = agent.replay_buffer.sample(16).observations
    theta = agent.actor.precoder(batch, stochastic=False).double()
    spans = projection(torch.linalg.qr(theta).Q)
    assert float((spans - spans[0]).abs().max()) > 1e-3


def test_save_and_load_keep_the_static_basis(tmp_path):
    basis = finger_basis(3, seed=1)
    agent = static_agent(basis)
    agent.learn(agent.learning_starts + 8)
    obs = agent.get_env().reset()
    action, _ = agent.predict(obs, deterministic=True)
    agent.save(tmp_path / "agent.zip")
    loaded = JoSEPi.load(tmp_path / "agent.zip", env=finger_env())
    np.testing.assert_allclose(loaded.policy.static_basis.numpy(), basis, atol=1e-7)
    np.testing.assert_allclose(loaded.predict(obs, deterministic=True)[0], action, atol=1e-6)


def test_a_static_basis_is_read_from_a_npy_file(tmp_path):
    basis = finger_basis()
    np.save(tmp_path / "basis.npy", basis)
    agent = static_agent(str(tmp_path / "basis.npy"))
    np.testing.assert_allclose(agent.policy.static_basis.numpy(), basis, atol=1e-7)


@pytest.mark.parametrize(
    ("basis", "message"),
    [
        (np.ones(7), r"\(m, k\) basis"),
        (2 * finger_basis(), "unit norm"),
        (np.full((7, 2), np.nan), "finite"),
        (unit_columns(np.ones((7, 2))), "linearly dependent"),
        (unit_columns(finger_basis()[:5]), "5 rows but this env has 7 muscles"),
    ],
)
def test_a_bad_static_basis_is_refused_with_the_fix(basis, message):
    with pytest.raises(ValueError, match=message):
        static_agent(basis)


def test_a_static_basis_with_a_learning_model_or_an_unreadable_file_is_refused(tmp_path):
    with pytest.raises(ValueError, match="learn_dynamics=False"):
        JoSEPi(finger_env(), static_precoder=finger_basis(), **SMALL)
    (tmp_path / "basis.npy").write_text("not an array")
    with pytest.raises(ValueError, match=r"not a readable \.npy array"):
        static_agent(str(tmp_path / "basis.npy"))


@pytest.fixture(scope="module")
def script(benchmark_script):
    return benchmark_script("josepi_static_precoder")


def test_the_static_precoder_of_identical_precoders_is_that_precoder(script):
    basis = finger_basis(3)
    made = script.static_precoder(np.broadcast_to(basis, (5, 7, 3)).copy())
    np.testing.assert_allclose(made, basis, atol=1e-10)


def test_the_static_precoder_spans_the_frechet_mean_with_unit_columns(script):
    rng = np.random.default_rng(2)
    centre = rng.normal(size=(9, 3))
    precoders = np.stack([unit_columns(centre + 0.3 * rng.normal(size=(9, 3))) for _ in range(40)])
    made = script.static_precoder(precoders)
    np.testing.assert_allclose(np.linalg.norm(made, axis=0), 1.0, atol=1e-12)
    mean = mean_subspace_basis(precoders)
    np.testing.assert_allclose(made @ np.linalg.pinv(made), mean @ mean.T, atol=1e-10)
    # its columns follow the precoders' own (mean) columns, not an arbitrary basis of the span
    cosines = np.sum(made * unit_columns(precoders.mean(axis=0)), axis=0)
    assert cosines.min() > 0.95


def run_cli(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(list(argv))
    return code, out.getvalue(), err.getvalue()


TRAIN = [
    "train", "MuscleFinger", "--algo", "josepi", "--steps", "150", "--learning-starts", "100",
    "--batch-size", "32", "--hidden", "32", "--dynamics-hidden", "32", "--eval-freq", "0",
    "--eval-episodes", "1", "--no-progress",
]  # fmt: skip


def test_jose_train_runs_josepi_on_a_static_basis_and_records_it(tmp_path):
    np.save(tmp_path / "basis.npy", finger_basis())
    out = tmp_path / "run"
    code, stdout, stderr = run_cli(
        *TRAIN, "--static-precoder", str(tmp_path / "basis.npy"), "--freeze-dynamics",
        "--out", str(out),
    )  # fmt: skip
    assert code == 0, stdout + stderr
    spec = json.loads((out / "run.json").read_text())
    assert spec["spec"]["agent_kwargs"]["static_precoder"] == str(tmp_path / "basis.npy")
    agent = JoSEPi.load(out / "checkpoint" / "agent.zip")
    np.testing.assert_allclose(agent.policy.static_basis.numpy(), finger_basis(), atol=1e-7)


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--static-precoder", "{basis}"], "add --freeze-dynamics"),
        (["--static-precoder", "{missing}", "--freeze-dynamics"], "no such file"),
        (["--static-precoder", "{basis}", "--algo", "sac"], "a latent env acts on a static"),
    ],
)
def test_jose_train_refuses_a_static_basis_it_cannot_use(tmp_path, extra, message):
    np.save(tmp_path / "basis.npy", finger_basis())
    paths = {"basis": str(tmp_path / "basis.npy"), "missing": str(tmp_path / "none.npy")}
    code, _, stderr = run_cli(
        *TRAIN, *(part.format(**paths) for part in extra), "--out", str(tmp_path / "run")
    )
    assert code != 0 and message in stderr


@pytest.fixture(scope="module")
def finger_run(tmp_path_factory):
    """A tiny trained JoSEPi run on the finger, with its local checkpoint."""
    out = tmp_path_factory.mktemp("finger") / "josepi-s0"
    code, stdout, stderr = run_cli(*TRAIN, "--out", str(out))
    assert code == 0, stdout + stderr
    return out


def test_the_static_precoder_fitted_at_a_run_s_states_takes_every_stride_th_state(
    script, finger_run, tmp_path
):
    fitted = {}
    for stride in (1, 2):
        out = tmp_path / f"basis{stride}.npy"
        code = script.main([
            "--task", "JoSE-MuscleFinger-Muscles-v0",
            "--dynamics", str(pretrained_path("musclefinger_rank3")),
            "--states-of", str(finger_run), "--stride", str(stride), "--out", str(out),
        ])  # fmt: skip
        assert code == 0
        fitted[stride] = json.loads(out.with_suffix(".json").read_text())
        basis = np.load(out)
        np.testing.assert_allclose(np.linalg.norm(basis, axis=0), 1.0, atol=1e-5)
        assert "play" not in fitted[stride]
    one, two = (fitted[s]["agents"]["states_per_run"]["josepi-s0"] for s in (1, 2))
    assert one > 2 and two == one // 2  # the states at steps stride, 2 stride, ...
    assert fitted[2]["states"] == two


def test_the_static_precoder_refuses_a_run_without_its_checkpoint(
    script, finger_run, tmp_path, capsys
):
    shutil.copytree(finger_run, tmp_path / "run", ignore=shutil.ignore_patterns("checkpoint"))
    with pytest.raises(SystemExit):
        script.main([
            "--task", "JoSE-MuscleFinger-Muscles-v0",
            "--dynamics", str(pretrained_path("musclefinger_rank3")),
            "--states-of", str(tmp_path / "run"), "--out", str(tmp_path / "b.npy"),
        ])  # fmt: skip
    assert "--states-of" in capsys.readouterr().err
