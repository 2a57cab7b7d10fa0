"""Soak tests: memory and step time of the JoSE paths over long runs (issue 12 §5).

Three soaks, each on one task (default the small seven-muscle ``MuscleFinger``):

- ``online``: ``gymnasium.make("JoSE-<task>-v0", pretrained=False, buffer_size=...)``, the
  wrapper learning a new model online (the ``ManifoldConfig`` defaults), stepped with random
  latent actions; default 1M env steps, a row every 5000.
- ``vector``: ``make_jose_vector_env("JoSE-<task>-v0", 8, pretrained=False, buffer_size=...)``,
  one shared model learning online for 8 sub-envs, random latent actions; default 8 x 125k env
  steps, a row every 5000.
- ``josepi``: JoSEPi built as ``jose train TASK --algo josepi`` builds it (``make_vec_env`` and
  ``build_agent``, Table I and II defaults), trained by ``agent.learn(...)`` with a callback
  that records; default 200k env steps, a row every 2000.

Every ``--every`` env steps a row is appended (and flushed) to ``<out>/<soak>.csv``
(:data:`COLUMNS`): env steps, wall seconds, the mean wall time per env step over the chunk
since the last row (µs; acting, env step, the online model's or the agent's training rounds,
not the measuring itself), the process's resident set (``VmRSS``) and its peak (``VmHWM``) from
``/proc/self/status`` in MiB, Python's count of gc-tracked objects (``tracemalloc`` would slow
the run down too much), torch's allocated bytes where torch counts them cheaply (CUDA; ``nan``
on a CPU, which has no such counter), the replay memory's fill and capacity (transitions), the
manifold's counters (precoders replaced by the fallback basis, model updates) and the 1-minute
load average. A row at step 0 records the process after the env and model are built. A killed
soak keeps every row it wrote.

To see the replay memory fill within the run, the defaults pass a memory smaller than the run
(``--buffer-size``: 200k transitions for ``online`` and ``vector``, 100k for ``josepi``, whose
dynamics model trains on SAC's own replay buffer, so that one buffer is both). The summary then
fits RSS over the rows after the memory is full: "flat once the memory is full" is the target.
"Full" is the first row whose fill reaches the capacity. The fill lags the env steps a little:
the vector path records no transition across an autoreset, and Stable-Baselines3 calls the
callback just before it stores the step's transition.

A rerun into an ``--out`` whose CSV already holds rows is refused, with a message that says
so; ``--new-segment`` appends a new segment instead (a fresh run, its steps counted from 0,
its rows marked by the ``segment`` column). ``report`` (and the end of every soak) plots and
summarises the last segment, or the one given by ``--segment``.

Usage:
    python benchmarks/soak.py online --steps 1000000 --buffer-size 200000
    python benchmarks/soak.py vector --n-envs 8 --steps 1000000 --buffer-size 200000
    python benchmarks/soak.py josepi --steps 200000 --buffer-size 100000
    python benchmarks/soak.py online --steps 20000 --out /tmp/soak-probe   # a short probe
    python benchmarks/soak.py report online                                # plot + summary again
    python benchmarks/soak.py josepi --task PenTwirl --out benchmarks/results/soak/pentwirl

Each soak writes ``<out>/<soak>.csv``, ``<out>/<soak>.png`` (RSS and step time against env
steps, a vertical line where the replay memory becomes full) and prints one summary line:
RSS growth after the memory is full (MiB per 100k env steps, linear fit) and the step time of
the first against the last 10 % of the run. Run one soak at a time on a small machine.
"""

from __future__ import annotations

import argparse
import gc
import math
import os
import platform
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from jose_gym.atomic import atomic_savefig
from jose_gym.experiments.run_directory import append_row, read_csv

__all__ = [
    "COLUMNS",
    "DEFAULTS",
    "SOAKS",
    "Counters",
    "Recorder",
    "SoakError",
    "SoakSummary",
    "format_summary",
    "memory_status",
    "next_segment",
    "plot_soak",
    "read_segment",
    "report",
    "run_josepi",
    "run_online",
    "run_soak",
    "run_vector",
    "summarize",
]

