"""Experiments: the ``jose train`` workflow, its run directories, and the results read back.

- Runs: :mod:`~jose_gym.experiments.algorithms` (the algorithm registry),
  :mod:`~jose_gym.experiments.factory` (envs and agents of each algorithm),
  :mod:`~jose_gym.experiments.plan` (a spec resolved once into what a run builds),
  :mod:`~jose_gym.experiments.run` (a resumable run: start, resume, load), with its parts
  :mod:`~jose_gym.experiments.run_spec` (the spec), :mod:`~jose_gym.experiments.session`
  (the training session), :mod:`~jose_gym.experiments.resume` (restoring a checkpoint),
  :mod:`~jose_gym.experiments.run_logs` (the logs cut back on resume),
  :mod:`~jose_gym.experiments.run_synergies` (SAR and SD-SAR synergies of a run) and
  :mod:`~jose_gym.experiments.online_manifold` (a latent env's manifold fine-tuned online);
  :mod:`~jose_gym.experiments.parallel` (``--n-envs``), :mod:`~jose_gym.experiments.checkpoint`,
  :mod:`~jose_gym.experiments.episodes`, :mod:`~jose_gym.experiments.evaluation`.
- Sweeps: :mod:`~jose_gym.experiments.sweep` (``jose sweep`` on Ray), and the statistics of a
  comparison, :mod:`~jose_gym.experiments.statistics`, :mod:`~jose_gym.experiments.comparison`
  and :mod:`~jose_gym.experiments.power` (how many seeds would separate two cells).
- The run directory's format: :mod:`~jose_gym.experiments.run_directory` (names, columns,
  rows written and read).
- Results: :mod:`~jose_gym.experiments.results` (run directories read back, statistics across
  seeds) and :mod:`~jose_gym.experiments.plotting` (learning curves).
"""
