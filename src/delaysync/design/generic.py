"""Your own protocol: any linear controller in the generic form, for identical agents, as given.

``[protocol] kind = "generic"`` with ``Ac, B1, B2, Bz, Fc, Hc`` (the paper's problem statement,
written in the generic form of eq. (13))::

    x_c(k+1) = A_c x_c(k) + B_1 ζ̄(k) + B_2 ζ̂(k) + B_z z(k)
    u(k)     = F_c x_c(k)
    ξ(k)     = H_c x_c(k)

Nothing is designed: the matrices are checked for shape against the agent (each mismatch names
the matrix) and simulated by the same engines. The theorems' K/H conditions do not apply to an
arbitrary controller, so its design certificate has ρ(A) only; ``delaysync check`` certifies it
by the exact cascade certificate (ρ_network, the union of its local loops over the tree), which
holds for any protocol of the generic form because a delay only sits on the coupling to the parent.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np

from .._validate import as_matrix
from ..errors import DesignError
from ..models import Agent, spectral_radius
from .base import DesignCertificate, DesignedProtocol, GenericController

__all__ = ["GenericProtocol", "generic_protocol", "GENERIC_MATRICES"]

#: the ``[protocol]`` keys of a generic protocol (B2 and Bz default to zero)
GENERIC_MATRICES = ("Ac", "B1", "B2", "Bz", "Fc", "Hc")


@dataclass(frozen=True, repr=False)
class GenericProtocol(DesignedProtocol):
    """A user-given protocol in the generic form for identical agents (``kind = "generic"``).

    Attributes
    ----------
    agent : Agent
        The model it runs on.
    controller : GenericController
        (A_c, B_1, B_2, B_z, F_c, H_c), as given.

    Examples
    --------
    >>> import delaysync as ds
    >>> protocol = ds.load_scenario("compare-paper").design()  # [protocol] kind = "generic"
    >>> type(protocol).__name__, protocol.kind
    ('GenericProtocol', 'generic')
    """

    kind: str
    agent: Agent
    controller: GenericController
    K: np.ndarray | None = None
    H: np.ndarray | None = None
    method: str = "given"
    info: dict = field(default_factory=dict)

    def controllers(self) -> list[tuple[Agent, GenericController]]:
        return [(self.agent, self.controller)]

    def design_certificate(self) -> DesignCertificate:
        """ρ(A) only: A − BK and A − HC are not defined for an arbitrary controller (``None``)."""
        return DesignCertificate(spectral_radius(self.agent.A), None, None)

    def to_dict(self) -> dict:
        return {
            "kind": self.kind,
            "method": self.method,
            "gains": {},
            "K": None,
            "H": None,
            "generic": self.controller.to_dict(),
            "certificate": self.certificate(),
        }

    def to_statespace(self, dt: float | bool = True):
        """The protocol as a python-control StateSpace (inputs ζ̄, ζ̂, z; outputs u, ξ)."""
        return self.controller.to_statespace(dt)


def generic_protocol(
    agent: Agent, *old_positional, Ac=None, B1=None, B2=None, Bz=None, Fc=None, Hc=None, where: str = "protocol"
) -> GenericProtocol:
    """A :class:`GenericProtocol` from the six matrices of the generic form (13), checked against ``agent``.

    Parameters
    ----------
    agent : Agent
        The model the protocol runs on (sizes n, m, p and the local measurement C^m).
    Ac, B1, B2, Bz, Fc, Hc : array_like
        Keyword-only, in the order of :class:`GenericController`: A_c n_c×n_c, B_1 n_c×p,
        B_2 n_c×n_ξ (default zero), B_z n_c×(rows of C^m) (default zero), F_c m×n_c, H_c n_ξ×n_c;
        n_c and n_ξ come from A_c and H_c. Passing them by position (0.2's order Ac, B1, Fc, Hc,
        B2, Bz) still works with a DeprecationWarning until 0.4.
    where : str
        The name used in error messages.

    Returns
    -------
    GenericProtocol

    Raises
    ------
    DesignError
        A wrong shape or a non-finite entry, naming the matrix.

    Examples
    --------
    >>> import numpy as np, delaysync as ds
    >>> from delaysync.design import generic_protocol
    >>> agent = ds.Agent([[1.0]], [[1.0]], [[1.0]])
    >>> p = generic_protocol(agent, Ac=[[0.0]], B1=[[0.0]], Fc=[[0.0]], Hc=[[0.0]])
    >>> p.controller.Ac.shape
    (1, 1)
    """
    if old_positional:
        if len(old_positional) > 6:
            raise TypeError(f"generic_protocol() takes at most 7 positional args ({len(old_positional) + 1} given)")
        warnings.warn(
            "generic_protocol(agent, Ac, B1, Fc, Hc, B2, Bz) by position is deprecated and removed in 0.4; "
            "pass the matrices by name (Ac=, B1=, B2=, Bz=, Fc=, Hc=)",
            DeprecationWarning,
            stacklevel=2,
        )
        Ac, B1, Fc, Hc, B2, Bz = (list(old_positional) + [None] * 6)[:6]
    for name, value in (("Ac", Ac), ("B1", B1), ("Fc", Fc), ("Hc", Hc)):
        if value is None:
            raise TypeError(f"generic_protocol() needs the matrix {name}= (the generic form's {name})")
    if not isinstance(agent, Agent):
        raise DesignError(f"{where}: a generic protocol needs an Agent, not {type(agent).__name__}")
    Ac = as_matrix(Ac, f"{where}.Ac", error=DesignError)
    nc = Ac.shape[0]
    if Ac.shape != (nc, nc):
        raise DesignError(f"matrix {where}.Ac must be square (n_c × n_c); got shape {Ac.shape}")
    Hc = as_matrix(Hc, f"{where}.Hc", cols=nc, error=DesignError)
    nxi = Hc.shape[0]
    B1 = as_matrix(B1, f"{where}.B1", rows=nc, cols=agent.p, error=DesignError)
    Fc = as_matrix(Fc, f"{where}.Fc", rows=agent.m, cols=nc, error=DesignError)
    B2 = np.zeros((nc, nxi)) if B2 is None else as_matrix(B2, f"{where}.B2", rows=nc, cols=nxi, error=DesignError)
    nz = agent.Cm.shape[0]
    Bz = np.zeros((nc, nz)) if Bz is None else as_matrix(Bz, f"{where}.Bz", rows=nc, cols=nz, error=DesignError)
    ctrl = GenericController(Ac=Ac, B1=B1, B2=B2, Bz=Bz, Fc=Fc, Hc=Hc)
    return GenericProtocol("generic", agent, ctrl, info={"gains": {}})
