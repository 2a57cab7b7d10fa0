"""Play: explore a MuJoCo body with random muscle commands and record dynamics transitions.

Each transition is ``(s, a, y')``: the physics state before the step
(:func:`jose_gym.body.mujoco_access.physics_state`), the command of the layout's actuators (rescaled
from the env action bounds to ``[-1, 1]``), and the next velocities of the layout's DoFs
read from ``MjData`` after
``env.step``. These are what the control-affine dynamics model is fitted to.

Example:
    >>> import gymnasium as gym, jose_gym
    >>> play = collect_play_data(gym.make("JoSE-PenTwirl-Muscles-v0"), 500)
    >>> play.states.shape, play.actions.shape, play.targets.shape
    ((500, 97), (500, 39), (500, 23))
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import mujoco
import numpy as np

from jose_gym.atomic import atomic_write
from jose_gym.body.finite_difference import next_qvel
from jose_gym.body.mujoco_access import BodyLayout, find_mujoco, physics_state
from jose_gym.progress import progress_bar

__all__ = ["PlayData", "collect_play_data", "colored_noise"]

# Standard deviation of the coloured noise in units of the action half-range (before clipping):
# close to a uniform command's 1/sqrt(3), with about 10 % of the samples clipped to the bounds.
PINK_STD = 0.6
# Consecutive unstable steps after which collection gives up.
MAX_CONSECUTIVE_DROPS = 100
# Noise sequence length when the env declares no episode length.
DEFAULT_HORIZON = 1000

_INSTABILITY_WARNINGS = (
    mujoco.mjtWarning.mjWARN_BADQPOS,
    mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_BADQACC,
)


@dataclass(frozen=True, eq=False)
class PlayData:
    """Transitions ``(state, action, next target)`` from play, as float32 arrays.

    Attributes:
        states: ``[N, state_dim]`` physics states before each step.
        actions: ``[N, action_dim]`` commands of the layout's actuators in unit coordinates:
            rescaled from the env action bounds to ``[-1, 1]``, the coordinates of the dynamics
            model and of :mod:`jose_gym.manifold.action_map` (for MyoSuite, the env action itself).
        targets: ``[N, target_dim]`` next ``qvel`` of the layout's DoFs.
        dropped: Transitions discarded while collecting because the simulation went unstable.

    Example:
        >>> data = PlayData(np.arange(30.0).reshape(10, 3), np.zeros((10, 2)), np.zeros((10, 1)))
        >>> train, held_out = data.split(0.2, seed=0)
        >>> len(train), len(held_out)
        (8, 2)
    """

    states: np.ndarray
    actions: np.ndarray
    targets: np.ndarray
    dropped: int = field(default=0)

    def __post_init__(self) -> None:
        arrays = {}
        for name in ("states", "actions", "targets"):
            value = np.asarray(getattr(self, name), dtype=np.float32)
            if value.ndim != 2:
                raise ValueError(f"PlayData.{name} must be 2-d [N, dim], got shape {value.shape}.")
            arrays[name] = value
        sizes = {name: value.shape[0] for name, value in arrays.items()}
        if len(set(sizes.values())) != 1:
            raise ValueError(f"PlayData arrays must have the same number of rows, got {sizes}.")
        if int(self.dropped) < 0:
            raise ValueError(f"PlayData.dropped must be >= 0, got {self.dropped}.")
        for name, value in arrays.items():
            object.__setattr__(self, name, value)
        object.__setattr__(self, "dropped", int(self.dropped))

    def __len__(self) -> int:
        return self.states.shape[0]

    def _rows(self, index: np.ndarray) -> PlayData:
        return PlayData(self.states[index], self.actions[index], self.targets[index], self.dropped)

    def split(self, fraction: float, seed: int = 0) -> tuple[PlayData, PlayData]:
        """Split at random into a training part and a held-out part, by visited state.

        Consecutive rows with the same state (the branches of one state, see
        :func:`collect_play_data`) go to the same part, so a held-out state is unseen in
        training; without branches every row is its own state.

        Args:
            fraction: Share of the transitions to hold out, in (0, 1).
            seed: Seed of the random permutation.

        Returns:
            ``(train, held_out)``: disjoint, together all transitions; held-out has
            ``round(fraction * N)`` rows, or the fewest whole states that reach it. Both keep
            this data's ``dropped`` count.

        Raises:
            ValueError: If ``fraction`` would leave either part empty.
        """
        n_held = round(float(fraction) * len(self))
        if not 0 < fraction < 1 or not 0 < n_held < len(self):
            raise ValueError(
                f"split: fraction {fraction} of {len(self)} transitions leaves a part empty; "
                "pick a fraction in (0, 1) with at least one transition on each side."
            )
        new_state = np.r_[True, (self.states[1:] != self.states[:-1]).any(axis=1)]
        group = np.cumsum(new_state) - 1
        order = np.random.default_rng(seed).permutation(int(group[-1]) + 1)
        rows_so_far = np.cumsum(np.bincount(group)[order])
        held_groups = order[: int(np.searchsorted(rows_so_far, n_held)) + 1]
        if held_groups.size > group[-1]:
            raise ValueError(
                f"split: every state of these {len(self)} transitions would be held out; "
                "use a smaller fraction or more play."
            )
        held = np.isin(group, held_groups)
        return self._rows(np.flatnonzero(~held)), self._rows(np.flatnonzero(held))

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the data to a ``.npz`` file atomically (temporary file, then rename).

        Args:
            path: Destination file; its folder must exist.

        Returns:
            The path written.
        """
        arrays = {"states": self.states, "actions": self.actions, "targets": self.targets}
        return atomic_write(
            path, lambda file: np.savez(file, **arrays, dropped=np.int64(self.dropped))
        )

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> PlayData:
        """Read data written by :meth:`save`.

        Args:
            path: A ``.npz`` file written by :meth:`save`.

        Returns:
            The data.

        Raises:
            ValueError: If the file lacks one of the arrays.
        """
        with np.load(path, allow_pickle=False) as archive:
            missing = {"states", "actions", "targets", "dropped"} - set(archive.files)
            if missing:
                raise ValueError(f"{path} is not a PlayData file: missing {sorted(missing)}.")
            return cls(
                archive["states"], archive["actions"], archive["targets"], int(archive["dropped"])
            )


