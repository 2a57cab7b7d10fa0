"""Would one compiled call for the acting pass earn numba as a dependency? Its costs and gain.

Issue 20 §2 names "one compiled call" as the lever left for the one-env wrapper: the acting
pass (the precoder snapshot's network at the current state, then the aligned top-``k`` basis
of a full-rank model; ``jose_gym/dynamics/snapshot.py``) is about a dozen numpy calls on small
arrays, whose per-call overhead, with caches cold after MuJoCo's step, is most of its time.
This probe writes that pass as one ``numba.njit`` function (:func:`acting_pass`, deterministic
precoder, ``thompson="off"``) and measures, on the task's shipped model:

1. **Import and compile** (fresh interpreters, ``--repeats`` each, median wall time):
   ``import numba``; the first call with ``cache=False`` (type inference and LLVM, what every
   process would pay without a cache); the first call with ``cache=True`` when the on-disk
   cache is cold (compile and write) and when it is warm (load).
2. **CPU time per call** (``time.thread_time_ns``, the two passes alternating call by call),
   warm over a seeded episode's states and inside the stepping loop (after each MuJoCo step),
   with the largest difference between the two bases.
3. **The wrapper's step against a raw one** (``benchmarks/wrapper_overhead.py``'s method:
   rounds alternate, ratios within a round, median over rounds): the one-env latent id as
   shipped, and the same env with its snapshot's pass replaced by the compiled one.
4. With ``--loop``, instead: **the user's figure**, SB3 PPO on one env against its raw twin
   (``benchmarks/training_loop_throughput.py``, PenTwirl's one-env PPO setting), ``--passes``
   times with the numpy pass and with the compiled one, alternating. Run from a checkout of
   the branch ``experiment/prefetch`` (``PYTHONPATH`` at it), the same measures the compiled
   pass on the worker thread that computes ``theta(s')`` while PPO runs its policy, which
   needs a pass that releases the GIL.

numba is not a dependency of jose_gym: ``pip install numba`` first (a wheel of 0.68.0 with
llvmlite 0.50.0 was used here). Run on a quiet machine:

    python benchmarks/numba_acting_pass.py --task PenTwirl
    python benchmarks/numba_acting_pass.py --task PenTwirl --loop --passes 2

The private attributes of ``PrecoderSnapshot`` are read here, in a probe, on purpose: the
compiled pass must use the very weights the numpy one does.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
import types
from collections.abc import Callable
from datetime import datetime, timezone

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from pass_timing import compare_passes

try:
    import numba
except ImportError as error:  # pragma: no cover - the probe's only extra requirement
    raise SystemExit(
        f"this probe needs numba ({error}); install it with: pip install numba"
    ) from None


def acting_pass(
    state: np.ndarray,
    mean: np.ndarray,
    inv_std: np.ndarray,
    clip: float,
    weights: tuple,
    biases: tuple,
    ln_weights: tuple,
    ln_biases: tuple,
    ln_eps: np.ndarray,
    rows_weight: np.ndarray,
    rows_bias: np.ndarray,
    reference: np.ndarray,
    targets: int,
) -> np.ndarray:
    """The deterministic aligned top-``k`` basis ``(m, k)`` float32 at one float32 ``state``.

    The arithmetic of ``PrecoderSnapshot._precoders`` and ``_aligned_one`` (float32 network,
    float64 eigensolves of ``G G^T`` and ``C^T C``), in one function for ``numba.njit``; NaNs
    where the numpy pass gives them (a ``k``-th eigenvalue or a polar Gram not positive).
    """
    bound = np.float32(clip)  # every scalar float32, or numba promotes h to float64
    h = (state - mean) * inv_std
    h = np.minimum(np.maximum(h, -bound), bound)
    for i in range(len(weights)):
        h = h @ weights[i] + biases[i]
        h = h - np.float32(h.mean())
        h = h / np.float32(np.sqrt((h * h).mean() + ln_eps[i]))
        h = np.maximum(h * ln_weights[i] + ln_biases[i], np.float32(0.0))
    rows = h @ rows_weight + rows_bias
    actions, k = reference.shape
    gain = rows.reshape(targets, actions).astype(np.float64)
    values, vectors = np.linalg.eigh(gain @ gain.T)  # ascending
    top_values = values[targets - k :]
    if not top_values[0] > 0.0:
        return np.full((actions, k), np.nan, np.float32)
    top = gain.T @ np.ascontiguousarray(vectors[:, targets - k :])
    b = top.T @ reference
    d = b / top_values.reshape(k, 1)
    gram, rotation = np.linalg.eigh(b.T @ d)
    if not gram[0] > 0.0:
        return np.full((actions, k), np.nan, np.float32)
    rotation = rotation * gram**-0.25
    return (top @ (d @ (rotation @ rotation.T))).astype(np.float32)


def compiled(cache: bool) -> Callable:
    return numba.njit(cache=cache, nogil=True)(acting_pass)


def compiled_precoders(kernel: Callable) -> Callable:
    """A ``PrecoderSnapshot._precoders`` that runs a full-rank model's one-state deterministic
    pass through ``kernel`` and every other call (dropout masks, a batch, a low-rank model)
    as before."""
    from jose_gym.dynamics.snapshot import PrecoderSnapshot

    original = PrecoderSnapshot._precoders
    arguments: dict[int, tuple] = {}

    def precoders(self, states: np.ndarray, masks) -> np.ndarray:
        if masks is not None or states.shape[0] != 1 or self._reference is None:
            return original(self, states, masks)
        if id(self) not in arguments:  # the snapshot is kept beside them: its id stays its own
            arguments[id(self)] = (self, pass_arguments(self))
        return kernel(np.ascontiguousarray(states[0]), *arguments[id(self)][1])[None]

    return precoders


def install_compiled(kernel: Callable) -> Callable:
    """Route every ``PrecoderSnapshot``'s one-state deterministic pass of a full-rank model
    through ``kernel`` (:func:`compiled_precoders`); returns the function that undoes it."""
    from jose_gym.dynamics.snapshot import PrecoderSnapshot

    original = PrecoderSnapshot._precoders
    PrecoderSnapshot._precoders = compiled_precoders(kernel)

    def undo() -> None:
        PrecoderSnapshot._precoders = original

    return undo


def training_loop(task: str, kernel: Callable, passes: int, rounds: int) -> None:
    """SB3 PPO (one env) on the latent id against its raw twin, numpy and compiled passes."""
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    import training_loop_throughput

    argv = ["--tasks", task, "--algos", "ppo", "--layouts", "single", "--ppo-n-steps", "1024"]
    argv += ["--rounds", str(rounds)]
    results: dict[str, list[float]] = {"numpy": [], "numba": []}
    for _ in range(passes):
        for name in results:
            undo = install_compiled(kernel) if name == "numba" else (lambda: None)
            try:
                (setting,) = training_loop_throughput.main(argv)
            finally:
                undo()
            results[name] += setting.round_ratios()
    for name, ratios in results.items():
        print(
            f"PPO one env, {name} pass: latent/raw per round median "
            f"{statistics.median(ratios):.3f} ({min(ratios):.3f}..{max(ratios):.3f}), "
            f"{len(ratios)} rounds"
        )


def pass_arguments(snapshot) -> tuple:
    """The snapshot's weights as :func:`acting_pass` takes them (after the state)."""
    layers = snapshot._layers
    clip = np.inf if snapshot._clip is None else float(snapshot._clip)
    return (
        snapshot._mean,
        snapshot._inv_std,
        clip,
        tuple(np.ascontiguousarray(layer.weight) for layer in layers),
        tuple(layer.bias for layer in layers),
        tuple(layer.ln_weight for layer in layers),
        tuple(layer.ln_bias for layer in layers),
        np.array([layer.ln_eps for layer in layers], np.float32),
        np.ascontiguousarray(snapshot._rows_weight),
        snapshot._rows_bias,
        np.ascontiguousarray(snapshot._reference, dtype=np.float64),
        snapshot._rows_bias.shape[0] // snapshot.action_dim,
    )


