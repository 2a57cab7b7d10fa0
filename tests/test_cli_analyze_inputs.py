"""Bad input to ``jose analyze``: a table of bad command lines, each refused with exit code 2
and one stderr line naming the problem, and a fuzz of command lines drawn from analyze's own
options, values and junk, none of which may end in a traceback."""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import matplotlib.figure
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

import jose_gym  # noqa: F401  (registers the ids)
from jose_gym.cli import main
from jose_gym.cli.analyze import ANALYSES
from jose_gym.dynamics import ControlAffineDynamics, save_dynamics
from jose_gym.experiments.run import RunSpec
from jose_gym.experiments.run_directory import DYNAMICS_SNAPSHOTS_DIR, dynamics_snapshot_name

FINGER_SIZES = {"state_dim": 13, "target_dim": 3, "action_dim": 7}


def _fake_run(folder: Path, task: str) -> Path:
    """A run directory holding only the ``run.json`` of a run on ``task``: all that ``jose
    analyze`` reads before it refuses a run of another body, or a bad ``--device``."""
    folder.mkdir(parents=True)
    spec = RunSpec(task, "sac", total_timesteps=100, eval_freq=0, checkpoint_freq=100)
    (folder / "run.json").write_text(json.dumps({"run_id": "0" * 32, "spec": spec.to_json()}))
    return folder


@pytest.fixture(scope="module")
def places(tmp_path_factory) -> dict[str, str]:
    """Paths the command lines name: runs, checkpoints and files that do not fit."""
    root = tmp_path_factory.mktemp("analyze_inputs")
    torch.manual_seed(0)
    model = ControlAffineDynamics(**FINGER_SIZES, rank=2, hidden_sizes=(8,), dropout=(0.2,))
    snapshots = root / "josepi_run"
    save_dynamics(
        model,
        snapshots / DYNAMICS_SNAPSHOTS_DIR / dynamics_snapshot_name(0),
        metadata={"task": "JoSE-MuscleFinger-Muscles-v0"},
    )
    (root / "not_a_run").mkdir()
    (root / "text.pt").write_text("not a checkpoint")
    (root / "a_file").write_text("a file, not a folder")
    return {
        "root": str(root),
        "out": str(root / "out"),
        "finger checkpoint": str(save_dynamics(model, root / "finger.pt")),
        "snapshots run": str(snapshots),
        "pen run": str(_fake_run(root / "pen_run", "JoSE-PenTwirl-Muscles-v0")),
        "finger run without checkpoint": str(
            _fake_run(root / "finger_run", "JoSE-MuscleFinger-Muscles-v0")
        ),
        "not a run": str(root / "not_a_run"),
        "missing": str(root / "no_such_thing"),
        "text file": str(root / "text.pt"),
        "file": str(root / "a_file"),
        "under a file": str(root / "a_file" / "out"),
    }


def _analyze(argv: list[str]) -> tuple[int, str]:
    """``jose analyze *argv`` in this process: (exit code, stderr)."""
    with (
        contextlib.redirect_stdout(io.StringIO()),
        contextlib.redirect_stderr(io.StringIO()) as err,
    ):
        code = main(["analyze", *argv])
    return code, err.getvalue()


# --------------------------------------------------------------------------- the table

FINGER = ["contact", "MuscleFinger"]
RUN = ["--policy", "run", "--run"]

