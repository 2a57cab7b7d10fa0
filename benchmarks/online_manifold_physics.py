"""The wrapper's online manifold on the simulator as it learns: distance and reach, 0-300k steps.

Issue 19 §4: how near the simulator is the manifold a latent env learns online, after 1k, 10k,
100k and 300k env steps, learned from scratch (``pretrained=False``) and fine-tuned from the
shipped model (``pretrained=True``), under random latents? For each start one env
``gymnasium.make(TASK, pretrained=..., learn=True, thompson="off", seed=SEED)`` is stepped
with uniform random latents at the default online cadence (10 updates of batch 256 every 500
transitions), and at each step of ``--at`` its manifold, as it stands, is scored by
:func:`jose_gym.check.check_manifold` on the raw twin: the normalised chordal distance to the
simulator's per-state input matrix (0 the oracle, about 0.8 a random subspace) and the reach
through the wrapper's map (0 a random subspace, 1 the per-state oracle), with the best static
subspace, a random one and the manifold frozen at another state beside it. The same held-out
states (pink play, seeds 1000 + episode) at every step, so the rows are paired.

Under a learning agent the manifold of a ``jose train --learn-manifold`` run is checked by
``jose check --run RUN`` (the run's latest checkpoint) with the same measures.

``--task JoSE-ReafKeyTurnFixed-v0`` measures a body unlike the one the shipped model was
fitted on: KeyTurnFixed after MyoSuite's tendon transfer, on the healthy KeyTurn manifold.

Each check is written to ``--out/<start>/step_<n>.json`` as it finishes (with
``--keep-models`` the model to ``step_<n>.pt`` too), and ``--out/summary.md`` is rewritten
after every one: a killed run keeps what it measured. A start whose checks all exist is
skipped; one that was cut short is run again from step 0 (the online state is not saved
mid-way).

Run (about 30 minutes a start on a loaded 2-core machine at the defaults):

    python benchmarks/online_manifold_physics.py --starts scratch shipped
    python benchmarks/online_manifold_physics.py --task JoSE-ReafKeyTurnFixed-v0 \
        --starts shipped --out benchmarks/results/online_manifold_reafferentation
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shlex
import sys
import time
from collections.abc import Iterator
from datetime import datetime, timezone
from pathlib import Path

import gymnasium as gym
import torch

import jose_gym  # noqa: F401  (registers the ids)
from jose_gym.atomic import atomic_write_text
from jose_gym.check import check_manifold
from jose_gym.envs.registration import resolve_task
from jose_gym.wrappers import find_jose_wrapper

STARTS = {"scratch": False, "shipped": True}
"""Start name -> the latent env's ``pretrained`` setting."""
ROWS = ("manifold", "other", "static", "random")
"""The check's rows in the table: the manifold, it frozen at another state, the best static
subspace and a random one."""


def measure_start(start: str, args: argparse.Namespace, folder: Path) -> Iterator[dict]:
    """Step one online env to the last of ``--at``, checking its manifold at each; yields
    each check's row as it is written."""
    env = gym.make(args.task, pretrained=STARTS[start], learn=True, thompson="off", seed=args.seed)
    wrapper = find_jose_wrapper(env)
    raw = gym.make(resolve_task(args.task))  # the latent id's raw twin
    env.reset(seed=args.seed)
    env.action_space.seed(args.seed)
    steps, started = 0, time.perf_counter()
    try:
        for at in sorted(set(args.at)):
            while steps < at:
                _, _, terminated, truncated, _ = env.step(env.action_space.sample())
                steps += 1
                if terminated or truncated:
                    env.reset()
            stepped = time.perf_counter() - started
            check = check_manifold(
                raw,
                wrapper,
                states=args.states,
                ls_samples=args.ls_samples,
                reach_samples=args.reach_samples,
                seed=args.check_seed,
                label=f"{args.task}, online from {start}, step {at}",
            )
            diagnostics = wrapper.diagnostics()
            row = {
                "start": start,
                "step": at,
                "summary": check.summary(),
                "versus_static": check.versus_static(),
                "updates": diagnostics["updates"],
                "model_loss": diagnostics["model_loss"],
                "transitions": diagnostics["transitions"],
                "seconds_stepping": stepped,
            }
            if args.keep_models:
                wrapper.save_dynamics(folder / f"step_{at}.pt")
            atomic_write_text(folder / f"step_{at}.json", json.dumps(row, indent=1) + "\n")
            figures = row["summary"]["manifold"]
            print(
                f"{start:8s} step {at:7d}: distance {figures['distance'][0]:.3f} reach "
                f"{figures['reach_normalised'][0]:.2f} (updates {row['updates']})",
                flush=True,
            )
            yield row
    finally:
        env.close()
        raw.close()


