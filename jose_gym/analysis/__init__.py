"""Analyses of a dynamics model on rollouts (paper appendix G), as PNG, Markdown and JSON.

One module per analysis, each a function from a model (or a run's model snapshots) and
:class:`~jose_gym.analysis.rollouts.Rollouts` to an
:class:`~jose_gym.analysis.report.AnalysisReport`, which
:func:`~jose_gym.analysis.report.write_report` writes; ``jose analyze NAME``
(:mod:`jose_gym.cli.analyze`) runs them from the shell.

| module | what it measures |
|---|---|
| :mod:`~jose_gym.analysis.contact` | prediction error by fingertip contact switch (Table IV) |
| :mod:`~jose_gym.analysis.calibration` | r of MC-dropout uncertainty and error (Table V) |
| :mod:`~jose_gym.analysis.episode` | the manifold along episodes: movement, loadings, Fréchet |
| :mod:`~jose_gym.analysis.training` | uncertainties over a run's model snapshots (Fig. 7) |

Shared: :mod:`~jose_gym.analysis.rollouts` (seeded rollouts with contact states),
:mod:`~jose_gym.analysis.trained` (the same rollouts of a trained ``jose train`` run's agent),
:mod:`~jose_gym.analysis.contacts` (the fingertip rule and the switch label),
:mod:`~jose_gym.analysis.predictive` (MC-dropout error and uncertainty, manifold bases),
:mod:`~jose_gym.analysis.stats`, :mod:`~jose_gym.analysis.report` and
:mod:`~jose_gym.analysis.checkpoints`. Rendering episodes to MP4 or GIF (``jose video``) is
:mod:`jose_gym.rendering`; :mod:`~jose_gym.analysis.video` re-exports it for old imports.

Example:
    >>> import gymnasium as gym, jose_gym
    >>> from jose_gym.dynamics import ControlAffineDynamics
    >>> env = gym.make("JoSE-MuscleFinger-Muscles-v0")
    >>> rollouts = collect_rollouts(env, episodes=1, seed=1)
    >>> model = ControlAffineDynamics(13, 3, 7, rank=2, hidden_sizes=(16,), dropout=(0.1,))
    >>> report = analyze_calibration(model, rollouts, n_samples=5, n_boot=50)
    >>> report.name, report.numbers["n"]
    ('calibration', 100)
"""

from jose_gym.analysis.calibration import analyze_calibration
from jose_gym.analysis.contact import analyze_contact
from jose_gym.analysis.episode import analyze_episode
from jose_gym.analysis.report import AnalysisReport, write_report
from jose_gym.analysis.rollouts import Rollouts, collect_rollouts
from jose_gym.analysis.trained import collect_run_rollouts, load_run_policy
from jose_gym.analysis.training import analyze_training, find_snapshots

__all__ = [
    "AnalysisReport",
    "Rollouts",
    "analyze_calibration",
    "analyze_contact",
    "analyze_episode",
    "analyze_training",
    "collect_rollouts",
    "collect_run_rollouts",
    "find_snapshots",
    "load_run_policy",
    "write_report",
]
