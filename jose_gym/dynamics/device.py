"""Which torch device a dynamics model trains on: one resolver for every place that takes one.

JoSEPi (Stable-Baselines3's ``device``), :func:`~jose_gym.dynamics.pretraining.pretrain_dynamics`
(``jose pretrain --device``) and the wrappers' online learner (the
:class:`~jose_gym.manifold.ManifoldConfig` field ``device``) all read a device name through
:func:`resolve_device`, so that a name means the same everywhere and a device this machine
lacks is one clear error when the object is built, not a CUDA error deep inside a training
round. The names are ``"auto"`` (CUDA when present, else the CPU, as Stable-Baselines3 and
``jose train`` read it), ``"cpu"``, ``"cuda"`` (the current CUDA device) and ``"cuda:N"``.

Stable-Baselines3's own ``get_device`` is not used: it turns ``"cuda"`` on a machine without
CUDA into the CPU without a word, so a run asked for on a GPU would run, ten times slower, on
the CPU.

Example:
    >>> resolve_device("cpu")
    device(type='cpu')
    >>> device_name("cuda:1")  # the name only is checked: no device needed
    'cuda:1'
    >>> device_name("gpu")
    Traceback (most recent call last):
    ...
    ValueError: device 'gpu' is not a device name; use 'auto', 'cpu', 'cuda' or 'cuda:N'
"""

from __future__ import annotations

import torch

__all__ = ["DEVICE_NAMES", "device_name", "resolve_device"]

DEVICE_NAMES = ("auto", "cpu", "cuda", "cuda:N")
"""The device names :func:`resolve_device` reads (``N``: a CUDA device index)."""

_TYPES = ("cpu", "cuda")


def _unknown(value: object) -> ValueError:
    names = ", ".join(repr(name) for name in DEVICE_NAMES[:-1])
    return ValueError(f"device {value!r} is not a device name; use {names} or 'cuda:N'")


def device_name(device: str | torch.device) -> str:
    """The canonical name of ``device``, checked as a name only (whatever this machine has).

    Configurations (:class:`~jose_gym.manifold.ManifoldConfig`, a run's ``run.json``) keep a
    device as this string, so that they stay JSON and can be read on another machine; the
    device itself is looked for when a model is put on it (:func:`resolve_device`).

    Args:
        device: ``"auto"``, ``"cpu"``, ``"cuda"``, ``"cuda:N"`` or a :class:`torch.device`
            of those types.

    Returns:
        The name, e.g. ``"cuda:0"`` for ``torch.device("cuda", 0)``.

    Raises:
        ValueError: For anything else (the message lists the names).
        TypeError: For a value that is neither a string nor a :class:`torch.device`.
    """
    if isinstance(device, torch.device):
        name = str(device)
    elif isinstance(device, str):
        name = device.strip().lower()
    else:
        raise TypeError(
            f"device must be a str or torch.device, got {type(device).__name__} {device!r}"
        )
    if name == "auto":
        return name
    try:
        parsed = torch.device(name)
    except RuntimeError:
        raise _unknown(device) from None
    if parsed.type not in _TYPES or (parsed.type == "cpu" and parsed.index not in (None, 0)):
        raise _unknown(device)
    return "cpu" if parsed.type == "cpu" else str(parsed)


def _cuda_missing(name: str) -> ValueError:
    if torch.version.cuda is None:
        why = f"this torch ({torch.__version__}) is a CPU-only build"
    else:
        why = (
            f"this torch is built for CUDA {torch.version.cuda} but finds no usable GPU "
            "(check the driver with nvidia-smi, and CUDA_VISIBLE_DEVICES)"
        )
    return ValueError(
        f"device {name!r} was asked for but torch.cuda.is_available() is False: {why}; install "
        "a CUDA build of torch or pass device='cpu'"
    )


def resolve_device(device: str | torch.device = "auto") -> torch.device:
    """The :class:`torch.device` that ``device`` names on this machine, checked to be there.

    Args:
        device: ``"auto"`` (CUDA when ``torch.cuda.is_available()``, else the CPU),
            ``"cpu"``, ``"cuda"`` (the current CUDA device), ``"cuda:N"``, or a
            :class:`torch.device`.

    Returns:
        The device; a CUDA device always with its index (``cuda:0``, not ``cuda``), so that
        it compares equal to the ``device`` of the tensors put on it.

    Raises:
        ValueError: For a name that is not a device (:func:`device_name`), or a device this
            machine lacks; the message says how to get it or to pass ``device='cpu'``.

    Example:
        >>> import torch
        >>> resolve_device("auto") == (
        ...     torch.device("cuda", torch.cuda.current_device())
        ...     if torch.cuda.is_available() else torch.device("cpu"))
        True
    """
    name = device_name(device)
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    parsed = torch.device(name)
    if parsed.type == "cpu":
        return torch.device("cpu")
    if not torch.cuda.is_available():
        raise _cuda_missing(name)
    count = torch.cuda.device_count()
    index = torch.cuda.current_device() if parsed.index is None else parsed.index
    if index >= count:
        raise ValueError(
            f"device {name!r} was asked for but torch.cuda.device_count() is {count} (devices "
            f"cuda:0 to cuda:{count - 1}; CUDA_VISIBLE_DEVICES may hide others); pass one of "
            "those, or device='cpu'"
        )
    return torch.device("cuda", index)
