"""JoSEPi's static control: one fixed basis, the Fréchet mean of its own precoders at play states.

JoSEPi acts on ``tanh(theta(s) z)`` with the paper's precoder (for a full-rank model the
unit-norm rows of ``Q^-1/2 G(s)``, one column per DoF), and its critic sees the muscle command.
The SAC cells' Fréchet-mean subspace differs from it in more than the state dependence (its
``k``, its gain, its critic, its orthonormal basis). This script makes the control that
differs from JoSEPi with ``--no-thompson`` by the state dependence alone (JoSEPi's Thompson
draws of ``theta(s)`` are a second difference: ``benchmarks/thompson_spread.py`` sizes them),
for ``jose train josepi --static-precoder``:

- its span is the chordal Fréchet mean of the spans of ``theta(s)`` over ``--states`` play
  states (the one static subspace nearest the manifold);
- its basis is the state-averaged precoder ``mean_s theta(s)`` projected onto that span, each
  column scaled to unit norm: the same kind of basis as ``theta(s)``'s (one unit direction per
  DoF), so the latent Gaussian's coordinates mean what they mean on the manifold.

The play is ``collect_play_data`` with pink noise, seed ``--seed``, as for the shipped static
bases (``benchmarks/ship_static_bases.py``). It writes ``--out`` (``.npy``, float32
``(m, k)``) and a JSON record beside it: the play, the mean normalised chordal distance of
the manifold to the basis (and to the plain state average, unprojected), the smallest
singular value of the basis, and the command.

Example:
    ``python benchmarks/josepi_static_precoder.py --task JoSE-KeyTurnFixed-Muscles-v0
    --dynamics jose_gym/pretrained/keyturn_rank15.pt
    --out benchmarks/results/josepi_static/keyturn_rank15_frechet_rows.npy``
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

import jose_gym  # noqa: F401  (registers the ids)
from jose_gym.atomic import atomic_write_text
from jose_gym.baselines.static_subspace import mean_subspace_basis
from jose_gym.body.play import collect_play_data
from jose_gym.dynamics import load_dynamics
from jose_gym.math.grassmann import normalized_chordal_distance


def orthonormal(bases: np.ndarray) -> np.ndarray:
    """Orthonormal bases ``(..., m, k)`` of the spans of ``bases`` (reduced QR)."""
    return np.linalg.qr(bases)[0]


def mean_distance(spans: np.ndarray, basis: np.ndarray) -> float:
    """Mean normalised chordal distance of orthonormal ``spans (N, m, k)`` to ``span(basis)``."""
    a = torch.as_tensor(spans)
    b = torch.as_tensor(orthonormal(basis))[None].expand_as(a)
    return float(normalized_chordal_distance(a, b).mean())


def static_precoder(precoders: np.ndarray) -> np.ndarray:
    """The Fréchet-mean span of ``precoders (N, m, k)`` in the basis of their state average.

    Returns:
        ``(m, k)`` float64, columns of unit norm.

    Raises:
        ValueError: If the projected average loses rank (its columns are then not a basis).
    """
    mean_span = mean_subspace_basis(precoders)
    projected = mean_span @ (mean_span.T @ precoders.mean(axis=0))
    basis = projected / np.linalg.norm(projected, axis=0)
    if np.linalg.matrix_rank(basis) < basis.shape[1]:
        raise ValueError("the state-averaged precoder loses rank on the Fréchet-mean span")
    return basis


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--task", required=True, help="a -Muscles-v0 id of the model's body")
    parser.add_argument("--dynamics", type=Path, required=True, help="a jose pretrain checkpoint")
    parser.add_argument("--out", type=Path, required=True, help="the basis, .npy")
    parser.add_argument("--steps", type=int, default=10_000, help="play transitions")
    parser.add_argument("--states", type=int, default=5_000, help="states of the mean")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    if args.out.suffix != ".npy":
        parser.error(f"--out must end in .npy, got {args.out}")
    torch.set_num_threads(1)
    model = load_dynamics(args.dynamics)
    start = time.perf_counter()
    env = gym.make(args.task)
    play = collect_play_data(env, args.steps, seed=args.seed, progress=sys.stderr.isatty())
    env.close()
    play_s = time.perf_counter() - start
    rows = np.sort(
        np.random.default_rng(args.seed).choice(len(play), min(args.states, len(play)), False)
    )
    with torch.no_grad():
        states = torch.as_tensor(play.states[rows], dtype=model.dtype)
        precoders = model.precoder(states).double().numpy()
    basis = static_precoder(precoders)
    spans = orthonormal(precoders)
    record = {
        "task": args.task,
        "dynamics": str(args.dynamics),
        "shape": list(basis.shape),
        "play": {"noise": "pink", "seed": args.seed, "transitions": len(play), "seconds": play_s},
        "states": int(rows.size),
        "manifold_to_basis_distance": mean_distance(spans, basis),
        "manifold_to_state_average_distance": mean_distance(spans, precoders.mean(axis=0)),
        "smallest_singular_value": float(np.linalg.svd(basis, compute_uv=False)[-1]),
        "command": shlex.join(["python", "benchmarks/josepi_static_precoder.py", *sys.argv[1:]]),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    np.save(args.out, basis.astype(np.float32))
    atomic_write_text(args.out.with_suffix(".json"), json.dumps(record, indent=2) + "\n")
    print(
        f"{args.out}: {basis.shape[0]} x {basis.shape[1]}, manifold to basis "
        f"{record['manifold_to_basis_distance']:.3f} (to the unprojected state average "
        f"{record['manifold_to_state_average_distance']:.3f}), smallest singular value "
        f"{record['smallest_singular_value']:.3f}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
