"""SAR and SD-SAR as Gymnasium action wrappers, so that a plain SAC learns on their actions.

Both baselines give the policy an action ``x = (w, a)`` in ``[-1, 1]^(k + m)``: a synergy action
``w`` (``k`` synergies) and a direct muscle action ``a`` (``m`` muscles), blended into the
muscle command ``0.66 * decode(w) + 0.34 * a`` (paper, appendix F-C). SAR decodes with fixed
ICAPCA synergies (:class:`~jose_gym.baselines.sar.SARSynergies`), SD-SAR with the state-dependent
decoder ``D(s)`` at the current physics state
(:class:`~jose_gym.baselines.sdsar_synergies.SDSARSynergies`).

The synergies live in *unit* coordinates, the env's action bounds mapped to ``[-1, 1]`` (for
MyoSuite envs, whose actions are in ``[-1, 1]``, the two coincide); the wrappers map the clipped
blend back to the env's bounds.

Synergies files. Synergies used to be pickled, and unpickling a file runs whatever code it
holds, so a synergies file from elsewhere (a shared run directory) could run code on load.
:func:`save_synergies` now writes one ``.npz`` archive, atomically, that
:func:`load_synergies` reads with ``np.load(allow_pickle=False)``:

| entry | content |
|---|---|
| ``metadata`` | a JSON string: ``format`` (``"jose_gym.synergies"``), ``version``, ``kind`` |
| | (``"sar"`` / ``"sdsar"``), ``n_synergies``, ``n_muscles``, ``state_dim``, ``settings``, |
| | the name, dtype and shape of every array, library versions, and a SHA-256 |
| ``pca.*``, ``ica.*``, ``scaler.*`` | SAR: every fitted array of its PCA, FastICA and |
| | min-max scaler (their settings and plain fitted numbers are in the metadata) |
| ``decoder.*``, ``center``, ``scale`` | SD-SAR: the decoder's state dict, ``c`` and the scale |

The SHA-256 covers the metadata and every array, so a damaged file is refused by name; the
estimators are rebuilt from the file's numbers with the classes named here (never from the
file), so the reloaded synergies give the same actions bit for bit. A legacy pickle is
refused unread; :func:`convert_legacy_synergies` converts one you trust.

Example:
    >>> import tempfile, pathlib
    >>> import numpy as np
    >>> from jose_gym.baselines.sar import SARSynergies
    >>> sar = SARSynergies.fit(np.random.default_rng(0).uniform(-1, 1, (300, 7)), n_synergies=3)
    >>> path = save_synergies(sar, pathlib.Path(tempfile.mkdtemp()) / "sar.npz")
    >>> load_synergies(path).n_synergies
    3
"""

from __future__ import annotations

import hashlib
import json
import os
import pickle
import pickletools
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from sklearn.decomposition import PCA, FastICA
from sklearn.preprocessing import MinMaxScaler

from jose_gym.atomic import atomic_write
from jose_gym.baselines.sar import SARSynergies
from jose_gym.baselines.sdsar import StateDependentDecoder
from jose_gym.baselines.sdsar_synergies import SDSARSynergies
from jose_gym.body.mujoco_access import BodyLayout, LayoutReader
from jose_gym.manifold.action_map import box_action

__all__ = [
    "SYNERGIES_FORMAT",
    "SYNERGIES_FORMAT_VERSION",
    "SYNERGY_KINDS",
    "LegacySynergiesError",
    "SARActionWrapper",
    "SDSARActionWrapper",
    "SynergiesFileError",
    "convert_legacy_synergies",
    "load_synergies",
    "save_synergies",
]

_SYNERGY_TYPES = (SARSynergies, SDSARSynergies)


SYNERGIES_FORMAT = "jose_gym.synergies"
"""The ``format`` tag in the metadata of a synergies file."""
SYNERGIES_FORMAT_VERSION = 1
"""The newest synergies file format this jose_gym writes and reads."""
SYNERGY_KINDS = ("sar", "sdsar")
"""The ``kind`` of a synergies file: :class:`SARSynergies` or :class:`SDSARSynergies`."""

_METADATA = "metadata"
_ZIP_MAGIC = b"PK\x03\x04"
_ESTIMATORS: dict[str, type] = {"pca": PCA, "ica": FastICA, "scaler": MinMaxScaler}
_TORCH_DTYPES = {"float32": torch.float32}  # SDSARSynergies evaluates D(s) on float32 states
_JSON_SCALARS = (bool, int, float, str, type(None))
# The arrays SAR's action map reads, with their shapes in (k synergies, m muscles).
_SAR_SHAPES = {
    "pca.mean_": ("m",),
    "pca.components_": ("k", "m"),
    "pca.explained_variance_": ("k",),
    "ica.mean_": ("k",),
    "ica.components_": ("k", "k"),
    "ica.mixing_": ("k", "k"),
    "scaler.scale_": ("k",),
    "scaler.min_": ("k",),
}


