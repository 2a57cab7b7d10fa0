"""Issue 19's claim at a glance: does the manifold learn faster than the raw muscles, and
faster than one fixed subspace? One figure, every task with a learning comparison.

For each task the probability of improvement (rliable, 95 % stratified-bootstrap CI) of the
agent on the state-dependent manifold over two controls: the same agent on the 39 raw muscles,
and the same agent on one fixed subspace of the same manifold (its Fréchet mean; for JoSEPi the
Fréchet-mean span of its own precoders, ``--static-precoder``). Two scores, each a panel: the
area under the return curve and the area under the solved curve (the mean of a run's
evaluations; on HandReachFixed few evaluations reach the solved threshold, so its solved
panel is mostly ties at zero). The issue's target is a task where both CIs of one agent lie
above 0.5.

Nothing is recomputed: the script reads each folder's committed ``comparison.json`` (written by
``benchmarks/learning_comparison.py --aggregate-only`` with the reference among
``--reference``), so the figure is as current as those files; rerun it after an aggregate.

Output (``--out``, default ``benchmarks/results/improvement_at_a_glance``): ``improvement.png``,
``improvement.md`` and ``improvement.json``, written atomically.

Run::

    python benchmarks/improvement_at_a_glance.py
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from jose_gym.atomic import atomic_savefig, atomic_write_text
from jose_gym.experiments.comparison import read_improvement

ROOT = Path(__file__).resolve().parent
SCORES = {"return_auc": "area under the return curve", "solved_auc": "area under the solved curve"}


@dataclass(frozen=True)
class Contrast:
    """One agent on the manifold against one control, in one folder's ``comparison.json``.

    Attributes:
        task: The task's short name, for the figure.
        agent: What learns (``"SAC"`` or ``"JoSEPi, no draws"``).
        comparison: The folder's ``comparison.json``, relative to ``benchmarks/``.
        reference: The cell on the manifold (one of the file's ``references``).
        control: The cell it is compared with.
        kind: ``"raw"`` (the 39 muscles) or ``"fixed"`` (one fixed subspace of the manifold).
    """

    task: str
    agent: str
    comparison: str
    reference: str
    control: str
    kind: str


_HANDREACH = "runs/handreach_fixed/comparison.json"
_KEYTURN = "runs/manipulation/keyturn_fixed/comparison.json"
_KEYTURN_JOSEPI = "results/josepi_det_20_seeds/comparison.json"
"""The pre-registered 20-seed test of JoSEPi without its draws against its static control."""
_OBJHOLD = "runs/manipulation/objhold_fixed/comparison.json"
_BAODING = "runs/manipulation/baoding/comparison.json"

CONTRASTS = (
    Contrast("HandReachFixed", "SAC", _HANDREACH, "jose", "raw", "raw"),
    Contrast("HandReachFixed", "SAC", _HANDREACH, "jose", "frechet", "fixed"),
    Contrast("KeyTurnFixed", "SAC", _KEYTURN, "jose", "raw", "raw"),
    Contrast("KeyTurnFixed", "SAC", _KEYTURN, "jose", "frechet", "fixed"),
    Contrast("KeyTurnFixed", "JoSEPi, no draws", _KEYTURN_JOSEPI, "josepi-det", "raw", "raw"),
    Contrast(
        "KeyTurnFixed", "JoSEPi, no draws", _KEYTURN_JOSEPI, "josepi-det", "josepi-static", "fixed"
    ),
    Contrast("ObjHoldFixed", "SAC", _OBJHOLD, "jose", "raw", "raw"),
    Contrast("ObjHoldFixed", "SAC", _OBJHOLD, "jose", "frechet", "fixed"),
    Contrast("Baoding", "SAC", _BAODING, "jose", "raw", "raw"),
    Contrast("Baoding", "SAC", _BAODING, "jose", "frechet", "fixed"),
)
"""Top to bottom in the figure: the manipulation tasks after the reaching one."""


def improvement(contrast: Contrast, root: Path = ROOT) -> dict[str, Any]:
    """The contrast's row: point, low and high on each of :data:`SCORES`, and the seeds.

    Raises:
        ValueError: When the file lacks the reference or the control; it names the aggregate
            that would write them.
    """
    scores, seeds = read_improvement(
        root / contrast.comparison, contrast.reference, contrast.control
    )
    row: dict[str, Any] = {**vars(contrast), "seeds": seeds}
    for score in SCORES:
        point, low, high = scores[score]
        row[score] = {"point": point, "low": low, "high": high}
    return row


def _name(row: dict[str, Any]) -> str:
    control = "raw muscles" if row["kind"] == "raw" else "fixed subspace"
    seeds = row["seeds"]
    return (
        f"{row['task']} · {row['agent']} over {control} "
        f"({seeds[row['reference']]} v {seeds[row['control']]})"
    )


def markdown(rows: list[dict[str, Any]]) -> str:
    lines = [
        "# Issue 19 at a glance: the manifold against the raw muscles and one fixed subspace",
        "",
        "Probability of improvement of the agent on the manifold over each control, rliable, "
        "95 % stratified-bootstrap CI, from each folder's committed `comparison.json`. "
        "Made by `python benchmarks/improvement_at_a_glance.py`. **Bold**: CI above 0.5.",
        "",
        "| task | agent | control | seeds (agent v control) | "
        + " | ".join(SCORES.values())
        + " |",
        "|---|---|---|---|" + "---|" * len(SCORES),
    ]
    for row in rows:
        cells = []
        for score in SCORES:
            value = row[score]
            text = f"{value['point']:.2f} [{value['low']:.2f}, {value['high']:.2f}]"
            cells.append(f"**{text}**" if value["low"] > 0.5 else text)
        seeds = row["seeds"]
        lines.append(
            f"| {row['task']} | {row['agent']} (`{row['reference']}`) | `{row['control']}` | "
            f"{seeds[row['reference']]} v {seeds[row['control']]} | " + " | ".join(cells) + " |"
        )
    return "\n".join(lines) + "\n"


def figure(rows: list[dict[str, Any]], path: Path) -> Path:
    """One panel a score; one line a contrast, filled where its CI clears 0.5."""
    from matplotlib.figure import Figure

    colours = {"raw": "tab:blue", "fixed": "tab:orange"}
    fig = Figure(figsize=(11.0, 0.42 * len(rows) + 2.0), layout="constrained")
    axes = fig.subplots(1, len(SCORES), sharey=True)
    ys = list(range(len(rows)))[::-1]
    for ax, (score, title) in zip(axes, SCORES.items(), strict=True):
        for y, row in zip(ys, rows, strict=True):
            value = row[score]
            colour = colours[row["kind"]]
            ax.errorbar(
                value["point"],
                y,
                xerr=[[value["point"] - value["low"]], [value["high"] - value["point"]]],
                fmt="o",
                color=colour,
                markerfacecolor=colour if value["low"] > 0.5 else "white",
                capsize=3,
            )
        ax.axvline(0.5, color="grey", linewidth=0.8, linestyle="--")
        ax.set_xlim(-0.02, 1.02)
        ax.set_title(title)
        ax.set_xlabel("probability of improvement (95 % CI)")
    axes[0].set_yticks(ys, [_name(row) for row in rows])
    axes[-1].plot([], [], "o", color=colours["raw"], label="over the raw muscles")
    axes[-1].plot([], [], "o", color=colours["fixed"], label="over one fixed subspace")
    axes[-1].plot([], [], "o", color="grey", markerfacecolor="white", label="CI reaches 0.5")
    fig.legend(loc="outside lower center", ncols=3, fontsize="small")
    fig.suptitle("The agent on the state-dependent manifold against its controls")
    return atomic_savefig(fig, path)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "improvement_at_a_glance")
    args = parser.parse_args(argv)
    rows = [improvement(contrast) for contrast in CONTRASTS]
    args.out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out / "improvement.json", json.dumps(rows, indent=2) + "\n")
    atomic_write_text(args.out / "improvement.md", markdown(rows))
    figure(rows, args.out / "improvement.png")
    print(markdown(rows))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
