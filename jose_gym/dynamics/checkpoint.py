"""Single-file checkpoints of a :class:`ControlAffineDynamics` model.

The file is ``torch.save`` of a plain dict::

    {"format": "jose_gym.dynamics", "version": 1, "config": model.config,
     "dtype": "float32" | "float64", "state_dict": {...}, "metadata": {...},
     "checksum": {"sha256": "..."}}

The state dict includes the running input normaliser. Files are written atomically (a
temporary file in the same directory, then ``os.replace``) and read with
``torch.load(weights_only=True)``, so loading never runs pickled code.

Integrity. ``torch.load`` reads a file whose tensor bytes were flipped without a word, so
:func:`save_dynamics` records a SHA-256 checksum (:func:`payload_checksum`) of the config,
the dtype, the metadata and every tensor (name, dtype, shape and bytes), and
:func:`load_dynamics` recomputes it: a damaged file is refused, naming the file. Files
written before the checksum existed (the checkpoints shipped under
:mod:`jose_gym.pretrained` among them) have no ``checksum`` entry and still load. Whatever
the file, every floating tensor must be finite, every weight at most :data:`MAX_ABS_WEIGHT`
in magnitude and every normaliser statistic at most :data:`MAX_ABS_STATISTIC`; the same
test runs before saving, so a file that would be refused is never written.

Example:
    >>> import tempfile, pathlib
    >>> model = ControlAffineDynamics(3, 2, 4, rank=2, hidden_sizes=(8,), dropout=(0.0,))
    >>> with torch.no_grad():
    ...     _ = model.head.weight.fill_(float("nan"))
    >>> try:
    ...     save_dynamics(model, pathlib.Path(tempfile.mkdtemp()) / "nan.pt")
    ... except DynamicsCheckpointError as err:
    ...     print(str(err).split(": ")[1].split(";")[0])
    head.weight holds 128 non-finite value(s) (NaN or inf) of 128
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import torch

from jose_gym.atomic import atomic_write
from jose_gym.dynamics.network import ControlAffineDynamics

__all__ = [
    "FORMAT_TAG",
    "FORMAT_VERSION",
    "MAX_ABS_STATISTIC",
    "MAX_ABS_WEIGHT",
    "DynamicsCheckpointError",
    "load_dynamics",
    "payload_checksum",
    "save_dynamics",
]

FORMAT_TAG = "jose_gym.dynamics"
FORMAT_VERSION = 1
_DTYPES = {"float32": torch.float32, "float64": torch.float64}

MAX_ABS_WEIGHT = 1e6
"""Largest magnitude a trained weight (a parameter of the network) may have.

Trained weights of these models are of order 1 (the shipped checkpoints' largest is about 6):
the inputs are normalised and clipped to ``[-10, 10]``, and Adam moves a weight by at most
about the learning rate per step, so even a million steps at the project's rates (1e-3 to
3e-3) leave it within a few thousand of its start. A weight of 1e6 or more therefore means a
diverged optimiser or a damaged file, and would make the model useless anyway: through three
layers it scales the outputs by about 1e18 and the Gram matrix of the precoder by 1e36, at
the edge of float32's range (3.4e38), so the manifold would be infinite or collapsed."""

MAX_ABS_STATISTIC = 1e15
"""Largest magnitude a statistic of the input normaliser (a buffer: running mean, variance,
transition count) may have. Far looser than :data:`MAX_ABS_WEIGHT` since the count of
transitions grows without bound in a long run and a state's variance is in its own units;
1e15 is still beyond any physical state (a velocity variance of 1e15 is 3e7 rad/s) and beyond
any number of transitions a run can collect, so a larger value means a damaged file."""


