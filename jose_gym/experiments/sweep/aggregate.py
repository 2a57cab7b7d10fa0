"""Aggregate a sweep's finished trials into a table (markdown, CSV, JSON) and a figure.

A cell is one label on one task; its scores are each seed's final evaluation. The table gives
their IQM with a 95 % stratified-bootstrap CI (rliable,
:mod:`~jose_gym.experiments.statistics`) beside mean ± s.e.m.; the figure draws every cell's
learning curves.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from jose_gym.atomic import atomic_savefig, atomic_write_text
from jose_gym.experiments.run_directory import PLOT_FILE, csv_text
from jose_gym.experiments.sweep.matrix import SweepError, Trial
from jose_gym.experiments.sweep.status import FINISHED, trial_status

__all__ = [
    "CSV_COLUMNS",
    "DEFAULT_REPS",
    "SUMMARY_FILES",
    "SweepSummary",
    "aggregate_sweep",
    "kept_summary_message",
]

SUMMARY_FILES = ("summary.md", "summary.csv", "summary.json", PLOT_FILE)
"""What :func:`aggregate_sweep` writes into the sweep's root."""
DEFAULT_REPS = 10_000
"""Bootstrap resamples of the confidence intervals."""


@dataclass(frozen=True)
class SweepSummary:
    """The aggregated sweep (:func:`aggregate_sweep`).

    Attributes:
        rows: One per cell (task and label), in the trials' order: its seeds, steps, and per
            metric (``solved``, ``return``) the IQM, its 95 % CI and the mean ± s.e.m. over
            seeds of each run's final evaluation (``solved_iqm``, ``solved_ci_low``,
            ``solved_ci_high``, ``solved_mean``, ``solved_sem``, the same for ``return``),
            and ``runs``: ``[{"name", "seed", "solved", "return"}]``.
        backend: What computed the intervals
            (:func:`~jose_gym.experiments.statistics.interval_estimates`).
        missing: Trials without a finished run, left out.
        markdown: The table, as written to ``summary.md``.
        paths: The files written (none when ``kept``).
        kept: Runs the root's existing summary aggregates and these trials do not name; when
            there are any and ``replace=False``, the existing summary was kept, not written
            over with a narrower one.
    """

    rows: list[dict[str, Any]]
    backend: str
    missing: list[str]
    markdown: str
    paths: list[Path]
    kept: list[str] = field(default_factory=list)


CSV_COLUMNS = (
    "task",
    "cell",
    "seeds",
    "trials",
    "steps",
    *(
        f"{metric}_{stat}"
        for metric in ("solved", "return")
        for stat in ("iqm", "ci_low", "ci_high", "mean", "sem")
    ),
)
"""Columns of ``summary.csv``."""


def _finished_records(root: Path, trials: Sequence[Trial] | None) -> tuple[list[Any], list[str]]:
    from jose_gym.experiments.results import find_runs, load_run
    from jose_gym.experiments.run_directory import RunDirectoryError

    if trials is None:
        try:
            records = find_runs(root)
        except RunDirectoryError:
            return [], []
        done = [r for r in records if r.evaluated_to_its_end]
        missing = [str(r.path.relative_to(root)) for r in records if r not in done]
        return done, missing
    records, missing = [], []
    for trial in trials:
        try:
            if trial_status(root / trial.name, trial) == FINISHED:
                records.append(load_run(root / trial.name))
                continue
        except (SweepError, RunDirectoryError):  # damaged or another run's: left out
            pass
        missing.append(trial.name)
    return records, missing


def _summarised_runs(root: Path) -> set[str]:
    """The runs ``root``'s ``summary.json`` aggregates (none if it has none, or a damaged one)."""
    try:
        data = json.loads((root / SUMMARY_FILES[2]).read_text())
        return {str(run["name"]) for cell in data["cells"] for run in cell["runs"]}
    except (OSError, ValueError, KeyError, TypeError):
        return set()


def _final(record: Any, metric: str) -> float:
    """A run's final evaluation: the last row at its largest step."""
    steps = record.evaluations.timesteps
    index = len(steps) - 1 - int(steps[::-1].argmax())
    return float(record.evaluations.metric(metric)[index])


def _format(value: float, digits: int) -> str:
    return "–" if not math.isfinite(value) else f"{value:.{digits}f}"


