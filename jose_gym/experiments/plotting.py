"""Learning-curve plots of training runs (the picture behind ``jose plot RUN...``).

Matplotlib is imported only when a figure is drawn (``import jose_gym`` stays light), through
:class:`matplotlib.figure.Figure` and the Agg canvas, so no pyplot state or display is needed.

Example:
    >>> import json, tempfile
    >>> run = Path(tempfile.mkdtemp()) / "sac_s0"
    >>> run.mkdir()
    >>> _ = (run / "run.json").write_text(json.dumps(
    ...     {"task": "T-v0", "algo": "sac", "seed": 0, "total_timesteps": 2000}))
    >>> _ = (run / "evaluations.csv").write_text(
    ...     "timesteps,return_mean,return_sem,solved_mean,solved_sem,episodes\\n"
    ...     "1000,1.5,0.1,0.25,0.1,8\\n2000,3.0,0.2,0.5,0.2,8\\n")
    >>> png = plot_learning_curves(find_runs([run.parent]), run.parent / "curves.png")
    >>> png.read_bytes()[:4]
    b'\\x89PNG'
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from jose_gym.atomic import atomic_savefig
from jose_gym.experiments.results import RunRecord, find_runs, group_by_label, learning_curve

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["learning_curves_figure", "plot_learning_curves"]

FORMATS = ("png", "pdf", "svg")
"""File formats :func:`plot_learning_curves` writes, chosen by the suffix of ``out_path``."""

_PANELS = (("solved", "fraction solved"), ("return", "return"))
_EPISODE_BINS = 20


def learning_curves_figure(runs: Sequence[RunRecord], *, title: str | None = None) -> Figure:
    """Two panels (fraction solved; return) against environment steps, one line per label.

    Each label (see :func:`~jose_gym.experiments.results.group_by_label`) is drawn as the mean over
    its seeds with a shaded mean ± s.e.m. band
    (:func:`~jose_gym.experiments.results.learning_curve`) and a legend entry ``"label (n seeds)"``.
    A label whose runs have no evaluation yet falls back to their training episodes (binned into
    about 20 bins of steps, dashed line, legend ``"…, training episodes"``), and the panels'
    y-labels say which data they show. Runs without evaluations are left out of a label whose other
    seeds have some (the legend reads ``"2 of 3 seeds"``).

    Args:
        runs: Runs to draw.
        title: Figure title; defaults to the task (or tasks).

    Returns:
        A :class:`matplotlib.figure.Figure` not attached to pyplot.

    Raises:
        ValueError: No runs, or no run has any evaluation or training episode yet.
    """
    from matplotlib.figure import Figure
    from matplotlib.ticker import EngFormatter

    runs = list(runs)
    if not runs:
        raise ValueError("no runs to plot")
    figure = Figure(figsize=(11.0, 4.2), layout="constrained")
    axes = figure.subplots(1, 2)
    sources_used: set[str] = set()
    no_data: list[str] = []
    for index, (key, group) in enumerate(group_by_label(runs).items()):
        source, used = _pick_source(group)
        if source is None:
            no_data.append(key)
            continue
        sources_used.add(source)
        seeds = f"{len(used)} of {len(group)}" if len(used) < len(group) else str(len(used))
        label = f"{key} ({seeds} seed{'s' * (len(group) != 1)}"
        label += ", training episodes)" if source == "episodes" else ")"
        color = f"C{index % 10}"
        for ax, (metric, _) in zip(axes, _PANELS, strict=True):
            steps, mean, sem, _n = learning_curve(used, metric, source=source, bins=_EPISODE_BINS)
            ax.plot(
                steps,
                mean,
                color=color,
                linestyle="--" if source == "episodes" else "-",
                marker="o" if len(steps) == 1 else None,
                label=label,
            )
            ax.fill_between(steps, mean - sem, mean + sem, color=color, alpha=0.2, linewidth=0)
    if not sources_used:
        raise ValueError(
            f"none of the {len(runs)} runs has evaluations or training episodes yet: nothing "
            "to plot (wait for evaluations.csv / episodes.csv to fill)"
        )
    for ax, (_, name) in zip(axes, _PANELS, strict=True):
        ax.set_xlabel("environment steps")
        ax.set_ylabel(f"{name} ({_describe_sources(sources_used)})")
        ax.xaxis.set_major_formatter(EngFormatter(sep=""))
        ax.grid(alpha=0.3)
    axes[0].set_ylim(-0.05, 1.05)
    axes[1].legend(loc="best", fontsize="small")
    if no_data:
        axes[1].text(
            0.01,
            0.01,
            f"no data yet: {', '.join(no_data)}",
            transform=axes[1].transAxes,
            fontsize="small",
            alpha=0.7,
        )
    tasks = sorted({run.task for run in runs})
    figure.suptitle(title if title is not None else ", ".join(tasks))
    return figure


def plot_learning_curves(
    runs: Sequence[RunRecord] | Sequence[str | os.PathLike[str]],
    out_path: str | os.PathLike[str],
    *,
    title: str | None = None,
) -> Path:
    """Draw :func:`learning_curves_figure` and write it atomically to ``out_path``.

    Args:
        runs: Runs, or run directories / folders of them (read with
            :func:`~jose_gym.experiments.results.find_runs`).
        out_path: Destination file ending in ``.png`` (or ``.pdf``, ``.svg``); its folder is
            created if missing. The file is written beside its destination and renamed, so a
            reader never sees half an image.
        title: Figure title; defaults to the task (or tasks).

    Returns:
        ``out_path`` as a :class:`~pathlib.Path`.

    Raises:
        ValueError: ``out_path`` is a directory or has an unsupported suffix, or there is
            nothing to plot.
    """
    out_path = Path(out_path)
    if out_path.is_dir():
        raise ValueError(f"out_path {out_path} is a directory: give a file such as curves.png")
    fmt = out_path.suffix.lower().lstrip(".")
    if fmt not in FORMATS:
        raise ValueError(
            f"out_path {out_path} must end in one of {', '.join('.' + f for f in FORMATS)}"
        )
    runs = list(runs)
    if runs and not all(isinstance(run, RunRecord) for run in runs):
        runs = find_runs(runs)
    figure = learning_curves_figure(runs, title=title)
    return atomic_savefig(figure, out_path)


def _pick_source(group: Sequence[RunRecord]) -> tuple[str | None, list[RunRecord]]:
    """Evaluations of the runs that have some, else training episodes, else nothing."""
    evaluated = [run for run in group if len(run.evaluations)]
    if evaluated:
        return "evaluations", evaluated
    trained = [run for run in group if len(run.episodes)]
    if trained:
        return "episodes", trained
    return None, []


def _describe_sources(sources: set[str]) -> str:
    if sources == {"evaluations"}:
        return "evaluation"
    if sources == {"episodes"}:
        return "training episodes, binned"
    return "evaluation; dashed: training episodes"