class SynergiesFileError(ValueError):
    """A synergies file that is missing, damaged, of another kind or format, or a legacy pickle.

    Subclasses ``ValueError``; the message names the file, the problem and what to do.
    """


class LegacySynergiesError(SynergiesFileError):
    """A synergies file in the legacy pickle format, refused unread (unpickling runs code).

    Convert a file you trust with :func:`convert_legacy_synergies`.
    """


def _kind_of(synergies: Any) -> str:
    if isinstance(synergies, SARSynergies):
        return "sar"
    if isinstance(synergies, SDSARSynergies):
        return "sdsar"
    raise TypeError(
        f"save_synergies saves SARSynergies or SDSARSynergies, got {type(synergies).__name__}"
    )


def _checksum(metadata: dict[str, Any], arrays: dict[str, np.ndarray]) -> str:
    """SHA-256 of the metadata (canonical JSON, without its ``sha256``) and of every array."""
    digest = hashlib.sha256()
    body = {key: value for key, value in metadata.items() if key != "sha256"}
    digest.update(json.dumps(body, sort_keys=True).encode())
    for name in sorted(arrays):
        array = np.ascontiguousarray(arrays[name])
        digest.update(f"\0{name}\0{array.dtype.str}\0{array.shape}\0".encode())
        digest.update(array.tobytes())
    return digest.hexdigest()


def _json_setting(where: str, value: Any) -> Any:
    """``value`` if JSON can hold it (tuples become lists), else a ``TypeError``."""
    if isinstance(value, list | tuple):
        return [_json_setting(where, item) for item in value]
    if isinstance(value, dict) and all(isinstance(key, str) for key in value):
        return {key: _json_setting(f"{where}[{key!r}]", item) for key, item in value.items()}
    finite = not isinstance(value, float) or bool(np.isfinite(value))
    if isinstance(value, _JSON_SCALARS) and finite:
        return value
    raise TypeError(
        f"save_synergies cannot store {where} = {value!r} ({type(value).__name__}) as JSON; fit "
        "the synergies with SARSynergies.fit, whose settings are plain numbers and strings"
    )


def _from_json_setting(value: Any) -> Any:
    """The inverse of :func:`_json_setting` for an estimator's settings: lists become tuples."""
    if isinstance(value, list):
        return tuple(_from_json_setting(item) for item in value)
    if isinstance(value, dict):
        return {key: _from_json_setting(item) for key, item in value.items()}
    return value


