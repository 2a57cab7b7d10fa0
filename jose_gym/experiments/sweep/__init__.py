"""Sweeps: a matrix of ``jose train`` runs on Ray, resumed after failures, then aggregated.

A sweep is tasks x algorithms x overrides x seeds. An :class:`Override` is a named set of
``jose train`` options; overrides come in axes (``rank=9,12,15`` is one axis of three), and
the matrix takes one override of every axis (:func:`expand_matrix`). Every :class:`Trial` is
an ordinary ``jose train`` run directory, ``ROOT/<task>/<algo>[-<override>...]-s<seed>``
(:func:`trial_name`): the name depends on the trial alone, so a sweep grown by a seed, an
algorithm or an override keeps the runs it already has. Running the same sweep again
completes it: a finished trial is skipped, a started one continues with ``jose train
--resume``, one killed before its first checkpoint starts again (``jose train`` replaces it),
and a run directory holding a run of other settings stops that trial with a message
(:func:`trial_status`).

Why Ray core tasks, not Ray Tune: a trial here is already a resumable, checkpointed,
self-describing run directory (:mod:`~jose_gym.experiments.run`), and ``jose train --resume``
continues it exactly, byte for byte. Tune would add its own trial folders, checkpoint
objects, result logging and syncing beside ours: two checkpoint formats for one run, and
Tune's resume beside ``jose train``'s (its search algorithms and schedulers are nothing a
grid of seeds needs; it would also pull in ``ray[tune]``'s pandas, pyarrow and tensorboardX
stack). With core tasks, Ray does only what it is good at here: it places one task per trial
on a free CPU anywhere in the cluster and retries a task whose worker died
(``max_retries``); the task runs ``jose train`` in a subprocess, so a retry resumes from the
run's last checkpoint, not from zero. The dependency is plain ``ray``.

How a trial runs (:func:`run_sweep`): one Ray task per trial (``num_cpus=cpus_per_trial``,
``max_retries=retries``, retried on worker death and on a ``jose train`` that crashed or was
killed; exit code 2, a bad setting, is not retried). The task takes a lock beside the run
directory (``.<name>.lock``, held by the ``jose train`` process too), so that a retry never
trains beside a previous attempt still alive, and the subprocess dies with its worker
(Linux: ``PR_SET_PDEATHSIG``). Its output goes to ``<run>.log`` beside the run directory,
each attempt headed by a line naming it. A progress bar shows trials done/total, failures
and retries; every finish, failure and retry gets a line.

Local or cluster: by default a local Ray with ``jobs`` CPUs runs ``jobs`` trials at once
(without its dashboard). ``address="auto"`` (on a node of a running cluster) or
``"ray://HEAD:10001"`` (Ray Client) runs the trials on a cluster instead; ``jobs`` then caps
the trials in flight. The tasks read and write the run directories themselves, so on a
cluster ``root`` must be a shared filesystem path (NFS and the like) mounted at the same path
on every node and on the machine that aggregates; every node needs the same jose_gym and
dependencies installed. Paths in the options (``--dynamics``, ``--play``) are read where the
trial runs: give absolute paths on that shared filesystem.

Results (:func:`aggregate_sweep`): the finished trials' final evaluations, per cell (the seeds
of one task and label), as IQM with 95 % stratified-bootstrap confidence intervals from
rliable (:mod:`~jose_gym.experiments.statistics`) beside mean ± s.e.m., in
``ROOT/summary.md``, ``summary.csv`` and ``summary.json``, and learning curves per cell in
``ROOT/learning_curves.png``.

The modules, one job each: :mod:`~jose_gym.experiments.sweep.matrix` (overrides, trials,
their names and checks), :mod:`~jose_gym.experiments.sweep.status` (what a run directory
holds; the trial lock), :mod:`~jose_gym.experiments.sweep.ray_connection` (a cluster's
address, a local Ray), :mod:`~jose_gym.experiments.sweep.trial_task` (one trial as a Ray
task), :mod:`~jose_gym.experiments.sweep.runner` (the sweep on Ray) and
:mod:`~jose_gym.experiments.sweep.aggregate` (the table and figure). Every name below is
imported from ``jose_gym.experiments.sweep``.

Example:
    >>> axes = parse_overrides(["lr=3e-4,1e-3"])
    >>> trials = expand_matrix(["MuscleFinger"], ["sac"], [0, 1], steps=300, axes=axes)
    >>> [trial.name for trial in trials]  # doctest: +NORMALIZE_WHITESPACE
    ['MuscleFinger/sac-lr3e-4-s0', 'MuscleFinger/sac-lr1e-3-s0',
     'MuscleFinger/sac-lr3e-4-s1', 'MuscleFinger/sac-lr1e-3-s1']
    >>> trials[1].argv("runs/sweep/MuscleFinger/sac-lr1e-3-s0")  # doctest: +NORMALIZE_WHITESPACE
    ['train', 'MuscleFinger', '--algo', 'sac', '--steps', '300', '--seed', '0', '--out',
     'runs/sweep/MuscleFinger/sac-lr1e-3-s0', '--label', 'sac-lr1e-3', '--no-progress',
     '--lr', '1e-3']
    >>> import tempfile
    >>> from pathlib import Path
    >>> trial_status(Path(tempfile.mkdtemp()) / trials[0].name, trials[0])
    'new'
"""

from jose_gym.experiments.sweep.aggregate import (
    CSV_COLUMNS,
    DEFAULT_REPS,
    SUMMARY_FILES,
    SweepSummary,
    aggregate_sweep,
    kept_summary_message,
)
from jose_gym.experiments.sweep.matrix import (
    Override,
    SweepError,
    Trial,
    expand_matrix,
    override_axis,
    parse_options,
    parse_overrides,
    trial_name,
)
from jose_gym.experiments.sweep.ray_connection import (
    RAY_CONNECT_TIMEOUT,  # noqa: F401  (public before the split, never in __all__)
    RAY_WORKER_NICENESS,  # noqa: F401
    check_ray_address,
)
from jose_gym.experiments.sweep.runner import SweepReport, run_sweep
from jose_gym.experiments.sweep.status import (
    FINISHED,
    NEW,
    RESTART,
    RESUME,
    Status,  # noqa: F401
    trial_status,
)
from jose_gym.experiments.sweep.trial_task import TrialOutcome

__all__ = [
    "CSV_COLUMNS",
    "DEFAULT_REPS",
    "FINISHED",
    "NEW",
    "RESTART",
    "RESUME",
    "SUMMARY_FILES",
    "Override",
    "SweepError",
    "SweepReport",
    "SweepSummary",
    "Trial",
    "TrialOutcome",
    "aggregate_sweep",
    "check_ray_address",
    "expand_matrix",
    "kept_summary_message",
    "override_axis",
    "parse_options",
    "parse_overrides",
    "run_sweep",
    "trial_name",
    "trial_status",
]
