"""Per-step cost of the JoSE latent action relative to the raw env, measured in the same run.

Issue 9's three targets, printed at the end against what was measured:

- one env, frozen: at most +10 % of a raw step (``gymnasium.make(latent_id, pretrained=True)``,
  the shipped manifold; and a rank-15 model with ``learn=False``);
- the batched vector path (:func:`jose_gym.wrappers.vector.make_jose_vector_env`, one precoder
  pass for all sub-envs) with ``--num-envs`` envs (default 8), frozen: at most +5 % per env
  step against a Gymnasium ``SyncVectorEnv`` of raw envs;
- online learning at the default cadence (10 updates at batch 256 every 500 env steps): at
  most +30 % over the same wrapper frozen.

The same one-env and batched frozen variants also run with the approximate, opt-in held
precoder (``precoder_every=N`` for each ``--precoder-every`` N, default 4 and 8: ``theta(s)``
computed every N steps and held in between), printed against the same targets and labelled
"approximate (opt-in)"; its fidelity is measured by
``benchmarks/manifold_physics.py --precoder-every``.

Every variant steps with random actions (latent ones for the wrappers) and resets at episode
ends. Rounds alternate between the variants, and each ratio is taken within a round (variant
time over the raw time of the same round), so that load from other processes hits both sides
of a ratio alike; the script prints the median over rounds of each ratio with its range.
``--steps`` should be a multiple of 500 so that every online round holds the same number of
training rounds.

Usage:
    python benchmarks/wrapper_overhead.py --task PenTwirl --steps 1000 --rounds 7
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time
from collections.abc import Callable
from datetime import datetime, timezone

import gymnasium as gym
import numpy as np
import torch

import jose_gym  # noqa: F401  (registers the ids)
from jose_gym.envs import latent_env_id, raw_env_id
from jose_gym.wrappers.vector import make_jose_vector_env

Runner = Callable[[int], float]  # steps -> seconds per env step


def single(env_id: str, **kwargs) -> Runner:
    env = gym.make(env_id, **kwargs)
    env.reset(seed=0)
    env.action_space.seed(0)

    def run(steps: int) -> float:
        actions = [env.action_space.sample() for _ in range(steps)]
        start = time.perf_counter()
        for action in actions:
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                env.reset()
        return (time.perf_counter() - start) / steps

    return run


def vector(env_id: str, num_envs: int, batched: bool, **kwargs) -> Runner:
    if batched:
        envs = make_jose_vector_env(env_id, num_envs, **kwargs)
    else:
        envs = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="sync", **kwargs)
    envs.reset(seed=0)
    envs.action_space.seed(0)

    def run(steps: int) -> float:
        actions = [envs.action_space.sample() for _ in range(max(1, steps // num_envs))]
        start = time.perf_counter()
        for action in actions:
            envs.step(action)  # next-step autoreset
        return (time.perf_counter() - start) / (len(actions) * num_envs)

    return run


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--task", default="PenTwirl")
    parser.add_argument("--steps", type=int, default=1000, help="env steps per variant and round")
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--num-envs", type=int, default=8)
    parser.add_argument("--threads", type=int, default=1, help="torch threads (online training)")
    parser.add_argument(
        "--precoder-every",
        type=int,
        nargs="*",
        default=[4, 8],
        help="held-precoder rows (approximate, opt-in) for these N; none: no such rows",
    )
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    raw, latent, n = raw_env_id(args.task), latent_env_id(args.task), args.num_envs
    model = {"pretrained": False, "rank": 15, "learn": False, "seed": 0}  # new rank-15, frozen
    variants: dict[str, tuple[str, Runner]] = {
        "raw": ("raw", single(raw)),
        "frozen, pretrained": ("raw", single(latent, pretrained=True)),
        "frozen, rank-15 model": ("raw", single(latent, **model)),
        "frozen, rank-15, rows, thompson off": (
            "raw",
            single(latent, **model, basis="rows", thompson="off"),
        ),
        "online, rank-15 (default cadence)": (
            "raw",
            single(latent, pretrained=False, rank=15, seed=0),
        ),
        f"raw x{n} (sync vector)": (f"raw x{n} (sync vector)", vector(raw, n, False)),
        f"batched x{n}, frozen, pretrained": (
            f"raw x{n} (sync vector)",
            vector(latent, n, True, pretrained=True),
        ),
        f"batched x{n}, frozen, rank-15 model": (
            f"raw x{n} (sync vector)",
            vector(raw, n, True, **model),
        ),
        f"batched x{n}, online, rank-15": (
            f"raw x{n} (sync vector)",
            vector(raw, n, True, pretrained=False, rank=15, seed=0),
        ),
    }
    held: list[tuple[str, str, float]] = []  # (variant, baseline, target) of the held rows
    for every in args.precoder_every:
        tag = f", precoder_every {every}"
        rows = {
            f"frozen, pretrained{tag}": (
                "raw",
                single(latent, pretrained=True, precoder_every=every),
                0.10,
            ),
            f"frozen, rank-15 model{tag}": (
                "raw",
                single(latent, **model, precoder_every=every),
                0.10,
            ),
            f"batched x{n}, frozen, pretrained{tag}": (
                f"raw x{n} (sync vector)",
                vector(latent, n, True, pretrained=True, precoder_every=every),
                0.05,
            ),
            f"batched x{n}, frozen, rank-15{tag}": (
                f"raw x{n} (sync vector)",
                vector(raw, n, True, **model, precoder_every=every),
                0.05,
            ),
        }
        for name, (baseline, run, target) in rows.items():
            variants[name] = (baseline, run)
            held.append((name, baseline, target))
    for _, run in variants.values():  # warm-up; fills the online models past learning_starts
        run(1200)
    times: dict[str, list[float]] = {name: [] for name in variants}
    for _ in range(args.rounds):
        for name, (_, run) in variants.items():
            times[name].append(run(args.steps))

    def ratios(name: str, baseline: str) -> np.ndarray:
        return np.array(times[name]) / np.array(times[baseline])

    stamp = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    print(
        f"# wrapper overhead on {args.task}, {stamp}, {platform.machine()} "
        f"({os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} at the end), "
        f"torch {torch.__version__} on {torch.get_num_threads()} thread(s), "
        f"numpy {np.__version__}, {args.rounds} rounds x {args.steps} env steps"
    )
    width = max(40, *(len(name) for name in variants))
    print(f"{'variant':{width}s} {'us/env step':>11s} {'vs raw':>7s}  (per-round ratios: min..max)")
    first_held = held[0][0] if held else None
    for name, (baseline, _) in variants.items():
        if name == first_held:
            print("approximate (opt-in): the held precoder, theta(s) every N steps")
        r = ratios(name, baseline)
        print(
            f"{name:{width}s} {statistics.median(times[name]) * 1e6:11.1f} "
            f"{np.median(r):7.3f}  ({r.min():.3f}..{r.max():.3f})"
        )
    online = ratios("online, rank-15 (default cadence)", "frozen, rank-15 model")
    batched_online = ratios(
        f"batched x{n}, online, rank-15", f"batched x{n}, frozen, rank-15 model"
    )
    checks = [
        ("one env, frozen, pretrained", ratios("frozen, pretrained", "raw"), 0.10),
        ("one env, frozen, rank-15 model", ratios("frozen, rank-15 model", "raw"), 0.10),
        (
            f"batched x{n}, frozen, pretrained",
            ratios(f"batched x{n}, frozen, pretrained", f"raw x{n} (sync vector)"),
            0.05,
        ),
        (
            f"batched x{n}, frozen, rank-15 model",
            ratios(f"batched x{n}, frozen, rank-15 model", f"raw x{n} (sync vector)"),
            0.05,
        ),
        ("online over frozen, one env", online, 0.30),
        (f"online over frozen, batched x{n}", batched_online, 0.30),
    ]
    print_checks("target check (median over rounds):", checks)
    if held:
        print_checks(
            "target check, approximate (opt-in): the held precoder (median over rounds):",
            [(name, ratios(name, baseline), target) for name, baseline, target in held],
        )


def print_checks(title: str, checks: list[tuple[str, np.ndarray, float]]) -> None:
    """Each ``(label, per-round ratios, target)``: the median overhead against its target."""
    print(f"\n{title}")
    width = max(38, *(len(label) for label, _, _ in checks))
    for label, r, target in checks:
        over = np.median(r) - 1.0
        verdict = "met" if over <= target else "NOT met"
        print(
            f"  {label:{width}s} {100 * over:+7.1f} %  (target <= +{100 * target:.0f} %): {verdict}"
        )


if __name__ == "__main__":
    main()
