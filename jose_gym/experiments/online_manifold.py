"""A latent run's online manifold: checkpointed with the run, rebuilt on resume, lent to evaluation.

``jose train JoSE-<task>-v0 --algo sac --learn-manifold`` (``RunSpec.manifold["learn"]``) lets
the latent env fine-tune its manifold's dynamics model online while the agent learns
(:class:`~jose_gym.manifold.online.OnlineDynamics`). That model is part of the run's state as
much as the agent is, so each checkpoint keeps it in ``checkpoint/manifold.pt``
(:data:`~jose_gym.experiments.checkpoint.MANIFOLD_FILE`, in the manifest with the other files):
the training env's :meth:`~jose_gym.JoSEActionWrapper.manifold_state` (weights and normaliser,
Adam and its schedule, every stored transition, the batch generator, the cadence and counters,
acting's dropout generator and guard) and the inner commands of the episode in progress.

A resume (:func:`restore_episodes`) rebuilds that episode from its reset with those commands,
not through the manifold, since the model may have changed during it, then puts the state
back: the resumed run goes on as the uninterrupted one, step for step and bit for bit on the
same machine and thread count (the tests check the model, its Adam state and the CSVs).

Evaluation acts on the manifold as it stands, frozen: the evaluation env is built with
``learn=False`` (:func:`frozen_settings`) and given the training env's weights before each
evaluation (:func:`lend`); ``jose eval`` (and ``jose video``, ``jose analyze``) give it the
checkpoint's (:func:`lend_saved`). ``run.json`` records what the manifold was
(:func:`manifold_record`).

Example:
    >>> manifold_record("JoSE-MuscleFinger-v0", {"pretrained": True})["summary"]
    'the shipped manifold musclefinger_rank3, frozen'
    >>> record = manifold_record("JoSE-MuscleFinger-v0",
    ...                          {"pretrained": True, "learn": True, "lr": 1e-4})
    >>> record["learning"], record["online_settings"]["lr"]
    ('online', 0.0001)
    >>> frozen_settings({"pretrained": True, "learn": True, "lr": 1e-4})
    {'pretrained': True, 'learn': False}
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, BinaryIO

import torch

from jose_gym.envs.latent import ONLINE_LEARNING_SETTINGS
from jose_gym.envs.registration import is_latent_id, pretrained_name
from jose_gym.experiments import checkpoint as ckpt
from jose_gym.manifold import ManifoldConfig

__all__ = [
    "frozen_settings",
    "learns_online",
    "lend",
    "lend_saved",
    "manifold_record",
    "read_states",
    "restore_episodes",
    "saved_weights",
    "write_states",
]

_FORMAT = "jose_gym.online-manifold"
_VERSION = 1


def learns_online(manifold: Mapping[str, Any]) -> bool:
    """Whether a run's latent env settings fine-tune the manifold online (``learn=True``)."""
    return bool(manifold.get("learn", False))


def frozen_settings(manifold: Mapping[str, Any]) -> dict[str, Any]:
    """The latent env settings of an online run's evaluation env: the same manifold, frozen
    (``learn=False``, without online learning's settings); it acts on lent weights."""
    kept = {k: v for k, v in manifold.items() if k not in ONLINE_LEARNING_SETTINGS}
    return {**kept, "learn": False}