def colored_noise(
    n_steps: int, dim: int, rng: np.random.Generator, *, exponent: float = 1.0
) -> np.ndarray:
    """Gaussian noise with power spectrum ``1 / f**exponent`` along time, per column.

    Made by shaping white Gaussian noise in the Fourier domain (amplitude ``f**(-exponent/2)``,
    no constant component) and rescaling each column to zero mean and unit variance.
    ``exponent=1`` is pink noise, ``0`` white, ``2`` red (Brownian-like).

    Args:
        n_steps: Sequence length (>= 2).
        dim: Number of independent columns.
        rng: Random generator.
        exponent: Spectral exponent (>= 0).

    Returns:
        Float64 array ``[n_steps, dim]``.

    Example:
        >>> x = colored_noise(1000, 2, np.random.default_rng(0))
        >>> x.shape, bool(abs(x.std() - 1) < 1e-9)
        ((1000, 2), True)
    """
    if n_steps < 2 or dim < 1 or exponent < 0:
        raise ValueError(
            f"colored_noise needs n_steps >= 2, dim >= 1, exponent >= 0; got {n_steps}, {dim}, "
            f"{exponent}."
        )
    frequencies = np.fft.rfftfreq(n_steps)
    amplitude = np.zeros_like(frequencies)
    amplitude[1:] = frequencies[1:] ** (-exponent / 2.0)
    shape = (frequencies.size, dim)
    spectrum = (rng.standard_normal(shape) + 1j * rng.standard_normal(shape)) * amplitude[:, None]
    signal = np.fft.irfft(spectrum, n=n_steps, axis=0)
    signal -= signal.mean(axis=0)
    return signal / signal.std(axis=0)


