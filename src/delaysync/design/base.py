"""The generic protocol form and the base class of every designed protocol.

Every protocol is returned in the generic form (the paper's protocols written as one LTI
system driven by ζ̄, ζ̂ and the local measurement z)::

    x_c(k+1) = A_c x_c(k) + B_1 ζ̄(k) + B_2 ζ̂(k) + B_z z(k)
    u(k)     = F_c x_c(k)
    ξ(k)     = H_c x_c(k)
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

from ..errors import ModelError
from ..models import Agent, spectral_radius

__all__ = ["GenericController", "DesignedProtocol", "DesignCertificate"]


@dataclass(frozen=True)
class GenericController:
    """A linear protocol in the generic form (A_c, B_1, B_2, B_z, F_c, H_c)."""

    Ac: np.ndarray
    B1: np.ndarray
    B2: np.ndarray
    Bz: np.ndarray
    Fc: np.ndarray
    Hc: np.ndarray

    @property
    def nc(self) -> int:
        """Controller state dimension n_c."""
        return self.Ac.shape[0]

    @property
    def n_shared(self) -> int:
        """Dimension of the shared variable ξ."""
        return self.Hc.shape[0]

    def to_dict(self) -> dict:
        return {k: getattr(self, k).tolist() for k in ("Ac", "B1", "B2", "Bz", "Fc", "Hc")}

    def to_statespace(self, dt: float | bool = True):
        """A python-control ``StateSpace`` with inputs (ζ̄, ζ̂, z) and outputs (u, ξ).

        Requires the optional ``control`` package (``pip install delaysync[control]``).
        """
        try:
            import control
        except ImportError:  # pragma: no cover - depends on the environment
            raise ImportError("to_statespace needs python-control: pip install 'delaysync[control]'") from None
        Bc = np.hstack([self.B1, self.B2, self.Bz])
        Cc = np.vstack([self.Fc, self.Hc])
        return control.ss(self.Ac, Bc, Cc, np.zeros((Cc.shape[0], Bc.shape[1])), dt)


@dataclass(frozen=True)
class DesignCertificate:
    """The graph- and delay-free part of the theorem's conditions, from the design alone.

    ``rho_A`` is ρ(A) (ρ(Ǎ_r) for Protocol 3), ``rho_A_minus_BK`` and ``rho_A_minus_HC`` the
    spectral radii of A − BK and A − HC (on the target model for Protocol 3; None for Protocol
    1, which has no H); ``models`` the per-model checks of Protocol 3's pre-compensators.
    """

    rho_A: float
    rho_A_minus_BK: float
    rho_A_minus_HC: float | None = None
    models: tuple | None = None

    @classmethod
    def of(cls, A, B, C, K, H, models=None) -> DesignCertificate:
        return cls(
            spectral_radius(A), spectral_radius(A - B @ K), None if H is None else spectral_radius(A - H @ C), models
        )

    def to_dict(self) -> dict:
        out = {"rho_A": self.rho_A, "rho_A_minus_BK": self.rho_A_minus_BK}
        if self.rho_A_minus_HC is not None:
            out["rho_A_minus_HC"] = self.rho_A_minus_HC
        if self.models is not None:
            out["models"] = [m.to_dict() for m in self.models]
        return out


class DesignedProtocol:
    """What every design returns: gains, the generic form per agent model, a certificate, JSON.

    Subclasses (:class:`~delaysync.design.HomogeneousProtocol`,
    :class:`~delaysync.design.HeterogeneousProtocol`) are frozen dataclasses with fields
    ``kind``, ``K``, ``H``, ``method`` and ``info`` and implement :meth:`controllers`,
    :meth:`design_certificate` and :meth:`to_dict`.
    """

    kind: str
    K: np.ndarray
    H: np.ndarray | None
    method: str
    info: dict

    @property
    def heterogeneous(self) -> bool:
        return False

    def controllers(self) -> list[tuple[Agent, GenericController]]:
        """(agent model, its protocol in generic form) for every model of the design."""
        raise NotImplementedError

    def controller_for(self, agent: Agent) -> GenericController:
        """The generic form designed for ``agent``'s model."""
        for a, c in self.controllers():
            if a.same_model(agent):
                return c
        raise ModelError(f"{agent.name}: this model was not part of the design (design with every model)")

    def design_certificate(self) -> DesignCertificate:
        raise NotImplementedError

    def certificate(self) -> dict:
        """The design certificate as a dict (the ``certificate`` entry of :meth:`to_dict`)."""
        return self.design_certificate().to_dict()

    @property
    def gains(self) -> dict:
        """How each gain was obtained (``"dare"``, ``"place"`` or ``"given"``)."""
        return self.info.get("gains", {})

    def to_dict(self) -> dict:
        raise NotImplementedError

    def to_json(self, **kw) -> str:
        return json.dumps(self.to_dict(), **kw)