def manifold_record(env_id: str, manifold: Mapping[str, Any]) -> dict[str, Any] | None:
    """What a run's manifold was, for ``run.json``: its source, frozen or fine-tuned online
    with which settings, and a one-line summary; ``None`` for a run not on a latent id.

    Args:
        env_id: The id the run trains on (``RunPlan.env_id``, ``RunSpec.env_id``): a latent
            id, or a raw one (JoSEPi, SAR, a raw task), which has no manifold to record.
        manifold: Its latent env settings (``RunSpec.manifold``, already checked).
    """
    if not is_latent_id(env_id):
        return None
    subspace = manifold.get("subspace", "state")
    dynamics = manifold.get("dynamics")
    if dynamics is not None:
        source, where = "checkpoint", os.fspath(dynamics)
        what = f"the manifold of {where}"
    elif manifold.get("pretrained") is False:
        source, where, what = "untrained", None, "an untrained manifold (random weights)"
    else:
        source, where = "shipped", pretrained_name(env_id)
        what = f"the shipped manifold {where}"
    if subspace != "state":
        what = f"the static {subspace} subspace shipped beside {what.removeprefix('the ')}"
    record: dict[str, Any] = {"source": source, "checkpoint": where, "subspace": subspace}
    if not learns_online(manifold):
        return {**record, "learning": "frozen", "summary": f"{what}, frozen"}
    defaults = ManifoldConfig()
    settings = {
        name: manifold.get(name, getattr(defaults, name)) for name in ONLINE_LEARNING_SETTINGS
    }
    summary = (
        f"{what}, fine-tuned online ({settings['gradient_steps']} updates of batch "
        f"{settings['batch_size']} at lr {settings['lr']:g} every {settings['train_every']} "
        f"transitions from {settings['learning_starts']}, replay memory "
        f"{settings['buffer_size']})"
    )
    evaluation = "on the manifold as it stood at the evaluation (or checkpoint), frozen"
    return {
        **record,
        "learning": "online",
        "online_settings": settings,
        "evaluation": evaluation,
        "summary": summary,
    }


def write_states(venv: Any, file: BinaryIO) -> None:
    """Write every sub-env's :meth:`~jose_gym.JoSEActionWrapper.manifold_state` to ``file``
    (``torch.save``; :func:`read_states` reads it back with ``weights_only=True``).

    Args:
        venv: The training sub-envs (a :mod:`~jose_gym.experiments.parallel` vec env).
        file: An open binary file (a checkpoint's staging copy of ``manifold.pt``).
    """
    states = venv.call_each("manifold_state")
    torch.save({"format": _FORMAT, "version": _VERSION, "sub_envs": states}, file)


def read_states(path: Path, n_envs: int) -> list[dict[str, Any]]:
    """The sub-envs' manifold states of a checkpoint's ``manifold.pt`` (:func:`write_states`).

    Raises:
        CheckpointError: If the file is missing, unreadable, of another format or holds
            another number of sub-envs (the message names the file and the way out).
    """
    path = Path(path)
    with ckpt.reading(path, "the online manifold"):
        payload = torch.load(path, map_location="cpu", weights_only=True)
        if not isinstance(payload, dict) or payload.get("format") != _FORMAT:
            raise ValueError("not a jose_gym online manifold file")
        states = payload["sub_envs"]
        if not isinstance(states, list) or len(states) != n_envs:
            raise ValueError(f"it holds {len(states)} sub-envs' manifolds, the run has {n_envs}")
    return states


def restore_episodes(
    venv: Any, snapshots: Sequence[Mapping[str, Any]], states: Sequence[Mapping[str, Any]] | None
) -> None:
    """Rebuild every sub-env at its episode snapshot, and its online manifold if ``states``.

    A sub-env with an online manifold replays its episode's inner commands
    (:meth:`~jose_gym.JoSEActionWrapper.replay_inner_actions`), learning nothing, then takes
    its saved state back; without ``states`` this is the episode replay alone, as for a
    frozen manifold.
    """
    if states is not None:
        venv.call_each("replay_inner_actions", [(s["episode_actions"],) for s in states])
    venv.call_each("restore", [(snapshot,) for snapshot in snapshots])
    if states is not None:
        venv.call_each("load_manifold_state", [(state,) for state in states])


def lend(source: Any, target: Any) -> None:
    """Give the evaluation env ``target`` the weights of the first training sub-env of
    ``source`` (both vec envs of :mod:`~jose_gym.experiments.parallel`)."""
    weights = source.call_each("manifold_weights")[0]
    target.call_each("load_manifold_weights", [(weights,)] * target.num_envs)


def saved_weights(states: Sequence[Mapping[str, Any]]) -> dict[str, torch.Tensor]:
    """The model weights and normaliser of a checkpoint's first sub-env (:func:`read_states`):
    the manifold the run's evaluations act on."""
    return states[0]["learner"]["model"]


def lend_saved(states: Sequence[Mapping[str, Any]], target: Any) -> None:
    """Give the evaluation env ``target`` the weights of a checkpoint's first sub-env
    (:func:`read_states`)."""
    weights = saved_weights(states)
    target.call_each("load_manifold_weights", [(weights,)] * target.num_envs)
