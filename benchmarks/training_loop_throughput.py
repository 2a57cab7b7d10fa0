"""Env steps per second in a real training loop: a latent JoSE id against its raw twin.

The figure a user feels: unmodified Stable-Baselines3 agents train on the latent id
``JoSE-<task>-v0`` with ``pretrained=True`` (the frozen shipped manifold) and on its raw twin
``JoSE-<task>-Muscles-v0``, and the script reports env steps per second of each, policy
inference, rollout or replay bookkeeping and gradient updates included, and their ratio
latent / raw. Every combination of these runs (flags pick a subset; default all):

- tasks (``--tasks``): ``PenTwirl`` and ``KeyTurn`` (any task with a shipped manifold works,
  e.g. ``MuscleFinger`` for a quick look);
- algorithms (``--algos``): ``ppo``, SB3's ``PPO`` with its defaults (``MlpPolicy``,
  ``n_steps`` 2048 per env unless ``--ppo-n-steps`` sets it, batch 64, 10 epochs); ``sac``,
  SB3's ``SAC`` with one gradient update per 4 env steps (one env: ``train_freq=4,
  gradient_steps=1``; N envs step together, so ``train_freq=4/N`` vector steps for N <= 4
  and ``gradient_steps=N/4`` for N >= 4, the same updates per env step), ``net_arch`` [256,
  256], batch 256, ``learning_starts`` 1000 (``--learning-starts``), its other defaults;
- env layouts (``--layouts``): ``single``, one env in a ``DummyVecEnv``; ``subproc``,
  ``--n-envs`` envs (default 4) in SB3's ``SubprocVecEnv``, its workers started by the
  ``forkserver`` (``spawn`` where there is none) as ``jose train --n-envs`` starts them
  (:mod:`jose_gym.experiments.parallel`), each on one torch thread; ``batched``, the batched
  vector path :func:`jose_gym.wrappers.vector.make_jose_vector_env` ``(latent_id, N,
  pretrained=True)`` (one precoder pass for all ``--num-envs`` N sub-envs, default 8) against a
  Gymnasium ``SyncVectorEnv`` of N raw envs, both through
  :class:`jose_gym.wrappers.sb3_vec_env.SB3VecEnv` (next-step autoreset both, so that both
  take its same masked-reset path).

No ``Monitor`` or normalisation wrapper on either side. Each (task, algorithm, layout) builds a
latent and a raw model once (seed 0) and warms both up: a first ``learn`` of one PPO rollout
and its update, or SAC's ``learning_starts`` and one round's steps past it (with their
updates), so that every timed SAC round includes updates. Then ``--rounds`` rounds (default
5) alternate the two, the first of the pair swapped every round. A round is
``model.learn(steps, reset_num_timesteps=False)``, continuing the same model, timed with
``time.perf_counter``; its rate is the env steps it took (``num_timesteps`` before and after)
over its seconds. A round's ``steps`` (``--steps``) default to one PPO rollout (``n_steps`` x
envs: one rollout and one update a round) and 1000 env steps for SAC.

Why interleaved: the two sides of a ratio run in the same process and alternate round by
round, so that the load of the machine, which drifts over minutes, weighs on both alike; the
script prints every round, then per setting the median of each side, the ratio of the medians
and the median and range of the per-round ratios (each round's pair ran back to back), with the
machine (platform, CPU count, load average at the start and the end), the torch version and
threads, the date and the exact command. ``--out FILE`` appends that table as markdown.

The README will quote this script's figure, measured on a quiet machine; numbers from a
loaded one mean little. ``--threads`` sets torch's threads in this process (default 1).

Run: ``python benchmarks/training_loop_throughput.py`` (all settings: tens of minutes), a part
of it with e.g. ``--tasks PenTwirl --algos sac --layouts single batched``, or a smoke test
with ``--quick`` (tiny sizes, under 2 minutes).
"""

from __future__ import annotations

import argparse
import functools
import importlib
import json
import multiprocessing
import os
import platform
import shlex
import statistics
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import gymnasium as gym
import stable_baselines3
import torch
from gymnasium.vector import SyncVectorEnv
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv

