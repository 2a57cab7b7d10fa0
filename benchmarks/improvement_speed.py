"""The probability of improvement's bootstrap: rliable's own statistic against ours, same bootstrap.

:func:`jose_gym.experiments.statistics.probability_of_improvement` runs rliable's stratified
bootstrap with :func:`~jose_gym.experiments.statistics.improvement_probability` as each
resample's statistic, in place of ``rliable.metrics.probability_of_improvement`` (which calls
``scipy.stats.mannwhitneyu``). This script runs both through the same rliable bootstrap, seeded
alike, in alternating rounds of one process, for a few cell sizes with and without ties; it
checks that the point and both bounds agree to the bit, and prints the seconds of each and
their ratio. With ``--out`` it writes the figures as JSON.

Usage:
    python benchmarks/improvement_speed.py --reps 10000 --rounds 3 \\
        --out benchmarks/results/improvement_speed/improvement_speed.json
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import time
from pathlib import Path

import numpy as np

from jose_gym.atomic import atomic_write_text
from jose_gym.experiments import statistics

CELLS = ((5, 5), (10, 11), (20, 20))
"""Runs of the two variants compared: the sizes of this project's learning cells."""


def rliable_reference(x: np.ndarray, y: np.ndarray, reps: int, seed: int) -> tuple:
    """rliable's ``metrics.probability_of_improvement`` through rliable's bootstrap, seeded as
    :func:`~jose_gym.experiments.statistics.probability_of_improvement` seeds it."""
    from rliable import metrics

    def pair(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return np.array([metrics.probability_of_improvement(a, b)])

    def compute(adapt: bool) -> tuple[float, float, float]:
        with statistics._rliable(seed, adapt) as rly:
            points, intervals = rly.get_interval_estimates(
                {"pair": [x[:, None], y[:, None]]},
                pair,
                reps=reps,
                confidence_interval_size=statistics.CONFIDENCE,
                random_state=np.random.RandomState(seed),
            )
        return float(points["pair"][0]), *map(float, intervals["pair"][:, 0])

    try:
        return compute(False)
    except Exception:  # the installed arch wants the adapted bootstrap (statistics docs)
        return compute(True)


def scores(rng: np.random.Generator, n: int, m: int, ties: bool) -> tuple[np.ndarray, ...]:
    if ties:  # e.g. fractions solved, many runs at 0
        return rng.integers(0, 4, n) / 4.0, rng.integers(0, 3, m) / 4.0
    return rng.normal(0.3, 1.0, n), rng.normal(0.0, 1.0, m)


def machine() -> str:
    cpu = "CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return (
        f"{os.cpu_count()}-core {cpu}; Python {platform.python_version()}, "
        f"numpy {np.__version__}, {statistics.rliable_version()} rliable"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--reps", type=int, default=10_000, help="bootstrap resamples")
    parser.add_argument("--rounds", type=int, default=3, help="alternating timing rounds")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=None, help="JSON of the figures")
    args = parser.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    rliable_reference(np.zeros(3), np.ones(3), 10, 0)  # imports rliable and scipy, untimed
    rows = []
    mismatches = 0
    for n, m in CELLS:
        for ties in (False, True):
            x, y = scores(rng, n, m, ties)
            ours_s, theirs_s = [], []
            for _ in range(args.rounds):
                start = time.perf_counter()
                ours, backend = statistics.probability_of_improvement(x, y, args.reps, args.seed)
                ours_s.append(time.perf_counter() - start)
                start = time.perf_counter()
                theirs = rliable_reference(x, y, args.reps, args.seed)
                theirs_s.append(time.perf_counter() - start)
            same = ours == theirs
            mismatches += not same
            row = {
                "runs": [n, m],
                "ties": ties,
                "ours": list(ours),
                "rliable_metric": list(theirs),
                "identical": same,
                "seconds_ours": float(np.median(ours_s)),
                "seconds_rliable_metric": float(np.median(theirs_s)),
            }
            row["speedup"] = row["seconds_rliable_metric"] / row["seconds_ours"]
            rows.append(row)
            print(
                f"{n:>2} x {m:<2} {'ties' if ties else 'no ties':<7}  "
                f"P = {ours[0]:.4f} [{ours[1]:.4f}, {ours[2]:.4f}]  identical: {same}  "
                f"rliable metric {row['seconds_rliable_metric']:.2f} s, ours "
                f"{row['seconds_ours']:.3f} s: {row['speedup']:.0f}x"
            )
    print(f"backend: {backend}; {args.reps} resamples, median of {args.rounds} rounds")
    if args.out is not None:
        result = {
            "command": "python benchmarks/improvement_speed.py "
            f"--reps {args.reps} --rounds {args.rounds} --seed {args.seed} --out {args.out}",
            "date": datetime.date.today().isoformat(),
            "machine": machine(),
            "backend": backend,
            "rows": rows,
        }
        args.out.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(args.out, json.dumps(result, indent=2) + "\n")
        print(f"wrote {args.out}")
    if mismatches:
        print(f"{mismatches} of {len(rows)} intervals differ from rliable's own metric")
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
