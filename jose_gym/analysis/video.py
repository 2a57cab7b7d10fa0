"""Moved to :mod:`jose_gym.rendering`; this module re-exports its names so that old imports work.

The names are read from the package's ``__all__``, so that the two lists cannot drift apart.
"""

from jose_gym import rendering as _rendering

__all__ = list(_rendering.__all__)
globals().update({name: getattr(_rendering, name) for name in __all__})
