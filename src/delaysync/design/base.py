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

from .._display import fmt, html_table, one_line
from ..errors import ModelError
from ..models import Agent, signal_names, spectral_radius

__all__ = ["GenericController", "DesignedProtocol", "DesignCertificate"]


@dataclass(frozen=True)
class GenericController:
    """A linear protocol in the generic form (13) of the paper, (A_c, B_1, B_2, B_z, F_c, H_c).

    x_c(k+1) = A_c x_c(k) + B_1 ζ̄(k) + B_2 ζ̂(k) + B_z z(k), u = F_c x_c, ξ = H_c x_c; the paper
    writes B_c1, B_c2 for B_1, B_2. Protocols 1–3 (eqs. (14), (28), (47)) are all of this form.

    Attributes
    ----------
    Ac : ndarray, shape (n_c, n_c)
    B1 : ndarray, shape (n_c, p)
        Input matrix of ζ̄, the output-channel information (8).
    B2 : ndarray, shape (n_c, n_ξ)
        Input matrix of ζ̂, the protocol-channel information (10).
    Bz : ndarray, shape (n_c, q)
        Input matrix of the local measurement z = C^m x (zero for Protocols 1 and 2).
    Fc : ndarray, shape (m, n_c)
        u = F_c x_c.
    Hc : ndarray, shape (n_ξ, n_c)
        ξ = H_c x_c, the variable shared on the protocol channel.

    Examples
    --------
    Protocol 2 for the paper's Example 1: x_c = (x̂, χ), six states, and ξ = χ of dimension 3.

    >>> import delaysync as ds
    >>> from delaysync.examples import EX1_H, EX1_K, example1_agent
    >>> ctrl = ds.design(example1_agent(), K=EX1_K, H=EX1_H).controller
    >>> ctrl.nc, ctrl.n_shared
    (6, 3)
    """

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
        """The matrices as nested lists (the ``generic`` entry of ``design --json``).

        Returns
        -------
        dict
            Keys ``Ac``, ``B1``, ``B2``, ``Bz``, ``Fc``, ``Hc``.
        """
        return {k: getattr(self, k).tolist() for k in ("Ac", "B1", "B2", "Bz", "Fc", "Hc")}

    def to_statespace(self, dt: float | bool = True, name: str = "protocol"):
        """The protocol as a python-control ``StateSpace`` with inputs (ζ̄, ζ̂, z) and outputs (u, ξ).

        The signals are named ``zeta_bar[i]``, ``zeta_hat[i]``, ``z[i]`` (inputs), ``u[i]``, ``xi[i]``
        (outputs) and ``x_c[i]`` (states), so that ``control.interconnect`` connects the protocol
        to :meth:`delaysync.Agent.to_statespace` (outputs ``y[i]``, ``z[i]``, input ``u[i]``) by name.

        Parameters
        ----------
        dt : float or True
            Sampling period; True (the default) is a discrete-time system with an unspecified
            period, as in the paper.
        name : str
            The system's name in python-control.

        Returns
        -------
        control.StateSpace
            (A_c, [B_1 B_2 B_z], [F_c; H_c], 0).

        Raises
        ------
        ImportError
            Without the optional ``control`` package (``pip install 'delaysync[control]'``).
        """
        try:
            import control
        except ImportError:  # pragma: no cover - depends on the environment
            raise ImportError("to_statespace needs python-control: pip install 'delaysync[control]'") from None
        Bc = np.hstack([self.B1, self.B2, self.Bz])
        Cc = np.vstack([self.Fc, self.Hc])
        names = {
            "inputs": signal_names("zeta_bar", self.B1.shape[1])
            + signal_names("zeta_hat", self.B2.shape[1])
            + signal_names("z", self.Bz.shape[1]),
            "outputs": signal_names("u", self.Fc.shape[0]) + signal_names("xi", self.Hc.shape[0]),
            "states": signal_names("x_c", self.nc),
        }
        return control.ss(self.Ac, Bc, Cc, np.zeros((Cc.shape[0], Bc.shape[1])), dt, name=name, **names)


