"""Deprecated module (0.2.0): Protocol 3 now lives in :mod:`delaysync.design`.

``from delaysync.design_heterogeneous import design_heterogeneous`` keeps working;
import from ``delaysync`` or ``delaysync.design`` instead.
"""

import inspect
import sys
import types
import warnings

from .design.heterogeneous import HeterogeneousProtocol, design_heterogeneous, heterogeneous_controller
from .design.target import target_from_matrices

__all__ = ["design_heterogeneous", "HeterogeneousProtocol", "heterogeneous_controller", "target_from_matrices"]

warnings.warn(
    "delaysync.design_heterogeneous is deprecated; import design_heterogeneous from delaysync.design",
    DeprecationWarning,
    stacklevel=2,
)


class _CallableModule(types.ModuleType):
    """Importing this module rebinds ``delaysync.design_heterogeneous`` to it: keep that name callable."""

    def __call__(self, *args, **kwargs):
        return design_heterogeneous(*args, **kwargs)


__signature__ = inspect.signature(design_heterogeneous)
sys.modules[__name__].__class__ = _CallableModule
