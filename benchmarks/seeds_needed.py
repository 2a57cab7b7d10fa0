"""How many seeds would separate two cells of a learning comparison? The test's power, by seeds.

For one folder aggregated by ``benchmarks/learning_comparison.py`` (or ``jose sweep``), and one
reference cell against each other cell, the probability that an experiment of ``n`` seeds a
cell finds the reference improving (rliable's probability of improvement, its 95 % CI above
0.5), for each ``n`` of ``--seeds``, simulated from the folder's own runs
(:func:`jose_gym.experiments.power.improvement_power`: each cell's observed scores stand in for
its distribution). Before adding ten runs a cell, it says how often they would settle the
question if the cells differ as much as their runs so far show.

Nothing is rerun: the per-run scores are read from the folder's ``comparison.json``.

Output (``--out``, default ``benchmarks/results/seeds_needed/<folder name>``):
``seeds_needed.md``, ``.json`` and ``.png`` (power against seeds, one line a cell), written
atomically.

Run::

    python benchmarks/seeds_needed.py benchmarks/runs/manipulation/keyturn_fixed \\
        --reference josepi --over josepi-static frechet --score solved_auc
"""

from __future__ import annotations

import argparse
import itertools
import json
import shlex
import sys
import time
from pathlib import Path
from typing import Any

from jose_gym.atomic import atomic_savefig, atomic_write_text
from jose_gym.experiments.comparison import SCORES
from jose_gym.experiments.power import improvement_power
from jose_gym.progress import progress_bar

ROOT = Path(__file__).resolve().parent


def cell_scores(comparison: Path, score: str) -> dict[str, list[float]]:
    """Per cell of ``comparison.json``: its runs' ``score``, in seed order."""
    data = json.loads(comparison.read_text())
    try:
        runs = data["runs"]
    except KeyError as error:
        raise ValueError(
            f"{comparison} has no per-run scores ('runs'): aggregate the folder again with "
            "this checkout's learning_comparison.py --aggregate-only"
        ) from error
    return {label: [float(run[score]) for run in found] for label, found in runs.items()}


def power_table(
    scores: dict[str, list[float]],
    reference: str,
    over: list[str],
    seeds: list[int],
    experiments: int,
    reps: int,
) -> dict[str, list[dict[str, Any]]]:
    """Per cell of ``over``: the reference's power over it at each number of ``seeds``."""
    missing = [label for label in [reference, *over] if label not in scores]
    if missing:
        raise ValueError(
            f"no cell {', '.join(missing)} in the comparison (cells: {', '.join(scores)})"
        )
    table: dict[str, list[dict[str, Any]]] = {label: [] for label in over}
    with progress_bar(total=len(over) * len(seeds), desc="seeds needed", file=sys.stderr) as bar:
        for label, n in itertools.product(over, seeds):
            found = improvement_power(
                scores[reference], scores[label], n, experiments=experiments, reps=reps
            )
            bar.update()
            table[label].append(
                {
                    "seeds": n,
                    "power": found.power,
                    "median_low": found.median_interval[0],
                    "median_high": found.median_interval[1],
                }
            )
    return table


def markdown(
    table: dict[str, list[dict[str, Any]]],
    scores: dict[str, list[float]],
    reference: str,
    score: str,
    command: str,
    experiments: int,
) -> str:
    lines = [
        f"# Seeds needed: {reference} over each cell, {score}",
        "",
        f"Power: the share of {experiments} simulated experiments (each cell's seeds drawn "
        "from its observed runs) whose 95 % stratified-bootstrap CI of the probability of "
        f"improvement lies above 0.5; beside it their median CI. Observed runs: {reference} "
        f"{len(scores[reference])}, "
        + ", ".join(f"{label} {len(scores[label])}" for label in table)
        + f". Made by `{command}`.",
        "",
        "| over | seeds a cell | power | median CI |",
        "|---|---:|---:|---|",
    ]
    for label, rows in table.items():
        for row in rows:
            lines.append(
                f"| {label} | {row['seeds']} | {row['power']:.2f} | "
                f"[{row['median_low']:.2f}, {row['median_high']:.2f}] |"
            )
    return "\n".join(lines) + "\n"


def figure(table: dict[str, list[dict[str, Any]]], reference: str, score: str, path: Path) -> Path:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.0, 4.0))
    ax = fig.subplots()
    for label, rows in table.items():
        ax.plot([r["seeds"] for r in rows], [r["power"] for r in rows], "o-", label=label)
    ax.axhline(0.8, color="grey", linewidth=0.8, linestyle="--")
    ax.set_ylim(0, 1)
    ax.set_xlabel("seeds a cell")
    ax.set_ylabel("P(the CI of P(improvement) clears 0.5)")
    ax.set_title(f"{reference} over each cell: power by seeds ({score})")
    ax.legend(title="over")
    fig.tight_layout()
    return atomic_savefig(fig, path, dpi=130)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("folder", type=Path, help="a folder holding comparison.json")
    parser.add_argument("--reference", required=True, help="the cell hoped to improve")
    parser.add_argument("--over", nargs="+", help="the cells to beat (default: every other one)")
    parser.add_argument("--score", choices=SCORES, default="solved_auc")
    parser.add_argument("--seeds", type=int, nargs="+", default=[10, 15, 20, 30, 40])
    parser.add_argument("--experiments", type=int, default=1000)
    parser.add_argument("--reps", type=int, default=2000, help="bootstrap resamples")
    parser.add_argument("--out", type=Path, help="default: results/seeds_needed/<folder name>")
    args = parser.parse_args(argv)
    given = sys.argv[1:] if argv is None else argv
    command = shlex.join(["python", "benchmarks/seeds_needed.py", *given])
    try:
        scores = cell_scores(args.folder / "comparison.json", args.score)
        over = args.over or [label for label in scores if label != args.reference]
        start = time.perf_counter()
        table = power_table(scores, args.reference, over, args.seeds, args.experiments, args.reps)
    except (OSError, ValueError) as error:
        print(f"seeds_needed: {error}", file=sys.stderr)
        return 1
    out = args.out or ROOT / "results" / "seeds_needed" / args.folder.resolve().name
    out.mkdir(parents=True, exist_ok=True)
    text = markdown(table, scores, args.reference, args.score, command, args.experiments)
    record = {
        "command": command,
        "reference": args.reference,
        "score": args.score,
        "experiments": args.experiments,
        "reps": args.reps,
        "observed": {label: scores[label] for label in [args.reference, *over]},
        "power": table,
    }
    atomic_write_text(out / "seeds_needed.md", text)
    atomic_write_text(out / "seeds_needed.json", json.dumps(record, indent=2))
    figure(table, args.reference, args.score, out / "seeds_needed.png")
    print(text)
    print(f"{time.perf_counter() - start:.0f} s; written: {out}/seeds_needed.{{md,json,png}}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
