"""Read training run directories and compare learning across seeds.

A run directory (written by ``jose train``; its format is
:mod:`jose_gym.experiments.run_directory`'s) holds ``run.json`` (task, algo, seed,
total_timesteps, label), ``evaluations.csv`` (one row per periodic deterministic evaluation)
and ``episodes.csv`` (one row per finished training episode). :func:`load_run` reads one,
:func:`find_runs` collects many, :func:`group_by_label` groups the seeds of one configuration,
:func:`learning_curve` averages a metric across seeds with its standard error, and
:func:`final_summary` / :func:`format_summary_table` give the learning-comparison table.

Example:
    >>> import json, tempfile
    >>> run = Path(tempfile.mkdtemp()) / "sac_s0"
    >>> run.mkdir()
    >>> _ = (run / "run.json").write_text(json.dumps(
    ...     {"task": "T-v0", "algo": "sac", "seed": 0, "total_timesteps": 2000}))
    >>> _ = (run / "evaluations.csv").write_text(
    ...     "timesteps,return_mean,return_sem,solved_mean,solved_sem,episodes\\n"
    ...     "1000,1.5,0.1,0.25,0.1,8\\n2000,3.0,0.2,0.5,0.2,8\\n")
    >>> record = load_run(run)
    >>> record.label, record.evaluations.timesteps.tolist(), len(record.episodes)
    ('sac', [1000, 2000], 0)
    >>> steps, mean, sem, n = learning_curve([record], "solved")
    >>> mean.tolist(), sem.tolist(), n
    ([0.25, 0.5], [0.0, 0.0], 1)
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from jose_gym.experiments.run_directory import (
    CHECKPOINT_DIR,
    EPISODES_FILE,
    EVALUATION_COLUMNS,
    EVALUATIONS_FILE,
    MANIFEST_FILE,
    OLD_CHECKPOINT_DIR,
    READ_EPISODE_COLUMNS,
    RUN_FILE,
    RunDirectoryError,
    is_run_directory,
    read_csv,
    run_directories_below,
)

__all__ = [
    "Episodes",
    "Evaluations",
    "FinalSummary",
    "RunRecord",
    "final_summary",
    "find_runs",
    "format_summary_table",
    "group_by_label",
    "learning_curve",
    "load_run",
]

Metric = Literal["solved", "return"]
Source = Literal["evaluations", "episodes"]

_REQUIRED_KEYS = ("task", "algo", "seed", "total_timesteps")
_METRICS = ("solved", "return")
_MAX_LISTED = 12


@dataclass(frozen=True, eq=False)
class Evaluations:
    """Rows of ``evaluations.csv`` as 1-d arrays (all of the same length, possibly 0).

    Attributes:
        timesteps: Environment steps at each evaluation (int64).
        return_mean: Mean evaluation return.
        return_sem: Its standard error over the evaluation episodes.
        solved_mean: Fraction of evaluation episodes solved.
        solved_sem: Its standard error.
        episodes: Number of evaluation episodes (int64).
    """

    timesteps: np.ndarray
    return_mean: np.ndarray
    return_sem: np.ndarray
    solved_mean: np.ndarray
    solved_sem: np.ndarray
    episodes: np.ndarray

    def __len__(self) -> int:
        return len(self.timesteps)

    def metric(self, metric: Metric) -> np.ndarray:
        """The per-evaluation mean of ``"solved"`` or ``"return"``."""
        return self.solved_mean if _check_metric(metric) == "solved" else self.return_mean


@dataclass(frozen=True, eq=False)
class Episodes:
    """Rows of ``episodes.csv`` (finished training episodes) as 1-d arrays.

    Attributes:
        timesteps: Environment steps when the episode ended (int64).
        returns: Episode return (the CSV column ``return``).
        solved: 1.0 if the episode was solved, else 0.0.
        length: Episode length in steps (int64).
    """

    timesteps: np.ndarray
    returns: np.ndarray
    solved: np.ndarray
    length: np.ndarray

    def __len__(self) -> int:
        return len(self.timesteps)

    def metric(self, metric: Metric) -> np.ndarray:
        """The per-episode ``"solved"`` or ``"return"``."""
        return self.solved if _check_metric(metric) == "solved" else self.returns


@dataclass(frozen=True, eq=False)
class RunRecord:
    """One training run read from its directory.

    Attributes:
        path: The run directory.
        task: Gymnasium id the agent was trained on.
        algo: ``"josepi"``, ``"sac"``, ``"sar"`` or ``"sdsar"``.
        seed: Training seed.
        label: Legend label (``run.json``'s ``label``, else ``algo``).
        total_timesteps: Planned training length.
        evaluations: Periodic evaluations (empty if none were written yet).
        episodes: Finished training episodes (empty if none were written yet).
        config: The whole ``run.json`` (other keys included).
    """

    path: Path
    task: str
    algo: str
    seed: int
    label: str
    total_timesteps: int
    evaluations: Evaluations
    episodes: Episodes
    config: Mapping[str, Any] = field(default_factory=dict, repr=False)

    @property
    def evaluated_to_its_end(self) -> bool:
        """Whether its evaluations reach its planned steps: the run trained to the end (its
        checkpoints may since have been dropped)."""
        return len(self.evaluations) > 0 and self.evaluations.timesteps.max() >= (
            self.total_timesteps
        )


@dataclass(frozen=True)
class FinalSummary:
    """A metric at the last evaluation of each run of one label, over seeds.

    Attributes:
        label: Group key (see :func:`group_by_label`).
        metric: ``"solved"`` or ``"return"``.
        mean: Mean over seeds of each run's last evaluation (NaN if no run has evaluations).
        sem: ``std(ddof=1) / sqrt(n_seeds)``; 0 for one seed, NaN for none.
        n_seeds: Runs with at least one evaluation.
        n_runs: All runs of the label.
        timesteps: Step of the last evaluation (the smallest over seeds if they differ; 0 if
            there is none).
        max_timesteps: The largest such step (equal to ``timesteps`` when the seeds agree).
    """

    label: str
    metric: str
    mean: float
    sem: float
    n_seeds: int
    n_runs: int
    timesteps: int
    max_timesteps: int


# ----------------------------------------------------------------------------------- loading


def load_run(path: str | os.PathLike[str]) -> RunRecord:
    """Read one run directory.

    Args:
        path: A directory holding ``run.json`` and, once training has progressed,
            ``evaluations.csv`` and ``episodes.csv`` (missing CSVs read as empty).

    Returns:
        The run's :class:`RunRecord`.

    Raises:
        RunDirectoryError: The directory is missing or has no ``run.json`` (the message lists
            the run directories next to it), ``run.json`` lacks a key, is not JSON or names
            another run id than the run's checkpoint, or a CSV misses a column or holds a
            non-numeric value (the message names file and column).
    """
    path = Path(path)
    meta_path = path / RUN_FILE
    if not path.is_dir():
        what = "is a file, not a run directory" if path.exists() else "does not exist"
        raise RunDirectoryError(f"run directory {path} {what}; {_describe_neighbours(path)}")
    if not meta_path.is_file():
        inside = run_directories_below(path)
        hint = (
            f"; it contains run directories ({_list_names(inside, path)}): pass the folder "
            f"to find_runs / `jose plot` to read them all"
            if inside
            else f"; {_describe_neighbours(path)}"
        )
        raise RunDirectoryError(f"{path} is not a run directory: it has no run.json{hint}")
    meta = _read_meta(meta_path)
    _check_run_id(path, meta, meta_path)
    label = meta.get("label")
    if label is not None and not isinstance(label, str):
        raise RunDirectoryError(f"{meta_path}: 'label' must be a string, got {label!r}")
    return RunRecord(
        path=path,
        task=_typed(meta, "task", str, meta_path),
        algo=_typed(meta, "algo", str, meta_path),
        seed=_typed(meta, "seed", int, meta_path),
        label=label or meta["algo"],
        total_timesteps=_typed(meta, "total_timesteps", int, meta_path),
        evaluations=Evaluations(*read_csv(path / EVALUATIONS_FILE, EVALUATION_COLUMNS)),
        episodes=Episodes(*read_csv(path / EPISODES_FILE, READ_EPISODE_COLUMNS)),
        config=meta,
    )


def find_runs(
    paths: str | os.PathLike[str] | Iterable[str | os.PathLike[str]],
) -> list[RunRecord]:
    """Load every run under ``paths``.

    Args:
        paths: Run directories and/or folders searched recursively for run directories
            (folders holding ``run.json``). A single path is accepted too.

    Returns:
        The runs in argument order, each folder's runs sorted by path; a run reached twice
        (e.g. through a folder and directly) is listed once.

    Raises:
        RunDirectoryError: A path does not exist, or no run directory was found at all.
    """
    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    paths = [Path(p) for p in paths]
    if not paths:
        raise RunDirectoryError("no paths given: pass run directories or folders holding them")
    runs: list[RunRecord] = []
    seen: set[Path] = set()
    for path in paths:
        if is_run_directory(path) or not path.is_dir():
            found = [path]  # a run, or a missing path that load_run explains
        else:
            found = run_directories_below(path)
            if not found:
                raise RunDirectoryError(
                    f"no run directories (folders holding run.json) found under {path}"
                )
        for run_dir in found:
            key = run_dir.resolve()
            if key not in seen:
                seen.add(key)
                runs.append(load_run(run_dir))
    return runs


def group_by_label(runs: Iterable[RunRecord]) -> dict[str, list[RunRecord]]:
    """Group runs (the seeds of one configuration) by label, and by task if there are several.

    Args:
        runs: Runs to group.

    Returns:
        ``{key: runs}`` in order of first appearance; the key is the label, or
        ``"label / task"`` when the runs span more than one task.

    Example:
        >>> r = lambda label, task: RunRecord(Path("."), task, "sac", 0, label, 1, *(None,) * 2)
        >>> list(group_by_label([r("a", "T"), r("b", "T"), r("a", "T")]))
        ['a', 'b']
        >>> list(group_by_label([r("a", "T"), r("a", "U")]))
        ['a / T', 'a / U']
    """
    runs = list(runs)
    several_tasks = len({run.task for run in runs}) > 1
    groups: dict[str, list[RunRecord]] = {}
    for run in runs:
        key = f"{run.label} / {run.task}" if several_tasks else run.label
        groups.setdefault(key, []).append(run)
    return groups


# --------------------------------------------------------------------------------- statistics


def learning_curve(
    runs: Sequence[RunRecord],
    metric: Metric = "solved",
    *,
    source: Source = "evaluations",
    bins: int = 20,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Mean and standard error of a metric across runs (seeds), against environment steps.

    With ``source="evaluations"`` the curve uses each run's evaluation rows. Runs evaluated at
    the same steps are compared there; when their grids differ they are aligned on the steps
    they all share, and when (almost) none is shared (fewer than two, while the runs have more
    in their common range) each run is linearly interpolated onto the evaluation steps of the
    run with the fewest evaluations inside the common range of steps.

    With ``source="episodes"`` (for runs that have no evaluations yet) the training episodes
    are binned into ``bins`` equal bins of steps over the runs' common range, a run's value
    in a bin being the mean over its episodes there; bins empty for any run are dropped and
    the steps are the bin centres.

    Args:
        runs: Runs to average (normally one label's seeds).
        metric: ``"solved"`` (fraction solved) or ``"return"``.
        source: ``"evaluations"`` or ``"episodes"``.
        bins: Number of bins for ``source="episodes"``.

    Returns:
        ``(timesteps, mean, sem, n)``: int64 steps, the mean over runs, the standard error
        ``std(ddof=1) / sqrt(n)`` (0 when ``n == 1``) and the number of runs ``n``.

    Raises:
        ValueError: No runs, an unknown metric or source, a run without rows of that source,
            or runs whose step ranges do not overlap.
    """
    metric = _check_metric(metric)
    runs = list(runs)
    if not runs:
        raise ValueError("learning_curve needs at least one run")
    if source == "evaluations":
        steps, values = _aligned_evaluations(runs, metric)
    elif source == "episodes":
        steps, values = _binned_episodes(runs, metric, bins)
    else:
        raise ValueError(f"source must be 'evaluations' or 'episodes', got {source!r}")
    mean, sem = _mean_sem(values)
    return steps, mean, sem, len(runs)


def final_summary(runs: Iterable[RunRecord], metric: Metric = "solved") -> dict[str, FinalSummary]:
    """Per label: the metric at each run's last evaluation, mean ± s.e.m. over seeds.

    Runs without evaluations are left out of the statistics (``n_seeds`` counts the runs that
    have some, ``n_runs`` all of them).

    Args:
        runs: Runs of one or more labels.
        metric: ``"solved"`` or ``"return"``.

    Returns:
        ``{key: FinalSummary}`` keyed as :func:`group_by_label`.
    """
    metric = _check_metric(metric)
    summaries = {}
    for key, group in group_by_label(runs).items():
        evaluated = [run for run in group if len(run.evaluations)]
        last = [_last_evaluation(run, metric) for run in evaluated]
        steps = [step for step, _ in last]
        if evaluated:
            mean, sem = (float(v[0]) for v in _mean_sem(np.array([[v] for _, v in last])))
        else:
            mean = sem = math.nan
        summaries[key] = FinalSummary(
            label=key,
            metric=metric,
            mean=mean,
            sem=sem,
            n_seeds=len(evaluated),
            n_runs=len(group),
            timesteps=min(steps, default=0),
            max_timesteps=max(steps, default=0),
        )
    return summaries


def format_summary_table(runs: Iterable[RunRecord]) -> str:
    """The learning-comparison table, in Markdown, one row per label.

    Columns: label | seeds | steps | fraction solved mean ± s.e.m. | return mean ± s.e.m.,
    each at the last evaluation of every run (see :func:`final_summary`). ``seeds`` reads
    ``"2 of 3"`` when some runs have no evaluation yet, ``steps`` a range when the seeds'
    last evaluations differ.

    Example:
        >>> print(format_summary_table([]))
        | label | seeds | steps | fraction solved (mean ± s.e.m.) | return (mean ± s.e.m.) |
        | :---- | ----: | ----: | ------------------------------: | ---------------------: |
    """
    runs = list(runs)
    solved = final_summary(runs, "solved")
    returns = final_summary(runs, "return")
    header = ["label", "seeds", "steps", "fraction solved (mean ± s.e.m.)"]
    header.append("return (mean ± s.e.m.)")
    rows = []
    for key, row in solved.items():
        seeds = str(row.n_seeds) if row.n_seeds == row.n_runs else f"{row.n_seeds} of {row.n_runs}"
        if row.n_seeds == 0:
            steps, solved_text, return_text = "no evaluations yet", "–", "–"
        else:
            steps = _format_steps(row.timesteps)
            if row.max_timesteps != row.timesteps:
                steps += f"–{_format_steps(row.max_timesteps)}"
            solved_text = f"{row.mean:.2f} ± {row.sem:.2f}"
            ret = returns[key]
            digits = 2 if abs(ret.mean) < 10 else 1
            return_text = f"{ret.mean:.{digits}f} ± {ret.sem:.{digits}f}"
        rows.append([key.replace("|", "\\|"), seeds, steps, solved_text, return_text])
    rule = [":" + "-" * (len(header[0]) - 1)] + ["-" * (len(h) - 1) + ":" for h in header[1:]]
    lines = [header, rule, *rows]
    return "\n".join("| " + " | ".join(cells) + " |" for cells in lines)


# ----------------------------------------------------------------------------------- helpers


def _check_metric(metric: str) -> Metric:
    if metric not in _METRICS:
        raise ValueError(f"metric must be 'solved' or 'return', got {metric!r}")
    return metric  # type: ignore[return-value]


def _mean_sem(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and standard error over axis 0 of ``(n_runs, n_points)`` values."""
    mean = values.mean(axis=0)
    if len(values) < 2:
        return mean, np.zeros_like(mean)
    return mean, values.std(axis=0, ddof=1) / np.sqrt(len(values))


def _unique_steps(steps: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sort by step; for a step written twice (a resumed run) keep its last row."""
    order = np.argsort(steps, kind="stable")
    steps, values = steps[order], values[order]
    keep = np.append(steps[1:] != steps[:-1], True)
    return steps[keep], values[keep]


def _last_evaluation(run: RunRecord, metric: Metric) -> tuple[int, float]:
    steps, values = _unique_steps(run.evaluations.timesteps, run.evaluations.metric(metric))
    return int(steps[-1]), float(values[-1])


def _without_rows(runs: Sequence[RunRecord], source: str) -> None:
    empty = [str(run.path) for run in runs if not len(getattr(run, source))]
    if empty:
        hint = " (use source='episodes' for runs not evaluated yet)" * (source == "evaluations")
        raise ValueError(f"no {source} rows yet in {', '.join(empty)}{hint}")


def _common_range(curves: list[tuple[np.ndarray, np.ndarray]], runs, source) -> tuple[int, int]:
    low = max(int(steps[0]) for steps, _ in curves)
    high = min(int(steps[-1]) for steps, _ in curves)
    if low > high:
        spans = ", ".join(
            f"{run.path} [{steps[0]}, {steps[-1]}]"
            for run, (steps, _) in zip(runs, curves, strict=True)
        )
        raise ValueError(f"the runs' {source} cover no common range of steps: {spans}")
    return low, high


def _aligned_evaluations(runs: Sequence[RunRecord], metric: Metric):
    _without_rows(runs, "evaluations")
    curves = [
        _unique_steps(run.evaluations.timesteps, run.evaluations.metric(metric)) for run in runs
    ]
    low, high = _common_range(curves, runs, "evaluations")
    inside = [steps[(steps >= low) & (steps <= high)] for steps, _ in curves]
    coarsest = min((grid for grid in inside if len(grid)), key=len)
    shared = inside[0]
    for grid in inside[1:]:
        shared = np.intersect1d(shared, grid)
    if len(shared) >= min(2, len(coarsest)):
        values = [vals[np.isin(steps, shared)] for steps, vals in curves]
        return shared.astype(np.int64), np.stack(values)
    values = [np.interp(coarsest, steps, vals) for steps, vals in curves]
    return coarsest.astype(np.int64), np.stack(values)


def _binned_episodes(runs: Sequence[RunRecord], metric: Metric, bins: int):
    if not isinstance(bins, int) or bins < 1:
        raise ValueError(f"bins must be a positive integer, got {bins!r}")
    _without_rows(runs, "episodes")
    orders = [np.argsort(run.episodes.timesteps, kind="stable") for run in runs]
    curves = [
        (run.episodes.timesteps[order], run.episodes.metric(metric)[order])
        for run, order in zip(runs, orders, strict=True)
    ]
    low, high = _common_range(curves, runs, "episodes")
    if low == high:
        edges = np.array([low - 0.5, high + 0.5])
    else:
        edges = np.linspace(low, high, bins + 1)
    sums, counts = [], []
    for steps, vals in curves:
        counts.append(np.histogram(steps, edges)[0])
        sums.append(np.histogram(steps, edges, weights=vals)[0])
    counts, sums = np.stack(counts), np.stack(sums)
    full = np.all(counts > 0, axis=0)
    centres = np.rint((edges[:-1] + edges[1:]) / 2).astype(np.int64)
    return centres[full], sums[:, full] / counts[:, full]


def _read_meta(meta_path: Path) -> dict[str, Any]:
    try:
        meta = json.loads(meta_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise RunDirectoryError(f"{meta_path} is not valid JSON: {error}") from error
    if not isinstance(meta, dict):
        raise RunDirectoryError(f"{meta_path} must hold a JSON object, got {type(meta).__name__}")
    missing = [key for key in _REQUIRED_KEYS if key not in meta]
    if missing:
        raise RunDirectoryError(
            f"{meta_path} lacks {', '.join(map(repr, missing))} (a run.json needs "
            f"{', '.join(_REQUIRED_KEYS)}; label is optional)"
        )
    return meta


def _check_run_id(path: Path, meta: Mapping[str, Any], meta_path: Path) -> None:
    """Refuse a ``run.json`` whose run id differs from the one its checkpoint's manifest
    records (``jose train`` writes both): a run file replaced by another run's."""
    run_id = meta.get("run_id")
    if not isinstance(run_id, str):
        return  # written by hand or by an older jose_gym
    for folder in (CHECKPOINT_DIR, OLD_CHECKPOINT_DIR):
        manifest = path / folder / MANIFEST_FILE
        if not manifest.is_file():
            continue
        try:
            recorded = json.loads(manifest.read_text()).get("run_id")
        except (ValueError, OSError, AttributeError):
            return  # a damaged manifest: the checkpoint readers name it
        if isinstance(recorded, str) and recorded != run_id:
            raise RunDirectoryError(
                f"{meta_path} belongs to run {run_id}, but {manifest} to run {recorded}: "
                "run.json was replaced by another run's; put back this run's own run.json"
            )
        return


def _typed(meta: Mapping[str, Any], key: str, kind: type, meta_path: Path):
    value = meta[key]
    if not isinstance(value, kind) or isinstance(value, bool):
        raise RunDirectoryError(f"{meta_path}: {key!r} must be {kind.__name__}, got {value!r}")
    return value


def _describe_neighbours(path: Path) -> str:
    parent = path.parent
    if not parent.is_dir():
        return f"there are no run directories next to it ({parent} does not exist either)"
    siblings = sorted(
        child for child in parent.iterdir() if child != path and is_run_directory(child)
    )
    if not siblings:
        return f"there are no run directories (folders holding run.json) in {parent}"
    return f"run directories in {parent}: {_list_names(siblings, parent)}"


def _list_names(paths: Sequence[Path], base: Path) -> str:
    names = [str(p.relative_to(base)) for p in paths[:_MAX_LISTED]]
    more = len(paths) - len(names)
    return ", ".join(names) + (f" and {more} more" if more > 0 else "")


def _format_steps(steps: int) -> str:
    """``1500 -> '1.5k'``, ``2_000_000 -> '2M'``."""
    for scale, suffix in ((1_000_000, "M"), (1_000, "k")):
        if abs(steps) >= scale:
            return f"{steps / scale:.3g}{suffix}"
    return str(steps)
