"""The power of the probability-of-improvement test (jose_gym.experiments.power) and the
benchmark that tabulates it by seeds (benchmarks/seeds_needed.py)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from jose_gym.experiments.power import improvement_power


def _power_by_explicit_resampling(x, y, seeds, experiments, reps, seed):
    """The same simulation written out: draw each experiment's runs, resample their indices,
    and count every pair of each resample (no multinomial counts, no win table)."""
    draws = np.random.default_rng(seed)
    cleared = 0
    for _ in range(experiments):
        xs, ys = draws.choice(x, seeds), draws.choice(y, seeds)
        a = xs[draws.integers(0, seeds, (reps, seeds))][:, :, None]
        b = ys[draws.integers(0, seeds, (reps, seeds))][:, None, :]
        boot = ((a > b) + 0.5 * (a == b)).mean(axis=(1, 2))
        cleared += np.percentile(boot, 2.5) > 0.5
    return cleared / experiments


def test_separated_cells_always_separate_and_level_ones_never():
    found = improvement_power([5.0, 6.0, 7.0], [0.0, 1.0], seeds=4, experiments=30, reps=100)
    assert (found.power, found.median_interval, found.seeds) == (1.0, (1.0, 1.0), 4)
    tied = improvement_power([2.0, 2.0], [2.0], seeds=6, experiments=30, reps=100)
    assert (tied.power, tied.median_interval) == (0.0, (0.5, 0.5))
    reverse = improvement_power([0.0, 1.0], [5.0, 6.0], seeds=6, experiments=30, reps=100)
    assert reverse.power == 0.0 and reverse.median_interval == (0.0, 0.0)


def test_power_matches_an_explicit_resampling_of_the_pairs():
    gen = np.random.default_rng(4)
    x, y = gen.normal(1.0, 1.0, 10), gen.normal(0.0, 1.0, 10)
    found = improvement_power(x, y, seeds=12, experiments=600, reps=500, seed=1)
    reference = _power_by_explicit_resampling(x, y, 12, 600, 500, seed=2)
    assert 0.15 < reference < 0.85  # about 0.31: an effect the test can miss or find
    assert found.power == pytest.approx(reference, abs=0.08)  # 0.08: 3 s.e. of the difference


def test_same_distribution_rarely_separates():
    """Level cells: a CI above 0.5 is a false separation, about 2.5 % of experiments."""
    gen = np.random.default_rng(7)
    x, y = gen.normal(0.0, 1.0, 300), gen.normal(0.0, 1.0, 300)
    found = improvement_power(x, y, seeds=10, experiments=400, reps=500, seed=0)
    assert found.power < 0.08
    low, high = found.median_interval
    assert low < 0.5 < high


def test_more_seeds_separate_a_real_effect_more_often():
    gen = np.random.default_rng(3)
    x, y = gen.normal(0.5, 1.0, 40), gen.normal(0.0, 1.0, 40)
    few = improvement_power(x, y, seeds=5, experiments=200, reps=400)
    many = improvement_power(x, y, seeds=40, experiments=200, reps=400)
    assert many.power > few.power + 0.3
    assert many.median_interval[1] - many.median_interval[0] < (
        few.median_interval[1] - few.median_interval[0]
    )


@pytest.mark.parametrize(
    ("x", "seeds", "match"),
    [([], 5, "at least one score"), ([1.0, np.nan], 5, "only finite"), ([1.0], 1, "at least 2")],
)
def test_bad_input_names_the_problem(x, seeds, match):
    with pytest.raises(ValueError, match=match):
        improvement_power(x, [0.0, 1.0], seeds=seeds)


@pytest.fixture(scope="module")
def seeds_needed(benchmark_script):
    return benchmark_script("seeds_needed")


def _comparison(folder: Path, cells: dict[str, list[float]]) -> None:
    runs = {
        label: [{"name": f"{label}-s{i}", "seed": i, "solved_auc": v} for i, v in enumerate(vals)]
        for label, vals in cells.items()
    }
    folder.mkdir()
    (folder / "comparison.json").write_text(json.dumps({"runs": runs}))


def test_the_benchmark_tabulates_power_from_the_folders_runs(seeds_needed, tmp_path, capsys):
    folder = tmp_path / "task"
    _comparison(folder, {"a": [0.9, 0.8, 0.95], "b": [0.1, 0.2, 0.15], "c": [0.9, 0.85, 0.8]})
    out = tmp_path / "out"
    argv = [str(folder), "--reference", "a", "--seeds", "3", "6", "--experiments", "20"]
    assert seeds_needed.main([*argv, "--reps", "100", "--out", str(out)]) == 0
    record = json.loads((out / "seeds_needed.json").read_text())
    assert list(record["power"]) == ["b", "c"]  # every other cell by default
    assert [row["power"] for row in record["power"]["b"]] == [1.0, 1.0]
    assert all(row["power"] < 1.0 for row in record["power"]["c"])
    assert (out / "seeds_needed.png").stat().st_size > 0
    assert "| b | 6 | 1.00 | [1.00, 1.00] |" in (out / "seeds_needed.md").read_text()
    assert "written: " in capsys.readouterr().out


def test_the_benchmark_names_a_missing_cell(seeds_needed, tmp_path, capsys):
    folder = tmp_path / "task"
    _comparison(folder, {"a": [1.0, 2.0], "b": [0.0, 1.0]})
    argv = [str(folder), "--reference", "a", "--over", "nope", "--out", str(tmp_path / "o")]
    assert seeds_needed.main(argv) == 1
    assert "no cell nope in the comparison (cells: a, b)" in capsys.readouterr().err
