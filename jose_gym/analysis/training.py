"""``training``: predictive and subspace uncertainty at a run's model checkpoints (paper Fig. 7).

Reads a run's dynamics snapshots, ``RUN/dynamics_snapshots/step_XXXXXXXXX.pt`` (the env step,
9 digits zero-padded; each file a :func:`~jose_gym.dynamics.save_dynamics` checkpoint), and
at each one measures, over one fixed set of held-out transitions:

- predictive uncertainty: ``u`` of :mod:`jose_gym.analysis.predictive` (the trace of the
  MC-dropout mixture's covariance over the joint velocities), averaged over the transitions,
  and beside it its epistemic part (the variance of the samples' predicted means), which the
  paper's caption describes;
- subspace uncertainty: the Fréchet variance of the ``K`` MC-dropout manifolds at each state
  (:func:`~jose_gym.analysis.predictive.subspace_uncertainty`), averaged over the states.

Each point is the mean ± s.e.m. over the states for one run; with several runs, the mean ±
s.e.m. over the runs at the steps they share (the paper: 5 runs, 8 points and the
initialisation). The paper collects the states with the policy at each checkpoint; a run's
policies are not read here, so every checkpoint is measured on the same rollouts, which
isolates the model's change from the change of the visited states.

Example:
    >>> import tempfile
    >>> from jose_gym.dynamics import ControlAffineDynamics, save_dynamics
    >>> from jose_gym.experiments.run_directory import dynamics_snapshot_path
    >>> run = Path(tempfile.mkdtemp())
    >>> model = ControlAffineDynamics(3, 2, 4, rank=1, hidden_sizes=(8,), dropout=(0.1,))
    >>> for step in (0, 500):
    ...     _ = save_dynamics(model, dynamics_snapshot_path(run, step))
    >>> [step for step, _ in find_snapshots(run)]
    [0, 500]
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from jose_gym.analysis.predictive import PAPER_SAMPLES, predictive_stats, subspace_uncertainty
from jose_gym.analysis.report import AnalysisReport, format_number, mean_sem
from jose_gym.analysis.rollouts import Rollouts
from jose_gym.analysis.stats import group_summary
from jose_gym.dynamics import load_dynamics
from jose_gym.experiments.run_directory import (
    DYNAMICS_SNAPSHOTS_DIR,
    dynamics_snapshot_step,
)

__all__ = ["analyze_training", "find_snapshots", "training_figure"]


def find_snapshots(run: str | os.PathLike[str]) -> list[tuple[int, Path]]:
    """The snapshots of a run, by step: ``[(step, path), ...]`` in increasing step.

    Args:
        run: A run directory (holding ``dynamics_snapshots/``) or that folder itself.

    Returns:
        At least one ``(step, path)``.

    Raises:
        ValueError: If there is no such folder, it holds no snapshot, or a file there looks
            like a snapshot but is misnamed (``step_12.pt``: the step needs 9 digits).
    """
    root = Path(run)
    folder = root / DYNAMICS_SNAPSHOTS_DIR if (root / DYNAMICS_SNAPSHOTS_DIR).is_dir() else root
    if not folder.is_dir():
        raise ValueError(
            f"{root} is neither a run directory with {DYNAMICS_SNAPSHOTS_DIR}/ nor such a folder; "
            f"jose train --algo josepi writes one at every checkpoint; or pass "
            f"RUN/{DYNAMICS_SNAPSHOTS_DIR}"
        )
    found, misnamed = [], []
    for path in sorted(folder.iterdir()):
        if path.name.startswith(".") or not path.is_file():
            continue  # atomic-write temporaries, sub-folders
        step = dynamics_snapshot_step(path.name)
        if step is not None:
            found.append((step, path))
        elif path.name.startswith("step_") and path.suffix == ".pt":
            misnamed.append(path.name)
    if misnamed:
        raise ValueError(
            f"{folder} holds snapshot files with misnamed steps: {misnamed[:3]}; a snapshot is "
            "named step_XXXXXXXXX.pt (the env step, 9 digits zero-padded): rename them"
        )
    if not found:
        raise ValueError(
            f"{folder} holds no dynamics snapshot (step_XXXXXXXXX.pt); jose train --algo josepi "
            "writes one at every checkpoint: point at such a run"
        )
    return sorted(found)


def training_figure(numbers: dict[str, Any], title: str):
    """Two panels against env steps: predictive and subspace uncertainty (Fig. 7)."""
    from matplotlib.figure import Figure
    from matplotlib.ticker import EngFormatter

    figure = Figure(figsize=(11.0, 4.2), layout="constrained")
    axes = figure.subplots(1, 2)
    panels = (
        ("predictive", "predictive uncertainty u\n(variance of the MC-dropout mixture)"),
        ("subspace", "subspace uncertainty\n(Fréchet variance of MC-dropout manifolds)"),
    )
    many = len(numbers["runs"]) > 1
    for ax, (key, label) in zip(axes, panels, strict=True):
        for index, run in enumerate(numbers["runs"]):
            steps = [p["step"] for p in run["points"]]
            mean = np.array([p[key]["mean"] for p in run["points"]])
            sem = np.nan_to_num(np.array([p[key]["sem"] for p in run["points"]]))
            ax.plot(
                steps,
                mean,
                "o-",
                color=f"C{index % 10}",
                alpha=0.4 if many else 1.0,
                label=run["name"] if many else f"{run['name']} (± s.e.m. over states)",
            )
            if not many:
                ax.fill_between(steps, mean - sem, mean + sem, color="C0", alpha=0.2, lw=0)
        if many and numbers["across_runs"]:
            steps = [p["step"] for p in numbers["across_runs"]]
            mean = np.array([p[key]["mean"] for p in numbers["across_runs"]])
            sem = np.nan_to_num(np.array([p[key]["sem"] for p in numbers["across_runs"]]))
            ax.plot(steps, mean, "k-", lw=2, label="mean over runs")
            ax.fill_between(steps, mean - sem, mean + sem, color="k", alpha=0.15, lw=0)
        ax.set_xlabel("environment steps")
        ax.set_ylabel(label)
        ax.xaxis.set_major_formatter(EngFormatter(sep=""))
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="best", fontsize="small")
    figure.suptitle(title)
    return figure


def analyze_training(
    runs: list[str | os.PathLike[str]],
    rollouts: Rollouts,
    *,
    task: str | tuple[str, ...] | None = None,
    rank: int | None = None,
    n_samples: int = PAPER_SAMPLES,
    seed: int = 0,
    progress: bool = False,
    title: str = "Epistemic uncertainty over training",
) -> AnalysisReport:
    """The ``training`` analysis of the snapshots of ``runs`` on ``rollouts`` (module docs).

    Args:
        runs: Run directories (or their snapshot folders).
        rollouts: The held-out transitions every snapshot is measured on.
        task: Task id(s) the snapshots must have been made for
            (:func:`~jose_gym.dynamics.load_dynamics`'s ``task``); ``None`` checks sizes only.
        rank: The manifold's rank for full-rank models (``None`` for low-rank ones).
        n_samples: MC-dropout samples per state.
        seed: Seed of the dropout masks (the same masks' seed at every snapshot).
        progress: Show a progress bar over the snapshots.
        title: Heading of the report.

    Returns:
        The report (``training.png``, ``training.md``, ``training.json``).
    """
    from jose_gym.progress import progress_bar

    if not runs:
        raise ValueError("give at least one run directory")
    if len(rollouts) == 0:
        raise ValueError("no transitions to measure on: collect more rollouts")
    listed = [(Path(run), find_snapshots(run)) for run in runs]
    total = sum(len(snaps) for _, snaps in listed)
    out_runs = []
    with progress_bar(total=total, desc="snapshots", unit="model", disable=not progress) as bar:
        for run, snaps in listed:
            points = []
            for step, path in snaps:
                model = load_dynamics(
                    path,
                    state_dim=rollouts.states.shape[1],
                    target_dim=rollouts.targets.shape[1],
                    action_dim=rollouts.actions.shape[1],
                    task=task,
                )
                stats = predictive_stats(
                    model,
                    rollouts.states,
                    rollouts.actions,
                    rollouts.targets,
                    n_samples=n_samples,
                    seed=seed,
                )
                spread = subspace_uncertainty(
                    model, rollouts.states, rank=rank, n_samples=n_samples, seed=seed
                )
                points.append(
                    {
                        "step": step,
                        "file": path.name,
                        "predictive": group_summary(stats.uncertainty),
                        "epistemic": group_summary(stats.epistemic),
                        "subspace": group_summary(spread),
                        "mean_error": float(stats.error.mean()),
                    }
                )
                bar.update(1)
            name = run.parent.name if run.name == DYNAMICS_SNAPSHOTS_DIR else run.name
            out_runs.append({"name": name, "path": str(run), "points": points})
    shared = sorted(set.intersection(*({p["step"] for p in r["points"]} for r in out_runs)))
    across = []
    if len(out_runs) > 1:
        for step in shared:
            at = [next(p for p in r["points"] if p["step"] == step) for r in out_runs]
            across.append(
                {
                    "step": step,
                    "predictive": group_summary([p["predictive"]["mean"] for p in at]),
                    "epistemic": group_summary([p["epistemic"]["mean"] for p in at]),
                    "subspace": group_summary([p["subspace"]["mean"] for p in at]),
                }
            )
    numbers = {
        "runs": out_runs,
        "across_runs": across,
        "n_samples": n_samples,
        "states": len(rollouts),
        "rank": rank,
    }
    lines = [
        "| run | step | predictive uncertainty u | epistemic part | subspace uncertainty | "
        "mean error e |",
        "|---|---|---|---|---|---|",
    ]
    for run in out_runs:
        for p in run["points"]:
            lines.append(
                f"| {run['name']} | {p['step']:,} | "
                f"{mean_sem(p['predictive']['mean'], p['predictive']['sem'])} | "
                f"{mean_sem(p['epistemic']['mean'], p['epistemic']['sem'])} | "
                f"{mean_sem(p['subspace']['mean'], p['subspace']['sem'])} | "
                f"{format_number(p['mean_error'])} |"
            )
    if across:
        lines += [
            "",
            "Mean ± s.e.m. over the runs:",
            "",
            "| step | u | subspace |",
            "|---|---|---|",
        ]
        for p in across:
            lines.append(
                f"| {p['step']:,} | {mean_sem(p['predictive']['mean'], p['predictive']['sem'])} | "
                f"{mean_sem(p['subspace']['mean'], p['subspace']['sem'])} |"
            )
    lines += [
        "",
        f"Each run's value: mean ± s.e.m. over {len(rollouts):,} held-out transitions, "
        f"K = {n_samples} MC-dropout samples per state; the subspace of a sample is the row "
        "space of R (low rank) or the top-rank row space of G (full rank).",
    ]
    figure = training_figure(numbers, title)
    return AnalysisReport("training", title, "\n".join(lines), numbers, figure)
