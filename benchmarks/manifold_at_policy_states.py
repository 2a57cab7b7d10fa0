"""Is the state dependence worth anything where trained agents go? The physics check at the
states of trained policies' episodes, against the same check at pink-noise play's states.

On ``JoSE-KeyTurnFixed-v0`` the JoSE manifold beat the raw muscles but not its own Fréchet mean
(``benchmarks/RESULTS.md``, issue 19). This script asks why, on the simulator: for each trained
run it rolls out the run's deterministic policy (the task resets the same way every episode, so
one episode is the policy's whole behaviour) and keeps a state every ``--stride`` steps
(:func:`jose_gym.check.visit_policy_states`). At those states
:func:`jose_gym.check.check_manifold` scores the shipped manifold beside the two shipped static
controls (the Fréchet-mean and PCA subspaces the comparison trained on, ``static_bases``), the
best static subspace for those very states (leave-one-out), the manifold frozen at another
state and a random subspace: distance to the simulator's per-state input matrix, energy kept
and reach through the wrapper's own map. The same check runs at pink-noise play's states
(seed 1000 + episode), where the shipped manifold was measured before.

It also reports, per run, how far the manifold moves along the episode (the mean distance of
``theta(s_t)`` to the Fréchet-mean basis and to ``theta`` at the first kept state), how much
the simulator's own subspace moves there (the mean pairwise distance between the per-state
oracles, beside the manifold's), and how often the agent's latent and the muscles sit at
their bounds (``|z_i| > 0.95``; muscle control below 0.02 or above 0.98).

Output (``--out``, default ``benchmarks/results/manifold_at_policy_states``): one
``<run>.json`` per run and ``play.json`` (the checks), ``<run>.npz`` (the states, and the
manifold's and oracle's subspaces there), ``summary.md`` (the tables) and
``summary.png`` (distance and normalised reach per subspace, play's states against each
cell's, mean ± s.e.m. over a cell's runs), each written atomically; a run whose
``<run>.json`` exists is not checked again.

Run (the runs need their local checkpoints; ``jose-s0`` ships one)::

    python benchmarks/manifold_at_policy_states.py \
        benchmarks/runs/manipulation/keyturn_fixed/jose-s0 ... --task KeyTurnFixed
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

import jose_gym  # noqa: F401  (registers the ids)
from jose_gym.analysis.trained import load_run_policy
from jose_gym.atomic import atomic_savefig, atomic_write, atomic_write_text
from jose_gym.body.finite_difference import actuator_env
from jose_gym.body.mujoco_access import BodyLayout, find_mujoco
from jose_gym.check import PhysicsCheck, check_manifold, measures
from jose_gym.envs.registration import latent_env_id, pretrained_name, resolve_task
from jose_gym.pretrained import load_static_basis

ROOT = Path(__file__).resolve().parent
SHOWN = ("manifold", "frechet", "pca", "static", "other", "random")
"""The rows of the tables, in order (``static`` is the leave-one-out best fixed subspace)."""


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", type=Path, help="jose train run directories")
    parser.add_argument(
        "--task", default="KeyTurnFixed", help="the runs' task (default %(default)s)"
    )
    parser.add_argument("--stride", type=int, default=10, help="steps between kept states")
    parser.add_argument("--play-states", type=int, default=20, help="states of pink-noise play")
    parser.add_argument("--ls-samples", type=int, default=600, help="commands per LS reference")
    parser.add_argument("--reach-samples", type=int, default=128, help="latents per state")
    parser.add_argument("--seed", type=int, default=0, help="seed of the check's commands")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "manifold_at_policy_states")
    return parser.parse_args(argv)


def _check_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    return {
        "ls_samples": args.ls_samples,
        "reach_samples": args.reach_samples,
        "seed": args.seed,
        "refit": False,
    }


def _saturation(latents: np.ndarray, controls: np.ndarray) -> dict[str, float]:
    return {
        "latent_at_bound": float(np.mean(np.abs(latents) > 0.95)) if latents.size else float("nan"),
        "muscle_at_bound": float(np.mean((controls < 0.02) | (controls > 0.98))),
    }


def policy_check(
    run_dir: Path, manifold_env: gym.Env, statics: dict[str, np.ndarray], args: argparse.Namespace
) -> dict[str, Any]:
    """The check at the states of ``run_dir``'s deterministic episode, with its movement and
    saturation figures."""
    with load_run_policy(run_dir, args.task, device="cpu") as policy:
        top = policy.eval_env
        raw = actuator_env(top)
        muscles = list(BodyLayout.from_env(raw).actuator_ids)
        latents, controls = [], []
        latent_run = top.action_space.shape != raw.action_space.shape

        def record(action: np.ndarray) -> None:
            if latent_run:
                latents.append(np.asarray(action, np.float64))
            controls.append(find_mujoco(raw)[1].ctrl[muscles].copy())

        visited = policy.visit_states(stride=args.stride, on_action=record)
        check = check_manifold(
            raw, manifold_env, visited=visited, static_bases=statics, **_check_kwargs(args)
        )
        description = policy.description
    save_subspaces(check, args.out / f"{run_dir.name}.npz")
    return {
        "run": run_dir.name,
        "policy": description,
        "episode_steps": len(controls),
        # controls are read before each step: the first is the reset's, not the agent's
        **_saturation(np.array(latents), np.array(controls[1:])),
        **movement(check, statics["frechet"]),
        "check": json.loads(check.to_json()),
    }


def movement(check: PhysicsCheck, frechet: np.ndarray) -> dict[str, float]:
    """How much the manifold and the simulator's own subspace move over the checked states.

    ``manifold_to_frechet`` and ``manifold_to_first``: the mean distance of the manifold to the
    Fréchet basis and to itself at the first checked state; ``manifold_spread`` and
    ``oracle_spread``: the mean pairwise distance between the manifold's subspaces, and between
    the per-state oracles', over all pairs of states (how much state dependence there is to
    follow, and how much the manifold follows).
    """
    theta, oracle = check.subspaces["manifold"], check.subspaces["oracle"]
    to_frechet = measures.subspace_distance(theta, np.repeat(frechet[None], len(theta), 0))
    to_first = measures.subspace_distance(theta, np.repeat(theta[:1], len(theta), 0))
    i, j = np.triu_indices(len(theta), 1)
    return {
        "manifold_to_frechet": float(to_frechet.mean()),
        "manifold_to_first": float(to_first[1:].mean()),
        "manifold_spread": float(measures.subspace_distance(theta[i], theta[j]).mean()),
        "oracle_spread": float(measures.subspace_distance(oracle[i], oracle[j]).mean()),
    }


def save_subspaces(check: PhysicsCheck, path: Path) -> None:
    """The checked states and the manifold's and oracle's subspaces there, float32 ``.npz``
    (for measures this script does not print)."""

    def write(file: Any) -> None:
        np.savez_compressed(
            file,
            physics=check.states.physics.astype(np.float32),
            step=check.states.step,
            manifold=check.subspaces["manifold"].astype(np.float32),
            oracle=check.subspaces["oracle"].astype(np.float32),
        )

    atomic_write(path, write)


def play_check(
    manifold_env: gym.Env, statics: dict[str, np.ndarray], args: argparse.Namespace
) -> dict[str, Any]:
    """The same check at pink-noise play's held-out states."""
    check = check_manifold(
        manifold_env, states=args.play_states, static_bases=statics, **_check_kwargs(args)
    )
    save_subspaces(check, args.out / "play.npz")
    return {
        "run": "play",
        **movement(check, statics["frechet"]),
        "check": json.loads(check.to_json()),
    }