def aggregate_sweep(
    root: str | os.PathLike[str],
    trials: Sequence[Trial] | None = None,
    *,
    reps: int = DEFAULT_REPS,
    seed: int = 0,
    title: str | None = None,
    replace: bool = True,
) -> SweepSummary:
    """Aggregate the finished trials into ``ROOT/summary.{md,csv,json}`` and
    ``ROOT/learning_curves.png``.

    A cell is one label on one task; its scores are each seed's final evaluation (fraction
    solved, return). The table gives their IQM with the 95 % stratified-bootstrap CI
    (rliable, ``reps`` resamples, seeded ``seed`` for each cell, so that a cell's interval
    does not depend on the others) beside mean ± s.e.m. The figure has the
    learning curves of every cell (mean ± s.e.m. over seeds): one task's are
    :func:`~jose_gym.experiments.plotting.plot_learning_curves`'s two panels, several tasks
    get one row of those panels each.

    Args:
        root: The sweep's folder.
        trials: The sweep's trials (the others under ``root`` are left out); ``None``: every
            run directory under ``root`` whose evaluations reached its last step.
        reps: Bootstrap resamples.
        seed: Seed of the bootstrap.
        title: Figure title (default: the tasks).
        replace: Write over an existing summary that aggregates runs ``trials`` does not name.
            ``False`` keeps it (:attr:`SweepSummary.kept` names those runs): a sweep of one
            new seed does not replace the table of the whole matrix with its own.

    Raises:
        SweepError: No trial has finished yet.
    """
    from jose_gym.experiments.statistics import CONFIDENCE, interval_estimates, mean_sem

    root = Path(root).resolve()
    records, missing = _finished_records(root, trials)
    if not records:
        raise SweepError(f"no finished trial under {root} to aggregate yet")
    cells: dict[tuple[str, str], list[Any]] = {}
    for record in records:
        cells.setdefault((record.task, record.label), []).append(record)
    expected: dict[tuple[str, str], int] = {}
    for trial in trials or []:
        key = (trial.task, trial.label)
        expected[key] = expected.get(key, 0) + 1
    final = {
        metric: {key: [_final(r, metric) for r in runs] for key, runs in cells.items()}
        for metric in ("solved", "return")
    }
    estimates: dict[str, dict[tuple[str, str], tuple[float, float, float]]] = {}
    backend = ""
    for metric, scores in final.items():  # each cell on its own: its interval is the same
        estimates[metric] = {}  # whichever other cells the sweep has
        for key, values in scores.items():
            found, backend = interval_estimates({"cell": values}, reps=reps, seed=seed)
            estimates[metric][key] = found["cell"]
    rows = []
    for key, runs in cells.items():
        task, label = key
        row: dict[str, Any] = {
            "task": task,
            "cell": label,
            "seeds": len(runs),
            "trials": expected.get(key, len(runs)),
            "steps": int(min(int(r.evaluations.timesteps.max()) for r in runs)),
        }
        for metric in ("solved", "return"):
            point, low, high = estimates[metric][key]
            mean, sem = mean_sem(final[metric][key])
            row.update(
                {
                    f"{metric}_iqm": point,
                    f"{metric}_ci_low": low,
                    f"{metric}_ci_high": high,
                    f"{metric}_mean": mean,
                    f"{metric}_sem": sem,
                }
            )
        row["runs"] = [
            {
                "name": str(r.path.relative_to(root)),
                "seed": r.seed,
                "solved": solved,
                "return": value,
            }
            for r, solved, value in zip(
                runs, final["solved"][key], final["return"][key], strict=True
            )
        ]
        rows.append(row)
    markdown = _markdown(rows, missing, backend, reps, CONFIDENCE, root)
    if trials is not None and not replace:
        kept = sorted(_summarised_runs(root) - {trial.name for trial in trials})
        if kept:
            return SweepSummary(rows, backend, missing, markdown, [], kept)
    data = {
        "backend": backend,
        "reps": reps,
        "seed": seed,
        "confidence": CONFIDENCE,
        "score": "each run's final deterministic evaluation",
        "cells": rows,
        "missing": missing,
    }
    paths = [
        atomic_write_text(root / SUMMARY_FILES[0], markdown),
        atomic_write_text(root / SUMMARY_FILES[1], _csv(rows)),
        atomic_write_text(root / SUMMARY_FILES[2], json.dumps(data, indent=2, allow_nan=True)),
        _figure(records, root / SUMMARY_FILES[3], title),
    ]
    return SweepSummary(rows, backend, missing, markdown, paths)


