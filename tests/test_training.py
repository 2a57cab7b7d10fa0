"""The training workflow: env stacks, episodes, checkpoints, exact resume, baselines."""

from __future__ import annotations

import csv

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3 import SAC

import jose_gym  # noqa: F401
from jose_gym.agents import JoSEPi
from jose_gym.training import checkpoint as ckpt
from jose_gym.training import run as run_module
from jose_gym.training.episodes import (
    EpisodeStatistics,
    FiniteSteps,
    ReplayableEpisodes,
    episode_seed,
)
from jose_gym.training.evaluation import evaluate
from jose_gym.training.factory import (
    SAC_DEFAULTS,
    UnknownTaskError,
    build_agent,
    default_rank,
    make_env,
    make_vec_env,
    resolve_task,
)
from jose_gym.training.run import RunError, RunSpec, load_trained, resume_run, start_run

TINY = {"learning_starts": 100, "batch_size": 32, "policy_kwargs": {"net_arch": [32]}}
TINY_JOSEPI = {
    **TINY,
    "rank": 2,
    "dynamics_hidden_sizes": (32,),
    "dynamics_dropout": (0.5,),
    "dynamics_learning_rate": 1e-3,
}

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def tiny_spec(algo: str, **overrides) -> RunSpec:
    kwargs = dict(TINY_JOSEPI if algo == "josepi" else TINY)
    defaults = dict(
        seed=1,
        total_timesteps=500,
        eval_freq=150,
        eval_episodes=2,
        checkpoint_freq=150,
        agent_kwargs=kwargs,
        play_steps=300,
        n_synergies=3,
        sdsar_steps=20,
    )
    return RunSpec("MuscleFinger", algo, **{**defaults, **overrides})


def test_resolve_task_and_defaults():
    assert resolve_task("PenTwirl") == "JoSE-PenTwirl-Muscles-v0"
    assert resolve_task("JoSE-PenTwirl-v0") == "JoSE-PenTwirl-Muscles-v0"
    assert resolve_task("JoSE-HandReach-Muscles-v0") == "JoSE-HandReach-Muscles-v0"
    with pytest.raises(UnknownTaskError, match=r"PenTwirl.*HandReach"):
        resolve_task("PenTwril")
    assert default_rank("JoSE-MuscleFinger-v0") == 3 and default_rank("Baoding") == 15
    agent = build_agent("sac", make_vec_env("MuscleFinger", "sac", seed=0), seed=0)
    for key in ("learning_rate", "batch_size", "tau", "gamma", "learning_starts"):
        assert getattr(agent, key) == SAC_DEFAULTS[key]
    assert agent.policy.net_arch == [400, 300]
    env = make_vec_env("MuscleFinger", "sac", seed=0)
    assert env.clip_obs == 10.0 and env.norm_obs and not env.norm_reward
    with pytest.raises(ValueError, match="josepi only"):
        build_agent("sac", env, seed=0, rank=3)
    with pytest.raises(ValueError, match="synergies"):
        make_env("MuscleFinger", "sar")
    with pytest.raises(ValueError, match="unknown algorithm"):
        make_env("MuscleFinger", "dqn")


def test_episode_statistics_report_the_fraction_solved():
    class Always(gym.Wrapper):
        def step(self, action):
            obs, _, terminated, truncated, info = self.env.step(action)
            return obs, 1.0, terminated, truncated, {**info, "solved": self.count % 2 == 0}

        def reset(self, **kwargs):
            self.count = 0
            return self.env.reset(**kwargs)

    base = gym.make("JoSE-MuscleFinger-Muscles-v0")
    env = EpisodeStatistics(Always(base), max_episode_steps=200)
    env.reset(seed=0)
    info = {}
    for step in range(100):
        env.env.count = step
        *_, info = env.step(env.action_space.sample())
    assert info["episode"]["l"] == 100 and info["episode"]["r"] == 100.0
    assert info["episode"]["solved"] == pytest.approx(50 / 200)


def test_replayable_episodes_rebuild_the_env_and_reseed_each_episode():
    env = ReplayableEpisodes(gym.make("JoSE-MuscleFinger-Muscles-v0"))
    first, _ = env.reset(seed=5)
    for _ in range(100):
        env.step(env.action_space.sample())
    second, _ = env.reset()
    twin = ReplayableEpisodes(gym.make("JoSE-MuscleFinger-Muscles-v0"))
    assert np.array_equal(twin.reset(seed=5)[0], first)
    assert np.array_equal(twin.restore({"seed": 5, "episode": 1, "actions": []}), second)
    assert episode_seed(5, 1) != episode_seed(5, 0)
    with pytest.raises(RuntimeError, match="seed"):
        ReplayableEpisodes(gym.make("JoSE-MuscleFinger-Muscles-v0")).snapshot()