BAD_COMMAND_LINES = {
    "unknown analysis": (
        ["contakt", "MuscleFinger"],
        "invalid choice: 'contakt' (did you mean 'contact'?)",
    ),
    "missing task": (["contact"], "the following arguments are required: TASK"),
    "unknown task": (["contact", "NoSuchTask"], "unknown task 'NoSuchTask'"),
    "not a muscle body": (["contact", "CartPole-v1"], "no MuJoCo model and data"),
    "--policy run without --run": ([*FINGER, "--policy", "run"], "--policy run needs --run RUN"),
    "--run without --policy run": (
        [*FINGER, "--run", "{not a run}"],
        "--run applies to --policy run, not to --policy pink",
    ),
    "--run of a folder that is not a run": (
        [*FINGER, *RUN, "{not a run}"],
        "is not a run directory (no run.json)",
    ),
    "--run of a missing folder": ([*FINGER, *RUN, "{missing}"], "is not a run directory"),
    "--run of another body": (
        [*FINGER, *RUN, "{pen run}"],
        "was trained on JoSE-PenTwirl-Muscles-v0, whose body is not that of the analysed task",
    ),
    "--run without a checkpoint": (
        [*FINGER, *RUN, "{finger run without checkpoint}"],
        "finger_run has no checkpoint",
    ),
    "--device without --policy run": (
        [*FINGER, "--device", "cpu"],
        "--device applies to --policy run, not to --policy pink",
    ),
    "--device that is not a device": (
        [*FINGER, *RUN, "{finger run without checkpoint}", "--device", "junk"],
        "--device: device 'junk' is not a device name",
    ),
    "--steps 0": ([*FINGER, "--steps", "0"], "--steps: must be a positive integer, got 0"),
    "--steps negative": ([*FINGER, "--steps", "-3"], "--steps: must be a positive integer"),
    "--steps not a number": ([*FINGER, "--steps", "many"], "--steps: expected a positive integer"),
    "--rollouts 0": ([*FINGER, "--rollouts", "0"], "--rollouts: must be a positive integer"),
    "--rollouts negative": (
        ["episode", "MuscleFinger", "--rollouts", "-1"],
        "--rollouts: must be a positive integer",
    ),
    "--rollouts not a number": (
        [*FINGER, "--rollouts", "2.5"],
        "--rollouts: expected a positive integer",
    ),
    "--steps and --rollouts": (
        [*FINGER, "--steps", "5", "--rollouts", "1"],
        "not allowed with argument",
    ),
    "--seed negative": ([*FINGER, "--seed", "-1"], "--seed: a seed lies in [0, 2**64 - 1]"),
    "--seed too large": ([*FINGER, "--seed", str(2**64)], "--seed: a seed lies in [0, 2**64 - 1]"),
    "--seed not a number": ([*FINGER, "--seed", "x"], "--seed: expected a seed (an integer)"),
    "--mc-seed too large": (
        [*FINGER, "--mc-seed", str(10**23)],
        "--mc-seed: a seed lies in [0, 2**64 - 1]",
    ),
    "--samples 1": ([*FINGER, "--samples", "1"], "--samples: must be at least 2"),
    "--samples 0": ([*FINGER, "--samples", "0"], "--samples: must be a positive integer"),
    "--bootstrap 0": (
        ["calibration", "MuscleFinger", "--bootstrap", "0"],
        "--bootstrap: must be a positive integer",
    ),
    "--episode negative": (
        ["episode", "MuscleFinger", "--episode", "-1"],
        "--episode: must be an integer >= 0, got -1",
    ),
    "--rank 0": ([*FINGER, "--rank", "0"], "--rank: must be a positive integer"),
    "--threads 0": ([*FINGER, "--threads", "0"], "--threads: must be a positive integer"),
    "--threads far above the cores": (
        [*FINGER, "--threads", "100000"],
        "--threads: must be at most",
    ),
    "--dynamics missing": ([*FINGER, "--dynamics", "{missing}"], "no such file"),
    "--dynamics a folder": ([*FINGER, "--dynamics", "{not a run}"], "give a checkpoint path"),
    "--dynamics not a checkpoint": (
        [*FINGER, "--dynamics", "{text file}"],
        "as a torch checkpoint: the file is corrupted",
    ),
    "--dynamics of another body": (
        [*FINGER, "--dynamics", "pentwirl_rank15"],
        "state_dim: expected 13, found 97",
    ),
    "--out a file": ([*FINGER, "--out", "{file}"], "is a file, not a folder; give a folder"),
    "--out under a file": ([*FINGER, "--out", "{under a file}"], "a_file is a file, not a folder"),
    "--runs missing": (
        ["training", "MuscleFinger", "--runs", "{missing}"],
        "no_such_thing is neither a run directory",
    ),
    "training without --runs": (
        ["training", "MuscleFinger"],
        "the following arguments are required: --runs",
    ),
    "an option of jose train": (
        [*FINGER, "--algo", "sac"],
        "jose analyze contact: error: unrecognized argument '--algo'",
    ),
    "--runs to contact": ([*FINGER, "--runs", "{snapshots run}"], "(did you mean '--run'?)"),
    "--dynamics to training": (
        ["training", "MuscleFinger", "--runs", "{snapshots run}", "--dynamics", "x"],
        "jose analyze training: error: unrecognized argument '--dynamics'",
    ),
    "--policy run to training": (
        ["training", "MuscleFinger", "--runs", "{snapshots run}", "--policy", "run"],
        "--policy: invalid choice: 'run'",
    ),
}


@pytest.mark.parametrize(
    ("argv", "message"), BAD_COMMAND_LINES.values(), ids=list(BAD_COMMAND_LINES)
)
def test_a_bad_command_line_exits_2_with_one_line_naming_the_problem(argv, message, places):
    argv = [token.format_map(places) for token in argv]
    # the tail comes first, so that an --out of the case's own overrides it
    code, err = _analyze([*argv[:2], "--out", places["out"], "--no-progress", *argv[2:]])
    assert code == 2, err
    lines = [line for line in err.splitlines() if message in line]
    assert lines, err
    assert lines[0].startswith("jose analyze"), err
    assert "Traceback" not in err


