"""Probability of improvement, performance profiles and the comparison against a reference."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest

from jose_gym.experiments.comparison import (
    SCORES,
    compare_runs,
    first_solved,
    per_run_markdown,
    read_improvement,
    run_scores,
)
from jose_gym.experiments.results import Episodes, Evaluations, RunRecord
from jose_gym.experiments.statistics import (
    improvement_probability,
    interval_estimates,
    iqm,
    performance_profiles,
    probability_of_improvement,
    rliable_version,
)

rng = np.random.default_rng(0)


def _brute_force_improvement(x, y):
    """P(X > Y) + P(X = Y) / 2 by counting every pair."""
    wins = sum(1.0 if a > b else 0.5 if a == b else 0.0 for a, b in itertools.product(x, y))
    return wins / (len(x) * len(y))


@pytest.mark.parametrize("trial", range(5))
def test_improvement_probability_counts_pairs_ties_as_half(trial):
    x = rng.integers(0, 4, 5 + trial).astype(float)  # small integers: many ties
    y = rng.integers(0, 4, 4).astype(float)
    assert improvement_probability(x, y) == pytest.approx(_brute_force_improvement(x, y))
    assert improvement_probability(x, y) + improvement_probability(y, x) == pytest.approx(1.0)


def test_probability_of_improvement_is_rliables_with_a_bootstrap_interval():
    x, y = rng.normal(0.5, 1, 7), rng.normal(0.0, 1, 6)
    (point, low, high), backend = probability_of_improvement(x, y, reps=2000, seed=3)
    assert backend.startswith("rliable") and rliable_version() in backend
    assert point == pytest.approx(_brute_force_improvement(x, y))
    assert 0.0 <= low <= point <= high <= 1.0 and high - low > 0.1
    again, _ = probability_of_improvement(x, y, reps=2000, seed=3)
    assert again == (point, low, high)


@pytest.mark.parametrize("ties", [False, True])
def test_probability_of_improvement_is_bit_for_bit_rliables_own_metric(ties):
    """Our statistic in rliable's bootstrap against ``rliable.metrics``' own, seeded alike."""
    from rliable import metrics

    from jose_gym.experiments import statistics

    if ties:
        x, y = rng.integers(0, 4, 9) / 4.0, rng.integers(0, 3, 7) / 4.0
    else:
        x, y = rng.normal(0.3, 1, 9), rng.normal(0.0, 1, 7)
    found, backend = probability_of_improvement(x, y, reps=300, seed=5)
    adapt = "adapted" in backend
    with statistics._rliable(5, adapt) as rly:
        points, intervals = rly.get_interval_estimates(
            {"pair": [x[:, None], y[:, None]]},
            lambda a, b: np.array([metrics.probability_of_improvement(a, b)]),
            reps=300,
            random_state=np.random.RandomState(5),
        )
    assert found == (float(points["pair"][0]), *map(float, intervals["pair"][:, 0]))


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 7, 8, 10, 11, 20, 25])
def test_iqm_is_bit_for_bit_scipys_trim_mean(n):
    from scipy.stats import trim_mean

    for values in (rng.normal(0, 1, n), rng.integers(0, 3, n) / 4.0):  # and with ties
        assert iqm(values) == float(trim_mean(values, 0.25, axis=None))


def test_improvement_with_a_nan_score_is_nan_as_in_rliable():
    from rliable import metrics

    x, y = np.array([1.0, np.nan, 3.0]), np.array([0.0, 2.0])
    assert np.isnan(metrics.probability_of_improvement(x[:, None], y[:, None]))
    assert np.isnan(improvement_probability(x, y)) and np.isnan(improvement_probability(y, x))


def test_iqm_of_nothing_or_of_a_nan_is_nan():
    assert np.isnan(iqm([])) and np.isnan(iqm([1.0, np.nan, 2.0, 3.0]))


def test_iqm_interval_is_bit_for_bit_rliables_own_metric():
    """Our IQM in rliable's bootstrap against ``rliable.metrics.aggregate_iqm``, seeded alike."""
    from rliable import metrics

    from jose_gym.experiments import statistics

    x = np.concatenate([rng.normal(0, 1, 6), [0.25, 0.25, 0.25]])
    found, backend = interval_estimates({"a": x}, reps=300, seed=4)
    with statistics._rliable(4, "adapted" in backend) as rly:
        points, intervals = rly.get_interval_estimates(
            {"a": x[:, None]},
            lambda a: np.array([metrics.aggregate_iqm(a)]),
            reps=300,
            random_state=np.random.RandomState(4),
        )
    assert found["a"] == (float(points["a"][0]), *map(float, intervals["a"][:, 0]))


def test_an_entrys_interval_does_not_depend_on_the_other_entries():
    x, y = rng.normal(0, 1, 8), rng.normal(3, 2, 5)
    alone, _ = interval_estimates({"x": x}, reps=300, seed=1)
    together, _ = interval_estimates({"y": y, "x": x}, reps=300, seed=1)
    assert together["x"] == alone["x"]