SOAKS = ("online", "vector", "josepi")

COLUMNS = (
    "segment",
    "env_steps",
    "wall_s",
    "step_us",
    "rss_mib",
    "hwm_mib",
    "gc_objects",
    "torch_mib",
    "replay_size",
    "replay_capacity",
    "fallbacks",
    "updates",
    "load1",
)
"""The columns of a soak's CSV, in the order they are written."""

DEFAULTS: dict[str, dict[str, int]] = {
    "online": {"steps": 1_000_000, "every": 5_000, "buffer_size": 200_000},
    "vector": {"steps": 1_000_000, "every": 5_000, "buffer_size": 200_000},
    "josepi": {"steps": 200_000, "every": 2_000, "buffer_size": 100_000},
}
"""Each soak's budget (env steps over all sub-envs), row interval and replay memory."""

DEFAULT_OUT = Path(__file__).resolve().parent / "results" / "soak"

_MIB = 2.0**20


class SoakError(RuntimeError):
    """A soak that cannot start or be reported; the message says why."""


# --------------------------------------------------------------------------- measuring


def say(text: str) -> None:
    """Print a line at once (a soak's log under ``nohup`` is a file, block-buffered)."""
    print(text, flush=True)


def memory_status() -> tuple[float, float]:
    """This process's resident set and its peak, ``(VmRSS, VmHWM)`` in MiB (``nan``: unknown).

    Read from ``/proc/self/status`` (Linux); elsewhere both are ``nan``.
    """
    found = {"VmRSS": math.nan, "VmHWM": math.nan}
    try:
        with open("/proc/self/status") as status:
            for line in status:
                key, _, value = line.partition(":")
                if key in found:
                    found[key] = int(value.split()[0]) / 1024.0  # kB
    except OSError:
        pass
    return found["VmRSS"], found["VmHWM"]


def _torch_mib() -> float:
    """Torch's allocated bytes in MiB where it counts them cheaply (CUDA), else ``nan``."""
    torch = sys.modules.get("torch")
    if torch is not None and torch.cuda.is_available() and torch.cuda.is_initialized():
        return torch.cuda.memory_allocated() / _MIB
    return math.nan


@dataclass(frozen=True)
class Counters:
    """What a soak reads of its learner at a row.

    Attributes:
        replay_size: Transitions stored in the replay memory.
        replay_capacity: Its capacity.
        fallbacks: Precoders replaced by the fallback basis so far.
        updates: Dynamics model updates so far.
    """

    replay_size: int
    replay_capacity: int
    fallbacks: int
    updates: int


class Recorder:
    """Append one row per call to a soak's CSV, flushed as it is written.

    The step time of a row is the wall time since the previous row's measurements ended,
    divided by the env steps taken since, so the measuring itself (``/proc`` read, gc count)
    is not in it; ``wall_s`` is the total since the recorder was made.

    Args:
        path: The CSV (created with its header if new).
        segment: The segment number written in every row.
        echo: Called with a one-line text for every row (``None``: silent).
    """

    def __init__(self, path: Path, segment: int, echo: Callable[[str], None] | None = say) -> None:
        self.path = Path(path)
        self.segment = segment
        self.echo = echo
        self.start = time.perf_counter()
        self._chunk_start = self.start
        self._last_steps = 0

    def record(self, env_steps: int, counters: Counters) -> dict[str, Any]:
        """Measure and append the row at ``env_steps``; returns it."""
        now = time.perf_counter()
        taken = env_steps - self._last_steps
        step_us = (now - self._chunk_start) / taken * 1e6 if taken > 0 else math.nan
        rss, hwm = memory_status()
        row = {
            "segment": self.segment,
            "env_steps": env_steps,
            "wall_s": round(now - self.start, 3),
            "step_us": round(step_us, 2),
            "rss_mib": round(rss, 2),
            "hwm_mib": round(hwm, 2),
            "gc_objects": len(gc.get_objects()),
            "torch_mib": round(_torch_mib(), 3),
            "replay_size": counters.replay_size,
            "replay_capacity": counters.replay_capacity,
            "fallbacks": counters.fallbacks,
            "updates": counters.updates,
            "load1": round(os.getloadavg()[0], 2),
        }
        append_row(self.path, COLUMNS, row)
        if self.echo is not None:
            self.echo(
                f"step {env_steps:>9d}  wall {row['wall_s']:9.1f} s  {step_us:9.1f} us/step  "
                f"RSS {rss:8.1f} MiB (peak {hwm:.1f})  replay {counters.replay_size}/"
                f"{counters.replay_capacity}  updates {counters.updates}  "
                f"fallbacks {counters.fallbacks}  load {row['load1']}"
            )
        self._last_steps = env_steps
        self._chunk_start = time.perf_counter()
        return row


