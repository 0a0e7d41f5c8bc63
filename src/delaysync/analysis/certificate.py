"""The certificate of ``delaysync check``: the theorem's conditions for a design on a network.

Theorems 1–3 of the paper need A − BK and A − HC Schur (from the design alone; on the target
model for Protocol 3, plus every pre-compensator matching it) and, for the network, the
condition of eq. (cond-matrix): max_i |d̄_ii| · ρ(A) < 1 with d̄_ii = 1 − c_i the diagonal of
D̄ (eq. (bar-D)). For small networks the spectral radius of the whole delay-free closed loop is
reported as an independent check.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..closedloop import closed_loop_matrix, coefficients, make_groups
from ..models import spectral_radius

__all__ = ["Certificate", "certify", "DENSE_LIMIT"]

DENSE_LIMIT = 200  #: the dense delay-free closed loop is formed only up to this many agents


@dataclass(frozen=True)
class Certificate:
    """Every number of the certificate; :meth:`to_dict` gives the JSON of ``check --json``.

    For backward compatibility (``certify`` returned a dict up to 0.1) it can also be read like
    that dict: ``cert["conditions_met"]``, ``"rho_A_minus_HC" in cert``, ``cert.get(...)``.
    """

    design: object  #: the DesignCertificate of the protocol
    max_dbar_ii: float
    max_dbar_ii_times_rho_A: float
    rho_closed_loop_delay_free: float | None
    conditions_met: bool
    network: dict

    @property
    def rho_A(self) -> float:
        return self.design.rho_A

    @property
    def rho_A_minus_BK(self) -> float:
        return self.design.rho_A_minus_BK

    @property
    def rho_A_minus_HC(self) -> float | None:
        return self.design.rho_A_minus_HC

    @property
    def models(self) -> tuple:
        return self.design.models or ()

    def to_dict(self) -> dict:
        out = self.design.to_dict()
        out.update(
            max_dbar_ii=self.max_dbar_ii,
            max_dbar_ii_times_rho_A=self.max_dbar_ii_times_rho_A,
            rho_closed_loop_delay_free=self.rho_closed_loop_delay_free,
            conditions_met=self.conditions_met,
            network=dict(self.network),
        )
        return out

    # read-only mapping access, as the 0.1 dict
    def __getitem__(self, key):
        return self.to_dict()[key]

    def __contains__(self, key) -> bool:
        return key in self.to_dict()

    def get(self, key, default=None):
        return self.to_dict().get(key, default)

    def keys(self):
        return self.to_dict().keys()


def _conditions_met(design, max_dbar_rho: float, rho_cl: float | None) -> bool:
    ok = design.rho_A_minus_BK < 1 and (design.rho_A_minus_HC or 0.0) < 1 and max_dbar_rho < 1
    if rho_cl is not None:
        ok = ok and rho_cl < 1
    for m in design.models or ():
        ok = ok and m.tf_deviation < 1e-6 and m.hidden_spectral_radius < 1
    return bool(ok)


def certify(tree, protocol, agents=None, dense_limit: int = DENSE_LIMIT) -> Certificate:
    """The certificate of a designed protocol on a network.

    Parameters
    ----------
    tree : Tree
    protocol : HomogeneousProtocol or HeterogeneousProtocol
    agents : optional
        Heterogeneous: the agents' models, as for :func:`delaysync.simulate`.
    dense_limit : int
        Largest N for which ρ of the dense delay-free closed loop is computed (else None).
    """
    design = protocol.design_certificate()
    dii = np.abs(1.0 - coefficients(tree))
    max_dii = float(np.max(dii))
    rho_cl = None
    if tree.n_agents <= dense_limit:
        rho_cl = spectral_radius(closed_loop_matrix(tree, make_groups(tree, protocol, agents)))
    max_dbar_rho = float(np.max(dii) * design.rho_A)
    return Certificate(
        design, max_dii, max_dbar_rho, rho_cl, _conditions_met(design, max_dbar_rho, rho_cl), tree.summary()
    )
