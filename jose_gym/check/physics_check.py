"""Is this manifold right on the simulator? :func:`check_manifold` and its :class:`PhysicsCheck`.

At held-out states of the raw env (:func:`~jose_gym.check.states.visit_states`: pink-noise
rollouts, seeds 1000 + episode) the check measures the simulator's own input matrix by least
squares (:func:`~jose_gym.check.measures.least_squares_reference`; its top-``k`` row space is
the per-state oracle) and scores the manifold the wrapper acts on, in its own basis, by the
three figures of :mod:`jose_gym.check.measures`: distance to the oracle, energy of the input
matrix kept, and reach through the wrapper's own map from that exact state (absolute and
normalised between a random subspace, 0, and the oracle, 1). Beside it, as yardsticks: the
same manifold frozen at another state (does the state dependence help?), the best static
subspace (the Fréchet mean of the other states' oracles, leave-one-out: is a fixed subspace as
good?), a random subspace and, for distance and energy, an independent refit of the reference
on fresh commands (the reference's own floor: no manifold can be judged nearer than that).

Two arguments widen it. ``visited`` checks at given states instead of pink-noise play, e.g.
those a trained agent visits (:func:`~jose_gym.check.states.visit_policy_states`): is the
manifold right where the policy goes? ``static_bases`` adds fixed ``m x k`` bases as rows of
their own (the Fréchet-mean or PCA subspace an agent was compared against), scored by the
same three figures through the same map.

The definitions, seeds and numerics are those of ``benchmarks/manifold_physics.py`` (which
calls the same measures), so a shipped manifold's check agrees with its benchmark rows.
``jose check`` (:mod:`jose_gym.cli.check`) runs it from the shell.

Example:
    >>> import gymnasium as gym, jose_gym
    >>> env = gym.make("JoSE-MuscleFinger-v0", pretrained=True)
    >>> check = check_manifold(env, states=3, ls_samples=16, reach_samples=16)
    >>> check.distance["oracle"].tolist()
    [0.0, 0.0, 0.0]
    >>> sorted(check.summary()["manifold"])
    ['distance', 'energy', 'reach', 'reach_normalised']
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import mujoco
import numpy as np

from jose_gym.atomic import atomic_savefig
from jose_gym.body.finite_difference import STATE_SPEC, actuator_env
from jose_gym.body.mujoco_access import find_mujoco, physics_state
from jose_gym.check import measures
from jose_gym.check.states import STATE_SEED, VisitedStates, restore_state, visit_states
from jose_gym.manifold import LatentManifold
from jose_gym.progress import progress_bar

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["REACHED", "ROWS", "PhysicsCheck", "check_manifold"]

ROWS: dict[str, str] = {
    "manifold": "the manifold (its basis at each state)",
    "other": "the same, frozen at another state",
    "static": "static: Fréchet mean of the other states' references (leave-one-out)",
    "random": "a random k-subspace",
    "oracle": "per-state oracle (top-k row space of the LS reference)",
    "refit": "LS refit at the same state (the reference's floor)",
}
"""The subspaces a check scores, and what each is (the rows of its table)."""

REACHED = ("manifold", "other", "static", "random", "oracle")
"""The rows whose reach is measured (the refit is a reference, not a manifold to act on)."""

MIN_STATES = 3
"""Fewest states: the leave-one-out static needs two others, the s.e.m. two values."""


@dataclass(frozen=True, eq=False)
class PhysicsCheck:
    """A manifold's figures against the simulator at held-out states (module docs).

    ``S`` states, ``n`` DoFs, ``m`` actuators, rank ``k``. Per-row dicts are keyed by the
    names of :data:`ROWS`.

    Attributes:
        label: What was checked (env and manifold), for the headings.
        rank: ``k``.
        settings: The check's arguments (states, stride, ls_samples, reach_samples,
            reach_floor, seed, rollout_seed, where the states came from) and the wrapper's
            ``latent_scale``.
        states: The visited states (:class:`~jose_gym.check.states.VisitedStates`).
        references: Float64 ``[S, n, m]`` least-squares input matrices.
        refits: Float64 ``[S, n, m]`` their refits on fresh commands.
        subspaces: ``[S, m, k]`` float64 bases per row.
        distance: ``[S]`` normalised chordal distance to the oracle, per row.
        energy: ``[S]`` energy of the reference kept, per row.
        spectra: ``[S, n]`` eigenvalues of the reached velocities' covariance, per row of
            :data:`REACHED`.
        seconds: Wall time of the check.
        rows: The rows scored, ``{name: description}``: :data:`ROWS`, then any
            ``static_bases`` of :func:`check_manifold`.
    """

    label: str
    rank: int
    settings: dict[str, Any]
    states: VisitedStates
    references: np.ndarray
    refits: np.ndarray
    subspaces: dict[str, np.ndarray]
    distance: dict[str, np.ndarray]
    energy: dict[str, np.ndarray]
    spectra: dict[str, np.ndarray]
    seconds: float = field(default=0.0)
    rows: dict[str, str] = field(default_factory=lambda: dict(ROWS))

    def reach(self, row: str, floor: float | None = None) -> np.ndarray:
        """``[S]`` reach of ``row`` in nats at ``floor`` (default the check's)."""
        floor = self.settings["reach_floor"] if floor is None else floor
        return measures.reach_nats(self.spectra[row], floor)

    def reach_normalised(self, row: str, floor: float | None = None) -> np.ndarray:
        """``[S]`` ``(reach - random) / (oracle - random)`` of ``row``."""
        return measures.normalised_reach(
            self.reach(row, floor), self.reach("random", floor), self.reach("oracle", floor)
        )

    def per_state(self) -> dict[str, dict[str, np.ndarray]]:
        """``{row: {figure: [S]}}``: distance, energy, and for :data:`REACHED` the reach and
        the normalised reach."""
        out = {}
        for row in self.rows:
            figures = {"distance": self.distance[row], "energy": self.energy[row]}
            if row in self.spectra:
                figures["reach"] = self.reach(row)
                figures["reach_normalised"] = self.reach_normalised(row)
            out[row] = figures
        return out

    def summary(self) -> dict[str, dict[str, tuple[float, float]]]:
        """``{row: {figure: (mean, s.e.m.)}}`` over states (:meth:`per_state`)."""
        return {
            row: {name: measures.mean_sem(values) for name, values in figures.items()}
            for row, figures in self.per_state().items()
        }

    def versus_static(self, row: str = "static") -> dict[str, tuple[float, float]]:
        """The manifold minus a static subspace, paired over states, ``(mean, s.e.m.)`` of
        distance, energy and normalised reach: negative, positive, positive where the state
        dependence pays (a difference beyond about 3 s.e.m. is a clear one).

        Args:
            row: ``"static"`` (the leave-one-out Fréchet mean of the states' oracles) or the
                name of a basis given as ``static_bases``.

        Raises:
            ValueError: If ``row`` is neither.
        """
        if row != "static" and row not in self.given_bases():
            raise ValueError(
                f"no static row {row!r}: use 'static' or a given basis ({self.given_bases()})"
            )
        rows = self.per_state()
        return {
            name: measures.mean_sem(rows["manifold"][name] - rows[row][name])
            for name in ("distance", "energy", "reach_normalised")
        }

    def given_bases(self) -> tuple[str, ...]:
        """The names of the static bases given to :func:`check_manifold`, in order."""
        return tuple(row for row in self.rows if row not in ROWS)

    def to_json(self) -> str:
        """The check as strict JSON (NaN as ``null``): settings, summary, the paired
        difference from the static subspace, and every per-state figure."""
        payload = {
            "label": self.label,
            "rank": self.rank,
            "action_dim": int(self.references.shape[2]),
            "target_dim": int(self.references.shape[1]),
            "settings": self.settings,
            "seconds": self.seconds,
            "rows": dict(self.rows),
            "summary": self.summary(),
            "manifold_minus_static": self.versus_static(),
            "manifold_minus_given": {name: self.versus_static(name) for name in self.given_bases()},
            "per_state": self.per_state(),
            "states": {"episode": self.states.episode, "step": self.states.step},
        }
        return json.dumps(_json_ready(payload), indent=1, allow_nan=False) + "\n"

    def markdown(self) -> str:
        """A Markdown report: what was measured, the table (mean ± s.e.m. over states) and
        the manifold's paired difference from the static subspace."""
        s = self.settings
        summary = self.summary()
        k = self.rank
        lines = [
            f"# Physics check: {self.label}",
            "",
            f"- {len(self.states)} {_states_source(s)}; LS reference over "
            f"{s['ls_samples']} play-like commands per state; reach over {s['reach_samples']} "
            f"latents per state, floor {s['reach_floor']:g}; manifold rank {k}, latent scale "
            f"{s['latent_scale']:.3g}; seed {s['seed']}; {self.seconds:.0f} s.",
            "- Distance: normalised chordal distance to the per-state LS top-k row space (0 the "
            "same, 1 orthogonal); energy: ||G P||^2/||G||^2 of the LS input matrix G; reach: "
            "1/2 logdet(Cov[qvel'] + floor I) in nats through the wrapper's map, normalised = "
            "(x - random)/(oracle - random) per state. Mean ± s.e.m. over states.",
            "",
            "| subspace | distance | energy kept | reach (nats) | reach normalised |",
            "|---|---|---|---|---|",
        ]
        for row, label in self.rows.items():
            figures = summary[row]
            cells = [
                _cell(figures.get("distance"), 3),
                _cell(figures.get("energy"), 3),
                _cell(figures.get("reach"), 2),
                _cell(figures.get("reach_normalised"), 2),
            ]
            lines.append(
                f"| {label.replace('k-subspace', f'{k}-subspace')} | " + " | ".join(cells) + " |"
            )
        for row in ("static", *self.given_bases()):
            diff = self.versus_static(row)
            d_mean, d_sem = diff["distance"]
            other = "the static subspace" if row == "static" else row
            verdict = (
                f"nearer the simulator than {other}"
                if d_mean < 0 and -d_mean > 3 * d_sem
                else f"further from the simulator than {other}"
                if d_mean > 0 and d_mean > 3 * d_sem
                else f"not separated from {other}"
            )
            name = "static" if row == "static" else f"{row} (given)"
            lines += [
                "",
                f"Manifold − {name}, paired over states: distance {_signed(diff['distance'], 3)}, "
                f"energy {_signed(diff['energy'], 3)}, normalised reach "
                f"{_signed(diff['reach_normalised'], 2)}: the manifold is {verdict} (a difference "
                "beyond 3 s.e.m. counts as separated).",
            ]
        return "\n".join(lines) + "\n"

    def figure(self) -> Figure:
        """Distance, energy and normalised reach per row (mean ± s.e.m.), a matplotlib
        ``Figure`` not attached to pyplot."""
        from matplotlib.figure import Figure

        summary = self.summary()
        rows = list(self.rows)
        figure = Figure(figsize=(12, 3.6), layout="constrained")
        axes = figure.subplots(1, 3, sharey=True)
        panels = (
            ("distance", "distance to the LS oracle (lower is nearer)"),
            ("energy", "energy of G kept"),
            ("reach_normalised", "reach, normalised (random 0, oracle 1)"),
        )
        ticks = np.arange(len(rows))
        for ax, (name, title) in zip(axes, panels, strict=True):
            means = [summary[row].get(name, (math.nan, math.nan))[0] for row in rows]
            sems = [summary[row].get(name, (math.nan, math.nan))[1] for row in rows]
            colours = ["C3" if row == "manifold" else "C0" for row in rows]
            ax.barh(ticks, np.nan_to_num(means), xerr=np.nan_to_num(sems), color=colours)
            ax.set_title(title, fontsize="medium")
            ax.axvline(0.0, color="0.5", lw=0.8)
            ax.grid(axis="x", alpha=0.3)
        axes[0].set_yticks(ticks, rows)
        axes[0].invert_yaxis()
        figure.suptitle(f"Physics check: {self.label} ({len(self.states)} states, k = {self.rank})")
        return figure

    def plot(self, path: str | os.PathLike[str]) -> Path:
        """Write :meth:`figure` as a PNG to ``path`` (atomically); returns the path."""
        return atomic_savefig(self.figure(), path, dpi=120)


def _states_source(settings: dict[str, Any]) -> str:
    """Where a check's states came from, for its report."""
    if settings.get("states_from", "play") != "play":
        return f"given states ({settings['states_from']})"
    return (
        f"held-out states of pink-noise rollouts (seeds {settings['rollout_seed']}+episode, "
        f"one every {settings['stride']} steps)"
    )


def _cell(value: tuple[float, float] | None, digits: int) -> str:
    if value is None or not math.isfinite(value[0]):
        return "—"
    return f"{value[0]:.{digits}f} ± {value[1]:.{digits}f}"


def _signed(value: tuple[float, float], digits: int) -> str:
    if not math.isfinite(value[0]):
        return "—"
    return f"{value[0]:+.{digits}f} ± {value[1]:.{digits}f}"


def _json_ready(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _json_ready(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_ready(v) for v in value]
    if isinstance(value, np.ndarray):
        return _json_ready(value.tolist())
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        return float(value) if math.isfinite(value) else None
    return value


# --------------------------------------------------------------------------- the check


def _resolve(env: Any, manifold: Any) -> tuple[Any, LatentManifold]:
    """The raw env to roll out (below any JoSE wrapper) and the manifold to check."""
    from jose_gym.wrappers.action import find_jose_wrapper

    wrapper = find_jose_wrapper(env)
    raw = env if wrapper is None else wrapper.env
    if manifold is None:
        if wrapper is None:
            raise TypeError(
                "check_manifold needs a manifold: pass env wrapped in JoSEActionWrapper, or "
                "manifold= a JoSEActionWrapper or LatentManifold of this body"
            )
        return raw, wrapper.manifold
    if isinstance(manifold, LatentManifold):
        return raw, manifold
    own = find_jose_wrapper(manifold)
    if own is not None:
        return raw, own.manifold
    raise TypeError(
        "manifold must be a LatentManifold, a JoSEActionWrapper or an env wrapped in one, got "
        f"{type(manifold).__name__}"
    )


def _check_body(raw: Any, manifold: LatentManifold) -> None:
    """The env is MuJoCo-based and of the manifold's body (its layout fits)."""
    try:
        model, data = find_mujoco(raw)
    except TypeError as error:
        raise TypeError(
            "check_manifold steps the simulator from recorded states, so the env must be a "
            f"MuJoCo env (MyoSuite, Gymnasium MujocoEnv): {error}"
        ) from error
    layout = manifold.layout
    actions = actuator_env(raw).action_space.shape[0]
    fits = max(layout.actuator_ids) < min(actions, model.nu) and max(layout.dof_ids) < model.nv
    if fits:
        fits = physics_state(model, data, layout.actuator_ids).size == layout.state_dim
    if not fits:
        raise ValueError(
            f"the manifold was made for another body: its layout drives {layout.action_dim} "
            f"actuators (ids up to {max(layout.actuator_ids)}) and reads a state of "
            f"{layout.state_dim} numbers, but this env has {actions} actions, {model.nu} "
            f"actuators and nv {model.nv}; pass the env its dynamics model was fitted on"
        )


def _check_sizes(
    manifold: LatentManifold, states: int, ls_samples: int, reach_samples: int, stride: int
) -> None:
    layout, k = manifold.layout, manifold.latent_dim
    m, n = layout.action_dim, layout.target_dim
    if not 1 <= k < m or k > n:
        raise ValueError(
            f"the check compares k-subspaces of the {m} actuator commands with the top-k row "
            f"space of a {n} x {m} input matrix, so it needs k < {m} and k <= {n}; this "
            f"manifold has k = {k}: wrap with a smaller rank"
        )
    if isinstance(states, bool) or not isinstance(states, int) or states < MIN_STATES:
        raise ValueError(
            f"states must be an int >= {MIN_STATES} (the leave-one-out static subspace needs "
            f"two other states, the s.e.m. two values), got {states!r}"
        )
    if isinstance(ls_samples, bool) or not isinstance(ls_samples, int) or ls_samples <= m:
        raise ValueError(
            f"ls_samples must be an int above the {m} actuators (an affine fit of G needs "
            f"more commands than unknowns per row), got {ls_samples!r}"
        )
    if isinstance(reach_samples, bool) or not isinstance(reach_samples, int) or reach_samples < 2:
        raise ValueError(f"reach_samples must be an int >= 2 (a covariance), got {reach_samples!r}")
    if isinstance(stride, bool) or not isinstance(stride, int) or stride < 1:
        raise ValueError(f"stride must be a positive int, got {stride!r}")


def _episode_length(env: Any, raw: Any) -> int | None:
    """The rollouts' episode length: the outer env's time limit (a latent id carries it; its
    raw env is made without one), else the raw env's, else None (play's default)."""
    for level in (env, raw):
        steps = getattr(getattr(level, "spec", None), "max_episode_steps", None)
        if steps:
            return int(steps)
    return None


def _label(raw: Any) -> str:
    spec = getattr(raw, "spec", None)
    return getattr(spec, "id", None) or type(raw.unwrapped).__name__


def check_manifold(
    env: Any,
    manifold: Any = None,
    *,
    states: int | None = None,
    visited: VisitedStates | None = None,
    static_bases: Mapping[str, np.ndarray] | None = None,
    stride: int = 6,
    ls_samples: int = 1500,
    reach_samples: int = 256,
    reach_floor: float = measures.DEFAULT_REACH_FLOOR,
    seed: int = 0,
    rollout_seed: int = STATE_SEED,
    refit: bool = True,
    progress: bool = False,
    label: str | None = None,
) -> PhysicsCheck:
    """Check a manifold against the simulator at held-out states of its body (module docs).

    The manifold is evaluated deterministically (no dropout) in the basis the wrapper acts
    in; reach goes through the wrapper's map at its ``latent_scale``. The defaults are the
    benchmark's full setting; a quick look needs far less (``states=5, ls_samples=200,
    reach_samples=64``). Cost: ``states * (2 ls_samples + 5 reach_samples)`` simulated steps.

    Args:
        env: The raw (muscle-action) MuJoCo env of the body, or an env wrapped in
            :class:`~jose_gym.JoSEActionWrapper` (e.g. ``gym.make("JoSE-<task>-v0",
            pretrained=True)``): the check rolls out the env below the wrapper and, unless
            ``manifold`` is given, checks the wrapper's manifold. It is reset and stepped.
        manifold: A :class:`~jose_gym.manifold.LatentManifold` of this body, or a
            :class:`~jose_gym.JoSEActionWrapper` (or an env wrapped in one) whose manifold
            to check; default ``env``'s.
        states: Held-out states of pink-noise play, at least 3 (default 20).
        visited: Check at these states instead of play's, at least 3 (e.g.
            :func:`~jose_gym.check.states.visit_policy_states`: where a trained agent goes);
            give ``states`` or ``visited``, not both. They must be states of ``env``'s body.
        static_bases: Fixed bases to score beside the manifold, ``{row name: [m, k]}`` (e.g.
            the shipped Fréchet-mean subspace,
            :func:`jose_gym.pretrained.load_static_basis`); each becomes a row of every
            figure, reach through the same map included.
        stride: Steps between two states of a rollout (pink-noise play only).
        ls_samples: Play-like commands per least-squares reference, more than the actuators.
        reach_samples: Latents per state for the reach.
        reach_floor: ``(rad/s)^2`` added to the reached velocities' covariance.
        seed: Seed of the commands, latents and the random subspace.
        rollout_seed: Seed of the first rollout (``+ episode`` for the others); the default
            1000 is held out from play's seed 0.
        refit: Also fit each reference a second time on fresh commands (the ``refit`` row;
            ``False`` halves the least-squares work and leaves that row NaN).
        progress: Show a progress bar (:func:`jose_gym.progress.progress_bar`).
        label: Heading of the reports; default the env id or class name.

    Returns:
        The :class:`PhysicsCheck`.

    Raises:
        TypeError: If the env is not MuJoCo-based, or no manifold is given or found.
        ValueError: If the manifold is of another body, its rank leaves nothing to compare
            (``k`` must be below the actuators and at most the DoFs), there are fewer than 3
            states or too few commands, rollouts end too early (a smaller ``stride``), both
            ``states`` and ``visited`` are given, ``visited`` is of another body, or a static
            basis has the wrong shape, a non-finite entry or a name of :data:`ROWS`.
    """
    start = time.perf_counter()
    raw, manifold = _resolve(env, manifold)
    _check_body(raw, manifold)
    if visited is not None and states is not None:
        raise ValueError("give states (pink-noise play) or visited (given states), not both")
    n_states = len(visited) if visited is not None else 20 if states is None else states
    _check_sizes(manifold, n_states, ls_samples, reach_samples, stride)
    layout, k = manifold.layout, manifold.latent_dim
    m = layout.action_dim
    statics = _static_bases(static_bases, m, k)
    scale = manifold.action_map.latent_scale
    if visited is None:
        horizon = _episode_length(env, raw)
        visited = visit_states(
            raw, layout, n_states, stride=stride, seed=rollout_seed, horizon=horizon
        )
        states_from = "play"
    else:
        _check_visited(visited, raw, layout)
        states_from = f"{len(np.unique(visited.episode))} episode(s) given by the caller"
    states = n_states
    reached = (*REACHED, *statics)
    references, refits, thetas = [], [], []
    with progress_bar(total=2 * states, desc="physics check", disable=not progress) as bar:
        bar.set_postfix_str("references", refresh=False)
        for index in range(states):
            restore_state(raw, visited, index)
            rng = measures.reference_generator(seed, index)
            units = measures.play_like_commands(rng, ls_samples, m)
            references.append(measures.least_squares_reference(raw, layout, units))
            if refit:
                again = measures.play_like_commands(rng, ls_samples, m)
                refits.append(measures.least_squares_reference(raw, layout, again))
            else:
                refits.append(np.full_like(references[-1], np.nan))
            rows = np.repeat(visited.physics[index].astype(np.float32)[None], manifold.batch, 0)
            thetas.append(manifold.precoders(rows, sample=False)[0].astype(np.float64))
            bar.update()
        gains, again = np.stack(references), np.stack(refits)
        theta = np.stack(thetas)
        oracle = measures.top_subspaces(gains, k)
        subspaces = {
            "manifold": theta,
            "other": theta[measures.other_state_index(states)],
            "static": measures.leave_one_out_static(oracle),
            "random": measures.random_subspaces(states, m, k, measures.random_generator(seed)),
            "oracle": oracle,
            **{name: np.repeat(basis[None], states, 0) for name, basis in statics.items()},
        }
        if refit:
            subspaces["refit"] = measures.top_subspaces(again, k)
        distance = {
            row: measures.subspace_distance(basis, oracle) for row, basis in subspaces.items()
        }
        distance["other"] = measures.other_state_distance(theta, oracle)
        energy = {row: measures.energy_kept(gains, basis) for row, basis in subspaces.items()}
        if not refit:
            subspaces["refit"] = np.full_like(oracle, np.nan)
            distance["refit"] = energy["refit"] = np.full(states, np.nan)
        spectra: dict[str, list[np.ndarray]] = {row: [] for row in reached}
        bar.set_postfix_str("reach", refresh=False)
        for index in range(states):
            restore_state(raw, visited, index)
            latents = measures.latent_generator(seed, index).uniform(-1.0, 1.0, (reach_samples, k))
            for row in reached:
                units = measures.wrapper_commands(latents, subspaces[row][index], scale)
                targets = measures.next_targets(raw, layout, units)
                spectra[row].append(measures.velocity_spectrum(targets))
            bar.update()
    settings = {
        "states": states,
        "stride": stride,
        "ls_samples": ls_samples,
        "reach_samples": reach_samples,
        "reach_floor": float(reach_floor),
        "seed": seed,
        "rollout_seed": rollout_seed,
        "refit": refit,
        "latent_scale": float(scale),
        "states_from": states_from,
    }
    return PhysicsCheck(
        label=_label(raw) if label is None else label,
        rank=k,
        settings=settings,
        states=visited,
        references=gains,
        refits=again,
        subspaces=subspaces,
        distance=distance,
        energy=energy,
        spectra={row: np.stack(values) for row, values in spectra.items()},
        seconds=time.perf_counter() - start,
        rows={**ROWS, **{name: f"static: {name} (given)" for name in statics}},
    )


def _static_bases(bases: Mapping[str, np.ndarray] | None, m: int, k: int) -> dict[str, np.ndarray]:
    """The ``static_bases`` of :func:`check_manifold` as float64 ``[m, k]``, checked."""
    out = {}
    for name, basis in (bases or {}).items():
        if name in ROWS:
            raise ValueError(f"static basis name {name!r} is a row of the check already; rename it")
        array = np.asarray(basis, dtype=np.float64)
        if array.shape != (m, k):
            raise ValueError(
                f"static basis {name!r} has shape {array.shape}, but the manifold spans "
                f"{k} directions of {m} actuators: pass an [{m}, {k}] basis"
            )
        if not np.isfinite(array).all():
            raise ValueError(f"static basis {name!r} has non-finite entries")
        out[name] = array
    return out


def _check_visited(visited: VisitedStates, raw: Any, layout: Any) -> None:
    """Given states must be of the body: the physics state and MuJoCo state sizes fit."""
    model, _ = find_mujoco(raw)
    sizes = (visited.physics.shape[1], visited.mujoco.shape[1])
    wanted = (layout.state_dim, mujoco.mj_stateSize(model, STATE_SPEC))
    if sizes != wanted:
        raise ValueError(
            f"the given states have physics and MuJoCo state sizes {sizes}, but this body's "
            f"are {wanted}: record them on this env (visit_policy_states)"
        )