# --------------------------------------------------------------------------- segments


def next_segment(path: Path, new_segment: bool) -> int:
    """The segment number a new soak writes into ``path``.

    Raises:
        SoakError: If ``path`` already holds rows and ``new_segment`` is false, or its header
            is not :data:`COLUMNS`.
    """
    path = Path(path)
    if not path.is_file() or not path.read_text().strip():
        return 1
    header = path.read_text().splitlines()[0].strip().split(",")
    if tuple(header) != COLUMNS:
        raise SoakError(
            f"{path} is not a soak CSV of this version (its header is {','.join(header)!r}); "
            "move it away or choose another --out"
        )
    segments, steps = read_csv(path, ("segment", "env_steps"))
    if not len(segments):
        return 1
    last = int(segments.max())
    if not new_segment:
        raise SoakError(
            f"{path} already holds {len(segments)} rows (segments 1..{last}, the last one up "
            f"to env step {int(steps[segments == last].max())}); a soak does not overwrite "
            "them: pass --new-segment to append a new segment (a fresh run, steps from 0), "
            "or choose another --out"
        )
    return last + 1


def read_segment(path: Path, segment: int | None = None) -> dict[str, np.ndarray]:
    """The rows of one segment of a soak CSV (default: the last), column by column.

    Raises:
        SoakError: If the file has no rows, or not that segment.
    """
    table = dict(zip(COLUMNS, read_csv(Path(path), COLUMNS), strict=True))
    if not len(table["segment"]):
        raise SoakError(f"{path} holds no rows")
    segment = int(table["segment"].max()) if segment is None else segment
    keep = table["segment"] == segment
    if not keep.any():
        raise SoakError(f"{path} has no segment {segment}")
    return {name: values[keep] for name, values in table.items()}


# --------------------------------------------------------------------------- summary


@dataclass(frozen=True)
class SoakSummary:
    """What one soak segment shows.

    Attributes:
        steps: Env steps of its last row.
        wall_s: Wall seconds of its last row.
        capacity: Replay memory capacity (transitions).
        full_at: Env steps of the first row with the memory full (``None``: never full).
        rss_start: RSS at step 0 (MiB).
        rss_full: RSS at ``full_at`` (``nan``: never full).
        rss_end: RSS at the last row.
        hwm_end: Peak RSS at the last row.
        growth_per_100k: RSS slope over the rows from ``full_at`` on, MiB per 100k env steps
            (least squares; ``nan`` with fewer than 2 such rows).
        step_us_first: Mean step time of the rows in the first 10 % of the steps (µs; at
            least the first chunk's).
        step_us_last: Mean step time of the rows in the last 10 % of the steps (µs).
        load_mean: Mean 1-minute load average over the rows.
        load_first: Mean load average of the rows of ``step_us_first``. ``load_last``: of
            ``step_us_last`` (on a shared machine the step time follows the load).
        gc_start: gc-tracked objects at step 0. ``gc_end``: at the last row.
        fallbacks: Fallback precoders at the last row. ``updates``: model updates there.
    """

    steps: int
    wall_s: float
    capacity: int
    full_at: int | None
    rss_start: float
    rss_full: float
    rss_end: float
    hwm_end: float
    growth_per_100k: float
    step_us_first: float
    step_us_last: float
    load_mean: float
    load_first: float
    load_last: float
    gc_start: int
    gc_end: int
    fallbacks: int
    updates: int