class _CommandSource:
    """Commands for the layout's actuators: uniform, or pink noise sequences per episode."""

    def __init__(
        self, noise: str, low: np.ndarray, high: np.ndarray, horizon: int, rng: np.random.Generator
    ) -> None:
        self.noise, self.low, self.high, self.horizon, self.rng = noise, low, high, horizon, rng
        self.center, self.half = (high + low) / 2.0, (high - low) / 2.0
        self.restart()

    def restart(self) -> None:
        self.sequence, self.position = None, 0

    def like_one_step(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``[n, dim]`` independent commands distributed like one step of :meth:`next`."""
        if self.noise == "uniform":
            return rng.uniform(self.low, self.high, size=(n, self.low.size))
        unit = np.clip(PINK_STD * rng.standard_normal((n, self.low.size)), -1.0, 1.0)
        return self.center + self.half * unit

    def next(self) -> np.ndarray:
        if self.noise == "uniform":
            return self.rng.uniform(self.low, self.high)
        if self.sequence is None or self.position == len(self.sequence):
            self.sequence = colored_noise(self.horizon, self.low.size, self.rng)
            self.position = 0
        unit = self.sequence[self.position]
        self.position += 1
        return self.center + self.half * np.clip(PINK_STD * unit, -1.0, 1.0)


def _instability_count(data: mujoco.MjData) -> int:
    return sum(int(data.warning[int(kind)].number) for kind in _INSTABILITY_WARNINGS)


def collect_play_data(
    env: Any,
    n_steps: int,
    *,
    layout: BodyLayout | None = None,
    noise: Literal["pink", "uniform"] = "pink",
    seed: int = 0,
    branches: int = 1,
    max_speed: float | None = None,
    progress: bool = False,
) -> PlayData:
    """Drive the body with random commands and record ``n_steps`` transitions.

    The layout's actuators get uniform random commands in the action bounds, or pink (1/f)
    Gaussian noise (standard deviation :data:`PINK_STD` of the half-range, clipped to the
    bounds, a new sequence per episode of the env's ``max_episode_steps``), which makes
    slower, larger movements than white noise. Other actuators are held at the middle of
    their bounds. The env is reset with ``seed`` first and whenever an episode terminates or
    is truncated. A transition whose next state is not finite, or during which MuJoCo
    reported an unstable simulation (bad qpos/qvel/qacc, after which it resets the data
    itself), is dropped and the env reset; the count is :attr:`PlayData.dropped`.

    Args:
        env: A MuJoCo-based Gymnasium env with a Box action space whose entry ``i`` drives
            actuator ``i``.
        n_steps: Number of transitions to record (>= 1).
        layout: Actuators and DoFs to use; default ``BodyLayout.from_env(env)`` (muscles).
        noise: ``"pink"`` or ``"uniform"``.
        seed: Seeds the env's first reset and the command noise.
        branches: Transitions recorded per visited state (>= 1); ``n_steps`` counts them all.
        max_speed: Drop (and count in :attr:`PlayData.dropped`) a transition whose next
            velocity of a layout DoF exceeds this many units per second, and reset as after
            an unstable step. Why: MuJoCo does not flag every blow-up. Reorient play holds
            rare steps from an ordinary state (hand speeds under 8 rad/s) to 67-23,680 rad/s,
            about 6 in 120k, and they doubled the model's held-out NLL; ordinary play on the
            MyoHand bodies stays under 46 rad/s. ``None``: keep every finite transition.
        progress: Show a tqdm progress bar.

    Returns:
        The transitions.

    Raises:
        ValueError: On bad ``n_steps``/``noise``, an action space without finite bounds, a
            layout of another body, or if the simulation goes unstable many steps in a row.

    Example:
        >>> import gymnasium as gym
        >>> env = gym.make("InvertedPendulum-v5")
        >>> layout = BodyLayout.from_env(env, actuators="all")
        >>> play = collect_play_data(env, 20, layout=layout, noise="uniform")
        >>> play.targets.shape
        (20, 1)
    """
    if isinstance(n_steps, bool) or not isinstance(n_steps, int | np.integer) or n_steps < 1:
        raise ValueError(f"n_steps must be a positive int, got {n_steps!r}.")
    if noise not in ("pink", "uniform"):
        raise ValueError(f'noise must be "pink" or "uniform", got {noise!r}.')
    if isinstance(branches, bool) or not isinstance(branches, int | np.integer) or branches < 1:
        raise ValueError(f"branches must be a positive int (1: no branching), got {branches!r}.")
    if max_speed is not None and not (isinstance(max_speed, int | float) and max_speed > 0):
        raise ValueError(f"max_speed must be a positive number or None, got {max_speed!r}.")
    limit = np.inf if max_speed is None else float(max_speed)
    layout = BodyLayout.from_env(env) if layout is None else layout
    space = env.action_space
    low, high = np.asarray(space.low, dtype=np.float64), np.asarray(space.high, dtype=np.float64)
    if not (np.isfinite(low).all() and np.isfinite(high).all()):
        raise ValueError("collect_play_data needs an action space with finite bounds.")
    actuators, dofs = np.asarray(layout.actuator_ids), np.asarray(layout.dof_ids)
    model, data = find_mujoco(env)
    if (
        actuators.max() >= low.size
        or dofs.max() >= model.nv
        or physics_state(model, data, actuators).size != layout.state_dim
    ):
        raise ValueError(
            f"collect_play_data: the layout ({layout.action_dim} actuators, {layout.target_dim} "
            f"DoFs, state_dim {layout.state_dim}) does not fit this env ({low.size} actions, "
            f"nv {model.nv}); build it with BodyLayout.from_env(env)."
        )
    spec = getattr(env, "spec", None)
    horizon = max(2, int(getattr(spec, "max_episode_steps", None) or DEFAULT_HORIZON))
    rng = np.random.default_rng(seed)
    commands = _CommandSource(noise, low[actuators], high[actuators], horizon, rng)
    branch_rng = np.random.default_rng([seed, 1])
    action = ((low + high) / 2.0).astype(space.dtype)
    centre = (low[actuators] + high[actuators]) / 2.0
    half = (high[actuators] - low[actuators]) / 2.0

    states = np.empty((n_steps, layout.state_dim), dtype=np.float32)
    actions = np.empty((n_steps, layout.action_dim), dtype=np.float32)
    targets = np.empty((n_steps, layout.target_dim), dtype=np.float32)
    dropped = consecutive = 0

    def reset(reset_seed: int | None = None) -> tuple[mujoco.MjModel, mujoco.MjData, np.ndarray]:
        env.reset(seed=reset_seed)
        commands.restart()
        model, data = find_mujoco(env)  # an env may rebuild its model at reset
        return model, data, physics_state(model, data, actuators)

    model, data, state = reset(seed)
    with progress_bar(total=n_steps, desc="play", unit="step", disable=not progress) as bar:
        row = 0
        while row < n_steps:
            command = commands.next()
            if branches > 1:
                branch_commands = commands.like_one_step(branches - 1, branch_rng)
                branch_actions = np.repeat(action[None], branches - 1, axis=0)
                branch_actions[:, actuators] = branch_commands
                branch_targets = next_qvel(env, branch_actions)[:, dofs]
            action[actuators] = command
            unstable_before = _instability_count(data)
            _, _, terminated, truncated, _ = env.step(action.copy())
            next_state = physics_state(model, data, actuators)
            if (
                not np.isfinite(next_state).all()
                or _instability_count(data) > unstable_before
                or np.abs(data.qvel[dofs]).max() > limit
            ):
                dropped += 1
                consecutive += 1
                if consecutive >= MAX_CONSECUTIVE_DROPS:
                    raise ValueError(
                        f"collect_play_data: the simulation went unstable {consecutive} steps in "
                        "a row; check the env (timestep, model) or use smaller commands."
                    )
                model, data, state = reset()
                continue
            consecutive = 0
            states[row] = state
            actions[row] = (command - centre) / half  # unit coordinates
            targets[row] = data.qvel[dofs]
            row += 1
            bar.update(1)
            if branches > 1:
                good = np.isfinite(branch_targets).all(axis=1)
                good &= np.abs(np.where(good[:, None], branch_targets, 0.0)).max(axis=1) <= limit
                dropped += int((~good).sum())
                keep = min(int(good.sum()), n_steps - row)
                rows = slice(row, row + keep)
                states[rows] = state
                actions[rows] = ((branch_commands[good] - centre) / half)[:keep]
                targets[rows] = branch_targets[good][:keep]
                row += keep
                bar.update(keep)
            if dropped:
                bar.set_postfix(dropped=dropped, refresh=False)
            if terminated or truncated:
                model, data, state = reset()
            else:
                state = next_state
    return PlayData(states, actions, targets, dropped)
