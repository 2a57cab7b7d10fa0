"""Small statistics the analyses report: mean ± s.e.m., Pearson r and its bootstrap CI.

Example:
    >>> x = np.array([1.0, 2.0, 3.0, 4.0])
    >>> summary = group_summary(x)
    >>> summary["mean"], summary["count"], round(summary["sem"], 4)
    (2.5, 4, 0.6455)
    >>> round(pearson_r(x, 2 * x + 1), 12)
    1.0
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["bootstrap_pearson", "group_summary", "pearson_r", "welch_test"]


def _vector(name: str, values: Any) -> np.ndarray:
    array = np.asarray(values, dtype=np.float64)
    if array.ndim != 1:
        raise ValueError(f"{name} must be 1-d, got shape {array.shape}")
    return array


def group_summary(values: Any) -> dict[str, float | int]:
    """Mean, s.e.m. (``std / sqrt(n)``, ``std`` with ``ddof=1``), count, std and median.

    Empty input gives NaN statistics and count 0; one value gives a NaN s.e.m.
    """
    x = _vector("values", values)
    n = int(x.size)
    std = float(x.std(ddof=1)) if n > 1 else float("nan")
    return {
        "mean": float(x.mean()) if n else float("nan"),
        "sem": float(std / np.sqrt(n)) if n > 1 else float("nan"),
        "count": n,
        "std": std,
        "median": float(np.median(x)) if n else float("nan"),
    }


def pearson_r(x: Any, y: Any) -> float:
    """Pearson's correlation coefficient of two equally long samples, in float64.

    ``sum((x - mean x)(y - mean y)) / sqrt(sum (x - mean x)^2 sum (y - mean y)^2)``;
    NaN when either sample is constant or has fewer than two values.

    Example:
        >>> pearson_r([1, 2, 3], [3, 2, 1])
        -1.0
    """
    a, b = _vector("x", x), _vector("y", y)
    if a.shape != b.shape:
        raise ValueError(f"x and y must have the same length, got {a.size} and {b.size}")
    if a.size < 2:
        return float("nan")
    da, db = a - a.mean(), b - b.mean()
    denominator = np.sqrt((da * da).sum() * (db * db).sum())
    return float((da * db).sum() / denominator) if denominator > 0 else float("nan")


def _rows_pearson(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Pearson r of each row pair of ``[B, n]`` arrays."""
    dx = x - x.mean(axis=1, keepdims=True)
    dy = y - y.mean(axis=1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return (dx * dy).sum(axis=1) / np.sqrt((dx * dx).sum(axis=1) * (dy * dy).sum(axis=1))


def bootstrap_pearson(
    x: Any,
    y: Any,
    *,
    groups: Any = None,
    n_boot: int = 1000,
    level: float = 0.95,
    seed: int = 0,
) -> dict[str, Any]:
    """Percentile bootstrap confidence interval of Pearson's r.

    Resamples pairs with replacement, or whole groups (a cluster bootstrap, e.g. one group
    per episode: transitions of one episode are not independent) when ``groups`` is given.
    With fewer than two groups the interval is NaN: every resample of one group is the sample
    itself, so a zero-width interval would claim a certainty the data cannot give.

    Args:
        x: Sample ``[n]``.
        y: Sample ``[n]``.
        groups: Optional ``[n]`` group label per pair.
        n_boot: Bootstrap resamples.
        level: Confidence level of the interval.
        seed: Seed of the resampling.

    Returns:
        ``{"r", "low", "high", "level", "n_boot", "resampled"}`` (``resampled``:
        ``"pairs"`` or ``"groups"``); ``low`` and ``high`` are NaN when no resample has a
        finite r, or when ``groups`` holds fewer than two groups.

    Example:
        >>> rng = np.random.default_rng(0)
        >>> x = rng.normal(size=500)
        >>> ci = bootstrap_pearson(x, x + rng.normal(size=500), n_boot=200)
        >>> bool(ci["low"] < ci["r"] < ci["high"])
        True
    """
    a, b = _vector("x", x), _vector("y", y)
    if a.shape != b.shape:
        raise ValueError(f"x and y must have the same length, got {a.size} and {b.size}")
    if not 0 < level < 1 or n_boot < 1:
        raise ValueError(f"need 0 < level < 1 and n_boot >= 1, got {level} and {n_boot}")
    rng = np.random.default_rng(seed)
    values = []
    chunk = max(1, 2_000_000 // max(a.size, 1))
    if groups is None:
        for start in range(0, n_boot, chunk):
            idx = rng.integers(0, a.size, size=(min(chunk, n_boot - start), a.size))
            values.append(_rows_pearson(a[idx], b[idx]))
        resampled = "pairs"
    else:
        labels = np.asarray(groups)
        if labels.shape != a.shape:
            raise ValueError("groups must give one label per pair")
        _, inverse = np.unique(labels, return_inverse=True)
        members = [np.flatnonzero(inverse == g) for g in range(inverse.max() + 1)]
        for _ in range(n_boot if len(members) > 1 else 0):  # one group: no spread to measure
            pick = rng.integers(0, len(members), size=len(members))
            idx = np.concatenate([members[g] for g in pick])
            values.append(_rows_pearson(a[idx][None], b[idx][None]))
        resampled = "groups"
    r_boot = np.concatenate(values) if values else np.empty(0)
    r_boot = r_boot[np.isfinite(r_boot)]
    tail = (1 - level) / 2
    low, high = np.quantile(r_boot, [tail, 1 - tail]) if r_boot.size else (np.nan, np.nan)
    return {
        "r": pearson_r(a, b),
        "low": float(low),
        "high": float(high),
        "level": level,
        "n_boot": int(n_boot),
        "resampled": resampled,
    }


def welch_test(a: Any, b: Any) -> dict[str, float]:
    """Welch's t-test of the difference of means ``mean(a) - mean(b)`` (unequal variances).

    Returns:
        ``{"difference", "se", "t", "p"}`` (two-sided ``p``; NaN when a group has < 2 values).
    """
    from scipy import stats

    x, y = _vector("a", a), _vector("b", b)
    if x.size < 2 or y.size < 2:
        nan = float("nan")
        diff = float(x.mean() - y.mean()) if x.size and y.size else nan
        return {"difference": diff, "se": nan, "t": nan, "p": nan}
    se = float(np.sqrt(x.var(ddof=1) / x.size + y.var(ddof=1) / y.size))
    result = stats.ttest_ind(x, y, equal_var=False)
    return {
        "difference": float(x.mean() - y.mean()),
        "se": se,
        "t": float(result.statistic),
        "p": float(result.pvalue),
    }
