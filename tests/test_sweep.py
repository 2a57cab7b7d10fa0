"""``jose sweep``: the matrix, the trial names, the run-directory states, the aggregation
(against numpy), and a real local Ray sweep whose killed workers still give the runs of an
uninterrupted one, byte for byte."""

from __future__ import annotations

import contextlib
import csv
import io
import json
import logging
import os
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from jose_gym.cli import main
from jose_gym.cli.sweep import validate_trials
from jose_gym.experiments.statistics import iqm, mean_sem
from jose_gym.experiments.sweep import (
    FINISHED,
    NEW,
    RESTART,
    RESUME,
    SUMMARY_FILES,
    Override,
    SweepError,
    aggregate_sweep,
    expand_matrix,
    parse_overrides,
    run_sweep,
    trial_status,
)
from jose_gym.experiments.sweep import runner as sweep_runner

TASK = "MuscleFinger"
STEPS = 300
COMMON = (
    "--learning-starts", "100", "--batch-size", "32", "--hidden", "32",
    "--eval-freq", "150", "--eval-episodes", "1", "--checkpoint-freq", "100",
)  # fmt: skip
EVALUATION_HEADER = "timesteps,return_mean,return_sem,solved_mean,solved_sem,episodes\n"


def tiny_trials():
    """2 overrides x 2 seeds of a tiny SAC run (checkpoints at 100, 200 and 300)."""
    axes = parse_overrides(["lr=3e-4,1e-3"])
    return expand_matrix([TASK], ["sac"], [0, 1], steps=STEPS, axes=axes, options=COMMON)


# --------------------------------------------------------------------------- the matrix


def test_the_matrix_is_seed_major_and_its_names_are_stable():
    axes = parse_overrides(["base:", "wide:--hidden 64,64", "lr=3e-4,1e-3"])
    assert axes == [
        (Override("base"), Override("wide", ("--hidden", "64,64"))),
        (Override("lr3e-4", ("--lr", "3e-4")), Override("lr1e-3", ("--lr", "1e-3"))),
    ]
    trials = expand_matrix(["MuscleFinger", "JoSE-PenTwirl-v0"], ["sac", "josepi"], [0, 1],
                           steps=500, axes=axes, options=("--eval-freq", "100"))  # fmt: skip
    assert len(trials) == 2 * 2 * 2 * 2 * 2
    assert [t.seed for t in trials] == [0] * 16 + [1] * 16  # every cell's first seed first
    first = trials[0]
    assert first.name == "MuscleFinger/sac-base-lr3e-4-s0" and first.label == "sac-base-lr3e-4"
    assert trials[5].name == "MuscleFinger/josepi-base-lr1e-3-s0"
    assert trials[-1].name == "JoSE-PenTwirl-v0/josepi-wide-lr1e-3-s1"
    assert trials[-1].options == ("--eval-freq", "100", "--hidden", "64,64", "--lr", "1e-3")
    assert first.argv("R") == [
        "train", "MuscleFinger", "--algo", "sac", "--steps", "500", "--seed", "0", "--out", "R",
        "--label", "sac-base-lr3e-4", "--no-progress", "--eval-freq", "100", "--lr", "3e-4",
    ]  # fmt: skip
    # a trial's name depends on itself only: a larger sweep keeps every name it shares
    small = expand_matrix(["MuscleFinger"], ["sac"], [1], steps=500, axes=axes)
    assert {t.name for t in small} <= {t.name for t in trials}
    assert [t.name for t in expand_matrix(["a/b"], ["sac"], [3], steps=1)] == ["a_b/sac-s3"]
    assert parse_overrides(["dynamics=/m/x 1.pt"])[0][0].name == "dynamics_m_x_1.pt"


