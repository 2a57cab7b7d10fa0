"""Two acting passes timed against each other, call by call, warm and inside the stepping loop.

The measuring half of ``acting_basis_cpu_time.py`` (the pass against an earlier commit's) and
``numba_acting_pass.py`` (against a compiled one). Each call is timed by the calling thread's
CPU time (``time.thread_time_ns``), so that a machine shared with other jobs still compares
the work of the two, and the two alternate call by call, in alternating order. Two settings,
each printed with the medians, their ratio, the median of the per-state ratios and the
largest difference between the two bases:

- ``warm``: the states of a seeded episode (``states`` steps of random actions), each pass
  ``rounds`` times over them;
- ``in the loop``: the same episode stepped again ``rounds`` times, both passes timed after
  every env step, where MuJoCo's step has left the caches cold (as in a training loop).

Example:
    ``compare_passes({"baseline": old, "this checkout": new}, env, wrapper, 400, 5)``
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable, Mapping

import gymnasium as gym
import numpy as np

Pass = Callable[[np.ndarray], np.ndarray]
"""A pass: a state ``(state_dim,)`` -> its basis ``(m, k)``."""


def compare_passes(
    runs: Mapping[str, Pass], env: gym.Env, wrapper: object, states: int, rounds: int
) -> None:
    """Time the two passes of ``runs`` (module docs) and print both settings.

    Args:
        runs: ``{name: pass}``, exactly two; the first is the reference of the ratios.
        env: The latent env whose episodes give the states (reset with seed 0).
        wrapper: Its ``JoSEActionWrapper`` (the state is read from its reader).
        states: Steps of the seeded episode.
        rounds: Passes over the states (warm) and episodes (in the loop).
    """
    order = list(runs)
    if len(order) != 2:
        raise ValueError(f"compare_passes times two passes, got {len(order)}: {order}")

    def episode(visit: Callable[[np.ndarray], None]) -> None:
        env.reset(seed=0)
        env.action_space.seed(0)
        for _ in range(states):
            visit(wrapper._reader.state().astype(np.float32))
            _, _, terminated, truncated, _ = env.step(env.action_space.sample())
            if terminated or truncated:
                env.reset()

    def both(state: np.ndarray, times: dict[str, list[int]], flip: bool) -> float:
        bases = {}
        for name in reversed(order) if flip else order:
            start = time.thread_time_ns()
            bases[name] = runs[name](state)
            times[name].append(time.thread_time_ns() - start)
        return float(np.abs(bases[order[0]] - bases[order[1]]).max())

    visited: list[np.ndarray] = []
    episode(lambda state: visited.append(state.copy()))
    for state in visited[:20]:  # warm-up
        both(state, {name: [] for name in order}, False)
    times: dict[str, list[int]] = {name: [] for name in order}
    worst = 0.0
    for round_ in range(rounds):
        for i, state in enumerate(visited):
            worst = max(worst, both(state, times, (i + round_) % 2 == 1))
    _report("warm", order, times, worst)
    times = {name: [] for name in order}
    worst, calls = 0.0, itertools.count()

    def in_loop(state: np.ndarray) -> None:
        nonlocal worst
        worst = max(worst, both(state, times, next(calls) % 2 == 1))

    for _ in range(rounds):
        episode(in_loop)
    _report("in the loop", order, times, worst)


def _report(label: str, order: list[str], times: dict[str, list[int]], worst: float) -> None:
    old, new = (np.asarray(times[name]) / 1e3 for name in order)
    print(
        f"{label:12s} {len(old):6d} calls  {order[0]} {np.median(old):7.1f} us  {order[1]} "
        f"{np.median(new):7.1f} us  ratio of medians {np.median(new) / np.median(old):.3f}  "
        f"median per-state ratio {np.median(new / old):.3f}  max |basis difference| {worst:.1e}"
    )