def _row(result: dict[str, Any], row: str, figure: str) -> tuple[float, float]:
    mean, sem = result["check"]["summary"][row][figure]
    return float("nan") if mean is None else mean, float("nan") if sem is None else sem


def _paired(result: dict[str, Any], a: str, b: str, figure: str) -> tuple[float, float]:
    per_state = result["check"]["per_state"]
    return measures.mean_sem(np.asarray(per_state[a][figure]) - np.asarray(per_state[b][figure]))


def summary_markdown(
    results: list[dict[str, Any]], args: argparse.Namespace, seconds: float
) -> str:
    lines = [
        f"# The manifold at trained policies' states: {args.task}",
        "",
        f"- {datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC, {platform.machine()} "
        f"({os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}), torch "
        f"{torch.__version__} on {torch.get_num_threads()} thread(s), {seconds / 60:.0f} min.",
        f"- Command: `python benchmarks/manifold_at_policy_states.py {' '.join(sys.argv[1:])}`",
        f"- States: one every {args.stride} steps of each run's deterministic episode; play: "
        f"{args.play_states} held-out pink-noise states. LS reference over {args.ls_samples} "
        f"commands, reach over {args.reach_samples} latents per state. Mean ± s.e.m. over states.",
        "",
        "Distance to the per-state LS oracle (lower is nearer) | normalised reach (random 0, "
        "oracle 1):",
        "",
        "| states | " + " | ".join(SHOWN) + " |",
        "|---|" + "---|" * len(SHOWN),
    ]
    for result in results:
        cells = []
        for row in SHOWN:
            d, r = _row(result, row, "distance"), _row(result, row, "reach_normalised")
            cells.append(f"{d[0]:.3f} ± {d[1]:.3f} \\| {r[0]:.2f} ± {r[1]:.2f}")
        lines.append(f"| {result['run']} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "Manifold − Fréchet mean, paired over states (distance: negative is better; normalised "
        "reach: positive is better), and the manifold's movement:",
        "",
        "| states | distance | reach normalised | manifold to Fréchet basis | manifold to its "
        "first state | spread: oracle | spread: manifold | latent at bound | muscles at bound |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for result in results:
        d = _paired(result, "manifold", "frechet", "distance")
        r = _paired(result, "manifold", "frechet", "reach_normalised")
        lat, mus = result.get("latent_at_bound"), result.get("muscle_at_bound")
        lines.append(
            f"| {result['run']} | {d[0]:+.3f} ± {d[1]:.3f} | {r[0]:+.2f} ± {r[1]:.2f} | "
            f"{result['manifold_to_frechet']:.3f} | {result['manifold_to_first']:.3f} | "
            f"{result['oracle_spread']:.3f} | {result['manifold_spread']:.3f} | "
            f"{'–' if lat is None or lat != lat else f'{lat:.2f}'} | "
            f"{'–' if mus is None else f'{mus:.2f}'} |"
        )
    return "\n".join(lines) + "\n"


def _cell(run: str) -> str:
    """A run's cell: its name without the seed (``jose-s5`` -> ``jose``)."""
    head, _, seed = run.rpartition("-s")
    return head if head and seed.isdigit() else run


def summary_plot(results: list[dict[str, Any]], path: Path) -> None:
    """Distance and normalised reach per subspace, play's states against each cell's: the
    mean over a cell's runs of their per-state means, ± s.e.m. over runs."""
    from matplotlib.figure import Figure

    cells: dict[str, list[dict[str, Any]]] = {}
    for result in results:
        cells.setdefault(_cell(result["run"]), []).append(result)
    figure = Figure(figsize=(11, 3.8), layout="constrained")
    axes = figure.subplots(1, 2)
    width = 0.8 / len(cells)
    ticks = np.arange(len(SHOWN))
    for i, (cell, members) in enumerate(cells.items()):
        for ax, name in zip(axes, ("distance", "reach_normalised"), strict=True):
            stats = [measures.mean_sem([_row(r, row, name)[0] for r in members]) for row in SHOWN]
            ax.bar(
                ticks + (i - (len(cells) - 1) / 2) * width,
                [mean for mean, _ in stats],
                width,
                yerr=[0.0 if len(members) < 2 else sem for _, sem in stats],
                label=f"{cell} ({len(members)})" if cell != "play" else "play",
                color="0.6" if cell == "play" else None,
            )
    axes[0].set_title("distance to the per-state oracle (lower is nearer)", fontsize="medium")
    axes[1].set_title("reach, normalised (random 0, oracle 1)", fontsize="medium")
    for ax in axes:
        ax.set_xticks(ticks, SHOWN)
        ax.grid(axis="y", alpha=0.3)
    axes[1].legend(fontsize="small", title="states of (runs)")
    figure.suptitle(
        "The shipped manifold and fixed subspaces at play's states and at trained policies' states"
    )
    atomic_savefig(figure, path, dpi=120)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    torch.set_num_threads(args.threads)
    start = time.perf_counter()
    raw_id = resolve_task(args.task)
    name = pretrained_name(raw_id)
    manifold_env = gym.make(latent_env_id(args.task), pretrained=True)
    statics = {kind: load_static_basis(name, kind) for kind in ("frechet", "pca")}
    args.out.mkdir(parents=True, exist_ok=True)
    results = []
    for label, run in [("play", None), *((run.name, run) for run in args.runs)]:
        path = args.out / f"{label}.json"
        if path.exists():
            results.append(json.loads(path.read_text()))
            print(f"{label}: done before ({path})", flush=True)
            continue
        began = time.perf_counter()
        if run is None:
            result = play_check(manifold_env, statics, args)
        else:
            result = policy_check(run, manifold_env, statics, args)
        atomic_write_text(path, json.dumps(result, indent=1) + "\n")
        results.append(result)
        print(f"{label}: {time.perf_counter() - began:.0f} s", flush=True)
    text = summary_markdown(results, args, time.perf_counter() - start)
    atomic_write_text(args.out / "summary.md", text)
    summary_plot(results, args.out / "summary.png")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
