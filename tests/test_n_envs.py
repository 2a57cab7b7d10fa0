"""``jose train --n-envs N``: sub-envs in worker processes, exact resume, counts over all envs."""

from __future__ import annotations

import contextlib
import csv
import functools
import io
import json
import os
import pickle
import signal

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO, SAC

import jose_gym  # noqa: F401
from jose_gym.cli import main
from jose_gym.experiments import session
from jose_gym.experiments.factory import build_agent, make_env, make_vec_env
from jose_gym.experiments.parallel import (
    InProcessVecEnv,
    ProcessVecEnv,
    SubEnvError,
    sub_env_seed,
)
from jose_gym.experiments.run import RunError, RunSpec, load_trained, resume_run, start_run

pytestmark = pytest.mark.usefixtures("one_torch_thread")

SAC_TINY = {"learning_starts": 100, "batch_size": 32, "policy_kwargs": {"net_arch": [32]}}
PPO_TINY = {"n_steps": 32, "batch_size": 32, "n_epochs": 2, "policy_kwargs": {"net_arch": [16]}}
# algo: (agent settings, steps, checkpoints and evaluations every, the step a worker dies at,
# the evaluations' steps)
RUNS = {
    "sac": (SAC_TINY, 500, 150, 450, [150, 300, 450, 500]),
    "ppo": (PPO_TINY, 320, 100, 256, [128, 256, 320]),  # rollouts of 32 steps x 2 envs
    "sdsar": (SAC_TINY, 300, 100, 100, [100, 200, 300]),  # synergies sent to the workers
}


def two_env_spec(algo: str) -> RunSpec:
    kwargs, steps, every, *_ = RUNS[algo]
    return RunSpec(
        "MuscleFinger",
        algo,
        seed=3,
        total_timesteps=steps,
        eval_freq=every,
        eval_episodes=2,
        checkpoint_freq=every,
        agent_kwargs=kwargs,
        play_steps=300,
        n_synergies=3,
        sdsar_steps=20,
        n_envs=2,
    )


def rows(path) -> list[dict[str, str]]:
    with open(path) as file:
        return list(csv.DictReader(file))


@pytest.mark.parametrize("algo", list(RUNS))
def test_a_two_env_run_killed_and_resumed_matches_the_uninterrupted_one(tmp_path, algo):
    """A worker process is killed (SIGKILL) right after a checkpoint taken mid-episode (100-step
    episodes: 225, 128 or 50 steps into each sub-env's run), so both sub-envs must be rebuilt in
    their new workers from their own episode snapshots; the CSVs must then equal the
    uninterrupted run's, byte for byte, and the agent's weights too."""
    kwargs, steps, _, dies_at, evaluation_steps = RUNS[algo]
    evaluated = []
    evaluate = session.evaluate

    def spy(agent, env, n_episodes, seed):  # one env here, normalised as the training envs
        training = agent.get_env()
        evaluated.append(env.num_envs == 1 and env.obs_rms.count == training.obs_rms.count)
        return evaluate(agent, env, n_episodes, seed)

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(session, "evaluate", spy)
        uninterrupted = start_run(tmp_path / "a", two_env_spec(algo), progress=False)
    assert evaluated and all(evaluated)

    original = session.TrainingSession.on_rollout_end

    def kill_a_worker(self, timesteps):
        original(self, timesteps)
        if timesteps == dies_at:
            os.kill(self.agent.get_env().venv.processes[1].pid, signal.SIGKILL)

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(session.TrainingSession, "on_rollout_end", kill_a_worker)
        with pytest.raises(RunError, match=r"sub-env 1 .*stopped.*--resume --out"):
            start_run(tmp_path / "b", two_env_spec(algo), progress=False)
    with pytest.raises(RunError, match=r"trained with 2 env\(s\).*not with 3"):
        resume_run(tmp_path / "b", progress=False, n_envs=3)
    resumed = resume_run(tmp_path / "b", progress=False, n_envs=2)

    for name in ("episodes.csv", "evaluations.csv"):
        assert (uninterrupted / name).read_bytes() == (resumed / name).read_bytes(), name
    cls = PPO if algo == "ppo" else SAC
    a = cls.load(uninterrupted / "checkpoint" / "agent.zip").policy.state_dict()
    b = cls.load(resumed / "checkpoint" / "agent.zip").policy.state_dict()
    assert all(torch.equal(a[key], b[key]) for key in a)

    # --steps counts env steps over both envs; evaluations come at rollout ends past each
    # multiple of eval_freq, and each has its episodes.
    evaluations = rows(resumed / "evaluations.csv")
    assert [int(row["timesteps"]) for row in evaluations] == evaluation_steps
    assert {int(row["episodes"]) for row in evaluations} == {2}
    # Both sub-envs end their 100-step episodes on the same vector step: two rows each time,
    # at the run's env steps (200 = 100 vector steps of two envs), and different episodes.
    episodes = rows(resumed / "episodes.csv")
    assert [int(row["timesteps"]) for row in episodes] == [200, 200] + (
        [400, 400] if algo == "sac" else []
    )
    assert {int(row["length"]) for row in episodes} == {100}
    assert episodes[0]["return"] != episodes[1]["return"]
    # The run records its envs; the checkpoint one snapshot per sub-env, each its own stream.
    assert json.loads((resumed / "run.json").read_text())["n_envs"] == 2
    with open(resumed / "checkpoint" / "state.pkl", "rb") as file:
        state = pickle.load(file)
    assert state["timesteps"] == steps
    assert [snapshot["seed"] for snapshot in state["episodes"]] == [3, sub_env_seed(3, 1)]
    # The normaliser saw every step of both sub-envs (and their first resets): not only env 0.
    with open(resumed / "checkpoint" / "vecnormalize.pkl", "rb") as file:
        normalizer = pickle.load(file)
    assert normalizer.obs_rms.count == pytest.approx(steps + 2 + 1e-4)
    if algo == "sac":  # the default cadence: one gradient step per env step, as with one env
        agent = SAC.load(resumed / "checkpoint" / "agent.zip")
        assert agent.gradient_steps == 2 and agent.train_freq.frequency == 1
        assert agent._n_updates == steps - kwargs["learning_starts"]

    # An evaluation of the run reloads the agent on one env in this process.
    agent, spec, env = load_trained(resumed)
    assert spec.n_envs == 2 and agent.get_env().num_envs == 1 and env.num_envs == 1
    assert np.array_equal(env.obs_rms.mean, normalizer.obs_rms.mean)


