"""Does a latent mean the same joint motion from state to state? The bases of four cells, at
trained agents' states, against the simulator.

On KeyTurnFixed the state dependence leans ahead for JoSEPi (``josepi-det`` over its static
control) and not for SAC on the wrapper's manifold (``jose`` over ``frechet``), and the
physics check finds no reach margin that would explain either: at JoSEPi's k = 23 every
sensible 23-subspace reaches about all of the per-state oracle's spread. Reach scores a span.
An agent also needs each latent coordinate to keep its meaning, and the four bases keep
different meanings constant:

- JoSEPi's precoder ``theta(s)``: one unit row of ``G(s)`` per DoF (``k = 23``), so latent ``j``
  pushes along what moves joint ``j`` *at this state*;
- its static control: one fixed ``m x 23`` basis, so latent ``j`` means the same muscles
  everywhere;
- the wrapper's manifold (``k = 15``): the top-15 row space turned nearest one fixed reference
  (:func:`~jose_gym.math.precoding.aligned_top_subspace`), nearly the same muscles everywhere;
- its Fréchet mean: one fixed ``m x 15`` basis.

At each state ``s`` of a run's deterministic episode this script measures the simulator's own
input matrix ``G(s)`` (least squares, :func:`~jose_gym.check.check_manifold`'s reference) and
the joint effect of each basis, ``M(s) = G(s) B(s)`` (``n x k``: what latent ``j`` does to the
23 joint velocities, to first order). Two figures, over all pairs of states of the episode:

- ``cosine``: the mean over latents of the cosine between ``M(s) e_j`` and ``M(s') e_j``
  (1: latent ``j`` moves the joints the same way at both states);
- ``change``: ``||M(s) - M(s')||_F`` over the mean of the two norms (0: the same map).

Output: ``--out/<run>.json`` per run and ``--out/summary.md``. The runs need their local
checkpoints.

Example:
    ``python benchmarks/latent_meaning.py benchmarks/runs/manipulation/keyturn_fixed/josepi-det-s10
    --static-rows benchmarks/results/josepi_static/keyturn_rank15_frechet_rows.npy``
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

import jose_gym  # noqa: F401  (registers the ids)
from jose_gym.analysis.trained import RunPolicy
from jose_gym.body.play import collect_play_data
from jose_gym.check import check_manifold
from jose_gym.check.measures import mean_sem
from jose_gym.dynamics import load_dynamics
from jose_gym.pretrained import load_static_basis, pretrained_path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from run_records import (  # the helper beside this script
    add_josepi_run_arguments,
    summarise_josepi_runs,
)

OUT = Path(__file__).resolve().parent / "results" / "latent_meaning"
BASES = {
    "josepi": "JoSEPi's theta(s), k = 23",
    "josepi-static": "its static control, k = 23",
    "manifold": "the wrapper's manifold, k = 15",
    "frechet": "its Fréchet mean, k = 15",
    "joint-aligned": "the manifold's span, turned so that its joint map is nearest one fixed "
    "map (a screen: no agent has acted on it), k = 15",
}

PAIRS = (("josepi", "josepi-static"), ("manifold", "frechet"), ("joint-aligned", "manifold"))
"""The contrasts the summary pairs over runs: each state-dependent basis against its fixed one,
and the joint-aligned screen against the manifold it turns."""


def meaning(effects: np.ndarray) -> dict[str, tuple[float, float]]:
    """``cosine`` and ``change`` of joint effects ``[S, n, k]`` over state pairs (module docs),
    each as mean ± s.e.m. over the pairs."""
    columns = effects / np.linalg.norm(effects, axis=1, keepdims=True)
    first, second = np.triu_indices(len(effects), 1)
    cosine = np.einsum("pnk,pnk->pk", columns[first], columns[second]).mean(axis=1)
    norms = np.linalg.norm(effects, axis=(1, 2))
    change = np.linalg.norm(effects[first] - effects[second], axis=(1, 2))
    change /= 0.5 * (norms[first] + norms[second])
    return {"cosine": mean_sem(cosine), "change": mean_sem(change)}


def joint_reference(model, task: str, basis: np.ndarray, steps: int, seed: int) -> np.ndarray:
    """The fixed joint map ``mean_s G(s) basis`` (``n x k``) of the model over pink-noise play."""
    env = gym.make(f"JoSE-{task}-Muscles-v0")
    play = collect_play_data(env, steps, seed=seed, progress=False)
    env.close()
    with torch.no_grad():
        gains = model(torch.as_tensor(play.states, dtype=model.dtype), stochastic=False)
    return (gains.input_matrix.double().numpy() @ basis).mean(axis=0)


def joint_aligned(spans: np.ndarray, gains: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Each orthonormal ``spans[s]`` (``m x k``) turned by the rotation that brings its joint
    map ``gains[s] @ spans[s]`` nearest ``reference`` (orthogonal Procrustes): the same span
    and reach, the latent's joint meaning held as still as the span allows."""
    u, _, wh = np.linalg.svd(np.swapaxes(gains @ spans, 1, 2) @ reference)
    return spans @ (u @ wh)


