"""Per-state measures of a manifold against the simulator: reference, distance, energy, reach.

At one physics state of a MuJoCo body, the simulator's own *input matrix* ``G`` (``[n, m]``:
``n`` the layout's DoFs, ``m`` its actuators) is fitted by least squares over play-like unit
commands, each stepped from that exact state (:func:`least_squares_reference`); its top-``k``
row space is the per-state *oracle* (:func:`top_subspaces`). A manifold is a ``[m, k]`` basis
``theta`` at the state, scored three ways:

* *distance*: the normalised chordal distance of ``span(theta)`` to the oracle
  (:func:`subspace_distance`; 0 the same subspace, 1 orthogonal, a random ``k``-subspace of
  ``R^m`` sits near ``sqrt(1 - k / m)``);
* *energy kept*: ``||G P_theta||_F^2 / ||G||_F^2`` (:func:`energy_kept`), the share of the
  input matrix that the manifold's commands can drive;
* *reach*: ``1/2 logdet(Cov[y'] + floor I)`` in nats (:func:`reach_nats`) of the next joint
  velocities ``y'`` reached through the wrapper's map ``u = tanh(latent_scale theta z)`` from
  that state, ``z`` uniform in ``[-1, 1]^k`` (:func:`wrapper_commands`, :func:`next_targets`,
  :func:`velocity_spectrum`), and normalised per state as ``(x - random) / (oracle - random)``
  (:func:`normalised_reach`).

Beside the manifold: the best static subspace (the Fréchet mean of the *other* states'
oracles, :func:`leave_one_out_static`), a random subspace (:func:`random_subspaces`) and the
manifold frozen at another state (:func:`other_state_index`, :func:`other_state_distance`).
The seeds of every draw (:func:`reference_generator`, :func:`latent_generator`,
:func:`random_generator`) are those of ``benchmarks/manifold_physics.py``, which uses these
functions, so that its figures and :func:`jose_gym.check.check_manifold`'s agree.

Commands are in *unit* coordinates: the actuators' env actions rescaled from their bounds to
``[-1, 1]`` (for MyoSuite the env action itself), as the dynamics model and the wrapper use
them; the env receives them in its action space's dtype, as play and the wrapper send them.
Everything is float64 numpy; the env is never stepped (:func:`jose_gym.body.finite_difference.
next_qvel` replays a step on a private copy of the state).

Example:
    >>> g = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 2.0, 0.0, 0.0]])[None]  # one state
    >>> oracle = top_subspaces(g, 2)
    >>> float(subspace_distance(oracle, oracle)[0]), float(energy_kept(g, oracle)[0])
    (0.0, 1.0)
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch

from jose_gym.body.finite_difference import actuator_env, next_qvel
from jose_gym.body.mujoco_access import BodyLayout
from jose_gym.body.play import PINK_STD
from jose_gym.math.grassmann import frechet_mean, normalized_chordal_distance, projection
from jose_gym.math.precoding import optimal_precoder

__all__ = [
    "DEFAULT_REACH_FLOOR",
    "affine_input_matrix",
    "energy_kept",
    "latent_generator",
    "least_squares_reference",
    "leave_one_out_static",
    "mean_sem",
    "next_targets",
    "normalised_reach",
    "other_state_distance",
    "other_state_index",
    "play_like_commands",
    "random_generator",
    "random_subspaces",
    "reach_nats",
    "reference_generator",
    "subspace_distance",
    "top_subspaces",
    "velocity_spectrum",
    "wrapper_commands",
]

DEFAULT_REACH_FLOOR = 1e-2
"""``(rad/s)^2`` added to the covariance of the reached velocities: directions the manifold
moves less than 0.1 rad/s count as not reached, instead of sending the logdet to -inf."""


# --------------------------------------------------------------------------- seeded draws


def reference_generator(seed: int, index: int) -> np.random.Generator:
    """The generator of the least-squares commands at state ``index``: ``seed + 100 index``.

    Its first :func:`play_like_commands` draw fits the reference, its second the refit.
    """
    return np.random.default_rng(seed + 100 * index)


def latent_generator(seed: int, index: int) -> np.random.Generator:
    """The generator of the reach latents at state ``index``: ``seed + 31 index + 5`` (the same
    latents for every subspace at a state)."""
    return np.random.default_rng(seed + 31 * index + 5)


def random_generator(seed: int) -> np.random.Generator:
    """The generator of the random subspaces: ``seed + 7``."""
    return np.random.default_rng(seed + 7)


# --------------------------------------------------------------------------- the reference


def play_like_commands(rng: np.random.Generator, n: int, action_dim: int) -> np.ndarray:
    """Unit commands distributed like one step of play's pink noise (std ``PINK_STD``, clipped).

    Args:
        rng: The generator.
        n: Number of commands.
        action_dim: ``m``, the layout's actuators.

    Returns:
        Float64 ``[n, m]`` in ``[-1, 1]``.

    Example:
        >>> play_like_commands(np.random.default_rng(0), 5, 3).shape
        (5, 3)
    """
    return np.clip(PINK_STD * rng.standard_normal((n, action_dim)), -1.0, 1.0)


def next_targets(env: Any, layout: BodyLayout, units: np.ndarray) -> np.ndarray:
    """The next ``qvel[layout.dof_ids]`` one env step reaches from the current state, per command.

    The layout's actuators get ``centre + half_range * u`` of their action bounds, the others
    the middle of theirs (as the wrapper holds them); the action is cast to the env's action
    dtype, as the wrapper sends it. The env is not changed.

    Args:
        env: A (wrapped) MuJoCo env at the state to measure, taking ``env.unwrapped``'s actions.
        layout: Its actuators and DoFs.
        units: ``[N, m]`` unit commands in ``[-1, 1]``.

    Returns:
        Float64 ``[N, n]``.

    Example:
        >>> from jose_gym.envs.muscle_finger import MuscleFingerReachEnv
        >>> env = MuscleFingerReachEnv()
        >>> _ = env.reset(seed=0)
        >>> next_targets(env, BodyLayout.from_env(env), np.zeros((2, 7))).shape
        (2, 3)
    """
    space = actuator_env(env).action_space
    low, high = np.asarray(space.low, np.float64), np.asarray(space.high, np.float64)
    centre, half = (low + high) / 2.0, (high - low) / 2.0
    ids = list(layout.actuator_ids)
    actions = np.repeat(centre[None], units.shape[0], axis=0)
    actions[:, ids] = centre[ids] + half[ids] * units
    return next_qvel(env, actions.astype(space.dtype))[:, list(layout.dof_ids)]


def affine_input_matrix(units: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """``G`` of the least-squares fit ``y' = f + G u`` (regressed on ``[1, u]``).

    Args:
        units: ``[N, m]`` commands, ``N > m``.
        targets: ``[N, n]`` next velocities they reached.

    Returns:
        Float64 ``[n, m]``.

    Example:
        >>> u = np.random.default_rng(0).uniform(-1, 1, (10, 2))
        >>> affine_input_matrix(u, 3.0 + u @ np.array([[1.0], [2.0]])).round(6).tolist()
        [[1.0, 2.0]]
    """
    design = np.column_stack([np.ones(units.shape[0]), units])
    return np.linalg.lstsq(design, targets, rcond=None)[0][1:].T


def least_squares_reference(env: Any, layout: BodyLayout, units: np.ndarray) -> np.ndarray:
    """The simulator's input matrix at the env's current state: :func:`affine_input_matrix` of
    the commands and the velocities :func:`next_targets` reaches with them.

    It is :func:`jose_gym.body.finite_difference.least_squares_input_matrix` with the env
    action in its own dtype (float32 for MyoSuite, as play and the wrapper send it; that
    function steps float64 actions, which differ in the last digits).

    Args:
        env: A (wrapped) MuJoCo env at the state to measure.
        layout: Its actuators and DoFs.
        units: ``[N, m]`` unit commands in ``[-1, 1]``, ``N > m`` (e.g. :func:`play_like_commands`).

    Returns:
        Float64 ``[n, m]``.

    Raises:
        ValueError: With ``N <= m`` commands (the affine fit is underdetermined).
    """
    if units.ndim != 2 or units.shape[1] != layout.action_dim:
        raise ValueError(
            f"units must be [N, {layout.action_dim}] (one unit command per layout actuator), "
            f"got shape {units.shape}"
        )
    if units.shape[0] <= layout.action_dim:
        raise ValueError(
            f"an affine fit of {layout.action_dim} actuators needs more than "
            f"{layout.action_dim} commands, got {units.shape[0]}: draw more"
        )
    return affine_input_matrix(units, next_targets(env, layout, units))


def top_subspaces(matrices: np.ndarray, k: int) -> np.ndarray:
    """The top-``k`` row space of each matrix (its leading right singular vectors).

    Args:
        matrices: ``[S, n, m]`` input matrices, one per state.
        k: ``1 <= k <= min(n, m)``.

    Returns:
        Float64 ``[S, m, k]``, orthonormal columns by decreasing singular value.
    """
    return np.stack(
        [
            optimal_precoder(torch.as_tensor(g, dtype=torch.float64), rank=k).numpy()
            for g in matrices
        ]
    )


# --------------------------------------------------------------------------- distance, energy


def subspace_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Normalised chordal distance between the spans of ``a`` and ``b``, per state, in ``[0, 1]``.

    Args:
        a: ``[S, m, k]`` bases (any, orthonormal or not).
        b: ``[S, m, k]`` bases.

    Returns:
        Float64 ``[S]``.

    Example:
        >>> e = np.eye(4)[None]
        >>> subspace_distance(e[:, :, :2], e[:, :, 2:]).round(12).tolist()
        [1.0]
    """
    return normalized_chordal_distance(torch.as_tensor(a), torch.as_tensor(b)).numpy()