import jose_gym  # noqa: F401  (registers the ids)
from jose_gym.envs import latent_env_id, raw_env_id
from jose_gym.experiments.parallel import PRELOAD
from jose_gym.wrappers.sb3_vec_env import SB3VecEnv
from jose_gym.wrappers.vector import make_jose_vector_env

TASKS = ("PenTwirl", "KeyTurn")
ALGOS = ("ppo", "sac")
LAYOUTS = ("single", "subproc", "batched")
VARIANTS = ("latent", "raw")
SAC_STEPS = 1000
"""Default env steps of a SAC round."""


@dataclass
class Setting:
    """One (task, algorithm, layout) and the rates of its latent and raw models, per round."""

    task: str
    algo: str
    layout: str
    n_envs: int
    device: str = ""
    steps: list[int] = field(default_factory=list)  # env steps of each latent round
    rates: dict[str, list[float]] = field(default_factory=lambda: {v: [] for v in VARIANTS})

    @property
    def name(self) -> str:
        return f"{self.task} {self.algo} {self.layout} x{self.n_envs}"

    def median(self, variant: str) -> float:
        return statistics.median(self.rates[variant])

    def ratio(self) -> float:
        """Latent / raw, of the medians."""
        return self.median("latent") / self.median("raw")

    def round_ratios(self) -> list[float]:
        return [a / b for a, b in zip(self.rates["latent"], self.rates["raw"], strict=True)]


def sac_cadence(n_envs: int) -> tuple[int, int]:
    """``(train_freq, gradient_steps)`` that give SAC one update per 4 env steps.

    ``train_freq`` counts steps of the vector env, each one env step of every sub-env.

    Raises:
        ValueError: If ``n_envs`` neither divides 4 nor is a multiple of it.
    """
    if 4 % n_envs == 0:
        return 4 // n_envs, 1
    if n_envs % 4 == 0:
        return 1, n_envs // 4
    raise ValueError(f"one SAC update per 4 env steps needs 1, 2 or 4k envs, not {n_envs}")


def _worker_env(env_id: str, kwargs: dict[str, Any]) -> gym.Env:
    """A ``SubprocVecEnv`` worker's env, on one torch thread (the workers share the cores)."""
    importlib.import_module("jose_gym")  # registers the ids, also in a spawned worker
    torch.set_num_threads(1)
    return gym.make(env_id, **kwargs)


def _start_method() -> str:
    """The start method of ``jose train --n-envs`` (:mod:`jose_gym.experiments.parallel`):
    safe with torch's threads in this process, where ``fork`` can hang the workers."""
    if "forkserver" in multiprocessing.get_all_start_methods():
        multiprocessing.get_context("forkserver").set_forkserver_preload(list(PRELOAD))
        return "forkserver"
    return "spawn"


def make_envs(
    task: str, variant: str, layout: str, n_envs: int, latent_options: dict[str, Any] | None = None
) -> VecEnv:
    """The SB3 ``VecEnv`` of one side of a setting (module docs); ``latent_options``: more
    keyword arguments of the latent side (``--latent-option``)."""
    latent = variant == "latent"
    env_id = latent_env_id(task) if latent else raw_env_id(task)
    kwargs = {"pretrained": True, **(latent_options or {})} if latent else {}
    if layout == "single":
        return DummyVecEnv([functools.partial(gym.make, env_id, **kwargs)])
    if layout == "subproc":
        fns = [functools.partial(_worker_env, env_id, kwargs) for _ in range(n_envs)]
        return SubprocVecEnv(fns, start_method=_start_method())
    if layout == "batched":
        if latent:
            return SB3VecEnv(make_jose_vector_env(env_id, n_envs, **kwargs))
        return SB3VecEnv(SyncVectorEnv([functools.partial(gym.make, env_id)] * n_envs))
    raise ValueError(f"unknown layout {layout!r}; one of {LAYOUTS}")