def _sar_payload(sar: SARSynergies) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The metadata entries and arrays of SAR's three fitted ``sklearn`` estimators.

    Each estimator is stored as its constructor settings (``get_params``) and every attribute
    its ``fit`` set: arrays and numpy scalars as arrays, plain numbers and strings in the
    metadata, so that the same ``sklearn`` code runs on the same numbers after loading.
    """
    settings: dict[str, Any] = {}
    attributes: dict[str, Any] = {}
    numpy_scalars: list[str] = []
    arrays: dict[str, np.ndarray] = {}
    for name, cls in _ESTIMATORS.items():
        estimator = getattr(sar, name)
        if type(estimator) is not cls:
            raise TypeError(
                f"save_synergies stores SAR's {name} as a {cls.__name__}, got "
                f"{type(estimator).__name__}; fit the synergies with SARSynergies.fit"
            )
        params = estimator.get_params(deep=False)
        settings[name] = {
            key: _json_setting(f"{name}.{key}", value) for key, value in sorted(params.items())
        }
        attributes[name] = {}
        for key, value in vars(estimator).items():
            if key in params:
                continue
            if isinstance(value, np.ndarray | np.generic):
                arrays[f"{name}.{key}"] = np.asarray(value)
                if isinstance(value, np.generic):
                    numpy_scalars.append(f"{name}.{key}")
            else:
                attributes[name][key] = _json_setting(f"{name}.{key}", value)
    entries = {"settings": settings, "attributes": attributes, "numpy_scalars": numpy_scalars}
    return entries, arrays


def _sdsar_payload(sd: SDSARSynergies) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The metadata entries (the decoder's sizes, dtype) and arrays (its weights, c, scale)."""
    decoder = sd.decoder
    if type(decoder) is not StateDependentDecoder:
        raise TypeError(
            f"save_synergies stores SD-SAR's decoder as a StateDependentDecoder, got "
            f"{type(decoder).__name__}; fit the synergies with SDSARSynergies.fit"
        )
    linears = [layer for layer in decoder.net if isinstance(layer, torch.nn.Linear)]
    hidden_sizes = [int(layer.out_features) for layer in linears[:-1]]
    state = {key: value.detach().cpu() for key, value in decoder.state_dict().items()}
    dtypes = {str(value.dtype).removeprefix("torch.") for value in state.values()}
    if len(dtypes) != 1 or not dtypes <= set(_TORCH_DTYPES):
        raise TypeError(
            f"save_synergies stores an SD-SAR decoder of float32 weights (SDSARSynergies "
            f"evaluates it on float32 states); its weights are {sorted(dtypes)}"
        )
    rebuilt = StateDependentDecoder(sd.state_dim, sd.n_muscles, sd.n_synergies, hidden_sizes)
    if {k: v.shape for k, v in rebuilt.state_dict().items()} != {
        k: v.shape for k, v in state.items()
    }:
        raise TypeError(
            "save_synergies: this SD-SAR decoder's layers are not those StateDependentDecoder "
            f"builds for state_dim={sd.state_dim}, hidden_sizes={hidden_sizes}; fit the "
            "synergies with SDSARSynergies.fit"
        )
    arrays = {f"decoder.{key}": value.numpy() for key, value in state.items()}
    arrays["center"] = np.asarray(sd.center)
    arrays["scale"] = np.asarray(sd.scale)
    settings = {"hidden_sizes": hidden_sizes, "dtype": dtypes.pop()}
    return {"settings": settings, "state_dim": sd.state_dim}, arrays


def _library_versions() -> dict[str, str]:
    import sklearn

    return {"numpy": np.__version__, "sklearn": sklearn.__version__, "torch": torch.__version__}


def save_synergies(synergies: SARSynergies | SDSARSynergies, path: str | os.PathLike[str]) -> Path:
    """Write fitted SAR or SD-SAR synergies to one ``.npz`` file, atomically, without pickle.

    The file holds the arrays of the action map and a JSON ``metadata`` entry (module docs);
    :func:`load_synergies` reads it back with ``np.load(allow_pickle=False)`` and gives the
    same actions, bit for bit. The name's suffix is kept as given (use ``.npz``).

    Args:
        synergies: The synergies to save, as :meth:`SARSynergies.fit` or
            :meth:`SDSARSynergies.fit` made them.
        path: Destination file (its folder is created if missing).

    Returns:
        The destination path.

    Raises:
        TypeError: If ``synergies`` is neither :class:`SARSynergies` nor
            :class:`SDSARSynergies`, or holds parts those ``fit`` methods do not make.
        ValueError: If an array of the action map is not finite (nothing is written).

    Example:
        >>> import tempfile, pathlib
        >>> sar = SARSynergies.fit(np.random.default_rng(0).uniform(-1, 1, (300, 5)), 2)
        >>> path = save_synergies(sar, pathlib.Path(tempfile.mkdtemp()) / "sar.npz")
        >>> sorted(np.load(path, allow_pickle=False).files)[:3]
        ['ica._unmixing', 'ica.components_', 'ica.mean_']
    """
    kind = _kind_of(synergies)
    if kind == "sar":
        entries, arrays = _sar_payload(synergies)
        entries["state_dim"] = None
    else:
        entries, arrays = _sdsar_payload(synergies)
    for name, array in arrays.items():
        if array.dtype.kind not in "biuf":
            raise TypeError(f"save_synergies: {name} is a {array.dtype} array, not numbers")
        if array.dtype.kind == "f" and not np.isfinite(array).all():
            raise ValueError(
                f"refusing to save the synergies to {path}: {name} holds NaN or inf; "
                "load_synergies would refuse the file. Fit them again on finite play data"
            )
    metadata: dict[str, Any] = {
        "format": SYNERGIES_FORMAT,
        "version": SYNERGIES_FORMAT_VERSION,
        "kind": kind,
        "n_synergies": int(synergies.n_synergies),
        "n_muscles": _n_muscles(synergies),
        **entries,
        "arrays": {
            name: {"dtype": array.dtype.str, "shape": list(array.shape)}
            for name, array in sorted(arrays.items())
        },
        "library": _library_versions(),
    }
    metadata["sha256"] = _checksum(metadata, arrays)
    text = np.array(json.dumps(metadata, sort_keys=True, indent=1))
    return atomic_write(path, lambda file: np.savez(file, **arrays, **{_METADATA: text}))


