"""Where a JoSEPi training round's time goes on a device, with the env stepping time beside it.

JoSEPi (the paper's settings: networks [400, 300], batch 256, the rank-15 dynamics model with
dropout 0.5) first fills its replay buffer past ``--learning-starts`` on ``--task``, then
trains for ``--steps`` env steps twice:

1. untouched, timed as a whole: env steps per second and the wall time of a gradient step,
   as a run sees them (the GPU runs ahead of the host where it can);
2. instrumented: each part of a round is timed with a ``torch.cuda.synchronize()`` on both
   sides (on a CPU there is nothing to wait for), so that its time is its own and the parts
   add up to a serial round. The parts are the replay sampling (the numpy gather and
   normalisation, then the host-to-device copies of the batch), the dynamics model (the
   normaliser update, the dropout masks, the training forward pass at ``s``, its backward
   pass, gradient clipping and Adam step), the precoder at ``s'`` (and its health check), the
   SAC actor (the policy pass at ``s`` and the TD target's pass at ``s'``), the critic and
   critic-target passes, the entropy-coefficient, critic and actor optimiser steps (each
   with its backward pass), and the rest of the loop (``.item()`` reads, Polyak update). On
   the env side: stepping the envs (simulation and wrappers), acting (the policy's forward
   pass with its copies) and storing the transition.

The synchronisations make the instrumented phase slower than the first; the difference is
what the GPU's asynchrony buys. ``--trace out.json`` adds a ``torch.profiler`` pass over a
few more steps (CPU and CUDA activities), prints its top operators and writes a Chrome trace
(``chrome://tracing``, or https://ui.perfetto.dev).

Run on a GPU machine: ``python benchmarks/gpu_profile.py --device cuda --task PenTwirl --steps
500``; the same on ``--device cpu`` for the comparison on the same machine (the figures of the
two are only comparable from one machine and one call). A smoke run that finishes in seconds
on a laptop: ``python benchmarks/gpu_profile.py --device cpu --task MuscleFinger --steps 30
--learning-starts 64 --batch-size 32 --hidden 32,32``.

The GPU figures are to be taken on a GPU machine. None was available when this script was
written (a 2-core CPU machine with torch 2.13.0+cpu): it was run there only on ``--device
cpu`` with a tiny budget, to check that it works; no GPU figures of it are in
``benchmarks/RESULTS.md``.
"""

from __future__ import annotations

import argparse
import functools
import platform
import time
from collections import defaultdict
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from datetime import date
from typing import Any

import torch

from jose_gym.agents import josepi as josepi_module
from jose_gym.dynamics import resolve_device
from jose_gym.envs.registration import default_rank
from jose_gym.experiments.factory import build_agent, make_vec_env

TRAIN_PARTS = (
    "replay: gather + normalise (host)",
    "replay: host-to-device copies",
    "dynamics: normaliser update",
    "dynamics: dropout masks",
    "dynamics: forward at s",
    "dynamics: backward + clip + Adam",
    "precoder at s' (no grad)",
    "precoder health check",
    "actor: policy at s",
    "actor: TD target at s'",
    "critic forward",
    "critic target forward",
    "entropy coef: backward + step",
    "critic: backward + step",
    "actor: backward + step",
)
ENV_PARTS = ("env step (simulation, wrappers)", "acting: policy + copies", "replay: store")


class PartTimer:
    """Exclusive wall time of nested, synchronised parts: a part's children are not its own.

    Args:
        device: Whose queued work each part waits for, on entry and exit.
        whole: Parts that keep what they call as their own (acting's precoder is acting's).
    """

    def __init__(self, device: torch.device, whole: tuple[str, ...] = ()) -> None:
        self.device = device
        self.whole = set(whole)
        self.seconds: dict[str, float] = defaultdict(float)
        self.calls: dict[str, int] = defaultdict(int)
        self._children: list[float] = []
        self._inside_whole = 0

    def sync(self) -> None:
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)

    def wrap(self, name: str | Callable[..., str], fn: Callable[..., Any]) -> Callable[..., Any]:
        """``fn`` timed as the part ``name`` (or ``name(*args)``, chosen at each call)."""

        @functools.wraps(fn)
        def timed(*args: Any, **kwargs: Any) -> Any:
            if self._inside_whole:
                return fn(*args, **kwargs)
            part = name(*args, **kwargs) if callable(name) else name
            whole = part in self.whole
            self._inside_whole += whole
            self.sync()
            start = time.perf_counter()
            self._children.append(0.0)
            try:
                return fn(*args, **kwargs)
            finally:
                self.sync()
                self._inside_whole -= whole
                elapsed = time.perf_counter() - start
                self.seconds[part] += elapsed - self._children.pop()
                self.calls[part] += 1
                if self._children:
                    self._children[-1] += elapsed

        return timed


