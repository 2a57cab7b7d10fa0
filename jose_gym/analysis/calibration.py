"""``calibration``: does MC-dropout uncertainty track prediction error? (paper Table V).

Paper appendix G-B: Pearson's r between the predictive uncertainty ``u`` and the prediction
error ``e`` over held-out transitions (:mod:`jose_gym.analysis.predictive` for both: ``u`` is
the trace of the MC-dropout mixture's covariance over ``J``, the paper's formula, i.e. the
samples' predicted noise plus the spread of their means). The paper reports r = 0.50 to 0.66
across its tasks (mean ± s.e.m. over 5 runs). Here one model gives one r, with two percentile
bootstrap intervals: resampling transitions, and resampling whole episodes (transitions of one
episode are correlated, so this one is the honest width). Reported beside it: r for the
epistemic part alone (the spread of the samples' means, as the paper's prose describes ``u``),
with its episode interval, r of ``log u`` and ``log e``, and Spearman's rank correlation.

Example:
    >>> rng = np.random.default_rng(0)
    >>> u = rng.lognormal(size=400)
    >>> e = u * rng.lognormal(sigma=0.5, size=400)
    >>> numbers = calibration_numbers(u, e, 0.1 * u, np.arange(400) // 20, n_boot=100)
    >>> bool(numbers["pearson"]["low"] < numbers["pearson"]["r"] < numbers["pearson"]["high"])
    True
"""

from __future__ import annotations

from typing import Any

import numpy as np

from jose_gym.analysis.predictive import PAPER_SAMPLES, predictive_stats
from jose_gym.analysis.report import AnalysisReport, format_interval, format_number
from jose_gym.analysis.rollouts import Rollouts
from jose_gym.analysis.stats import bootstrap_pearson, pearson_r
from jose_gym.dynamics import ControlAffineDynamics

__all__ = ["PAPER_TABLE_V", "analyze_calibration", "calibration_figure", "calibration_numbers"]

PAPER_TABLE_V: dict[str, tuple[float, float]] = {
    "DieReorient": (0.658, 0.032),
    "BaodingBalls": (0.501, 0.088),
    "KeyTurn": (0.549, 0.015),
    "PenTwirl": (0.507, 0.033),
}
"""The paper's Table V, Pearson r (mean, s.e.m. over 5 training runs), for reference."""


def _log(x: np.ndarray) -> np.ndarray:
    return np.log(np.maximum(x, np.finfo(np.float64).tiny))


def calibration_numbers(
    uncertainty: np.ndarray,
    error: np.ndarray,
    epistemic: np.ndarray,
    episodes: np.ndarray,
    *,
    n_boot: int = 1000,
    seed: int = 0,
) -> dict[str, Any]:
    """Correlations of ``uncertainty [N]`` (``u``) and ``epistemic [N]`` with ``error [N]``.

    Returns:
        A dict: ``pearson`` (r of ``u`` and ``e`` with its CI, pairs resampled),
        ``pearson_episodes`` (the same r, episodes resampled), ``pearson_epistemic`` (r of
        the epistemic part, episodes resampled), ``pearson_log``, ``spearman``, ``n`` and
        ``episodes``.
    """
    from scipy import stats

    u = np.asarray(uncertainty, dtype=np.float64)
    e = np.asarray(error, dtype=np.float64)
    v = np.asarray(epistemic, dtype=np.float64)
    if not u.shape == e.shape == v.shape or u.ndim != 1:
        raise ValueError(
            f"uncertainty, error and epistemic must all be [N], got {u.shape}, {e.shape}, {v.shape}"
        )
    groups = np.asarray(episodes)
    return {
        "pearson": bootstrap_pearson(u, e, n_boot=n_boot, seed=seed),
        "pearson_episodes": bootstrap_pearson(u, e, groups=groups, n_boot=n_boot, seed=seed),
        "pearson_epistemic": bootstrap_pearson(v, e, groups=groups, n_boot=n_boot, seed=seed),
        "pearson_log": pearson_r(_log(u), _log(e)),
        "spearman": float(stats.spearmanr(u, e).statistic) if u.size > 1 else float("nan"),
        "n": int(u.size),
        "episodes": int(np.unique(groups).size),
    }