def summarize(rows: dict[str, np.ndarray]) -> SoakSummary:
    """The summary of one segment (:func:`read_segment`).

    Example:
        >>> steps = np.arange(0, 1100, 100)
        >>> rows = {"env_steps": steps, "wall_s": steps / 1e3, "step_us": np.full(11, 50.0),
        ...         "rss_mib": 100 + np.minimum(steps, 500) / 100, "hwm_mib": np.full(11, 106.0),
        ...         "replay_size": np.minimum(steps, 500), "replay_capacity": np.full(11, 500),
        ...         "gc_objects": np.full(11, 7), "fallbacks": np.zeros(11, int),
        ...         "updates": steps // 10, "load1": np.ones(11)}
        >>> summary = summarize(rows)
        >>> summary.full_at, summary.rss_full, abs(summary.growth_per_100k) < 1e-9
        (500, 105.0, True)
    """
    steps = np.asarray(rows["env_steps"], np.float64)
    capacity = int(rows["replay_capacity"][-1])
    full = np.flatnonzero(rows["replay_size"] >= capacity)
    full_at = int(steps[full[0]]) if len(full) else None
    rss = np.asarray(rows["rss_mib"], np.float64)
    growth = math.nan
    if full_at is not None and len(full) >= 2:
        after = steps >= full_at
        slope = np.polyfit(steps[after], rss[after], 1)[0]
        growth = float(slope * 1e5)
    last = steps[-1]
    first = steps[1] if len(steps) > 1 else last  # a short run: at least its first chunk
    step_us = np.asarray(rows["step_us"], np.float64)

    load = np.asarray(rows["load1"], np.float64)
    first_rows = (steps > 0) & (steps <= max(0.1 * last, first))
    last_rows = (steps > 0.9 * last) | (steps == last)

    def mean_where(values: np.ndarray, keep: np.ndarray) -> float:
        values = values[keep & np.isfinite(step_us)]
        return float(values.mean()) if len(values) else math.nan

    return SoakSummary(
        steps=int(last),
        wall_s=float(rows["wall_s"][-1]),
        capacity=capacity,
        full_at=full_at,
        rss_start=float(rss[0]),
        rss_full=float(rss[full[0]]) if len(full) else math.nan,
        rss_end=float(rss[-1]),
        hwm_end=float(rows["hwm_mib"][-1]),
        growth_per_100k=growth,
        step_us_first=mean_where(step_us, first_rows),
        step_us_last=mean_where(step_us, last_rows),
        load_mean=float(np.mean(load)),
        load_first=mean_where(load, first_rows),
        load_last=mean_where(load, last_rows),
        gc_start=int(rows["gc_objects"][0]),
        gc_end=int(rows["gc_objects"][-1]),
        fallbacks=int(rows["fallbacks"][-1]),
        updates=int(rows["updates"][-1]),
    )


def format_summary(name: str, summary: SoakSummary) -> str:
    """One line: steps, wall time, RSS at start / memory full / end, growth, step times."""
    if summary.full_at is None:
        full = f"replay memory never full ({summary.capacity} transitions)"
        growth = "no growth fit (memory never full)"
    else:
        full = f"replay memory ({summary.capacity}) full at {summary.full_at} steps"
        growth = f"growth after full {summary.growth_per_100k:+.2f} MiB/100k steps"
    return (
        f"SUMMARY {name}: {summary.steps} env steps in {summary.wall_s:.0f} s; {full}; "
        f"RSS {summary.rss_start:.1f} -> {summary.rss_full:.1f} (full) -> "
        f"{summary.rss_end:.1f} MiB (peak {summary.hwm_end:.1f}); {growth}; step time "
        f"{summary.step_us_first:.1f} us (first 10 %, load {summary.load_first:.1f}) -> "
        f"{summary.step_us_last:.1f} us (last 10 %, load {summary.load_last:.1f}); gc objects "
        f"{summary.gc_start} -> {summary.gc_end}; updates {summary.updates}, fallbacks "
        f"{summary.fallbacks}; mean load {summary.load_mean:.2f}"
    )


