"""The settings of a run (:class:`RunSpec`), as ``run.json`` holds them, and their errors.

A :class:`RunSpec` checks its fields when it is made (also from an edited ``run.json``):
their types, the algorithm's name, the counts, and the latent env's settings (frozen unless
they fine-tune the manifold online, ``learn=True``, which the run then checkpoints:
:mod:`~jose_gym.experiments.online_manifold`). :func:`read_spec` reads a run
directory's back; :func:`~jose_gym.experiments.plan.resolve_plan` turns one into what builds
the run.

Example:
    >>> spec = RunSpec("JoSE-MuscleFinger-v0", "sac", total_timesteps=300)
    >>> spec.label, spec.manifold, spec.env_id
    ('sac', {'pretrained': True}, 'JoSE-MuscleFinger-v0')
    >>> RunSpec("MuscleFinger", "sac", total_timesteps=300, n_envs=7)
    Traceback (most recent call last):
    ...
    jose_gym.experiments.run.RunError: total_timesteps 300 is not a multiple of n_envs 7: ...
"""

from __future__ import annotations

import dataclasses
import json
import numbers
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from jose_gym.envs.latent import ONLINE_LEARNING_SETTINGS
from jose_gym.experiments.algorithms import algorithm
from jose_gym.experiments.factory import latent_task, run_env_id
from jose_gym.experiments.run_directory import RUN_FILE

__all__ = ["RunError", "RunSpec", "read_run", "read_spec"]


class RunError(ValueError):
    """A run directory that cannot be started, resumed or loaded; the message says why."""


# Raised, caught and shown as jose_gym.experiments.run.RunError, the path it is imported by
RunError.__module__ = "jose_gym.experiments.run"


@dataclass
class RunSpec:
    """Everything that defines a run (written to ``run.json``).

    Attributes:
        task: Task name or id (:func:`~jose_gym.experiments.factory.resolve_task`).
        algo: A name of :data:`~jose_gym.experiments.algorithms.ALGORITHMS`.
        seed: Seed of the envs, the agent and the play phase.
        total_timesteps: Env steps of training.
        eval_freq: Env steps between deterministic evaluations (0: only at the end).
        eval_episodes: Episodes per evaluation.
        checkpoint_freq: Env steps between checkpoints (always one at the end).
        label: Legend label of the run (default: ``algo``).
        agent_kwargs: Overrides of the agent's settings (Table I defaults otherwise).
        play_steps: Play-phase transitions of SAR / SD-SAR (pink-noise muscle play).
        play_file: A ``jose play`` file to fit SAR / SD-SAR on instead of a new play phase.
        n_synergies: Synergies of SAR / SD-SAR (paper: 20).
        sdsar_steps: Decoder training steps of SD-SAR.
        device: Torch device (``"auto"``: CUDA when present).
        manifold: Keyword arguments of the latent env, for an algorithm that acts in a latent
            id's action (``{"pretrained": True}``, ``{"dynamics": PATH}``): the manifold is
            frozen (``learn=False``) unless ``learn=True`` fine-tunes the shipped one (or
            that of ``dynamics``) online, with online learning's settings (``lr``,
            ``train_every`` ...); its state is checkpointed with the run and a resume is exact
            (:mod:`~jose_gym.experiments.online_manifold`). Empty: the task's shipped
            manifold, frozen.
        n_envs: Sub-envs stepped in parallel, one worker process each when more than one
            (:mod:`jose_gym.experiments.run`); it must divide ``total_timesteps``. An
            off-policy agent counts ``train_freq`` in vector steps and takes
            ``train_freq x n_envs`` gradient steps a round by default
            (:mod:`jose_gym.experiments.algorithms`).
    """

    task: str
    algo: str
    seed: int = 0
    total_timesteps: int = 20_000
    eval_freq: int = 5_000
    eval_episodes: int = 10
    checkpoint_freq: int = 5_000
    label: str | None = None
    agent_kwargs: dict[str, Any] = field(default_factory=dict)
    play_steps: int = 20_000
    play_file: str | None = None
    n_synergies: int = 20
    sdsar_steps: int = 5_000
    device: str = "auto"
    manifold: dict[str, Any] = field(default_factory=dict)
    n_envs: int = 1

    def __post_init__(self) -> None:
        self._check_types()
        try:
            algorithm(self.algo)
        except ValueError as error:
            raise RunError(str(error)) from error
        self.manifold = self._checked_manifold(dict(self.manifold))
        for name in ("total_timesteps", "eval_episodes", "checkpoint_freq", "n_envs"):
            if int(getattr(self, name)) < 1:
                raise RunError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.total_timesteps % self.n_envs:
            below = self.total_timesteps // self.n_envs * self.n_envs
            raise RunError(
                f"total_timesteps {self.total_timesteps} is not a multiple of n_envs "
                f"{self.n_envs}: each vector step takes one step in every one of the "
                f"{self.n_envs} envs; use {below or self.n_envs} or {below + self.n_envs}"
            )
        if self.eval_freq < 0:
            raise RunError(f"eval_freq must be >= 0, got {self.eval_freq}")
        self.label = self.label or self.algo

    def _check_types(self) -> None:
        """Refuse a field of the wrong type (e.g. an edited ``run.json``); ints may be numpy's."""
        if isinstance(self.play_file, os.PathLike):
            self.play_file = os.fspath(self.play_file)
        for item in dataclasses.fields(self):
            value = getattr(self, item.name)
            kind = _FIELD_TYPES[item.name]
            if kind is int:
                valid = isinstance(value, numbers.Integral) and not isinstance(value, bool)
                if valid:
                    setattr(self, item.name, int(value))
            else:
                valid = isinstance(value, kind)
            if not valid:
                names = " or ".join(
                    "None" if k is type(None) else k.__name__
                    for k in (kind if isinstance(kind, tuple) else (kind,))
                )
                raise RunError(f"{item.name} must be {names}, got {value!r}")

    def _checked_manifold(self, manifold: dict[str, Any]) -> dict[str, Any]:
        if latent_task(self.task, self.algo) is None:
            if manifold:
                raise RunError(
                    f"manifold settings apply to an algorithm acting on a latent id (sac, td3, "
                    f"ppo on JoSE-<task>-v0), not to {self.algo} on {self.task}"
                )
            return manifold
        if manifold.get("learn", False):
            self._check_online(manifold)
        else:
            online = [key for key in ONLINE_LEARNING_SETTINGS if key in manifold]
            if online:
                raise RunError(
                    f"{', '.join(online)} (online learning's settings) apply to a manifold "
                    "fine-tuned online: add learn=True (jose train --learn-manifold), or drop "
                    "them"
                )
        if (
            manifold.get("pretrained") is False
            and manifold.get("dynamics") is None
            and manifold.get("learn", True)
        ):
            raise RunError(
                "pretrained=False learns a manifold online from scratch, which jose train "
                "does not do (JoSEPi does): drop it (the task's shipped manifold, frozen, or "
                "fine-tuned with learn=True), give dynamics=PATH, or add learn=False for a "
                "frozen untrained one"
            )
        if manifold.get("pretrained") is None and manifold.get("dynamics") is None:
            manifold["pretrained"] = True  # the latent ids' default, written out in run.json
        if manifold.get("dynamics") is not None:
            manifold.setdefault("learn", False)
        return manifold

    def _check_online(self, manifold: dict[str, Any]) -> None:
        """Refuse the online manifolds a run cannot checkpoint or evaluate, naming the fix."""
        subspace = manifold.get("subspace", "state")
        if subspace != "state":
            raise RunError(
                f"subspace={subspace!r} acts on a fixed basis, which has no model to fine-tune "
                "online: drop learn=True (--learn-manifold), or drop the subspace to fine-tune "
                "the state-dependent manifold"
            )
        if self.n_envs > 1:
            raise RunError(
                f"a manifold fine-tuned online (learn=True, --learn-manifold) learns in the env "
                f"that steps it; with n_envs {self.n_envs} each worker would fine-tune its own "
                "copy apart from the others, and no one of them is the run's: train with "
                "n_envs 1 (drop --n-envs), or drop learn=True"
            )

    @property
    def env_id(self) -> str:
        """The id of the env the run trains on: the latent id, or the raw muscle env's."""
        return run_env_id(self.task, self.algo)

    def to_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> RunSpec:
        names = {f.name for f in dataclasses.fields(cls)}
        return cls(**{key: value for key, value in data.items() if key in names})