def _cell(pair: list[float] | tuple[float, float]) -> str:
    mean, sem = pair
    return f"{mean:.3f} ± {sem:.3f}"


def write_summary(out: Path, rows: list[dict], header: str) -> Path:
    lines = [header, ""]
    lines.append(
        "| start | env steps | model updates | distance: manifold | frozen at another state "
        "| best static | random | reach (0 random, 1 oracle): manifold | frozen | best static "
        "| manifold − static reach |"
    )
    lines.append("|---|---:|---:|---|---|---|---|---|---|---|---|")
    for row in sorted(rows, key=lambda r: (r["start"], r["step"])):
        s = row["summary"]
        lines.append(
            f"| {row['start']} | {row['step']:,} | {row['updates']} | "
            + " | ".join(_cell(s[name]["distance"]) for name in ROWS)
            + " | "
            + " | ".join(_cell(s[name]["reach_normalised"]) for name in ROWS[:3])
            + f" | {_cell(row['versus_static']['reach_normalised'])} |"
        )
    return atomic_write_text(out / "summary.md", "\n".join(lines) + "\n")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--task", default="JoSE-KeyTurnFixed-v0", help="a latent id")
    parser.add_argument("--starts", nargs="+", choices=list(STARTS), default=list(STARTS))
    parser.add_argument("--at", type=int, nargs="+", default=[0, 1000, 10_000, 100_000, 300_000])
    parser.add_argument("--states", type=int, default=16, help="held-out check states")
    parser.add_argument("--ls-samples", type=int, default=1000)
    parser.add_argument("--reach-samples", type=int, default=192)
    parser.add_argument("--seed", type=int, default=0, help="env, latents and model seed")
    parser.add_argument("--check-seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/online_manifold"))
    parser.add_argument(
        "--keep-models", action="store_true", help="also save each model (step_<n>.pt)"
    )
    args = parser.parse_args()
    if min(args.at) < 0:
        parser.error("--at: env steps are >= 0")
    torch.set_num_threads(1)
    header = (
        f"# The online manifold on the simulator: {args.task}\n\n"
        f"- command: `{shlex.join([sys.executable.rsplit('/', 1)[-1], *sys.argv])}`\n"
        f"- machine: {platform.platform()}, {os.cpu_count()} CPUs; started "
        f"{datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC, load average "
        f"{os.getloadavg()[0]:.1f}\n"
        f"- check: {args.states} held-out states, {args.ls_samples} commands a least-squares "
        f"fit, {args.reach_samples} latents a reach; mean ± s.e.m. over states"
    )
    rows: list[dict] = []
    for start in STARTS:  # rows already measured, of every start, for the summary
        folder = args.out / start
        for at in args.at:
            path = folder / f"step_{at}.json"
            if path.is_file():
                rows.append(json.loads(path.read_text()))
    for start in args.starts:
        folder = args.out / start
        if all((folder / f"step_{at}.json").is_file() for at in args.at):
            print(f"{start}: every check exists in {folder}, skipped")
            continue
        folder.mkdir(parents=True, exist_ok=True)
        rows = [row for row in rows if row["start"] != start]  # cut short: measured again
        for row in measure_start(start, args, folder):
            rows.append(row)
            write_summary(args.out, rows, header)
    print(write_summary(args.out, rows, header).read_text())


if __name__ == "__main__":
    main()
