"""Which dynamics checkpoint an analysis reads, and the manifold rank it measures.

``--dynamics`` of ``jose analyze`` takes a checkpoint path or the name of a shipped one
(:func:`jose_gym.pretrained.available`, e.g. ``"pentwirl_rank15"``); without it, the task's
shipped checkpoint, the one ``gymnasium.make("JoSE-<task>-v0", pretrained=True)`` acts on.

Example:
    >>> resolve_checkpoint(None, "PenTwirl").name
    'pentwirl_rank15.pt'
    >>> resolve_checkpoint("baoding_rank15", "Baoding").name
    'baoding_rank15.pt'
"""

from __future__ import annotations

import os
from pathlib import Path

from jose_gym.dynamics import ControlAffineDynamics
from jose_gym.envs.registration import pretrained_name, resolve_task
from jose_gym.pretrained import available, pretrained_path

__all__ = ["analysis_rank", "resolve_checkpoint", "shipped_checkpoint"]


def shipped_checkpoint(task: str) -> str | None:
    """Name of the checkpoint that ships for ``task``'s body, or ``None``.

    Example:
        >>> shipped_checkpoint("JoSE-Reorient100-v0"), shipped_checkpoint("MuscleFinger")
        ('reorient_rank15', 'musclefinger_rank3')
    """
    return pretrained_name(resolve_task(task))


def resolve_checkpoint(dynamics: str | os.PathLike[str] | None, task: str) -> Path:
    """The checkpoint file an analysis of ``task`` reads (module docs).

    Args:
        dynamics: A path, a shipped name, or ``None`` for the task's shipped checkpoint.
        task: The task (name or id).

    Returns:
        The path (not yet loaded: :func:`~jose_gym.dynamics.load_dynamics` checks it).

    Raises:
        ValueError: If ``dynamics`` is neither an existing file nor a shipped name, or it is
            ``None`` and no checkpoint ships for the task.
    """
    if dynamics is None:
        name = shipped_checkpoint(task)
        if name is None:
            raise ValueError(
                f"no pretrained manifold ships for {task}: pass --dynamics PATH (jose pretrain "
                f"{task} writes one)"
            )
        return pretrained_path(name)
    path = Path(dynamics)
    if path.is_file():
        return path
    if str(dynamics) in available():
        return pretrained_path(str(dynamics))
    raise ValueError(
        f"--dynamics {dynamics}: no such file, and no shipped checkpoint of that name "
        f"(shipped: {', '.join(available())}); give a checkpoint path or one of those names"
    )


def analysis_rank(model: ControlAffineDynamics, rank: int | None, default: int) -> int | None:
    """The manifold rank to measure: a low-rank model's own (``None``); else ``rank`` or
    ``default`` (the task's latent rank).

    Raises:
        ValueError: If ``rank`` is given for a low-rank model of another rank, or is beyond a
            full-rank model's ``min(n, m)``.

    Example:
        >>> model = ControlAffineDynamics(3, 2, 4, rank=None, hidden_sizes=(8,), dropout=(0.1,))
        >>> analysis_rank(model, None, 1)
        1
    """
    if model.rank is not None:
        if rank is not None and rank != model.rank:
            raise ValueError(
                f"the model has rank {model.rank}: drop --rank or pass --rank {model.rank}"
            )
        return None
    k = default if rank is None else rank
    limit = min(model.target_dim, model.action_dim)
    if not 1 <= k <= limit:
        raise ValueError(f"--rank {k} must lie in [1, {limit}] for this full-rank model")
    return k
