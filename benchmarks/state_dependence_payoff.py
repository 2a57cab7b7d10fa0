"""Does the state dependence pay where the fixed subspace loses reach? One figure, every task.

Two measurements of issue 19 side by side, per task:

- **On the simulator** (``benchmarks/manifold_at_policy_states.py``): at the states of the
  trained agents' own deterministic episodes, how much more of the per-state oracle's reach
  (normalised: random subspace 0, oracle 1) the state-dependent manifold keeps than its
  Fréchet-mean subspace, paired over states; the mean over the checked ``jose`` and
  ``frechet`` runs, with their range.
- **In learning** (``benchmarks/learning_comparison.py --reference jose``): the probability
  that SAC on the manifold improves on SAC on the same manifold's Fréchet mean, on the area
  under the return curve (``--score``; HandReachFixed's agents rarely reach the solved
  threshold, so its solved curves are mostly zero), with its 95 % stratified-bootstrap CI
  (rliable), from the folder's ``comparison.json``.

Beside them, how far the simulator's own subspace moves along the agents' episodes (the mean
pairwise distance between the per-state oracles), against its spread over play.

Nothing is recomputed: the script reads the committed files, so its figure is as current as
they are (rerun it after either changes).

Output (``--out``, default ``benchmarks/results/state_dependence_payoff``): ``payoff.png``
(margin against probability of improvement, one point a task), ``payoff.md`` and
``payoff.json``, written atomically.

Run::

    python benchmarks/state_dependence_payoff.py
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from jose_gym.atomic import atomic_savefig, atomic_write_text
from jose_gym.experiments.comparison import read_improvement

ROOT = Path(__file__).resolve().parent
CHECKED_CELLS = ("jose", "frechet")
"""The runs whose states are averaged: agents on the manifold and on its Fréchet mean."""


@dataclass(frozen=True)
class TaskFiles:
    """Where one task's two measurements live (relative to ``benchmarks/``)."""

    task: str
    checks: str
    comparison: str


TASKS = (
    TaskFiles(
        "HandReachFixed",
        "results/manifold_at_policy_states_handreach",
        "runs/handreach_fixed/comparison.json",
    ),
    TaskFiles(
        "KeyTurnFixed",
        "results/manifold_at_policy_states",
        "runs/manipulation/keyturn_fixed/comparison.json",
    ),
    TaskFiles(
        "ObjHoldFixed",
        "results/manifold_at_policy_states_objhold",
        "runs/manipulation/objhold_fixed/comparison.json",
    ),
    TaskFiles(
        "Baoding",
        "results/manifold_at_policy_states_baoding",
        "runs/manipulation/baoding/comparison.json",
    ),
)


def state_margins(checks: Path) -> dict[str, dict[str, float]]:
    """Per checked run of :data:`CHECKED_CELLS`: the manifold's and the Fréchet row's mean
    normalised reach at its states, and their paired difference."""
    found = {}
    for path in sorted(checks.glob("*-s*.json")):
        if path.stem.rsplit("-s", 1)[0] not in CHECKED_CELLS:
            continue
        result = json.loads(path.read_text())
        per_state = result["check"]["per_state"]
        manifold = np.asarray(per_state["manifold"]["reach_normalised"], np.float64)
        frechet = np.asarray(per_state["frechet"]["reach_normalised"], np.float64)
        found[path.stem] = {
            "states": len(manifold),
            "manifold": float(manifold.mean()),
            "frechet": float(frechet.mean()),
            "margin": float((manifold - frechet).mean()),
            "oracle_spread": float(result["oracle_spread"]),
        }
    if not found:
        raise ValueError(f"{checks} holds no check of a {' or '.join(CHECKED_CELLS)} run")
    return found


SCORES = {
    "return_auc": "area under the return curve",
    "solved_auc": "area under the solved curve",
    "return_final": "final return",
    "solved_final": "final fraction solved",
}
"""The scores of ``comparison.json``, by name."""


def learning_improvement(comparison: Path, score: str) -> dict[str, Any]:
    """JoSE over its Fréchet mean on ``score``: ``point``, ``low``, ``high`` and the seeds
    behind it."""
    by_score, seeds = read_improvement(comparison, "jose", "frechet")
    if score not in by_score:
        raise ValueError(
            f"{comparison} has no {SCORES[score]} ({score}) for jose over frechet: aggregate "
            "the folder again with --reference jose"
        )
    point, low, high = by_score[score]
    return {"point": point, "low": low, "high": high, "seeds": seeds}


