"""Damaged run directories: every ``jose`` verb that reads one fails in one clear line.

One tiny real run (SAC on MuscleFinger, the cheapest stack of tests/test_training.py) and a
twin of another seed are made once per module; each case copies the run, damages one file
(truncated, emptied, one bit flipped, replaced by the twin's, deleted, or edited) and runs
the verbs that read that file: ``jose train --resume``, ``jose eval`` and ``jose plot``. Each
must exit non-zero with a single stderr line that names the file, and no traceback.

Which verb reads which file: ``jose train --resume`` every one (the CSVs too: it checks them
against the sizes and hashes the checkpoint's manifest recorded, then cuts them back to
those); ``jose eval`` ``run.json`` and the checkpoint's agent, normaliser, state and manifest
(not the replay buffer, nor the CSVs); ``jose plot`` ``run.json`` (its run id against the
manifest's) and the CSVs (against the manifest's records). A SAR run's ``synergies.npz`` is
read by the resume and the evaluation; an older run's pickled ``synergies.pkl`` is refused by
both, with how to convert it.
"""

from __future__ import annotations

import contextlib
import io
import json
import pickle
import shutil
from pathlib import Path

import pytest

from jose_gym.baselines import convert_legacy_synergies, load_synergies
from jose_gym.cli import main
from jose_gym.experiments import checkpoint as ckpt
from jose_gym.experiments.factory import resolve_task
from jose_gym.experiments.run import RunSpec, fallback_warning, start_run

pytestmark = pytest.mark.usefixtures("one_torch_thread")

resolve_task("MuscleFinger")  # imports MyoSuite, Gymnasium-Robotics: their notices on stderr now

TINY = {"learning_starts": 100, "batch_size": 32, "policy_kwargs": {"net_arch": [32]}}

RESUME = ("train", "--resume", "--out", "{run}", "--no-progress")
EVAL = ("eval", "{run}", "--episodes", "1")
PLOT = ("plot", "{run}", "--out", "{run}/../plot.png")

FILES = {  # file -> the verbs that read it
    "run.json": (RESUME, EVAL, PLOT),
    "checkpoint/agent.zip": (RESUME, EVAL),
    "checkpoint/vecnormalize.pkl": (RESUME, EVAL),
    "checkpoint/state.pkl": (RESUME, EVAL),
    "checkpoint/manifest.json": (RESUME, EVAL),
    "checkpoint/replay.npz": (RESUME,),
    "evaluations.csv": (RESUME, PLOT),
    "episodes.csv": (RESUME, PLOT),
}


def _spec(seed: int, algo: str = "sac") -> RunSpec:
    return RunSpec(
        "MuscleFinger",
        algo,
        seed=seed,
        total_timesteps=200,
        eval_freq=0,
        eval_episodes=1,
        checkpoint_freq=200,
        agent_kwargs=TINY,
        play_steps=300,
        n_synergies=3,
    )


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> tuple[Path, Path]:
    """A finished tiny run, and another seed's (whose files replace the first's)."""
    root = tmp_path_factory.mktemp("runs")
    return start_run(root / "a", _spec(1), progress=False), start_run(
        root / "b", _spec(2), progress=False
    )


