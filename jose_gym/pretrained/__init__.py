"""Dynamics checkpoints shipped with jose_gym, by name.

Each file ``<name>.pt`` in this folder is a model ``jose pretrain`` makes (see ``README.md``
here: the MyoHand bodies' are the physics benchmark's models, bitwise those of their recorded
commands); its metadata (``load_dynamics(path).checkpoint_metadata``) records the task id, the
exact command, the play and training settings and the held-out NLL. Pass the path to the
latent envs to start from a learned manifold instead of a random one.

Example:
    >>> "pentwirl_rank15" in available()
    True
    >>> pretrained_path("pentwirl_rank15").name
    'pentwirl_rank15.pt'
    >>> import gymnasium as gym, jose_gym
    >>> env = gym.make(
    ...     "JoSE-PenTwirl-v0", dynamics=pretrained_path("pentwirl_rank15"), learn=False
    ... )
"""

from __future__ import annotations

import difflib
from pathlib import Path

import numpy as np

__all__ = [
    "STATIC_SUBSPACES",
    "available",
    "load_static_basis",
    "pretrained_path",
    "static_basis_path",
]

_FOLDER = Path(__file__).resolve().parent
_SUFFIX = ".pt"

STATIC_SUBSPACES = ("frechet", "pca")
"""The static subspaces shipped beside a manifold, ``<name>_<kind>.npy`` (``m x k``, orthonormal):
``"frechet"``, the manifold frozen at its chordal Fréchet mean over play states of its body
(the one fixed subspace nearest the manifold); ``"pca"``, the top-``k`` principal directions of
those play commands. ``benchmarks/ship_static_bases.py`` makes them; ``<name>_<kind>.json``
beside each records the play, the states and the command."""


def available() -> tuple[str, ...]:
    """Names of the shipped checkpoints, sorted (file names without ``.pt``).

    Example:
        >>> all(isinstance(name, str) for name in available())
        True
    """
    return tuple(sorted(path.stem for path in _FOLDER.glob(f"*{_SUFFIX}") if path.is_file()))


def pretrained_path(name: str) -> Path:
    """Path of a shipped dynamics checkpoint, for :func:`jose_gym.dynamics.load_dynamics`.

    Args:
        name: A name from :func:`available`, e.g. ``"pentwirl_rank15"``.

    Returns:
        The absolute path of ``<name>.pt`` in this package.

    Raises:
        TypeError: If ``name`` is not a str.
        ValueError: If no checkpoint has that name; the message lists the available names
            and close matches.

    Example:
        >>> pretrained_path("pentwirl")  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        ValueError: no pretrained checkpoint named 'pentwirl'; did you mean 'pentwirl_rank15'? ...
    """
    if not isinstance(name, str):
        raise TypeError(f"name must be a str such as 'pentwirl_rank15', got {type(name).__name__}")
    names = available()
    if name in names:
        return _FOLDER / f"{name}{_SUFFIX}"
    stem = name.removesuffix(_SUFFIX)
    close = difflib.get_close_matches(stem, names, n=3, cutoff=0.5)
    close += [n for n in names if stem and n.startswith(stem) and n not in close]
    hint = f"did you mean {' or '.join(repr(n) for n in close)}? " if close else ""
    listing = ", ".join(names) if names else "none (the package data is missing)"
    raise ValueError(
        f"no pretrained checkpoint named {name!r}; {hint}available: {listing} "
        "(see jose_gym.pretrained.available())"
    )


def static_basis_path(name: str, kind: str) -> Path:
    """Path of the static subspace ``kind`` shipped beside the manifold ``name``.

    Args:
        name: A name from :func:`available`, e.g. ``"keyturn_rank15"``.
        kind: One of :data:`STATIC_SUBSPACES`.

    Returns:
        The absolute path of ``<name>_<kind>.npy`` in this package.

    Raises:
        ValueError: On an unknown manifold or kind, or when no such basis ships.

    Example:
        >>> static_basis_path("keyturn_rank15", "frechet").name
        'keyturn_rank15_frechet.npy'
    """
    pretrained_path(name)  # validates the name
    if kind not in STATIC_SUBSPACES:
        raise ValueError(f"unknown static subspace {kind!r}; use one of {STATIC_SUBSPACES}")
    path = _FOLDER / f"{name}_{kind}.npy"
    if not path.is_file():
        shipped = sorted(p.stem for p in _FOLDER.glob("*.npy"))
        raise ValueError(
            f"no {kind} subspace ships for {name!r} (shipped: {', '.join(shipped) or 'none'}); "
            f"make one with benchmarks/ship_static_bases.py --manifold {name}"
        )
    return path


def load_static_basis(name: str, kind: str) -> np.ndarray:
    """The static subspace ``kind`` of the manifold ``name``: an orthonormal ``(m, k)`` array.

    Example:
        >>> load_static_basis("keyturn_rank15", "frechet").shape
        (39, 15)
    """
    return np.load(static_basis_path(name, kind), allow_pickle=False)