def _n_muscles(synergies: SARSynergies | SDSARSynergies) -> int:
    if isinstance(synergies, SARSynergies):
        return int(synergies.pca.n_features_in_)
    return int(synergies.n_muscles)


def _looks_like_pickle(data: bytes) -> bool:
    """Whether ``data`` parses as a pickle stream; :mod:`pickletools` only reads opcodes."""
    if data[:1] == b"\x80" and data[1:2] in {bytes([p]) for p in range(2, 6)}:
        return True
    try:
        for _ in pickletools.genops(data):
            pass
    except Exception:  # not a pickle: genops raises ValueError, or others on odd bytes
        return False
    return True


def _converted_path(path: Path) -> Path:
    """Where :func:`convert_legacy_synergies` writes by default: ``path`` as ``.npz``."""
    target = path.with_suffix(".npz")
    return target if target != path else path.with_name(f"{path.stem}.converted.npz")


def _legacy_refusal(path: Path) -> LegacySynergiesError:
    recipe = (
        'python -c "from jose_gym.baselines import convert_legacy_synergies; '
        f'convert_legacy_synergies({os.fspath(path)!r}, trust=True)"'
    )
    return LegacySynergiesError(
        f"{path} holds synergies in the legacy pickle format, which jose_gym no longer loads: "
        "unpickling a file runs whatever code it contains. If you trust the file (your own "
        f"play phase), convert it once with {recipe}, which writes {_converted_path(path)}; "
        "otherwise fit the synergies again"
    )


def _damaged(path: Path, what: str) -> SynergiesFileError:
    return SynergiesFileError(
        f"{path} is damaged: {what}; the file changed after save_synergies wrote it (a disk or "
        "copy error, or an edit) or was not written by it: copy it again, or fit the synergies "
        "again and write them with save_synergies"
    )


