"""Protocols 1 and 2 for identical agents, designed from the agent model alone.

Nothing in this module accepts a graph, a number of agents or a delay: a protocol designed here
works unchanged for every directed spanning tree and all delays (the paper's Theorems 1 and 2).

=================  ==================================  ==================================
paper              meaning                             code
=================  ==================================  ==================================
ζ̄_i                output-channel information          ``zeta_bar``
ζ̂_i                protocol-channel information        ``zeta_hat``
χ_i, x̂_i           protocol states                     blocks of ``x_c``
ξ_i = χ_i          variable shared with children       ``H_c x_c``
K, H               gains (A − BK, A − HC Schur)        ``HomogeneousProtocol.K``, ``.H``
=================  ==================================  ==================================
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import DesignError
from ..models import Agent
from .base import DesignCertificate, DesignedProtocol, GenericController
from .gains import gain_H, gain_K, gains_method

__all__ = ["HomogeneousProtocol", "design", "full_state_controller", "partial_state_controller"]


@dataclass(frozen=True, repr=False)
class HomogeneousProtocol(DesignedProtocol):
    """A designed homogeneous protocol (Protocol 1 or 2); ``Protocol`` is its deprecated old name.

    Attributes
    ----------
    kind : {"full-state", "partial-state"}
    agent : Agent
        The model it was designed for.
    K, H : ndarray
        Gains; ``H`` is None for full-state coupling.
    controller : GenericController
        The same protocol in the generic form, used by the simulator.
    method : str
        ``"dare"``, ``"place"`` or ``"given"`` (e.g. ``"K given, H dare"`` when they differ).
    info : dict
        How each gain was obtained, under ``"gains"``.

    See Also
    --------
    design : makes it.

    Examples
    --------
    >>> import delaysync as ds
    >>> from delaysync.examples import example1_agent
    >>> protocol = ds.design(example1_agent())  # C ≠ I: Protocol 2
    >>> protocol.kind, protocol.K.shape, protocol.H.shape
    ('partial-state', (1, 3), (3, 1))
    """

    kind: str
    agent: Agent
    K: np.ndarray
    H: np.ndarray | None
    controller: GenericController
    method: str = "dare"
    info: dict = field(default_factory=dict)

    def controllers(self) -> list[tuple[Agent, GenericController]]:
        """The one pair (agent model, its protocol in the generic form (13)).

        Returns
        -------
        list of (Agent, GenericController)
        """
        return [(self.agent, self.controller)]

    def design_certificate(self) -> DesignCertificate:
        """ρ(A), ρ(A − BK) and (Protocol 2) ρ(A − HC): the graph- and delay-free conditions.

        Returns
        -------
        DesignCertificate
        """
        a = self.agent
        return DesignCertificate.of(a.A, a.B, a.C, self.K, self.H)

    def to_dict(self) -> dict:
        """What ``delaysync design --json`` prints.

        Returns
        -------
        dict
            Keys ``kind``, ``method``, ``gains``, ``K``, ``H``, ``generic``, ``certificate``.
        """
        return {
            "kind": self.kind,
            "method": self.method,
            "gains": self.gains,
            "K": self.K.tolist(),
            "H": None if self.H is None else self.H.tolist(),
            "generic": self.controller.to_dict(),
            "certificate": self.certificate(),
        }

    def to_statespace(self, dt: float | bool = True):
        """The protocol as a python-control StateSpace (inputs ζ̄, ζ̂, z; outputs u, ξ).

        Parameters
        ----------
        dt : float or True
            Sampling period (True: discrete time with an unspecified period), passed on to the controller.

        Returns
        -------
        control.StateSpace
            See :meth:`GenericController.to_statespace`.
        """
        return self.controller.to_statespace(dt)


# ------------------------------------------------------------- protocols
def full_state_controller(A, B, K) -> GenericController:
    """Protocol 1, eq. (14), in the generic form: χ⁺ = (A − BK)χ + Aζ̄ − Aζ̂, u = −Kχ, ξ = χ.

    Parameters
    ----------
    A, B : ndarray
        The agent model (C = I).
    K : ndarray
        A − BK Schur.

    Returns
    -------
    GenericController
    """
    n = A.shape[0]
    return GenericController(Ac=A - B @ K, B1=A.copy(), B2=-A, Bz=np.zeros((n, n)), Fc=-K, Hc=np.eye(n))


def partial_state_controller(A, B, C, K, H) -> GenericController:
    """Protocol 2, eq. (28), in the generic form, x_c = (x̂, χ).

    x̂⁺ = (A − HC)x̂ − BKζ̂ + Hζ̄;  χ⁺ = Ax̂ + (A − BK)χ − Aζ̂;  u = −Kχ;  ξ = χ.

    Parameters
    ----------
    A, B, C : ndarray
        The agent model.
    K, H : ndarray
        A − BK and A − HC Schur.

    Returns
    -------
    GenericController
    """
    n = A.shape[0]
    Z = np.zeros((n, n))
    Ac = np.block([[A - H @ C, Z], [A, A - B @ K]])
    B1 = np.vstack([H, np.zeros((n, C.shape[0]))])
    B2 = np.vstack([-B @ K, -A])
    Fc = np.hstack([np.zeros((K.shape[0], n)), -K])
    Hc = np.hstack([Z, np.eye(n)])
    return GenericController(Ac=Ac, B1=B1, B2=B2, Bz=np.zeros((2 * n, n)), Fc=Fc, Hc=Hc)


def _design_full_state(agent: Agent, K, method, poles_K, Q, R, observer_given: bool) -> HomogeneousProtocol:
    """Protocol 1 (14): full-state coupling, C = I, no observer."""
    if not agent.full_state:
        raise DesignError("protocol.kind: full-state coupling needs C = I (use 'partial-state')")
    if observer_given:
        raise DesignError("protocol.H: full-state coupling (Protocol 1) has no observer; remove H")
    Kg, how = gain_K(agent.A, agent.B, K, method, poles_K, Q, R)
    ctrl = full_state_controller(agent.A, agent.B, Kg)
    return HomogeneousProtocol("full-state", agent, Kg, None, ctrl, how, info={"gains": {"K": how}})


def design(
    agent: Agent,
    kind: str = "auto",
    *,
    K=None,
    H=None,
    method: str = "dare",
    poles_K=None,
    poles_H=None,
    Q=None,
    R=None,
    Q_H=None,
    R_H=None,
) -> HomogeneousProtocol:
    """Design Protocol 1 or 2 for identical agents (A, B, C) — from the agent model only.

    Parameters
    ----------
    agent : Agent
        The agent model; Assumption 1 is checked.
    kind : {"auto", "full-state", "partial-state"}
        ``"auto"`` picks full-state coupling (Protocol 1) when C = I, else Protocol 2.
    K, H : array_like, optional
        User-given gains, accepted after checking that A − BK and A − HC are Schur.
    method : {"dare", "place"}
        How missing gains are computed: Riccati (Q = I, R = I by default) or pole placement.
    poles_K, poles_H : array_like, optional
        Desired eigenvalues of A − BK and A − HC for ``method="place"``.
    Q, R, Q_H, R_H : array_like, optional
        Riccati weights for K and for H.

    Returns
    -------
    HomogeneousProtocol
        With its generic form in ``.controller``.

    Raises
    ------
    ModelError
        If the agent violates Assumption 1 (eigenvalues outside the closed unit disc, (A, B) not
        stabilizable or (C, A) not detectable).
    DesignError
        If a given gain does not make A − BK or A − HC Schur, a Riccati equation fails, the
        ``kind`` does not fit the agent, or ``agent`` is not an :class:`Agent`.

    Notes
    -----
    The signature admits no network, N or delay on purpose: that is what makes the protocol
    scale-free.

    Examples
    --------
    A sampled double integrator measured in position, with the gains placed:

    >>> import numpy as np
    >>> import delaysync as ds
    >>> agent = ds.Agent([[1.0, 1.0], [0.0, 1.0]], [[0.0], [1.0]], [[1.0, 0.0]])
    >>> protocol = ds.design(agent, method="place", poles_K=[0.3, 0.4], poles_H=[0.1, 0.2])
    >>> protocol.kind, protocol.method
    ('partial-state', 'place')
    >>> np.sort(np.linalg.eigvals(agent.A - agent.B @ protocol.K)).round(6)
    array([0.3, 0.4])

    A given gain is checked, and refused when A − BK is not Schur:

    >>> ds.design(agent, K=[[0.0, 0.0]])
    Traceback (most recent call last):
    ...
    delaysync.errors.DesignError: A − BK with the given protocol.K is not Schur stable: spectral radius 1 ≥ 1
    """
    if not isinstance(agent, Agent):
        raise DesignError(
            f"design() takes an Agent (the model alone), not {type(agent).__name__}: "
            "networks, sizes and delays are not part of a design"
        )
    agent.check_homogeneous()
    if kind == "auto":
        kind = "full-state" if agent.full_state else "partial-state"
    if kind == "full-state":
        return _design_full_state(
            agent, K, method, poles_K, Q, R, H is not None or poles_H is not None or Q_H is not None or R_H is not None
        )
    if kind == "partial-state":
        Kg, how = gain_K(agent.A, agent.B, K, method, poles_K, Q, R)
        Hg, how_H = gain_H(agent.A, agent.C, H, method, poles_H, Q_H, R_H)
        ctrl = partial_state_controller(agent.A, agent.B, agent.C, Kg, Hg)
        return HomogeneousProtocol(
            "partial-state", agent, Kg, Hg, ctrl, gains_method(how, how_H), info={"gains": {"K": how, "H": how_H}}
        )
    raise DesignError(f"protocol.kind: unknown kind {kind!r}; choose 'auto', 'full-state' or 'partial-state'")