def test_sub_envs_in_processes_step_as_in_this_process_and_carry_their_errors():
    """The worker processes change nothing: the same seeds, observations, rewards, episode
    ends and snapshots as the same sub-envs stepped here; a failing call comes back with its
    message; a snapshot rebuilds a sub-env in a new worker."""
    make = functools.partial(make_env, "MuscleFinger", "sac")
    here, there = InProcessVecEnv([make] * 2), ProcessVecEnv([make] * 2)
    try:
        assert here.seed(5) == there.seed(5) == [5, sub_env_seed(5, 1)]
        first = here.reset()
        assert np.array_equal(first, there.reset()) and not np.array_equal(*first)
        actions = np.random.default_rng(0).uniform(-1, 1, (130, 2, 7)).astype(np.float32)
        for action in actions:  # past the first episode end (100 steps), into the second
            a, b = here.step(action), there.step(action)
            assert np.array_equal(a[0], b[0]) and np.array_equal(a[2], b[2])
            # DummyVecEnv keeps rewards in float32, SubprocVecEnv in float64: the buffers
            # store float32
            assert np.array_equal(a[1], b[1].astype(np.float32))
        snapshots = there.call_each("snapshot")
        for mine, theirs in zip(here.call_each("snapshot"), snapshots, strict=True):
            assert mine["episode"] == theirs["episode"] == 1
            assert np.array_equal(mine["actions"], theirs["actions"])
        with pytest.raises(RuntimeError, match=r"^an unseeded episode.*reset the env"):
            InProcessVecEnv([make]).call_each("snapshot")  # in this process: as it is
        lone = ProcessVecEnv([make])
        try:
            with pytest.raises(SubEnvError, match=r"sub-env 0: RuntimeError: an unseeded"):
                lone.call_each("snapshot")  # from a worker: its message
        finally:
            lone.close()
        with pytest.raises(ValueError, match="1 argument tuples for 2"):
            there.call_each("restore", [(snapshots[0],)])
    finally:
        here.close()
        there.close()
    rebuilt = ProcessVecEnv([make] * 2)
    try:
        observations = rebuilt.call_each("restore", [(s,) for s in snapshots])
        assert np.array_equal(np.stack(observations), a[0])
    finally:
        rebuilt.close()


