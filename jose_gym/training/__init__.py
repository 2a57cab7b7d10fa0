"""The ``jose train`` workflow: envs and agents of each algorithm, runs, checkpoints, evaluation."""
