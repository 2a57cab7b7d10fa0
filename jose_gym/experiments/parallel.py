"""The sub-envs of ``jose train --n-envs N``: N envs stepped in parallel, in their own processes.

Stable-Baselines3's algorithms take a Stable-Baselines3 ``VecEnv``, so the N sub-envs are a
:class:`ProcessVecEnv` (a ``SubprocVecEnv``, one worker process per sub-env, each holding the
whole per-env stack of :func:`~jose_gym.experiments.factory.make_env`); one env is an
:class:`InProcessVecEnv` (a ``DummyVecEnv``), which is exactly the run of one env from before
``--n-envs`` existed. Both add what a run needs on top:

- **Independent episode streams.** Sub-env ``i`` of a run seeded ``s`` numbers its episodes
  from :func:`sub_env_seed` ``(s, i)``: ``s`` itself for ``i = 0`` (one env: the run as
  before) and an independent ``SeedSequence`` stream for ``i > 0``. Stable-Baselines3's own
  ``s + i`` would give sub-env 1 of seed 0 the episodes of sub-env 0 of seed 1, so that runs of
  adjacent seeds would share most of their episodes.
- **Per-env calls with their errors.** :meth:`ProcessVecEnv.call_each` calls one method on
  every sub-env, each with its own arguments, in parallel (the episode snapshots of a
  checkpoint, the replays of a resume); an exception in a worker comes back as a
  :class:`SubEnvError` carrying its message, and a worker that died names itself and its exit
  code instead of a bare ``EOFError``.
- **A tolerant close**, also after a worker died or a Ctrl-C stopped them.

Workers start through the ``forkserver`` (``spawn`` where there is none), which imports
:mod:`jose_gym.experiments.factory` (torch, MuJoCo, MyoSuite, Stable-Baselines3) once; each worker
is forked from it ready to build its env, and runs torch on one thread. Like every
``spawn``/``forkserver`` user, a script that trains with ``n_envs > 1`` must keep its top level
under ``if __name__ == "__main__":`` (the ``jose`` command does).

Why not :func:`jose_gym.wrappers.vector.make_jose_vector_env` for latent ids, which shares one
precoder pass between the sub-envs? It is a Gymnasium ``VectorEnv`` with next-step autoreset behind
one shared manifold: (1) Stable-Baselines3 needs its own ``VecEnv`` with same-step autoreset and
``terminal_observation``; :class:`~jose_gym.wrappers.sb3_vec_env.SB3VecEnv` now gives one over it
(with masked resets), but jose train would still lose what (2) and (3) say;
(2) the shared manifold draws every sub-env's Thompson samples from one random stream, so one
sub-env can no longer be rebuilt alone from its ``(seed, episode, actions)``
(:class:`~jose_gym.experiments.episodes.ReplayableEpisodes`), which is what makes a resume exact;
(3) the batched pass runs in the one main process that also trains the agent, while here each worker
evaluates its own sub-env's precoder on its own core (the frozen manifold adds about a quarter to a
MyoHand physics step, the batched pass saves about a seventh of that: ``benchmarks/RESULTS.md``,
wrapper overhead).

Example:
    >>> import functools
    >>> from jose_gym.experiments.factory import make_env
    >>> envs = InProcessVecEnv([functools.partial(make_env, "MuscleFinger", "sac")] * 2)
    >>> envs.seed(7)[0], envs.seed(7)[1] == sub_env_seed(7, 1) != 8
    (7, True)
    >>> _ = envs.reset()
    >>> [snapshot["seed"] == sub_env_seed(7, i) for i, snapshot in
    ...  enumerate(envs.call_each("snapshot"))]
    [True, True]
"""

from __future__ import annotations

import multiprocessing
import multiprocessing.connection
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

__all__ = ["InProcessVecEnv", "ProcessVecEnv", "SubEnvError", "make_sub_envs", "sub_env_seed"]

PRELOAD = ("__main__", "jose_gym.experiments.factory")
"""Modules the forkserver imports once, before it forks the workers (``__main__`` is
multiprocessing's own default)."""


def sub_env_seed(seed: int, index: int) -> int:
    """The first seed of sub-env ``index`` of a run seeded ``seed`` (module docs).

    Example:
        >>> sub_env_seed(3, 0), sub_env_seed(3, 1) == sub_env_seed(3, 1) != sub_env_seed(4, 0)
        (3, True)
    """
    if index == 0:
        return int(seed)
    # The third word keeps these streams apart from episode_seed(seed, index)'s
    return int(np.random.SeedSequence([int(seed), int(index), 0x5EB]).generate_state(1)[0])


class SubEnvError(RuntimeError):
    """A sub-env's method raised in its worker process, or the worker stopped."""


class _IndependentSeeds:
    """``seed(s)`` seeds sub-env ``i`` with :func:`sub_env_seed` ``(s, i)`` at the next reset."""

    num_envs: int
    _seeds: list[int | None]

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        if seed is None:  # a random seed, as Stable-Baselines3's VecEnv draws one
            seed = int(np.random.randint(0, np.iinfo(np.uint32).max, dtype=np.uint32))  # noqa: NPY002
        self._seeds = [sub_env_seed(seed, index) for index in range(self.num_envs)]
        return self._seeds