_FIELD_TYPES: dict[str, type | tuple[type, ...]] = {
    "task": str,
    "algo": str,
    "seed": int,
    "total_timesteps": int,
    "eval_freq": int,
    "eval_episodes": int,
    "checkpoint_freq": int,
    "label": (str, type(None)),
    "agent_kwargs": dict,
    "play_steps": int,
    "play_file": (str, type(None)),
    "n_synergies": int,
    "sdsar_steps": int,
    "device": str,
    "manifold": dict,
    "n_envs": int,
}
"""The type of each :class:`RunSpec` field (checked on construction)."""


def read_run(run_dir: Path) -> tuple[RunSpec, dict[str, Any]]:
    """The :class:`RunSpec` and the whole ``run.json`` of a run directory."""
    path = Path(run_dir) / RUN_FILE
    if not path.is_file():
        parent = Path(run_dir).parent
        runs = (
            sorted(p.parent.name for p in parent.glob(f"*/{RUN_FILE}")) if parent.is_dir() else []
        )
        listing = f"runs in {parent}: {', '.join(runs)}" if runs else f"no runs in {parent}"
        raise RunError(f"{run_dir} is not a run directory (no {RUN_FILE}); {listing}")
    try:
        meta = json.loads(path.read_text())
        if not isinstance(meta, dict) or not isinstance(meta.get("spec"), dict):
            raise ValueError("expected a JSON object with a 'spec' object")
        if not isinstance(meta.get("run_id"), str | None):
            raise ValueError(f"'run_id' must be a string, got {meta['run_id']!r}")
        return RunSpec.from_json(meta["spec"]), meta
    except (ValueError, KeyError, TypeError, AttributeError, OSError) as error:
        cause = " ".join(str(error).split())
        raise RunError(
            f"{path} is not a valid run file: {cause}; it was damaged or edited: put back the "
            "run's own run.json"
        ) from error


def read_spec(run_dir: str | os.PathLike[str]) -> RunSpec:
    """The :class:`RunSpec` of a run directory.

    Raises:
        RunError: If ``run_dir`` is not a run directory (lists the runs beside it), or its
            ``run.json`` is damaged or holds settings of the wrong type.
    """
    return read_run(Path(run_dir))[0]
