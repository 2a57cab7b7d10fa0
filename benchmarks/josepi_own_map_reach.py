"""How far does a latent of unit size move the joints through JoSEPi's own map? ``theta(s)``
against the same frozen at another state and against its static control, at trained agents'
states, the simulator stepped from each.

On KeyTurnFixed ``josepi-det`` (JoSEPi on ``theta(s)``, no Thompson draws) leans ahead of its
static control (the same agent on one fixed ``m x 23`` basis). The two share critic, entropy
target and map ``a = tanh(B z)``; only ``B`` differs. The physics check's reach cannot tell them
apart (at ``k = 23`` every sensible span reaches the per-state oracle's spread), but it goes
through the *wrapper's* map, an orthonormal basis at gain 2.26. JoSEPi's map is gain 1 on unit,
non-orthogonal columns, so the state dependence could change how far and how evenly a latent
of unit size moves the joints. This script measures that, per state of a run's deterministic
episode (stride ``--stride``), with the same ``--samples`` latents ``z ~ N(0, I)`` (the scale of
the actor's Gaussian before it learns its own) for every basis:

- ``reach``: ``1/2 logdet(Cov(qvel') + floor I)`` of the next joint velocities reached, in nats
  (:func:`jose_gym.check.measures.reach_nats`, the physics check's own measure);
- ``saturated``: the fraction of muscle commands with ``|tanh(B z)| > 0.95``, where the squash
  has flattened the map.

- ``volume``: ``1/2 logdet(B^T B)`` of the basis itself (0 for orthonormal columns, the more
  negative the nearer its unit columns lie to one another): how evenly ``z`` spreads over the
  muscles before any physics.

Rows: ``theta`` (the model's precoder at the state), ``theta-other`` (the precoder of another
state of the episode, :func:`jose_gym.check.measures.other_state_index`: what the state
dependence adds), ``static`` (the static control's basis) and ``random`` (``k`` random unit
columns at each state, the scale's zero: what any basis of this shape reaches). Two screens
(no agent has acted on them) turn a basis into an orthonormal one of the same span:
``theta-orthonormal`` at each state and ``static-orthonormal``; they separate what the span
reaches from what the columns' geometry costs. A third screen, ``episode-static``, is the one
fixed span fitted where the agent goes: per state, the chordal Fréchet mean of ``theta``'s spans
at the episode's *other* states (:func:`jose_gym.check.measures.leave_one_out_static`), where
the static control's span is that mean over play states.

Output: ``--out/<run>.json`` per run and ``--out/summary.md``. The runs need their local
checkpoints (:mod:`run_records`).

Example:
    ``python benchmarks/josepi_own_map_reach.py
    benchmarks/runs/manipulation/keyturn_fixed/josepi-det-s12
    --static-rows benchmarks/results/josepi_static/keyturn_rank15_frechet_rows.npy``
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

import jose_gym  # noqa: F401  (registers the ids)
from jose_gym.body.mujoco_access import BodyLayout
from jose_gym.check import VisitedStates, measures, restore_state
from jose_gym.dynamics import load_dynamics
from jose_gym.pretrained import pretrained_path
from jose_gym.wrappers import find_jose_wrapper

sys.path.insert(0, str(Path(__file__).resolve().parent))
from josepi_static_precoder import orthonormal  # the static control's script, beside this one
from run_records import (  # the helper beside this script
    add_josepi_run_arguments,
    summarise_josepi_runs,
)

OUT = Path(__file__).resolve().parent / "results" / "josepi_own_map_reach"
ROWS = (
    "theta",
    "theta-other",
    "static",
    "theta-orthonormal",
    "static-orthonormal",
    "episode-static",
    "random",
)
SATURATED = 0.95
"""``|tanh(x)|`` above this counts as saturated (``|x| > 1.83``)."""


def own_map_figures(
    env: Any,
    layout: BodyLayout,
    visited: VisitedStates,
    bases: dict[str, np.ndarray],
    *,
    samples: int,
    seed: int,
) -> dict[str, dict[str, list[float]]]:
    """Per basis, per state: ``reach`` and ``saturated`` of ``tanh(B(s) z)``, and the basis's
    ``volume`` (module docs).

    Args:
        env: The muscle env the states belong to (it is moved to each state).
        layout: Its actuators and DoFs.
        visited: The states.
        bases: Name to ``[S, m, k]`` bases, one per state.
        samples: Latents per state, the same for every basis at a state.
        seed: Seed of the latents (state ``i`` draws from
            :func:`~jose_gym.check.measures.latent_generator` ``(seed, i)``).

    Returns:
        ``{name: {"reach": [S], "saturated": [S], "volume": [S]}}``.
    """
    found = {name: {"reach": [], "saturated": [], "volume": []} for name in bases}
    k = next(iter(bases.values())).shape[-1]
    for index in range(len(visited)):
        latents = measures.latent_generator(seed, index).standard_normal((samples, k))
        for name, basis in bases.items():
            units = np.tanh(latents @ basis[index].T)
            restore_state(env, visited, index)
            targets = measures.next_targets(env, layout, units)
            reach = measures.reach_nats(measures.velocity_spectrum(targets))
            found[name]["reach"].append(float(reach))
            found[name]["saturated"].append(float(np.mean(np.abs(units) > SATURATED)))
            found[name]["volume"].append(0.5 * float(np.linalg.slogdet(gram(basis[index]))[1]))
    return found


def gram(basis: np.ndarray) -> np.ndarray:
    """``B^T B`` of an ``[m, k]`` basis."""
    return basis.T @ basis


def random_unit_columns(shape: tuple[int, ...], rng: np.random.Generator) -> np.ndarray:
    """Bases ``shape = [S, m, k]`` of Gaussian columns scaled to unit norm, as ``theta``'s are.

    Example:
        >>> bases = random_unit_columns((2, 5, 3), np.random.default_rng(0))
        >>> np.allclose(np.linalg.norm(bases, axis=1), 1.0)
        True
    """
    bases = rng.standard_normal(shape)
    return bases / np.linalg.norm(bases, axis=-2, keepdims=True)


def measure(policy, args: argparse.Namespace) -> dict[str, Any]:
    """One run's figures at the states of its deterministic episode."""
    visited = policy.visit_states(stride=args.stride)
    env = gym.make(f"JoSE-{args.task}-v0")  # its wrapper holds the body's layout
    env.reset(seed=0)
    wrapper = find_jose_wrapper(env)
    model = load_dynamics(pretrained_path(args.dynamics))
    with torch.no_grad():
        theta = model.precoder(torch.as_tensor(visited.physics, dtype=model.dtype))
    theta = theta.double().numpy()
    static = np.repeat(np.load(args.static_rows).astype(np.float64)[None], len(visited), 0)
    bases = {
        "theta": theta,
        "theta-other": theta[measures.other_state_index(len(visited))],
        "static": static,
        "theta-orthonormal": orthonormal(theta),
        "static-orthonormal": orthonormal(static),
        "episode-static": measures.leave_one_out_static(orthonormal(theta)),
        "random": random_unit_columns(theta.shape, measures.random_generator(args.seed)),
    }
    figures = own_map_figures(
        wrapper.env, wrapper.manifold.layout, visited, bases, samples=args.samples, seed=args.seed
    )
    env.close()
    return {"states": len(visited), "stride": args.stride, "figures": figures}


