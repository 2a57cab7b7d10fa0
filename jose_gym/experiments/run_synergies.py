"""The synergies of a SAR or SD-SAR run: fitted on a play phase when it starts, read back from
its run directory when it resumes or is loaded.

A new run fits them on ``spec.play_file`` (a ``jose play`` file) or on a new pink-noise play
phase of ``spec.play_steps`` steps in the raw muscle env (:func:`fit_synergies`); the run
directory keeps them in ``synergies.npz``
(:func:`~jose_gym.baselines.synergy_wrappers.save_synergies`), which every checkpoint
checksums. A run of an older jose_gym with only ``synergies.pkl`` gets the legacy file's
refusal, which says how to convert it (:func:`saved_synergies`).
"""

from __future__ import annotations

from pathlib import Path

from jose_gym.baselines.sar import SARSynergies
from jose_gym.baselines.sdsar_synergies import SDSARSynergies
from jose_gym.baselines.synergy_wrappers import load_synergies
from jose_gym.experiments.plan import RunPlan
from jose_gym.experiments.run_directory import LEGACY_SYNERGIES_FILE, SYNERGIES_FILE
from jose_gym.experiments.run_spec import RunError

__all__ = ["fit_synergies", "saved_synergies"]


def fit_synergies(plan: RunPlan, *, progress: bool) -> SARSynergies | SDSARSynergies:
    """The synergies of a new SAR or SD-SAR run, fitted with its spec's settings and seed.

    Args:
        plan: The run's plan; its :attr:`~jose_gym.experiments.plan.RunPlan.synergy_kind` is
            ``"sar"`` or ``"sdsar"``.
        progress: Show progress bars (the play phase, SD-SAR's decoder training).
    """
    import gymnasium as gym

    from jose_gym.body.play import PlayData, collect_play_data

    spec = plan.spec
    if spec.play_file is not None:
        play = PlayData.load(spec.play_file)
    else:
        env = gym.make(plan.env_id)
        try:
            play = collect_play_data(env, spec.play_steps, seed=spec.seed, progress=progress)
        finally:
            env.close()
    if plan.synergy_kind == "sar":
        return SARSynergies.fit(play.actions, n_synergies=spec.n_synergies, seed=spec.seed)
    return SDSARSynergies.fit(
        play.states,
        play.actions,
        n_synergies=spec.n_synergies,
        n_steps=spec.sdsar_steps,
        seed=spec.seed,
        progress=progress,
    )


def saved_synergies(run_dir: Path, plan: RunPlan) -> SARSynergies | SDSARSynergies | None:
    """The synergies a run directory holds (``None`` for a run that acts on none).

    Raises:
        RunError: If the file is missing, damaged, of the other kind, or a legacy pickle (the
            message says how to convert one you trust).
    """
    kind = plan.synergy_kind
    if kind is None:
        return None
    path = run_dir / SYNERGIES_FILE
    if not path.exists() and (run_dir / LEGACY_SYNERGIES_FILE).exists():
        path = run_dir / LEGACY_SYNERGIES_FILE
    try:
        return load_synergies(path, kind=kind)
    except ValueError as error:
        raise RunError(str(error)) from error
