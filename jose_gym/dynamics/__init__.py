"""Learned control-affine Gaussian dynamics ``p(y'|s, a) = N(f(s) + G(s) a, Q(s))``.

The model (:class:`ControlAffineDynamics`) is an MLP with MC dropout that outputs the drift,
the input matrix (full or low rank ``G = L R``) and a diagonal noise; its row space gives the
JoSE action manifold via :meth:`ControlAffineDynamics.precoder`. Training
(:class:`DynamicsTrainer`) is maximum likelihood (:func:`gaussian_nll`) on transitions from a
:class:`TransitionBuffer`; :func:`save_dynamics` / :func:`load_dynamics` write and read one-file
checkpoints, checksummed and checked for non-finite or absurd weights
(:mod:`jose_gym.dynamics.checkpoint`). :func:`resolve_device` reads the device name that
JoSEPi, :func:`~jose_gym.dynamics.pretraining.pretrain_dynamics` and the wrappers' online
learner train on (:mod:`jose_gym.dynamics.device`).

Example:
    >>> import torch
    >>> from jose_gym.dynamics import ControlAffineDynamics, DynamicsTrainer, TransitionBuffer
    >>> model = ControlAffineDynamics(4, 6, 10, rank=3, hidden_sizes=(32,), dropout=(0.1,))
    >>> buf = TransitionBuffer(1000, state_dim=4, action_dim=10, target_dim=6)
    >>> buf.add(torch.randn(500, 4), torch.rand(500, 10) * 2 - 1, torch.randn(500, 6))
    >>> losses = DynamicsTrainer(model, lr=1e-3, batch_size=64).fit(buf, 3)
    >>> model.precoder(torch.randn(2, 4)).shape
    torch.Size([2, 10, 3])
"""

from __future__ import annotations

from jose_gym.dynamics import fork_safety as _fork_safety  # noqa: F401  (one thread per fork)
from jose_gym.dynamics.buffer import TransitionBuffer
from jose_gym.dynamics.checkpoint import (
    FORMAT_TAG,
    FORMAT_VERSION,
    MAX_ABS_STATISTIC,
    MAX_ABS_WEIGHT,
    DynamicsCheckpointError,
    load_dynamics,
    payload_checksum,
    save_dynamics,
)
from jose_gym.dynamics.device import DEVICE_NAMES, device_name, resolve_device
from jose_gym.dynamics.loss import evaluate_nll, gaussian_nll, transition_nll
from jose_gym.dynamics.network import (
    ControlAffineDynamics,
    DynamicsParams,
    HeadLayout,
    precoder_of,
)
from jose_gym.dynamics.normalizer import RunningNormalizer
from jose_gym.dynamics.table_ii import TABLE_II, DynamicsSettings
from jose_gym.dynamics.trainer import (
    DynamicsTrainer,
    NLLForward,
    NLLUpdate,
    autograd_enabled,
    nll_forward,
    nll_step,
    nll_update,
)

__all__ = [
    "DEVICE_NAMES",
    "FORMAT_TAG",
    "FORMAT_VERSION",
    "MAX_ABS_STATISTIC",
    "MAX_ABS_WEIGHT",
    "TABLE_II",
    "ControlAffineDynamics",
    "DynamicsCheckpointError",
    "DynamicsParams",
    "DynamicsSettings",
    "DynamicsTrainer",
    "HeadLayout",
    "NLLForward",
    "NLLUpdate",
    "RunningNormalizer",
    "TransitionBuffer",
    "autograd_enabled",
    "device_name",
    "evaluate_nll",
    "gaussian_nll",
    "load_dynamics",
    "nll_forward",
    "nll_step",
    "nll_update",
    "payload_checksum",
    "precoder_of",
    "resolve_device",
    "save_dynamics",
    "transition_nll",
]
