"""``jose compare``: finished runs by label, filters, the files it writes, its usage errors."""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import numpy as np
import pytest

from jose_gym.cli import main
from jose_gym.experiments.comparison import compare_runs
from jose_gym.experiments.results import find_runs
from jose_gym.experiments.run_directory import (
    EVALUATION_COLUMNS,
    EVALUATIONS_FILE,
    RUN_FILE,
)

STEPS = 3000


def run_cli(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(list(argv))
    return code, out.getvalue(), err.getvalue()


def write_run(folder: Path, label: str, seed: int, returns, solved, total=STEPS) -> Path:
    """A run directory as ``jose train`` leaves it, evaluated every 1000 steps."""
    run = folder / f"{label}-s{seed}"
    run.mkdir(parents=True)
    meta = {"task": "T", "algo": "sac", "seed": seed, "label": label, "total_timesteps": total}
    (run / RUN_FILE).write_text(json.dumps(meta))
    rows = [
        f"{1000 * (i + 1)},{ret},0.0,{sol},0.0,1\n"
        for i, (ret, sol) in enumerate(zip(returns, solved, strict=True))
    ]
    (run / EVALUATIONS_FILE).write_text(",".join(EVALUATION_COLUMNS) + "\n" + "".join(rows))
    return run


@pytest.fixture
def runs(tmp_path: Path) -> Path:
    """Eleven seeds of ``jose`` ahead of ``raw``, three of ``pca``, one ``jose`` still going."""
    draws = np.random.default_rng(0)
    folder = tmp_path / "runs"
    for label, shift, seeds in (("jose", 1.0, 11), ("raw", 0.0, 11), ("pca", 0.5, 3)):
        for seed in range(seeds):
            write_run(folder, label, seed, draws.normal(shift, 1, 3), draws.uniform(0, 1, 3))
    write_run(folder, "jose", 11, [9.0], [1.0])  # 1000 of 3000 steps: left out
    return folder


def test_compare_writes_what_compare_runs_writes_over_the_finished_runs(runs, monkeypatch):
    monkeypatch.chdir(runs)  # the default --out
    code, out, err = run_cli("compare", str(runs), "--reference", "jose", "--reps", "300")
    assert code == 0, err
    assert "left out 1 unfinished run (" in out and "jose-s11: 1000 / 3000" in out
    data = json.loads((runs / "comparison.json").read_text())
    assert [row["seed"] for row in data["runs"]["jose"]] == list(range(11))
    finished = [r for r in find_runs(runs) if r.seed != 11 or r.label != "jose"]
    expected = compare_runs(finished, runs.parent / "direct", references="jose", reps=300)
    assert data["improvement"]["jose"] == {
        label: {score: list(v) for score, v in by.items()}
        for label, by in expected.improvement["jose"].items()
    }
    assert expected.markdown in out
    assert (runs / "comparison.png").stat().st_size > 10_000


def test_compare_keeps_the_labels_and_seeds_asked_for(runs, tmp_path):
    out_dir = tmp_path / "out"
    code, out, err = run_cli(
        "compare", str(runs), "--reference", "jose", "--labels", "raw", "jose",
        "--seeds", "0", "1", "2", "--reps", "200", "--out", str(out_dir),
    )  # fmt: skip
    assert code == 0, err
    data = json.loads((out_dir / "comparison.json").read_text())
    assert list(data["cells"]) == ["raw", "jose"]  # the order given
    assert all(row["seeds"] == [0, 1, 2] for row in data["cells"].values())
    assert "left out" not in out  # seed 11 was not asked for
    assert not (runs / "comparison.json").exists()


def test_compare_usage_errors_name_the_problem(runs, tmp_path):
    code, _, err = run_cli("compare", str(runs), "--reference", "josepi", "--reps", "50")
    assert code == 2 and "no finished run is labelled 'josepi'" in err and "jose" in err
    code, _, err = run_cli(
        "compare", str(runs), "--reference", "jose", "--labels", "sar", "--reps", "50"
    )
    assert code == 2 and "no run is labelled 'sar'; labels found: jose, pca, raw" in err
    code, _, err = run_cli("compare", str(tmp_path / "nowhere"), "--reference", "jose")
    assert code == 2 and "nowhere" in err
    code, _, err = run_cli("compare", str(runs), "--reps", "10")
    assert code == 2 and "give --reference LABEL" in err and "--per-run" in err
    code, _, err = run_cli("compare", str(runs), "--reference", "jose", "--reps", "0")
    assert code == 2 and "--reps" in err


def test_per_run_prints_each_finished_runs_scores_and_writes_nothing(runs, monkeypatch):
    monkeypatch.chdir(runs)
    code, out, err = run_cli(
        "compare", str(runs), "--labels", "pca", "jose", "--seeds", "0", "1", "2", "11",
        "--per-run",
    )  # fmt: skip
    assert code == 0, err
    assert "jose-s11: 1000 / 3000" in out  # unfinished: named, not scored
    rows = [line.split(" | ") for line in out.splitlines() if line.startswith(("| pca", "| jose"))]
    assert [(row[0], row[1]) for row in rows] == [
        ("| pca", "0"), ("| pca", "1"), ("| pca", "2"),
        ("| jose", "0"), ("| jose", "1"), ("| jose", "2"),
    ]  # fmt: skip
    by_run = {(r.label, r.seed): r for r in find_runs(runs)}
    for row in rows:
        evaluations = by_run[(row[0].removeprefix("| "), int(row[1]))].evaluations
        assert float(row[3]) == pytest.approx(evaluations.return_mean.mean(), abs=0.5)
        assert float(row[5]) == pytest.approx(evaluations.solved_mean.mean(), abs=5e-4)
        assert row[6] == "1000 |"  # every fixture run solves at its first evaluation
    assert not list(runs.glob("comparison.*"))
