"""What a design or a run means: the verdict of a run and the certificate of a design on a network.

``verdict`` (errors, bound, settling step, :class:`Verdict`) and ``certificate``
(:class:`Certificate`, :func:`certify`). Imports ``closedloop``, ``models`` and the standard
stack only — never ``simulation`` (which imports this package).
"""

from ..closedloop import closed_loop_matrix
from .certificate import Certificate, certify
from .verdict import Verdict, error_bound, is_synchronized, settling_step, verdict

__all__ = [
    "Verdict",
    "verdict",
    "error_bound",
    "is_synchronized",
    "settling_step",
    "Certificate",
    "certify",
    "closed_loop_matrix",
]
