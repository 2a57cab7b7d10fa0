"""How many seeds a comparison needs: the power of rliable's probability-of-improvement test.

A comparison of two variants "separates" when the 95 % stratified-bootstrap CI of the
probability of improvement (:func:`~jose_gym.experiments.statistics.probability_of_improvement`)
lies above 0.5. Before spending another ten learning runs a cell, the question is how likely
that is at a given number of seeds. :func:`improvement_power` answers it by simulating future
experiments from the runs already made: each draws ``seeds`` runs per variant from the observed
runs with replacement (the plug-in estimate of each variant's score distribution), bootstraps
its probability of improvement exactly as the comparison does, and counts the experiments whose
CI clears 0.5.

The estimate is conditional on the observed runs being the truth. With few observed seeds it is
optimistic where the observed effect is a lucky one (and pessimistic where it is an unlucky one):
read it as "if the variants differ as much as these runs show, this many seeds separate them
this often", never as the chance that the effect is real.

Example:
    >>> found = improvement_power([3.0, 4.0, 5.0], [0.0, 1.0, 2.0], seeds=5, experiments=50)
    >>> found.power, found.median_interval
    (1.0, (1.0, 1.0))
    >>> level = improvement_power([1.0, 2.0], [1.0, 2.0], seeds=5, experiments=50)
    >>> level.power
    0.0
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from jose_gym.experiments.statistics import CONFIDENCE

__all__ = ["ImprovementPower", "improvement_power"]


@dataclass(frozen=True)
class ImprovementPower:
    """The outcome of :func:`improvement_power` at one number of seeds.

    Attributes:
        seeds: Runs per variant in each simulated experiment.
        power: Share of the simulated experiments whose CI lies above 0.5.
        median_interval: The median lower and upper bound of their CIs.
        experiments: How many experiments were simulated.
    """

    seeds: int
    power: float
    median_interval: tuple[float, float]
    experiments: int


def improvement_power(
    x: Sequence[float] | np.ndarray,
    y: Sequence[float] | np.ndarray,
    seeds: int,
    experiments: int = 1000,
    reps: int = 2000,
    seed: int = 0,
) -> ImprovementPower:
    """How often an experiment of ``seeds`` runs a variant finds ``x`` improving on ``y``.

    Each simulated experiment draws ``seeds`` scores from ``x`` and ``seeds`` from ``y`` with
    replacement, and its probability of improvement ``P(X > Y) + P(X = Y) / 2`` is bootstrapped
    ``reps`` times, resampling each side's runs independently (rliable's stratified bootstrap);
    the experiment separates when the 2.5th percentile of those exceeds 0.5.

    The bootstrap runs in numpy, not through rliable: one rliable call per simulated experiment
    would take minutes. A resample is drawn as its multinomial counts ``c_x, c_y`` over the
    experiment's runs, so its statistic is ``c_x^T W c_y / seeds^2`` with ``W`` the experiment's
    table of pairwise wins (1, 0.5 for a tie, 0), the same number the pairs would give.

    Args:
        x: One score per observed run of the variant hoped to improve.
        y: One score per observed run of the other.
        seeds: Runs per variant in each simulated experiment (at least 2).
        experiments: Simulated experiments.
        reps: Bootstrap resamples per experiment.
        seed: Seed of the simulation.

    Returns:
        The :class:`ImprovementPower` at ``seeds``.

    Raises:
        ValueError: If either side has no finite score, or ``seeds``, ``experiments`` or
            ``reps`` is too small.
    """
    x = np.asarray(x, np.float64).reshape(-1)
    y = np.asarray(y, np.float64).reshape(-1)
    for name, scores in (("x", x), ("y", y)):
        if scores.size == 0 or not np.all(np.isfinite(scores)):
            raise ValueError(
                f"{name} needs at least one score and only finite ones, got {scores.tolist()}; "
                "drop the runs without a score first"
            )
    if seeds < 2:
        raise ValueError(
            f"seeds must be at least 2 (a bootstrap of one run is constant), got {seeds}"
        )
    if experiments < 1 or reps < 2:
        raise ValueError(
            f"experiments must be >= 1 and reps >= 2, got experiments={experiments}, reps={reps}"
        )
    wins = (x[:, None] > y[None, :]) + 0.5 * (x[:, None] == y[None, :])
    rng = np.random.default_rng(seed)
    uniform = np.full(seeds, 1.0 / seeds)
    tail = 100 * (1 - CONFIDENCE) / 2
    bounds = np.empty((experiments, 2))
    for e in range(experiments):
        table = wins[np.ix_(rng.integers(0, x.size, seeds), rng.integers(0, y.size, seeds))]
        counts_x = rng.multinomial(seeds, uniform, size=reps)
        counts_y = rng.multinomial(seeds, uniform, size=reps)
        boot = np.einsum("ra,ab,rb->r", counts_x, table, counts_y) / seeds**2
        bounds[e] = np.percentile(boot, [tail, 100 - tail])
    low, high = np.median(bounds, axis=0)
    return ImprovementPower(
        seeds=seeds,
        power=float(np.mean(bounds[:, 0] > 0.5)),
        median_interval=(float(low), float(high)),
        experiments=experiments,
    )
