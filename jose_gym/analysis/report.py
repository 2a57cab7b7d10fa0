"""What every analysis writes: a PNG figure, a Markdown table and a JSON of its numbers.

An analysis returns an :class:`AnalysisReport`; :func:`write_report` writes
``<out>/<name>.png``, ``<out>/<name>.md`` and ``<out>/<name>.json``, each atomically. The JSON
holds the numbers behind the table and the figure, plus the context (task, checkpoint,
rollouts, command), and is strict JSON: a NaN (an empty group) is written as ``null``.

Example:
    >>> import tempfile
    >>> from matplotlib.figure import Figure
    >>> figure = Figure()
    >>> _ = figure.subplots().plot([0, 1], [1, 0])
    >>> report = AnalysisReport("demo", "A demo", "| a |\\n|---|\\n| 1 |\\n", {"a": 1.0}, figure)
    >>> paths = write_report(report, tempfile.mkdtemp(), {"task": "T"})
    >>> sorted(p.suffix for p in paths.values())
    ['.json', '.md', '.png']
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from jose_gym.atomic import atomic_savefig, atomic_write_text

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = [
    "AnalysisReport",
    "format_interval",
    "format_number",
    "json_ready",
    "mean_sem",
    "write_report",
]


@dataclass(frozen=True, eq=False)
class AnalysisReport:
    """One analysis's outputs, before they are written.

    Attributes:
        name: File stem, e.g. ``"contact"``.
        title: Heading of the Markdown file and the figure.
        markdown: The Markdown body (tables and definitions), without the heading.
        numbers: JSON-able numbers (numpy values and arrays are converted on writing).
        figure: A :class:`matplotlib.figure.Figure` not attached to pyplot.
    """

    name: str
    title: str
    markdown: str
    numbers: dict[str, Any]
    figure: Figure


def json_ready(value: Any) -> Any:
    """``value`` with numpy scalars and arrays as Python lists/numbers, NaN/inf as ``None``.

    Example:
        >>> json_ready({"a": np.array([1.0, np.nan]), "b": np.int64(3)})
        {'a': [1.0, None], 'b': 3}
    """
    if isinstance(value, dict):
        return {str(k): json_ready(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_ready(v) for v in value]
    if isinstance(value, np.ndarray):
        return json_ready(value.tolist())
    if isinstance(value, np.bool_ | bool):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating | float):
        value = float(value)
        return value if math.isfinite(value) else None
    return value


def format_number(value: float | None, digits: int = 4) -> str:
    """``digits`` significant digits, ``"n/a"`` for a missing or NaN value.

    Example:
        >>> format_number(0.15234), format_number(float("nan")), format_number(12345.6)
        ('0.1523', 'n/a', '1.235e+04')
    """
    if value is None or not math.isfinite(float(value)):
        return "n/a"
    return f"{float(value):.{digits}g}"


def format_interval(low: float | None, high: float | None, digits: int = 3) -> str:
    """``"[low, high]"`` with ``digits`` decimals; ``"n/a"`` when either end is missing or NaN
    (e.g. the episode bootstrap of one episode, :func:`~jose_gym.analysis.stats.bootstrap_pearson`).

    Example:
        >>> format_interval(0.25, 0.5), format_interval(float("nan"), 0.5), format_interval(None, 1)
        ('[0.250, 0.500]', 'n/a', 'n/a')
    """
    if low is None or high is None or not (math.isfinite(low) and math.isfinite(high)):
        return "n/a"
    return f"[{low:.{digits}f}, {high:.{digits}f}]"


def mean_sem(mean: float | None, sem: float | None, digits: int = 4) -> str:
    """``"mean ± sem"`` (``"n/a"`` parts where missing).

    Example:
        >>> mean_sem(0.1523, 0.0011)
        '0.1523 ± 0.0011'
    """
    return f"{format_number(mean, digits)} ± {format_number(sem, 2)}"


def write_report(
    report: AnalysisReport, out_dir: str | os.PathLike[str], context: dict[str, Any]
) -> dict[str, Path]:
    """Write the report's PNG, Markdown and JSON into ``out_dir`` (created if missing).

    Args:
        report: The analysis's outputs.
        out_dir: Destination folder.
        context: Where the numbers come from (task, checkpoint, rollouts, command, ...):
            listed under the Markdown heading and stored in the JSON under ``"context"``.

    Returns:
        ``{"png": path, "md": path, "json": path}``.

    Raises:
        ValueError: If ``out_dir`` exists and is not a folder.
    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} is a file; give a folder for the PNG, MD and JSON")
    lines = [f"# {report.title}", ""]
    for key, value in context.items():
        shown = ", ".join(map(str, value)) if isinstance(value, list | tuple) else value
        lines.append(f"- {key}: {shown if key != 'command' else f'`{shown}`'}")
    text = "\n".join(lines) + "\n\n" + report.markdown.rstrip() + "\n"
    payload = {"analysis": report.name, "context": context, **report.numbers}
    encoded = json.dumps(json_ready(payload), indent=2, allow_nan=False) + "\n"
    paths = {
        "png": out / f"{report.name}.png",
        "md": out / f"{report.name}.md",
        "json": out / f"{report.name}.json",
    }
    atomic_savefig(report.figure, paths["png"])
    atomic_write_text(paths["md"], text)
    atomic_write_text(paths["json"], encoded)
    return paths
