"""Single-file checkpoints of a :class:`ControlAffineDynamics` model.

The file is ``torch.save`` of a plain dict::

    {"format": "jose_gym.dynamics", "version": 1, "config": model.config,
     "dtype": "float32" | "float64", "state_dict": {...}, "metadata": {...}}

The state dict includes the running input normaliser. Files are written atomically (a
temporary file in the same directory, then ``os.replace``) and read with
``torch.load(weights_only=True)``, so loading never runs pickled code.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import torch

from jose_gym.atomic import atomic_write
from jose_gym.dynamics.network import ControlAffineDynamics

FORMAT_TAG = "jose_gym.dynamics"
FORMAT_VERSION = 1
_DTYPES = {"float32": torch.float32, "float64": torch.float64}


class DynamicsCheckpointError(ValueError):
    """A dynamics checkpoint is missing, unreadable or does not fit the caller's sizes.

    Subclasses ``ValueError``; the message names the problem and what to do about it.
    """


def _check_metadata(value: Any, where: str = "metadata") -> None:
    if value is None or isinstance(value, bool | int | float | str):
        return
    if isinstance(value, list | tuple):
        for i, v in enumerate(value):
            _check_metadata(v, f"{where}[{i}]")
        return
    if isinstance(value, dict):
        for k, v in value.items():
            if not isinstance(k, str):
                raise TypeError(f"{where} keys must be str, got {k!r}")
            _check_metadata(v, f"{where}[{k!r}]")
        return
    raise TypeError(
        f"{where} holds a {type(value).__name__}; metadata may only contain None, bool, int, "
        "float, str, lists and str-keyed dicts (convert it, e.g. with str() or .tolist())"
    )


def save_dynamics(
    model: ControlAffineDynamics, path: str | os.PathLike[str], *, metadata: dict | None = None
) -> Path:
    """Writes ``model`` (config, weights, normaliser) to ``path`` atomically.

    Args:
        model: The model to save.
        path: Destination file; missing parent directories are created.
        metadata: JSON-like extra information (e.g. env id, training steps).

    Returns:
        The path written.

    Example:
        >>> import tempfile, pathlib
        >>> model = ControlAffineDynamics(3, 2, 4, rank=2, hidden_sizes=(8,), dropout=(0.0,))
        >>> with tempfile.TemporaryDirectory() as d:
        ...     p = save_dynamics(model, pathlib.Path(d) / "dyn.pt", metadata={"steps": 0})
        ...     load_dynamics(p, state_dim=3).config == model.config
        True
    """
    if not isinstance(model, ControlAffineDynamics):
        raise TypeError(f"model must be a ControlAffineDynamics, got {type(model).__name__}")
    metadata = {} if metadata is None else metadata
    if not isinstance(metadata, dict):
        raise TypeError(f"metadata must be a dict or None, got {type(metadata).__name__}")
    _check_metadata(metadata)
    dtype_name = {v: k for k, v in _DTYPES.items()}.get(model.dtype)
    if dtype_name is None:
        raise ValueError(f"only float32 and float64 models can be saved, got {model.dtype}")
    payload = {
        "format": FORMAT_TAG,
        "version": FORMAT_VERSION,
        "config": model.config,
        "dtype": dtype_name,
        "state_dict": {k: v.detach().cpu().clone() for k, v in model.state_dict().items()},
        "metadata": metadata,
    }
    return atomic_write(path, lambda file: torch.save(payload, file))


def _read(path: Path, map_location: Any) -> dict:
    if not path.exists():
        raise DynamicsCheckpointError(
            f"no dynamics checkpoint at {path}: the file does not exist; check the path, or "
            "train a model and write it with save_dynamics"
        )
    if not path.is_file():
        raise DynamicsCheckpointError(f"{path} is not a file; pass the checkpoint file itself")
    try:
        payload = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as err:  # torch raises many types for bad files (RuntimeError, EOFError, ...)
        raise DynamicsCheckpointError(
            f"cannot read {path} as a torch checkpoint: the file is corrupted, truncated or not "
            f"written by torch.save ({type(err).__name__}: {err}); re-save it with save_dynamics"
        ) from err
    tag = payload.get("format") if isinstance(payload, dict) else None
    if tag != FORMAT_TAG:
        found = repr(tag) if isinstance(payload, dict) else f"a {type(payload).__name__}"
        raise DynamicsCheckpointError(
            f"{path} has the wrong format tag: expected {FORMAT_TAG!r}, found {found}; it is not a "
            "jose_gym dynamics checkpoint (write one with save_dynamics)"
        )
    version = payload.get("version")
    if version != FORMAT_VERSION or isinstance(version, bool):
        raise DynamicsCheckpointError(
            f"{path} has unknown format version {version!r}; this jose_gym reads version "
            f"{FORMAT_VERSION}: upgrade jose_gym or re-save the model with this version"
        )
    for key in ("config", "state_dict", "dtype"):
        if key not in payload:
            raise DynamicsCheckpointError(
                f"{path} lacks the {key!r} entry; the file is incomplete, re-save it with "
                "save_dynamics"
            )
    return payload


def load_dynamics(
    path: str | os.PathLike[str],
    *,
    state_dim: int | None = None,
    target_dim: int | None = None,
    action_dim: int | None = None,
    map_location: Any = "cpu",
) -> ControlAffineDynamics:
    """Reads a model written by :func:`save_dynamics` and checks its sizes.

    Args:
        path: Checkpoint file.
        state_dim: Expected state size (e.g. of the environment it will run on); ``None``
            skips the check. Likewise ``target_dim`` and ``action_dim``.
        map_location: Passed to ``torch.load``.

    Returns:
        The model, in the dtype it was saved in. Its ``metadata`` dict is attached as
        ``model.checkpoint_metadata``.

    Raises:
        DynamicsCheckpointError: Missing or unreadable file, wrong format tag, unknown version,
            or sizes that differ from the expected ones.

    Example:
        >>> try:
        ...     load_dynamics("no/such/file.pt", state_dim=24)
        ... except DynamicsCheckpointError as err:
        ...     print(str(err).split(":")[0])
        no dynamics checkpoint at no/such/file.pt
    """
    path = Path(path)
    payload = _read(path, map_location)
    config = payload["config"]
    if not isinstance(config, dict):
        raise DynamicsCheckpointError(
            f"{path} has a malformed config; re-save it with save_dynamics"
        )
    expected = {"state_dim": state_dim, "target_dim": target_dim, "action_dim": action_dim}
    problems = [
        f"{name}: expected {want}, found {config.get(name)!r}"
        for name, want in expected.items()
        if want is not None and config.get(name) != want
    ]
    if problems:
        raise DynamicsCheckpointError(
            f"{path} does not fit this setting ({'; '.join(problems)}); it was trained for a "
            "different body/observation layout: load the checkpoint trained for this "
            "environment, or train a new model"
        )
    dtype = _DTYPES.get(payload["dtype"])
    if dtype is None:
        raise DynamicsCheckpointError(
            f"{path} has unsupported dtype {payload['dtype']!r}; expected one of {list(_DTYPES)}"
        )
    try:
        model = ControlAffineDynamics(**config).to(dtype)
        model.load_state_dict(payload["state_dict"])
    except (TypeError, ValueError, RuntimeError) as err:
        raise DynamicsCheckpointError(
            f"{path} holds a config or weights this jose_gym cannot rebuild ({err}); re-save it "
            "with save_dynamics"
        ) from err
    if isinstance(map_location, str | torch.device):
        model = model.to(map_location)
    model.checkpoint_metadata = payload.get("metadata", {})
    return model
