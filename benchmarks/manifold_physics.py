"""Physics benchmark of JoSE manifolds on the MyoHand bodies (issue 8).

Is a learned manifold ``theta(s)`` (``m x k`` = 39 x 15, the unit-norm rows of ``R(s)`` of a
low-rank control-affine model ``p(qvel'|s, u) = N(f(s) + L(s) R(s) u, Q(s))``) nearer the
simulator's own per-state input matrix than one fixed subspace, and does it let the wrapper
reach more of the joint-velocity space? The per-state measures (LS reference, distance, energy,
reach, the leave-one-out static, random and other-state subspaces) and the held-out states are
the library's (:mod:`jose_gym.check`, whose :func:`~jose_gym.check.check_manifold` and ``jose
check`` run them on any env and manifold); this script keeps the experiment matrix around them
(command spaces, bases, ablations, the held precoder, caches). For each body:

1. **Play**: pink-noise muscle play (:func:`jose_gym.body.play.collect_play_data`: physics states,
   unit env actions ``a``, next joint velocities; it resets at every termination/truncation
   and after unstable steps). :class:`~jose_gym.dynamics.ControlAffineDynamics` (rank 15,
   [400, 300]) is fitted by :func:`~jose_gym.dynamics.pretraining.pretrain_dynamics` (as
   ``jose pretrain`` fits) in two command spaces:

   * **A** (action): the model's input is the env action ``a`` in ``[-1, 1]`` (what the
     wrapper drives today; MyoSuite then applies ``ctrl = sigmoid(5 (a - 0.5))``);
   * **E** (excitation): the input is ``u_e = 2 ctrl - 1`` with ``ctrl = sigmoid(5 (a - 0.5))``
     computed from the recorded env actions. The wrapper's map in E sends
     ``ctrl = (tanh(scale theta z) + 1) / 2`` and converts it to the env action by the inverse
     of MyoSuite's map, ``a = clip(0.5 + logit(ctrl) / 5, -1, 1)`` (so ``ctrl`` is reachable
     only in ``[sigmoid(-7.5), sigmoid(2.5)] = [0.00055, 0.924]``); "E direct" is the same
     map on an env built with ``normalize_act=False`` (``ctrl = a`` in ``[0, 1]``), emulated
     by switching ``env.unwrapped.normalize_act`` off for the measured step only.

2. **States**: held-out states from pink-noise rollouts of the raw env (seeds 1000 + episode,
   the play used seed 0), one every ``horizon // 4`` steps; consecutive states of further
   rollouts (seeds 5000 + episode) for the continuity of the bases.

3. **References** at each state: the least-squares input matrix over ``--ls-samples``
   play-like commands simulated from that exact state (:func:`jose_gym.check.measures.
   least_squares_reference`'s steps, regressed on ``[1, a]`` in A, and on ``[1, u_e]`` in E;
   in A it is :func:`~jose_gym.body.finite_difference.least_squares_input_matrix` with float32
   actions, as the wrapper sends them);
   its top-k row space is the per-state oracle. An independent refit with fresh commands gives
   the reference's own floor.

4. **Figures** per manifold and state (mean ± s.e.m. over states):

   * *reach*: ``1/2 logdet(Cov[qvel'] + floor I)`` (nats) of the next joint velocities reached
     through the wrapper's own map from that exact state, ``u = tanh(sqrt(3m/k) theta z)`` for
     ``--reach-samples`` latents ``z`` uniform in ``[-1, 1]^k`` (the same latents for every
     manifold at a state); also normalised, ``(x - random) / (oracle - random)`` per state;
   * *distance*: normalised chordal distance of ``span(theta)`` to the reference's top-k row
     space (in the manifold's own command space);
   * *energy*: ``||G P_theta||_F^2 / ||G||_F^2``, ``G`` the per-state LS matrix.

   Manifolds: the learned one (deterministic, dropout off) in four bases -- unit-norm rows of
   ``R`` (today), symmetric orthonormalisation ``theta (theta^T theta)^-1/2``, QR (Gram-Schmidt
   in the fixed row order, positive diagonal) and ``V_r`` of the whitened channel
   ``Q^-1/2 L R`` (SVD); the same manifold frozen at another visited state; the best static
   subspace (Fréchet mean of the per-state references, leave-one-out); PCA synergies of the
   play commands; a random subspace; the per-state oracle; for PenTwirl in A also the shipped
   checkpoint. All four bases span the same subspace, so distance and energy do not depend on
   the basis; reach and continuity do.

5. **Ablations** (``--ablation-bodies``): play length and updates, dropout 0.1 vs 0.5, in
   each space; **continuity** of each basis along rollouts: ``||theta_{t+1} - theta_t||_F /
   sqrt(k)`` and the normalised chordal distance between consecutive subspaces.

6. **Held precoder** (``--precoder-every 1 2 4 8``, instead of 1-5; issue 9): the wrapper's
   opt-in ``ManifoldConfig(precoder_every=N)`` computes ``theta(s)`` at the first step of an
   episode and every ``N`` steps after, and holds it in between. Along pink-noise rollouts of
   the raw env from their reset (seeds 9000 + episode, at most ``--held-length`` consecutive
   states each, ``--held-rollouts`` of them), every state gets its LS reference (as in 3.), and
   the manifold acting uses there, computed by the wrapper's own
   :class:`~jose_gym.manifold.LatentManifold` with ``precoder_every=N`` (the shipped checkpoint
   of the body, or ``--held-dynamics``; frozen, deterministic), is scored by its distance and
   energy against that state's reference, for each ``N``, with the paired change from
   ``N = 1``, the distance by the held precoder's age, and beside them the per-state oracle
   held the same way, the best static subspace (Fréchet mean of the other rollouts'
   references) and a random subspace. Written to ``held_<body>.{md,json}``.

Caches (resumable): play data and fitted models under ``$JOSE_PHYSICS_CACHE`` (default
``~/.cache/jose_gym/manifold_physics``)
(models are :func:`jose_gym.dynamics.save_dynamics` checkpoints whose metadata names the
command space), per-state references and per-manifold figures under
``benchmarks/results/manifold_physics/cache/``; every file is written atomically.

Example:
    ``python benchmarks/manifold_physics.py --quick`` (a smoke check, under 2 minutes);
    ``python benchmarks/manifold_physics.py --bodies PenTwirl --spaces A E``;
    ``python benchmarks/manifold_physics.py --bodies PenTwirl --precoder-every 1 2 4 8``.
"""

from __future__ import annotations

import argparse
import datetime
import io
import json
import math
import os
import platform
import shlex
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

import jose_gym  # noqa: F401  (registers the JoSE ids)
from jose_gym.atomic import atomic_write, atomic_write_text
from jose_gym.body.finite_difference import least_squares_input_matrix, next_qvel
from jose_gym.body.mujoco_access import BodyLayout, find_mujoco, physics_state
from jose_gym.body.play import PINK_STD, PlayData, collect_play_data, colored_noise
from jose_gym.check import measures, restore_state, visit_states
from jose_gym.check.measures import (
    affine_input_matrix,
    energy_kept,
    mean_sem,
    play_like_commands,
    subspace_distance,
    top_subspaces,
)
from jose_gym.dynamics import (
    ControlAffineDynamics,
    evaluate_nll,
    load_dynamics,
    save_dynamics,
)
from jose_gym.dynamics.fit_report import baseline_nll
from jose_gym.dynamics.pretraining import pretrain_dynamics
from jose_gym.envs.registration import default_rank, pretrained_name
from jose_gym.manifold import LatentManifold, ManifoldConfig
from jose_gym.math.grassmann import frechet_mean
from jose_gym.math.precoding import (
    aligned_top_subspace,
    normalized_row_basis,
    optimal_precoder,
    whiten,
)
from jose_gym.pretrained import pretrained_path

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from machine_info import cpu_model  # the helper beside this script