def build_model(algo: str, envs: VecEnv, args: argparse.Namespace) -> BaseAlgorithm:
    """Stable-Baselines3's PPO or SAC on ``envs`` with the settings of the module docs."""
    if algo == "ppo":
        return PPO("MlpPolicy", envs, n_steps=args.ppo_n_steps, seed=0)
    if algo == "sac":
        train_freq, gradient_steps = sac_cadence(envs.num_envs)
        return SAC(
            "MlpPolicy",
            envs,
            train_freq=train_freq,
            gradient_steps=gradient_steps,
            batch_size=256,
            learning_starts=args.learning_starts,
            policy_kwargs={"net_arch": [256, 256]},
            seed=0,
        )
    raise ValueError(f"unknown algorithm {algo!r}; one of {ALGOS}")


def warm_up(model: BaseAlgorithm, algo: str, steps: int) -> None:
    """One PPO rollout and its update; SAC's ``learning_starts``, then one round of ``steps``
    with its updates."""
    if algo == "ppo":
        model.learn(model.n_steps * model.get_env().num_envs)
    else:
        model.learn(model.learning_starts + steps)
        assert model._n_updates > 0, "SAC's warm-up made no update"


def timed_round(model: BaseAlgorithm, steps: int) -> tuple[int, float]:
    """``(env steps, env steps/s)`` of ``model.learn(steps)``, continuing the model."""
    before = model.num_timesteps
    start = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    seconds = time.perf_counter() - start
    taken = model.num_timesteps - before
    return taken, taken / seconds


def round_steps(algo: str, n_envs: int, args: argparse.Namespace) -> int:
    if args.steps is not None:
        return args.steps
    return args.ppo_n_steps * n_envs if algo == "ppo" else args.sac_steps


def run_setting(setting: Setting, args: argparse.Namespace) -> Setting:
    """Build, warm up and time the latent and raw models of ``setting``, round by round."""
    models: dict[str, BaseAlgorithm] = {}
    steps = round_steps(setting.algo, setting.n_envs, args)
    try:
        for variant in VARIANTS:
            envs = make_envs(
                setting.task, variant, setting.layout, setting.n_envs, args.latent_options
            )
            models[variant] = build_model(setting.algo, envs, args)
            setting.device = str(models[variant].device)
            warm_up(models[variant], setting.algo, steps)
        for index in range(args.rounds):
            order = VARIANTS if index % 2 == 0 else VARIANTS[::-1]
            for variant in order:
                taken, rate = timed_round(models[variant], steps)
                setting.rates[variant].append(rate)
                if variant == "latent":
                    setting.steps.append(taken)
            latent, raw = (setting.rates[v][-1] for v in VARIANTS)
            print(
                f"round {index + 1}/{args.rounds} {setting.name}: latent {latent:8.1f}, "
                f"raw {raw:8.1f} env steps/s, latent/raw {latent / raw:.3f} "
                f"({setting.steps[-1]} env steps)",
                flush=True,
            )
    finally:
        for model in models.values():
            model.get_env().close()
    return setting


def _load() -> str:
    one, five, fifteen = os.getloadavg()
    return f"{one:.2f} / {five:.2f} / {fifteen:.2f}"


def _command(argv: Sequence[str] | None) -> str:
    if argv is None:
        return shlex.join(sys.orig_argv)
    return shlex.join(["python", "benchmarks/training_loop_throughput.py", *argv])