@pytest.mark.parametrize(
    ("overrides", "seeds", "message"),
    [
        (["seed=1,2"], [0], "give seeds with --seeds"),
        (["x:--out elsewhere"], [0], "the sweep names every run directory"),
        (["rank"], [0], "write OPTION=V1,V2"),
        (["rank="], [0], "needs values"),
        (["bad name:--lr 1"], [0], "not a usable name"),
        (["rank=9,9"], [0], "share a run directory"),
        ([], [0, 0], "seeds given twice"),
    ],
)
def test_a_bad_matrix_is_one_clear_error(overrides, seeds, message):
    with pytest.raises(SweepError, match=message):
        expand_matrix([TASK], ["sac"], seeds, steps=10, axes=parse_overrides(overrides))


def test_bad_tasks_algorithms_and_options_stop_the_command_before_ray(tmp_path, monkeypatch):
    def no_ray(*args, **kwargs):
        raise AssertionError("Ray started for a bad command line")

    monkeypatch.setattr(sweep_runner, "_start_ray", no_ray)  # where run_sweep looks it up
    cases = {
        ("NoSuchTask",): "unknown task 'NoSuchTask'",
        (TASK, "--algos", "sca"): "invalid choice: 'sca'",
        (TASK, "--override", "stpes=1,2"): "unrecognized argument '--stpes'",
        (TASK, "--override", "lr=abc"): "argument --lr: expected a number",
        (TASK, "--common", "--seed 3"): "give seeds with --seeds",
    }
    for args, message in cases.items():
        err = io.StringIO()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            code = main(["sweep", *args, "--root", str(tmp_path / "sweep")])
        lines = [line for line in err.getvalue().splitlines() if line.startswith("jose sweep")]
        assert code == 2 and len(lines) == 1 and message in lines[0], err.getvalue()
    assert not (tmp_path / "sweep").exists()
    validate_trials(tiny_trials())  # the good ones pass


def test_a_dry_run_lists_the_trials_and_their_states(tmp_path):
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(["sweep", TASK, "--algos", "sac", "td3", "--seeds", "0", "1", "--steps",
                     "300", "--root", str(tmp_path), "--dry-run"])  # fmt: skip
    lines = out.getvalue().splitlines()
    assert code == 0 and lines[-1] == f"4 trials in {tmp_path.resolve()}"
    assert lines[0].startswith(f"{TASK}/sac-s0  [new]  jose train {TASK} --algo sac")


# --------------------------------------------------------------------------- run directories


def fake_run(run_dir: Path, trial, *, evaluations=(), checkpoint=None, plot=False, command=None):
    """A run directory as jose train leaves it, without training."""
    run_dir.mkdir(parents=True)
    argv = ["jose", *trial.argv(run_dir)] if command is None else command
    meta = {"task": trial.task, "algo": trial.algo, "seed": trial.seed, "label": trial.label,
            "total_timesteps": trial.steps, "command": " ".join(argv)}  # fmt: skip
    (run_dir / "run.json").write_text(json.dumps(meta))
    rows = "".join(f"{step},{ret},0.0,{solved},0.0,1\n" for step, ret, solved in evaluations)
    (run_dir / "evaluations.csv").write_text(EVALUATION_HEADER + rows)
    if checkpoint is not None:
        (run_dir / "checkpoint").mkdir()
        (run_dir / "checkpoint" / "manifest.json").write_text(json.dumps({"timesteps": checkpoint}))
    if plot:
        (run_dir / "learning_curves.png").write_bytes(b"\x89PNG")


