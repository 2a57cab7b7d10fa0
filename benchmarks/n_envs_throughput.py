"""Training throughput of ``jose train --n-envs N``: env steps per second for N = 1, 2, 4.

Two agents, each trained as ``jose train`` trains them (:func:`jose_gym.experiments.factory.
make_vec_env` and :func:`~jose_gym.experiments.factory.build_agent`, Table I's settings):

- ``sac-latent``: SAC on the latent MyoHand id ``JoSE-<task>-v0`` over the task's shipped
  (frozen) manifold, with the default cadence for N envs: one vector step a round and N
  gradient steps, Table I's one gradient step per env step, so the gradient steps grow with N
  (``--sac-gradient-steps 1`` fixes them at one a round instead, Stable-Baselines3's default);
- ``josepi``: JoSEPi on the raw muscles ``JoSE-<task>-Muscles-v0`` (its dynamics model of the
  task's rank), with the same cadence as ``sac-latent``;
- ``ppo-raw``: PPO on the raw muscles ``JoSE-<task>-Muscles-v0`` (Stable-Baselines3's
  defaults: rollouts of 2048 steps per env).

For each agent and N, in one process one after the other (the workers of N > 1 started
first, and off-policy buffers filled past ``learning_starts``), the agent trains for about
``--seconds`` seconds; the script prints env steps per second and the ratio to N = 1. Every
worker runs one torch thread, the main process ``--threads``; N workers plus the main process
want N + 1 free cores, so on a small or busy machine the ratios say little: note the load.

Run: ``python benchmarks/n_envs_throughput.py --task PenTwirl --seconds 30``
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from datetime import date

import torch

from jose_gym.experiments.factory import build_agent, make_vec_env

CONFIGS = {"sac-latent": ("sac", True), "josepi": ("josepi", False), "ppo-raw": ("ppo", False)}


def _throughput(agent, seconds: float, chunk: int) -> float:
    """Env steps per second of ``agent.learn`` over about ``seconds`` (whole chunks)."""
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        before = agent.num_timesteps
        agent.learn(chunk, reset_num_timesteps=False)
        steps += agent.num_timesteps - before
    return steps / (time.perf_counter() - start)


def measure(config: str, task: str, n_envs: int, args: argparse.Namespace) -> tuple[float, int]:
    """Env steps per second of one agent on ``n_envs`` envs, and its gradient steps a round."""
    algo, latent = CONFIGS[config]
    task_id = f"JoSE-{task}-v0" if latent else f"JoSE-{task}-Muscles-v0"
    env = make_vec_env(
        task_id, algo, seed=0, n_envs=n_envs, manifold={"pretrained": True} if latent else None
    )
    try:
        if algo in ("sac", "josepi"):
            extra = {"learning_starts": args.learning_starts}
            if args.sac_gradient_steps is not None:
                extra["gradient_steps"] = args.sac_gradient_steps
            agent = build_agent(algo, env, seed=0, **extra)
            agent.learn(args.learning_starts + 4 * n_envs)  # fill the buffer, first updates
            chunk = 20 * n_envs
        else:
            agent = build_agent(algo, env, seed=0)
            chunk = agent.n_steps * n_envs  # one rollout and its update
        rounds = getattr(agent, "gradient_steps", 0)
        return _throughput(agent, args.seconds, chunk), rounds
    finally:
        env.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--task", default="PenTwirl", help="a MyoHand task with a manifold")
    parser.add_argument("--n-envs", type=int, nargs="+", default=[1, 2, 4])
    parser.add_argument("--configs", nargs="+", choices=list(CONFIGS), default=list(CONFIGS))
    parser.add_argument("--seconds", type=float, default=30.0, help="timed training, each")
    parser.add_argument("--learning-starts", type=int, default=512, help="SAC's random steps")
    parser.add_argument(
        "--sac-gradient-steps", type=int, default=None, help="default: N a round (Table I)"
    )
    parser.add_argument("--threads", type=int, default=1, help="torch threads, main process")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    print(
        f"# n_envs throughput on {args.task}, {date.today()}, "
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, load average "
        f"{os.getloadavg()[0]:.2f}, {args.threads} torch thread(s), ~{args.seconds:g} s each",
        flush=True,
    )
    print(f"{'config':12s} {'N':>3s} {'grad/round':>10s} {'env steps/s':>12s} {'vs N=1':>7s}")
    for config in args.configs:
        base = None
        for n_envs in args.n_envs:
            rate, rounds = measure(config, args.task, n_envs, args)
            base = rate if base is None else base
            print(
                f"{config:12s} {n_envs:3d} {rounds or '-':>10} {rate:12.1f} {rate / base:7.2f}",
                flush=True,
            )
    print(f"# load average at the end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
