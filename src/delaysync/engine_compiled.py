"""Deprecated module (0.2.0): the compiled engine is :mod:`delaysync.simulation.engines.compiled.engine`.

Importing it imports numba; the module object is the engine itself, so attributes set on it
reach the engine.
"""

import sys
import warnings

from .simulation.engines.compiled import engine as _compiled

warnings.warn(
    "delaysync.engine_compiled is deprecated; use delaysync.simulation.engines.compiled.engine",
    DeprecationWarning,
    stacklevel=2,
)
sys.modules[__name__] = _compiled
