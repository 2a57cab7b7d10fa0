"""``jose train`` with a standard algorithm on a latent id: it learns on the latent env."""

from __future__ import annotations

import csv

import pytest
import torch
from gymnasium import spaces
from stable_baselines3 import PPO, SAC

import jose_gym  # noqa: F401
from jose_gym import JoSEActionWrapper
from jose_gym.envs.muscle_finger import MuscleFingerReachEnv
from jose_gym.experiments import session
from jose_gym.experiments.algorithms import ALGORITHMS, algorithm
from jose_gym.experiments.run import RunError, RunSpec, resume_run, start_run

pytestmark = pytest.mark.usefixtures("one_torch_thread")

LATENT = "JoSE-MuscleFinger-v0"
PPO_TINY = {"n_steps": 64, "batch_size": 32, "n_epochs": 2, "policy_kwargs": {"net_arch": [16]}}
SAC_TINY = {"learning_starts": 50, "batch_size": 16, "policy_kwargs": {"net_arch": [16]}}


@pytest.fixture(scope="module")
def finger_manifold(tmp_path_factory):
    path = tmp_path_factory.mktemp("manifold") / "finger.pt"
    env = JoSEActionWrapper(
        MuscleFingerReachEnv(), rank=3, hidden_sizes=(16,), dropout=(0.1,), seed=0
    )
    env.save_dynamics(path)
    return str(path)


def _spec(algo, manifold, agent_kwargs, **overrides):
    settings = dict(
        seed=2,
        total_timesteps=320,
        eval_freq=100,
        eval_episodes=1,
        checkpoint_freq=100,
        agent_kwargs=agent_kwargs,
        manifold={"dynamics": manifold},
    )
    return RunSpec(LATENT, algo, **{**settings, **overrides})


def test_the_registry_is_the_one_list_of_algorithms():
    assert list(ALGORITHMS) == ["josepi", "sac", "td3", "ppo", "sar", "sdsar", "lattice"]
    assert algorithm("td3").off_policy and not algorithm("ppo").off_policy
    assert "ent_coef" not in algorithm("td3").defaults  # TD3 has none


@pytest.mark.parametrize(
    ("algo", "cls", "kwargs"), [("sac", SAC, SAC_TINY), ("ppo", PPO, PPO_TINY)]
)
def test_a_standard_algorithm_on_a_latent_id_acts_in_the_latent_space(
    tmp_path, finger_manifold, algo, cls, kwargs
):
    spec = _spec(algo, finger_manifold, kwargs, total_timesteps=128)
    assert spec.env_id == LATENT and spec.manifold["learn"] is False
    run_dir = start_run(tmp_path / "run", spec, progress=False)
    agent = cls.load(run_dir / "checkpoint" / "agent.zip")
    assert agent.action_space == spaces.Box(-1.0, 1.0, (3,), "float32")  # the manifold's k


def test_a_resumed_ppo_run_on_a_latent_env_matches_the_uninterrupted_one(
    tmp_path, monkeypatch, finger_manifold
):
    """PPO's checkpoints come at the first rollout end past each 100 steps (128, 256); the
    crash at 256 falls mid-episode, so the latent env must be replayed."""
    uninterrupted = start_run(
        tmp_path / "a", _spec("ppo", finger_manifold, PPO_TINY), progress=False
    )

    class Crash(Exception):
        pass

    original = session.TrainingSession.on_rollout_end

    def crash_after_checkpoint(self, timesteps):
        original(self, timesteps)
        if timesteps == 256:
            raise Crash

    monkeypatch.setattr(session.TrainingSession, "on_rollout_end", crash_after_checkpoint)
    with pytest.raises(Crash):
        start_run(tmp_path / "b", _spec("ppo", finger_manifold, PPO_TINY), progress=False)
    monkeypatch.setattr(session.TrainingSession, "on_rollout_end", original)
    resumed = resume_run(tmp_path / "b", progress=False)
    for name in ("episodes.csv", "evaluations.csv"):
        assert (uninterrupted / name).read_text() == (resumed / name).read_text(), name
    a = PPO.load(uninterrupted / "checkpoint" / "agent.zip").policy.state_dict()
    b = PPO.load(resumed / "checkpoint" / "agent.zip").policy.state_dict()
    assert all(torch.equal(a[key], b[key]) for key in a)
    with open(resumed / "evaluations.csv") as file:
        assert [int(row["timesteps"]) for row in csv.DictReader(file)] == [128, 256, 320]


def test_latent_run_settings_are_checked(finger_manifold):
    tuned = RunSpec(LATENT, "sac", manifold={"dynamics": finger_manifold, "learn": True})
    assert tuned.manifold["learn"] is True  # fine-tuned online, checkpointed with the run
    assert RunSpec(LATENT, "sac", manifold={"dynamics": finger_manifold}).manifold["learn"] is False
    with pytest.raises(RunError, match="manifold settings apply to"):
        RunSpec("MuscleFinger", "sac", manifold={"pretrained": True})
    assert RunSpec(LATENT, "sac").manifold == {"pretrained": True}  # the shipped one by default
    with pytest.raises(RunError, match="pretrained=False learns a manifold online"):
        RunSpec(LATENT, "sac", manifold={"pretrained": False})  # not turned into True
    untrained = {"pretrained": False, "learn": False}  # frozen at its random initialisation
    assert RunSpec(LATENT, "sac", manifold=dict(untrained)).manifold == untrained
    assert RunSpec(LATENT, "josepi").env_id == "JoSE-MuscleFinger-Muscles-v0"  # its own path


def test_a_task_without_a_shipped_manifold_names_the_fix(tmp_path):
    spec = RunSpec("JoSE-AdroitPen-v0", "sac", agent_kwargs=SAC_TINY)  # the Adroit hand: none
    with pytest.raises(RunError, match="no pretrained manifold ships"):
        start_run(tmp_path / "run", spec, progress=False)
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("algo", ["sac", "td3", "ppo"])
def test_the_readme_demo_body_trains_from_the_cli_with_every_standard_algorithm(tmp_path, algo):
    """``jose train JoSE-MuscleFinger-v0 --algo ALGO`` acts on the finger's shipped manifold
    (it failed with "no pretrained manifold ships" before one shipped)."""
    from jose_gym.cli import main
    from jose_gym.experiments.results import load_run

    out = tmp_path / algo
    options = ["--learning-starts", "32", "--batch-size", "16"] if algo != "ppo" else []
    code = main(
        ["train", LATENT, "--algo", algo, "--steps", "64", "--hidden", "16", "--eval-freq", "0",
         "--eval-episodes", "1", "--out", str(out), "--no-progress", *options]
    )  # fmt: skip
    assert code == 0
    record = load_run(out)
    assert record.config["spec"]["manifold"] == {"pretrained": True}
    assert record.config["env_id"] == LATENT and len(record.evaluations) == 1
