"""How much the state dependence is worth at each rank ``k``: the screen for a learning cell.

The learning comparison on KeyTurnFixed at ``k = 15`` showed that reach does not limit
learning there: the Fréchet-mean subspace reaches 0.64-0.84 of a per-state oracle's gain and
learns as fast as the manifold (``benchmarks/results/manifold_at_policy_states/``). A smaller
``k`` leaves a fixed subspace less room to cover every state's controllable directions, so the
gap between the manifold and its own Fréchet mean should widen as ``k`` falls. This script
measures that gap on the simulator before any learning run is spent on it.

For each ``k`` it builds the latent id at ``rank=k`` (the shipped full-rank model's top-``k``
row space), fits the two static controls of ``benchmarks/ship_static_bases.py`` at that ``k``
(the chordal Fréchet mean of the wrapper's precoders over play states, and the play's PCA
directions), and runs :func:`jose_gym.check.check_manifold` with both as static rows. It
prints, per ``k``, the normalised reach (share of the oracle's gain over a random subspace)
and the distance to the oracle of the manifold and of each static basis, with their s.e.m.,
and the manifold-minus-Fréchet reach gap in units of its paired s.e.m.

Example:
    ``python benchmarks/static_gap_by_rank.py --task JoSE-KeyTurnFixed-v0 --ranks 4 8 15``
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

from jose_gym.atomic import atomic_write_text
from jose_gym.baselines.static_subspace import mean_subspace_basis, pca_basis
from jose_gym.body.play import collect_play_data
from jose_gym.check import check_manifold
from jose_gym.check.measures import mean_sem, wrapper_commands

SATURATED = 0.96
"""A unit command beyond this magnitude counts as saturated (``tanh`` has lost 92 % of its
slope there, so more latent moves the muscle little)."""

RESULTS = Path(__file__).resolve().parent / "results" / "static_gap_by_rank"


def static_bases(env: gym.Env, play, states: int, seed: int) -> dict[str, np.ndarray]:
    """The Fréchet mean of ``env``'s manifold (the latent id at ``rank=k``) over ``states``
    play states, by its deterministic precoder pass, and the play's top-``k`` PCA."""
    manifold = env.get_wrapper_attr("manifold")
    rows = np.sort(np.random.default_rng(seed).choice(len(play), min(states, len(play)), False))
    spans = np.asarray(manifold.online.snapshot(play.states[rows], None))
    return {
        "frechet": mean_subspace_basis(spans),
        "pca": pca_basis(play.actions, manifold.latent_dim),
    }


def saturated_share(subspaces: np.ndarray, latent_scale: float, samples: int, seed: int) -> float:
    """Share of the unit commands ``tanh(latent_scale theta z)`` beyond :data:`SATURATED`,
    over ``samples`` uniform latents at each state's basis ``subspaces [S, m, k]``."""
    rng = np.random.default_rng(seed)
    shares = [
        np.mean(
            np.abs(
                wrapper_commands(rng.uniform(-1, 1, (samples, basis.shape[1])), basis, latent_scale)
            )
            > SATURATED
        )
        for basis in subspaces
    ]
    return float(np.mean(shares))


def screen(args: argparse.Namespace) -> dict:
    raw_id = args.task.replace("-v0", "-Muscles-v0")
    raw = gym.make(raw_id)
    play = collect_play_data(raw, args.play_steps, seed=args.seed, progress=sys.stderr.isatty())
    raw.close()
    out: dict = {"task": args.task, "ranks": {}}
    for k in args.ranks:
        start = time.perf_counter()
        env = gym.make(args.task, rank=k)
        bases = static_bases(env, play, args.frechet_states, args.seed)
        check = check_manifold(
            env,
            states=args.states,
            static_bases=bases,
            ls_samples=args.ls_samples,
            reach_samples=args.reach_samples,
            refit=False,
            seed=args.seed,
            progress=sys.stderr.isatty(),
        )
        env.close()
        rows = {}
        scale = check.settings["latent_scale"]
        for row in ("manifold", "frechet", "pca", "oracle", "random"):
            rows[row] = {
                "reach_normalised": mean_sem(check.reach_normalised(row)),
                "reach_nats": mean_sem(check.reach(row)),
                "distance": mean_sem(check.distance[row]),
                "saturated": saturated_share(
                    check.subspaces[row], scale, args.reach_samples, args.seed
                ),
            }
        gap = check.reach_normalised("manifold") - check.reach_normalised("frechet")
        gap_nats = check.reach("manifold") - check.reach("frechet")
        rows["gap"] = {
            "reach_normalised": mean_sem(gap),
            "reach_nats": mean_sem(gap_nats),
            "oracle_minus_random_nats": mean_sem(check.reach("oracle") - check.reach("random")),
        }
        rows["seconds"] = time.perf_counter() - start
        out["ranks"][str(k)] = rows
        print(report_line(k, rows), flush=True)
    return out


def report_line(k: int, rows: dict) -> str:
    def cell(value: tuple[float, float]) -> str:
        return f"{value[0]:+.2f} ± {value[1]:.2f}"

    gap, sem = rows["gap"]["reach_normalised"]
    return (
        f"k={k:2d}  reach: manifold {cell(rows['manifold']['reach_normalised'])}, "
        f"frechet {cell(rows['frechet']['reach_normalised'])}, "
        f"pca {cell(rows['pca']['reach_normalised'])}; gap {gap:+.2f} ({gap / sem:.1f} s.e.m.), "
        f"{rows['gap']['reach_nats'][0]:+.2f} nat of the oracle's "
        f"{rows['gap']['oracle_minus_random_nats'][0]:.2f}; distance: manifold "
        f"{cell(rows['manifold']['distance'])}, frechet {cell(rows['frechet']['distance'])}; "
        "saturated commands: "
        + ", ".join(
            f"{row} {rows[row]['saturated']:.2f}"
            for row in ("manifold", "frechet", "oracle", "random")
        )
        + f"  ({rows['seconds']:.0f} s)"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--task", default="JoSE-KeyTurnFixed-v0", help="a latent id")
    parser.add_argument("--ranks", type=int, nargs="+", default=[4, 8, 15])
    parser.add_argument("--states", type=int, default=12, help="held-out check states")
    parser.add_argument("--ls-samples", type=int, default=600)
    parser.add_argument("--reach-samples", type=int, default=128)
    parser.add_argument("--play-steps", type=int, default=5000, help="play for the static bases")
    parser.add_argument("--frechet-states", type=int, default=2500)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    out = screen(args)
    out["command"] = shlex.join(["python", "benchmarks/static_gap_by_rank.py", *sys.argv[1:]])
    out["date"] = time.strftime("%Y-%m-%d")
    RESULTS.mkdir(parents=True, exist_ok=True)
    name = args.task.removeprefix("JoSE-").removesuffix("-v0")
    atomic_write_text(RESULTS / f"{name}.json", json.dumps(out, indent=2, default=float) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
