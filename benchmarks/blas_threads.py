"""The batched vector path with and without :func:`~jose_gym.dynamics.snapshot.one_blas_thread`.

A batched precoder pass (one state per sub-env) makes numpy call OpenBLAS's threaded
``sgemm``; with the other core busy its worker threads wait for each other, and the pass takes
milliseconds. The snapshot therefore runs batched passes on one BLAS thread. This script
measures that choice: ``make_jose_vector_env`` (frozen rank-15 model, default settings) against
a Gymnasium ``SyncVectorEnv`` of raw envs, in alternating rounds of the same process, once as
shipped and once with the limit replaced by a no-op (OpenBLAS's own thread count), and prints
the median per-round ratio to raw of each. Its figures depend on the load of the other core,
which it prints.

Usage:
    python benchmarks/blas_threads.py --task PenTwirl --num-envs 8 --rounds 8
"""

from __future__ import annotations

import argparse
import contextlib
import os
import time

import gymnasium as gym
import numpy as np
import torch

import jose_gym  # noqa: F401  (registers the ids)
import jose_gym.dynamics.snapshot as snapshot
from jose_gym.envs import raw_env_id
from jose_gym.wrappers.vector import make_jose_vector_env


def seconds_per_env_step(envs: gym.vector.VectorEnv, vector_steps: int) -> float:
    actions = [envs.action_space.sample() for _ in range(vector_steps)]
    start = time.perf_counter()
    for action in actions:
        envs.step(action)
    return (time.perf_counter() - start) / (vector_steps * envs.num_envs)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--task", default="PenTwirl")
    parser.add_argument("--num-envs", type=int, default=8)
    parser.add_argument("--rounds", type=int, default=8)
    parser.add_argument("--vector-steps", type=int, default=60, help="vector steps per round")
    args = parser.parse_args()
    torch.set_num_threads(1)
    raw_id = raw_env_id(args.task)
    raw = gym.make_vec(raw_id, num_envs=args.num_envs, vectorization_mode="sync")
    batched = make_jose_vector_env(  # a new frozen model, as before the shipped default
        raw_id, args.num_envs, pretrained=False, rank=15, learn=False, seed=0
    )
    for envs in (raw, batched):
        envs.reset(seed=0)
        envs.action_space.seed(0)
        seconds_per_env_step(envs, args.vector_steps)  # warm-up
    shipped = snapshot.one_blas_thread
    ratios = []
    try:
        for _ in range(args.rounds):
            baseline = seconds_per_env_step(raw, args.vector_steps)
            snapshot.one_blas_thread = shipped
            one = seconds_per_env_step(batched, args.vector_steps)
            snapshot.one_blas_thread = contextlib.nullcontext  # OpenBLAS's own threads
            default = seconds_per_env_step(batched, args.vector_steps)
            ratios.append((one / baseline, default / baseline))
    finally:
        snapshot.one_blas_thread = shipped
    r = np.array(ratios)
    print(
        f"# {args.task}, batched x{args.num_envs} frozen rank-15 vs raw x{args.num_envs}, "
        f"{args.rounds} rounds x {args.vector_steps} vector steps, {os.cpu_count()} cores, "
        f"load average {os.getloadavg()[0]:.1f} at the end"
    )
    for label, column in (("one BLAS thread (shipped)", 0), ("OpenBLAS's threads", 1)):
        values = r[:, column]
        print(
            f"{label:28s} {np.median(values):6.3f} x raw  ({values.min():.3f}..{values.max():.3f})"
        )


if __name__ == "__main__":
    main()
