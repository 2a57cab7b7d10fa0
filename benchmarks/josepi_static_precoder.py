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
bases (``benchmarks/ship_static_bases.py``). With ``--states-of RUN ...`` the states are
instead every ``--stride``-th state of each trained run's deterministic episode (the runs need
their local checkpoints): the one fixed basis fitted where trained agents go, which
``benchmarks/josepi_own_map_reach.py``'s ``episode-static`` screen found reaches as much as
``theta(s)`` there, where the play-state basis reaches less. It writes ``--out`` (``.npy``,
float32 ``(m, k)``) and a JSON record beside it: where the states came from, the mean
normalised chordal distance of the manifold to the basis (and to the plain state average,
unprojected), the smallest singular value of the basis, and the command.

Examples:
    ``python benchmarks/josepi_static_precoder.py --task JoSE-KeyTurnFixed-Muscles-v0
    --dynamics jose_gym/pretrained/keyturn_rank15.pt
    --out benchmarks/results/josepi_static/keyturn_rank15_frechet_rows.npy``

    ``python benchmarks/josepi_static_precoder.py --task JoSE-KeyTurnFixed-Muscles-v0
    --dynamics jose_gym/pretrained/keyturn_rank15.pt
    --states-of benchmarks/runs/manipulation/keyturn_fixed/josepi-det-s12 ...
    --out benchmarks/results/josepi_static/keyturn_rank15_agents_frechet_rows.npy``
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


def play_states(task: str, steps: int, states: int, seed: int) -> tuple[np.ndarray, dict]:
    """``states`` physics states drawn from ``steps`` pink-noise play transitions, and a record
    of the play."""
    start = time.perf_counter()
    env = gym.make(task)
    play = collect_play_data(env, steps, seed=seed, progress=sys.stderr.isatty())
    env.close()
    rows = np.sort(np.random.default_rng(seed).choice(len(play), min(states, len(play)), False))
    record = {
        "play": {
            "noise": "pink",
            "seed": seed,
            "transitions": len(play),
            "seconds": time.perf_counter() - start,
        }
    }
    return play.states[rows], record


def agents_states(runs: list[Path], task: str, stride: int) -> tuple[np.ndarray, dict]:
    """Every ``stride``-th physics state of each run's deterministic episode, and a record of
    the runs.

    Raises:
        ValueError: If a run lacks its local checkpoint or was trained on another body.
    """
    from jose_gym.analysis.trained import load_run_policy

    found, counts = [], {}
    for run in runs:
        with load_run_policy(run, task, device="cpu") as policy:
            physics = policy.visit_states(stride=stride).physics
        found.append(physics)
        counts[run.name] = int(physics.shape[0])
    return np.concatenate(found), {"agents": {"stride": stride, "states_per_run": counts}}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--task", required=True, help="a -Muscles-v0 id of the model's body")
    parser.add_argument("--dynamics", type=Path, required=True, help="a jose pretrain checkpoint")
    parser.add_argument("--out", type=Path, required=True, help="the basis, .npy")
    parser.add_argument("--steps", type=int, default=10_000, help="play transitions")
    parser.add_argument("--states", type=int, default=5_000, help="states of the mean")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--states-of", nargs="+", type=Path, help="fit at these trained runs' states, not play"
    )
    parser.add_argument("--stride", type=int, default=1, help="with --states-of: steps apart")
    args = parser.parse_args(argv)
    if args.out.suffix != ".npy":
        parser.error(f"--out must end in .npy, got {args.out}")
    torch.set_num_threads(1)
    model = load_dynamics(args.dynamics)
    if args.states_of:
        try:
            physics, where = agents_states(args.states_of, args.task, args.stride)
        except ValueError as error:  # no local checkpoint, a damaged one, another body
            parser.error(f"--states-of: {' '.join(str(error).split())}")
    else:
        physics, where = play_states(args.task, args.steps, args.states, args.seed)
    with torch.no_grad():
        precoders = model.precoder(torch.as_tensor(physics, dtype=model.dtype)).double().numpy()
    basis = static_precoder(precoders)
    spans = orthonormal(precoders)
    record = {
        "task": args.task,
        "dynamics": str(args.dynamics),
        "shape": list(basis.shape),
        **where,
        "states": int(physics.shape[0]),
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