def shipped_wrapper(task: str):
    import gymnasium as gym

    import jose_gym  # noqa: F401  (registers the ids)
    from jose_gym.envs import latent_env_id
    from jose_gym.wrappers import find_jose_wrapper

    env = gym.make(latent_env_id(task))
    return env, find_jose_wrapper(env)


_IMPORT = "import time; t = time.perf_counter(); import numba; print(time.perf_counter() - t)"


def import_times(repeats: int) -> list[float]:
    """Wall time of ``import numba`` in ``repeats`` fresh interpreters."""
    times = []
    for _ in range(repeats):
        done = subprocess.run([sys.executable, "-c", _IMPORT], capture_output=True, text=True)
        times.append(float(done.stdout))
    return times


def _first_call(task: str, cache: bool) -> None:
    """In a fresh interpreter: print the wall time of the pass's first call."""
    _, wrapper = shipped_wrapper(task)
    snapshot = wrapper.manifold.online.snapshot
    state = np.zeros(snapshot.state_dim, np.float32)  # the types decide the compile
    arguments = pass_arguments(snapshot)
    kernel = compiled(cache)
    start = time.perf_counter()
    kernel(state, *arguments)
    print(f"{time.perf_counter() - start:.4f}")


def first_call_times(task: str, cache: bool, cache_dir: str, repeats: int) -> list[float]:
    """Wall time of the pass's first call in ``repeats`` fresh interpreters."""
    environment = dict(os.environ, NUMBA_CACHE_DIR=cache_dir)
    command = [sys.executable, os.path.abspath(__file__), "--task", task, "--first-call"]
    command += ["--cache"] if cache else []
    times = []
    for _ in range(repeats):
        done = subprocess.run(command, env=environment, capture_output=True, text=True)
        if done.returncode != 0:
            raise SystemExit(f"first-call probe failed:\n{done.stderr}")
        times.append(float(done.stdout.split()[-1]))
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--task", default="PenTwirl")
    parser.add_argument("--states", type=int, default=400)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--repeats", type=int, default=3, help="fresh interpreters per cost")
    parser.add_argument("--steps", type=int, default=1000, help="env steps a wrapper round")
    parser.add_argument("--loop", action="store_true", help="the SB3 PPO loop instead (4.)")
    parser.add_argument("--passes", type=int, default=2, help="--loop: passes of each side")
    parser.add_argument("--first-call", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--cache", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.first_call:
        _first_call(args.task, args.cache)
        return

    import gymnasium as gym
    import torch

    from jose_gym.envs import raw_env_id

    torch.set_num_threads(1)
    print(
        f"# numba {numba.__version__} acting pass probe on {args.task}; {platform.node()}, "
        f"{os.cpu_count()} cores, {datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC, "
        f"load average {os.getloadavg()[0]:.1f} at the start"
    )

    if args.loop:
        training_loop(args.task, compiled(False), args.passes, args.rounds)
        print(f"# load average {os.getloadavg()[0]:.1f} at the end")
        return

    # 1. import and compile, each in fresh interpreters
    with tempfile.TemporaryDirectory() as cache_dir:
        uncached = first_call_times(args.task, False, cache_dir, args.repeats)
        cold = first_call_times(args.task, True, cache_dir, 1)  # writes the cache
        warm = first_call_times(args.task, True, cache_dir, args.repeats)
    for label, times in (
        ("import numba", import_times(args.repeats)),
        ("first call, cache=False", uncached),
        ("first call, cache cold", cold),
        ("first call, cache warm", warm),
    ):
        print(f"{label:24s} median {statistics.median(times):6.2f} s  ({len(times)} runs)")

    # 2. CPU time per call, interleaved with the numpy pass
    env, wrapper = shipped_wrapper(args.task)
    manifold = wrapper.manifold
    snapshot, guard = manifold.online.snapshot, manifold.guard
    if not snapshot.orthonormal:
        parser.error(f"{args.task}'s shipped model is low rank: no top-k basis pass to probe")
    arguments = pass_arguments(snapshot)
    kernel = compiled(False)
    runs = {
        "numpy": lambda state: guard(snapshot(state[None]))[0],
        "numba": lambda state: guard(kernel(state, *arguments)[None])[0],
    }
    compare_passes(runs, env, wrapper, args.states, args.rounds)

    # 3. the wrapper's step against a raw one
    compiled_env, compiled_wrapper = shipped_wrapper(args.task)
    compiled_snapshot = compiled_wrapper.manifold.online.snapshot
    compiled_snapshot._precoders = types.MethodType(compiled_precoders(kernel), compiled_snapshot)
    envs = {"raw": gym.make(raw_env_id(args.task)), "shipped": env, "compiled": compiled_env}
    for seed, stepped in enumerate(envs.values()):
        stepped.reset(seed=seed)
        stepped.action_space.seed(seed)

    def per_step(stepped) -> float:
        actions = [stepped.action_space.sample() for _ in range(args.steps)]
        start = time.perf_counter()
        for action in actions:
            _, _, terminated, truncated, _ = stepped.step(action)
            if terminated or truncated:
                stepped.reset()
        return (time.perf_counter() - start) / args.steps

    ratios: dict[str, list[float]] = {"shipped": [], "compiled": []}
    for round_ in range(args.rounds + 1):
        order = list(envs) if round_ % 2 == 0 else list(reversed(envs))
        seconds = {name: per_step(envs[name]) for name in order}
        if round_ == 0:
            continue  # warm-up round
        for name in ratios:
            ratios[name].append(seconds[name] / seconds["raw"])
    for name, values in ratios.items():
        print(
            f"one env, {name:8s} x{statistics.median(values):.3f} a raw step "
            f"(per round {min(values):.3f}-{max(values):.3f})"
        )
    print(f"# load average {os.getloadavg()[0]:.1f} at the end")


if __name__ == "__main__":
    main()
