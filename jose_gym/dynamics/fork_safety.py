"""One torch thread in processes forked from a jose_gym process.

Gymnasium's ``AsyncVectorEnv`` (and ``gymnasium.make_vec(..., vectorization_mode="async")``)
forks its workers by default. Once torch's intra-op thread pool has run in the parent (any
op large enough to go parallel, such as building a JoSE env's dynamics model), a forked child
inherits the pool's state but not its threads: the child's first parallel torch op waits in
OpenMP's barrier for threads that do not exist, and the vector env's ``reset()`` never returns.

Importing :mod:`jose_gym.dynamics` registers :func:`limit_torch_threads_in_child` with
:func:`os.register_at_fork`, so every forked child starts with one torch thread, as
PyTorch's own ``DataLoader`` workers do: parallel ops then run inline, and several worker
processes do not oversubscribe the cores anyway. The parent's setting is untouched; a child
may raise its thread count again with ``torch.set_num_threads``.
"""

from __future__ import annotations

import os

import torch

__all__ = ["limit_torch_threads_in_child"]


def limit_torch_threads_in_child() -> None:
    """Set one torch intra-op thread (called in each forked child; see the module docstring)."""
    torch.set_num_threads(1)


if hasattr(os, "register_at_fork"):  # POSIX
    os.register_at_fork(after_in_child=limit_torch_threads_in_child)