def test_trial_status_reads_the_run_directory(tmp_path):
    trial = tiny_trials()[0]
    assert trial_status(tmp_path / "none", trial) == NEW
    fake_run(tmp_path / "a", trial)
    assert trial_status(tmp_path / "a", trial) == RESTART  # killed before its first checkpoint
    fake_run(tmp_path / "b", trial, evaluations=[(200, -1.0, 0.0)], checkpoint=200)
    assert trial_status(tmp_path / "b", trial) == RESUME
    fake_run(tmp_path / "c", trial, evaluations=[(400, -1.0, 0.0)], checkpoint=400)
    assert trial_status(tmp_path / "c", trial) == RESUME  # final checkpoint, no curves: resume
    fake_run(tmp_path / "d", trial, evaluations=[(400, -1.0, 0.0)], checkpoint=400, plot=True)
    assert trial_status(tmp_path / "d", trial) == FINISHED
    fake_run(tmp_path / "e", trial, evaluations=[(400, -1.0, 0.0)], plot=True)
    assert trial_status(tmp_path / "e", trial) == FINISHED  # results kept without checkpoints
    other = ["jose", *trial.argv(tmp_path / "f")]
    other[other.index("--steps") + 1] = "900"
    fake_run(tmp_path / "f", trial, command=other)
    with pytest.raises(SweepError, match=r"holds a run of other settings.*--steps 900"):
        trial_status(tmp_path / "f", trial)
    (tmp_path / "g").mkdir()
    (tmp_path / "g" / "run.json").write_text("{not json")
    with pytest.raises(SweepError, match="cannot read"):
        trial_status(tmp_path / "g", trial)


# --------------------------------------------------------------------------- aggregation


def numpy_rliable_interval(scores: np.ndarray, reps: int, seed: int) -> tuple[float, float]:
    """rliable's stratified bootstrap of one task, in numpy: the runs resampled with
    numpy.random.choice on the global generator seeded ``seed``, percentile interval."""
    np.random.seed(seed)  # noqa: NPY002
    n = len(scores)
    boot = [iqm(scores[np.random.choice(n, (n, 1))]) for _ in range(reps)]  # noqa: NPY002
    low, high = np.percentile(boot, [2.5, 97.5])
    return float(low), float(high)


def test_aggregation_matches_numpy(tmp_path):
    rng = np.random.default_rng(0)
    scores = {
        "sac": (rng.uniform(0, 1, 8), rng.normal(-50, 10, 8)),
        "sac-lr1e-3": (rng.uniform(0, 1, 8), rng.normal(-40, 10, 8)),
    }
    trials = {}
    for label, (solved, returns) in scores.items():
        algo, _, override = label.partition("-")
        axes = [(Override(override),)] if override else []
        for trial in expand_matrix([TASK], [algo], range(8), steps=400, axes=axes):
            trials[trial.name] = trial
            evaluations = [(200, -99.0, 0.0), (400, returns[trial.seed], solved[trial.seed])]
            fake_run(tmp_path / trial.name, trial, evaluations=evaluations, plot=True)
    unfinished = expand_matrix([TASK], ["sac"], [8], steps=400)[0]
    fake_run(tmp_path / unfinished.name, unfinished, evaluations=[(200, 0.0, 0.0)])
    summary = aggregate_sweep(tmp_path, [*trials.values(), unfinished], reps=400, seed=0)

    assert [row["cell"] for row in summary.rows] == ["sac", "sac-lr1e-3"]
    assert summary.missing == [unfinished.name]
    for row in summary.rows:
        for metric, values in zip(("solved", "return"), scores[row["cell"]], strict=True):
            middle = np.sort(values)[2:6]  # 8 seeds: the IQM is the mean of the middle four
            assert row[f"{metric}_iqm"] == pytest.approx(middle.mean(), rel=1e-12)
            assert row[f"{metric}_mean"] == pytest.approx(values.mean(), rel=1e-12)
            sem = values.std(ddof=1) / np.sqrt(8)
            assert row[f"{metric}_sem"] == pytest.approx(sem, rel=1e-12)
            assert mean_sem(values)[1] == pytest.approx(sem, rel=1e-12)
            low, high = row[f"{metric}_ci_low"], row[f"{metric}_ci_high"]
            assert values.min() <= low <= row[f"{metric}_iqm"] <= high <= values.max()
            if summary.backend.startswith("rliable"):
                expected = numpy_rliable_interval(values, 400, 0)
                assert (low, high) == pytest.approx(expected, rel=1e-12)
    assert row["seeds"] == 8 and row["steps"] == 400
    assert summary.rows[0]["trials"] == 9  # seed 8 of sac has not finished
    assert "| MuscleFinger | sac | 8 of 9 | 400 |" in summary.markdown
    assert f"Not finished, left out: {unfinished.name}." in summary.markdown

    assert [path.name for path in summary.paths] == list(SUMMARY_FILES)
    with open(tmp_path / "summary.csv", newline="") as file:
        table = list(csv.DictReader(file))
    assert [float(r["return_iqm"]) for r in table] == [r["return_iqm"] for r in summary.rows]
    data = json.loads((tmp_path / "summary.json").read_text())
    assert data["cells"][1]["runs"][3] == {
        "name": f"{TASK}/sac-lr1e-3-s3",
        "seed": 3,
        "solved": scores["sac-lr1e-3"][0][3],
        "return": scores["sac-lr1e-3"][1][3],
    }
    assert (tmp_path / "learning_curves.png").read_bytes()[:4] == b"\x89PNG"


