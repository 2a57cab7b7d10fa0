"""rliable's bootstrap with its own statistics against ours: the same intervals, how much faster.

:mod:`jose_gym.experiments.statistics` runs rliable's stratified bootstrap, but with its own
:func:`~jose_gym.experiments.statistics.iqm` and
:func:`~jose_gym.experiments.statistics.improvement_probability` as each resample's statistic,
in place of ``rliable.metrics.aggregate_iqm`` and ``rliable.metrics.probability_of_improvement``
(which call ``scipy.stats.trim_mean`` and ``scipy.stats.mannwhitneyu``, and spend most of each
call in scipy's per-call machinery), and counts a performance profile's thresholds in one
comparison where rliable loops over them. This script runs both through the same rliable bootstrap,
seeded alike, in alternating rounds of one process, for the cell sizes of this project's
learning comparisons, with and without ties. It checks that the point and both bounds agree to
the bit, and prints the seconds of each and their ratio. With ``--out`` it writes the figures
as JSON. It exits 1 if any interval differs.

Usage:
    python benchmarks/bootstrap_speed.py --reps 10000 --rounds 3 \\
        --out benchmarks/results/bootstrap_speed/bootstrap_speed.json
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from jose_gym.atomic import atomic_write_text
from jose_gym.experiments import statistics

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from machine_info import cpu_model  # the helper beside this script

CELLS = ((5, 5), (10, 11), (20, 20))
"""Runs of the two variants compared (the IQM takes the first): this project's cell sizes."""

Estimate = tuple[float, float, float]


def through_rliable(samples: list[np.ndarray], statistic: Callable, reps: int, seed: int):
    """``statistic`` of ``samples`` (runs x 1 task each) through rliable's bootstrap, seeded as
    :mod:`jose_gym.experiments.statistics` seeds it; the arch adaptation where it is needed."""

    def compute(adapt: bool) -> Estimate:
        with statistics._rliable(seed, adapt) as rly:
            points, intervals = rly.get_interval_estimates(
                {"c": samples[0] if len(samples) == 1 else samples},
                lambda *args: np.array([statistic(*args)]),
                reps=reps,
                confidence_interval_size=statistics.CONFIDENCE,
                random_state=np.random.RandomState(seed),
            )
        return float(points["c"][0]), *map(float, intervals["c"][:, 0])

    return as_installed(compute)


def as_installed(compute: Callable[[bool], Any]) -> Any:
    """``compute(adapt=False)``, else with rliable's bootstrap adapted to the installed arch
    (:mod:`jose_gym.experiments.statistics` docs)."""
    try:
        return compute(False)
    except Exception:
        return compute(True)


def rliable_iqm(x: np.ndarray, reps: int, seed: int) -> Estimate:
    from rliable import metrics

    return through_rliable([x[:, None]], metrics.aggregate_iqm, reps, seed)


def rliable_improvement(x: np.ndarray, y: np.ndarray, reps: int, seed: int) -> Estimate:
    from rliable import metrics

    return through_rliable([x[:, None], y[:, None]], metrics.probability_of_improvement, reps, seed)


TAUS = np.linspace(-3.0, 3.0, 61)
"""Thresholds of the performance profiles (a comparison's figure draws 100)."""


def rliable_profile(x: np.ndarray, reps: int, seed: int) -> tuple:
    """rliable's ``create_performance_profile`` with its own score distributions."""

    def compute(adapt: bool) -> tuple:
        with statistics._rliable(seed, adapt) as rly:
            points, intervals = rly.create_performance_profile({"c": x[:, None]}, TAUS, reps=reps)
        return tuple(np.concatenate([points["c"], *intervals["c"]]).tolist())

    return as_installed(compute)


def ours_profile(x: np.ndarray, reps: int, seed: int) -> tuple:
    found = statistics.performance_profiles({"c": x}, TAUS, reps, seed)[0]["c"]
    return tuple(np.concatenate(found).tolist())


def ours_iqm(x: np.ndarray, reps: int, seed: int) -> Estimate:
    return statistics.interval_estimates({"c": x}, reps, seed)[0]["c"]