def report(
    settings: list[Setting], args: argparse.Namespace, command: str, start: dict[str, str]
) -> str:
    """The header and the markdown table of ``settings``."""
    cpus = os.cpu_count()
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else cpus
    train_freq = "; ".join(
        f"{n} env(s): train_freq {sac_cadence(n)[0]}, gradient_steps {sac_cadence(n)[1]}"
        for n in sorted({s.n_envs for s in settings if s.algo == "sac"})
    )
    lines = [
        "## Training-loop throughput: latent JoSE id (pretrained=True) / raw id",
        "",
        f"- date: {start['date']}",
        f"- command: `{command}`",
        f"- machine: {platform.platform()}, {platform.processor() or platform.machine()}, "
        f"{cpus} CPUs ({usable} usable); load average (1 / 5 / 15 min) {start['load']} at the "
        f"start, {_load()} at the end",
        f"- Python {platform.python_version()}, torch {torch.__version__} on "
        f"{torch.get_num_threads()} thread(s) (workers of `subproc`: 1 each), "
        f"Stable-Baselines3 {stable_baselines3.__version__} (device "
        f"{', '.join(sorted({s.device for s in settings}))}), Gymnasium {gym.__version__}",
        f"- rounds: {args.rounds} a setting, latent and raw alternating; PPO n_steps "
        f"{args.ppo_n_steps} per env; SAC learning_starts {args.learning_starts}, batch 256, "
        f"net_arch [256, 256], one update per 4 env steps ({train_freq or 'no SAC setting'})",
        "- latent env: `pretrained=True`"
        + "".join(f", `{name}={value!r}`" for name, value in args.latent_options.items()),
        "",
        "| task | algo | layout | envs | env steps/round | latent env steps/s | "
        "raw env steps/s | latent/raw (medians) | per-round latent/raw: median (min..max) |",
        "|---|---|---|---:|---:|---:|---:|---:|---|",
    ]
    for s in settings:
        ratios = s.round_ratios()
        lines.append(
            f"| {s.task} | {s.algo} | {s.layout} | {s.n_envs} | {statistics.median(s.steps):.0f} "
            f"| {s.median('latent'):.1f} | {s.median('raw'):.1f} | {s.ratio():.3f} | "
            f"{statistics.median(ratios):.3f} ({min(ratios):.3f}..{max(ratios):.3f}) |"
        )
    return "\n".join(lines)


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tasks", nargs="+", default=list(TASKS))
    parser.add_argument("--algos", nargs="+", choices=ALGOS, default=list(ALGOS))
    parser.add_argument("--layouts", nargs="+", choices=LAYOUTS, default=list(LAYOUTS))
    parser.add_argument("--rounds", type=int, default=None, help="timed rounds (default 5)")
    parser.add_argument(
        "--steps",
        type=int,
        default=None,
        help="env steps per round (default: one PPO rollout, n_steps x envs; 1000 for SAC)",
    )
    parser.add_argument("--n-envs", type=int, default=4, help="envs of the subproc layout")
    parser.add_argument("--num-envs", type=int, default=8, help="envs of the batched layout")
    parser.add_argument("--ppo-n-steps", type=int, default=None, help="PPO's n_steps (2048)")
    parser.add_argument("--learning-starts", type=int, default=None, help="SAC's (1000)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (this process)")
    parser.add_argument(
        "--quick",
        action="store_true",
        help="tiny sizes for a smoke test: 2 rounds, PPO n_steps 64, SAC learning_starts 64 "
        "and 32-step rounds (flags given still win)",
    )
    parser.add_argument(
        "--latent-option",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="a keyword of the latent env (repeatable; VALUE as JSON), e.g. prefetch=false",
    )
    parser.add_argument("--out", type=Path, default=None, help="append the table (markdown)")
    args = parser.parse_args(argv)
    args.latent_options = {}
    for option in args.latent_option:
        name, sep, value = option.partition("=")
        if not sep or not name:
            parser.error(f"--latent-option takes NAME=VALUE, got {option!r}")
        try:
            args.latent_options[name] = json.loads(value)
        except json.JSONDecodeError:
            args.latent_options[name] = value
    quick = {"rounds": 2, "ppo_n_steps": 64, "learning_starts": 64, "sac_steps": 32}
    full = {"rounds": 5, "ppo_n_steps": 2048, "learning_starts": 1000, "sac_steps": SAC_STEPS}
    for name, value in (quick if args.quick else full).items():
        if getattr(args, name, None) is None:
            setattr(args, name, value)
    return args


def main(argv: Sequence[str] | None = None) -> list[Setting]:
    """Run the benchmark (module docs); ``argv`` as on the command line (default: ours).

    Returns:
        The settings with their rates, in the order they ran.
    """
    args = parse_args(argv)
    torch.set_num_threads(args.threads)
    start = {
        "date": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "load": _load(),
    }
    counts = {"single": 1, "subproc": args.n_envs, "batched": args.num_envs}
    settings = [
        run_setting(Setting(task, algo, layout, counts[layout]), args)
        for task in args.tasks
        for algo in args.algos
        for layout in args.layouts
    ]
    table = report(settings, args, _command(argv), start)
    print(f"\n{table}")
    if args.out is not None:
        with args.out.open("a") as out:
            out.write(f"{table}\n\n")
    return settings


if __name__ == "__main__":
    main()