@pytest.mark.parametrize("algo", ["sac", "josepi"])
def test_a_resumed_run_matches_the_uninterrupted_one(tmp_path, monkeypatch, algo):
    uninterrupted = start_run(tmp_path / "a", tiny_spec(algo), progress=False)

    class Crash(Exception):
        pass

    original = run_module._Session.on_rollout_end

    def crash_after_checkpoint(self, timesteps):
        original(self, timesteps)
        if timesteps == 450:  # mid-episode (100-step episodes): the env must be replayed
            raise Crash

    monkeypatch.setattr(run_module._Session, "on_rollout_end", crash_after_checkpoint)
    with pytest.raises(Crash):
        start_run(tmp_path / "b", tiny_spec(algo), progress=False)
    monkeypatch.setattr(run_module._Session, "on_rollout_end", original)
    resumed = resume_run(tmp_path / "b", progress=False)

    for name in ("episodes.csv", "evaluations.csv"):
        assert (uninterrupted / name).read_text() == (resumed / name).read_text(), name
    cls = JoSEPi if algo == "josepi" else SAC
    a = cls.load(uninterrupted / "checkpoint" / "agent.zip").policy.state_dict()
    b = cls.load(resumed / "checkpoint" / "agent.zip").policy.state_dict()
    assert all(torch.equal(a[key], b[key]) for key in a)
    with open(resumed / "evaluations.csv") as file:
        steps = [int(row["timesteps"]) for row in csv.DictReader(file)]
    assert steps == [150, 300, 450, 500]


def test_checkpoint_writes_are_atomic(tmp_path, monkeypatch):
    run_dir = start_run(tmp_path / "run", tiny_spec("sac", total_timesteps=200), progress=False)
    before = (run_dir / "checkpoint" / "state.pkl").read_bytes()
    agent, _, _ = load_trained(run_dir)

    def broken(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(ckpt, "save_replay", broken)
    with pytest.raises(OSError, match="disk full"):
        ckpt.save_checkpoint(run_dir, agent, {"timesteps": 0})
    assert (run_dir / "checkpoint" / "state.pkl").read_bytes() == before
    assert not list(run_dir.glob(".checkpoint-*"))


def test_run_directory_errors_name_the_problem(tmp_path):
    start_run(tmp_path / "done", tiny_spec("sac", total_timesteps=150), progress=False)
    with pytest.raises(RunError, match="already holds a run"):
        start_run(tmp_path / "done", tiny_spec("sac"), progress=False)
    with pytest.raises(RunError, match=r"not a run directory.*done"):
        resume_run(tmp_path / "missing", progress=False)
    with pytest.raises(RunError, match="rank"):
        start_run(tmp_path / "bad", tiny_spec("josepi", agent_kwargs={"rank": 9}), progress=False)
    assert not (tmp_path / "bad").exists()
    with pytest.raises(RunError, match="unknown algorithm"):
        tiny_spec("dqn")


@pytest.mark.parametrize("algo", ["sar", "sdsar"])
def test_baseline_smoke_runs_train_evaluate_and_reload(tmp_path, algo):
    run_dir = start_run(tmp_path / algo, tiny_spec(algo, total_timesteps=300), progress=False)
    assert (run_dir / "synergies.pkl").is_file()
    agent, spec, env = load_trained(run_dir)
    assert agent.action_space.shape == (3 + 7,)  # synergies + direct muscle actions
    result = evaluate(agent, env, 2, seed=0)
    assert np.isfinite(result.return_mean) and 0.0 <= result.solved_mean <= 1.0
    assert spec.algo == algo


def test_a_non_finite_step_ends_the_episode_and_is_counted():
    class Diverges(gym.Wrapper):
        def step(self, action):
            obs, reward, terminated, truncated, info = self.env.step(action)
            self.steps = getattr(self, "steps", 0) + 1
            if self.steps == 3:
                obs = np.full_like(obs, np.nan)
            return obs, reward, terminated, truncated, info

    env = EpisodeStatistics(FiniteSteps(Diverges(gym.make("JoSE-MuscleFinger-Muscles-v0"))))
    env.reset(seed=0)
    for _ in range(2):
        assert not env.step(env.action_space.sample())[2]
    obs, reward, terminated, _, info = env.step(env.action_space.sample())
    assert terminated and reward == 0.0 and np.isfinite(obs).all() and info["unstable"]
    assert info["episode"]["unstable"] == 1 and env.env.unstable_steps == 1