def summary(records: list[dict], command: str) -> str:
    """Per run, each row's reach (mean over its states); then per row, over the runs: the
    saturated fraction, the basis's volume, its reach paired against ``theta``'s, and its reach
    on the scale of ``random`` (0) to ``theta`` (1)."""

    def per_run(row: str, figure: str) -> np.ndarray:
        return np.array([np.mean(record["figures"][row][figure]) for record in records])

    lines = [
        "# Reach through JoSEPi's own map `tanh(B z)`, gain 1, `z ~ N(0, I)`",
        "",
        f"Command: `{command}`.",
        "",
        "Reach in nats, mean over the episode's states:",
        "",
        "| run | states | " + " | ".join(ROWS) + " |",
        "|---|---:|" + "---:|" * len(ROWS),
    ]
    for record in records:
        cells = [f"{np.mean(record['figures'][row]['reach']):.2f}" for row in ROWS]
        lines.append(f"| {record['run']} | {record['states']} | " + " | ".join(cells) + " |")
    lines += [
        "",
        f"Over the {len(records)} runs, mean ± s.e.m. of the per-run figures:",
        "",
        "| row | saturated | volume | reach − theta's (nats) | reach, random 0 to theta 1 |",
        "|---|---|---|---|---|",
    ]
    theta, random = per_run("theta", "reach"), per_run("random", "reach")
    for row in ROWS:
        reach = per_run(row, "reach")
        cells = [
            "{:.3f} ± {:.3f}".format(*measures.mean_sem(per_run(row, "saturated"))),
            "{:.2f} ± {:.2f}".format(*measures.mean_sem(per_run(row, "volume"))),
            "{:+.3f} ± {:.3f}".format(*measures.mean_sem(reach - theta)),
            "{:.2f} ± {:.2f}".format(
                *measures.mean_sem(measures.normalised_reach(reach, random, theta))
            ),
        ]
        lines.append(f"| `{row}` | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    add_josepi_run_arguments(parser)
    parser.add_argument("--samples", type=int, default=256, help="latents a state")
    parser.add_argument("--seed", type=int, default=1, help="seed of the latents")
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    summarise_josepi_runs(args, "josepi_own_map_reach.py", measure, summary)
    return 0


if __name__ == "__main__":
    sys.exit(main())