class InProcessVecEnv(_IndependentSeeds, DummyVecEnv):
    """Sub-envs stepped one after the other in this process (one env: ``jose train``'s default).

    Args:
        env_fns: One function per sub-env that builds it.
    """

    def call_each(self, name: str, args: Sequence[tuple[Any, ...]] | None = None) -> list[Any]:
        """``sub_env.name(*args[i])`` on every sub-env ``i`` (no arguments if ``args`` is None);
        an exception propagates as it is."""
        args = [()] * self.num_envs if args is None else list(args)
        return [
            env.get_wrapper_attr(name)(*call) for env, call in zip(self.envs, args, strict=True)
        ]


class _Calls(gym.Wrapper):
    """The top of a worker's env: runs a method and returns its exception as a message."""

    def jose_call(self, name: str, *args: Any) -> tuple[bool, Any]:
        try:
            return True, self.env.get_wrapper_attr(name)(*args)
        except Exception as error:  # sent back to the main process, which raises it
            return False, f"{type(error).__name__}: {error}"


class _WorkerEnv:
    """Builds a worker's env (picklable): one torch thread, then :class:`_Calls` on top."""

    def __init__(self, make: Callable[[], gym.Env]) -> None:
        self.make = make

    def __call__(self) -> gym.Env:
        torch.set_num_threads(1)  # N workers share the machine's cores
        return _Calls(self.make())


def _start_method() -> str:
    if "forkserver" in multiprocessing.get_all_start_methods():
        multiprocessing.get_context("forkserver").set_forkserver_preload(list(PRELOAD))
        return "forkserver"
    return "spawn"


class ProcessVecEnv(_IndependentSeeds, SubprocVecEnv):
    """Sub-envs stepped in parallel, one worker process each (module docs).

    Args:
        env_fns: One picklable (cloudpickle) function per sub-env that builds it.
        start_method: A multiprocessing start method; default ``forkserver`` (with
            :data:`PRELOAD`), ``spawn`` where there is none.
    """

    def __init__(
        self, env_fns: Sequence[Callable[[], gym.Env]], start_method: str | None = None
    ) -> None:
        try:
            super().__init__(
                [_WorkerEnv(fn) for fn in env_fns], start_method=start_method or _start_method()
            )
        except (EOFError, OSError) as error:  # a worker died building its env
            stopped = self._stopped(error)
            for process in getattr(self, "processes", []):
                process.terminate()
            raise stopped from error

    def _stopped(self, error: BaseException) -> BaseException:
        """What to raise for a broken pipe: a :class:`SubEnvError` naming the workers that
        died, or ``KeyboardInterrupt`` when they all left cleanly (a Ctrl-C reaches the
        workers too, and one may stop before this process sees its own)."""
        processes = getattr(self, "processes", [])
        if processes:  # a broken pipe can come before the exit is known (the forkserver reaps)
            multiprocessing.connection.wait([p.sentinel for p in processes], timeout=2.0)
        dead = [(i, p) for i, p in enumerate(processes) if not p.is_alive()]
        if dead and all(process.exitcode == 0 for _, process in dead):
            return KeyboardInterrupt()
        who = ", ".join(f"sub-env {i} (pid {p.pid}, exit code {p.exitcode})" for i, p in dead)
        return SubEnvError(
            f"{who or 'a sub-env process'} stopped ({type(error).__name__}); a traceback of "
            "the worker, if it left one, is printed above"
        )

    def step_async(self, actions: np.ndarray) -> None:
        try:
            super().step_async(actions)
        except OSError as error:  # BrokenPipeError: a worker is gone
            raise self._stopped(error) from error

    def step_wait(self) -> Any:
        try:
            return super().step_wait()
        except (EOFError, OSError) as error:
            self.waiting = False
            raise self._stopped(error) from error

    def call_each(self, name: str, args: Sequence[tuple[Any, ...]] | None = None) -> list[Any]:
        """``sub_env.name(*args[i])`` on every sub-env ``i`` at once, each in its worker.

        Raises:
            SubEnvError: If the method raised in a worker (its message, the first sub-env's
                that failed) or a worker stopped.
        """
        args = [()] * self.num_envs if args is None else list(args)
        if len(args) != self.num_envs:
            raise ValueError(f"{len(args)} argument tuples for {self.num_envs} sub-envs")
        try:
            for remote, call in zip(self.remotes, args, strict=True):
                remote.send(("env_method", ("jose_call", (name, *call), {})))
            results = [remote.recv() for remote in self.remotes]
        except (EOFError, OSError) as error:
            raise self._stopped(error) from error
        for index, (ok, value) in enumerate(results):
            if not ok:
                raise SubEnvError(f"sub-env {index}: {value}")
        return [value for _, value in results]

    def close(self) -> None:
        """Stop the workers; one that died already, or a pipe a Ctrl-C broke, is no error."""
        if self.closed:
            return
        try:
            super().close()
        except (EOFError, OSError):
            for process in self.processes:
                if process.is_alive():
                    process.terminate()
                process.join()
            self.closed = True


def make_sub_envs(
    env_fns: Sequence[Callable[[], gym.Env]], *, processes: bool | None = None
) -> InProcessVecEnv | ProcessVecEnv:
    """The sub-envs built by ``env_fns``: in worker processes, or in this one.

    Args:
        env_fns: One function per sub-env.
        processes: Whether to run them in processes; default: when there is more than one.
    """
    if processes is None:
        processes = len(env_fns) > 1
    return ProcessVecEnv(env_fns) if processes else InProcessVecEnv(list(env_fns))
