"""The training workflow: env stacks, episodes, checkpoints, exact resume, baselines."""

from __future__ import annotations

import csv
import json
import shutil

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3 import SAC

import jose_gym  # noqa: F401
from jose_gym.agents import JoSEPi
from jose_gym.dynamics import load_dynamics
from jose_gym.experiments import checkpoint as ckpt
from jose_gym.experiments import factory, run_logs, session
from jose_gym.experiments import plan as plan_module
from jose_gym.experiments import run as run_module
from jose_gym.experiments.episodes import (
    EpisodeStatistics,
    FiniteSteps,
    ReplayableEpisodes,
    episode_seed,
)
from jose_gym.experiments.evaluation import evaluate
from jose_gym.experiments.factory import (
    ALGORITHMS,
    SAC_DEFAULTS,
    UnknownTaskError,
    build_agent,
    default_rank,
    make_env,
    make_vec_env,
    resolve_task,
)
from jose_gym.experiments.run import RunError, RunSpec, load_trained, resume_run, start_run
from jose_gym.experiments.run_directory import append_row, dynamics_snapshots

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


@pytest.mark.parametrize(
    ("task", "algo", "manifold", "env_id", "make_kwargs", "norm_keys"),
    [
        ("JoSE-MuscleFinger-v0", "sac", {}, "JoSE-MuscleFinger-v0", {"pretrained": True}, None),
        (
            "JoSE-MuscleFinger-v0",
            "td3",
            {"subspace": "frechet"},
            "JoSE-MuscleFinger-v0",
            {"subspace": "frechet", "pretrained": True},
            None,
        ),
        ("MuscleFinger", "ppo", {}, "JoSE-MuscleFinger-Muscles-v0", {}, None),
        ("MuscleFinger", "josepi", {}, "JoSE-MuscleFinger-Muscles-v0", {}, ("observation",)),
        ("MuscleFinger", "sdsar", {}, "JoSE-MuscleFinger-Muscles-v0", {}, None),
    ],
)
def test_a_plan_chooses_the_env_of_each_algorithm_and_task(
    task, algo, manifold, env_id, make_kwargs, norm_keys
):
    spec = RunSpec(task, algo, total_timesteps=400, manifold=manifold)
    plan = plan_module.resolve_plan(spec)
    assert plan.spec is spec and plan.algorithm is ALGORITHMS[algo]
    assert plan.env_id == env_id == spec.env_id
    assert dict(plan.env.make_kwargs) == make_kwargs and plan.env.norm_obs_keys == norm_keys
    assert plan.env.actuators == ("muscles" if algo == "josepi" else None)
    assert plan.synergy_kind == ("sdsar" if algo == "sdsar" else None)
    assert plan.run_files == (["synergies.npz"] if algo == "sdsar" else [])
    assert plan.eval_seed == spec.seed + plan_module.EVALUATION_SEED_OFFSET


def test_a_plan_fixes_the_agent_settings_with_their_defaults():
    def settings(algo, n_envs=1, **kwargs):
        spec = RunSpec(
            "MuscleFinger", algo, total_timesteps=400, n_envs=n_envs, agent_kwargs=kwargs
        )
        return plan_module.resolve_plan(spec).agent_kwargs

    sac = settings("sac", n_envs=4)
    assert sac["buffer_size"] == 400 and sac["gradient_steps"] == 4  # the budget; Table I x 4
    assert {k: sac[k] for k in ("tau", "gamma", "learning_starts")} == {
        k: SAC_DEFAULTS[k] for k in ("tau", "gamma", "learning_starts")
    }
    assert sac["policy_kwargs"] == {"net_arch": [400, 300]}
    assert settings("sac", n_envs=4, train_freq=2)["gradient_steps"] == 8
    assert settings("sac", n_envs=4, gradient_steps=3, buffer_size=100)["gradient_steps"] == 3
    assert settings("sac", buffer_size=100)["buffer_size"] == 100
    lattice = settings("lattice", policy_kwargs={"net_arch": [32]})
    assert lattice["policy_kwargs"]["net_arch"] == [32] and lattice["use_sde"]
    assert "log_std_init" in lattice["policy_kwargs"]  # its registry noise settings, under
    assert "buffer_size" not in settings("ppo") and settings("ppo")["gamma"] == 0.98
    with pytest.raises(RunError, match="cannot build sac on JoSE-MuscleFinger-Muscles-v0"):
        settings("sac", buffer_size="big")


