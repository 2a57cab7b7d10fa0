"""jose_gym: Joint-Space Empowerment (JoSE) action manifolds for muscle-driven MuJoCo bodies.

Importing jose_gym registers the JoSE Gymnasium ids (``gymnasium.make("JoSE-Baoding-v0")``,
see :mod:`jose_gym.envs`). The package gives the closed-form empowerment-optimal precoder of a
control-affine Gaussian channel (:mod:`jose_gym.precoding`), Grassmannian tools to measure
action subspaces (:mod:`jose_gym.grassmann`), the action density on a manifold
(:mod:`jose_gym.action_density`), a learned control-affine dynamics model
(:mod:`jose_gym.dynamics`) and :class:`JoSEActionWrapper`, a k-dimensional latent action space
over any muscle-actuated MuJoCo env.
"""

__version__ = "0.1.0"

import jose_gym.envs  # noqa: F401  (registers the Gymnasium ids)
from jose_gym import pretrained
from jose_gym.wrapper import JoSEActionWrapper

__all__ = ["JoSEActionWrapper", "__version__", "pretrained"]
