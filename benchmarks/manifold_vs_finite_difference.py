"""Is a learned manifold real? Compare it with the simulator's own input matrix.

At states a task visits, the true input matrix ``d qvel'[dofs] / d u`` is measured by central
finite differences of one exact env step (:mod:`jose_gym.body.finite_difference`), and its top-k row
space (the commands that move the joints most) is compared, by normalised chordal distance on
``Gr(k, m)``, with:

* the manifold of each checkpoint given (``row R(s)``, deterministic: dropout off);
* a uniformly random k-subspace (about ``sqrt(1 - k/m)``, 0.78 for k = 15, m = 39);
* another visited state's finite-difference subspace (how much the true manifold moves);
* the best single static subspace: the Fréchet mean of the finite-difference subspaces
  (in-sample, so it is the best a state-independent manifold can do on these states).

Two references are used at each state: the finite-difference matrix at the command the rollout
issues there (local, "FD"), and a least-squares fit ``y' = f + G u`` to commands drawn like the
play data at the same state ("LS"; what a control-affine model can learn, as MyoSuite's sigmoid
makes the true map non-linear in ``u``). States come from rollouts of the raw muscle env with
pink-noise commands seeded apart from the checkpoints' play (held out from their training
data), and optionally from the latent env ``JoSE-<task>-v0`` acting on the first checkpoint's
manifold with random latent actions.

Example:
    ``python benchmarks/manifold_vs_finite_difference.py --states 40 \\
    --compare /tmp/pentwirl_2k.pt``
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

import jose_gym  # noqa: F401  (registers the JoSE ids)
from jose_gym.body.finite_difference import (
    actuator_env,
    finite_difference_input_matrix,
    least_squares_input_matrix,
    top_row_space,
)
from jose_gym.body.mujoco_access import BodyLayout, find_mujoco, physics_state
from jose_gym.body.play import PINK_STD, colored_noise
from jose_gym.dynamics import ControlAffineDynamics, load_dynamics
from jose_gym.math.grassmann import frechet_mean, normalized_chordal_distance, orthonormal_basis
from jose_gym.pretrained import pretrained_path
from jose_gym.wrappers import find_jose_wrapper


@dataclass
class Visited:
    """States and the references measured there."""

    states: list[np.ndarray] = field(default_factory=list)
    fd: list[np.ndarray] = field(default_factory=list)  # [n, m] at the issued command
    ls: list[np.ndarray] = field(default_factory=list)  # [n, m] least-squares fit
    fd_again: list[np.ndarray] = field(default_factory=list)  # at another command, same state
    ls_again: list[np.ndarray] = field(default_factory=list)  # an independent refit


def _play_like_units(rng: np.random.Generator, n: int, m: int) -> np.ndarray:
    """Commands distributed like one time step of the play data's pink noise."""
    return np.clip(PINK_STD * rng.standard_normal((n, m)), -1.0, 1.0)


def _fd(env, layout: BodyLayout, unit: np.ndarray, eps: float) -> np.ndarray:
    base = np.zeros(actuator_env(env).action_space.shape)
    base[list(layout.actuator_ids)] = np.clip(unit, -1.0 + eps, 1.0 - eps)
    return finite_difference_input_matrix(env, layout, eps=eps, base_action=base)


def _ls(env, layout: BodyLayout, n: int, rng: np.random.Generator) -> np.ndarray:
    return least_squares_input_matrix(env, _play_like_units(rng, n, layout.action_dim), layout)


def _measure(env, layout: BodyLayout, unit: np.ndarray, args, rng, into: Visited) -> None:
    model, data = find_mujoco(env)
    into.states.append(physics_state(model, data, layout.actuator_ids))
    into.fd.append(_fd(env, layout, unit, args.eps))
    other_command = _play_like_units(rng, 1, layout.action_dim)[0]
    into.fd_again.append(_fd(env, layout, other_command, args.eps))
    into.ls.append(_ls(env, layout, args.ls_samples, rng))
    into.ls_again.append(_ls(env, layout, args.ls_samples, rng))


