"""What the trained Baoding agents do: do the balls turn with their targets, or are they held?

Every Baoding cell (SAC on the manifold, on its Fréchet mean, on the raw muscles) plateaus
within 100k steps at a final fraction solved near 0.15 or at none. Issue 19 asks, where the
manifold does not beat its controls, what the policies do. This script rolls out each trained
run's deterministic policy once (the task resets the same way every episode, as its
evaluations do) and follows the two balls round the palm centre beside their targets, which
go once round it in the 200-step episode. The targets are sites of a wrist bone, so they move
with the hand: angles are taken in that bone's frame, round MyoSuite's ``center_pos`` in its
local x-y plane, where the env places the targets.

- ``ball_turn``: how far the balls went round the centre, the mean of the two balls'
  unwrapped angle change (radians; positive: the targets' way); ``target_turn`` the same of
  the targets over the same steps; ``tracking`` their ratio (1: the balls turned with the
  targets, 0: they did not turn).
- ``solved_steps`` (the evaluation's fraction solved is this over the 200-step horizon) and
  ``last_solved``, the last step that was solved.
- ``hold_solved_steps`` and ``hold_window``: an independent reference, the steps of the
  200 (and the first and last of them) a hand would score that kept both balls exactly where
  they lay on the palm at the reset (:func:`held_still`): the targets start away from the
  balls and pass over them. A hand that only holds the balls scores about that; one that turns
  them with the targets could be solved on all 200.

Output (``--out``, default ``benchmarks/results/baoding_policies``): one ``<run>.json`` a run
(skipped when present), ``summary.md`` (per run and per cell) and ``turns.png`` (the balls'
angle against the targets' along each episode, a panel a cell), written atomically.

Run (the runs need their local checkpoints)::

    python benchmarks/baoding_policies.py benchmarks/runs/manipulation/baoding/*-s*/
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

import jose_gym  # noqa: F401  (registers the ids)
from jose_gym.atomic import atomic_savefig, atomic_write_text
from jose_gym.check.measures import mean_sem

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from run_records import cell_and_seed, measured_runs  # the helper beside this script

OUT = Path(__file__).resolve().parent / "results" / "baoding_policies"
HORIZON = 200
"""Steps of a Baoding episode (its ``TimeLimit``); the fraction solved is over these."""


def _baoding(env: Any) -> Any:
    """The MyoSuite Baoding env under a run's evaluation env (a latent id's raw env)."""
    task = env.unwrapped
    return getattr(task, "raw_env", task).unwrapped


def episode(policy: Any) -> dict[str, np.ndarray]:
    """One deterministic episode: per step the balls' and the targets' positions in the
    targets' body frame and the solved flags; and :func:`held_still` from the reset."""
    env = policy.eval_env
    normalize = policy.env.normalize_obs
    obs, _ = env.reset(seed=policy.spec.seed)
    baoding = _baoding(env)
    model, data = baoding.model, baoding.data
    body = model.site_bodyid[baoding.target1_sid]  # the orbit's body (a wrist bone)
    balls = [baoding.object1_sid, baoding.object2_sid]
    targets = [baoding.target1_sid, baoding.target2_sid]

    def balls_on_hand() -> np.ndarray:
        frame = data.xmat[body].reshape(3, 3)
        return (data.site_xpos[balls] - data.xpos[body]) @ frame

    found: dict[str, Any] = {"balls": [], "targets": [], "solved": []}
    found["held"] = held_still(baoding, balls_on_hand())
    while True:
        action, _ = policy.agent.predict(normalize(obs[None]), deterministic=True)
        obs, _, terminated, truncated, info = env.step(action[0])
        found["balls"].append(balls_on_hand())
        found["targets"].append(model.site_pos[targets].copy())  # set by the env, local
        found["solved"].append(bool(info["solved"]))
        if terminated or truncated:
            break
    found = {key: np.asarray(value) for key, value in found.items()}
    found["centre"] = np.asarray(baoding.center_pos, np.float64)
    found["fell"] = np.bool_(terminated)
    return found


def target_path(baoding: Any) -> np.ndarray:
    """The targets' positions at each of the :data:`HORIZON` steps, ``(steps, 2, 3)`` in their
    body's frame: MyoSuite's own orbit, angle ``goal[t]`` plus each target's starting angle on
    the ellipse of radii ``x_radius``, ``y_radius`` round ``center_pos``, at the sites' height
    (what ``_update_target_sites`` sets before step ``t``)."""
    starts = np.array([baoding.ball_1_starting_angle, baoding.ball_2_starting_angle])
    angles = np.asarray(baoding.goal[:HORIZON], np.float64) + starts  # (steps, 2)
    sites = [baoding.target1_sid, baoding.target2_sid]
    cx, cy = baoding.center_pos
    return np.stack(
        [
            baoding.x_radius * np.cos(angles) + cx,
            baoding.y_radius * np.sin(angles) + cy,
            np.broadcast_to(baoding.model.site_pos[sites, 2], angles.shape),
        ],
        axis=-1,
    )


def held_still(baoding: Any, reset: np.ndarray) -> np.ndarray:
    """At each of the :data:`HORIZON` steps, whether a hand that kept both balls where they
    lay on the palm at the reset (``reset`` ``(2, 3)``, the targets' body frame) would be
    solved: both targets (:func:`target_path`) within ``proximity_th`` of them."""
    off_target = np.linalg.norm(target_path(baoding) - reset, axis=-1)
    return np.all(off_target < baoding.proximity_th, axis=1)