BODIES = (
    "PenTwirl",
    "Baoding",
    "DieReorient",
    "KeyTurn",
    "Reorient8",
    "HandReach",
    "ObjHoldFixed",
)
RESULTS = Path(__file__).resolve().parent / "results" / "manifold_physics"
CACHE = Path(
    os.environ.get("JOSE_PHYSICS_CACHE", Path.home() / ".cache" / "jose_gym" / "manifold_physics")
)
"""Play data and fitted models (large: not committed); set ``JOSE_PHYSICS_CACHE`` to move it."""
BASES = ("rows", "sym", "qr", "svd")
"""Bases of a low-rank model's manifold ``row R(s)``; a full-rank model's are FULL_BASES."""
FULL_BASES = ("sym", "white", "svd")
BASIS_LABEL = {
    "rows": "unit-norm rows of R (the paper's)",
    "sym": "symmetric orthonormal",
    "qr": "QR (Gram-Schmidt)",
    "svd": "V_r of Q^-1/2 L R (SVD)",
}
FULL_BASIS_LABEL = {
    "sym": "top-k row space of G, aligned (the wrapper's, for a full-rank model)",
    "white": "top-k row space of Q^-1/2 G, aligned (noise-weighted)",
    "svd": "V_k of G (SVD, unaligned)",
}
SPACE_LABEL = {"A": "env action a", "E": "excitation u_e = 2 ctrl - 1"}
HELD_OUT = 0.05  # share of the play held out for the NLL
STATE_SEED, SEQUENCE_SEED, HELD_SEED = 1000, 5000, 9000