def ours_improvement(x: np.ndarray, y: np.ndarray, reps: int, seed: int) -> Estimate:
    return statistics.probability_of_improvement(x, y, reps, seed)[0]


def scores(rng: np.random.Generator, n: int, m: int, ties: bool) -> tuple[np.ndarray, ...]:
    if ties:  # e.g. fractions solved, many runs at 0
        return rng.integers(0, 4, n) / 4.0, rng.integers(0, 3, m) / 4.0
    return rng.normal(0.3, 1.0, n), rng.normal(0.0, 1.0, m)


def timed(function: Callable, *args) -> tuple[Estimate, float]:
    start = time.perf_counter()
    found = function(*args)
    return found, time.perf_counter() - start


def machine() -> str:
    return (
        f"{os.cpu_count()}-core {cpu_model()}; Python {platform.python_version()}, "
        f"numpy {np.__version__}, rliable {statistics.rliable_version()}"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--reps", type=int, default=10_000, help="bootstrap resamples")
    parser.add_argument("--rounds", type=int, default=3, help="alternating timing rounds")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=None, help="JSON of the figures")
    args = parser.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    rliable_improvement(np.zeros(3), np.ones(3), 10, 0)  # imports rliable and scipy, untimed
    pairs = {
        "iqm": (ours_iqm, rliable_iqm),
        "probability_of_improvement": (ours_improvement, rliable_improvement),
        "performance_profile": (ours_profile, rliable_profile),
    }
    rows = []
    for n, m in CELLS:
        for ties in (False, True):
            x, y = scores(rng, n, m, ties)
            for name, (ours_fn, theirs_fn) in pairs.items():
                data = (x, y) if name == "probability_of_improvement" else (x,)
                ours_s, theirs_s = [], []
                for _ in range(args.rounds):
                    ours, seconds = timed(ours_fn, *data, args.reps, args.seed)
                    ours_s.append(seconds)
                    theirs, seconds = timed(theirs_fn, *data, args.reps, args.seed)
                    theirs_s.append(seconds)
                row = {
                    "statistic": name,
                    "runs": [n, m] if name == "probability_of_improvement" else [n],
                    "ties": ties,
                    "identical": ours == theirs,
                    "seconds_ours": float(np.median(ours_s)),
                    "seconds_rliable_metric": float(np.median(theirs_s)),
                }
                if name == "performance_profile":
                    row["thresholds"] = len(TAUS)
                    shown = f"{len(TAUS)} thresholds"
                else:
                    row["ours"] = list(ours)
                    row["rliable_metric"] = list(theirs)
                    shown = f"{ours[0]:.4f} [{ours[1]:.4f}, {ours[2]:.4f}]"
                row["speedup"] = row["seconds_rliable_metric"] / row["seconds_ours"]
                rows.append(row)
                size = " x ".join(map(str, row["runs"]))
                print(
                    f"{name:<26} {size:<7} {'ties' if ties else 'no ties':<7} {shown:<26} "
                    f"identical: {row['identical']}  rliable's own "
                    f"{row['seconds_rliable_metric']:.2f} s, ours {row['seconds_ours']:.3f} s: "
                    f"{row['speedup']:.1f}x"
                )
    backend = statistics.probability_of_improvement([0.0], [1.0], 10, 0)[1]
    print(f"backend: {backend}; {args.reps} resamples, median of {args.rounds} rounds")
    if args.out is not None:
        result = {
            "command": "python benchmarks/bootstrap_speed.py "
            f"--reps {args.reps} --rounds {args.rounds} --seed {args.seed} --out {args.out}",
            "date": datetime.date.today().isoformat(),
            "machine": machine(),
            "backend": backend,
            "rows": rows,
        }
        args.out.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(args.out, json.dumps(result, indent=2) + "\n")
        print(f"wrote {args.out}")
    differ = sum(not row["identical"] for row in rows)
    if differ:
        print(f"{differ} of {len(rows)} intervals differ from rliable's own statistic")
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