# --------------------------------------------------------------------------- the fuzz

_JUNK = ["x", "-", "--", "--=", "-1", "3", "", "é", "--no-such-option", "--steps=0", "--seed="]
_JUNK_GROUPS = [
    *([junk] for junk in _JUNK),
    ["--stochastic"],
    ["-h"],
    ["--algo", "sac"],  # jose train's
    ["--states", "3"],  # jose check's
    ["--episodes", "3"],  # jose eval's
]
_SIZES = ("--steps", "--rollouts")


def _option_values(places: dict[str, str], name: str) -> dict[str, tuple[list[str], list[str]]]:
    """The options of ``jose analyze NAME``, each with (good values, bad values); no size that
    makes a long run."""
    paths = [places[place] for place in ("not a run", "missing", "text file", "file")]
    options = {
        "--steps": (["1", "3"], ["0", "-2", "many", "2.5", ""]),
        "--rollouts": (["1"], ["0", "-1", "many"]),
        "--seed": (["0", "7"], ["-1", "x", str(2**64)]),
        "--mc-seed": (["0", "5"], ["-3", "1e3"]),
        "--samples": (["2", "3"], ["1", "0", "lots"]),
        "--rank": (["1", "2"], ["0", "9", "full"]),
        "--fingertips": (["distal", "distal,proximal", ","], ["nosuchbody"]),
        "--threads": (["1"], ["0", "100000"]),
        "--out": ([places["out"]], [places["file"], places["under a file"]]),
    }
    if name == "training":
        options["--runs"] = ([places["snapshots run"]], paths)
        options["--policy"] = (["pink", "uniform", "latent"], ["run", "brown"])
        return options
    options["--dynamics"] = (
        [places["finger checkpoint"], "musclefinger_rank3"],
        ["pentwirl_rank15", *paths],
    )
    options["--policy"] = (["pink", "uniform", "latent"], ["run", "brown"])
    runs = [places["pen run"], places["finger run without checkpoint"], *paths]
    options["--run"] = ([], runs)
    options["--device"] = (["auto"], ["cpu", "junk"])  # --policy run's only
    if name == "calibration":
        options["--bootstrap"] = (["5"], ["0"])
    if name == "episode":
        options["--episode"] = (["0"], ["-1", "99", "x"])
    return options


def _command_lines(places: dict[str, str], name: str) -> st.SearchStrategy[list[str]]:
    """``jose analyze NAME TASK`` argv lists: sized small (``--steps 3``, ``--samples 2``)
    unless the draw sizes them, then good options, maybe one bad value, and maybe junk."""
    options = _option_values(places, name)

    def pairs(which: int) -> st.SearchStrategy[list[str]]:
        """An option with one of its good (``which=0``) or bad (``1``) values."""
        return st.sampled_from(
            [
                [option, value]
                for option, values in sorted(options.items())
                for value in values[which]
            ]
        )

    def assemble(task: str, good: list[list[str]], bad: list[str], junk: list[str]):
        tokens = [token for group in (*good, bad, junk) for token in group]
        tail = ["--out", places["out"], "--no-progress"]
        if not any(token.startswith(_SIZES) for token in tokens):
            tail += ["--steps", "3"]
        if "--samples" not in tokens:
            tail += ["--samples", "2"]
        if name == "calibration" and "--bootstrap" not in tokens:
            tail += ["--bootstrap", "5"]
        if name == "training" and "--runs" not in tokens:
            tail += ["--runs", places["snapshots run"]]
        return [name, task, *tail, *tokens]  # the tail first: a drawn --out overrides it

    return st.builds(
        assemble,
        st.sampled_from(["MuscleFinger", "MuscleFinger", "JoSE-MuscleFinger-v0", "CartPole-v1"]),
        st.lists(pairs(0), max_size=2),
        st.one_of(st.just([]), pairs(1), pairs(1)),
        st.one_of(st.just([]), st.just([]), st.sampled_from(_JUNK_GROUPS)),
    )


def _stub_savefig(figure, file, **kwargs):
    file.write(b"\x89PNG stub")


def test_fuzzed_command_lines_run_or_exit_2_without_a_traceback(places, monkeypatch):
    # drawing a PNG takes seconds; the fuzz checks the command line, not the pictures
    # (tests/test_analysis.py checks those)
    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", _stub_savefig)

    @settings(max_examples=40, deadline=None)
    @given(argv=st.sampled_from(list(ANALYSES)).flatmap(lambda name: _command_lines(places, name)))
    def check(argv):
        code, err = _analyze(argv)
        assert code in (0, 2), (argv, err)
        assert "Traceback" not in err, (argv, err)
        if code == 2:
            assert any(line.startswith("jose analyze") for line in err.splitlines()), err

    check()