def unwrapped_angle(planar: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """The angle of ``planar`` points ``(steps, 2)`` round ``centre``, unwrapped, 0 at the
    first step."""
    angle = np.unwrap(np.arctan2(planar[:, 1] - centre[1], planar[:, 0] - centre[0]))
    return angle - angle[0]


def behaviour(ep: dict[str, np.ndarray]) -> dict[str, Any]:
    """The module docs' figures of one :func:`episode` ``ep``."""
    balls = [unwrapped_angle(ep["balls"][:, i, :2], ep["centre"]) for i in (0, 1)]
    targets = [unwrapped_angle(ep["targets"][:, i, :2], ep["centre"]) for i in (0, 1)]
    ball_turn = float(np.mean([turn[-1] for turn in balls]))
    target_turn = float(np.mean([turn[-1] for turn in targets]))
    held = np.flatnonzero(ep["held"])
    solved = np.flatnonzero(ep["solved"])
    return {
        "steps": len(ep["solved"]),
        "fell": bool(ep["fell"]),
        "solved_steps": len(solved),
        "solved_fraction": len(solved) / HORIZON,
        "last_solved": int(solved[-1]) + 1 if len(solved) else 0,
        "hold_solved_steps": len(held),
        "hold_window": [int(held[0]) + 1, int(held[-1]) + 1] if len(held) else None,
        "ball_turn": ball_turn,
        "target_turn": target_turn,
        "tracking": ball_turn / target_turn if target_turn else float("nan"),
        "ball_angle": np.mean(balls, axis=0).tolist(),
        "target_angle": np.mean(targets, axis=0).tolist(),
    }


FIGURES = (
    "steps",
    "solved_steps",
    "last_solved",
    "ball_turn",
    "target_turn",
    "tracking",
)


def _cell(run: str) -> str:
    return cell_and_seed(run)[0]


def summary(results: list[dict[str, Any]]) -> str:
    lines = [
        "| run | " + " | ".join(FIGURES) + " | fell |",
        "|---|" + "---:|" * (len(FIGURES) + 1),
    ]
    for r in results:
        cells = " | ".join(f"{r[f]:.2f}" if isinstance(r[f], float) else str(r[f]) for f in FIGURES)
        lines.append(f"| {r['run']} | {cells} | {'yes' if r['fell'] else 'no'} |")
    cells_of: dict[str, list[dict[str, Any]]] = {}
    for r in results:
        cells_of.setdefault(_cell(r["run"]), []).append(r)
    lines += [
        "",
        "Per cell, mean ± s.e.m. over its runs:",
        "",
        "| cell | runs | " + " | ".join(FIGURES) + " | fell |",
        "|---|---:|" + "---|" * (len(FIGURES) + 1),
    ]
    for cell, rows in cells_of.items():
        stats = " | ".join(
            "{:.2f} ± {:.2f}".format(*mean_sem([float(r[f]) for r in rows])) for f in FIGURES
        )
        fell = sum(r["fell"] for r in rows)
        lines.append(f"| {cell} | {len(rows)} | {stats} | {fell} of {len(rows)} |")
    return "\n".join(lines) + "\n"


def figure(results: list[dict[str, Any]], path: Path) -> Path:
    """One panel a cell: the balls' mean angle round the centre (a line a run) and the
    targets' (dashed), against the step."""
    from matplotlib.figure import Figure

    cells = sorted({_cell(r["run"]) for r in results})
    fig = Figure(figsize=(4.0 * len(cells), 3.6), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, len(cells), sharey=True))
    for ax, cell in zip(axes, cells, strict=True):
        rows = [r for r in results if _cell(r["run"]) == cell]
        longest = max(rows, key=lambda r: r["steps"])
        ax.plot(np.degrees(longest["target_angle"]), "k--", linewidth=1.0, label="targets")
        for r in rows:
            ax.plot(np.degrees(r["ball_angle"]), linewidth=0.9, alpha=0.8)
        ax.set_title(f"{cell} ({len(rows)} runs)")
        ax.set_xlabel("step")
        ax.set_xlim(0, HORIZON)
    axes[0].set_ylabel("angle round the palm centre (degrees)")
    axes[0].legend(loc="upper left", fontsize="small")
    fig.suptitle("Baoding: the balls' turn against their targets' (a line a trained run)")
    return atomic_savefig(fig, path)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("runs", nargs="+", type=Path, help="jose train run directories")
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    results = measured_runs(
        args.runs, args.out, lambda policy: behaviour(episode(policy)), task="Baoding"
    )
    if not results:
        parser.error("no run had a record or a local checkpoint")
    given = sys.argv[1:] if argv is None else argv
    command = shlex.join(["python", "benchmarks/baoding_policies.py", *given])
    text = (
        f"# What the trained Baoding agents do\n\n`{command}` ({time.strftime('%Y-%m-%d')}); "
        "angles in radians, positive the targets' way (module docs of "
        "`benchmarks/baoding_policies.py`).\n\n" + summary(results)
    )
    held = {(r["hold_solved_steps"], tuple(r["hold_window"] or ())) for r in results}
    for steps, window in sorted(held):
        span = f" (steps {window[0]}-{window[1]})" if window else ""
        text += (
            f"\nA hand that kept both balls where they lay on the palm at the reset would be "
            f"solved on {steps} steps of the {HORIZON}{span} (`held_still`).\n"
        )
    atomic_write_text(args.out / "summary.md", text)
    figure(results, args.out / "turns.png")
    print(summary(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