def test_n_envs_settings_are_checked_and_the_cadence_scales():
    with pytest.raises(RunError, match=r"501 is not a multiple of n_envs 2.*use 500 or 502"):
        RunSpec("MuscleFinger", "sac", total_timesteps=501, n_envs=2)
    with pytest.raises(RunError, match="n_envs must be >= 1"):
        RunSpec("MuscleFinger", "sac", n_envs=0)
    with pytest.raises(RunError, match="n_envs must be int"):
        RunSpec("MuscleFinger", "sac", n_envs=2.0)
    assert RunSpec.from_json({"task": "MuscleFinger", "algo": "sac"}).n_envs == 1  # older runs
    one = make_vec_env("MuscleFinger", "sac", seed=0)
    two = make_vec_env("MuscleFinger", "sac", seed=0, n_envs=2, processes=False)
    assert isinstance(one.venv, InProcessVecEnv) and two.num_envs == 2

    def small(algo, env, **kwargs):  # a new policy_kwargs each time: SB3 writes into it
        return build_agent(algo, env, seed=0, buffer_size=1000, policy_kwargs={}, **kwargs)

    assert small("sac", one).gradient_steps == 1  # Table I
    assert small("td3", two).gradient_steps == 2  # one per env step, two a vector step
    assert small("sac", two, gradient_steps=5).gradient_steps == 5  # as given, a round
    # the paper's 20 x 20 cadence (here 2 x 20): one gradient step per env step of the round
    assert small("sac", two, train_freq=20).gradient_steps == 40
    assert small("td3", two, train_freq=3).gradient_steps == 6
    assert small("sac", one, train_freq=(1, "episode")).gradient_steps == 1  # no step count
    assert build_agent("ppo", two, seed=0, n_steps=8, batch_size=16).n_steps == 8  # per env
    with pytest.raises(ValueError, match="n_envs must be >= 1"):
        make_vec_env("MuscleFinger", "sac", seed=0, n_envs=0)
    with pytest.raises(ValueError, match="synergies"):  # raised here, not in a worker
        make_vec_env("MuscleFinger", "sar", seed=0, n_envs=2)


JOSEPI = [
    "train", "MuscleFinger", "--algo", "josepi", "--n-envs", "2", "--steps", "300",
    "--learning-starts", "100", "--batch-size", "32", "--hidden", "32",
    "--dynamics-hidden", "32", "--dynamics-lr", "1e-3", "--eval-freq", "150",
    "--eval-episodes", "2", "--checkpoint-freq", "150", "--no-progress",
]  # fmt: skip


def run_cli(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(list(argv))
    return code, out.getvalue(), err.getvalue()


def test_jose_train_n_envs_interrupted_and_resumed_and_a_different_n_refused(tmp_path):
    """JoSEPi (dict observations, its own manifold) on two envs from the command line: Ctrl-C
    after the checkpoint at 150 steps (75 into each sub-env's episode), a resume asking for 3
    envs is refused, the resume with the run's own gives the uninterrupted run's files."""
    a, b = tmp_path / "a", tmp_path / "b"
    code, out, _ = run_cli(*JOSEPI, "--out", str(a))
    assert code == 0 and "(seed 0, 2 envs in worker processes)" in out, out
    original = session.TrainingSession.on_rollout_end

    def interrupt(self, timesteps):
        original(self, timesteps)
        if timesteps == 250:
            raise KeyboardInterrupt

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(session.TrainingSession, "on_rollout_end", interrupt)
        code, _, err = run_cli(*JOSEPI, "--out", str(b))
    assert code == 130 and "jose train --resume --out" in err
    code, out, err = run_cli("train", "--resume", "--out", str(b), "--n-envs", "3")
    assert code == 2 and len(err.strip().splitlines()) == 1 and not out
    assert "was trained with 2 env(s) (--n-envs 2) and resumes only with them" in err
    code, out, _ = run_cli("train", "--resume", "--out", str(b), "--no-progress")
    assert code == 0 and "resuming josepi" in out and "2 envs" in out
    for name in ("episodes.csv", "evaluations.csv"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    assert [int(row["timesteps"]) for row in rows(b / "evaluations.csv")] == [150, 300]
    code, out, _ = run_cli("eval", str(b), "--episodes", "2")
    assert code == 0 and "after 300 steps: fraction solved" in out

    spec = json.loads((b / "run.json").read_text())  # an edited count is named
    spec["spec"]["n_envs"] = 3
    spec["spec"]["total_timesteps"] = 300
    (b / "run.json").write_text(json.dumps(spec))
    code, _, err = run_cli("train", "--resume", "--out", str(b))
    assert code == 2 and "n_envs: 3 in run.json, 2 in the checkpoint" in err