def _raw_rollout_states(task: str, layout: BodyLayout, args) -> Visited:
    """Pink-noise rollouts; one state every ``args.stride`` steps after ``args.stride``."""
    env = gym.make(task)
    rng = np.random.default_rng(args.seed)
    horizon = env.spec.max_episode_steps
    visited = Visited()
    episode = 0
    while len(visited.states) < args.states:
        env.reset(seed=args.seed + episode)
        episode += 1
        noise = np.clip(PINK_STD * colored_noise(horizon, layout.action_dim, rng), -1.0, 1.0)
        for t in range(horizon):
            if t and t % args.stride == 0 and len(visited.states) < args.states:
                _measure(env, layout, noise[t], args, rng, visited)
            _, _, terminated, truncated, _ = env.step(noise[t].astype(np.float32))
            if terminated or truncated:
                break
    env.close()
    return visited


def _latent_rollout_states(task: str, checkpoint: Path, args) -> Visited:
    """Random latent actions on the checkpoint's (frozen, deterministic) manifold."""
    latent_id = task.replace("-Muscles-v0", "-v0")
    env = gym.make(latent_id, dynamics=str(checkpoint), learn=False, thompson="off", seed=1)
    wrapper = find_jose_wrapper(env)
    rng = np.random.default_rng(args.seed + 1)
    visited = Visited()
    episode = 0
    while len(visited.states) < args.latent_states:
        env.reset(seed=args.seed + 10_000 + episode)
        episode += 1
        for t in range(env.spec.max_episode_steps):
            z = rng.uniform(-1.0, 1.0, env.action_space.shape).astype(np.float32)
            if t and t % args.stride == 0 and len(visited.states) < args.latent_states:
                inner = np.asarray(wrapper.action(z), dtype=np.float64)  # what step sends
                space = actuator_env(env).action_space
                centre, half = (space.high + space.low) / 2.0, (space.high - space.low) / 2.0
                unit = ((inner - centre) / half)[list(wrapper.layout.actuator_ids)]
                _measure(env, wrapper.layout, unit, args, rng, visited)
            _, _, terminated, truncated, _ = env.step(z)
            if terminated or truncated:
                break
    env.close()
    return visited


def _stats(values: torch.Tensor) -> str:
    values = values.double()
    sem = values.std(unbiased=True) / math.sqrt(values.numel()) if values.numel() > 1 else 0.0
    return f"{float(values.mean()):.3f} ± {float(sem):.3f}"


def _spans(matrices: list[np.ndarray], k: int) -> torch.Tensor:
    return torch.as_tensor(np.stack([top_row_space(g, k) for g in matrices]))


@torch.no_grad()
def _table(visited: Visited, models: dict[str, ControlAffineDynamics], k: int, seed: int) -> None:
    m = visited.fd[0].shape[1]
    states = torch.as_tensor(np.stack(visited.states))
    refs = {"FD": _spans(visited.fd, k), "LS": _spans(visited.ls, k)}
    again = {"FD": _spans(visited.fd_again, k), "LS": _spans(visited.ls_again, k)}
    n = states.shape[0]
    gen = torch.Generator().manual_seed(seed)
    random = orthonormal_basis(torch.randn(n, m, k, generator=gen, dtype=torch.float64))
    rows: dict[str, dict[str, str]] = {}
    i, j = torch.triu_indices(n, n, offset=1)
    for index, (label, model) in enumerate(models.items()):
        rank = k if model.rank is None else None  # a full-rank model: its top-k manifold
        manifold = model.precoder(states.to(model.dtype), rank=rank).double()
        rows[f"checkpoint {label}"] = {
            name: _stats(normalized_chordal_distance(manifold, ref)) for name, ref in refs.items()
        }
        if index == 0:  # does the manifold's state dependence help? use it at the wrong state
            rows["  same, manifold of another state"] = {
                name: _stats(normalized_chordal_distance(manifold[i], ref[j]))
                for name, ref in refs.items()
            }
    rows[f"random {k}-subspace"] = {
        name: _stats(normalized_chordal_distance(random, ref)) for name, ref in refs.items()
    }
    floor, other = "same state: FD other command | LS refit", "another state's subspace"
    static, held_out = "static: Fréchet mean", "static: leave-one-out"
    rows[floor], rows[other], rows[static], rows[held_out] = {}, {}, {}, {}
    for name, ref in refs.items():
        rows[floor][name] = _stats(normalized_chordal_distance(again[name], ref))
        rows[other][name] = _stats(normalized_chordal_distance(ref[i], ref[j]))
        mean = frechet_mean(ref).expand_as(ref)
        rows[static][name] = _stats(normalized_chordal_distance(mean, ref))
        keep = ~torch.eye(n, dtype=torch.bool)
        loo = torch.stack([frechet_mean(ref[keep[s]]) for s in range(n)])
        rows[held_out][name] = _stats(normalized_chordal_distance(loo, ref))
    print(f"  {'subspace vs top-' + str(k) + ' row space':<44s}{'FD':>16s}{'LS':>16s}")
    for label, cols in rows.items():
        print(f"  {label:<44s}{cols['FD']:>16s}{cols['LS']:>16s}")


