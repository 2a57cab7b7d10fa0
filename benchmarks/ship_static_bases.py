"""Ship the static controls of a manifold: its Fréchet-mean subspace and the play's PCA subspace.

For the learning comparison on manipulation (``benchmarks/RESULTS.md``), two fixed subspaces of
the same ``k`` sit beside each shipped manifold, as ``jose_gym/pretrained/<name>_<kind>.npy``
(``(m, k)`` orthonormal, read by ``gymnasium.make("JoSE-<task>-v0", subspace=kind)``):

- ``frechet``: the chordal Fréchet mean of the wrapper's own deterministic precoders
  ``theta(s)`` (``basis="symmetric"``, the top-``k`` row space of the full-rank ``G(s)``) over
  ``--states`` play states: the one static subspace nearest the manifold, so a learner on it
  differs from one on the manifold only by the state dependence;
- ``pca``: the top-``k`` principal directions of the play's muscle commands.

The play is ``collect_play_data`` with pink noise, seed ``--seed`` (0, the shipped manifolds'
play seed), one command per state; each basis gets a JSON record beside it (play, states,
command, the mean chordal distance of the manifold to the basis, and of the two bases to
each other).

Example:
    ``python benchmarks/ship_static_bases.py --manifold keyturn_rank15 pentwirl_rank15``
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

import jose_gym
from jose_gym.atomic import atomic_write, atomic_write_text
from jose_gym.baselines.static_subspace import mean_subspace_basis, pca_basis
from jose_gym.body.play import collect_play_data
from jose_gym.envs.registration import FIXED_MANIPULATION_TASKS, MYOHAND_TASKS, SMALL_BUDGET_TASKS
from jose_gym.math.grassmann import normalized_chordal_distance

PRETRAINED = Path(jose_gym.__file__).resolve().parent / "pretrained"


def body_task(name: str) -> str:
    """The first registered task acting on the shipped manifold ``name``."""
    for task in MYOHAND_TASKS + SMALL_BUDGET_TASKS + FIXED_MANIPULATION_TASKS:
        if task.pretrained == name:
            return task.name
    raise SystemExit(f"no registered task acts on {name!r}")


def mean_distance(spans: np.ndarray, basis: np.ndarray) -> float:
    """Mean normalised chordal distance of ``spans (N, m, k)`` to one ``basis (m, k)``."""
    a = torch.as_tensor(spans)
    b = torch.as_tensor(basis)[None].expand_as(a)
    return float(normalized_chordal_distance(a, b).mean())


def ship(name: str, steps: int, states: int, seed: int) -> dict:
    task = body_task(name)
    env = gym.make(f"JoSE-{task}-v0", pretrained=True)
    wrapper = env.get_wrapper_attr("manifold")
    start = time.perf_counter()
    raw = gym.make(f"JoSE-{task}-Muscles-v0")
    play = collect_play_data(raw, steps, seed=seed, progress=sys.stderr.isatty())
    raw.close()
    play_s = time.perf_counter() - start
    rows = np.sort(np.random.default_rng(seed).choice(len(play), min(states, len(play)), False))
    # the wrapper's own deterministic precoder pass (its guard is sized for the env's batch;
    # the basis choice does not move a span, and so not its Fréchet mean)
    spans = np.asarray(wrapper.online.snapshot(play.states[rows], None), np.float64)
    k = spans.shape[2]
    bases = {
        "frechet": mean_subspace_basis(spans),
        "pca": pca_basis(play.actions, k),
    }
    command = shlex.join(["python", "benchmarks/ship_static_bases.py", *sys.argv[1:]])
    between = mean_distance(bases["pca"][None], bases["frechet"])
    out = {}
    for kind, basis in bases.items():
        record = {
            "manifold": name,
            "kind": kind,
            "task": f"JoSE-{task}-Muscles-v0",
            "k": k,
            "play": {"noise": "pink", "seed": seed, "transitions": len(play), "seconds": play_s},
            "states": int(rows.size),
            "manifold_to_basis_distance": mean_distance(spans, basis),
            "pca_to_frechet_distance": between,
            "command": command,
        }
        stored = basis.astype(np.float32)
        atomic_write(PRETRAINED / f"{name}_{kind}.npy", lambda file, b=stored: np.save(file, b))
        atomic_write_text(PRETRAINED / f"{name}_{kind}.json", json.dumps(record, indent=2) + "\n")
        out[kind] = record
    env.close()
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--manifold", nargs="+", required=True, help="shipped manifold names")
    parser.add_argument("--steps", type=int, default=10_000, help="play transitions")
    parser.add_argument("--states", type=int, default=5_000, help="states of the Fréchet mean")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    for name in args.manifold:
        for kind, record in ship(name, args.steps, args.states, args.seed).items():
            print(
                f"{name} {kind}: k={record['k']}, manifold to basis "
                f"{record['manifold_to_basis_distance']:.3f}, pca to frechet "
                f"{record['pca_to_frechet_distance']:.3f}"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
