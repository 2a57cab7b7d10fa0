"""``jose train`` killed with SIGKILL three times, resumed, and equal to its uninterrupted twin.

The few kills of the test suite, with the harness of ``benchmarks/kill_resume.py`` (which
kills each algorithm at 20 random moments): for SAC and JoSEPi on MuscleFinger, a victim run is
killed during its first checkpoint write (so it has no checkpoint and starts again), then at
step 200 (it resumes from the checkpoint at 150, mid-episode), then during its last checkpoint
write (it resumes from the checkpoint at 300 that precedes it, with no step left to take), and
runs to its end. After every kill each file of the run
directory checks out against the checkpoint's manifest, and the finished run equals its twin
(the CSVs byte for byte, the replay buffer, the agent's tensors, the normaliser, the run state
and JoSEPi's dynamics snapshots).
"""

from __future__ import annotations

import contextlib
import io
import shutil
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from jose_gym.cli import main

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def kr(benchmark_script):
    """The harness of ``benchmarks/kill_resume.py``."""
    return benchmark_script("kill_resume")


def _budget(kr):
    return kr.Budget(
        steps=300,
        checkpoint_freq=150,
        eval_freq=150,
        eval_episodes=1,
        learning_starts=100,
        batch_size=32,
        hidden="32",
    )


# (kill kind, when, expected checkpoint step to continue from: None = none, start again)
KILLS = (("write", 1, None), ("step", 200, 150), ("write", 2, 300))


def _victim(kr, algo: str, work: Path) -> list[dict]:
    """Kill a victim run as :data:`KILLS` says and let it finish; what each kill left."""
    run_dir = work / "victim"
    found = []
    for attempt, (kind, when, expected) in enumerate(KILLS):
        resume = (run_dir / "checkpoint").exists()
        argv = (
            ["train", "--resume", "--out", str(run_dir), "--no-progress"]
            if resume
            else kr.train_argv(algo, run_dir, _budget(kr))
        )
        step_file = work / f"steps-{attempt}"
        process = kr.launch(argv, work / "victim.log", step_file)
        killed, _ = kr.wait_and_kill(process, run_dir, kind, when, step_file=step_file)
        state = kr.audit(run_dir, algo)
        found.append(
            {
                "killed": killed,
                "returncode": process.returncode,
                "problems": state.problems,
                "checkpoint_step": state.checkpoint_step,
                "expected": expected,
                "staging": state.staging,
                "steps": kr.read_steps(step_file),
            }
        )
    process = kr.launch(
        ["train", "--resume", "--out", str(run_dir), "--no-progress"], work / "victim.log", None
    )
    found.append({"finished": process.wait(), "log": (work / "victim.log").read_text()[-2000:]})
    return found


@pytest.mark.parametrize("algos", [("sac", "josepi")])
def test_three_kills_each_resumed_end_equal_to_the_uninterrupted_run(kr, tmp_path, algos):
    for algo in algos:  # the twins, in this process
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            assert main(kr.train_argv(algo, tmp_path / algo / "twin", _budget(kr))) == 0
    with ThreadPoolExecutor(max_workers=2) as pool:  # the victims, one process each at a time
        victims = pool.map(lambda algo: _victim(kr, algo, tmp_path / algo), algos)
        results = dict(zip(algos, victims, strict=True))
    for algo, found in results.items():
        *kills, end = found
        assert end["finished"] == 0, f"{algo}: the last resume failed:\n{end['log']}"
        for number, kill in enumerate(kills, start=1):
            assert kill["killed"], f"{algo}: kill {number} came too late: the run had ended"
            assert kill["problems"] == [], f"{algo}: kill {number} left {kill['problems']}"
            assert kill["checkpoint_step"] == kill["expected"], (algo, number, kill)
        assert kills[0]["staging"] + kills[2]["staging"] >= 1  # a write was cut (its folder)
        assert kills[1]["steps"] >= 200
        victim, twin = tmp_path / algo / "victim", tmp_path / algo / "twin"
        assert kr.compare(twin, victim) == [], algo
        assert kr.staging_folders(victim) == [] and not (victim / "checkpoint.old").exists()
        assert (twin / "evaluations.csv").read_bytes() == (victim / "evaluations.csv").read_bytes()


# --------------------------------------------------------------------------- the narrow windows


def _spec(algo: str, steps: int = 300):
    from jose_gym.experiments.run import RunSpec

    tiny = {"learning_starts": 100, "batch_size": 32, "policy_kwargs": {"net_arch": [32]}}
    if algo == "josepi":
        tiny |= {"rank": 2, "dynamics_hidden_sizes": (32,), "dynamics_dropout": (0.5,)}
    return RunSpec(
        "MuscleFinger",
        algo,
        seed=3,
        total_timesteps=steps,
        eval_freq=150,
        eval_episodes=1,
        checkpoint_freq=150,
        agent_kwargs=tiny,
    )