def test_aggregation_of_several_tasks_draws_one_row_each(tmp_path):
    for task in ("MuscleFinger", "HandReach"):
        for trial in expand_matrix([task], ["sac"], [0, 1], steps=400):
            evaluations = [(200, -2.0 - trial.seed, 0.0), (400, -1.0 - trial.seed, 0.5)]
            fake_run(tmp_path / trial.name, trial, evaluations=evaluations, plot=True)
    summary = aggregate_sweep(tmp_path, reps=50)  # every finished run under the root
    assert [(row["task"], row["seeds"]) for row in summary.rows] == [
        ("HandReach", 2),
        ("MuscleFinger", 2),
    ]
    assert summary.rows[0]["return_mean"] == pytest.approx(-1.5)
    assert (tmp_path / "learning_curves.png").stat().st_size > 1000
    with pytest.raises(SweepError, match="no finished trial"):
        aggregate_sweep(tmp_path / "HandReach", expand_matrix(["X"], ["sac"], [0], steps=1))


def test_a_sweep_of_part_of_the_matrix_keeps_the_wider_summary(tmp_path):
    """replace=False (what a sweep that ran trials passes): a new seed alone does not write its
    one-run table over the summary of the whole matrix; --aggregate-only does."""
    from jose_gym.cli import build_parser
    from jose_gym.cli.sweep import _trials

    def cli_trials(*seeds: str):  # the trials jose sweep builds, with its default options
        argv = ["sweep", TASK, "--algos", "sac", "--steps", "400", "--seeds", *seeds]
        return _trials(build_parser().parse_args([*argv, "--root", str(tmp_path)]))

    trials = cli_trials("0", "1", "2")
    for trial in trials:
        evaluations = [(200, -2.0, 0.0), (400, -1.0 - trial.seed, 0.5)]
        fake_run(tmp_path / trial.name, trial, evaluations=evaluations, plot=True)
    assert aggregate_sweep(tmp_path, trials[:2], reps=50).kept == []
    before = {name: (tmp_path / name).read_bytes() for name in SUMMARY_FILES}
    narrow = aggregate_sweep(tmp_path, trials[2:], reps=50, replace=False)
    assert narrow.kept == sorted(t.name for t in trials[:2]) and narrow.paths == []
    assert narrow.rows[0]["seeds"] == 1  # the table of what it was given, not written
    assert {name: (tmp_path / name).read_bytes() for name in SUMMARY_FILES} == before
    wider = aggregate_sweep(tmp_path, trials, reps=50, replace=False)  # covers them all
    assert wider.kept == [] and wider.rows[0]["seeds"] == 3 and len(wider.paths) == 4
    assert json.loads((tmp_path / "summary.json").read_text())["cells"][0]["seeds"] == 3

    assert cli_trials("0") == trials[:1]
    out = io.StringIO()
    with contextlib.redirect_stdout(out):  # an explicit aggregate of seed 0 rewrites it
        code = main(["sweep", TASK, "--algos", "sac", "--steps", "400", "--seeds", "0",
                     "--reps", "50", "--root", str(tmp_path), "--aggregate-only"])  # fmt: skip
    assert code == 0 and "written:" in out.getvalue()
    assert json.loads((tmp_path / "summary.json").read_text())["cells"][0]["seeds"] == 1