def log(message: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {message}", flush=True)


# --------------------------------------------------------------------------- command maps


def excitation(action: np.ndarray) -> np.ndarray:
    """MyoSuite's muscle map ``ctrl = 1 / (1 + exp(-5 (a - 0.5)))`` (float64)."""
    return 1.0 / (1.0 + np.exp(-5.0 * (np.asarray(action, np.float64) - 0.5)))


def unit_excitation(action: np.ndarray) -> np.ndarray:
    """The model's command in space E: ``u_e = 2 ctrl - 1`` in ``(-1, 1)``."""
    return 2.0 * excitation(action) - 1.0


def action_for_excitation(ctrl: np.ndarray) -> np.ndarray:
    """Inverse of MyoSuite's map, clipped to the action bounds: ``0.5 + logit(ctrl) / 5``."""
    ctrl = np.asarray(ctrl, np.float64)
    with np.errstate(divide="ignore"):
        logit = np.log(ctrl) - np.log1p(-ctrl)
    return np.clip(0.5 + logit / 5.0, -1.0, 1.0)


def env_actions(units: np.ndarray, mapping: str) -> np.ndarray:
    """Env actions (float32, as the wrapper sends them) for wrapper outputs ``u`` in [-1, 1].

    ``"A"``: ``a = u``. ``"E"``: ``ctrl = (u + 1) / 2``, ``a`` by the inverse map. ``"E-direct"``:
    ``a = ctrl = (u + 1) / 2`` (an env with ``normalize_act=False``).
    """
    if mapping == "A":
        return units.astype(np.float32)
    if mapping == "E":
        return action_for_excitation((units + 1.0) / 2.0).astype(np.float32)
    if mapping == "E-direct":
        return ((units + 1.0) / 2.0).astype(np.float32)
    raise ValueError(mapping)


def simulate(
    env, layout: BodyLayout, commands: np.ndarray, mapping: str, offset: np.ndarray | None = None
) -> np.ndarray:
    """Next ``qvel[dofs]`` per command row from the env's current state (env unchanged).

    ``"E-centred"``: ``u_e = clip(offset + u, -1, 1)``, then the E map (an exploratory variant
    whose latent origin is the play's mean excitation instead of ``ctrl = 0.5``)."""
    if mapping == "E-centred":
        commands, mapping = np.clip(offset + commands, -1.0, 1.0), "E"
    if mapping == "A":  # the wrapper's own command space: the library's measure
        return measures.next_targets(env, layout, commands)
    actions = np.zeros((commands.shape[0], env.unwrapped.action_space.shape[0]), np.float32)
    actions[:, list(layout.actuator_ids)] = env_actions(commands, mapping)
    if mapping != "E-direct":
        return next_qvel(env, actions)[:, list(layout.dof_ids)]
    unwrapped = env.unwrapped
    saved = unwrapped.normalize_act
    unwrapped.normalize_act = False  # MyoSuite's own branch: ctrl = action on the muscles
    try:
        return next_qvel(env, actions)[:, list(layout.dof_ids)]
    finally:
        unwrapped.normalize_act = saved


# --------------------------------------------------------------------------- configuration


@dataclass(frozen=True)
class FitConfig:
    """One fitted model: command space, play length, updates, dropout."""

    space: str
    play: int
    updates: int
    dropout: float
    lr: float
    seed: int
    rank: int
    branches: int = 1
    full: bool = False  # a full-rank G; the manifold is its top-`rank` row space
    max_speed: float | None = None  # play drops silent blow-ups above it (rad/s)

    def key(self, body: str) -> str:
        return (
            f"{body}_{self.space}_p{self.play}_u{self.updates}_d{self.dropout:g}"
            f"_lr{self.lr:g}_k{self.rank}_s{self.seed}"
            + (f"_b{self.branches}" if self.branches > 1 else "")
            + ("_full" if self.full else "")
            + (f"_v{self.max_speed:g}" if self.max_speed is not None else "")
        )

    def label(self) -> str:
        return (
            f"{self.play / 1000:g}k play ({self.branches} per state), {self.updates} upd, "
            f"dropout {self.dropout:g}, {'full-rank G' if self.full else 'G = L R'}"
        )


def configs_for(body: str, args) -> dict[str, FitConfig]:
    """``{name: config}``: ``main`` per space, and the ablations where asked: at the smaller
    ``--ablation-play``/``--ablation-updates`` budget, each of the two changes of the main
    model (branched play, full-rank ``G``) alone, both, and neither (the earlier recipe)."""
    out = {}
    for space in args.spaces:
        base = dict(
            space=space,
            lr=args.lr,
            seed=args.seed,
            rank=args.rank,
            dropout=args.dropout,
            max_speed=args.max_speed,
        )
        out[f"main-{space}"] = FitConfig(
            play=args.play_steps,
            updates=args.updates,
            branches=args.branches,
            full=args.input_matrix == "full",
            **base,
        )
        if body in args.ablation_bodies:
            small = dict(play=args.ablation_play, updates=args.ablation_updates, **base)
            variants = {
                "pink-lowrank": FitConfig(branches=1, full=False, **small),
                "branch-lowrank": FitConfig(branches=args.branches, full=False, **small),
                "pink-full": FitConfig(branches=1, full=True, **small),
                "branch-full": FitConfig(branches=args.branches, full=True, **small),
            }
            for name, cfg in variants.items():
                if cfg not in out.values():
                    out[f"{name}-{space}"] = cfg
    return out


# --------------------------------------------------------------------------- small helpers


def fmt(values, digits: int = 3) -> str:
    mean, sem = mean_sem(values)
    if not math.isfinite(mean):
        return "—"
    return f"{mean:.{digits}f} ± {sem:.{digits}f}"


def write_json(path: Path, payload) -> None:
    text = json.dumps(payload, indent=1, sort_keys=True, default=float).encode()
    atomic_write(path, lambda file: file.write(text))


def write_npz(path: Path, **arrays) -> None:
    def write(file):
        buffer = io.BytesIO()
        np.savez_compressed(buffer, **arrays)
        file.write(buffer.getvalue())

    atomic_write(path, write)


# --------------------------------------------------------------------------- play and models


def play_data(
    body: str, n: int, seed: int, branches: int = 1, max_speed: float | None = None
) -> PlayData:
    """Pink-noise play of ``n`` transitions (``branches`` per visited state, blow-ups above
    ``max_speed`` dropped), cached; a longer cached play gives its prefix."""
    folder = CACHE / "play"
    folder.mkdir(parents=True, exist_ok=True)
    stem = f"{body}_pink" + (f"_b{branches}" if branches > 1 else "")
    stem += (f"_v{max_speed:g}" if max_speed is not None else "") + f"_s{seed}"
    own = folder / f"{stem}_{n}.npz"
    longer = sorted(
        (p for p in folder.glob(f"{stem}_*.npz") if int(p.stem.split("_")[-1]) >= n),
        key=lambda p: int(p.stem.split("_")[-1]),
    )
    if longer:
        data = PlayData.load(longer[0])
        if len(data) == n:
            return data
        # Same seed, same command streams: the first n rows are exactly a play of n rows.
        return PlayData(data.states[:n], data.actions[:n], data.targets[:n], data.dropped)
    env = gym.make(f"JoSE-{body}-Muscles-v0")
    start = time.perf_counter()
    log(f"{body}: collecting {n} pink-noise play transitions ({branches} per state, seed {seed})")
    data = collect_play_data(env, n, seed=seed, branches=branches, max_speed=max_speed)
    env.close()
    log(f"{body}: play done in {time.perf_counter() - start:.0f} s ({data.dropped} dropped)")
    data.save(own)
    return data


def model_commands(actions: np.ndarray, space: str) -> np.ndarray:
    return actions if space == "A" else unit_excitation(actions).astype(np.float32)


def fit_model(body: str, cfg: FitConfig, args) -> ControlAffineDynamics:
    path = CACHE / "models" / f"{cfg.key(body)}.pt"
    if path.exists():
        return load_dynamics(path).eval()
    data = play_data(body, cfg.play, args.seed, cfg.branches, cfg.max_speed)
    train, held = data.split(HELD_OUT, seed=cfg.seed)  # whole states held out
    commands = model_commands(train.actions, cfg.space)

    def report(done: int, losses: list[float], seconds: float) -> None:
        recent = np.mean(losses[-min(200, len(losses)) :])
        log(f"  {cfg.key(body)}: {done}/{cfg.updates} updates, NLL {recent:.2f}, {seconds:.0f} s")

    fit = pretrain_dynamics(
        train.states,
        commands,
        train.targets,
        rank=None if cfg.full else cfg.rank,
        hidden_sizes=(400, 300),
        dropout=(cfg.dropout, cfg.dropout),
        lr=cfg.lr,
        lr_schedule="linear",
        updates=cfg.updates,
        batch_size=256,
        seed=cfg.seed,
        report=report,
    )
    model, losses, seconds = fit.model, fit.losses, fit.seconds
    held_tensors = [
        torch.as_tensor(x)
        for x in (held.states, model_commands(held.actions, cfg.space), held.targets)
    ]
    train_nll = float(np.mean(losses[-min(200, len(losses)) :]))
    held_nll = evaluate_nll(model.eval(), *held_tensors)
    metadata = {
        "task": f"JoSE-{body}-Muscles-v0",
        "command_space": "action" if cfg.space == "A" else "excitation",
        "command_map": (
            "model input u = env action a in [-1, 1] (MyoSuite then applies "
            "ctrl = sigmoid(5 (a - 0.5)))"
            if cfg.space == "A"
            else "model input u = 2 ctrl - 1 with ctrl = sigmoid(5 (a - 0.5)) the muscle "
            "excitation; to act, ctrl = (u + 1) / 2 and a = clip(0.5 + logit(ctrl) / 5, -1, 1)"
        ),
        "state": "concat(qpos, qvel, act of the actuators)",
        "play_steps": cfg.play,
        "play_noise": "pink",
        "play_branches": cfg.branches,
        "play_max_speed": cfg.max_speed,
        "play_seed": args.seed,
        "held_out_fraction": HELD_OUT,
        "train_steps": cfg.updates,
        "lr": cfg.lr,
        "lr_schedule": "linear",
        "batch_size": 256,
        "dropout": cfg.dropout,
        "rank": "full" if cfg.full else cfg.rank,
        "manifold_rank": cfg.rank,
        "train_nll": train_nll,
        "held_out_nll": held_nll,
        "baseline_nll": baseline_nll(train.targets, held.targets),
        "train_seconds": seconds,
        "skipped_steps": fit.skipped_steps,
        "written_by": "benchmarks/manifold_physics.py",
    }
    save_dynamics(model, path, metadata=metadata)
    log(f"  saved {path} (train NLL {train_nll:.2f}, held-out {held_nll:.2f})")
    return load_dynamics(path).eval()


@torch.no_grad()
def model_bases(model: ControlAffineDynamics, states: np.ndarray, k: int) -> dict[str, np.ndarray]:
    """The bases of the model's manifold at each state, float64 ``[n, m, k]``: those of
    ``row R(s)`` (:data:`BASES`) for a low-rank model, of the top-``k`` row space of a full
    ``G(s)`` (:data:`FULL_BASES`) for a full-rank one."""
    params = model(torch.as_tensor(states).to(model.dtype), stochastic=False)
    if model.rank is None:
        g = params.input_matrix.double()
        reference = model.reference_subspace(k)
        white = whiten(g, params.noise_std.double() ** 2)
        return {
            "sym": aligned_top_subspace(g, k, reference).numpy(),
            "white": aligned_top_subspace(white, k, reference).numpy(),
            "svd": torch.linalg.svd(g, full_matrices=False).Vh[..., :k, :].mT.numpy(),
        }
    right, left = params.right.double(), params.left.double()
    rows = normalized_row_basis(right)
    evals, evecs = torch.linalg.eigh(rows.mT @ rows)
    inv_sqrt = evecs @ torch.diag_embed(evals.clamp_min(1e-12).rsqrt()) @ evecs.mT
    q, r = torch.linalg.qr(rows)
    signs = torch.sign(torch.diagonal(r, dim1=-2, dim2=-1))
    signs[signs == 0] = 1.0
    whitened = whiten(left @ right, params.noise_std.double() ** 2)
    return {
        "rows": rows.numpy(),
        "sym": (rows @ inv_sqrt).numpy(),
        "qr": (q * signs[..., None, :]).numpy(),
        "svd": optimal_precoder(whitened, rank=right.shape[-2]).numpy(),
    }


def basis_label(model: ControlAffineDynamics | None, basis: str) -> str:
    return (FULL_BASIS_LABEL if model is not None and model.rank is None else BASIS_LABEL)[basis]


# --------------------------------------------------------------------------- states


def state_rollouts(
    body: str, n_states: int, stride: int, visit: Callable, per_episode: int = 0
) -> None:
    """Pink-noise rollouts (seed 1000 + episode; :func:`jose_gym.check.visit_states`), then
    ``visit(index, env, layout, state)`` with the env put back at each of the states kept, one
    every ``stride`` steps until the episode ends (under pink noise the object drops within
    ~20-40 steps on most bodies). Deterministic: two passes see the same states."""
    env = gym.make(f"JoSE-{body}-Muscles-v0")
    layout = BodyLayout.from_env(env)
    try:
        visited = visit_states(
            env, layout, n_states, stride=stride, seed=STATE_SEED, per_episode=per_episode
        )
    except ValueError as error:
        raise RuntimeError(f"{body}: {error}") from error
    for index in range(n_states):
        restore_state(env, visited, index)
        visit(index, env, layout, visited.physics[index])
    env.close()


def sequences(body: str, n_sequences: int, length: int, ref_states: int, ls: int, seed: int):
    """Consecutive physics states of pink-noise rollouts ``[n_seq, T, state_dim]`` (episodes
    that last at least T steps), and the LS references (A and E) at the first ``ref_states``
    consecutive states of the first one (replayed once it is known to last)."""
    env = gym.make(f"JoSE-{body}-Muscles-v0")
    layout = BodyLayout.from_env(env)
    horizon = env.spec.max_episode_steps
    length = min(horizon, length)
    out, refs_a, refs_e = [], [], []

    def run(episode: int, visit=None) -> list[np.ndarray]:
        rng = np.random.default_rng(SEQUENCE_SEED + episode)
        env.reset(seed=SEQUENCE_SEED + episode)
        noise = np.clip(PINK_STD * colored_noise(horizon, layout.action_dim, rng), -1.0, 1.0)
        states = []
        for t in range(length):
            model, data = find_mujoco(env)
            states.append(physics_state(model, data, layout.actuator_ids))
            if visit is not None:
                visit(t)
            action = np.zeros(env.action_space.shape, np.float32)
            action[list(layout.actuator_ids)] = noise[t]
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                break
        return states

    def reference(t: int) -> None:
        if t < ref_states:
            commands = play_like_commands(
                np.random.default_rng(seed + 77 + t), ls, layout.action_dim
            )
            y = simulate(env, layout, commands, "A")
            refs_a.append(affine_input_matrix(commands, y))
            refs_e.append(affine_input_matrix(unit_excitation(commands), y))

    episode = 0
    while len(out) < n_sequences:
        states = run(episode)
        if len(states) == length:
            if not out:
                replay = run(episode, reference)
                assert np.array_equal(np.stack(replay), np.stack(states))
            out.append(np.stack(states))
        episode += 1
        if episode > 50 * n_sequences:
            raise RuntimeError(f"{body}: rollouts end too early for sequences of {length}")
    env.close()
    return np.stack(out), np.stack(refs_a), np.stack(refs_e)


# --------------------------------------------------------------------------- the benchmark


@dataclass
class Manifold:
    """One row of the tables: its bases per state and the wrapper map measured."""

    key: str
    label: str
    space: str
    mapping: str
    bases: np.ndarray | None  # [n, m, k]; None: reference rows without a manifold
    reach: bool = True
    dist: np.ndarray | None = None  # precomputed (e.g. all pairs for "another state")
    offset: np.ndarray | None = None  # the latent origin of the "E-centred" map


def run_body(body: str, args, command: str) -> dict:
    k = args.rank
    tag = "quick" if args.quick else "full"
    cache = RESULTS / ("quick" if args.quick else "") / "cache"
    cache.mkdir(parents=True, exist_ok=True)
    body_start = time.perf_counter()

    # 1. Play and models.
    configs = configs_for(body, args)
    models, fit_info = {}, {}
    for name, cfg in configs.items():
        models[name] = fit_model(body, cfg, args)
        meta = models[name].checkpoint_metadata
        fit_info[name] = {
            "key": cfg.key(body),
            "path": str(CACHE / "models" / f"{cfg.key(body)}.pt"),
            "space": cfg.space,
            "play": cfg.play,
            "updates": cfg.updates,
            "dropout": cfg.dropout,
            "branches": cfg.branches,
            "max_speed": cfg.max_speed,
            "input_matrix": "full" if cfg.full else "low-rank",
            "bases": list(FULL_BASES if cfg.full else BASES),
            "train_nll": meta["train_nll"],
            "held_out_nll": meta["held_out_nll"],
            "baseline_nll": meta["baseline_nll"],
            "train_seconds": meta["train_seconds"],
        }
    log(f"{body}: {len(models)} models ready")

    # 2-3. States and per-state references (pass 1), cached.
    ref_key = f"{body}_n{args.states}_st{args.stride}_ls{args.ls_samples}_s{args.seed}"
    if args.per_episode:
        ref_key += f"_cap{args.per_episode}"
    ref_path = cache / f"{ref_key}_refs.npz"
    if ref_path.exists():
        with np.load(ref_path) as archive:
            refs = {name: archive[name] for name in archive.files}
        log(f"{body}: references from {ref_path.name}")
    else:
        collected: dict[str, list] = {n: [] for n in ("states", "GA", "GE", "GA2", "GE2")}
        start = time.perf_counter()

        def measure(index, env, layout, state):
            rng = measures.reference_generator(args.seed, index)
            for suffix in ("", "2"):
                commands = play_like_commands(rng, args.ls_samples, layout.action_dim)
                y = simulate(env, layout, commands, "A")
                collected["GA" + suffix].append(affine_input_matrix(commands, y))
                collected["GE" + suffix].append(affine_input_matrix(unit_excitation(commands), y))
                if args.quick and index == 0 and not suffix:  # self-checks of the maps
                    # The library's LS steps float64 actions, these float32 ones (as
                    # env.step gets them from play and from the wrapper): close, not equal.
                    own = least_squares_input_matrix(env, commands, layout)
                    gap = np.abs(own - collected["GA"][-1]).max() / np.abs(own).max()
                    log(f"  check: LS vs jose_gym least_squares_input_matrix, rel. gap {gap:.1e}")
                    assert gap < 1e-3
                    units = np.tanh(rng.standard_normal((8, layout.action_dim)))
                    units = np.clip(units, 2 * 0.001 - 1, 2 * 0.92 - 1)  # reachable via a
                    via_a = simulate(env, layout, units, "E")
                    direct = simulate(env, layout, units, "E-direct")
                    gap = np.abs(via_a - direct).max() / np.abs(direct).max()
                    log(f"  check: E via inverse map vs normalize_act=False, rel. gap {gap:.1e}")
                    assert gap < 1e-3
            collected["states"].append(state)

        state_rollouts(body, args.states, args.stride, measure, args.per_episode)
        refs = {name: np.stack(v) for name, v in collected.items()}
        write_npz(ref_path, **refs)
        log(f"{body}: {args.states} states, references in {time.perf_counter() - start:.0f} s")
    states = refs["states"]
    n = states.shape[0]
    ref_span = {s: top_subspaces(refs["G" + s], k) for s in "AE"}
    refit_span = {s: top_subspaces(refs["G" + s + "2"], k) for s in "AE"}

    # Continuity sequences (model passes only, plus LS references at consecutive states).
    seq_path = cache / (
        f"{body}_seq{args.sequences}x{args.sequence_length}r{args.sequence_refs}"
        f"_ls{args.ls_samples}.npz"
    )
    if seq_path.exists():
        with np.load(seq_path) as archive:
            seq_states, seq_ga, seq_ge = archive["states"], archive["GA"], archive["GE"]
    else:
        seq_states, seq_ga, seq_ge = sequences(
            body,
            args.sequences,
            args.sequence_length,
            args.sequence_refs,
            args.ls_samples,
            args.seed,
        )
        write_npz(seq_path, states=seq_states, GA=seq_ga, GE=seq_ge)

    # Manifolds.
    m = refs["GA"].shape[2]
    random_span = measures.random_subspaces(n, m, k, measures.random_generator(args.seed))
    manifolds: list[Manifold] = []
    bases_of: dict[str, dict[str, np.ndarray]] = {}
    for name, model in models.items():
        bases_of[name] = model_bases(model, states, k)
    other = measures.other_state_index(n)  # another visited state, mostly another episode
    for space in args.spaces:
        main = f"main-{space}"
        for basis in bases_of[main]:
            manifolds.append(
                Manifold(
                    f"{fit_info[main]['key']}|{basis}|{space}",
                    f"JoSE learned, {basis_label(models[main], basis)}",
                    space,
                    space,
                    bases_of[main][basis],
                )
            )
        if space == "E":
            manifolds.append(
                Manifold(
                    f"{fit_info[main]['key']}|sym|E-direct",
                    "JoSE learned, symmetric orthonormal, E direct (normalize_act=False)",
                    space,
                    "E-direct",
                    bases_of[main]["sym"],
                )
            )
        own = bases_of[main]["sym"]
        per_state = measures.other_state_distance(own, ref_span[space])
        manifolds.append(
            Manifold(
                f"{fit_info[main]['key']}|sym|{space}|other",
                "same, frozen at another visited state (sym)",
                space,
                space,
                own[other],
                dist=per_state,
            )
        )
        loo = measures.leave_one_out_static(ref_span[space])
        manifolds.append(
            Manifold(
                f"static-loo|{space}", "static: Fréchet mean (leave-one-out)", space, space, loo
            )
        )
        play = play_data(body, args.play_steps, args.seed, args.branches, args.max_speed)
        commands = model_commands(play.actions, space).astype(np.float64)
        cov = np.cov(commands.T)
        pca = np.linalg.eigh(cov)[1][:, ::-1][:, :k]
        manifolds.append(
            Manifold(
                f"pca|{space}|p{args.play_steps}",
                "PCA synergies of the play commands",
                space,
                space,
                np.broadcast_to(pca, (n, m, k)).copy(),
            )
        )
        manifolds.append(
            Manifold(f"random|{space}", f"random {k}-subspace", space, space, random_span)
        )
        manifolds.append(
            Manifold(
                f"oracle|{space}", "per-state oracle (LS top-k)", space, space, ref_span[space]
            )
        )
        if space == "E":
            manifolds.append(
                Manifold(
                    "oracle|E-direct",
                    "per-state oracle, E direct",
                    space,
                    "E-direct",
                    ref_span[space],
                )
            )
            centre = commands.mean(axis=0)  # the play's mean u_e per muscle
            manifolds.append(
                Manifold(
                    "oracle|E-centred",
                    "per-state oracle, E centred at the play's mean excitation",
                    space,
                    "E-centred",
                    ref_span[space],
                    offset=centre,
                )
            )
            manifolds.append(
                Manifold(
                    f"{fit_info[main]['key']}|sym|E-centred",
                    "JoSE learned, symmetric orthonormal, E centred at the play's mean excitation",
                    space,
                    "E-centred",
                    bases_of[main]["sym"],
                    offset=centre,
                )
            )
        manifolds.append(
            Manifold(
                f"refit|{space}",
                "same state: LS refit (reference floor)",
                space,
                space,
                refit_span[space],
                reach=False,
            )
        )
        if body == "PenTwirl" and space == "A" and args.shipped:
            shipped = load_dynamics(pretrained_path("pentwirl_rank15")).eval()
            shipped_bases = model_bases(shipped, states, k)
            for basis in ("rows", "sym") if shipped.rank is not None else ("sym",):
                manifolds.append(
                    Manifold(
                        f"shipped-pentwirl_rank15|{basis}|A",
                        f"shipped pentwirl_rank15, {basis_label(shipped, basis)}",
                        "A",
                        "A",
                        shipped_bases[basis],
                    )
                )
            bases_of["shipped"] = model_bases(shipped, seq_states.reshape(-1, states.shape[1]), k)
        for name in models:
            if name.endswith(f"-{space}") and not name.startswith("main"):
                for basis in [b for b in ("rows", "sym", "white") if b in bases_of[name]]:
                    manifolds.append(
                        Manifold(
                            f"{fit_info[name]['key']}|{basis}|{space}",
                            f"ablation {name}, {basis}",
                            space,
                            space,
                            bases_of[name][basis],
                        )
                    )

    # 4. Figures, cached per manifold.
    fig_path = cache / f"{ref_key}_N{args.reach_samples}_figures.json"
    figures = json.loads(fig_path.read_text()) if fig_path.exists() else {}
    for man in manifolds:
        entry = figures.setdefault(man.key, {})
        g = refs["G" + man.space]
        entry["dist"] = (
            man.dist if man.dist is not None else subspace_distance(man.bases, ref_span[man.space])
        ).tolist()
        entry["energy"] = energy_kept(g, man.bases).tolist()
    pending = [man for man in manifolds if man.reach and "eigs" not in figures[man.key]]
    if pending:
        log(
            f"{body}: reach of {len(pending)} manifolds at {n} states "
            f"({args.reach_samples} latents each)"
        )
        start = time.perf_counter()
        eigs: dict[str, list[list[float]]] = {man.key: [] for man in pending}
        scale = math.sqrt(3.0 * m / k)

        def measure_reach(index, env, layout, state):
            assert np.allclose(state, states[index], atol=1e-5), "states differ from the cache"
            z = measures.latent_generator(args.seed, index).uniform(
                -1.0, 1.0, (args.reach_samples, k)
            )
            for man in pending:
                units = measures.wrapper_commands(z, man.bases[index], scale)
                y = simulate(env, layout, units, man.mapping, man.offset)
                eigs[man.key].append(measures.velocity_spectrum(y).tolist())
            if index % 5 == 4:
                log(f"  state {index + 1}/{n}, {time.perf_counter() - start:.0f} s")

        state_rollouts(body, n, args.stride, measure_reach, args.per_episode)
        for man in pending:
            figures[man.key]["eigs"] = eigs[man.key]
        write_json(fig_path, figures)
        log(f"{body}: reach done in {time.perf_counter() - start:.0f} s")
    else:
        write_json(fig_path, figures)

    for man in manifolds:  # reach = 1/2 logdet(Cov + floor I) from the stored eigenvalues
        entry = figures[man.key]
        if "eigs" in entry:
            values = np.asarray(entry["eigs"])
            entry["reach"] = measures.reach_nats(values, args.reach_floor).tolist()
            entry["reach_f4"] = measures.reach_nats(values, 1e-4).tolist()

    # Continuity of the bases along rollouts.
    continuity = {}
    flat = seq_states.reshape(-1, states.shape[1])
    for name in list(models) + (["shipped"] if "shipped" in bases_of else []):
        if name == "shipped":
            seq_bases = bases_of["shipped"]
        else:
            seq_bases = model_bases(models[name], flat, k)
        entry = {}
        for basis in seq_bases:
            b = seq_bases[basis].reshape(*seq_states.shape[:2], m, k)
            step = np.linalg.norm(b[:, 1:] - b[:, :-1], axis=(2, 3)) / math.sqrt(k)
            entry[basis] = step.ravel().tolist()
        b = seq_bases["sym"].reshape(*seq_states.shape[:2], m, k)
        entry["span"] = subspace_distance(
            b[:, 1:].reshape(-1, m, k), b[:, :-1].reshape(-1, m, k)
        ).tolist()
        continuity[name] = entry
    ref_steps = {}
    for space, g in (("A", seq_ga), ("E", seq_ge)):
        spans = top_subspaces(g, k)
        ref_steps[space] = subspace_distance(spans[1:], spans[:-1]).tolist()

    result = {
        "body": body,
        "task": f"JoSE-{body}-Muscles-v0",
        "mode": tag,
        "command": command,
        "machine": machine(),
        "date": datetime.date.today().isoformat(),
        "args": {
            k_: (list(v) if isinstance(v, tuple | list) else v) for k_, v in vars(args).items()
        },
        "states": n,
        "fits": fit_info,
        "manifolds": [
            {
                "key": man.key,
                "label": man.label,
                "space": man.space,
                "mapping": man.mapping,
                **figures[man.key],
            }
            for man in manifolds
        ],
        "continuity": continuity,
        "reference_step_distance": ref_steps,
        "seconds": time.perf_counter() - body_start,
    }
    return result


def machine() -> str:
    import mujoco
    import myosuite

    return (
        f"{os.cpu_count()}-core {cpu_model()} shared with other jobs, no GPU; Python "
        f"{platform.python_version()}, torch {torch.__version__} (1 thread), mujoco "
        f"{mujoco.__version__}, myosuite {getattr(myosuite, '__version__', '3.0.0')}"
    )


# --------------------------------------------------------------------------- held precoder


def held_rollouts(body: str, n_rollouts: int, length: int, ls: int, seed: int):
    """Consecutive states of pink-noise rollouts from their reset (seed 9000 + episode), each
    until it ends or after ``length`` states, with the LS input matrix (space A) at every one,
    and at the first rollout's states a refit on fresh commands (the reference's own floor).

    Returns:
        ``(states, episode, step, G, G2)``: float64 ``[n, state_dim]``, the rollout and the
        step in it of each state, ``[n, dofs, m]``, and the refits ``[n_first, dofs, m]``.
    """
    env = gym.make(f"JoSE-{body}-Muscles-v0")
    layout = BodyLayout.from_env(env)
    horizon = env.spec.max_episode_steps
    states, episodes, steps, gains, refits = [], [], [], [], []
    for episode in range(n_rollouts):
        rng = np.random.default_rng(HELD_SEED + episode)
        env.reset(seed=HELD_SEED + episode)
        noise = np.clip(PINK_STD * colored_noise(horizon, layout.action_dim, rng), -1.0, 1.0)
        for t in range(min(length, horizon)):
            model, data = find_mujoco(env)
            states.append(physics_state(model, data, layout.actuator_ids))
            commands = play_like_commands(
                np.random.default_rng(seed + 1000 * episode + t), ls, layout.action_dim
            )
            gains.append(affine_input_matrix(commands, simulate(env, layout, commands, "A")))
            if episode == 0:
                again = play_like_commands(
                    np.random.default_rng(seed + 999_999 - t), ls, layout.action_dim
                )
                refits.append(affine_input_matrix(again, simulate(env, layout, again, "A")))
            episodes.append(episode)
            steps.append(t)
            action = np.zeros(env.action_space.shape, np.float32)
            action[list(layout.actuator_ids)] = noise[t]
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                break
        log(f"  rollout {episode + 1}/{n_rollouts}: {steps[-1] + 1} states")
    env.close()
    return (
        np.stack(states),
        np.array(episodes),
        np.array(steps),
        np.stack(gains),
        np.stack(refits),
    )


def held_precoders(
    body: str, dynamics: str, states: np.ndarray, episodes: np.ndarray, k: int, every: int
) -> np.ndarray:
    """The precoders the wrapper acts through at each state with ``precoder_every=every``:
    its own :class:`~jose_gym.manifold.LatentManifold` (frozen, deterministic), fed the states
    in rollout order with a new episode at each rollout's first; float64 ``[n, m, k]``."""
    env = gym.make(f"JoSE-{body}-Muscles-v0")
    config = ManifoldConfig(rank=k, learn=False, thompson="off", precoder_every=every)
    manifold = LatentManifold(
        BodyLayout.from_env(env), env.action_space, config=config, dynamics=dynamics
    )
    env.close()
    latent = np.zeros((1, manifold.latent_dim), np.float32)
    out = []
    for i, state in enumerate(states.astype(np.float32)):
        if i == 0 or episodes[i] != episodes[i - 1]:
            manifold.new_episode()
        manifold.act(latent, state[None])
        out.append(manifold.acting_precoders[0].astype(np.float64))
    return np.stack(out)


def scores(bases: np.ndarray, reference: np.ndarray, gains: np.ndarray) -> dict[str, list]:
    """Per state: the distance of ``bases`` to the reference subspace and the energy of the LS
    input matrix ``gains`` they keep (JSON lists)."""
    return {
        "dist": subspace_distance(bases, reference).tolist(),
        "energy": energy_kept(gains, bases).tolist(),
    }


def run_held(body: str, args, command: str) -> dict:
    """The held-precoder figures of ``body`` (module docstring, 6.)."""
    start = time.perf_counter()
    k = default_rank(body) if args.held_rank is None else args.held_rank
    if args.held_dynamics is not None:
        dynamics, label = args.held_dynamics, os.fspath(args.held_dynamics)
    else:
        name = pretrained_name(f"JoSE-{body}-Muscles-v0")
        if name is None:
            raise SystemExit(f"no manifold ships for {body}: pass --held-dynamics PATH")
        dynamics, label = str(pretrained_path(name)), f"shipped {name}"
    cache = RESULTS / ("quick" if args.quick else "") / "cache"
    cache.mkdir(parents=True, exist_ok=True)
    key = f"{body}_held_r{args.held_rollouts}_t{args.held_length}_ls{args.ls_samples}_s{args.seed}"
    path = cache / f"{key}.npz"
    if path.exists():
        with np.load(path) as archive:
            states, episodes, steps, gains, refits = (
                archive[n] for n in ("states", "episode", "step", "G", "G2")
            )
        log(f"{body}: held-precoder states and references from {path.name}")
        cached = True
    else:
        cached = False
        log(
            f"{body}: {args.held_rollouts} rollouts of at most {args.held_length} states, LS "
            f"over {args.ls_samples} commands at each"
        )
        states, episodes, steps, gains, refits = held_rollouts(
            body, args.held_rollouts, args.held_length, args.ls_samples, args.seed
        )
        write_npz(path, states=states, episode=episodes, step=steps, G=gains, G2=refits)
    n = states.shape[0]
    reference = top_subspaces(gains, k)
    refit = top_subspaces(refits, k)
    m = reference.shape[1]
    rows: dict[str, dict] = {}
    exact = None
    for every in args.precoder_every:
        bases = held_precoders(body, dynamics, states, episodes, k, every)
        # The schedule, checked: the basis at each state is the exact one of its refresh state.
        refresh = np.flatnonzero(steps % every == 0)
        source = refresh[np.searchsorted(refresh, np.arange(n), side="right") - 1]
        if exact is None and every == 1:
            exact = bases
        if exact is not None:
            assert np.array_equal(bases, exact[source]), "held precoders off the schedule"
        oracle = scores(reference[source], reference, gains)
        rows[str(every)] = {
            **scores(bases, reference, gains),
            "oracle_dist": oracle["dist"],
            "oracle_energy": oracle["energy"],
            "age": (steps - steps[source]).tolist(),
        }
    static = np.stack(
        [
            frechet_mean(torch.as_tensor(reference[episodes != e])).numpy()
            for e in range(int(episodes.max()) + 1)
        ]
    )[episodes]
    random_span = measures.random_subspaces(n, m, k, measures.random_generator(args.seed))
    context = {
        "static": scores(static, reference, gains),
        "random": scores(random_span, reference, gains),
        # the first rollout's states: the LS reference against its own refit
        "refit": scores(refit, reference[: len(refit)], gains[: len(refit)]),
    }
    return {
        "body": body,
        "task": f"JoSE-{body}-Muscles-v0",
        "command": command,
        "machine": machine(),
        "date": datetime.date.today().isoformat(),
        "manifold": label,
        "rank": k,
        "states": n,
        "rollouts": int(episodes.max()) + 1,
        "rollout_lengths": np.bincount(episodes).tolist(),
        "ls_samples": args.ls_samples,
        "held": rows,
        "context": context,
        "seconds": time.perf_counter() - start,
        "cached": cached,
    }


def held_markdown(result: dict) -> str:
    rows, context = result["held"], result["context"]
    base = rows.get("1")
    lines = [
        f"# Held precoder: {result['body']} (`{result['task']}`), {result['manifold']}",
        "",
        f"- Command: `{result['command']}`",
        f"- Machine: {result['machine']}",
        f"- Date: {result['date']}; wall time {result['seconds']:.0f} s"
        + (" (states and references from the cache)" if result.get("cached") else ""),
        f"- States: {result['states']} consecutive states of {result['rollouts']} pink-noise "
        f"rollouts from their reset (seeds {HELD_SEED}+episode; lengths "
        f"{', '.join(map(str, result['rollout_lengths']))}); LS reference over "
        f"{result['ls_samples']} play-like commands at every state; manifold rank "
        f"{result['rank']}, frozen, deterministic.",
        "- Distance = normalised chordal distance of the acting manifold to the state's LS "
        "top-k row space; energy = ||G P||^2/||G||^2. Mean ± s.e.m. over states (consecutive "
        "states are correlated: the s.e.m. understates the spread); Δ is paired with N = 1.",
        "",
        "| precoder_every N | distance | Δ distance vs N = 1 | energy kept | Δ energy vs N = 1 "
        "| per-state oracle held N: distance | its energy |",
        "|---|---|---|---|---|---|---|",
    ]
    for every, row in rows.items():
        delta_d = delta_e = "—"
        if base is not None and every != "1":
            delta_d = fmt(np.asarray(row["dist"]) - np.asarray(base["dist"]))
            delta_e = fmt(np.asarray(row["energy"]) - np.asarray(base["energy"]))
        lines.append(
            f"| {every} | {fmt(row['dist'])} | {delta_d} | {fmt(row['energy'])} | {delta_e} | "
            f"{fmt(row['oracle_dist'])} | {fmt(row['oracle_energy'])} |"
        )
    for name, label in (
        ("refit", "same state: LS refit (the reference's floor; first rollout)"),
        ("static", "static: Fréchet mean of the other rollouts"),
        ("random", f"random {result['rank']}-subspace"),
    ):
        entry = context[name]
        lines.append(f"| {label} | {fmt(entry['dist'])} | | {fmt(entry['energy'])} | | | |")
    longest = max(rows, key=int)
    ages = np.asarray(rows[longest]["age"])
    dist = np.asarray(rows[longest]["dist"])
    oracle = np.asarray(rows[longest]["oracle_dist"])
    change = dist - np.asarray(base["dist"]) if base is not None else None
    lines += [
        "",
        f"Distance by the held precoder's age (steps since its refresh), N = {longest}; Δ is "
        "paired with N = 1 at the same states:",
        "",
        "| age | states | learned manifold | Δ vs N = 1 | per-state oracle held |",
        "|---|---|---|---|---|",
    ]
    for age in range(int(ages.max()) + 1):
        pick = ages == age
        delta = fmt(change[pick]) if change is not None else "—"
        lines.append(
            f"| {age} | {int(pick.sum())} | {fmt(dist[pick])} | {delta} | {fmt(oracle[pick])} |"
        )
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- reporting


def summarise(result: dict) -> dict:
    """Per manifold: mean ± s.e.m. of every figure, and the normalised reach."""
    rows = {man["key"]: man for man in result["manifolds"]}
    out = {}
    for man in result["manifolds"]:
        space = man["space"]
        random, oracle = rows[f"random|{space}"], rows[f"oracle|{space}"]
        entry = {name: mean_sem(man[name]) for name in ("dist", "energy")}
        if "reach" in man:
            x = np.asarray(man["reach"])
            r, o = np.asarray(random["reach"]), np.asarray(oracle["reach"])
            entry["reach"] = mean_sem(x)
            entry["reach_norm"] = mean_sem(measures.normalised_reach(x, r, o))
            x4, r4, o4 = (np.asarray(v["reach_f4"]) for v in (man, random, oracle))
            entry["reach_norm_f4"] = mean_sem(measures.normalised_reach(x4, r4, o4))
        out[man["key"]] = entry
    return out


def target_check(result: dict, space: str) -> dict | None:
    rows = {man["key"]: man for man in result["manifolds"]}
    main = result["fits"].get(f"main-{space}")
    if main is None:
        return None
    learned = rows[f"{main['key']}|sym|{space}"]
    static = rows[f"static-loo|{space}"]
    diff = np.asarray(learned["dist"]) - np.asarray(static["dist"])
    d_mean, d_sem = mean_sem(diff)
    e_mean, e_sem = mean_sem(np.asarray(learned["energy"]) - np.asarray(static["energy"]))
    summary = summarise(result)
    reach = {
        b: summary[f"{main['key']}|{b}|{space}"]["reach_norm"][0] for b in main.get("bases", BASES)
    }
    best = max(reach, key=reach.get)
    return {
        "space": space,
        "dist_learned_minus_static": [d_mean, d_sem],
        "dist_target_met": bool(d_mean < 0 and -d_mean > 3 * d_sem),
        "energy_learned_minus_static": [e_mean, e_sem],
        "reach_norm_by_basis": reach,
        "best_basis": best,
        "reach_target_met": bool(reach[best] > 0.5),
    }


def _row(label: str, entry: dict, result_row: dict) -> str:
    def cell(name, digits=3):
        if name not in entry:
            return "—"
        mean, sem = entry[name]
        return f"{mean:.{digits}f} ± {sem:.{digits}f}" if math.isfinite(mean) else "—"

    return (
        f"| {label} | {cell('reach', 2)} | {cell('reach_norm', 2)} | {cell('reach_norm_f4', 2)} "
        f"| {cell('dist')} | {cell('energy')} |"
    )


def markdown(result: dict) -> str:
    body, summary = result["body"], summarise(result)
    lines = [
        f"# Manifold physics benchmark: {body} (`{result['task']}`)",
        "",
        f"- Command: `{result['command']}`",
        f"- Machine: {result['machine']}",
        f"- Date: {result['date']}; wall time of this run {result['seconds']:.0f} s "
        "(cached products reused)",
        f"- States: {result['states']} held-out states from pink-noise rollouts (seeds "
        f"{STATE_SEED}+episode, one every {result['args']['stride']} steps until the episode ends"
        + (
            f", at most {result['args']['per_episode']} per rollout"
            if result["args"].get("per_episode")
            else ""
        )
        + "; "
        f"play used seed {result['args']['seed']}); "
        f"LS references over {result['args']['ls_samples']} play-like commands per state; reach "
        f"over {result['args']['reach_samples']} latents per state, floor "
        f"{result['args']['reach_floor']:g} (rad/s)^2.",
        "- Reach = 1/2 logdet(Cov[qvel'] + floor I) in nats through the wrapper's map; "
        "normalised = (x - random)/(oracle - random) per state. Distance = normalised chordal "
        "distance to the per-state LS top-k row space; energy = ||G P||^2/||G||^2. "
        "Mean ± s.e.m. over states.",
        "",
        f"Fitted models ([400, 300], manifold rank {result['args']['rank']}, Adam lr "
        f"{result['args']['lr']:g} linear decay, batch 256, {HELD_OUT:.0%} of the play's states "
        "held out):",
        "",
        "| model | space | play | per state | G | updates | dropout | train NLL | held-out NLL "
        "| baseline | train s |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, fit in result["fits"].items():
        lines.append(
            f"| {name} | {fit['space']} | {fit['play']} | {fit.get('branches', 1)} | "
            f"{fit.get('input_matrix', 'low-rank')} | {fit['updates']} | {fit['dropout']:g} | "
            f"{fit['train_nll']:.2f} | {fit['held_out_nll']:.2f} | {fit['baseline_nll']:.2f} | "
            f"{fit['train_seconds']:.0f} |"
        )
    for space in result["args"]["spaces"]:
        lines += [
            "",
            f"## Space {space} ({SPACE_LABEL[space]})",
            "",
            "| manifold | reach (nats) | reach normalised | reach norm. (floor 1e-4) | "
            "distance to LS ref | energy kept |",
            "|---|---|---|---|---|---|",
        ]
        for man in result["manifolds"]:
            if man["space"] == space and not man["label"].startswith("ablation"):
                lines.append(_row(man["label"], summary[man["key"]], man))
        check = target_check(result, space)
        if check:
            d, s = check["dist_learned_minus_static"]
            lines += [
                "",
                f"Target (space {space}): learned − static distance {d:+.3f} ± {s:.3f} "
                f"(paired): {'MET' if check['dist_target_met'] else 'not met'} "
                "(needs < −3 s.e.m.); "
                f"normalised reach of the best basis ({check['best_basis']}) "
                f"{check['reach_norm_by_basis'][check['best_basis']]:.2f}: "
                f"{'MET' if check['reach_target_met'] else 'not met'} (needs > 0.5).",
            ]
        rs = result["reference_step_distance"][space]
        lines.append(
            f"\nLS reference step to step along a rollout ({len(rs)} consecutive pairs): "
            f"{fmt(rs)} (its refit floor at one state: "
            f"{fmt(next(m['dist'] for m in result['manifolds'] if m['key'] == f'refit|{space}'))})."
        )
    lines += [
        "",
        "## Continuity of the basis along rollouts",
        "",
        "Consecutive states of pink-noise rollouts; ||theta_{t+1} - theta_t||_F / sqrt(k) "
        "per basis, and the normalised chordal distance between consecutive subspaces "
        "(the same for every basis).",
        "",
        "| model | step per basis | subspace |",
        "|---|---|---|",
    ]
    for name, entry in result["continuity"].items():
        steps = ", ".join(f"{b} {fmt(v)}" for b, v in entry.items() if b != "span")
        lines.append(f"| {name} | {steps} | {fmt(entry['span'])} |")
    ablation = ablation_table(result)
    if ablation:
        lines += ["", "## Ablations", "", *ablation]
    return "\n".join(lines) + "\n"


def ablation_table(result: dict) -> list[str]:
    names = [n for n in result["fits"] if not n.startswith("main")]
    if not names:
        return []
    summary = summarise(result)
    lines = [
        "| space | model | basis | train NLL | held-out NLL | distance | energy | reach | "
        "reach norm. | step ||Δθ||/√k | step Δspan |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for space in result["args"]["spaces"]:
        for name, fit in result["fits"].items():
            if fit["space"] != space:
                continue
            bases = (
                fit.get("bases", BASES)
                if name.startswith("main")
                else [b for b in ("rows", "sym", "white") if b in fit.get("bases", BASES)]
            )
            for basis in bases:
                entry = summary[f"{fit['key']}|{basis}|{space}"]
                cont = result["continuity"][name]
                lines.append(
                    f"| {space} | {name} ({fit['play'] / 1000:g}k play, {fit['branches']} per "
                    f"state, {fit['input_matrix']}, {fit['updates']} upd, d {fit['dropout']:g}) "
                    f"| {basis} | {fit['train_nll']:.2f} | "
                    f"{fit['held_out_nll']:.2f} | {entry['dist'][0]:.3f} ± "
                    f"{entry['dist'][1]:.3f} | {entry['energy'][0]:.3f} | "
                    f"{entry['reach'][0]:.2f} ± {entry['reach'][1]:.2f} | "
                    f"{entry['reach_norm'][0]:.2f} ± {entry['reach_norm'][1]:.2f} | "
                    f"{fmt(cont[basis])} | {fmt(cont['span'])} |"
                )
    return lines


def write_summary(folder: Path) -> None:
    lines = [
        "# Manifold physics benchmark: all bodies",
        "",
        "Learned = the main model of each space (distance and energy do not depend on the "
        "basis); static = Fréchet mean of the other states' references (leave-one-out). "
        "Target: learned − static distance below −3 s.e.m. (paired over states), and "
        "normalised reach of the best basis above 0.5. Reach in nats (floor 1e-2).",
        "",
        "| body | space | states | held-out NLL | learned dist | static dist | learned − static "
        "| dist target | energy learned / static | energy learned − static | reach norm by "
        "basis | static reach norm | reach sym / static / oracle (nats) | reach target |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    paths = [folder / f"{body}.json" for body in BODIES]
    paths += sorted(folder.glob("*_cap*.json"))
    for path in paths:
        if not path.exists():
            continue
        result = json.loads(path.read_text())
        body = path.stem
        summary = summarise(result)
        for space in result["args"]["spaces"]:
            check = target_check(result, space)
            fit = result["fits"][f"main-{space}"]
            key = fit["key"]
            learned, static = summary[f"{key}|sym|{space}"], summary[f"static-loo|{space}"]
            oracle = summary[f"oracle|{space}"]
            d, s_ = check["dist_learned_minus_static"]
            r = check["reach_norm_by_basis"]
            lines.append(
                f"| {body} | {space} | {result['states']} | {fit['held_out_nll']:.2f} | "
                f"{learned['dist'][0]:.3f} | {static['dist'][0]:.3f} | {d:+.3f} ± {s_:.3f} | "
                f"{'met' if check['dist_target_met'] else 'not met'} | "
                f"{learned['energy'][0]:.3f} / {static['energy'][0]:.3f} | "
                f"{check['energy_learned_minus_static'][0]:+.3f} ± "
                f"{check['energy_learned_minus_static'][1]:.3f} | "
                + ", ".join(f"{b} {v:.2f}" for b, v in r.items())
                + f" | {static['reach_norm'][0]:.2f} | {learned['reach'][0]:.2f} / "
                f"{static['reach'][0]:.2f} / {oracle['reach'][0]:.2f} | "
                f"{'met' if check['reach_target_met'] else 'not met'} |"
            )
    atomic_write_text(folder / "summary.md", "\n".join(lines) + "\n")


# --------------------------------------------------------------------------- main


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--bodies", nargs="+", default=list(BODIES), choices=BODIES)
    parser.add_argument("--spaces", nargs="+", default=["A", "E"], choices=["A", "E"])
    parser.add_argument("--states", type=int, default=20, help="held-out states per body")
    parser.add_argument("--play-steps", type=int, default=480_000)
    parser.add_argument("--updates", type=int, default=20_000)
    parser.add_argument("--dropout", type=float, default=0.1)
    parser.add_argument(
        "--branches", type=int, default=8, help="play transitions per visited state"
    )
    parser.add_argument(
        "--max-speed",
        type=float,
        default=None,
        help="play drops transitions whose next hand speed exceeds this (rad/s; Reorient: 50)",
    )
    parser.add_argument(
        "--input-matrix",
        choices=("full", "low-rank"),
        default="full",
        help="the main model's G: full (manifold = its top-k row space) or L R of rank k",
    )
    parser.add_argument("--lr", type=float, default=3e-3)
    parser.add_argument("--rank", type=int, default=15)
    parser.add_argument("--ls-samples", type=int, default=1500, help="commands per LS fit")
    parser.add_argument("--reach-samples", type=int, default=256, help="latents per state")
    parser.add_argument(
        "--reach-floor", type=float, default=1e-2, help="added to the qvel' covariance, (rad/s)^2"
    )
    parser.add_argument("--sequences", type=int, default=4, help="rollouts for continuity")
    parser.add_argument("--sequence-length", type=int, default=15)
    parser.add_argument("--stride", type=int, default=6, help="steps between measured states")
    parser.add_argument(
        "--per-episode",
        type=int,
        default=0,
        help="at most this many states per rollout (0: no cap); results are "
        "written to <body>_cap<N>.md/json",
    )
    parser.add_argument(
        "--sequence-refs",
        type=int,
        default=10,
        help="consecutive states with LS references (first rollout)",
    )
    parser.add_argument("--ablation-bodies", nargs="*", default=["KeyTurn"])
    parser.add_argument("--ablation-play", type=int, default=120_000)
    parser.add_argument("--ablation-updates", type=int, default=10_000)
    parser.add_argument("--no-shipped", dest="shipped", action="store_false")
    parser.add_argument("--seed", type=int, default=0, help="play and training seed")
    parser.add_argument("--quick", action="store_true", help="tiny smoke run (< 2 min)")
    parser.add_argument(
        "--precoder-every",
        type=int,
        nargs="+",
        default=None,
        help="run the held-precoder evaluation (module docstring, 6.) for these N instead",
    )
    parser.add_argument("--held-rollouts", type=int, default=8, help="held: rollouts")
    parser.add_argument(
        "--held-length", type=int, default=32, help="held: at most this many states per rollout"
    )
    parser.add_argument(
        "--held-dynamics", default=None, help="held: a checkpoint (default: the body's shipped)"
    )
    parser.add_argument(
        "--held-rank", type=int, default=None, help="held: manifold rank (default: the task's)"
    )
    args = parser.parse_args(argv)
    if args.quick:
        args.bodies = args.bodies if "--bodies" in argv else ["PenTwirl"]
        args.states, args.play_steps, args.updates = 4, 3000, 200
        args.ablation_play, args.ablation_updates = 2000, 100
        args.ls_samples, args.reach_samples = 120, 64
        args.sequences, args.sequence_length, args.sequence_refs = 2, 8, 3
    torch.set_num_threads(1)
    command = "python benchmarks/manifold_physics.py " + shlex.join(argv)
    if args.precoder_every is not None:
        if min(args.precoder_every) < 1:
            parser.error("--precoder-every takes ints >= 1")
        args.precoder_every = sorted(set(args.precoder_every))
        if args.quick:
            args.held_rollouts, args.held_length, args.ls_samples = 2, 10, 120
        folder = RESULTS / ("quick" if args.quick else "")
        bodies = args.bodies if "--bodies" in argv else ["PenTwirl"]
        for body in bodies:
            log(f"=== {body}: held precoder, N = {args.precoder_every} ===")
            result = run_held(body, args, command)
            write_json(folder / f"held_{body}.json", result)
            text = held_markdown(result)
            atomic_write_text(folder / f"held_{body}.md", text)
            print(text, flush=True)
            log(f"{body}: done in {result['seconds']:.0f} s")
        return
    folder = RESULTS / ("quick" if args.quick else "")
    for body in args.bodies:
        log(f"=== {body} ===")
        result = run_body(body, args, command)
        name = f"{body}_cap{args.per_episode}" if args.per_episode else body
        write_json(folder / f"{name}.json", result)
        text = markdown(result)
        atomic_write_text(folder / f"{name}.md", text)
        ablation = ablation_table(result)
        if ablation:
            atomic_write_text(
                folder / f"ablation_{name}.md",
                f"# Ablations: {body}\n\n- Command: `{command}`\n- Machine: "
                f"{result['machine']}\n- Date: {result['date']}\n\n" + "\n".join(ablation) + "\n",
            )
        print(text, flush=True)
        write_summary(folder)
        log(f"{body}: done in {result['seconds']:.0f} s")


if __name__ == "__main__":
    main()
