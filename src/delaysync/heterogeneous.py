"""Deprecated module (0.2.0): Protocol 3's Steps 1–2 now live in :mod:`delaysync.design`."""

import warnings

from .design.precompensator import (
    MATCH_TOL,
    Precompensator,
    design_precompensator,
    max_infinite_zero_order,
    verify_precompensator,
)
from .design.target import Target, remodel_exosystem

__all__ = [
    "Target",
    "Precompensator",
    "remodel_exosystem",
    "design_precompensator",
    "verify_precompensator",
    "max_infinite_zero_order",
    "MATCH_TOL",
]

warnings.warn(
    "delaysync.heterogeneous is deprecated and removed in 0.4; import from delaysync.design",
    DeprecationWarning,
    stacklevel=2,
)