# --------------------------------------------------------------------------- a real sweep


@pytest.fixture(scope="module")
def local_ray():
    """One local Ray for the module: 2 CPUs, no dashboard, no usage report."""
    ray = pytest.importorskip("ray")
    saved = os.environ.get("RAY_USAGE_STATS_ENABLED")
    os.environ["RAY_USAGE_STATS_ENABLED"] = "0"
    ray.init(
        num_cpus=2,
        include_dashboard=False,
        log_to_driver=False,
        logging_level=logging.WARNING,
        object_store_memory=80 * 1024**2,
    )
    yield ray
    ray.shutdown()
    if saved is None:
        os.environ.pop("RAY_USAGE_STATS_ENABLED", None)
    else:
        os.environ["RAY_USAGE_STATS_ENABLED"] = saved


class Killer(threading.Thread):
    """SIGKILLs, once each run has written its first checkpoint and before it finishes, the
    Ray worker of one trial's task and the ``jose train`` process of another's."""

    def __init__(self, run_dirs: list[Path]) -> None:
        super().__init__(daemon=True)
        self.run_dirs = list(run_dirs)
        self.plan = ["worker", "train"]
        self.kills: list[tuple[str, str, int]] = []  # (what, run, checkpoint step)
        self.orphans: list[int] = []  # jose train processes that outlived their worker
        self.done = threading.Event()

    @staticmethod
    def train_process(run_dir: Path):
        import psutil

        for process in psutil.process_iter(["cmdline"]):
            cmdline = process.info["cmdline"] or []
            if "-c" in cmdline and str(run_dir) in cmdline and "train" in cmdline:
                return process
        return None

    def run(self) -> None:
        import psutil

        deadline = time.monotonic() + 240
        while self.plan and not self.done.is_set() and time.monotonic() < deadline:
            for run_dir in list(self.run_dirs):
                manifest = run_dir / "checkpoint" / "manifest.json"
                try:
                    step = json.loads(manifest.read_text())["timesteps"]
                except (OSError, ValueError, KeyError):
                    continue
                if step >= STEPS:  # too late to kill it mid-run
                    self.run_dirs.remove(run_dir)
                    continue
                process = self.train_process(run_dir)
                if process is None:
                    continue
                what = self.plan.pop(0)
                worker = int(process.cmdline()[3])  # _CHILD's argument: the worker's pid
                os.kill(worker if what == "worker" else process.pid, signal.SIGKILL)
                self.kills.append((what, run_dir.name, step))
                self.run_dirs.remove(run_dir)
                if what == "worker":  # its jose train must die with it (PR_SET_PDEATHSIG)
                    _, alive = psutil.wait_procs([process], timeout=15)
                    self.orphans += [p.pid for p in alive]
                break
            time.sleep(0.02)