def plot_soak(rows: dict[str, np.ndarray], path: Path, title: str) -> None:
    """RSS (and its peak) and step time against env steps, with the memory-full line."""
    from matplotlib.figure import Figure

    summary = summarize(rows)
    steps = rows["env_steps"]
    figure = Figure(figsize=(8, 6))
    top, bottom = figure.subplots(2, 1, sharex=True)
    top.plot(steps, rows["rss_mib"], label="RSS (VmRSS)")
    top.plot(steps, rows["hwm_mib"], "--", label="peak RSS (VmHWM)", alpha=0.7)
    top.set_ylabel("MiB")
    bottom.plot(steps[1:], rows["step_us"][1:], color="tab:green", label="step time")
    bottom.set_ylabel("µs per env step (chunk mean)")
    bottom.set_xlabel("env steps")
    load = bottom.twinx()  # on a shared machine the step time follows the load
    load.plot(steps, rows["load1"], color="grey", linewidth=0.8, alpha=0.6)
    load.set_ylabel("1-min load average (grey)", color="grey")
    for axes in (top, bottom):
        if summary.full_at is not None:
            axes.axvline(summary.full_at, color="grey", linestyle=":", label="replay memory full")
        axes.grid(alpha=0.3)
        axes.legend(loc="best", fontsize="small")
    growth = (
        "memory never full"
        if summary.full_at is None
        else f"{summary.growth_per_100k:+.2f} MiB/100k steps after full"
    )
    top.set_title(f"{title}\n{growth}", fontsize="medium")
    figure.tight_layout()
    atomic_savefig(figure, path, dpi=110)


def report(
    name: str,
    out: Path,
    segment: int | None = None,
    title: str | None = None,
    task: str = "MuscleFinger",
) -> SoakSummary:
    """Plot ``<out>/<name>.png`` from ``<out>/<name>.csv`` and print the summary line.

    ``title`` defaults to one made of ``task`` and the rows (steps, memory, row interval).
    """
    rows = read_segment(Path(out) / f"{name}.csv", segment)
    if title is None:
        steps = rows["env_steps"]
        every = int(steps[1] - steps[0]) if len(steps) > 1 else 0
        title = (
            f"soak {name} on {task}: {int(steps[-1])} env steps, replay memory "
            f"{int(rows['replay_capacity'][-1])}, a row every {every}"
        )
    plot_soak(rows, Path(out) / f"{name}.png", title)
    summary = summarize(rows)
    print(format_summary(name, summary), flush=True)
    return summary


# --------------------------------------------------------------------------- the soaks