@dataclass(frozen=True)
class DesignCertificate:
    """The graph- and delay-free part of the theorem's conditions, from the design alone.

    Attributes
    ----------
    rho_A : float
        ρ(A) (ρ(Ǎ_r) for Protocol 3).
    rho_A_minus_BK : float
        ρ(A − BK) (on the target model for Protocol 3); Theorems 1–3 need it < 1.
    rho_A_minus_HC : float or None
        ρ(A − HC); None for Protocol 1, which has no H.
    models : tuple of ModelCheck or None
        The per-model checks of Protocol 3's pre-compensators (Step 2, eqs. (43)–(45)).
    """

    rho_A: float
    rho_A_minus_BK: float
    rho_A_minus_HC: float | None = None
    models: tuple | None = None

    @classmethod
    def of(cls, A, B, C, K, H, models=None) -> DesignCertificate:
        """The certificate of gains K, H on the model (A, B, C).

        Parameters
        ----------
        A, B, C : ndarray
            The agent (Protocols 1–2) or target (Protocol 3) model.
        K : ndarray
        H : ndarray or None
        models : tuple of ModelCheck, optional

        Returns
        -------
        DesignCertificate
        """
        return cls(
            spectral_radius(A), spectral_radius(A - B @ K), None if H is None else spectral_radius(A - H @ C), models
        )

    def to_dict(self) -> dict:
        """The numbers under the JSON keys of ``check --json`` (``rho_A_minus_HC`` only when there is an H).

        Returns
        -------
        dict
        """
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

    Examples
    --------
    >>> import delaysync as ds
    >>> from delaysync.examples import example1_agent
    >>> protocol = ds.design(example1_agent())
    >>> isinstance(protocol, ds.DesignedProtocol), sorted(protocol.to_dict())[:3]
    (True, ['H', 'K', 'certificate'])
    """

    kind: str
    K: np.ndarray
    H: np.ndarray | None
    method: str
    info: dict

    @property
    def heterogeneous(self) -> bool:
        """True for Protocol 3 (one controller per agent model)."""
        return False

    def controllers(self) -> list[tuple[Agent, GenericController]]:
        """Every model of the design with its protocol in the generic form (13).

        Returns
        -------
        list of (Agent, GenericController)
            One pair for identical agents (the agent may be None when the protocol was built
            from gains without a model), one per model for Protocol 3.
        """
        raise NotImplementedError

    def controller_for(self, agent: Agent) -> GenericController:
        """The generic form designed for ``agent``'s model.

        Parameters
        ----------
        agent : Agent
            Compared by its matrices (:meth:`Agent.same_model`), not by name.

        Returns
        -------
        GenericController

        Raises
        ------
        ModelError
            If the model was not part of the design.
        """
        for a, c in self.controllers():
            if a.same_model(agent):
                return c
        raise ModelError(f"{agent.name}: this model was not part of the design (design with every model)")

    def design_certificate(self) -> DesignCertificate:
        """ρ(A), ρ(A − BK), ρ(A − HC) (and Protocol 3's per-model checks), from the design alone.

        Returns
        -------
        DesignCertificate
        """
        raise NotImplementedError

    def certificate(self) -> dict:
        """The design certificate as a dict (the ``certificate`` entry of :meth:`to_dict`).

        Returns
        -------
        dict
            :meth:`DesignCertificate.to_dict` of :meth:`design_certificate`.
        """
        return self.design_certificate().to_dict()

    @property
    def gains(self) -> dict:
        """How each gain was obtained (``"dare"``, ``"place"`` or ``"given"``)."""
        return self.info.get("gains", {})

    def to_dict(self) -> dict:
        """Everything ``delaysync design --json`` prints: kind, method, gains, the generic form, certificate.

        Returns
        -------
        dict
        """
        raise NotImplementedError

    def _facts(self) -> list[tuple[str, object]]:
        """What the ``repr`` and the notebook table show: kind, models, gains and the design certificate."""
        pairs = self.controllers()
        cert = self.design_certificate()
        first = pairs[0][0]
        rows = [("kind", self.kind), ("gains", self.method), ("models", len(pairs))]
        if first is not None:
            what = "n, m, p" if len(pairs) == 1 else "n, m, p (first model)"
            rows.append((what, f"{first.n}, {first.m}, {first.p}"))
        rows += [
            ("controller order n_c", ", ".join(str(c.nc) for _, c in pairs)),
            ("ρ(A)", cert.rho_A),
            ("ρ(A − BK)", cert.rho_A_minus_BK),
            ("ρ(A − HC)", cert.rho_A_minus_HC),
        ]
        return rows

    def __repr__(self) -> str:
        pairs = self.controllers()
        a = pairs[0][0]
        size = "" if a is None else f" (n={a.n}, m={a.m}, p={a.p}{', first' if len(pairs) > 1 else ''})"
        cert = self.design_certificate()
        return one_line(
            type(self).__name__,
            self.kind,
            f"{len(pairs)} model{'s' if len(pairs) > 1 else ''}{size}",
            f"n_c {', '.join(str(c.nc) for _, c in pairs)}",
            f"gains {self.method}",
            f"ρ(A − BK) {fmt(cert.rho_A_minus_BK)}",
            None if cert.rho_A_minus_HC is None else f"ρ(A − HC) {fmt(cert.rho_A_minus_HC)}",
        )

    def _repr_html_(self) -> str:
        return html_table(f"{type(self).__name__} ({self.kind})", self._facts())

    def to_json(self, **kw) -> str:
        """:meth:`to_dict` as JSON text.

        Parameters
        ----------
        **kw
            Passed to :func:`json.dumps` (``indent=2``, ...).

        Returns
        -------
        str
        """
        return json.dumps(self.to_dict(), **kw)