def _spectra(visited: Visited, models: dict[str, ControlAffineDynamics]) -> None:
    def mean_ratio(matrices):
        values = np.linalg.svd(np.stack(matrices), compute_uv=False)
        return (values / values[:, :1]).mean(axis=0)

    lines = {"FD": mean_ratio(visited.fd), "LS": mean_ratio(visited.ls)}
    states = torch.as_tensor(np.stack(visited.states))
    for label, model in models.items():
        with torch.no_grad():
            lines[f"G {label}"] = mean_ratio(
                list(model(states.to(model.dtype), stochastic=False).input_matrix.double().numpy())
            )
    size = len(lines["FD"])
    print(f"  {'mean s_i/s_1, i =':<38s} " + " ".join(f"{i:>5d}" for i in range(1, size + 1)))
    for label, values in lines.items():
        print(f"  {label:<38s} " + " ".join(f"{v:5.3f}" for v in values))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--task", default="JoSE-PenTwirl-Muscles-v0", help="raw muscle env id")
    parser.add_argument(
        "--checkpoint", type=Path, default=None, help="default: the shipped pentwirl_rank15"
    )
    parser.add_argument(
        "--compare", type=Path, nargs="*", default=[], help="more checkpoints to compare"
    )
    parser.add_argument("--states", type=int, default=40, help="visited states (raw env)")
    parser.add_argument("--latent-states", type=int, default=0, help="states of the latent env")
    parser.add_argument("--stride", type=int, default=12, help="steps between measured states")
    parser.add_argument("--eps", type=float, default=1e-3, help="finite-difference half-step")
    parser.add_argument("--ls-samples", type=int, default=600, help="commands per LS fit")
    parser.add_argument("--rank", type=int, default=15, help="k of the compared subspaces")
    parser.add_argument("--seed", type=int, default=1000, help="rollout seed (play used 0)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)

    checkpoint = args.checkpoint or pretrained_path("pentwirl_rank15")
    models = {}
    for path in [checkpoint, *args.compare]:
        model = load_dynamics(path).eval()
        meta = model.checkpoint_metadata
        label = f"{path.stem} ({meta.get('play_steps', '?')} play)"
        models[label] = model
        print(
            f"{label}: held-out NLL {meta.get('held_out_nll', float('nan')):.2f} nats "
            f"(baseline {meta.get('baseline_nll', float('nan')):.2f}); {meta.get('command', '')}"
        )
    env = gym.make(args.task)
    layout = BodyLayout.from_env(env)
    env.close()
    start = time.perf_counter()
    raw = _raw_rollout_states(args.task, layout, args)
    print(
        f"\n{args.task}: {len(raw.states)} states from pink-noise rollouts (seed {args.seed}, "
        f"one every {args.stride} steps), FD eps {args.eps} at the issued command, LS over "
        f"{args.ls_samples} play-like commands; measured in {time.perf_counter() - start:.0f} s"
    )
    print("normalised chordal distance to the reference's top-k row space, mean ± s.e.m.:")
    _table(raw, models, args.rank, args.seed)
    print("\nnormalised singular values, mean over states:")
    _spectra(raw, models)
    if args.latent_states:
        start = time.perf_counter()
        latent = _latent_rollout_states(args.task, checkpoint, args)
        print(
            f"\n{args.task.replace('-Muscles-v0', '-v0')} on {checkpoint.stem}'s manifold: "
            f"{len(latent.states)} states from random latent actions; "
            f"{time.perf_counter() - start:.0f} s"
        )
        _table(latent, models, args.rank, args.seed + 1)


if __name__ == "__main__":
    main()
