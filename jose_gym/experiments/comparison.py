"""One variant against the others: final and area-under-curve scores, probability of improvement.

The statistics rliable recommends for a few seeds (Agarwal et al. 2021), on runs of one task
family that differ in the action the agent acts in (``benchmarks/learning_comparison.py``'s
cells: raw muscles, JoSE manifold, a static subspace, ...). Every run gives four scores
(:data:`SCORES`): its final deterministic evaluation and its area under the evaluation curve
(the mean of its evaluations, i.e. the area over the step span), of the return and of the
fraction solved. For each label (a cell: its seeds) :func:`compare_runs` reports the IQM of
each score with its 95 % stratified-bootstrap CI, and for each ``references`` label the
probability of improvement over every other label, with its CI
(:func:`~jose_gym.experiments.statistics.probability_of_improvement`: a CI above 0.5 says the
reference improves on it). It writes ``comparison.md`` and ``comparison.json``, and
``comparison.png``: learning curves (mean ± s.e.m. over seeds) and performance profiles
(:func:`~jose_gym.experiments.statistics.performance_profiles`) of the final and
area-under-curve return.

The area under the curve is the score that ranks heavy-tailed tasks: on
``JoSE-KeyTurnFixed-v0`` one evaluation's return swings by more than a thousand between
neighbouring evaluations, so a single final evaluation ranks little.

Example:
    >>> import numpy as np
    >>> from jose_gym.experiments.comparison import run_scores
    >>> from jose_gym.experiments.results import Evaluations
    >>> ev = Evaluations(*(np.array(v, float) for v in (
    ...     [1, 2, 3], [0, 2, 4], [0, 0, 0], [0, 0.5, 1], [0, 0, 0], [1, 1, 1])))
    >>> run_scores(ev)
    {'return_final': 4.0, 'return_auc': 2.0, 'solved_final': 1.0, 'solved_auc': 0.5}
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from jose_gym.atomic import atomic_savefig, atomic_write_text
from jose_gym.experiments.results import Evaluations, RunRecord
from jose_gym.experiments.statistics import (
    CONFIDENCE,
    interval_estimates,
    mean_sem,
    performance_profiles,
    probability_of_improvement,
)

__all__ = [
    "SCORES",
    "Comparison",
    "compare_runs",
    "first_solved",
    "per_run_markdown",
    "read_improvement",
    "run_scores",
]

SCORES = ("return_final", "return_auc", "solved_final", "solved_auc")
"""The scores of a run: final evaluation and area under the curve, of return and solved."""

FILES = ("comparison.md", "comparison.json", "comparison.png")
"""What :func:`compare_runs` writes into its folder."""


def run_scores(evaluations: Evaluations) -> dict[str, float]:
    """A run's :data:`SCORES` from its evaluations (area: the mean over its evaluations, which
    are equally spaced; the final: the last row at its largest step)."""
    steps = evaluations.timesteps
    if len(steps) == 0:
        raise ValueError("a run without evaluations has no scores")
    last = len(steps) - 1 - int(steps[::-1].argmax())
    out = {}
    for metric in ("return", "solved"):
        values = evaluations.metric(metric)
        out[f"{metric}_final"] = float(values[last])
        out[f"{metric}_auc"] = float(np.mean(values))
    return out


def first_solved(evaluations: Evaluations) -> int | None:
    """The step of a run's first evaluation whose solved score is above 0 (``None``: never).

    Example:
        >>> import numpy as np
        >>> from jose_gym.experiments.results import Evaluations
        >>> ev = Evaluations(*(np.array(v, float) for v in (
        ...     [1, 2, 3], [0, 2, 4], [0, 0, 0], [0, 0.5, 1], [0, 0, 0], [1, 1, 1])))
        >>> first_solved(ev)
        2
    """
    solved = np.flatnonzero(evaluations.solved_mean > 0)
    return int(evaluations.timesteps[solved[0]]) if len(solved) else None


def per_run_markdown(records: Sequence[RunRecord]) -> str:
    """One row per run, by label then seed: its :data:`SCORES` and :func:`first_solved` step.

    No statistics: this is what may be read of runs while an experiment's test waits for its
    last seeds (``jose compare --per-run``).

    Example:
        >>> import json, tempfile
        >>> from pathlib import Path
        >>> from jose_gym.experiments.results import load_run
        >>> run = Path(tempfile.mkdtemp()) / "jose-s0"
        >>> run.mkdir()
        >>> _ = (run / "run.json").write_text(json.dumps(
        ...     {"task": "T", "algo": "sac", "seed": 0, "label": "jose", "total_timesteps": 2}))
        >>> _ = (run / "evaluations.csv").write_text(
        ...     "timesteps,return_mean,return_sem,solved_mean,solved_sem,episodes\\n"
        ...     "1,-5,0,0,0,1\\n2,15,0,0.5,0,1\\n")
        >>> print(per_run_markdown([load_run(run)]).splitlines()[-1])
        | jose | 0 | 15 | 5 | 0.500 | 0.250 | 2 |
    """
    header = ["label", "seed", *SCORES, "first solved"]
    lines = [
        "| " + " | ".join(header) + " |",
        "|---|---:|" + "---:|" * (len(SCORES) + 1),
    ]
    for label, runs in _labelled(records).items():
        for run in runs:
            scores = run_scores(run.evaluations)
            cells = [
                f"{scores[name]:.3f}" if name.startswith("solved") else f"{scores[name]:.0f}"
                for name in SCORES
            ]
            first = first_solved(run.evaluations)
            lines.append(
                f"| {label} | {run.seed} | " + " | ".join(cells) + f" | {first or 'never'} |"
            )
    return "\n".join(lines) + "\n"


@dataclass(frozen=True)
class Comparison:
    """The result of :func:`compare_runs`.

    Attributes:
        cells: Per label, in order: ``seeds``, and per score of :data:`SCORES` the IQM, its CI
            and the mean ± s.e.m. (``<score>_iqm``, ``_ci_low``, ``_ci_high``, ``_mean``,
            ``_sem``).
        improvement: Per reference label, per other label and score, the reference's
            probability of improvement ``(P, low, high)``.
        references: The reference labels, in order.
        backend: What computed the intervals.
        markdown: The tables as written to ``comparison.md``.
        paths: The files written.
    """

    cells: dict[str, dict[str, Any]]
    improvement: dict[str, dict[str, dict[str, tuple[float, float, float]]]]
    references: tuple[str, ...]
    backend: str
    markdown: str
    paths: list[Path]


def _labelled(records: Sequence[RunRecord]) -> dict[str, list[RunRecord]]:
    """The runs by label, in order of first appearance, each label's by seed (then name).

    The bootstrap draws run indices, so the same runs in another order give another interval
    (0.97 against 0.98 for one bound at 10 000 resamples): sorting makes it the runs' alone.
    """
    cells: dict[str, list[RunRecord]] = {}
    for record in records:
        cells.setdefault(record.label, []).append(record)
    return {
        label: sorted(runs, key=lambda r: (r.seed, r.path.name)) for label, runs in cells.items()
    }


def compare_runs(
    records: Sequence[RunRecord],
    out: str | os.PathLike[str],
    *,
    references: str | Sequence[str],
    reps: int = 10_000,
    seed: int = 0,
    title: str | None = None,
) -> Comparison:
    """Compare the finished runs by label against each of ``references`` (module docs).

    Args:
        records: Finished runs (:func:`jose_gym.experiments.results.load_run`), grouped by
            their label.
        out: Folder for :data:`FILES`.
        references: The labels (or one label) whose probability of improvement over each
            other label is reported: the variant a study is about, and where it helps a
            second one (an agent beside SAC on the same latent, say).
        reps: Bootstrap resamples.
        seed: Seed of every bootstrap (each interval on its own: the same runs give the same
            interval whatever else is compared, and in whatever order they are passed).
        title: Figure title.

    Raises:
        ValueError: No run has a label of ``references``, or none is given.
    """
    cells = _labelled(records)
    references = (references,) if isinstance(references, str) else tuple(references)
    if not references:
        raise ValueError("give at least one reference label")
    for reference in references:
        if reference not in cells:
            raise ValueError(
                f"no finished run is labelled {reference!r}; labels: {', '.join(cells) or 'none'}"
            )
    scores = {
        label: {name: np.array([run_scores(r.evaluations)[name] for r in runs]) for name in SCORES}
        for label, runs in cells.items()
    }
    backend = ""
    table: dict[str, dict[str, Any]] = {}
    for label, by_score in scores.items():
        row: dict[str, Any] = {"seeds": sorted(r.seed for r in cells[label])}
        for name, values in by_score.items():
            (point, low, high), backend = _one(interval_estimates({"c": values}, reps, seed))
            mean, sem = mean_sem(values)
            row.update(
                {
                    f"{name}_iqm": point,
                    f"{name}_ci_low": low,
                    f"{name}_ci_high": high,
                    f"{name}_mean": mean,
                    f"{name}_sem": sem,
                }
            )
        table[label] = row
    improvement = {
        reference: {
            label: {
                name: probability_of_improvement(
                    scores[reference][name], by_score[name], reps, seed
                )[0]
                for name in SCORES
            }
            for label, by_score in scores.items()
            if label != reference
        }
        for reference in references
    }
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    markdown = _markdown(table, improvement, backend, reps)
    data = {
        "references": list(references),
        "backend": backend,
        "reps": reps,
        "seed": seed,
        "confidence": CONFIDENCE,
        "scores": "final: each run's last deterministic evaluation; auc: the mean of its "
        "evaluations",
        "cells": table,
        "improvement": {
            reference: {k: {n: list(v) for n, v in d.items()} for k, d in over.items()}
            for reference, over in improvement.items()
        },
        "runs": {
            label: [
                {"name": r.path.name, "seed": r.seed, **run_scores(r.evaluations)} for r in runs
            ]
            for label, runs in cells.items()
        },
    }
    text = json.dumps(data, indent=2, allow_nan=True)
    paths = [
        atomic_write_text(out / FILES[0], markdown),
        atomic_write_text(out / FILES[1], text),
        _figure(cells, scores, out / FILES[2], title, reps, seed),
    ]
    return Comparison(table, improvement, references, backend, markdown, paths)


def read_improvement(
    path: str | os.PathLike[str], reference: str, control: str
) -> tuple[dict[str, tuple[float, float, float]], dict[str, int]]:
    """One contrast back from a ``comparison.json`` that :func:`compare_runs` wrote.

    Args:
        path: The ``comparison.json``.
        reference: The label whose probability of improvement is read.
        control: The label it is measured against.

    Returns:
        Per score of :data:`SCORES`, ``(P, low, high)``; and the seeds of each of the two
        labels.

    Raises:
        ValueError: The file holds no such contrast; the message names the aggregate that
            would write it.

    Example:
        >>> import json, tempfile
        >>> from pathlib import Path
        >>> path = Path(tempfile.mkdtemp()) / "comparison.json"
        >>> _ = path.write_text(json.dumps({
        ...     "improvement": {"jose": {"raw": {"return_auc": [0.9, 0.6, 1.0]}}},
        ...     "cells": {"jose": {"seeds": [0, 1]}, "raw": {"seeds": [0]}}}))
        >>> read_improvement(path, "jose", "raw")
        ({'return_auc': (0.9, 0.6, 1.0)}, {'jose': 2, 'raw': 1})
    """
    data = json.loads(Path(path).read_text())
    try:
        by_score = data["improvement"][reference][control]
        seeds = {label: len(data["cells"][label]["seeds"]) for label in (reference, control)}
    except KeyError as error:
        raise ValueError(
            f"{path} has no improvement of {reference} over {control}: aggregate the folder "
            f"with --reference {reference} and both cells in --configs"
        ) from error
    return {name: tuple(value) for name, value in by_score.items()}, seeds


def _one(found: tuple[dict[str, Any], str]) -> tuple[tuple[float, float, float], str]:
    estimates, backend = found
    return estimates["c"], backend


def _fmt(value: float, digits: int) -> str:
    return "–" if not math.isfinite(value) else f"{value:.{digits}f}"


def _markdown(
    table: Mapping[str, Mapping[str, Any]],
    improvement: Mapping[str, Mapping[str, Mapping[str, tuple[float, float, float]]]],
    backend: str,
    reps: int,
) -> str:
    digits = {"return_final": 0, "return_auc": 0, "solved_final": 3, "solved_auc": 3}
    head = "| cell | seeds | " + " | ".join(f"{n} IQM [95 % CI]" for n in SCORES) + " |"
    lines = [head, "|---|---:|" + "---|" * len(SCORES)]
    for label, row in table.items():
        cells = [
            f"{_fmt(row[f'{n}_iqm'], digits[n])} [{_fmt(row[f'{n}_ci_low'], digits[n])}, "
            f"{_fmt(row[f'{n}_ci_high'], digits[n])}]"
            for n in SCORES
        ]
        lines.append(f"| {label} | {len(row['seeds'])} | " + " | ".join(cells) + " |")
    for reference, over in improvement.items():
        lines += [
            "",
            f"Probability of improvement of **{reference}** over each cell (95 % CI; above 0.5 "
            "with the CI: an improvement):",
            "",
            "| over | " + " | ".join(SCORES) + " |",
            "|---|" + "---|" * len(SCORES),
        ]
        for label, by_score in over.items():
            cells = [f"{p:.2f} [{low:.2f}, {high:.2f}]" for p, low, high in by_score.values()]
            lines.append(f"| {label} | " + " | ".join(cells) + " |")
    lines += ["", f"Intervals: {backend}, {reps} resamples."]
    return "\n".join(lines) + "\n"


def _figure(
    cells: Mapping[str, Sequence[RunRecord]],
    scores: Mapping[str, Mapping[str, np.ndarray]],
    path: Path,
    title: str | None,
    reps: int,
    seed: int,
) -> Path:
    from matplotlib.figure import Figure

    figure = Figure(figsize=(18, 4.2))
    axes = figure.subplots(1, 4)
    for index, (label, runs) in enumerate(cells.items()):
        colour = f"C{index}"
        for axis, metric in zip(axes[:2], ("return", "solved"), strict=True):
            steps = min((r.evaluations.timesteps for r in runs), key=len)
            values = np.array([r.evaluations.metric(metric)[: len(steps)] for r in runs])
            mean = values.mean(0)
            sem = values.std(0, ddof=1) / math.sqrt(len(runs)) if len(runs) > 1 else 0 * mean
            axis.plot(steps, mean, color=colour, label=f"{label} ({len(runs)})")
            axis.fill_between(steps, mean - sem, mean + sem, color=colour, alpha=0.2)
    for axis, name in zip(axes[2:], ("return_final", "return_auc"), strict=True):
        pooled = np.concatenate([s[name] for s in scores.values()])
        taus = np.linspace(pooled.min(), pooled.max(), 60)
        profiles, _ = performance_profiles(
            {k: s[name] for k, s in scores.items()}, taus, reps=min(reps, 2000), seed=seed
        )
        for index, (label, (profile, low, high)) in enumerate(profiles.items()):
            axis.plot(taus, profile, color=f"C{index}", label=label)
            axis.fill_between(taus, low, high, color=f"C{index}", alpha=0.15)
        axis.set(
            xlabel=f"{name.replace('_', ' ')} threshold",
            ylabel="fraction of runs above",
            title=f"performance profile: {name.replace('_', ' ')}",
        )
    axes[0].set(xlabel="env steps", ylabel="evaluation return", title="return (mean ± s.e.m.)")
    axes[1].set(xlabel="env steps", ylabel="fraction solved", title="fraction solved")
    axes[0].legend(fontsize=8)
    if title:
        figure.suptitle(title)
    figure.tight_layout()
    return atomic_savefig(figure, path, dpi=110)