def test_start_run_builds_from_its_plan_without_looking_the_names_up_again(tmp_path, monkeypatch):
    """The algorithm is looked up and the env chosen once, by resolve_plan: the training envs,
    the agent, the evaluation env and the checkpoints are built from the plan."""
    spec = tiny_spec("sac", total_timesteps=150, eval_episodes=1)
    lookups, recipes = [], []
    lookup, recipe = plan_module.algorithm, plan_module.env_recipe

    def counted_lookup(name):
        lookups.append(name)
        return lookup(name)

    def counted_recipe(*args, **kwargs):
        recipes.append(args[0])
        return recipe(*args, **kwargs)

    def looked_up_again(name):
        raise AssertionError(f"the factory looked up {name!r} again")

    monkeypatch.setattr(plan_module, "algorithm", counted_lookup)
    monkeypatch.setattr(plan_module, "env_recipe", counted_recipe)
    monkeypatch.setattr(factory, "algorithm", looked_up_again)
    run_dir = start_run(tmp_path / "run", spec, progress=False)
    assert lookups == ["sac"] and recipes == ["MuscleFinger"]
    meta = json.loads((run_dir / "run.json").read_text())
    assert meta["env_id"] == "JoSE-MuscleFinger-Muscles-v0"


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

    original = session.TrainingSession.on_rollout_end

    def crash_after_checkpoint(self, timesteps):
        original(self, timesteps)
        if timesteps == 450:  # mid-episode (100-step episodes): the env must be replayed
            raise Crash

    monkeypatch.setattr(session.TrainingSession, "on_rollout_end", crash_after_checkpoint)
    with pytest.raises(Crash):
        start_run(tmp_path / "b", tiny_spec(algo), progress=False)
    monkeypatch.setattr(session.TrainingSession, "on_rollout_end", original)
    resumed = resume_run(tmp_path / "b", progress=False)

    for name in ("episodes.csv", "evaluations.csv"):
        assert (uninterrupted / name).read_text() == (resumed / name).read_text(), name
        assert (uninterrupted / name).read_bytes() == (resumed / name).read_bytes(), name
    cls = JoSEPi if algo == "josepi" else SAC
    a = cls.load(uninterrupted / "checkpoint" / "agent.zip").policy.state_dict()
    b = cls.load(resumed / "checkpoint" / "agent.zip").policy.state_dict()
    assert all(torch.equal(a[key], b[key]) for key in a)
    with open(resumed / "evaluations.csv") as file:
        steps = [int(row["timesteps"]) for row in csv.DictReader(file)]
    assert steps == [150, 300, 450, 500]
    snapshots = {run: dynamics_snapshots(run) for run in (uninterrupted, resumed)}
    if algo != "josepi":
        assert snapshots == {uninterrupted: [], resumed: []}
        return
    assert [step for step, _ in snapshots[resumed]] == [150, 300, 450, 500]
    for (_, one), (_, other) in zip(*snapshots.values(), strict=True):
        first, second = load_dynamics(one), load_dynamics(other)
        assert first.config == second.config
        weights = first.state_dict(), second.state_dict()
        assert all(torch.equal(weights[0][key], weights[1][key]) for key in weights[0])
    final = load_dynamics(snapshots[resumed][-1][1], task="JoSE-MuscleFinger-Muscles-v0")
    trained = JoSEPi.load(resumed / "checkpoint" / "agent.zip").policy.dynamics.state_dict()
    assert all(torch.equal(final.state_dict()[key], trained[key]) for key in trained)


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
    assert (run_dir / "synergies.npz").is_file()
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


# ------------------------------------------------------------- issue 12: run directories


class Crash(Exception):
    pass


def test_a_run_killed_before_its_first_checkpoint_is_started_again(tmp_path, monkeypatch):
    original = session.TrainingSession.on_rollout_end

    def crash_early(self, timesteps):
        original(self, timesteps)
        if timesteps == 120:
            raise Crash

    spec = tiny_spec("sac", total_timesteps=200, checkpoint_freq=1000)
    monkeypatch.setattr(session.TrainingSession, "on_rollout_end", crash_early)
    with pytest.raises(Crash):
        start_run(tmp_path / "run", spec, progress=False)
    monkeypatch.setattr(session.TrainingSession, "on_rollout_end", original)
    assert run_module.stopped_before_checkpoint(tmp_path / "run")
    with pytest.raises(RunError, match=r"stopped before its first checkpoint.*Start it again"):
        resume_run(tmp_path / "run", progress=False)
    (tmp_path / "run" / "notes.txt").write_text("mine")
    with pytest.raises(RunError, match=r"and other files \(notes\.txt\).*would replace"):
        start_run(tmp_path / "run", spec, progress=False)
    (tmp_path / "run" / "notes.txt").unlink()
    run_dir = start_run(tmp_path / "run", spec, progress=False)
    with open(run_dir / "episodes.csv") as file:
        assert [int(row["timesteps"]) for row in csv.DictReader(file)] == [100, 200]
    assert not run_module.stopped_before_checkpoint(run_dir)


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    """A finished tiny SAC run with two checkpoints (copy it before changing it)."""
    spec = tiny_spec("sac", total_timesteps=200, checkpoint_freq=100, eval_freq=0)
    return start_run(tmp_path_factory.mktemp("done") / "run", spec, progress=False)