def energy_kept(matrices: np.ndarray, bases: np.ndarray) -> np.ndarray:
    """``||G P||_F^2 / ||G||_F^2`` per state, ``P`` the projection onto ``span(basis)``.

    Args:
        matrices: ``[S, n, m]`` input matrices ``G``.
        bases: ``[S, m, k]`` bases.

    Returns:
        Float64 ``[S]`` in ``[0, 1]``.

    Example:
        >>> g = np.array([[[3.0, 4.0]]])
        >>> energy_kept(g, np.array([[[1.0], [0.0]]])).round(2).tolist()
        [0.36]
    """
    p = projection(torch.as_tensor(bases, dtype=torch.float64)).numpy()
    kept = np.einsum("snm,sml->snl", matrices, p)
    return (kept**2).sum(axis=(1, 2)) / (matrices**2).sum(axis=(1, 2))


# --------------------------------------------------------------------------- comparisons


def leave_one_out_static(spans: np.ndarray) -> np.ndarray:
    """Per state, the chordal Fréchet mean of the *other* states' subspaces: the best single
    subspace for that state that was not fitted on it.

    Args:
        spans: ``[S, m, k]``, ``S >= 2``.

    Returns:
        Float64 ``[S, m, k]``, orthonormal.
    """
    n = spans.shape[0]
    keep = ~np.eye(n, dtype=bool)
    return np.stack([frechet_mean(torch.as_tensor(spans[keep[s]])).numpy() for s in range(n)])