def test_probability_of_improvement_interval_by_monte_carlo():
    """The bootstrap percentiles against an independent resampling of each side."""
    x, y = rng.normal(1.0, 1, 10), rng.normal(0.0, 1, 10)
    (_, low, high), _ = probability_of_improvement(x, y, reps=4000, seed=0)
    draws = np.random.default_rng(9)
    boot = [
        _brute_force_improvement(draws.choice(x, x.size), draws.choice(y, y.size))
        for _ in range(3000)
    ]
    ref_low, ref_high = np.percentile(boot, [2.5, 97.5])
    assert abs(low - ref_low) < 0.05 and abs(high - ref_high) < 0.05


def test_separated_variants_improve_with_certainty():
    (point, low, high), _ = probability_of_improvement([5, 6, 7], [0, 1, 2], reps=500)
    assert (point, low, high) == (1.0, 1.0, 1.0)


def test_performance_profiles_count_runs_above_each_threshold():
    scores = {"a": rng.normal(0, 1, 9), "b": rng.normal(1, 1, 9)}
    taus = np.linspace(-2, 3, 11)
    found, backend = performance_profiles(scores, taus, reps=500, seed=0)
    assert backend.startswith("rliable")
    for key, (profile, low, high) in found.items():
        np.testing.assert_allclose(profile, [(scores[key] > t).mean() for t in taus])
        assert np.all(low <= profile + 1e-12) and np.all(profile <= high + 1e-12)


def test_performance_profiles_are_bit_for_bit_rliables_own_and_each_entry_alone():
    from jose_gym.experiments import statistics

    scores = {"a": np.round(rng.normal(0, 1, 9), 1), "b": rng.normal(1, 1, 6)}  # ties at taus
    taus = np.linspace(-2, 3, 51)
    found, backend = performance_profiles(scores, taus, reps=300, seed=2)
    for key, values in scores.items():
        with statistics._rliable(2, "adapted" in backend) as rly:
            points, intervals = rly.create_performance_profile(
                {key: values[:, None]}, taus, reps=300
            )
        np.testing.assert_array_equal(found[key][0], points[key])
        np.testing.assert_array_equal(found[key][1], intervals[key][0])
        np.testing.assert_array_equal(found[key][2], intervals[key][1])
    alone, _ = performance_profiles({"b": scores["b"]}, taus, reps=300, seed=2)
    np.testing.assert_array_equal(alone["b"][1], found["b"][1])


def test_without_a_working_rliable_numpy_gives_the_same_statistics(monkeypatch):
    """The fallback of every statistic: named as numpy, the same points, sensible bands."""
    from jose_gym.experiments import statistics

    def broken(seed, adapt):
        raise ImportError("no rliable here")

    monkeypatch.setattr(statistics, "_rliable", broken)
    x, y = rng.normal(0.5, 1, 9), rng.normal(0.0, 1, 7)
    taus = np.linspace(-2, 3, 11)
    profiles, backend = performance_profiles({"x": x}, taus, reps=300, seed=0)
    assert backend.startswith("numpy") and "no rliable here" in backend
    profile, low, high = profiles["x"]
    np.testing.assert_array_equal(profile, [(x > t).mean() for t in taus])
    assert np.all(low <= profile) and np.all(profile <= high)
    (point, low, high), backend = probability_of_improvement(x, y, reps=300, seed=0)
    assert backend.startswith("numpy") and point == _brute_force_improvement(x, y)
    assert low <= point <= high
    found, backend = interval_estimates({"x": x}, reps=300, seed=0)
    point, low, high = found["x"]
    assert backend.startswith("numpy") and point == iqm(x) and low <= point <= high


def _record(tmp_path, label, seed, returns, solved):
    steps = np.arange(1, len(returns) + 1) * 1000.0
    zeros = np.zeros(len(returns))
    evaluations = Evaluations(
        steps, np.asarray(returns, float), zeros, np.asarray(solved, float), zeros, zeros + 1
    )
    empty = Episodes(*(np.zeros(0) for _ in range(4)))
    path = tmp_path / f"{label}-s{seed}"
    return RunRecord(path, "T", "sac", seed, label, int(steps[-1]), evaluations, empty)


def test_run_scores_final_and_area(tmp_path):
    record = _record(tmp_path, "a", 0, [0, 2, 10], [0, 0, 1])
    assert run_scores(record.evaluations) == {
        "return_final": 10.0,
        "return_auc": 4.0,
        "solved_final": 1.0,
        "solved_auc": pytest.approx(1 / 3),
    }


def test_per_run_table_rows_by_label_then_seed_with_the_first_solved_step(tmp_path):
    records = [
        _record(tmp_path, "raw", 1, [0, 0, 0], [0, 0, 0]),
        _record(tmp_path, "jose", 1, [1, 2, 3], [0, 0, 0.25]),
        _record(tmp_path, "raw", 0, [4, 5, 6], [0, 1, 1]),
    ]
    assert [first_solved(r.evaluations) for r in records] == [None, 3000, 2000]
    rows = per_run_markdown(records).splitlines()[2:]
    assert rows == [
        "| raw | 0 | 6 | 5 | 1.000 | 0.667 | 2000 |",
        "| raw | 1 | 0 | 0 | 0.000 | 0.000 | never |",
        "| jose | 1 | 3 | 2 | 0.250 | 0.083 | 3000 |",
    ]


