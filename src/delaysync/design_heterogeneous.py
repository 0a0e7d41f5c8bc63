"""Deprecated module (0.2.0): Protocol 3 now lives in :mod:`delaysync.design`.

``from delaysync.design_heterogeneous import design_heterogeneous`` keeps working;
import from ``delaysync`` or ``delaysync.design`` instead.
"""

import warnings

from .design.heterogeneous import HeterogeneousProtocol, design_heterogeneous, heterogeneous_controller
from .design.target import target_from_matrices

__all__ = ["design_heterogeneous", "HeterogeneousProtocol", "heterogeneous_controller", "target_from_matrices"]

warnings.warn(
    "delaysync.design_heterogeneous is deprecated and removed in 0.4; "
    "import design_heterogeneous from delaysync.design",
    DeprecationWarning,
    stacklevel=2,
)