def measure(policy: RunPolicy, args: argparse.Namespace) -> dict:
    """One run's figures: its states, then each basis's figures at them."""
    visited = policy.visit_states(stride=args.stride)
    env = gym.make(f"JoSE-{args.task}-v0")  # the shipped manifold, k = 15
    check = check_manifold(
        env, visited=visited, ls_samples=args.ls_samples, reach_samples=8, refit=False
    )
    env.close()
    model = load_dynamics(pretrained_path(args.dynamics))
    with torch.no_grad():
        theta = model.precoder(torch.as_tensor(visited.physics, dtype=model.dtype))
        model_gains = model(
            torch.as_tensor(visited.physics, dtype=model.dtype), stochastic=False
        ).input_matrix.double()
    states = len(visited)
    frechet = load_static_basis(args.dynamics, "frechet")
    reference = joint_reference(model, args.task, frechet, args.play_steps, args.seed)
    bases = {
        "josepi": theta.double().numpy(),
        "josepi-static": np.repeat(np.load(args.static_rows)[None], states, 0),
        "manifold": check.subspaces["manifold"],
        "frechet": np.repeat(frechet[None], states, 0),
        "joint-aligned": joint_aligned(check.subspaces["manifold"], model_gains.numpy(), reference),
    }
    figures = {name: meaning(check.references @ basis) for name, basis in bases.items()}
    return {"states": states, "stride": args.stride, "figures": figures}


def summary(records: list[dict], command: str) -> str:
    """Per run, each basis's ``cosine`` and ``change``; then the mean over the runs."""
    head = "| run | states | " + " | ".join(BASES) + " |"
    lines = [
        "# Does a latent mean the same joint motion from state to state?",
        "",
        f"Command: `{command}`. Cells: `cosine` (1: latent j moves the joints the same way at "
        "two states of the episode) / `change` (relative Frobenius change of the joint map), "
        "mean over the episode's state pairs.",
        "",
        head,
        "|---|---:|" + "---|" * len(BASES),
    ]
    for record in records:
        cells = [
            f"{record['figures'][b]['cosine'][0]:.3f} / {record['figures'][b]['change'][0]:.3f}"
            for b in BASES
        ]
        lines.append(f"| {record['run']} | {record['states']} | " + " | ".join(cells) + " |")
    means = [
        f"{np.mean([r['figures'][b]['cosine'][0] for r in records]):.3f} / "
        f"{np.mean([r['figures'][b]['change'][0] for r in records]):.3f}"
        for b in BASES
    ]
    lines.append(f"| mean over {len(records)} runs | | " + " | ".join(means) + " |")
    lines += ["", "Paired over the runs (mean ± s.e.m. of the per-run difference of `cosine`):", ""]
    for state_dependent, fixed in PAIRS:
        gaps = [
            r["figures"][state_dependent]["cosine"][0] - r["figures"][fixed]["cosine"][0]
            for r in records
        ]
        mean, sem = mean_sem(gaps)
        lines.append(f"- `{state_dependent}` − `{fixed}`: {mean:+.3f} ± {sem:.3f}")
    lines += ["", *(f"- `{name}`: {text}" for name, text in BASES.items())]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    add_josepi_run_arguments(parser)
    parser.add_argument("--ls-samples", type=int, default=600, help="commands per reference")
    parser.add_argument("--play-steps", type=int, default=2000, help="play for the joint map")
    parser.add_argument("--seed", type=int, default=1, help="seed of that play")
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    summarise_josepi_runs(args, "latent_meaning.py", measure, summary)
    return 0


if __name__ == "__main__":
    sys.exit(main())