@contextmanager
def instrumented(agent: Any, timer: PartTimer) -> Iterator[None]:
    """Every part of JoSEPi's round and of its env side timed, the originals back on exit."""
    actor, policy, buffer = agent.actor, agent.policy, agent.replay_buffer
    optimisers = {
        id(agent.ent_coef_optimizer): "entropy coef: backward + step",
        id(agent.critic.optimizer): "critic: backward + step",
        id(agent.actor.optimizer): "actor: backward + step",
    }
    patches: list[tuple[Any, str, Callable[..., Any]]] = [
        (buffer, "sample", timer.wrap("replay: gather + normalise (host)", buffer.sample)),
        (buffer, "to_torch", timer.wrap("replay: host-to-device copies", buffer.to_torch)),
        (buffer, "add", timer.wrap("replay: store", buffer.add)),
        (
            policy.dynamics,
            "update_normalizer",
            timer.wrap("dynamics: normaliser update", policy.dynamics.update_normalizer),
        ),
        (
            policy.dynamics,
            "draw_masks",
            timer.wrap("dynamics: dropout masks", policy.dynamics.draw_masks),
        ),
        # JoSEPi.train takes theta(s') by _raw_precoder and guard_wide (with its float64 copy)
        (actor, "_raw_precoder", timer.wrap("precoder at s' (no grad)", actor._raw_precoder)),
        (actor, "guard_wide", timer.wrap("precoder health check", actor.guard_wide)),
        (
            actor,
            "action_log_prob",
            timer.wrap(
                lambda *a, **k: (
                    "actor: policy at s" if torch.is_grad_enabled() else "actor: TD target at s'"
                ),
                actor.action_log_prob,
            ),
        ),
        (agent.critic, "forward", timer.wrap("critic forward", agent.critic.forward)),
        (
            agent.critic_target,
            "forward",
            timer.wrap("critic target forward", agent.critic_target.forward),
        ),
        (
            agent,
            "_guarded_step",
            timer.wrap(lambda optimiser, loss: optimisers[id(optimiser)], agent._guarded_step),
        ),
        (agent, "train", timer.wrap("round: rest of the loop", agent.train)),
        (agent.env, "step", timer.wrap("env step (simulation, wrappers)", agent.env.step)),
        (policy, "predict", timer.wrap("acting: policy + copies", policy.predict)),
        (agent, "collect_rollouts", timer.wrap("env side: rest", agent.collect_rollouts)),
    ]
    module_patches = {
        "nll_forward": timer.wrap("dynamics: forward at s", josepi_module.nll_forward),
        "nll_step": timer.wrap("dynamics: backward + clip + Adam", josepi_module.nll_step),
    }
    saved_module = {name: getattr(josepi_module, name) for name in module_patches}
    for owner, name, wrapped in patches:
        setattr(owner, name, wrapped)  # an instance attribute shadows the method
    for name, wrapped in module_patches.items():
        setattr(josepi_module, name, wrapped)
    try:
        yield
    finally:
        for owner, name, _ in patches:
            delattr(owner, name)  # the class's method shows again
        for name, original in saved_module.items():
            setattr(josepi_module, name, original)


def _print_parts(timer: PartTimer, parts: tuple[str, ...], rest: str, per: int, unit: str) -> None:
    total = sum(timer.seconds[p] for p in (*parts, rest))
    print(f"  {'part':<36s}{'ms per ' + unit:>14s}{'share':>8s}{'calls':>8s}")
    for part in (*parts, rest):
        seconds = timer.seconds.get(part, 0.0)
        share = seconds / total if total else 0.0
        print(
            f"  {part:<36s}{1e3 * seconds / per:>14.3f}{100 * share:>7.1f}%"
            f"{timer.calls.get(part, 0):>8d}"
        )
    print(f"  {'total':<36s}{1e3 * total / per:>14.3f}")


