"""Seeded rollouts of a body for the analyses: transitions with contacts and episode marks.

:func:`collect_rollouts` drives a MuJoCo env with one of three policies and returns
:class:`Rollouts`: the transitions ``(s, a, y')`` the dynamics model predicts, the next state
``s'``, the episode and step of each transition, and the fingertip contact states at ``s`` and
``s'`` (:mod:`jose_gym.analysis.contacts`).

| policy | commands |
|---|---|
| ``"pink"`` | pink (1/f) noise on the muscles, as the shipped models' play |
| ``"uniform"`` | uniform random muscle commands |
| ``"latent"`` | pink noise on the latent action of the analysed model's manifold |

The first two are :func:`~jose_gym.body.play.collect_play_data`'s play; ``"latent"`` acts
through :class:`~jose_gym.JoSEActionWrapper` (frozen, dropout off): the muscle patterns an
agent on the manifold makes. A trained ``jose train`` run's agent makes the same rollouts
(``policy`` ``"run"``) in :mod:`jose_gym.analysis.trained`.

Held out. A rollout seed other than the checkpoint's play seed (``jose pretrain --seed``,
recorded in its metadata) gives states the model never saw; the CLI defaults to seed 1000,
the shipped models were played with seed 0.

Example:
    >>> import gymnasium as gym, jose_gym
    >>> rollouts = collect_rollouts(gym.make("JoSE-MuscleFinger-Muscles-v0"), steps=30, seed=1)
    >>> len(rollouts), rollouts.states.shape, rollouts.actions.shape, rollouts.targets.shape
    (30, (30, 13), (30, 7), (30, 3))
    >>> rollouts.fingertips, bool(rollouts.contact_switch.any())  # its geoms never collide
    (('distal',), False)
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import gymnasium as gym
import mujoco
import numpy as np

from jose_gym.analysis.contacts import ContactReader, contact_switches
from jose_gym.body.mujoco_access import BodyLayout, dof_names, find_mujoco, physics_state
from jose_gym.body.play import DEFAULT_HORIZON, PINK_STD, collect_play_data, colored_noise
from jose_gym.dynamics import ControlAffineDynamics
from jose_gym.progress import progress_bar

__all__ = ["POLICIES", "Policy", "Rollouts", "collect_rollouts", "muscle_names"]

Policy = Literal["pink", "uniform", "latent"]
POLICIES: tuple[str, ...] = ("pink", "uniform", "latent")


def muscle_names(model: mujoco.MjModel, actuator_ids: Any) -> tuple[str, ...]:
    """Actuator names (``"actuator<i>"`` for an unnamed one), e.g. the MyoHand's ``"FDS2"``.

    Example:
        >>> from jose_gym.envs.muscle_finger import MuscleFingerReachEnv
        >>> muscle_names(MuscleFingerReachEnv().model, [0, 3])
        ('flexor_mcp', 'fdp')
    """
    return tuple(
        mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, int(i)) or f"actuator{int(i)}"
        for i in actuator_ids
    )


_PER_TRANSITION = (
    "states",
    "actions",
    "targets",
    "next_states",
    "episodes",
    "steps",
    "contacts_before",
    "contacts_after",
)
"""The fields of :class:`Rollouts` with one row per transition, ``states`` first."""


@dataclass(frozen=True, eq=False)
class Rollouts:
    """Transitions of seeded rollouts, in order, with what the analyses need of each.

    Attributes:
        states: ``[N, state_dim]`` float32 physics states ``s`` (the model's input).
        actions: ``[N, action_dim]`` float32 commands in unit coordinates (the model's ``a``).
        targets: ``[N, target_dim]`` float32 next velocities ``y'`` of the layout's DoFs.
        next_states: ``[N, state_dim]`` float32 states ``s'`` after the step.
        episodes: ``[N]`` int64 episode index, from 0, in order.
        steps: ``[N]`` int64 step of the transition within its episode (from 0).
        contacts_before: ``[N, n_tips]`` bool fingertip contact states at ``s``.
        contacts_after: ``[N, n_tips]`` bool fingertip contact states at ``s'``.
        fingertips: Names of the fingertip bodies (the columns of the contact states).
        muscles: Names of the layout's actuators (the columns of ``actions``).
        dofs: Names of the layout's DoFs (the columns of ``targets``).
        policy: How the commands were made (:data:`POLICIES`, or ``"run"``: a trained agent).
        seed: The rollout seed.
        dropped: Transitions discarded because the simulation went unstable.
    """

    states: np.ndarray
    actions: np.ndarray
    targets: np.ndarray
    next_states: np.ndarray
    episodes: np.ndarray
    steps: np.ndarray
    contacts_before: np.ndarray
    contacts_after: np.ndarray
    fingertips: tuple[str, ...]
    muscles: tuple[str, ...]
    dofs: tuple[str, ...]
    policy: str
    seed: int
    dropped: int = field(default=0)

    def __post_init__(self) -> None:
        n = self.states.shape[0]
        for name in _PER_TRANSITION[1:]:
            if getattr(self, name).shape[0] != n:
                raise ValueError(
                    f"Rollouts.{name} has {getattr(self, name).shape[0]} rows, states has {n}"
                )
        if self.contacts_before.shape != self.contacts_after.shape:
            raise ValueError("Rollouts contact states before and after differ in shape")
        if self.contacts_before.shape[1] != len(self.fingertips):
            raise ValueError("Rollouts needs one fingertip name per contact column")

    def __len__(self) -> int:
        return int(self.states.shape[0])

    @property
    def n_episodes(self) -> int:
        """Number of episodes the transitions come from."""
        return int(np.unique(self.episodes).size)

    @property
    def contact_switch(self) -> np.ndarray:
        """``[N]`` bool: the contact-switch label ``c`` of each transition."""
        return contact_switches(self.contacts_before, self.contacts_after)

    def consecutive_pairs(self) -> np.ndarray:
        """Indices ``i`` whose next row ``i + 1`` is the next step of the same episode.

        Returns:
            ``[P]`` int64: pairs ``(i, i + 1)`` of consecutive states ``s_t, s_{t+1}``.
        """
        same = (self.episodes[1:] == self.episodes[:-1]) & (self.steps[1:] == self.steps[:-1] + 1)
        return np.flatnonzero(same).astype(np.int64)

    def first_episodes(self, count: int) -> Rollouts:
        """The transitions of the first ``count`` episodes."""
        order = np.unique(self.episodes)[:count]
        keep = np.isin(self.episodes, order)
        return dataclasses.replace(
            self, **{name: getattr(self, name)[keep] for name in _PER_TRANSITION}
        )

    def describe(self) -> dict[str, Any]:
        """A JSON-able summary: policy, seed, sizes, episodes, drops, fingertips."""
        return {
            "policy": self.policy,
            "seed": self.seed,
            "transitions": len(self),
            "episodes": self.n_episodes,
            "dropped": self.dropped,
            "fingertips": list(self.fingertips),
        }


class _Recorder(gym.Wrapper):
    """Records every step of the env it wraps: states, target, contacts, episode marks."""

    def __init__(self, env: gym.Env, layout: BodyLayout, contacts: ContactReader) -> None:
        super().__init__(env)
        self._actuators = np.asarray(layout.actuator_ids, dtype=np.int64)
        self._dofs = np.asarray(layout.dof_ids, dtype=np.int64)
        self._contacts = contacts
        self.records: dict[str, list[Any]] = {
            key: []
            for key in (
                "state",
                "action",
                "target",
                "next_state",
                "before",
                "after",
                "episode",
                "step",
            )
        }
        self._episode = -1
        self._step = 0
        self._current: tuple[np.ndarray, np.ndarray] | None = None

    def _observe(self) -> tuple[np.ndarray, np.ndarray]:
        model, data = find_mujoco(self.env)
        state = physics_state(model, data, self._actuators).astype(np.float32)
        return state, self._contacts(model, data)

    def reset(self, **kwargs: Any) -> Any:
        result = self.env.reset(**kwargs)
        self._episode += 1
        self._step = 0
        self._current = self._observe()
        return result

    def step(self, action: Any) -> Any:
        if self._current is None:
            raise RuntimeError("reset the env before stepping it")
        state, before = self._current
        result = self.env.step(action)
        _, data = find_mujoco(self.env)
        self._current = self._observe()
        rec = self.records
        rec["state"].append(state)
        rec["action"].append(np.array(action, dtype=np.float64, copy=True))
        rec["target"].append(data.qvel[self._dofs].astype(np.float32))
        rec["next_state"].append(self._current[0])
        rec["before"].append(before)
        rec["after"].append(self._current[1])
        rec["episode"].append(self._episode)
        rec["step"].append(self._step)
        self._step += 1
        return result


def _horizon(env: gym.Env) -> int:
    """The env's episode length (its spec's), at least 2; :data:`DEFAULT_HORIZON` if none."""
    spec = getattr(env, "spec", None)
    return max(2, int(getattr(spec, "max_episode_steps", None) or DEFAULT_HORIZON))


def _rollout_steps(env: gym.Env, steps: int | None, episodes: int | None) -> int:
    """Transitions to collect for ``steps`` or ``episodes`` (exactly one given, positive)."""
    if (steps is None) == (episodes is None):
        raise ValueError("give the rollouts' size as steps=N (transitions) or episodes=N, one")
    size = steps if steps is not None else episodes
    if isinstance(size, bool) or not isinstance(size, int | np.integer) or size < 1:
        raise ValueError(f"the rollouts' size must be a positive int, got {size!r}")
    return int(steps) if steps is not None else int(episodes) * _horizon(env)


def _assemble(
    recorder: _Recorder,
    kept: list[int],
    dropped: int,
    *,
    action_space: Any,
    layout: BodyLayout,
    policy: str,
    seed: int,
    episodes: int | None,
) -> Rollouts:
    """:class:`Rollouts` of the ``kept`` records; ``action_space`` (the muscle env's) gives
    the unit coordinates of the commands; ``episodes``: keep the first that many."""
    rec = recorder.records
    model, _ = find_mujoco(recorder)
    low = np.asarray(action_space.low, dtype=np.float64)[list(layout.actuator_ids)]
    high = np.asarray(action_space.high, dtype=np.float64)[list(layout.actuator_ids)]
    actions = np.stack([rec["action"][i] for i in kept])[:, list(layout.actuator_ids)]
    n_tips = len(recorder._contacts.names)

    def stack(key: str, dtype: Any, width: int | None = None) -> np.ndarray:
        if not kept:
            return np.zeros((0,) if width is None else (0, width), dtype=dtype)
        return np.stack([np.asarray(rec[key][i]) for i in kept]).astype(dtype)

    episode_ids = stack("episode", np.int64)
    _, episode_ids = np.unique(episode_ids, return_inverse=True)  # 0, 1, ... in order
    rollouts = Rollouts(
        states=stack("state", np.float32),
        actions=((actions - (low + high) / 2.0) / ((high - low) / 2.0)).astype(np.float32),
        targets=stack("target", np.float32),
        next_states=stack("next_state", np.float32),
        episodes=episode_ids.astype(np.int64),
        steps=stack("step", np.int64),
        contacts_before=stack("before", bool, n_tips).reshape(len(kept), n_tips),
        contacts_after=stack("after", bool, n_tips).reshape(len(kept), n_tips),
        fingertips=recorder._contacts.names,
        muscles=muscle_names(model, layout.actuator_ids),
        dofs=tuple(dof_names(model, layout.dof_ids)),
        policy=policy,
        seed=int(seed),
        dropped=int(dropped),
    )
    return rollouts.first_episodes(int(episodes)) if episodes is not None else rollouts


def _drive(
    env: gym.Env,
    recorder: _Recorder,
    n_steps: int,
    act: Callable[[Any, bool], Any],
    *,
    seed: int,
    desc: str,
    progress: bool,
) -> tuple[list[int], int]:
    """Step ``env`` (``recorder`` at or inside it) until ``n_steps`` finite transitions.

    ``act(obs, fresh)`` gives each action (``fresh``: the episode's first step); an episode
    ends when the env says so or a step goes non-finite (that step is dropped). The first
    reset is seeded ``seed``. Returns the kept record indices and the number dropped.
    """
    kept: list[int] = []
    dropped = 0
    obs, _ = env.reset(seed=seed)
    fresh = True
    with progress_bar(total=n_steps, desc=desc, unit="step", disable=not progress) as bar:
        while len(kept) < n_steps:
            obs, _, terminated, truncated, _ = env.step(act(obs, fresh))
            fresh = False
            index = len(recorder.records["state"]) - 1
            good = (
                np.isfinite(recorder.records["next_state"][index]).all()
                and np.isfinite(recorder.records["target"][index]).all()
            )
            if good:
                kept.append(index)
                bar.update(1)
            else:
                dropped += 1
                if dropped > 100 + n_steps:
                    raise ValueError(f"{desc}: the simulation keeps going unstable")
            if terminated or truncated or not good:
                obs, _ = env.reset()
                fresh = True
    return kept, dropped


def _latent_steps(
    env: gym.Env,
    recorder: _Recorder,
    n_steps: int,
    dynamics: ControlAffineDynamics,
    rank: int | None,
    seed: int,
    progress: bool,
) -> tuple[list[int], int]:
    """Drive the latent env (pink noise on ``z``); returns the kept record indices, drops."""
    from jose_gym.wrappers.action import JoSEActionWrapper

    rank = dynamics.rank if dynamics.rank is not None else rank
    if rank is None:
        raise ValueError(
            "a full-rank model needs the manifold's rank for latent rollouts: pass rank=K "
            "(the task's latent rank, e.g. 15 on the MyoHand)"
        )
    latent = JoSEActionWrapper(
        recorder, dynamics=dynamics, rank=rank, learn=False, thompson="off", seed=seed
    )
    horizon = _horizon(env)
    rng = np.random.default_rng(seed)
    noise, position = np.zeros((horizon, latent.latent_dim)), horizon

    def act(obs: Any, fresh: bool) -> np.ndarray:
        nonlocal noise, position
        if fresh or position == horizon:  # a new noise sequence each episode and horizon
            noise, position = colored_noise(horizon, latent.latent_dim, rng), 0
        z = np.clip(PINK_STD * noise[position], -1.0, 1.0).astype(np.float32)
        position += 1
        return z

    return _drive(
        latent, recorder, n_steps, act, seed=seed, desc="latent rollouts", progress=progress
    )


def _align(recorder: _Recorder, states: np.ndarray, targets: np.ndarray) -> list[int]:
    """Record index of each play row (play drops unstable steps; the recorder saw them)."""
    rec_states, rec_targets = recorder.records["state"], recorder.records["target"]
    kept, j = [], 0
    for state, target in zip(states, targets, strict=True):
        while j < len(rec_states) and not (
            np.array_equal(rec_states[j], state) and np.array_equal(rec_targets[j], target)
        ):
            j += 1
        if j == len(rec_states):
            raise RuntimeError(
                "collect_rollouts: a play transition matches no recorded step; the env changed "
                "its state outside env.step (report this with the env id)"
            )
        kept.append(j)
        j += 1
    return kept


def collect_rollouts(
    env: gym.Env,
    *,
    steps: int | None = None,
    episodes: int | None = None,
    policy: Policy = "pink",
    seed: int = 0,
    dynamics: ControlAffineDynamics | None = None,
    rank: int | None = None,
    layout: BodyLayout | None = None,
    fingertips: Sequence[str] | None = None,
    progress: bool = False,
) -> Rollouts:
    """Seeded rollouts of ``env`` (a raw muscle env): ``steps`` transitions or ``episodes``.

    Args:
        env: A MuJoCo Gymnasium env on the raw muscle action, e.g.
            ``gymnasium.make("JoSE-PenTwirl-Muscles-v0")``.
        steps: Number of transitions; or give ``episodes``.
        episodes: Number of whole episodes (the env's episode length bounds each one;
            one that terminates early, as a Baoding episode when a ball drops, is shorter).
        policy: ``"pink"``, ``"uniform"`` or ``"latent"`` (module docs).
        seed: Seeds the env's first reset and the command noise.
        dynamics: The model whose manifold ``"latent"`` acts on (unused otherwise).
        rank: The manifold's rank for a full-rank ``dynamics`` (``"latent"`` only).
        layout: Actuators and DoFs (default ``BodyLayout.from_env(env)``, the muscles).
        fingertips: Fingertip body names (default: the rule of
            :mod:`jose_gym.analysis.contacts`).
        progress: Show a progress bar.

    Returns:
        The rollouts.

    Raises:
        ValueError: Neither or both of ``steps`` and ``episodes``, a non-positive size, an
            unknown policy, ``"latent"`` without ``dynamics``, or an unstable simulation.
    """
    n_steps = _rollout_steps(env, steps, episodes)
    if policy not in POLICIES:
        raise ValueError(f"policy must be one of {POLICIES}, got {policy!r}")
    if policy == "latent" and dynamics is None:
        raise ValueError('policy="latent" acts on a model\'s manifold: pass dynamics=MODEL')
    layout = BodyLayout.from_env(env) if layout is None else layout
    recorder = _Recorder(env, layout, ContactReader(fingertips))
    if policy == "latent":
        kept, dropped = _latent_steps(env, recorder, n_steps, dynamics, rank, seed, progress)
    else:
        play = collect_play_data(
            recorder, n_steps, layout=layout, noise=policy, seed=seed, progress=progress
        )
        kept, dropped = _align(recorder, play.states, play.targets), play.dropped
    return _assemble(
        recorder,
        kept,
        dropped,
        action_space=env.action_space,
        layout=layout,
        policy=policy,
        seed=seed,
        episodes=episodes,
    )