def test_stale_staging_folders_go_on_resume_and_on_the_next_save(tmp_path, finished_run):
    run_dir = shutil.copytree(finished_run, tmp_path / "run")
    for name in (".checkpoint-killed.tmp", ".checkpoint-other.tmp"):  # what kills leave
        (run_dir / name).mkdir()
        (run_dir / name / "agent.zip").write_bytes(b"half")
    resume_run(run_dir, progress=False)
    assert not list(run_dir.glob(".checkpoint-*"))
    (run_dir / ".checkpoint-killed.tmp").mkdir()
    agent, _, _ = load_trained(run_dir)
    ckpt.save_checkpoint(run_dir, agent, {"timesteps": agent.num_timesteps})
    assert sorted(p.name for p in run_dir.iterdir() if "checkpoint" in p.name) == ["checkpoint"]


@pytest.mark.parametrize("layout", ["checkpoint", "checkpoint.old", "both"])
def test_a_checkpoint_is_never_removed_before_its_successor_is_in_place(
    tmp_path, monkeypatch, finished_run, layout
):
    """``checkpoint.old`` alone is what a kill between the swap's renames leaves (a resume
    then reads it); "both", a kill before the old one was removed."""
    run_dir = shutil.copytree(finished_run, tmp_path / "run")
    if layout == "checkpoint.old":
        (run_dir / "checkpoint").rename(run_dir / "checkpoint.old")
    elif layout == "both":
        shutil.copytree(run_dir / "checkpoint", run_dir / "checkpoint.old")
    agent, _, _ = load_trained(run_dir)
    state = ckpt.read_state(ckpt.checkpoint_path(run_dir))
    rmtree, replace = shutil.rmtree, ckpt.os.replace

    def complete() -> bool:
        try:
            folder = ckpt.checkpoint_path(run_dir, ckpt.RESUME_FILES)
            ckpt.verify_checkpoint(folder, ckpt.RESUME_FILES)
        except ckpt.CheckpointError:
            return False
        return True

    def watched_rmtree(path, *args, **kwargs):
        if "checkpoint.old" in str(path):  # a checkpoint goes: its successor must be there
            assert complete() and ckpt.checkpoint_path(run_dir) == run_dir / "checkpoint"
        return rmtree(path, *args, **kwargs)

    def crash_on_the_last_rename(source, target):
        if str(target).endswith("/checkpoint"):
            raise Crash
        return replace(source, target)

    monkeypatch.setattr(ckpt.shutil, "rmtree", watched_rmtree)
    monkeypatch.setattr(ckpt.os, "replace", crash_on_the_last_rename)
    with pytest.raises(Crash):  # killed just before the new checkpoint is renamed in
        ckpt.save_checkpoint(run_dir, agent, state)
    assert complete()  # the previous checkpoint is still there
    monkeypatch.setattr(ckpt.os, "replace", replace)
    ckpt.save_checkpoint(run_dir, agent, state)
    assert complete() and not (run_dir / "checkpoint.old").exists()
    assert not list(run_dir.glob(".checkpoint-*"))


def test_csv_rows_end_in_newline_also_after_a_resume_truncates_them(tmp_path):
    columns = ("timesteps", "value")
    rows = [{"timesteps": t, "value": t / 4} for t in (100, 200, 300)]
    straight, resumed = tmp_path / "straight.csv", tmp_path / "resumed.csv"
    for row in rows:
        append_row(straight, columns, row)
    for row in rows[:2]:
        append_row(resumed, columns, row)
    with open(resumed, "a") as file:
        file.write("250,62")  # a row cut short by the kill: dropped, whatever its number
    run_logs.truncate_rows(resumed, 200)
    append_row(resumed, columns, rows[2])
    assert resumed.read_bytes() == straight.read_bytes()
    assert straight.read_bytes() == b"timesteps,value\n100,25.0\n200,50.0\n300,75.0\n"
    (tmp_path / "bad.csv").write_text("timesteps,value\n100,1\nabc,2\n300,3\n")
    with pytest.raises(RunError, match=r"bad\.csv, line 3: the timesteps column holds 'abc'"):
        run_logs.truncate_rows(tmp_path / "bad.csv", 200)


def test_dynamics_snapshot_names_round_trip_and_refuse_bad_steps():
    from jose_gym.experiments.run_directory import dynamics_snapshot_name, dynamics_snapshot_step

    for step in (0, 1500, 10**9 - 1):
        assert dynamics_snapshot_step(dynamics_snapshot_name(step)) == step
    for name in ("step_12.pt", "step_000001500.pth", "stop_000001500.pt", "step_00000150x.pt"):
        assert dynamics_snapshot_step(name) is None
    for bad in (-1, 10**9, 1.5, True):
        with pytest.raises(ValueError, match="snapshot step must be an int"):
            dynamics_snapshot_name(bad)
