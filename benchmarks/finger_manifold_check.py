"""The shipped MuscleFinger manifold against the simulator's own input matrix.

At 30 states of uniform-command play (seed 5, not the pink play the model was fitted on), the
manifold ``theta(s)`` of ``gymnasium.make("JoSE-MuscleFinger-v0", pretrained=True)`` (rank 3:
the whole row space of the finger's 3 x 7 ``G(s)``) is compared with the top-3 row space of the
finite-difference input matrix ``d qvel' / d u`` at the same state and a random command
(:func:`jose_gym.body.finite_difference.finite_difference_input_matrix`), by the normalised
chordal distance; beside it, the best static subspace (the Fréchet mean of the reference
subspaces themselves, fitted in-sample, so a lower bound for any static subspace) and random
subspaces. It prints what it measured.

Example:
    ``python benchmarks/finger_manifold_check.py``
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import torch

import jose_gym  # noqa: F401
from jose_gym.body.finite_difference import (
    actuator_env,
    finite_difference_input_matrix,
    top_row_space,
)
from jose_gym.body.mujoco_access import LayoutReader
from jose_gym.math.grassmann import frechet_mean, normalized_chordal_distance, orthonormal_basis


def main(states: int = 30, seed: int = 5) -> None:
    env = gym.make("JoSE-MuscleFinger-v0", pretrained=True)
    manifold = env.get_wrapper_attr("manifold")
    raw = actuator_env(env)
    reader = LayoutReader(raw, env.get_wrapper_attr("layout"))
    low, high = raw.action_space.low.astype(np.float64), raw.action_space.high.astype(np.float64)
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    references, spans = [], []
    for _ in range(states):
        for _ in range(2):
            raw.step(rng.uniform(low, high).astype(np.float32))
        command = low + rng.uniform(0.1, 0.9, low.size) * (high - low)
        g = finite_difference_input_matrix(raw, eps=1e-3, base_action=command)
        references.append(torch.as_tensor(top_row_space(g, 3)))
        theta = manifold.online.snapshot(reader.state()[None], None)[0]
        spans.append(torch.as_tensor(theta, dtype=torch.float64))
    reference, theta = torch.stack(references), torch.stack(spans)
    generator = torch.Generator().manual_seed(seed)
    random = orthonormal_basis(torch.randn(states, 7, 3, generator=generator, dtype=torch.float64))
    static = frechet_mean(reference)[None].expand_as(reference)
    for name, candidate in (("manifold", theta), ("best static (in-sample)", static),
                            ("random", random)):  # fmt: skip
        d = normalized_chordal_distance(candidate, reference)
        sem = float(d.std()) / math.sqrt(states)
        print(f"{name:>24}: distance to the FD row space {float(d.mean()):.3f} ± {sem:.3f}")


if __name__ == "__main__":
    main()
