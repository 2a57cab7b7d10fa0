"""Scores across seeds: IQM with 95 % stratified-bootstrap confidence intervals, mean ± s.e.m.

The interquartile mean (IQM: the mean of the middle half of the runs, a 25 % trimmed mean) and
its percentile bootstrap confidence interval are rliable's (Agarwal et al., *Deep RL at the
edge of the statistical precipice*, NeurIPS 2021): :func:`interval_estimates` calls
``rliable.library.get_interval_estimates`` with ``rliable.metrics.aggregate_iqm`` on each
entry's scores as a ``runs x 1 task`` matrix, so the stratified bootstrap resamples the runs
(seeds). ``jose sweep`` (:mod:`~jose_gym.experiments.sweep`) and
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

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

__all__ = [
    "CONFIDENCE",
    "interval_estimates",
    "iqm",
    "mean_sem",
    "numpy_interval",
    "rliable_version",
]

CONFIDENCE = 0.95
"""Coverage of the confidence intervals (rliable's default)."""

Estimate = tuple[float, float, float]
"""``(IQM, lower bound, upper bound)``."""


def iqm(scores: Sequence[float] | np.ndarray) -> float:
    """The interquartile mean of all ``scores``, as rliable computes it
    (``scipy.stats.trim_mean(scores, 0.25)`` over every entry)."""
    from scipy.stats import trim_mean

    return float(trim_mean(np.asarray(scores, np.float64).reshape(-1), 0.25, axis=None))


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


def _rliable_intervals(
    scores: Mapping[str, np.ndarray], reps: int, seed: int, adapt: bool
) -> dict[str, Estimate]:
    """rliable's IQM and stratified-bootstrap percentile CIs (runs x 1 task); ``adapt``: with
    ``StratifiedBootstrap`` given arch >= 8's ``seed`` keyword (module docs)."""
    import arch.bootstrap as arch_bs
    from rliable import library as rly
    from rliable import metrics

    original = rly.StratifiedBootstrap

    class Adapted(original):
        def __init__(self, *args: Any, random_state: Any = None, task_bootstrap: bool = False):
            arch_bs.IIDBootstrap.__init__(self, *args, seed=random_state)
            self._args_shape = args[0].shape
            self._num_tasks = self._args_shape[1]
            self._parameters = [self._num_tasks, task_bootstrap]
            self._task_bootstrap = task_bootstrap
            self._strata_indices = self._get_strata_indices()

    def aggregate(x: np.ndarray) -> np.ndarray:
        return np.array([metrics.aggregate_iqm(x)])

    state = np.random.get_state()  # noqa: NPY002 - rliable resamples with the global one
    np.random.seed(seed)  # noqa: NPY002
    if adapt:
        rly.StratifiedBootstrap = Adapted
    try:
        points, intervals = rly.get_interval_estimates(
            {key: np.asarray(s, np.float64).reshape(-1)[:, None] for key, s in scores.items()},
            aggregate,
            reps=reps,
            confidence_interval_size=CONFIDENCE,
            random_state=np.random.RandomState(seed),
        )
    finally:
        rly.StratifiedBootstrap = original
        np.random.set_state(state)  # noqa: NPY002
    return {key: (float(points[key][0]), *map(float, intervals[key][:, 0])) for key in scores}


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
        seed: Seed of the resampling (the same scores and seed give the same interval).

    Returns:
        ``({name: (IQM, low, high)}, backend)``, the backend naming what computed them
        (rliable and its version, adapted or not, or numpy and why; module docs).
    """
    scores = {key: np.asarray(value, np.float64).reshape(-1) for key, value in scores.items()}
    version = rliable_version()
    try:
        return _rliable_intervals(scores, reps, seed, adapt=False), f"rliable {version}"
    except Exception as error:  # rliable missing, or incompatible with its arch
        first = _first_line(error)
    try:
        out = _rliable_intervals(scores, reps, seed, adapt=True)
        return out, f"rliable {version}, StratifiedBootstrap adapted to arch >= 8 ({first})"
    except Exception as error:
        reason = _first_line(error)
    out = {key: numpy_interval(s, reps, seed) for key, s in scores.items()}
    return out, f"numpy (same IQM and percentile bootstrap over seeds; rliable failed: {reason})"


def rliable_version() -> str:
    """The installed rliable's version, or ``"not installed"``."""
    try:
        from importlib.metadata import version

        return version("rliable")
    except Exception:
        return "not installed"