def calibration_figure(u: np.ndarray, e: np.ndarray, numbers: dict[str, Any], title: str):
    """Scatter of ``e`` against ``u`` on log axes, with the mean of ``e`` in bins of ``u``."""
    from matplotlib.figure import Figure
    from matplotlib.ticker import FuncFormatter, LogLocator

    figure = Figure(figsize=(6.4, 5.0), layout="constrained")
    ax = figure.subplots()
    positive = (u > 0) & (e > 0)
    uu, ee = u[positive], e[positive]
    ax.scatter(uu, ee, s=4, alpha=0.25, color="C0", linewidths=0, rasterized=True)
    if uu.size > 10:
        edges = np.quantile(uu, np.linspace(0, 1, 16))
        which = np.clip(np.searchsorted(edges, uu, side="right") - 1, 0, 14)
        centres = [np.exp(np.log(uu[which == b]).mean()) for b in range(15) if (which == b).any()]
        means = [ee[which == b].mean() for b in range(15) if (which == b).any()]
        ax.plot(centres, means, "o-", color="C3", label="mean e in bins of u")
        ax.legend(loc="upper left", fontsize="small")
    ax.set_xscale("log")
    ax.set_yscale("log")
    for axis in (ax.xaxis, ax.yaxis):  # label 2 and 5 of each decade: readable, no overlap
        axis.set_minor_locator(LogLocator(subs=(2.0, 5.0)))
        axis.set_major_formatter(FuncFormatter(lambda value, _: f"{value:g}"))
        axis.set_minor_formatter(FuncFormatter(lambda value, _: f"{value:g}"))
    ax.set_xlabel("predictive uncertainty u (variance of the MC-dropout mixture)")
    ax.set_ylabel("prediction error e")
    ax.grid(alpha=0.3, which="both")
    p = numbers["pearson_episodes"]
    ax.set_title(
        f"Pearson r = {p['r']:.3f} {format_interval(p['low'], p['high'])} "
        f"({100 * p['level']:.0f} % CI, episodes resampled)",
        fontsize="small",
    )
    figure.suptitle(title)
    return figure


def analyze_calibration(
    model: ControlAffineDynamics,
    rollouts: Rollouts,
    *,
    n_samples: int = PAPER_SAMPLES,
    n_boot: int = 1000,
    seed: int = 0,
    batch_size: int = 256,
    progress: bool = False,
    title: str = "MC-dropout uncertainty against prediction error",
) -> AnalysisReport:
    """The ``calibration`` analysis of ``model`` on ``rollouts`` (module docs).

    Args:
        model: The dynamics model.
        rollouts: Held-out rollouts.
        n_samples: MC-dropout samples per transition.
        n_boot: Bootstrap resamples of each interval.
        seed: Seed of the dropout masks and of the bootstrap.
        batch_size: Transitions per batched pass.
        progress: Show a progress bar.
        title: Heading of the report.

    Returns:
        The report (``calibration.png``, ``calibration.md``, ``calibration.json``).
    """
    if len(rollouts) < 3:
        raise ValueError("a correlation needs at least 3 transitions: collect more rollouts")
    stats = predictive_stats(
        model,
        rollouts.states,
        rollouts.actions,
        rollouts.targets,
        n_samples=n_samples,
        seed=seed,
        batch_size=batch_size,
        progress=progress,
    )
    numbers = calibration_numbers(
        stats.uncertainty, stats.error, stats.epistemic, rollouts.episodes, n_boot=n_boot, seed=seed
    )
    numbers["n_samples"] = n_samples
    numbers["mean_error"] = float(stats.error.mean())
    numbers["mean_uncertainty"] = float(stats.uncertainty.mean())
    numbers["mean_epistemic"] = float(stats.epistemic.mean())
    numbers["mean_aleatoric"] = float(stats.aleatoric.mean())
    numbers["paper_table_v"] = {k: {"r": v[0], "sem": v[1]} for k, v in PAPER_TABLE_V.items()}
    p, pe, pv = numbers["pearson"], numbers["pearson_episodes"], numbers["pearson_epistemic"]
    paper = ", ".join(f"{k} {v[0]:.3f} ± {v[1]:.3f}" for k, v in PAPER_TABLE_V.items())
    level = f"{100 * p['level']:.0f} %"
    one = " (one episode: nothing to resample)" if numbers["episodes"] < 2 else ""
    text = "\n".join(
        [
            "| measure | value |",
            "|---|---|",
            f"| Pearson r(u, e) | {p['r']:.3f} |",
            f"| {level} CI, episodes resampled ({numbers['episodes']} episodes) | "
            f"{format_interval(pe['low'], pe['high'])}{one} |",
            f"| {level} CI, transitions resampled ({numbers['n']:,}) | "
            f"{format_interval(p['low'], p['high'])} |",
            f"| Pearson r(epistemic part of u, e) [{level} CI, episodes resampled] | "
            f"{pv['r']:.3f} {format_interval(pv['low'], pv['high'])} |",
            f"| Pearson r(log u, log e) | {numbers['pearson_log']:.3f} |",
            f"| Spearman rho(u, e) | {numbers['spearman']:.3f} |",
            f"| mean e | {format_number(numbers['mean_error'])} |",
            f"| mean u | {format_number(numbers['mean_uncertainty'])} |",
            f"| mean epistemic part (variance of the samples' means) | "
            f"{format_number(numbers['mean_epistemic'])} |",
            f"| mean predicted noise variance | {format_number(numbers['mean_aleatoric'])} |",
            "",
            f"Paper, Table V (Pearson r, mean ± s.e.m. over 5 runs): {paper}.",
            "",
            f"Definitions (K = {n_samples} MC-dropout samples, J joint velocities): e = 1/J "
            "||mean_k mu_k - y'||^2; u = 1/J trace of the mixture's covariance = 1/J sum_d "
            "(mean_k sigma_k,d^2 + Var_k[mu_k,d]); epistemic part = 1/J sum_d Var_k[mu_k,d]; "
            f"bootstrap: {p['n_boot']} percentile resamples.",
        ]
    )
    figure = calibration_figure(stats.uncertainty, stats.error, numbers, title)
    return AnalysisReport("calibration", title, text, numbers, figure)
