"""Environments shipped with jose_gym, importable as ``jose_gym.envs``.

The registered JoSE tasks are added here by the wrapper work (see the project's issues); the
package exists now so that the installed layout is final.
"""