def random_subspaces(n: int, m: int, k: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` random ``k``-subspaces of ``R^m`` (QR of Gaussian matrices), float64 ``[n, m, k]``."""
    return np.linalg.qr(rng.standard_normal((n, m, k)))[0]


def other_state_index(n: int) -> np.ndarray:
    """For each of ``n`` states, the one whose manifold it is frozen at: ``n // 2`` further on
    (mostly in another rollout), ``int64 [n]``.

    Example:
        >>> other_state_index(4).tolist()
        [2, 3, 0, 1]
    """
    return (np.arange(n) + max(1, n // 2)) % n


def other_state_distance(bases: np.ndarray, oracle: np.ndarray) -> np.ndarray:
    """Per state ``s``: the mean distance of the manifold at every other state to ``s``'s
    oracle (the manifold frozen anywhere else), float64 ``[S]``.

    Args:
        bases: ``[S, m, k]`` the manifold at each state.
        oracle: ``[S, m, k]`` the per-state oracles.
    """
    n = bases.shape[0]
    i, j = np.triu_indices(n, 1)
    pair = subspace_distance(bases[np.r_[i, j]], oracle[np.r_[j, i]])
    at = np.r_[j, i]  # the state whose oracle each pair measures against
    return np.array([pair[at == s].mean() for s in range(n)])


# --------------------------------------------------------------------------- reach


def wrapper_commands(latents: np.ndarray, basis: np.ndarray, latent_scale: float) -> np.ndarray:
    """The wrapper's map ``u = tanh(latent_scale theta z)`` per latent, in float64.

    (:class:`~jose_gym.manifold.LatentActionMap` computes the same in float32.)

    Args:
        latents: ``[N, k]``.
        basis: ``[m, k]``.
        latent_scale: The gain (the wrapper's default ``sqrt(3 m / k)``).

    Returns:
        Float64 ``[N, m]`` in ``(-1, 1)``.
    """
    return np.tanh(latent_scale * latents @ basis.T)


def velocity_spectrum(targets: np.ndarray) -> np.ndarray:
    """Eigenvalues (ascending) of the sample covariance of reached velocities ``[N, n]``: the
    reach at any floor follows from them (:func:`reach_nats`), float64 ``[n]``.

    Example:
        >>> velocity_spectrum(np.array([[0.0], [2.0]])).tolist()  # one DoF: its variance
        [2.0]
    """
    return np.linalg.eigvalsh(np.atleast_2d(np.cov(targets.T)))


def reach_nats(eigenvalues: np.ndarray, floor: float = DEFAULT_REACH_FLOOR) -> np.ndarray:
    """``1/2 logdet(Cov + floor I)`` from the covariance eigenvalues ``[..., n]``, in nats.

    Example:
        >>> round(float(reach_nats(np.array([1.0, 1.0]), floor=0.0)), 6)
        0.0
    """
    return 0.5 * np.log(np.asarray(eigenvalues) + floor).sum(axis=-1)


def normalised_reach(reach: np.ndarray, random: np.ndarray, oracle: np.ndarray) -> np.ndarray:
    """``(x - random) / (oracle - random)`` per state: 0 a random subspace's reach, 1 the
    oracle's."""
    return (np.asarray(reach) - random) / (np.asarray(oracle) - random)


def mean_sem(values: Any) -> tuple[float, float]:
    """Mean and standard error of the finite values (``nan`` when there are none; s.e.m. 0
    for one).

    Example:
        >>> mean_sem([1.0, 2.0, 3.0, float("nan")])
        (2.0, 0.5773502691896258)
    """
    values = np.asarray(values, np.float64)
    values = values[np.isfinite(values)]
    if values.size == 0:
        return math.nan, math.nan
    sem = values.std(ddof=1) / math.sqrt(values.size) if values.size > 1 else 0.0
    return float(values.mean()), float(sem)