def payoff(files: TaskFiles, score: str, root: Path = ROOT) -> dict[str, Any]:
    """One task's row: the state margins (mean, range over runs) and the learning improvement,
    from the files under ``root``."""
    runs = state_margins(root / files.checks)
    margins = [run["margin"] for run in runs.values()]
    return {
        "task": files.task,
        "runs": runs,
        "manifold_reach": float(np.mean([run["manifold"] for run in runs.values()])),
        "frechet_reach": float(np.mean([run["frechet"] for run in runs.values()])),
        "margin": float(np.mean(margins)),
        "margin_low": float(min(margins)),
        "margin_high": float(max(margins)),
        # how far the simulator's own subspace moves along the episodes, and over play
        "oracle_spread": float(np.mean([run["oracle_spread"] for run in runs.values()])),
        "play_oracle_spread": float(
            json.loads((root / files.checks / "play.json").read_text())["oracle_spread"]
        ),
        "improvement": learning_improvement(root / files.comparison, score),
        "score": score,
        "files": {"checks": files.checks, "comparison": files.comparison},
    }


def markdown(rows: list[dict[str, Any]], score: str) -> str:
    lines = [
        "# Where the state dependence pays",
        "",
        "At the trained agents' states (`manifold_at_policy_states.py`; mean over the checked "
        "jose and frechet runs, reach normalised: random 0, oracle 1) against learning "
        f"(probability that SAC on the manifold improves on SAC on its Fréchet mean, "
        f"{SCORES[score]}, 95 % CI). Made by `python benchmarks/state_dependence_payoff.py "
        f"--score {score}` from the committed files.",
        "",
        "| task | runs checked | oracle spread: episodes (play) | manifold's reach "
        "| Fréchet mean's reach | paired margin (range) | learning: P(jose > frechet) | seeds |",
        "|---|---:|---|---:|---:|---|---|---|",
    ]
    for row in rows:
        gain = row["improvement"]
        lines.append(
            f"| {row['task']} | {len(row['runs'])} | {row['oracle_spread']:.2f} "
            f"({row['play_oracle_spread']:.2f}) | {row['manifold_reach']:.2f} | "
            f"{row['frechet_reach']:.2f} | {row['margin']:+.2f} ({row['margin_low']:+.2f} to "
            f"{row['margin_high']:+.2f}) | {gain['point']:.2f} [{gain['low']:.2f}, "
            f"{gain['high']:.2f}] | {gain['seeds']['jose']} and {gain['seeds']['frechet']} |"
        )
    return "\n".join(lines) + "\n"


def figure(rows: list[dict[str, Any]], score: str, path: Path) -> Path:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.0, 4.2))
    ax = fig.subplots()
    for row in rows:
        gain = row["improvement"]
        x, y = row["margin"], gain["point"]
        ax.errorbar(
            x,
            y,
            xerr=[[x - row["margin_low"]], [row["margin_high"] - x]],
            yerr=[[y - gain["low"]], [gain["high"] - y]],
            fmt="o",
            capsize=3,
        )
        ax.annotate(row["task"], (x, y), textcoords="offset points", xytext=(6, 6))
    ax.axhline(0.5, color="grey", linewidth=0.8, linestyle="--")
    ax.axvline(0.0, color="grey", linewidth=0.8, linestyle=":")
    ax.set_xlabel(
        "manifold − Fréchet mean: normalised reach at the agents' states\n"
        "(mean over checked runs; bars: their range)"
    )
    ax.set_ylabel(f"P(SAC on manifold > on Fréchet mean)\n{SCORES[score]}, 95 % CI")
    ax.set_ylim(0, 1)
    ax.set_title("Where the state dependence pays")
    fig.tight_layout()
    return atomic_savefig(fig, path, dpi=130)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "state_dependence_payoff")
    parser.add_argument("--score", choices=SCORES, default="return_auc", help="learning score")
    args = parser.parse_args(argv)
    try:
        rows = [payoff(files, args.score) for files in TASKS]
    except (OSError, ValueError) as error:
        print(f"state_dependence_payoff: {error}", file=sys.stderr)
        return 1
    args.out.mkdir(parents=True, exist_ok=True)
    text = markdown(rows, args.score)
    atomic_write_text(args.out / "payoff.md", text)
    atomic_write_text(args.out / "payoff.json", json.dumps(rows, indent=2))
    figure(rows, args.score, args.out / "payoff.png")
    print(text)
    print(f"written: {args.out}/payoff.{{md,json,png}}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