def test_compare_runs_writes_tables_and_plot(tmp_path):
    records = [_record(tmp_path, "jose", s, [s, 10 + s, 20 + s], [0, 0.5, 1]) for s in range(4)] + [
        _record(tmp_path, "raw", s, [s, s, s], [0, 0, 0]) for s in range(4)
    ]
    comparison = compare_runs(records, tmp_path / "out", references="jose", reps=300)
    assert list(comparison.cells) == ["jose", "raw"]
    assert {name: comparison.improvement["jose"]["raw"][name][0] for name in SCORES} == (
        dict.fromkeys(SCORES, 1.0)
    )
    assert comparison.cells["jose"]["return_auc_mean"] == pytest.approx(11.5)
    data = json.loads((tmp_path / "out" / "comparison.json").read_text())
    assert data["references"] == ["jose"] and len(data["runs"]["raw"]) == 4
    assert (tmp_path / "out" / "comparison.png").stat().st_size > 10_000
    assert "Probability of improvement of **jose**" in comparison.markdown
    with pytest.raises(ValueError, match="no finished run is labelled 'josepi'; labels: jose, raw"):
        compare_runs(records, tmp_path / "out", references="josepi")


def test_read_improvement_gives_back_what_compare_runs_wrote(tmp_path):
    draws = np.random.default_rng(5)
    records = [
        _record(tmp_path, label, s, draws.normal(shift, 1, 3), draws.uniform(0, 1, 3))
        for label, shift, seeds in (("jose", 0.5, 5), ("raw", 0.0, 3))
        for s in range(seeds)
    ]
    comparison = compare_runs(records, tmp_path / "out", references="jose", reps=300)
    by_score, seeds = read_improvement(tmp_path / "out" / "comparison.json", "jose", "raw")
    assert by_score == comparison.improvement["jose"]["raw"]  # JSON keeps a float exactly
    assert seeds == {"jose": 5, "raw": 3}
    with pytest.raises(ValueError, match=r"no improvement of raw over jose: .*--reference raw"):
        read_improvement(tmp_path / "out" / "comparison.json", "raw", "jose")


def test_compare_runs_gives_the_same_intervals_whatever_the_order_of_the_runs(tmp_path):
    """The paths of seeds 0-10 sort s0, s1, s10, s2, ...: the bootstrap must not see that."""
    draws = np.random.default_rng(2)
    records = [
        _record(tmp_path, label, s, draws.normal(shift, 1, 3), draws.uniform(0, 1, 3))
        for label, shift in (("jose", 0.5), ("raw", 0.0))
        for s in range(11)
    ]
    shuffled = [records[i] for i in draws.permutation(len(records))]
    first = compare_runs(records, tmp_path / "a", references="jose", reps=300)
    again = compare_runs(shuffled, tmp_path / "b", references="jose", reps=300)
    assert again.improvement == first.improvement and again.cells == first.cells


def test_compare_runs_leaves_the_users_matplotlib_backend_alone(tmp_path):
    """A notebook's backend must survive a comparison plot: compare_runs once set Agg."""
    import matplotlib

    records = [_record(tmp_path, "jose", s, [s, 10 + s, 20 + s], [0, 0, 1]) for s in range(3)] + [
        _record(tmp_path, "raw", s, [s, s, s], [0, 0, 0]) for s in range(3)
    ]
    previous = matplotlib.get_backend()
    matplotlib.use("svg")
    try:
        compare_runs(records, tmp_path / "out", references="jose", reps=200)
        assert matplotlib.get_backend() == "svg"
    finally:
        matplotlib.use(previous)
    assert (tmp_path / "out" / "comparison.png").read_bytes()[:4] == b"\x89PNG"


def test_compare_runs_with_two_references_gives_a_table_for_each(tmp_path):
    records = [_record(tmp_path, "jose", s, [s, 10 + s, 20 + s], [0, 0.5, 1]) for s in range(3)] + [
        _record(tmp_path, "raw", s, [s, s, s], [0, 0, 0]) for s in range(3)
    ]
    comparison = compare_runs(records, tmp_path / "out", references=["jose", "raw"], reps=200)
    assert comparison.references == ("jose", "raw")
    assert {n: comparison.improvement["raw"]["jose"][n][0] for n in SCORES} == (
        dict.fromkeys(SCORES, 0.0)
    )
    assert "improvement of **jose**" in comparison.markdown
    assert "improvement of **raw**" in comparison.markdown
    data = json.loads((tmp_path / "out" / "comparison.json").read_text())
    assert set(data["improvement"]) == {"jose", "raw"}
    with pytest.raises(ValueError, match="at least one reference"):
        compare_runs(records, tmp_path / "out", references=[])