def _machine(device: torch.device) -> str:
    if device.type == "cuda":
        return f"{torch.cuda.get_device_name(device)} (CUDA {torch.version.cuda})"
    return f"CPU {platform.processor() or platform.machine()}, {torch.get_num_threads()} thread(s)"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--device", default="cuda", help='"cuda", "cuda:N", "cpu" or "auto"')
    parser.add_argument("--task", default="PenTwirl", help="a task name or id, as for jose train")
    parser.add_argument("--steps", type=int, default=500, help="env steps of each timed phase")
    parser.add_argument("--learning-starts", type=int, default=1000)
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--n-envs", type=int, default=1, help="envs (worker processes if > 1)")
    parser.add_argument("--train-freq", type=int, default=1, help="vector steps per round")
    parser.add_argument(
        "--gradient-steps", type=int, default=None, help="per round (default: --n-envs)"
    )
    parser.add_argument(
        "--hidden",
        default=None,
        help="SAC and dynamics hidden layers, e.g. 64,64 (default 400,300)",
    )
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--trace", default=None, help="also write a torch.profiler Chrome trace")
    parser.add_argument("--trace-steps", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    device = resolve_device(args.device)  # a missing GPU: one clear error, before any work

    overrides: dict[str, Any] = {
        "learning_starts": args.learning_starts,
        "batch_size": args.batch_size,
        "train_freq": args.train_freq,
        "device": device,
        "rank": default_rank(args.task),  # the task's (15 on MyoHand), as jose train
    }
    if args.gradient_steps is not None:
        overrides["gradient_steps"] = args.gradient_steps
    if args.hidden is not None:
        hidden = [int(width) for width in args.hidden.split(",")]
        overrides["policy_kwargs"] = {"net_arch": hidden}
        overrides["dynamics_hidden_sizes"] = tuple(hidden)
    env = make_vec_env(args.task, "josepi", seed=args.seed, n_envs=args.n_envs)
    agent = build_agent("josepi", env, seed=args.seed, **overrides)
    n_envs, gradient_steps = env.num_envs, agent.gradient_steps
    print(
        f"{date.today()} JoSEPi on {args.task} ({n_envs} env(s)), device {device}: "
        f"{_machine(device)}, torch {torch.__version__}; batch {agent.batch_size}, "
        f"{gradient_steps} gradient step(s) every {args.train_freq} vector step(s)"
    )
    start = time.perf_counter()
    warm_up = args.learning_starts + 10 * n_envs
    agent.learn(warm_up)  # fill the buffer; the first updates warm the device up
    print(f"warm-up: {warm_up} steps in {time.perf_counter() - start:.1f} s")

    def sync() -> None:
        if device.type == "cuda":
            torch.cuda.synchronize(device)

    updates = agent._n_updates
    sync()
    start = time.perf_counter()
    agent.learn(args.steps, reset_num_timesteps=False)
    sync()
    seconds = time.perf_counter() - start
    rounds = agent._n_updates - updates
    print(
        f"\nuntouched: {args.steps} env steps, {rounds} gradient steps in {seconds:.2f} s: "
        f"{args.steps / seconds:.1f} env steps/s"
    )

    timer = PartTimer(device, whole=("acting: policy + copies",))
    updates = agent._n_updates
    with instrumented(agent, timer):
        agent.learn(args.steps, reset_num_timesteps=False)
    rounds = max(1, agent._n_updates - updates)
    vector_steps = max(1, args.steps // n_envs)
    print(f"\ninstrumented (synchronised parts), per gradient step ({rounds} of them):")
    _print_parts(timer, TRAIN_PARTS, "round: rest of the loop", rounds, "grad step")
    print(f"\nenv side, per vector step ({vector_steps} of them, {n_envs} env(s) each):")
    _print_parts(timer, ENV_PARTS, "env side: rest", vector_steps, "vec step")
    train = sum(timer.seconds[p] for p in (*TRAIN_PARTS, "round: rest of the loop"))
    env_side = sum(timer.seconds[p] for p in (*ENV_PARTS, "env side: rest"))
    print(
        f"\ntraining {train:.2f} s, env side {env_side:.2f} s: training is "
        f"{100 * train / max(train + env_side, 1e-12):.0f}% of the instrumented phase"
    )
    if device.type == "cuda":
        peak = torch.cuda.max_memory_allocated(device) / 2**20
        print(f"peak CUDA memory allocated: {peak:.0f} MiB")

    if args.trace:
        activities = [torch.profiler.ProfilerActivity.CPU]
        if device.type == "cuda":
            activities.append(torch.profiler.ProfilerActivity.CUDA)
        with torch.profiler.profile(activities=activities) as profiler:
            agent.learn(args.trace_steps, reset_num_timesteps=False)
        sort = "cuda_time_total" if device.type == "cuda" else "cpu_time_total"
        print(f"\ntorch.profiler over {args.trace_steps} env steps, top operators by {sort}:")
        print(profiler.key_averages().table(sort_by=sort, row_limit=15))
        profiler.export_chrome_trace(args.trace)
        print(f"Chrome trace written to {args.trace}")
    env.close()


if __name__ == "__main__":
    main()
