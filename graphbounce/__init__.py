"""graphbounce: localize and navigate a blind wheeled robot in a known 2-D map by colliding with it.

This package imports nothing heavy on purpose: ``factors`` and ``planner`` import the numpy core
(:mod:`graphbounce.core`) from here, and ``graphbounce --help`` must start instantly.
"""

from graphbounce.errors import GraphBounceError

__all__ = ["GraphBounceError", "__version__"]
__version__ = "0.1.0"
