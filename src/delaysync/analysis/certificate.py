"""The certificate of ``delaysync check``: the theorem's conditions for a design on a network.

Theorems 1–3 of the paper need A − BK and A − HC Schur (from the design alone; on the target
model for Protocol 3, plus every pre-compensator matching it) and, for the network, the
condition behind eqs. (22) and (32): max_i |d̄_ii| · ρ(A) < 1 with d̄_ii = 1 − c_i the diagonal of
D̄ (eq. (9)). On top, ``rho_network`` is the exact spectral radius of the delayed closed
loop's error dynamics on this network, for any N and any delays: parent-first they are block
lower-triangular, so their spectrum is the union of the distinct local loops M(model, c_i)
(:func:`delaysync.analysis.cascade.rho_network`). It replaces the dense delay-free matrix of
delaysync 0.1 (formed for N ≤ 200 only, and off by ~1e-4 on paper-ex1-case3: repeated local
loops along the tree form Jordan chains whose eigenvalues a dense solver perturbs like ε^(1/d)).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from .._display import fmt, html_table, one_line
from .._validate import models_keyword, require_protocol, require_type
from ..closedloop import coefficients, make_groups
from ..network import Tree
from .cascade import CascadeCertificate, rho_network

__all__ = ["Certificate", "certify", "failed_conditions", "DENSE_LIMIT"]

DENSE_LIMIT = 200  #: deprecated: the dense delay-free closed loop is no longer formed (``rho_network`` is exact)


@dataclass(frozen=True)
class Certificate:
    """Every number of the certificate; :meth:`to_dict` gives the JSON of ``check --json``.

    For backward compatibility (``certify`` returned a dict up to 0.1) it can also be read like
    that dict: ``cert["conditions_met"]``, ``"rho_A_minus_HC" in cert``, ``cert.get(...)``.

    Attributes
    ----------
    design : DesignCertificate
        ρ(A), ρ(A − BK), ρ(A − HC) and Protocol 3's per-model checks: the design's part.
    max_dbar_ii : float
        max_i |d̄_ii| = max_i (1 − c_i) over the agents of this network.
    max_dbar_ii_times_rho_A : float
        max_i |d̄_ii| · ρ(A) (ρ(Ǎ_r) for Protocol 3); < 1 on every tree, since
        d̄_ii = 2/(2 + a_ij) < 1 and ρ(A) ≤ 1.
    cascade : CascadeCertificate
        ``rho_network``, the exact spectral radius of the delayed error dynamics on this network
        for any delays, and the number of distinct local loops it took.
    conditions_met : bool
        Every condition below 1 (and every pre-compensator matching its target).
    network : dict
        :meth:`Tree.summary` of the network.

    See Also
    --------
    certify : makes it.

    Examples
    --------
    >>> import delaysync as ds
    >>> sc = ds.load_scenario("paper-ex1-case1")
    >>> cert = ds.certify(sc.tree, sc.design())
    >>> cert.conditions_met, round(cert.rho_network, 4)
    (True, 0.6667)
    """

    design: object  #: the DesignCertificate of the protocol
    max_dbar_ii: float
    max_dbar_ii_times_rho_A: float
    cascade: CascadeCertificate  #: ρ_network and the distinct local loops
    conditions_met: bool
    network: dict

    @property
    def rho_network(self) -> float:
        return self.cascade.rho_network

    @property
    def distinct_local_loops(self) -> int:
        return self.cascade.distinct_local_loops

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

    def _facts(self) -> list[tuple[str, object]]:
        net = self.network
        return [
            ("conditions met", self.conditions_met),
            ("ρ_network", self.rho_network),
            ("ρ(A)", self.rho_A),
            ("ρ(A − BK)", self.rho_A_minus_BK),
            ("ρ(A − HC)", self.rho_A_minus_HC),
            ("max |d̄_ii|·ρ(A)", self.max_dbar_ii_times_rho_A),
            ("distinct local loops", self.distinct_local_loops),
            ("agents", net.get("agents")),
            ("depth", net.get("depth")),
            ("max path delay", net.get("max_path_delay")),
        ]

    def __repr__(self) -> str:
        net = self.network
        return one_line(
            "Certificate",
            "conditions met" if self.conditions_met else "FAILED",
            f"ρ_network {fmt(self.rho_network)}",
            f"ρ(A − BK) {fmt(self.rho_A_minus_BK)}",
            None if self.rho_A_minus_HC is None else f"ρ(A − HC) {fmt(self.rho_A_minus_HC)}",
            f"{net.get('agents')} agents, depth {net.get('depth')}",
        )

    def _repr_html_(self) -> str:
        title = "Certificate: " + ("all conditions of the theorem are met" if self.conditions_met else "FAILED")
        return html_table(title, [(k, v) for k, v in self._facts() if v is not None])

    def to_dict(self) -> dict:
        out = self.design.to_dict()
        out.update(
            max_dbar_ii=self.max_dbar_ii,
            max_dbar_ii_times_rho_A=self.max_dbar_ii_times_rho_A,
            rho_network=self.rho_network,
            distinct_local_loops=self.distinct_local_loops,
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
        """``to_dict().get(key, default)``, as on the dict of delaysync 0.1.

        Parameters
        ----------
        key : str
            A key of :meth:`to_dict`.
        default : object
            Returned when the key is absent (``rho_A_minus_HC`` for Protocol 1).

        Returns
        -------
        object
        """
        return self.to_dict().get(key, default)

    def keys(self):
        return self.to_dict().keys()


def failed_conditions(design, max_dbar_rho: float, rho_net: float) -> list[str]:
    """The certificate's conditions that fail, in words (empty when the theorem's conditions hold).

    Parameters
    ----------
    design : DesignCertificate
    max_dbar_rho : float
        max_i |d̄_ii| · ρ(A).
    rho_net : float
        ρ_network.

    Returns
    -------
    list of str
        E.g. ``["rho_network = 1.05 >= 1"]``; NaN counts as failed.
    """
    # a generic protocol (kind = "generic") has no K, H: its certificate is rho_network alone
    checks = [
        ("rho(A - BK)", design.rho_A_minus_BK, 1.0),
        ("rho(A - HC)", design.rho_A_minus_HC, 1.0),
        ("max_i |dbar_ii| rho(A)", max_dbar_rho, 1.0),
        ("rho_network", rho_net, 1.0),
    ]
    for m in design.models or ():
        checks.append((f"model {m.model}: max |G - G_target|", m.tf_deviation, 1e-6))
        checks.append((f"model {m.model}: hidden modes' spectral radius", m.hidden_spectral_radius, 1.0))
    return [
        f"{name} = {value:.6g} >= {limit:g}" for name, value, limit in checks if value is not None and not value < limit
    ]


def _conditions_met(design, max_dbar_rho: float, rho_net: float) -> bool:
    return not failed_conditions(design, max_dbar_rho, rho_net)


def certify(tree, protocol, models=None, dense_limit: int | None = None, *, agents=None) -> Certificate:
    """The certificate of a designed protocol on a network.

    Parameters
    ----------
    tree : Tree
    protocol : HomogeneousProtocol or HeterogeneousProtocol
    models : optional
        Heterogeneous: the agents' models, as for :func:`delaysync.simulate` (``agents=``, the
        name until 0.3, still works with a DeprecationWarning; removed in 0.4).
    dense_limit : None
        Deprecated and ignored (0.1 formed the dense delay-free closed loop up to this N;
        ``rho_network`` is exact for every N).

    Returns
    -------
    Certificate
        ``to_dict()`` is the certificate that ``delaysync check --json`` prints.

    Raises
    ------
    ModelError
        If ``models`` does not give every agent a model of the design.

    Notes
    -----
    The theorems' conditions are graph- and delay-free: A − BK and A − HC Schur and
    max_i d̄_ii ρ(A) < 1. ``rho_network`` checks the whole delayed error cascade of this
    network: parent-first it is block lower-triangular, so its spectral radius is the largest
    over the distinct local loops (:func:`delaysync.local_loop` with c = c_i), independent of
    the delays (:ref:`theory-certificate`).

    Examples
    --------
    The paper's Example 1, case III (ten agents):

    >>> import delaysync as ds
    >>> sc = ds.load_scenario("paper-ex1-case3")
    >>> cert = ds.certify(sc.tree, sc.design())
    >>> cert.conditions_met, round(cert.rho_network, 4), cert.distinct_local_loops
    (True, 0.6667, 2)
    >>> round(cert.rho_A_minus_BK, 4), round(cert.rho_A_minus_HC, 4)
    (0.3002, 0.5)
    """
    if dense_limit is not None:
        warnings.warn(
            "certify(dense_limit=...) is deprecated and ignored (removed in 0.4): rho_network is exact for any N",
            DeprecationWarning,
            stacklevel=2,
        )
    models = models_keyword("certify", models, agents)
    require_type(tree, Tree, "certify: tree")
    require_protocol(protocol, "certify: protocol")
    design = protocol.design_certificate()
    dii = np.abs(1.0 - coefficients(tree))
    max_dii = float(np.max(dii))
    cascade = rho_network(tree, make_groups(tree, protocol, models))
    max_dbar_rho = float(np.max(dii) * design.rho_A)
    ok = _conditions_met(design, max_dbar_rho, cascade.rho_network)
    return Certificate(design, max_dii, max_dbar_rho, cascade, ok, tree.summary())
