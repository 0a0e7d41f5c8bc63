"""What a design or a run means: the verdict of a run and the certificate of a design on a network.

``horizon`` (the information horizon, settling window, round-off floor, predictions),
``verdict`` (errors, bound, settling step, the one :class:`Verdict`), ``cascade`` (ρ_network as
the union of the local loops, the all-networks certificate) and ``certificate``
(:class:`Certificate`, :func:`certify`). Imports ``closedloop``, ``models`` and the standard
stack only — never ``simulation`` (which imports this package).
"""

from ..closedloop import closed_loop_matrix
from .cascade import AllNetworksCertificate, CascadeCertificate, all_networks_certificate, rho_network
from .certificate import Certificate, certify
from .horizon import HorizonInfo, Prediction, information_horizon, predict, roundoff_floor, settling_window
from .verdict import Verdict, error_bound, is_synchronized, settling_step, verdict, verdict_from_errors

__all__ = [
    "Verdict",
    "verdict",
    "verdict_from_errors",
    "error_bound",
    "is_synchronized",
    "settling_step",
    "HorizonInfo",
    "information_horizon",
    "settling_window",
    "roundoff_floor",
    "Prediction",
    "predict",
    "CascadeCertificate",
    "AllNetworksCertificate",
    "rho_network",
    "all_networks_certificate",
    "Certificate",
    "certify",
    "closed_loop_matrix",
]