def test_a_sweep_whose_workers_are_killed_completes_as_the_uninterrupted_one(tmp_path, local_ray):
    trials = tiny_trials()
    twins = tmp_path / "twins"
    report = run_sweep(trials, twins, progress=False, stream=io.StringIO())
    assert report.complete and report.retries == 0, report
    assert [o.status for o in report.outcomes] == ["finished"] * 4

    root = tmp_path / "killed"
    # trial 0: a run killed before its first checkpoint (run.json, one episode row, no
    # checkpoint) must start again cleanly
    first = root / trials[0].name
    first.mkdir(parents=True)
    (first / "logs").mkdir()
    (first / "run.json").write_bytes((twins / trials[0].name / "run.json").read_bytes())
    episodes = (twins / trials[0].name / "episodes.csv").read_text().splitlines(keepends=True)
    (first / "episodes.csv").write_text("".join(episodes[:2]))
    assert trial_status(first, trials[0]) == RESTART
    killer = Killer([root / trial.name for trial in trials[1:]])
    killer.start()
    stream = io.StringIO()
    try:
        report = run_sweep(trials, root, progress=False, stream=stream, retries=2)
    finally:
        killer.done.set()
        killer.join()
    log = stream.getvalue()
    assert [what for what, _, _ in killer.kills] == ["worker", "train"], (killer.kills, log)
    assert killer.orphans == []
    assert report.complete and report.retries == 2, log
    assert log.count("retry 1 of ") == 2 and "killed by SIGKILL" in log, log
    assert "its worker process died" in log, log

    for trial in trials:  # every run is its uninterrupted twin, byte for byte
        for name in ("evaluations.csv", "episodes.csv"):
            ours, theirs = root / trial.name / name, twins / trial.name / name
            assert ours.read_bytes() == theirs.read_bytes(), (trial.name, name)
    for what, name, step in killer.kills:  # resumed from the checkpoint, not from zero
        resumed = sorted((root / TASK / name / "logs").glob("progress-resumed-at-*.csv"))
        assert resumed and int(resumed[0].stem.rsplit("-", 1)[1]) >= step, (what, name)
    assert not list((first / "logs").glob("progress-resumed-at-*.csv"))  # started over
    assert "(restart)" in (root / f"{trials[0].name}.log").read_text()

    # the same sweep through the command line: the same four trials, nothing left to do
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(["sweep", TASK, "--algos", "sac", "--seeds", "0", "1", "--steps", str(STEPS),
                     "--override", "lr=3e-4,1e-3", "--common", " ".join(COMMON[:6]),
                     "--eval-freq", "150", "--eval-episodes", "1", "--checkpoint-freq", "100",
                     "--root", str(root), "--reps", "200", "--no-progress"])  # fmt: skip
    assert code == 0, err.getvalue()
    assert "4 trials: 0 trained now, 4 finished before, 0 failed; 0 retries" in out.getvalue()
    summary = aggregate_sweep(root, trials, reps=200)
    assert summary.markdown in out.getvalue()
    assert [(row["cell"], row["seeds"], row["steps"]) for row in summary.rows] == [
        ("sac-lr3e-4", 2, STEPS),
        ("sac-lr1e-3", 2, STEPS),
    ]
    assert all((root / name).is_file() for name in SUMMARY_FILES)


def test_an_unreachable_cluster_address_is_one_quick_error(tmp_path, capsys):
    """ray.init on an unreachable address retries for minutes; the sweep refuses it at once."""
    start = time.monotonic()
    code = main(
        ["sweep", TASK, "--algos", "sac", "--seeds", "0", "--steps", "100", "--no-progress",
         "--root", str(tmp_path / "sweep"), "--address", "127.0.0.1:1"]
    )  # fmt: skip
    assert code == 2 and time.monotonic() - start < 30
    assert "no Ray cluster answers at 127.0.0.1:1" in capsys.readouterr().err
    assert not (tmp_path / "sweep" / TASK).exists()


def test_a_local_sweeps_trials_run_at_the_drivers_niceness():
    """Ray's raylet adds 15 to its workers' niceness: a local sweep's trials ran at nice 15-19
    and lost their cores to any other process. Started by the sweep, they keep the driver's."""
    import subprocess
    import sys

    code = (
        "import os, ray; from jose_gym.experiments.sweep.ray_connection import _start_ray; "
        "os.environ['RAY_USAGE_STATS_ENABLED'] = '0'; _start_ray(None, 1); "
        "nice = ray.remote(lambda: os.getpriority(os.PRIO_PROCESS, 0)); "
        "print(os.getpriority(os.PRIO_PROCESS, 0), ray.get(nice.remote()), "
        "'RAY_worker_niceness' in os.environ); ray.shutdown()"
    )
    done = subprocess.run(
        ["nice", "-n", "3", sys.executable, "-c", code],
        capture_output=True, text=True, timeout=180, check=True,
    )  # fmt: skip
    driver, worker, left = done.stdout.split()[-3:]
    assert int(driver) >= 3 and worker == driver and left == "False", done.stdout
