"""jose_gym: Joint-Space Empowerment (JoSE) action manifolds for muscle-driven MuJoCo bodies.

The package gives the closed-form empowerment-optimal precoder of a control-affine Gaussian
channel (:mod:`jose_gym.precoding`), Grassmannian tools to measure action subspaces
(:mod:`jose_gym.grassmann`), the action density on a manifold (:mod:`jose_gym.action_density`)
and a learned control-affine dynamics model (:mod:`jose_gym.dynamics`).
"""

__version__ = "0.1.0"
