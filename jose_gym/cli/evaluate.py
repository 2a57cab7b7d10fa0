"""``jose eval``: fraction solved of a run's deterministic policy, mean ± s.e.m. over episodes."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

import torch

from jose_gym.cli._common import UsageError, positive_int, thread_count
from jose_gym.experiments.evaluation import evaluate
from jose_gym.experiments.online_manifold import manifold_record
from jose_gym.experiments.plan import EVALUATION_SEED_OFFSET
from jose_gym.experiments.run import RunError, load_trained

__all__ = ["add_parser", "run"]


def add_parser(commands: argparse._SubParsersAction) -> None:
    """Add ``jose eval`` to the ``jose`` subcommands."""
    parser = commands.add_parser(
        "eval",
        help="evaluate a run: fraction solved (solved steps / episode length), return",
        description=(
            "Load the latest checkpoint of RUN and run whole episodes with its deterministic "
            "policy (latent mean, dropout-free manifold for JoSEPi; a manifold fine-tuned "
            "online as it stood at the checkpoint, frozen); print the fraction solved "
            "(solved steps / maximum episode length) and the return, mean ± s.e.m."
        ),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("run_dir", metavar="RUN", type=Path, help="a jose train run directory")
    parser.add_argument("--episodes", type=positive_int, default=20)
    parser.add_argument(
        "--seed", type=int, default=None, help="episode seed (default: the run's evaluation seed)"
    )
    parser.add_argument("--device", default="auto")
    parser.add_argument("--threads", type=thread_count, default=1)
    parser.set_defaults(run=run)


def run(args: argparse.Namespace, argv: Sequence[str]) -> int:
    """Run ``jose eval``; returns the exit code."""
    torch.set_num_threads(args.threads)
    try:
        agent, spec, env = load_trained(args.run_dir, device=args.device)
    except RunError as error:
        raise UsageError(str(error)) from error
    seed = spec.seed + EVALUATION_SEED_OFFSET if args.seed is None else args.seed
    try:
        result = evaluate(agent, env, args.episodes, seed=seed)
    finally:
        env.close()
    print(
        f"{spec.label} on {spec.env_id} (seed {spec.seed}) after {agent.num_timesteps} steps: "
        f"{result}"
    )
    record = manifold_record(spec.env_id, spec.manifold)
    if record is not None and record["learning"] == "online":
        print(f"manifold: {record['summary']}, as it stood at step {agent.num_timesteps}, frozen")
    return 0