def _truncate(path: Path, other: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def _empty(path: Path, other: Path) -> None:
    path.write_bytes(b"")


def _flip(path: Path, other: Path) -> None:
    data = bytearray(path.read_bytes())
    # run.json's middle may lie in a free-text field (the start time): flip its first byte
    where = 0 if path.name == "run.json" else len(data) // 2
    data[where] ^= 0x01
    path.write_bytes(bytes(data))


def _replace(path: Path, other: Path) -> None:
    shutil.copyfile(other, path)


def _delete(path: Path, other: Path) -> None:
    path.unlink()


DAMAGE = {
    "truncated": _truncate,
    "emptied": _empty,
    "bit-flipped": _flip,
    "another run's": _replace,
    "deleted": _delete,
}


def run_cli(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(list(argv))
    return code, out.getvalue(), err.getvalue()


def _copy(runs, tmp_path: Path) -> tuple[Path, Path]:
    mine, other = runs
    run = tmp_path / "run"
    shutil.copytree(mine, run)
    return run, other


def _assert_refused(verb: tuple[str, ...], run: Path, name: str, damage: str = "") -> None:
    argv = [part.format(run=run) for part in verb]
    code, _, err = run_cli(*argv)
    lines = err.strip().splitlines()
    assert code != 0, f"jose {' '.join(argv)} exited 0 on a damaged {name}"
    assert "Traceback" not in err
    assert len(lines) == 1, f"jose {verb[0]}: expected one line, got:\n{err}"
    assert Path(name).name in lines[0], f"jose {verb[0]} does not name {name}: {lines[0]}"
    assert lines[0].startswith(f"jose {verb[0]}: error: ")
    if damage == "deleted" and name.startswith("checkpoint/"):  # not "stopped before ..."
        assert f"{name} is missing" in lines[0] and "first checkpoint" not in lines[0]


@pytest.mark.parametrize("damage", list(DAMAGE))
@pytest.mark.parametrize("name", list(FILES))
def test_a_damaged_file_is_named_by_every_verb_that_reads_it(runs, tmp_path, name, damage):
    run, other = _copy(runs, tmp_path)
    DAMAGE[damage](run / name, other / name)
    for verb in FILES[name]:
        _assert_refused(verb, run, name, damage)


def _edit(run: Path, change) -> None:
    meta = json.loads((run / "run.json").read_text())
    change(meta)
    (run / "run.json").write_text(json.dumps(meta))


EDITS = {
    "a seed of the wrong type": lambda meta: meta["spec"].update(seed="one"),
    "a spec that is not an object": lambda meta: meta.update(spec=[1, 2]),
    "another budget than the checkpoint's": lambda meta: meta["spec"].update(total_timesteps=300),
    "another run id": lambda meta: meta.update(run_id="0" * 32),
}


@pytest.mark.parametrize("edit", list(EDITS))
def test_an_edited_run_json_is_named(runs, tmp_path, edit):
    run, _ = _copy(runs, tmp_path)
    _edit(run, EDITS[edit])
    for verb in (RESUME, EVAL):
        _assert_refused(verb, run, "run.json")


@pytest.mark.parametrize("damage", ["truncated", "emptied", "deleted"])
@pytest.mark.parametrize(
    "name", [n for n in FILES if n.startswith("checkpoint/") and "manifest" not in n]
)
def test_a_run_of_an_older_jose_gym_without_checksums_still_names_the_file(
    runs, tmp_path, name, damage
):
    """No manifest and no run id (as an older jose_gym wrote them): each reader names its
    file itself (AssertionError, UnpicklingError, BadZipFile ... before)."""
    run, other = _copy(runs, tmp_path)
    (run / "checkpoint" / "manifest.json").unlink()
    _edit(run, lambda meta: meta.pop("run_id"))
    DAMAGE[damage](run / name, other / name)
    _assert_refused(RESUME, run, name, damage)


def test_an_intact_copy_still_resumes_evaluates_and_plots(runs, tmp_path):
    run, _ = _copy(runs, tmp_path)
    for verb in (RESUME, EVAL, PLOT):
        code, _, err = run_cli(*[part.format(run=run) for part in verb])
        assert code == 0, err
    assert fallback_warning(run) is None  # SAC has no precoder: nothing to warn about
    assert ckpt.checkpoint_path(run) == run / "checkpoint"


@pytest.fixture(scope="module")
def sar_runs(tmp_path_factory) -> tuple[Path, Path]:
    """A finished tiny SAR run and another seed's: their ``synergies.npz`` differ."""
    root = tmp_path_factory.mktemp("sar")
    return start_run(root / "a", _spec(1, "sar"), progress=False), start_run(
        root / "b", _spec(2, "sar"), progress=False
    )


@pytest.mark.parametrize("damage", list(DAMAGE))
def test_a_damaged_synergies_file_is_named_by_the_resume_and_the_evaluation(
    sar_runs, tmp_path, damage
):
    run, other = _copy(sar_runs, tmp_path)
    DAMAGE[damage](run / "synergies.npz", other / "synergies.npz")
    for verb in (RESUME, EVAL):
        _assert_refused(verb, run, "synergies.npz", damage)


def test_a_run_with_pickled_synergies_is_refused_until_they_are_converted(sar_runs, tmp_path):
    """An older jose_gym pickled a run's synergies to ``synergies.pkl`` (and its manifest
    recorded that file): the resume and the evaluation refuse it unread, in one line saying
    how to convert it; once converted (the file trusted), the run resumes and evaluates."""
    run, _ = _copy(sar_runs, tmp_path)
    legacy = run / "synergies.pkl"
    legacy.write_bytes(pickle.dumps(load_synergies(run / "synergies.npz"), pickle.HIGHEST_PROTOCOL))
    (run / "synergies.npz").unlink()
    manifest_file = run / "checkpoint" / "manifest.json"
    manifest = json.loads(manifest_file.read_text())
    manifest["run_files"] = {"synergies.pkl": ckpt._sha256(legacy)}
    manifest["sha256"] = ckpt._manifest_digest(manifest)
    manifest_file.write_text(json.dumps(manifest, indent=2))
    for verb in (RESUME, EVAL):
        _assert_refused(verb, run, "synergies.pkl")
        _, _, err = run_cli(*[part.format(run=run) for part in verb])
        assert "runs whatever code" in err and "convert_legacy_synergies(" in err
    assert not (run / "synergies.npz").exists()
    convert_legacy_synergies(legacy, trust=True)
    for verb in (RESUME, EVAL):
        code, _, err = run_cli(*[part.format(run=run) for part in verb])
        assert code == 0, err


def test_a_csv_with_rows_after_the_checkpoint_or_a_cut_line_still_resumes_and_plots(runs, tmp_path):
    """What a kill leaves in the CSVs (rows of steps past the checkpoint, a last line cut
    short) is no damage: the plot reads it, the resume cuts it back to the checkpoint's bytes."""
    run, _ = _copy(runs, tmp_path)
    kept = {name: (run / name).read_bytes() for name in ("evaluations.csv", "episodes.csv")}
    with open(run / "episodes.csv", "ab") as file:
        file.write(b"300,-1.5,0.0,100,0\n350,-2")
    for verb in (PLOT, RESUME):
        code, _, err = run_cli(*[part.format(run=run) for part in verb])
        assert code == 0, err
    assert {name: (run / name).read_bytes() for name in kept} == kept