class _Schedule:
    """Record at env step 0 and at the first step at or past each multiple of ``every``."""

    def __init__(self, recorder: Recorder, every: int, steps: int) -> None:
        if every < 1 or steps < 1:
            raise SoakError(f"--every and --steps must be >= 1, got {every} and {steps}")
        self.recorder, self.every, self.steps = recorder, every, steps
        self.next = every

    def __call__(self, env_steps: int, counters: Callable[[], Counters]) -> None:
        if env_steps >= self.next or env_steps >= self.steps:
            self.recorder.record(env_steps, counters())
            self.next = (env_steps // self.every + 1) * self.every


def _find_wrapper(env: Any, kind: type) -> Any:
    while not isinstance(env, kind):
        if not hasattr(env, "env"):
            raise SoakError(f"no {kind.__name__} in the env's wrapper chain")
        env = env.env
    return env


def _manifold_counters(manifold: Any) -> Counters:
    found = manifold.diagnostics()
    return Counters(
        replay_size=int(found["transitions"]),
        replay_capacity=int(manifold.online.buffer.capacity),
        fallbacks=int(found["fallbacks"]),
        updates=int(found["updates"]),
    )


def run_online(
    recorder: Recorder, *, task: str, steps: int, every: int, buffer_size: int, seed: int
) -> None:
    """Soak (a): the wrapper from ``gymnasium.make`` with online learning, random latents."""
    import gymnasium as gym

    import jose_gym
    from jose_gym.experiments.factory import resolve_task

    resolve_task(task)  # registers the ids, names an unknown task
    env = gym.make(  # a new model learning online: the soak's subject is the replay memory
        f"JoSE-{_task_name(task)}-v0", pretrained=False, buffer_size=buffer_size, seed=seed
    )
    manifold = _find_wrapper(env, jose_gym.JoSEActionWrapper).manifold
    env.reset(seed=seed)
    env.action_space.seed(seed)
    schedule = _Schedule(recorder, every, steps)
    recorder.record(0, _manifold_counters(manifold))
    for step in range(1, steps + 1):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
        schedule(step, lambda: _manifold_counters(manifold))
    env.close()


def run_vector(
    recorder: Recorder,
    *,
    task: str,
    steps: int,
    every: int,
    buffer_size: int,
    seed: int,
    n_envs: int = 8,
) -> None:
    """Soak (b): ``make_jose_vector_env`` over ``n_envs`` sub-envs; ``steps`` over all of them."""
    from jose_gym.experiments.factory import resolve_task
    from jose_gym.wrappers.vector import make_jose_vector_env

    if steps % n_envs:
        raise SoakError(f"--steps {steps} is not a multiple of --n-envs {n_envs}")
    resolve_task(task)
    envs = make_jose_vector_env(
        f"JoSE-{_task_name(task)}-v0", n_envs, pretrained=False, buffer_size=buffer_size, seed=seed
    )
    envs.reset(seed=seed)
    schedule = _Schedule(recorder, every, steps)
    recorder.record(0, _manifold_counters(envs.manifold))
    for vector_step in range(1, steps // n_envs + 1):
        envs.step(envs.action_space.sample())  # next-step autoreset: nothing to reset by hand
        schedule(vector_step * n_envs, lambda: _manifold_counters(envs.manifold))
    envs.close()


def run_josepi(
    recorder: Recorder,
    *,
    task: str,
    steps: int,
    every: int,
    buffer_size: int,
    seed: int,
    agent_kwargs: dict[str, Any] | None = None,
) -> None:
    """Soak (c): JoSEPi as ``jose train TASK --algo josepi`` builds it, ``learn(steps)``.

    The env is :func:`~jose_gym.experiments.factory.make_vec_env` (``PhysicsStateObservation``
    over the raw muscles, episode bookkeeping, ``VecNormalize``), the agent
    :func:`~jose_gym.experiments.factory.build_agent` with Table I's settings and
    :func:`~jose_gym.agents.josepi_manifold` of the task's rank (Table II), as ``jose train``'s
    defaults give; ``buffer_size`` is SAC's replay buffer, which the dynamics model trains on
    too. ``jose train``'s evaluations and checkpoints are not run. ``agent_kwargs`` replace
    any agent setting (the tests pass small networks).
    """
    from stable_baselines3.common.callbacks import BaseCallback

    from jose_gym.agents import josepi_manifold
    from jose_gym.experiments.factory import build_agent, default_rank, make_vec_env

    env = make_vec_env(task, "josepi", seed)
    kwargs: dict[str, Any] = {
        "manifold": josepi_manifold(rank=default_rank(task)),
        "buffer_size": buffer_size,
        **(agent_kwargs or {}),
    }
    agent = build_agent("josepi", env, seed=seed, **kwargs)

    def counters() -> Counters:
        return Counters(
            replay_size=int(agent.replay_buffer.size()),
            replay_capacity=int(agent.replay_buffer.buffer_size),
            fallbacks=int(agent.policy.precoder_fallbacks),
            updates=int(agent.dynamics_updates),
        )

    schedule = _Schedule(recorder, every, steps)

    class _Record(BaseCallback):
        def _on_training_start(self) -> None:
            recorder.record(0, counters())

        def _on_step(self) -> bool:
            schedule(self.num_timesteps, counters)
            return True

    agent.learn(steps, callback=_Record(), progress_bar=False)
    env.close()


def _task_name(task: str) -> str:
    """``PenTwirl`` of ``PenTwirl``, ``JoSE-PenTwirl-v0`` or ``JoSE-PenTwirl-Muscles-v0``."""
    name = task.removeprefix("JoSE-").removesuffix("-v0").removesuffix("-Muscles")
    return name


def run_soak(
    name: str,
    out: Path,
    *,
    task: str = "MuscleFinger",
    steps: int | None = None,
    every: int | None = None,
    buffer_size: int | None = None,
    seed: int = 0,
    n_envs: int = 8,
    new_segment: bool = False,
    agent_kwargs: dict[str, Any] | None = None,
    echo: Callable[[str], None] | None = say,
) -> SoakSummary:
    """Run soak ``name`` into ``<out>/<name>.csv``, then plot it and print its summary.

    Unset budgets are :data:`DEFAULTS`'s. Returns the summary of the segment written.

    Raises:
        SoakError: If the CSV already holds rows and ``new_segment`` is false (see the
            module docs), or the budget is malformed.
    """
    if name not in SOAKS:
        raise SoakError(f"unknown soak {name!r}; use one of {', '.join(SOAKS)}")
    defaults = DEFAULTS[name]
    steps = defaults["steps"] if steps is None else steps
    every = defaults["every"] if every is None else every
    buffer_size = defaults["buffer_size"] if buffer_size is None else buffer_size
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{name}.csv"
    segment = next_segment(path, new_segment)
    described = (
        f"soak {name} on {task}: {steps} env steps"
        + (f" ({n_envs} x {steps // n_envs})" if name == "vector" else "")
        + f", replay memory {buffer_size}, a row every {every}, seed {seed}"
    )
    if echo is not None:
        echo(
            f"{described}; segment {segment} of {path}; {time.strftime('%Y-%m-%d %H:%M:%S %Z')}"
            f", {platform.machine()}, {os.cpu_count()} cores, load {os.getloadavg()[0]:.2f}"
        )
    recorder = Recorder(path, segment, echo)
    settings = {"task": task, "steps": steps, "every": every, "buffer_size": buffer_size}
    if name == "online":
        run_online(recorder, **settings, seed=seed)
    elif name == "vector":
        run_vector(recorder, **settings, seed=seed, n_envs=n_envs)
    else:
        run_josepi(recorder, **settings, seed=seed, agent_kwargs=agent_kwargs)
    return report(name, out, segment, title=described)


def main(argv: Sequence[str] | None = None) -> None:
    """The command line (module docs)."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("soak", choices=(*SOAKS, "report"))
    parser.add_argument("which", nargs="?", choices=SOAKS, help="report: the soak to report")
    parser.add_argument("--task", default="MuscleFinger", help="a jose_gym task name")
    parser.add_argument("--steps", type=int, default=None, help="env steps over all envs")
    parser.add_argument("--every", type=int, default=None, help="env steps between rows")
    parser.add_argument("--buffer-size", type=int, default=None, help="replay memory")
    parser.add_argument("--n-envs", type=int, default=8, help="sub-envs of the vector soak")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1, help="torch threads (jose train's)")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="folder of the CSV/PNG")
    parser.add_argument(
        "--new-segment",
        action="store_true",
        help="append a new segment to an existing CSV instead of refusing",
    )
    parser.add_argument("--segment", type=int, default=None, help="report: segment to report")
    args = parser.parse_args(argv)
    try:
        if args.soak == "report":
            if args.which is None:
                parser.error("report needs the soak to report: online, vector or josepi")
            report(args.which, args.out, args.segment, task=args.task)
            return
        import torch

        torch.set_num_threads(args.threads)
        run_soak(
            args.soak,
            args.out,
            task=args.task,
            steps=args.steps,
            every=args.every,
            buffer_size=args.buffer_size,
            seed=args.seed,
            n_envs=args.n_envs,
            new_segment=args.new_segment,
        )
    except SoakError as error:
        sys.exit(f"soak: {error}")


if __name__ == "__main__":
    main()
