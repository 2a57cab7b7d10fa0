"""CPU time per call of the acting basis pass against the same pass as of an earlier commit.

The pass is what a one-env JoSE wrapper runs at every step to get its basis: the precoder
snapshot at the current state, then the precoder guard (``LatentManifold.precoders`` with
``thompson="off"``; a full-rank model's top-``k`` basis needs no basis step). This checkout's
:class:`~jose_gym.dynamics.snapshot.PrecoderSnapshot` and
:class:`~jose_gym.manifold.guard.PrecoderGuard` run beside those of ``--baseline-commit``
(their modules read by ``git show`` and loaded under other names), on the same model: the
task's shipped checkpoint (``gymnasium.make("JoSE-<task>-v0")``).

Each call is timed by the calling thread's CPU time (``time.thread_time_ns``), so that a
machine shared with other jobs (a preempted call's wait is not counted) still compares the
work of the two passes, and the two alternate call by call, in alternating order. Two
settings, each printed with the medians, their ratio, the median of the per-state ratios and
the largest difference between the two bases:

- ``warm``: ``--states`` states of a seeded episode, each pass ``--rounds`` times over them;
- ``in the loop``: the same episode stepped again, both passes timed after every env step,
  where MuJoCo's step has left the caches cold (as in a training loop).

Run (issue 20): ``nice -n 15 python benchmarks/acting_basis_cpu_time.py --baseline-commit
7700599``; the wrapper's cost against a raw step on a quiet machine is
``benchmarks/wrapper_overhead.py``'s to measure.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from collections.abc import Callable

import gymnasium as gym
import numpy as np
import torch

import jose_gym  # noqa: F401  (registers the ids)
from jose_gym import JoSEActionWrapper
from jose_gym.envs import latent_env_id

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from source_as_of import module_as_of  # the helper beside this script

MODULES = {"snapshot": "jose_gym/dynamics/snapshot.py", "guard": "jose_gym/manifold/guard.py"}


def passes(wrapper: JoSEActionWrapper, ref: str, folder: str) -> dict[str, Callable]:
    """``{"baseline": pass, "this checkout": pass}``, each ``state (state_dim,) -> (m, k)``."""
    manifold = wrapper.manifold
    model, rank = manifold.dynamics, manifold.online.manifold_rank
    built = {}
    for name, snapshot_module, guard_module in (
        (
            "baseline",
            module_as_of(ref, MODULES["snapshot"], folder, "_baseline_snapshot"),
            module_as_of(ref, MODULES["guard"], folder, "_baseline_guard"),
        ),
        (
            "this checkout",
            sys.modules[type(manifold.online.snapshot).__module__],
            sys.modules[type(manifold.guard).__module__],
        ),
    ):
        snapshot = snapshot_module.PrecoderSnapshot.from_model(model, rank)
        guard = guard_module.PrecoderGuard(
            1, action_dim=snapshot.action_dim, latent_dim=snapshot.latent_dim, seed=0
        )
        built[name] = lambda state, s=snapshot, g=guard: g(s(state[None]))[0]
    return built


def timed(run: Callable, state: np.ndarray) -> tuple[int, np.ndarray]:
    start = time.thread_time_ns()
    basis = run(state)
    return time.thread_time_ns() - start, basis


def report(label: str, times: dict[str, list[int]], worst: float) -> None:
    old, new = (np.asarray(times[name]) / 1e3 for name in ("baseline", "this checkout"))
    print(
        f"{label:12s} {len(old):6d} calls  baseline {np.median(old):7.1f} us  "
        f"this checkout {np.median(new):7.1f} us  ratio of medians "
        f"{np.median(new) / np.median(old):.3f}  median per-state ratio "
        f"{np.median(new / old):.3f}  max |basis difference| {worst:.1e}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--task", default="PenTwirl")
    parser.add_argument("--baseline-commit", required=True, metavar="REF")
    parser.add_argument("--states", type=int, default=400)
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    torch.set_num_threads(1)
    env = gym.make(latent_env_id(args.task))  # the shipped checkpoint, frozen, thompson off
    wrapper = env
    while not isinstance(wrapper, JoSEActionWrapper):
        wrapper = wrapper.env
    if not wrapper.manifold.online.snapshot.orthonormal:
        parser.error(f"{args.task}'s shipped model is low rank: no top-k basis pass to time")
    folder = tempfile.TemporaryDirectory()
    runs = passes(wrapper, args.baseline_commit, folder.name)
    order = list(runs)

    def episode(visit: Callable[[np.ndarray], None]) -> None:
        env.reset(seed=0)
        env.action_space.seed(0)
        for _ in range(args.states):
            visit(wrapper._reader.state())
            _, _, terminated, truncated, _ = env.step(env.action_space.sample())
            if terminated or truncated:
                env.reset()

    def both(state: np.ndarray, times: dict[str, list[int]], flip: bool) -> float:
        bases = {}
        for name in reversed(order) if flip else order:
            spent, bases[name] = timed(runs[name], state)
            times[name].append(spent)
        return float(np.abs(bases["baseline"] - bases["this checkout"]).max())

    states: list[np.ndarray] = []
    episode(lambda state: states.append(state.copy()))
    print(
        f"# acting basis pass on {args.task} ({latent_env_id(args.task)}, shipped model), "
        f"this checkout against {args.baseline_commit}; CPU time per call "
        f"(time.thread_time_ns), load average {os.getloadavg()[0]:.1f} at the start"
    )
    for state in states[:20]:  # warm-up
        both(state, {name: [] for name in order}, False)
    times = {name: [] for name in order}
    worst = 0.0
    for round_ in range(args.rounds):
        for i, state in enumerate(states):
            worst = max(worst, both(state, times, (i + round_) % 2 == 1))
    report("warm", times, worst)
    times = {name: [] for name in order}
    worst_loop = [0.0]
    flips = iter(range(10**9))

    def in_loop(state: np.ndarray) -> None:
        worst_loop[0] = max(worst_loop[0], both(state, times, next(flips) % 2 == 1))

    for _ in range(args.rounds):
        episode(in_loop)
    report("in the loop", times, worst_loop[0])
    print(f"# load average {os.getloadavg()[0]:.1f} at the end")


if __name__ == "__main__":
    main()