class DynamicsCheckpointError(ValueError):
    """A dynamics checkpoint is missing, unreadable, damaged or does not fit the caller.

    Subclasses ``ValueError``; the message names the file, the problem and what to do.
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


def payload_checksum(
    config: Mapping[str, Any],
    dtype: str,
    metadata: Mapping[str, Any],
    state_dict: Mapping[str, torch.Tensor],
) -> str:
    """SHA-256 (hex) of a checkpoint's payload: what :func:`save_dynamics` records.

    Covers the config, dtype and metadata (as canonical JSON) and every tensor of the state
    dict in name order: its name, dtype, shape and raw bytes. Anything else in the file
    (torch's zip layout) may change between torch versions without changing the checksum.

    Example:
        >>> len(payload_checksum({}, "float32", {}, {"w": torch.zeros(2)}))
        64
    """
    digest = hashlib.sha256()
    header = json.dumps([config, dtype, metadata], sort_keys=True, allow_nan=True)
    digest.update(header.encode())
    for name in sorted(state_dict):
        tensor = state_dict[name].detach().cpu().contiguous()
        digest.update(f"\0{name}\0{tensor.dtype}\0{tuple(tensor.shape)}\0".encode())
        digest.update(tensor.reshape(-1).view(torch.uint8).numpy())
    return digest.hexdigest()


def _value_problem(model: ControlAffineDynamics, state_dict: Mapping[str, torch.Tensor]) -> str:
    """What is wrong with the values of ``state_dict`` (``""`` if nothing): the first tensor
    that is not finite, or is beyond :data:`MAX_ABS_WEIGHT` / :data:`MAX_ABS_STATISTIC`."""
    parameters = {name for name, _ in model.named_parameters()}
    for name, tensor in state_dict.items():
        if not tensor.is_floating_point() or tensor.numel() == 0:
            continue
        finite = torch.isfinite(tensor)
        if not bool(finite.all()):
            bad = int((~finite).sum())
            return f"{name} holds {bad} non-finite value(s) (NaN or inf) of {tensor.numel()}"
        bound, what = (
            (MAX_ABS_WEIGHT, "weight") if name in parameters else (MAX_ABS_STATISTIC, "statistic")
        )
        largest = float(tensor.detach().abs().max())
        if largest > bound:
            return f"{name} holds a {what} of magnitude {largest:.3g}, beyond the bound {bound:.0e}"
    return ""


def save_dynamics(
    model: ControlAffineDynamics, path: str | os.PathLike[str], *, metadata: dict | None = None
) -> Path:
    """Writes ``model`` (config, weights, normaliser) and its checksum to ``path`` atomically.

    Args:
        model: The model to save; its weights must be finite and within :data:`MAX_ABS_WEIGHT`
            (module docs), else nothing is written.
        path: Destination file; missing parent directories are created.
        metadata: JSON-like extra information (e.g. ``task``, the env id, training steps).
            A ``task`` entry lets :func:`load_dynamics` refuse the file for another task.

    Returns:
        The path written.

    Raises:
        DynamicsCheckpointError: If a weight is not finite or is beyond the bound.
        TypeError: If ``model`` or ``metadata`` is of the wrong type.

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
    state_dict = {k: v.detach().cpu().clone() for k, v in model.state_dict().items()}
    problem = _value_problem(model, state_dict)
    if problem:
        raise DynamicsCheckpointError(
            f"refusing to save the model to {path}: {problem}; load_dynamics would refuse the "
            "file. The model has diverged: save an earlier state, or retrain it (a lower "
            "learning rate)"
        )
    config = model.config
    payload = {
        "format": FORMAT_TAG,
        "version": FORMAT_VERSION,
        "config": config,
        "dtype": dtype_name,
        "state_dict": state_dict,
        "metadata": metadata,
        "checksum": {"sha256": payload_checksum(config, dtype_name, metadata, state_dict)},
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
        cause = " ".join(f"{type(err).__name__}: {err}".split())
        raise DynamicsCheckpointError(
            f"cannot read {path} as a torch checkpoint: the file is corrupted, truncated or not "
            f"written by torch.save ({cause}); re-save it with save_dynamics"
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
    _verify_checksum(path, payload)
    return payload


def _damaged(path: Path, what: str) -> DynamicsCheckpointError:
    return DynamicsCheckpointError(
        f"{path} is damaged: {what}; the file changed after save_dynamics wrote it (a disk or "
        "copy error, or an edit): copy it again from its source, or retrain the model"
    )


def _verify_checksum(path: Path, payload: dict) -> None:
    """Compare the recorded checksum, if the file has one (older files do not)."""
    if "checksum" not in payload:
        return
    recorded = payload["checksum"]
    recorded = recorded.get("sha256") if isinstance(recorded, dict) else None
    if not isinstance(recorded, str):
        raise _damaged(path, "its checksum entry is malformed")
    state_dict = payload["state_dict"]
    if not isinstance(state_dict, dict) or not all(
        isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in state_dict.items()
    ):
        raise _damaged(path, "its state dict is not a dict of named tensors")
    try:
        actual = payload_checksum(
            payload["config"], payload["dtype"], payload.get("metadata", {}), state_dict
        )
    except (TypeError, ValueError) as err:  # e.g. a config that is no longer JSON-like
        raise _damaged(path, f"its payload cannot be checksummed ({err})") from err
    if actual != recorded:
        raise _damaged(
            path, f"the SHA-256 checksum of its weights is {actual[:12]}…, not {recorded[:12]}…"
        )


def _check_task(path: Path, metadata: Any, task: str | Sequence[str] | None) -> None:
    if task is None or not isinstance(metadata, dict):
        return
    found = metadata.get("task")
    if not isinstance(found, str):
        return  # nothing recorded (e.g. a wrapper's save_dynamics): only the sizes are checked
    accepted = [task] if isinstance(task, str) else list(task)
    if not accepted or found in accepted:
        return
    wanted = accepted[0]
    raise DynamicsCheckpointError(
        f"{path} was trained on task {found!r} (its metadata 'task'), not on {wanted!r}: a "
        f"manifold learned on another task's body does not fit this one; pass a checkpoint "
        f"made for {wanted} (jose pretrain {wanted} writes one), or, to transfer it on "
        "purpose, load it without the task check: load_dynamics(path), or "
        "JoSEActionWrapper(raw_env, dynamics=path), which checks only the sizes"
    )


def _check_shapes(path: Path, model: ControlAffineDynamics, state_dict: dict) -> None:
    expected = {k: tuple(v.shape) for k, v in model.state_dict().items()}
    found = {k: tuple(v.shape) for k, v in state_dict.items() if isinstance(v, torch.Tensor)}
    missing = sorted(set(expected) - set(found))
    unexpected = sorted(set(state_dict) - set(expected))
    wrong = [k for k in expected if k in found and found[k] != expected[k]]
    if not (missing or unexpected or wrong):
        return
    problems = [f"{k}: expected shape {expected[k]}, found {found[k]}" for k in wrong[:3]]
    problems += [f"missing {k}" for k in missing[:3]]
    problems += [f"unexpected {k}" for k in unexpected[:3]]
    sizes = ", ".join(f"{k}={model.config[k]}" for k in ("state_dim", "target_dim", "action_dim"))
    raise DynamicsCheckpointError(
        f"{path} holds weights that do not fit its own config ({sizes}, rank="
        f"{model.config['rank']}, hidden_sizes={model.config['hidden_sizes']}): "
        f"{'; '.join(problems)}; the file is damaged or was assembled by hand: re-save the "
        "model with save_dynamics"
    )


def load_dynamics(
    path: str | os.PathLike[str],
    *,
    state_dim: int | None = None,
    target_dim: int | None = None,
    action_dim: int | None = None,
    task: str | Sequence[str] | None = None,
    map_location: Any = "cpu",
) -> ControlAffineDynamics:
    """Reads a model written by :func:`save_dynamics` and checks it (module docs).

    Args:
        path: Checkpoint file.
        state_dim: Expected state size (e.g. of the environment it will run on); ``None``
            skips the check. Likewise ``target_dim`` and ``action_dim``.
        task: The task id the model is meant for, or a sequence of ids of one body, that
            task's first (:func:`jose_gym.envs.registration.same_body_ids`); when the
            checkpoint's metadata records a ``task`` (``jose pretrain`` does) that is not
            among them, the file is refused. ``None`` (the default) skips the check, e.g. to
            transfer a model to another task on purpose.
        map_location: Passed to ``torch.load``.

    Returns:
        The model, in the dtype it was saved in. Its ``metadata`` dict is attached as
        ``model.checkpoint_metadata``.

    Raises:
        DynamicsCheckpointError: Missing or unreadable file, wrong format tag, unknown version,
            a checksum that does not match (a damaged file), weights that are not finite or
            beyond :data:`MAX_ABS_WEIGHT`, weights that do not fit the file's config, sizes
            that differ from the expected ones, or another task. The message names the file.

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
    metadata = payload.get("metadata", {})
    _check_task(path, metadata, task)
    dtype = _DTYPES.get(payload["dtype"])
    if dtype is None:
        raise DynamicsCheckpointError(
            f"{path} has unsupported dtype {payload['dtype']!r}; expected one of {list(_DTYPES)}"
        )
    state_dict = payload["state_dict"]
    if not isinstance(state_dict, dict):
        raise DynamicsCheckpointError(
            f"{path} has a malformed state dict; re-save it with save_dynamics"
        )
    try:
        model = ControlAffineDynamics(**config).to(dtype)
    except (TypeError, ValueError, RuntimeError) as err:
        raise DynamicsCheckpointError(
            f"{path} holds a config this jose_gym cannot rebuild ({err}); re-save it "
            "with save_dynamics"
        ) from err
    _check_shapes(path, model, state_dict)
    problem = _value_problem(model, state_dict)
    if problem:
        raise DynamicsCheckpointError(
            f"{path} holds unusable weights: {problem}; the model diverged before it was saved "
            "or the file is damaged: use an earlier checkpoint, or retrain the model (jose "
            "pretrain)"
        )
    try:
        model.load_state_dict(state_dict)
    except (TypeError, ValueError, RuntimeError) as err:
        raise DynamicsCheckpointError(
            f"{path} holds weights this jose_gym cannot load ({err}); re-save it with save_dynamics"
        ) from err
    if isinstance(map_location, str | torch.device):
        model = model.to(map_location)
    model.checkpoint_metadata = metadata
    return model
