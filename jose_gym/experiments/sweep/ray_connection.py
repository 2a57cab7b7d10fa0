"""Connect to Ray: check a cluster's address, or start a local Ray whose workers keep the
driver's niceness.

:func:`check_ray_address` refuses an address whose port does not answer (``ray.init`` would
retry for minutes); ``_start_ray`` connects to a cluster or starts a local Ray with
``jobs`` CPUs and no dashboard.
"""

from __future__ import annotations

import contextlib
import logging
import os
import re
import socket
from collections.abc import Iterator

from jose_gym.experiments.sweep.matrix import SweepError

__all__ = ["check_ray_address"]

RAY_CONNECT_TIMEOUT = 5.0
"""Seconds :func:`check_ray_address` waits for a cluster's port to answer."""


def check_ray_address(address: str, timeout: float = RAY_CONNECT_TIMEOUT) -> None:
    """Refuse a ``HOST:PORT`` or ``ray://HOST:PORT`` Ray address whose port does not answer.

    Why: ``ray.init`` on an unreachable address retries for minutes before it fails. ``auto``
    (a node of a running cluster finds it itself) and other forms are left to Ray.

    Raises:
        SweepError: The port refuses or does not answer within ``timeout`` seconds.

    Example:
        >>> check_ray_address("127.0.0.1:1")  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        jose_gym.experiments.sweep.matrix.SweepError: no Ray cluster answers at 127.0.0.1:1 (...
    """
    match = re.fullmatch(r"(?:ray://)?\[?([^\]/]+?)\]?:(\d+)", address)
    if match is None:
        return
    host, port = match.group(1), int(match.group(2))
    try:
        with socket.create_connection((host, port), timeout=timeout):
            pass
    except OSError as error:
        raise SweepError(
            f"no Ray cluster answers at {address} ({error.__class__.__name__}: {error}); start "
            "one there (ray start --head --port=6379; Ray Client listens on 10001), or give "
            "--address auto on a node of a running cluster, or leave --address out for a "
            "local Ray"
        ) from error


RAY_WORKER_NICENESS = "RAY_worker_niceness"
"""The setting a local Ray's raylet reads: the niceness it adds to every worker's (its own)."""


@contextlib.contextmanager
def _workers_at_driver_niceness() -> Iterator[None]:
    """Start a local Ray whose workers, and so the trials, run at the driver's niceness.

    Why: the raylet adds its ``worker_niceness`` (15 by default) to every worker process, so
    the trials of a local sweep ran at nice 15 to 19 and any other process on the machine (a
    test run, an editor's indexer) took their cores: two KeyTurn trials fell from about 85 to
    33 env steps/s beside one niced pytest. A cluster's raylets are started by ``ray start``,
    which reads the same variable: set ``RAY_worker_niceness=0`` there. An explicit
    ``RAY_worker_niceness`` in the environment is kept.
    """
    previous = os.environ.get(RAY_WORKER_NICENESS)
    if previous is None:
        os.environ[RAY_WORKER_NICENESS] = "0"  # an increment over the raylet's, the driver's
    try:
        yield
    finally:
        if previous is None:
            os.environ.pop(RAY_WORKER_NICENESS, None)


def _start_ray(address: str | None, jobs: int | None) -> bool:
    """Connect to Ray (or start a local one); returns whether this call started it."""
    import ray

    if address is not None:  # first: also when this process already holds a Ray
        check_ray_address(address)
    if ray.is_initialized():
        return False
    if address is None:
        with _workers_at_driver_niceness():
            ray.init(
                num_cpus=jobs or os.cpu_count() or 1,
                include_dashboard=False,
                logging_level=logging.WARNING,
                log_to_driver=False,
            )
    else:
        ray.init(address=address, logging_level=logging.WARNING, log_to_driver=False)
    return True
