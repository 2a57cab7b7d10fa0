"""How far JoSEPi's Thompson draws move its precoder, beside how far the state and the static
control move it.

JoSEPi acts on ``tanh(theta(s) z)`` with ``theta(s)`` drawn by MC dropout at every step
(Thompson sampling), while its static control (``--static-precoder``) acts on one fixed basis
and has nothing to draw. So the two cells differ by the draws as well as by the state
dependence. This script sizes the draws against the other two differences, at play states of
the model's body, as the mean normalised chordal distance between spans (0: the same span;
about 0.78: a random 15-d subspace of 39) and the relative Frobenius distance of the bases
themselves (what ``tanh(theta z)`` reads):

- ``draw``: a Thompson draw of ``theta(s)`` against the deterministic one at the same state;
- ``draw_pair``: two draws at the same state;
- ``state``: the deterministic ``theta(s)`` against that of another play state;
- ``static``: the deterministic ``theta(s)`` against the static basis (``--static``).

The play is ``collect_play_data`` with pink noise, seed ``--seed``. Output: one JSON record
(``--out``, written atomically) and the table on stdout.

Example:
    ``python benchmarks/thompson_spread.py --task JoSE-KeyTurnFixed-Muscles-v0
    --dynamics jose_gym/pretrained/keyturn_rank15.pt
    --static benchmarks/results/josepi_static/keyturn_rank15_frechet_rows.npy
    --out benchmarks/results/josepi_static/thompson_spread.json``
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from torch import Tensor

import jose_gym  # noqa: F401  (registers the ids)
from jose_gym.atomic import atomic_write_text
from jose_gym.body.play import collect_play_data
from jose_gym.dynamics import load_dynamics
from jose_gym.math.grassmann import normalized_chordal_distance, orthonormal_basis


def distances(a: Tensor, b: Tensor) -> dict[str, float]:
    """Mean span distance and mean relative basis distance ``||a - b|| / ||b||`` over states."""
    span = normalized_chordal_distance(orthonormal_basis(a), orthonormal_basis(b))
    basis = torch.linalg.norm(a - b, dim=(-2, -1)) / torch.linalg.norm(b, dim=(-2, -1))
    return {"span": float(span.mean()), "basis": float(basis.mean())}


def spread(model, states: Tensor, static: Tensor, draws: int, seed: int) -> dict[str, dict]:
    """The four distances of the module docstring, each averaged over ``states``."""
    torch.manual_seed(seed)  # the dropout masks of the draws
    with torch.no_grad():
        deterministic = model.precoder(states).double()
        sampled = [model.precoder(states, stochastic=True).double() for _ in range(draws)]
    other = torch.randperm(len(states), generator=torch.Generator().manual_seed(seed))
    per_draw = [distances(x, deterministic) for x in sampled]
    return {
        "draw": {key: float(np.mean([d[key] for d in per_draw])) for key in ("span", "basis")},
        "draw_pair": distances(sampled[0], sampled[1]),
        "state": distances(deterministic[other], deterministic),
        "static": distances(static.expand_as(deterministic), deterministic),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--task", required=True, help="a -Muscles-v0 id of the model's body")
    parser.add_argument("--dynamics", type=Path, required=True, help="a jose pretrain checkpoint")
    parser.add_argument("--static", type=Path, required=True, help="the static basis, .npy")
    parser.add_argument("--out", type=Path, required=True, help="the JSON record")
    parser.add_argument("--steps", type=int, default=3_000, help="play transitions")
    parser.add_argument("--states", type=int, default=500, help="states measured")
    parser.add_argument("--draws", type=int, default=4, help="Thompson draws a state (>= 2)")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args(argv)
    if args.draws < 2:
        parser.error(f"--draws must be at least 2 (draw_pair compares two), got {args.draws}")
    torch.set_num_threads(1)
    model = load_dynamics(args.dynamics)
    static = torch.as_tensor(np.load(args.static), dtype=torch.float64)
    env = gym.make(args.task)
    play = collect_play_data(env, args.steps, seed=args.seed, progress=sys.stderr.isatty())
    env.close()
    rows = np.random.default_rng(args.seed).choice(len(play), min(args.states, len(play)), False)
    states = torch.as_tensor(play.states[np.sort(rows)], dtype=model.dtype)
    if static.shape != model.precoder(states[:1]).shape[1:]:
        parser.error(f"--static is {tuple(static.shape)}, not the model's precoder shape")
    found = spread(model, states, static, args.draws, args.seed)
    record = {
        "task": args.task,
        "dynamics": str(args.dynamics),
        "static": str(args.static),
        "states": len(states),
        "draws": args.draws,
        "dropout": model.checkpoint_metadata.get("dropout"),
        "distances": found,
        "command": shlex.join(["python", "benchmarks/thompson_spread.py", *sys.argv[1:]]),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out, json.dumps(record, indent=2) + "\n")
    print("| against the deterministic theta(s) | span distance | basis distance |")
    print("|---|---:|---:|")
    for name, value in found.items():
        print(f"| {name} | {value['span']:.3f} | {value['basis']:.3f} |")
    print(f"written: {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