def _read_archive(path: Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The checked metadata and the arrays of a synergies file; nothing in it is unpickled."""
    try:
        with path.open("rb") as file:
            head = file.read(len(_ZIP_MAGIC))
    except FileNotFoundError:
        legacy = path.with_suffix(".pkl")
        if path.suffix == ".npz" and legacy.is_file():
            raise _legacy_refusal(legacy) from None
        raise SynergiesFileError(
            f"no synergies file at {path}; fit them and write them with save_synergies first"
        ) from None
    except OSError as error:
        raise SynergiesFileError(f"cannot read synergies from {path}: {error}") from error
    if head != _ZIP_MAGIC:
        if not head:
            raise _damaged(path, "it is empty")
        if _looks_like_pickle(path.read_bytes()):
            raise _legacy_refusal(path)
        raise SynergiesFileError(
            f"cannot read synergies from {path}: it is not a .npz archive, nor a legacy pickle; "
            "pass a file written by save_synergies"
        )
    try:
        with np.load(path, allow_pickle=False) as archive:
            contents = {name: archive[name] for name in archive.files}
    except Exception as error:  # BadZipFile, a bad CRC, an object array refused, EOFError ...
        cause = " ".join(f"{type(error).__name__}: {error}".split())
        raise _damaged(path, f"it cannot be read as a .npz archive ({cause})") from error
    text = contents.pop(_METADATA, None)
    if text is None or text.dtype.kind != "U" or text.ndim != 0:
        raise SynergiesFileError(
            f"{path} is a .npz archive without synergies metadata: it is not a synergies file "
            "(write one with save_synergies)"
        )
    try:
        metadata = json.loads(str(text[()]))
    except ValueError as error:
        raise _damaged(path, f"its metadata is not JSON ({error})") from error
    if not isinstance(metadata, dict) or metadata.get("format") != SYNERGIES_FORMAT:
        found = metadata.get("format") if isinstance(metadata, dict) else metadata
        raise SynergiesFileError(
            f"{path} has the wrong format tag: expected {SYNERGIES_FORMAT!r}, found {found!r}; "
            "it is not a jose_gym synergies file (write one with save_synergies)"
        )
    version = metadata.get("version")
    if not isinstance(version, int) or isinstance(version, bool) or version < 1:
        raise _damaged(path, f"its format version is {version!r}")
    if version > SYNERGIES_FORMAT_VERSION:
        raise SynergiesFileError(
            f"{path} has synergies file format version {version}, newer than this jose_gym "
            f"reads ({SYNERGIES_FORMAT_VERSION}): upgrade jose_gym to load it"
        )
    if metadata.get("sha256") != _checksum(metadata, contents):
        raise _damaged(path, "the SHA-256 of its arrays and metadata differs from the recorded one")
    return metadata, contents


def _check_sar_shapes(path: Path, arrays: dict[str, np.ndarray], k: int, m: int) -> None:
    for name, dims in _SAR_SHAPES.items():
        expected = tuple({"k": k, "m": m}[dim] for dim in dims)
        if name not in arrays or arrays[name].shape != expected:
            found = arrays[name].shape if name in arrays else "nothing"
            raise _damaged(path, f"{name} should have shape {expected}, found {found}")


def _build_sar(path: Path, metadata: dict[str, Any], arrays: dict[str, np.ndarray]) -> SARSynergies:
    k, m = metadata["n_synergies"], metadata["n_muscles"]
    _check_sar_shapes(path, arrays, k, m)
    scalars = set(metadata["numpy_scalars"])
    estimators = {}
    for name, cls in _ESTIMATORS.items():
        estimator = cls(**_from_json_setting(metadata["settings"][name]))
        fitted = dict(metadata["attributes"][name])
        for key, array in arrays.items():
            owner, _, attribute = key.partition(".")
            if owner == name:
                fitted[attribute] = array[()] if key in scalars else array
        for key, value in fitted.items():
            # fitted state only: never a dunder, a method or a property of the class
            if not key.isidentifier() or key.startswith("__") or hasattr(cls, key):
                raise _damaged(path, f"it sets {name}.{key}, which is no fitted attribute")
            setattr(estimator, key, value)
        estimators[name] = estimator
    return SARSynergies(**estimators)


def _build_sdsar(
    path: Path, metadata: dict[str, Any], arrays: dict[str, np.ndarray]
) -> SDSARSynergies:
    k, m, state_dim = metadata["n_synergies"], metadata["n_muscles"], metadata["state_dim"]
    settings = metadata["settings"]
    decoder = StateDependentDecoder(state_dim, m, k, tuple(settings["hidden_sizes"]))
    decoder = decoder.to(_TORCH_DTYPES[settings["dtype"]])
    state = {
        key.removeprefix("decoder."): torch.from_numpy(array.copy())
        for key, array in arrays.items()
        if key.startswith("decoder.")
    }
    expected = {key: tuple(value.shape) for key, value in decoder.state_dict().items()}
    found = {key: tuple(value.shape) for key, value in state.items()}
    if found != expected:
        raise _damaged(path, f"its decoder weights {found} are not those of its sizes {expected}")
    decoder.load_state_dict(state)
    decoder.eval()
    center, scale = arrays.get("center"), arrays.get("scale")
    if center is None or center.shape != (m,) or scale is None or scale.shape != (k,):
        raise _damaged(path, f"it needs center ({m},) and scale ({k},)")
    return SDSARSynergies(decoder, center, scale)


def load_synergies(
    path: str | os.PathLike[str], *, kind: str | None = None
) -> SARSynergies | SDSARSynergies:
    """Load synergies written by :func:`save_synergies`; no code in the file runs.

    The file is read with ``np.load(allow_pickle=False)``, its SHA-256 checked and the
    synergies rebuilt from its arrays: their actions equal the saved synergies', bit for bit
    (with the same libraries on the same machine). A legacy pickle file is refused unread
    (convert it with :func:`convert_legacy_synergies` if you trust it); so is
    ``synergies.npz`` that is missing beside a legacy ``synergies.pkl``.

    Args:
        path: File written by :func:`save_synergies`.
        kind: ``"sar"`` or ``"sdsar"`` to refuse a file of the other kind; ``None``: either.

    Returns:
        The :class:`SARSynergies` or :class:`SDSARSynergies`.

    Raises:
        LegacySynergiesError: If the file (or the ``.pkl`` beside a missing ``.npz``) is a
            pickle, which is not unpickled.
        SynergiesFileError: If the file is missing, damaged, not a synergies file, of another
            ``kind`` or of a newer format version. Both subclass ``ValueError``.

    Example:
        >>> import tempfile, pathlib
        >>> sar = SARSynergies.fit(np.random.default_rng(0).uniform(-1, 1, (300, 5)), 2)
        >>> path = save_synergies(sar, pathlib.Path(tempfile.mkdtemp()) / "sar.npz")
        >>> w = np.array([0.3, -0.7])
        >>> bool((load_synergies(path, kind="sar").decode(w) == sar.decode(w)).all())
        True
    """
    if kind is not None and kind not in SYNERGY_KINDS:
        raise ValueError(f"kind must be one of {SYNERGY_KINDS} or None, got {kind!r}")
    path = Path(path)
    metadata, arrays = _read_archive(path)
    found = metadata.get("kind")
    if found not in SYNERGY_KINDS:
        raise _damaged(path, f"its kind is {found!r}, not one of {SYNERGY_KINDS}")
    if kind is not None and found != kind:
        raise SynergiesFileError(
            f"{path} holds {found} synergies, not {kind}: pass the synergies file of a {kind} "
            f"run (fit them with {'SARSynergies' if kind == 'sar' else 'SDSARSynergies'}.fit)"
        )
    build = _build_sar if found == "sar" else _build_sdsar
    try:
        synergies = build(path, metadata, arrays)
        zeros = np.zeros(synergies.n_synergies)
        probe = (zeros,) if found == "sar" else (np.zeros(synergies.state_dim), zeros)
        if not np.isfinite(synergies.decode(*probe)).all():
            raise ValueError("its synergies decode to NaN or inf")
    except SynergiesFileError:
        raise
    except Exception as error:  # a missing entry, a bad type, or a library that changed
        cause = " ".join(f"{type(error).__name__}: {error}".split())
        raise SynergiesFileError(
            f"cannot rebuild the {found} synergies of {path} ({cause}); the file is damaged, "
            f"or was written with other libraries ({metadata.get('library')}) than these "
            f"({_library_versions()}): fit the synergies again"
        ) from error
    return synergies


def convert_legacy_synergies(
    path: str | os.PathLike[str],
    trust: bool = False,
    *,
    out: str | os.PathLike[str] | None = None,
) -> Path:
    """Rewrite a legacy pickled synergies file (``synergies.pkl``) in the new format.

    Unpickling runs whatever code the file holds, so this reads it only with ``trust=True``:
    convert only files you made yourself (an older ``jose train --algo sar|sdsar`` run's
    ``synergies.pkl``: converting it lets ``jose train --resume`` continue the run).

    Args:
        path: The legacy pickle file.
        trust: Must be ``True``: you trust the file to run code on this machine.
        out: The new file; default ``path`` with the suffix ``.npz`` (a run directory's
            ``synergies.npz``; ``<stem>.converted.npz`` for a pickle named ``.npz``).

    Returns:
        The file written by :func:`save_synergies`.

    Raises:
        ValueError: Without ``trust=True``, if ``path`` is already in the new format, or if
            ``out`` is ``path`` itself.
        SynergiesFileError: If the file is missing, unreadable, or holds no synergies.

    Example:
        >>> import pickle, tempfile, pathlib
        >>> sar = SARSynergies.fit(np.random.default_rng(0).uniform(-1, 1, (300, 5)), 2)
        >>> legacy = pathlib.Path(tempfile.mkdtemp()) / "synergies.pkl"
        >>> _ = legacy.write_bytes(pickle.dumps(sar))  # as jose_gym wrote them before
        >>> convert_legacy_synergies(legacy, trust=True).name
        'synergies.npz'
    """
    path = Path(path)
    if trust is not True:
        raise ValueError(
            f"convert_legacy_synergies unpickles {path}, which runs whatever code the file "
            "holds: pass trust=True only for a file you made yourself"
        )
    out = Path(out) if out is not None else _converted_path(path)
    if out.resolve() == path.resolve():
        raise ValueError(f"out must differ from the legacy file {path}; pass another out")
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise SynergiesFileError(f"no legacy synergies file at {path}") from None
    except OSError as error:
        raise SynergiesFileError(f"cannot read {path}: {error}") from error
    if data.startswith(_ZIP_MAGIC):
        raise ValueError(
            f"{path} is a .npz archive, not a legacy pickle: read it with load_synergies"
        )
    try:
        synergies = pickle.loads(data)  # the caller trusts the file
    except Exception as error:
        cause = " ".join(f"{type(error).__name__}: {error}".split())
        raise SynergiesFileError(f"cannot unpickle synergies from {path} ({cause})") from error
    if not isinstance(synergies, _SYNERGY_TYPES):
        raise SynergiesFileError(
            f"{path} holds a {type(synergies).__name__}, not SARSynergies or SDSARSynergies"
        )
    return save_synergies(synergies, out)


def _resolve(
    synergies: Any, expected: type[SARSynergies] | type[SDSARSynergies], wrapper: str
) -> tuple[Any, Any]:
    """The synergies object (loaded if a path) and what to record in the constructor args."""
    recorded = synergies
    if isinstance(synergies, str | os.PathLike):
        recorded = os.fspath(synergies)
        synergies = load_synergies(synergies, kind="sar" if expected is SARSynergies else "sdsar")
    if not isinstance(synergies, expected):
        raise TypeError(
            f"{wrapper} needs {expected.__name__} (or a path to them), got "
            f"{type(synergies).__name__}"
        )
    return synergies, recorded


def _muscle_bounds(env: gym.Env, muscles: int, wrapper: str) -> tuple[np.ndarray, np.ndarray]:
    """Check the env's action space against the synergies; return its bounds as float64."""
    space = env.action_space
    if not isinstance(space, spaces.Box) or space.shape != (muscles,):
        raise ValueError(
            f"{wrapper}: the synergies drive {muscles} muscles, so the env needs a Box action "
            f"space of shape ({muscles},), got {space}; fit the synergies on this env's actions"
        )
    low, high = space.low.astype(np.float64), space.high.astype(np.float64)
    if not (np.isfinite(low).all() and np.isfinite(high).all() and (high > low).all()):
        raise ValueError(
            f"{wrapper}: the env's action bounds must be finite with high > low, got {space}; "
            "the synergies act in unit coordinates between those bounds"
        )
    return low, high


class _SynergyActionWrapper(gym.ActionWrapper):
    """Shared part of the two wrappers: spaces, input checks, unit to env coordinates."""

    def _setup(self, env: gym.Env, n_synergies: int, muscles: int, wrapper: str) -> None:
        low, high = _muscle_bounds(env, muscles, wrapper)
        self.n_synergies, self.n_muscles = n_synergies, muscles
        self._centre, self._half = (low + high) / 2.0, (high - low) / 2.0
        self._low, self._high = env.action_space.low, env.action_space.high
        self._dtype = env.action_space.dtype
        self.action_space = spaces.Box(-1.0, 1.0, (n_synergies + muscles,), np.float32)

    def _split(self, action: Any) -> tuple[np.ndarray, np.ndarray]:
        """Validate ``(w, a)``, clip it to the action space and split it."""
        layout = (
            f"({self.n_synergies} synergy entries, then {self.n_muscles} direct muscle entries)"
        )
        x = box_action(action, self.action_space.shape, layout=layout)
        return x[: self.n_synergies], x[self.n_synergies :]

    def _to_env(self, unit: np.ndarray) -> np.ndarray:
        """Unit muscle action (clipped to ``[-1, 1]``) to the env's bounds and dtype."""
        inner = self._centre + self._half * np.clip(unit, -1.0, 1.0)
        return np.clip(inner.astype(self._dtype), self._low, self._high)


class SARActionWrapper(_SynergyActionWrapper, gym.utils.RecordConstructorArgs):
    """Act through SAR's synergies: an action ``(w, a)`` becomes ``0.66 decode(w) + 0.34 a``.

    The wrapper's action space is ``Box(-1, 1, (k + m,), float32)``: the first ``k`` entries
    are the synergy action ``w``, the remaining ``m`` the direct muscle action ``a``. The blend
    :meth:`SARSynergies.blend` is computed in unit coordinates, clipped to ``[-1, 1]`` and
    mapped affinely to the env's action bounds, in the env's action dtype. Entries outside
    ``[-1, 1]`` are clipped first.

    Args:
        env: An env with a finite ``Box`` action space of ``m`` entries (the muscles).
        synergies: Fitted :class:`SARSynergies` over the ``m`` muscles, in unit coordinates,
            or the path of a :func:`save_synergies` file (then recorded in ``env.spec``).

    Raises:
        TypeError: If ``synergies`` is not :class:`SARSynergies` (or a path to them).
        SynergiesFileError: If the path's file is missing, damaged, a legacy pickle or holds
            SD-SAR synergies (:func:`load_synergies`).
        ValueError: If the action space is not a finite ``Box`` of ``m`` entries.

    Example:
        >>> import gymnasium as gym, jose_gym, numpy as np
        >>> from jose_gym.baselines.sar import SARSynergies
        >>> acts = np.random.default_rng(0).uniform(-1, 1, (300, 7))
        >>> env = gym.make("JoSE-MuscleFinger-Muscles-v0")
        >>> env = SARActionWrapper(env, SARSynergies.fit(acts, n_synergies=3))
        >>> env.action_space
        Box(-1.0, 1.0, (10,), float32)
        >>> _ = env.reset(seed=0)
        >>> env.action(np.zeros(10)).shape  # muscle excitations in the finger's [0, 1]
        (7,)
    """

    def __init__(self, env: gym.Env, synergies: SARSynergies | str | os.PathLike[str]) -> None:
        """Wrap ``env`` with the SAR action map of ``synergies``."""
        synergies, recorded = _resolve(synergies, SARSynergies, "SARActionWrapper")
        gym.utils.RecordConstructorArgs.__init__(self, synergies=recorded)
        gym.ActionWrapper.__init__(self, env)
        self.synergies = synergies
        muscles = int(synergies.pca.n_features_in_)
        self._setup(env, synergies.n_synergies, muscles, "SARActionWrapper")

    def action(self, action: Any) -> np.ndarray:
        """The env action of ``(w, a)``."""
        w, direct = self._split(action)
        return self._to_env(self.synergies.blend(w, direct))


class SDSARActionWrapper(_SynergyActionWrapper, gym.utils.RecordConstructorArgs):
    """Act through SD-SAR's state-dependent synergies at the current physics state.

    Like :class:`SARActionWrapper`, with the blend
    ``0.66 * clip(c + D(s) (scale * w), -1, 1) + 0.34 * a`` at the state ``s`` of the step,
    read by a :class:`~jose_gym.body.mujoco_access.LayoutReader` (``concat(qpos, qvel, act)``, the
    state :meth:`SDSARSynergies.fit` was given) before the env steps.

    Args:
        env: A MuJoCo-based env whose finite ``Box`` action drives the ``m`` muscles.
        synergies: Fitted :class:`SDSARSynergies` over the ``m`` muscles, in unit coordinates,
            or the path of a :func:`save_synergies` file (then recorded in ``env.spec``).
        layout: The layout whose state the decoder reads; default
            ``BodyLayout.from_env(env)`` (the muscle actuators).

    Raises:
        TypeError: If ``synergies`` is not :class:`SDSARSynergies` (or a path to them), or the
            env is not MuJoCo-based.
        SynergiesFileError: If the path's file is missing, damaged, a legacy pickle or holds
            SAR synergies (:func:`load_synergies`).
        ValueError: If the action space is not a finite ``Box`` of ``m`` entries, or the
            layout's state size differs from the decoder's.

    Example:
        >>> import gymnasium as gym, jose_gym, numpy as np
        >>> from jose_gym.baselines.sdsar_synergies import SDSARSynergies
        >>> rng = np.random.default_rng(0)
        >>> states, acts = rng.normal(size=(300, 13)), rng.uniform(-1, 1, (300, 7))
        >>> synergies = SDSARSynergies.fit(states, acts, 3, n_steps=5, hidden_sizes=(16,))
        >>> env = SDSARActionWrapper(gym.make("JoSE-MuscleFinger-Muscles-v0"), synergies)
        >>> env.action_space
        Box(-1.0, 1.0, (10,), float32)
        >>> _ = env.reset(seed=0)
        >>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    """

    def __init__(
        self,
        env: gym.Env,
        synergies: SDSARSynergies | str | os.PathLike[str],
        *,
        layout: BodyLayout | None = None,
    ) -> None:
        """Wrap ``env`` with the SD-SAR action map of ``synergies``."""
        synergies, recorded = _resolve(synergies, SDSARSynergies, "SDSARActionWrapper")
        gym.utils.RecordConstructorArgs.__init__(self, synergies=recorded, layout=layout)
        gym.ActionWrapper.__init__(self, env)
        self.synergies = synergies
        self._setup(env, synergies.n_synergies, synergies.n_muscles, "SDSARActionWrapper")
        self.layout = layout if layout is not None else BodyLayout.from_env(env)
        if self.layout.state_dim != synergies.state_dim:
            raise ValueError(
                f"SDSARActionWrapper: the layout's state has {self.layout.state_dim} entries but "
                f"the decoder reads {synergies.state_dim}; fit the synergies on "
                "LayoutReader(env, layout).state() of this env"
            )
        self._reader = LayoutReader(env, self.layout)

    def state(self) -> np.ndarray:
        """The physics state ``s`` the decoder reads now (float32)."""
        return self._reader.state()

    def action(self, action: Any) -> np.ndarray:
        """The env action of ``(w, a)`` at the current state."""
        w, direct = self._split(action)
        return self._to_env(self.synergies.blend(self._reader.state(), w, direct))

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """Reset the env and re-attach the state reader (an env may rebuild its simulation)."""
        obs, info = self.env.reset(seed=seed, options=options)
        self._reader.attach()
        return obs, info
