"""Deprecated alias of :mod:`delaysync.linalg` (renamed in 0.2.0)."""

import warnings

from .linalg import *  # noqa: F403
from .linalg import __all__  # noqa: F401

warnings.warn(
    "delaysync.structure is deprecated and removed in 0.4; import delaysync.linalg instead",
    DeprecationWarning,
    stacklevel=2,
)