def kept_summary_message(root: Path, kept: Sequence[str], command: str) -> str:
    """What to tell a user whose sweep kept the root's wider summary (:attr:`SweepSummary.kept`)."""
    shown = ", ".join(kept[:4]) + (f" and {len(kept) - 4} more" if len(kept) > 4 else "")
    return (
        f"kept {root / SUMMARY_FILES[0]} and its siblings: they also aggregate {len(kept)} runs "
        f"this command did not name ({shown}); the table above is this command's trials only. "
        f"To rewrite them, run {command} with --aggregate-only and every cell and seed"
    )


def _markdown(
    rows: Sequence[Mapping[str, Any]],
    missing: Sequence[str],
    backend: str,
    reps: int,
    confidence: float,
    root: Path,
) -> str:
    header = (
        "| task | cell | seeds | steps | fraction solved: IQM [95% CI] | mean ± s.e.m. "
        "| return: IQM [95% CI] | mean ± s.e.m. |"
    )
    lines = [
        f"# Sweep {root.name}",
        "",
        f"Each run's final deterministic evaluation, over the seeds of each cell: IQM with "
        f"{confidence:.0%} stratified-bootstrap CI ({reps} resamples; {backend}), and "
        "mean ± s.e.m.",
        "",
        header,
        "| :-- | :-- | --: | --: | --: | --: | --: | --: |",
    ]
    for row in rows:
        cells = []
        for metric, digits in (("solved", 3), ("return", 2)):
            iqm_text = _format(row[f"{metric}_iqm"], digits)
            low, high = (
                _format(row[f"{metric}_ci_low"], digits),
                _format(row[f"{metric}_ci_high"], digits),
            )
            cells.append(f"{iqm_text} [{low}, {high}]")
            mean, sem = row[f"{metric}_mean"], row[f"{metric}_sem"]
            cells.append(f"{_format(mean, digits)} ± {_format(sem, digits)}")
        seeds = (
            str(row["seeds"])
            if row["seeds"] == row["trials"]
            else f"{row['seeds']} of {row['trials']}"
        )
        names = [str(row["task"]).replace("|", "\\|"), str(row["cell"]).replace("|", "\\|")]
        lines.append("| " + " | ".join([*names, seeds, str(row["steps"]), *cells]) + " |")
    if missing:
        lines += ["", f"Not finished, left out: {', '.join(missing)}."]
    return "\n".join(lines) + "\n"


def _csv(rows: Sequence[Mapping[str, Any]]) -> str:
    table = [list(CSV_COLUMNS)]
    table += [
        [repr(row[c]) if isinstance(row[c], float) else str(row[c]) for c in CSV_COLUMNS]
        for row in rows
    ]
    return csv_text(table)


def _figure(records: Sequence[Any], path: Path, title: str | None) -> Path:
    """Learning curves of every cell: :func:`plot_learning_curves` for one task, else one
    row of the same two panels per task."""
    from jose_gym.experiments.plotting import plot_learning_curves

    tasks = list(dict.fromkeys(record.task for record in records))
    if len(tasks) == 1:
        return plot_learning_curves(list(records), path, title=title)
    from matplotlib.figure import Figure
    from matplotlib.ticker import EngFormatter

    from jose_gym.experiments.results import group_by_label, learning_curve

    figure = Figure(figsize=(11.0, 3.6 * len(tasks)), layout="constrained")
    grid = figure.subplots(len(tasks), 2, squeeze=False)
    for axes, task in zip(grid, tasks, strict=True):
        groups = group_by_label(r for r in records if r.task == task)
        for index, (label, runs) in enumerate(groups.items()):
            for ax, metric in zip(axes, ("solved", "return"), strict=True):
                steps, mean, sem, n = learning_curve(runs, metric)
                ax.plot(steps, mean, color=f"C{index % 10}", label=f"{label} ({n} seeds)")
                ax.fill_between(
                    steps, mean - sem, mean + sem, color=f"C{index % 10}", alpha=0.2, linewidth=0
                )
        for ax, name in zip(
            axes, ("fraction solved (evaluation)", "return (evaluation)"), strict=True
        ):
            ax.set_title(task, fontsize="medium")
            ax.set_xlabel("environment steps")
            ax.set_ylabel(name)
            ax.xaxis.set_major_formatter(EngFormatter(sep=""))
            ax.grid(alpha=0.3)
        axes[0].set_ylim(-0.05, 1.05)
        axes[1].legend(loc="best", fontsize="small")
    figure.suptitle(title if title is not None else ", ".join(tasks))
    return atomic_savefig(figure, path)
