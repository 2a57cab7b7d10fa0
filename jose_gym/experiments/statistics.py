"""Scores across seeds: IQM, probability of improvement and performance profiles with 95 %
stratified-bootstrap confidence intervals, and mean ± s.e.m.

The interquartile mean (IQM: the mean of the middle half of the runs, a 25 % trimmed mean) and
its percentile bootstrap confidence interval are rliable's (Agarwal et al., *Deep RL at the
edge of the statistical precipice*, NeurIPS 2021): :func:`interval_estimates` calls
``rliable.library.get_interval_estimates`` with the statistic of
``rliable.metrics.aggregate_iqm`` (:func:`iqm`: the same numbers without scipy's per-call
overhead) on each entry's scores as a ``runs x 1 task`` matrix, so the stratified bootstrap
resamples the runs (seeds). ``jose sweep`` (:mod:`~jose_gym.experiments.sweep`) and
``benchmarks/latent_learning.py`` report these beside the mean ± s.e.m. (:func:`mean_sem`).

Which code computes the interval is returned with it, in this order:

1. rliable as installed;
2. rliable with its ``StratifiedBootstrap`` adapted to arch >= 8: rliable 1.2.0 (the newest)
   declares ``arch < 8`` and passes arch's old ``random_state`` keyword, which arch 8
   renamed ``seed``, while arch 7.x does not import with pandas 3. Only the keyword is
   translated; the resampling is rliable's own (``numpy.random.choice`` on numpy's global
   generator, seeded here and restored afterwards). ``requirements/sweep.txt`` pins that
   pair;
3. without a working rliable, the same IQM and percentile bootstrap over the runs in numpy
   (:func:`numpy_interval`).

Example:
    >>> import numpy as np
    >>> scores = np.array([0.0, 0.2, 0.4, 0.6, 0.8, 1.0, 1.2, 10.0])
    >>> round(iqm(scores), 6)  # the mean of the middle four runs
    0.7
    >>> mean, sem = mean_sem([1.0, 2.0, 3.0])
    >>> mean, round(sem, 6)
    (2.0, 0.57735)
    >>> estimates, backend = interval_estimates({"a": scores}, reps=200, seed=0)
    >>> point, low, high = estimates["a"]
    >>> round(point, 6), low <= point <= high
    (0.7, True)
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import Any

import numpy as np

__all__ = [
    "CONFIDENCE",
    "improvement_probability",
    "interval_estimates",
    "iqm",
    "mean_sem",
    "numpy_interval",
    "performance_profiles",
    "probability_of_improvement",
    "rliable_version",
]

CONFIDENCE = 0.95
"""Coverage of the confidence intervals (rliable's default)."""

Estimate = tuple[float, float, float]
"""``(IQM, lower bound, upper bound)``."""


def iqm(scores: Sequence[float] | np.ndarray) -> float:
    """The interquartile mean of all ``scores``, as rliable computes it
    (``scipy.stats.trim_mean(scores, 0.25)`` over every entry; NaN if one is NaN).

    The same partition and mean as scipy's, without scipy's per-call machinery: rliable's
    bootstrap calls it once a resample, and scipy's decorator (argument handling, signature
    inspection) took 88 % of that; an interval at 10 000 resamples takes a fifth of the time
    (``benchmarks/bootstrap_speed.py`` times both and checks that they agree to the bit).
    """
    values = np.asarray(scores, np.float64).reshape(-1)
    if values.size == 0 or np.isnan(values).any():
        return math.nan
    low = values.size // 4  # scipy's int(0.25 * n)
    high = values.size - low
    return float(np.partition(values, (low, high - 1))[low:high].mean())


def mean_sem(values: Sequence[float] | np.ndarray) -> tuple[float, float]:
    """Mean and standard error ``std(ddof=1) / sqrt(n)`` (0 for one value, NaN for none)."""
    values = np.asarray(values, np.float64).reshape(-1)
    if values.size == 0:
        return math.nan, math.nan
    sem = float(values.std(ddof=1) / math.sqrt(values.size)) if values.size > 1 else 0.0
    return float(values.mean()), sem


def numpy_interval(scores: np.ndarray, reps: int, seed: int) -> Estimate:
    """IQM and its percentile bootstrap CI in numpy, the runs resampled with replacement
    (``reps`` times, generator seeded ``seed``); the fallback of :func:`interval_estimates`."""
    scores = np.asarray(scores, np.float64).reshape(-1)
    rng = np.random.default_rng(seed)
    n = scores.shape[0]
    boot = [iqm(scores[rng.integers(0, n, n)]) for _ in range(reps)]
    low, high = np.percentile(boot, [2.5, 97.5])  # CONFIDENCE
    return iqm(scores), float(low), float(high)


@contextlib.contextmanager
def _rliable(seed: int, adapt: bool) -> Iterator[Any]:
    """rliable's ``library``, its global generator seeded ``seed`` (restored afterwards) and,
    with ``adapt``, its ``StratifiedBootstrap`` given arch >= 8's ``seed`` keyword (module
    docs)."""
    import arch.bootstrap as arch_bs
    from rliable import library as rly

    original = rly.StratifiedBootstrap

    class Adapted(original):
        def __init__(self, *args: Any, random_state: Any = None, task_bootstrap: bool = False):
            arch_bs.IIDBootstrap.__init__(self, *args, seed=random_state)
            self._args_shape = args[0].shape
            self._num_tasks = self._args_shape[1]
            self._parameters = [self._num_tasks, task_bootstrap]
            self._task_bootstrap = task_bootstrap
            self._strata_indices = self._get_strata_indices()

    independent = rly.StratifiedIndependentBootstrap  # two variants' runs (a pair of arrays)

    class AdaptedIndependent(independent):
        def __init__(self, *args: Any, random_state: Any = None, **kwargs: Any):
            arch_bs.IndependentSamplesBootstrap.__init__(self, *args, seed=random_state, **kwargs)
            self._args_shapes = [arg.shape for arg in args]
            self._kwargs_shapes = {key: val.shape for key, val in self._kwargs.items()}
            self._args_strata_indices = [self._get_strata_indices(s) for s in self._args_shapes]
            self._kwargs_strata_indices = {
                key: self._get_strata_indices(s) for key, s in self._kwargs_shapes.items()
            }

    state = np.random.get_state()  # noqa: NPY002 - rliable resamples with the global one
    np.random.seed(seed)  # noqa: NPY002
    if adapt:
        rly.StratifiedBootstrap = Adapted
        rly.StratifiedIndependentBootstrap = AdaptedIndependent
    try:
        yield rly
    finally:
        rly.StratifiedBootstrap = original
        rly.StratifiedIndependentBootstrap = independent
        np.random.set_state(state)  # noqa: NPY002


def _column(scores: Any) -> np.ndarray:
    """One score per run as rliable's ``runs x 1 task`` matrix."""
    return np.asarray(scores, np.float64).reshape(-1)[:, None]


def _each_entry(
    scores: Mapping[str, np.ndarray],
    seed: int,
    adapt: bool,
    estimate: Callable[[Any, dict[str, np.ndarray]], Any],
) -> dict[str, Any]:
    """``estimate(rly, {key: column})`` for each entry on its own, rliable seeded ``seed``
    afresh each time: in one call rliable draws every entry's resamples from one generator in
    turn, so an entry's interval would depend on the entries before it."""
    found = {}
    for key, values in scores.items():
        with _rliable(seed, adapt) as rly:
            found[key] = estimate(rly, {key: _column(values)})
    return found


def _rliable_intervals(
    scores: Mapping[str, np.ndarray], reps: int, seed: int, adapt: bool
) -> dict[str, Estimate]:
    """rliable's IQM and stratified-bootstrap percentile CIs (runs x 1 task), an entry at a
    time (:func:`_each_entry`)."""

    def aggregate(x: np.ndarray) -> np.ndarray:  # metrics.aggregate_iqm, without scipy (iqm)
        return np.array([iqm(x)])

    def estimate(rly: Any, entry: dict[str, np.ndarray]) -> Estimate:
        (key,) = entry
        points, intervals = rly.get_interval_estimates(
            entry,
            aggregate,
            reps=reps,
            confidence_interval_size=CONFIDENCE,
            random_state=np.random.RandomState(seed),
        )
        return float(points[key][0]), *map(float, intervals[key][:, 0])

    return _each_entry(scores, seed, adapt, estimate)


def _with_rliable(
    compute: Callable[[bool], Any], fallback: Callable[[], Any], what: str
) -> tuple[Any, str]:
    """``compute(adapt=False)``, else ``compute(adapt=True)``, else ``fallback()``, with the
    backend's description (module docs)."""
    version = rliable_version()
    try:
        return compute(False), f"rliable {version}"
    except Exception as error:  # rliable missing, or incompatible with its arch
        first = _first_line(error)
    try:
        return compute(
            True
        ), f"rliable {version}, StratifiedBootstrap adapted to arch >= 8 ({first})"
    except Exception as error:
        reason = _first_line(error)
    return fallback(), f"numpy ({what}; rliable failed: {reason})"


def _first_line(error: BaseException) -> str:
    lines = str(error).splitlines() or [""]
    return f"{type(error).__name__}: {lines[0][:120]}"


def interval_estimates(
    scores: Mapping[str, Sequence[float] | np.ndarray], reps: int = 10_000, seed: int = 0
) -> tuple[dict[str, Estimate], str]:
    """IQM and 95 % stratified-bootstrap CI of each entry's scores (one score per run).

    Args:
        scores: ``{name: scores}``, one 1-d array (one value per run, e.g. per seed) each.
        reps: Bootstrap resamples.
        seed: Seed of the resampling (the same scores and seed give the same interval, whatever
            the other entries).

    Returns:
        ``({name: (IQM, low, high)}, backend)``, the backend naming what computed them
        (rliable and its version, adapted or not, or numpy and why; module docs).
    """
    scores = {key: np.asarray(value, np.float64).reshape(-1) for key, value in scores.items()}
    return _with_rliable(
        lambda adapt: _rliable_intervals(scores, reps, seed, adapt),
        lambda: {key: numpy_interval(s, reps, seed) for key, s in scores.items()},
        "same IQM and percentile bootstrap over seeds",
    )


def improvement_probability(x: np.ndarray, y: np.ndarray) -> float:
    """``P(X > Y) + P(X = Y) / 2`` over every pair of runs (the Mann-Whitney U statistic over
    ``n m``): rliable's probability of improvement on one task (NaN if a score is NaN, as
    there)."""
    x = np.asarray(x, np.float64).reshape(-1, 1)
    y = np.asarray(y, np.float64).reshape(1, -1)
    if np.isnan(x).any() or np.isnan(y).any():
        return math.nan
    return float(((x > y) + 0.5 * (x == y)).mean())


def _improvement_of_columns(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """rliable's ``metrics.probability_of_improvement`` of two ``runs x 1 task`` matrices,
    without its scipy call (:func:`probability_of_improvement`)."""
    return np.array([improvement_probability(x[:, 0], y[:, 0])])


def probability_of_improvement(
    x: Sequence[float] | np.ndarray,
    y: Sequence[float] | np.ndarray,
    reps: int = 10_000,
    seed: int = 0,
) -> tuple[Estimate, str]:
    """The probability that a run of ``x`` scores above a run of ``y``, with its 95 % CI.

    rliable's statistic (``metrics.probability_of_improvement``: ties count one half) and its
    stratified bootstrap, which resamples the runs of ``x`` and of ``y`` independently; a CI
    above 0.5 says ``x`` improves on ``y`` (Agarwal et al. 2021, section 4).

    Each resample's statistic is :func:`improvement_probability`, not rliable's own function:
    that calls ``scipy.stats.mannwhitneyu``, which took 94 % of the time (most of it argument
    handling and a rank sort): 4.7 s for one comparison at 10 000 resamples on an idle core,
    13 times this, and half an hour for a folder of 13 cells against three references
    (``benchmarks/learning_comparison.py --reference``) beside two learning runs. Both count
    the same pairs (half-integers over ``n m``, exact in float64) and give NaN for a NaN score,
    so every resample, and hence the interval, is the same to the bit
    (``benchmarks/bootstrap_speed.py`` checks it and times both).

    Args:
        x: One score per run of the first variant.
        y: One score per run of the other.
        reps: Bootstrap resamples.
        seed: Seed of the resampling.

    Returns:
        ``((P, low, high), backend)``.

    Example:
        >>> (point, low, high), _ = probability_of_improvement([3, 4, 5], [0, 1, 2], reps=200)
        >>> point, low, high
        (1.0, 1.0, 1.0)
    """
    x = np.asarray(x, np.float64).reshape(-1)
    y = np.asarray(y, np.float64).reshape(-1)

    def with_rliable(adapt: bool) -> Estimate:
        with _rliable(seed, adapt) as rly:
            points, intervals = rly.get_interval_estimates(
                {"pair": [_column(x), _column(y)]},
                _improvement_of_columns,
                reps=reps,
                confidence_interval_size=CONFIDENCE,
                random_state=np.random.RandomState(seed),
            )
        return float(points["pair"][0]), *map(float, intervals["pair"][:, 0])

    def with_numpy() -> Estimate:
        rng = np.random.default_rng(seed)
        boot = [
            improvement_probability(
                x[rng.integers(0, x.size, x.size)], y[rng.integers(0, y.size, y.size)]
            )
            for _ in range(reps)
        ]
        low, high = np.percentile(boot, [2.5, 97.5])
        return improvement_probability(x, y), float(low), float(high)

    return _with_rliable(with_rliable, with_numpy, "the same statistic and bootstrap")


def _fraction_above(scores: np.ndarray, taus: np.ndarray) -> np.ndarray:
    """rliable's ``score_distributions``: the fraction of all ``scores`` above each of
    ``taus``, for every threshold in one comparison."""
    return (np.asarray(scores).reshape(-1, 1) > np.asarray(taus).reshape(1, -1)).mean(axis=0)


def performance_profiles(
    scores: Mapping[str, Sequence[float] | np.ndarray],
    taus: Sequence[float] | np.ndarray,
    reps: int = 2_000,
    seed: int = 0,
) -> tuple[dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]], str]:
    """Performance profiles: the fraction of runs scoring above each threshold, with 95 % CIs.

    rliable's ``library.create_performance_profile`` (score distributions, stratified
    bootstrap over runs), one bootstrap an entry, each seeded ``seed`` (as
    :func:`interval_estimates`). The profile of each resample is counted for every threshold
    at once (:func:`_fraction_above`) in place of rliable's loop over thresholds, which took
    nine tenths of a comparison's figure; the counts, and so the bands, are the same to the bit.

    Returns:
        ``({name: (profile, low, high)}, backend)``, each array of ``len(taus)``.

    Example:
        >>> found, _ = performance_profiles({"a": [0.0, 1.0, 2.0, 3.0]}, [0.5, 2.5], reps=200)
        >>> found["a"][0].tolist()
        [0.75, 0.25]
    """
    scores = {key: np.asarray(value, np.float64).reshape(-1) for key, value in scores.items()}
    taus = np.asarray(taus, np.float64)

    def profile(rly: Any, entry: dict[str, np.ndarray]) -> tuple[np.ndarray, ...]:
        (key,) = entry
        points, intervals = rly.create_performance_profile(
            entry, taus, custom_profile_func=_fraction_above, reps=reps
        )
        return points[key], intervals[key][0], intervals[key][1]

    def with_rliable(adapt: bool) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
        return _each_entry(scores, seed, adapt, profile)

    def with_numpy() -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
        rng = np.random.default_rng(seed)
        out = {}
        for key, s in scores.items():
            boot = np.array(
                [_fraction_above(s[rng.integers(0, s.size, s.size)], taus) for _ in range(reps)]
            )
            low, high = np.percentile(boot, [2.5, 97.5], axis=0)
            out[key] = (_fraction_above(s, taus), low, high)
        return out

    return _with_rliable(with_rliable, with_numpy, "the same score distributions and bootstrap")


def rliable_version() -> str:
    """The installed rliable's version, or ``"not installed"``."""
    try:
        from importlib.metadata import version

        return version("rliable")
    except Exception:
        return "not installed"