def test_a_run_killed_while_writing_its_run_json_starts_again(tmp_path):
    """A kill inside run.json's atomic write leaves only its temporary file: no run.json, so
    the folder used to read as someone else's ("exists and is not empty")."""
    from jose_gym.experiments.run import start_run

    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / ".run.json.k1ll3d.tmp").write_text('{"task": "Muscle')
    start_run(run_dir, _spec("sac", steps=150), progress=False)
    assert (run_dir / "run.json").is_file()
    assert not list(run_dir.glob(".run.json.*.tmp"))


def test_a_josepi_run_killed_between_a_checkpoint_and_its_snapshot_gets_the_snapshot(
    kr, tmp_path, monkeypatch
):
    """The dynamics snapshot is written after the checkpoint's swap: a kill between the two
    resumes from that checkpoint, and the resume writes the snapshot it lacks."""
    from jose_gym.experiments.run import resume_run, start_run
    from jose_gym.experiments.session import TrainingSession

    twin = start_run(tmp_path / "twin", _spec("josepi"), progress=False)

    class Killed(BaseException):
        pass

    original = TrainingSession._snapshot_dynamics

    def killed_at_150(self):
        if self.agent.num_timesteps == 150:
            raise Killed
        original(self)

    monkeypatch.setattr(TrainingSession, "_snapshot_dynamics", killed_at_150)
    with pytest.raises(Killed):
        start_run(tmp_path / "victim", _spec("josepi"), progress=False)
    monkeypatch.setattr(TrainingSession, "_snapshot_dynamics", original)
    victim = tmp_path / "victim"
    assert kr.audit(victim, "josepi").checkpoint_step == 150
    assert not (victim / "dynamics_snapshots").exists()
    resume_run(victim, progress=False)
    assert kr.compare(twin, victim) == []
    assert sorted(kr._snapshots(victim)) == [150, 300]


def test_a_kill_while_the_old_checkpoint_is_deleted_leaves_no_half_deleted_checkpoint(
    kr, tmp_path, monkeypatch
):
    """After the swap, the previous checkpoint is deleted file by file: a kill among those
    deletions used to leave a ``checkpoint.old/`` without its manifest beside the new one. It
    is now renamed into a staging folder first, which the resume removes."""
    from jose_gym.experiments import checkpoint as ckpt
    from jose_gym.experiments.run import resume_run, start_run

    class Killed(BaseException):
        pass

    delete = shutil.rmtree

    def killed_midway(path, *args, **kwargs):
        path = Path(path)
        old = path if path.name == "checkpoint.old" else path / "checkpoint.old"
        if old.is_dir() and not kwargs.get("ignore_errors"):
            (old / "manifest.json").unlink()  # the first file gone, then the kill
            raise Killed
        delete(path, *args, **kwargs)

    monkeypatch.setattr(ckpt.shutil, "rmtree", killed_midway)
    with pytest.raises(Killed):
        start_run(tmp_path / "run", _spec("sac"), progress=False)
    monkeypatch.setattr(ckpt.shutil, "rmtree", delete)
    run_dir = tmp_path / "run"
    state = kr.audit(run_dir, "sac")
    assert state.problems == [] and not state.old_checkpoint and state.staging == 1
    assert state.checkpoint_step == 300
    resume_run(run_dir, progress=False)
    assert kr.staging_folders(run_dir) == [] and kr.audit(run_dir, "sac").problems == []


@pytest.mark.parametrize("n_envs", [1, 2])
def test_a_ppo_run_killed_after_its_last_checkpoint_resumes_equal(kr, tmp_path, n_envs):
    """PPO's last checkpoint follows its last update, which flattens the rollout buffer:
    resuming from it (a kill before the run's plot, or any resume of a finished run) failed
    on the flattened shapes, and with several envs the save kept only their first rows."""
    from jose_gym.experiments.run import RunSpec, resume_run, start_run

    spec = RunSpec(
        "MuscleFinger",
        "ppo",
        seed=2,
        total_timesteps=128,
        eval_freq=0,
        eval_episodes=1,
        checkpoint_freq=64,
        agent_kwargs={"n_steps": 64 // n_envs, "batch_size": 32, "n_epochs": 1},
        n_envs=n_envs,
    )
    twin = start_run(tmp_path / "twin", spec, progress=False)
    victim = tmp_path / "victim"
    shutil.copytree(twin, victim)
    resume_run(victim, progress=False)  # nothing left to train: the last checkpoint again
    assert kr.compare(twin, victim) == []
    with np.load(victim / "checkpoint" / "replay.npz") as data:
        assert data["observations"].shape == (64, 19) and bool(data["__generator_ready"])
