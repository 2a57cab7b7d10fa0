"""CPU time per call of the acting basis pass against the same pass as of an earlier commit.

The pass is what a one-env JoSE wrapper runs at every step to get its basis: the precoder
snapshot at the current state, then the precoder guard (``LatentManifold.precoders`` with
``thompson="off"``; a full-rank model's top-``k`` basis needs no basis step). This checkout's
:class:`~jose_gym.dynamics.snapshot.PrecoderSnapshot` and
:class:`~jose_gym.manifold.guard.PrecoderGuard` run beside those of ``--baseline-commit``
(their modules read by ``git show`` and loaded under other names), on the same model: the
task's shipped checkpoint (``gymnasium.make("JoSE-<task>-v0")``).

The two are timed by CPU time per call, alternating call by call, warm over ``--states``
states of a seeded episode and inside the stepping loop (``pass_timing.py`` beside this
script), each setting printed with the medians, their ratio, the median of the per-state
ratios and the largest difference between the two bases.

Run (issue 20): ``nice -n 15 python benchmarks/acting_basis_cpu_time.py --baseline-commit
7700599``; the wrapper's cost against a raw step on a quiet machine is
``benchmarks/wrapper_overhead.py``'s to measure.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from collections.abc import Callable

import gymnasium as gym
import torch

import jose_gym  # noqa: F401  (registers the ids)
from jose_gym import JoSEActionWrapper
from jose_gym.envs import latent_env_id
from jose_gym.wrappers import find_jose_wrapper

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from pass_timing import compare_passes  # the helpers beside this script
from source_as_of import module_as_of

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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--task", default="PenTwirl")
    parser.add_argument("--baseline-commit", required=True, metavar="REF")
    parser.add_argument("--states", type=int, default=400)
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    torch.set_num_threads(1)
    env = gym.make(latent_env_id(args.task))  # the shipped checkpoint, frozen, thompson off
    wrapper = find_jose_wrapper(env)
    if not wrapper.manifold.online.snapshot.orthonormal:
        parser.error(f"{args.task}'s shipped model is low rank: no top-k basis pass to time")
    folder = tempfile.TemporaryDirectory()
    runs = passes(wrapper, args.baseline_commit, folder.name)
    print(
        f"# acting basis pass on {args.task} ({latent_env_id(args.task)}, shipped model), "
        f"this checkout against {args.baseline_commit}; CPU time per call "
        f"(time.thread_time_ns), load average {os.getloadavg()[0]:.1f} at the start"
    )
    compare_passes(runs, env, wrapper, args.states, args.rounds)
    print(f"# load average {os.getloadavg()[0]:.1f} at the end")


if __name__ == "__main__":
    main()
