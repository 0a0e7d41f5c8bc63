"""Protocol design from the agent model(s) alone — the "scale-free" part.

Nothing in this package accepts a graph, a number of agents or a delay, and it imports neither
``delaysync.network`` nor ``delaysync.closedloop``: a protocol designed here works unchanged
for every directed spanning tree and all delays (the paper's Theorems 1–3).

``base`` (generic form, :class:`DesignedProtocol`), ``gains`` (K, H: given, placed or DARE),
``homogeneous`` (Protocols 1–2), ``target`` (Protocol 3 Step 1), ``precompensator`` (Step 2),
``heterogeneous`` (Steps 3–4 and :func:`design_heterogeneous`).
"""

import warnings

from .base import DesignCertificate, DesignedProtocol, GenericController
from .gains import check_schur, dare_gain, gain_H, gain_K, observer_gain, place_gain
from .generic import GENERIC_MATRICES, GenericProtocol, generic_protocol
from .heterogeneous import HeterogeneousProtocol, ModelCheck, design_heterogeneous, heterogeneous_controller
from .homogeneous import HomogeneousProtocol, design, full_state_controller, partial_state_controller
from .precompensator import Precompensator, design_precompensator, max_infinite_zero_order, verify_precompensator
from .target import Target, remodel_exosystem, target_from_matrices

__all__ = [
    "design",
    "design_heterogeneous",
    "GenericController",
    "GenericProtocol",
    "generic_protocol",
    "GENERIC_MATRICES",
    "DesignedProtocol",
    "DesignCertificate",
    "HomogeneousProtocol",
    "HeterogeneousProtocol",
    "ModelCheck",
    "Target",
    "Precompensator",
    "remodel_exosystem",
    "target_from_matrices",
    "design_precompensator",
    "verify_precompensator",
    "max_infinite_zero_order",
    "full_state_controller",
    "partial_state_controller",
    "heterogeneous_controller",
    "dare_gain",
    "observer_gain",
    "place_gain",
    "gain_K",
    "gain_H",
    "check_schur",
]


def __getattr__(name):
    if name == "Protocol":
        warnings.warn(
            "delaysync.design.Protocol is deprecated and removed in 0.4; use HomogeneousProtocol",
            DeprecationWarning,
            stacklevel=2,
        )
        return HomogeneousProtocol
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
