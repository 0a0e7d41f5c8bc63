"""Protocol 3: heterogeneous introspective agents (paper Steps 1–4).

Step 1 remodels the exosystem into a target (Ǎ_r, B̌_r, Č_r) of uniform rank n_q; Step 2
designs one pre-compensator per distinct agent model so the compensated agent behaves as the
target (up to a decaying ρ_i); Steps 3–4 put Protocol 2's collaborative part on top, on the
target model. Inputs: the agent models and the exosystem only — never the network.

=================  ==============================  ========================================
paper              meaning                         code
=================  ==============================  ========================================
Ǎ_r, B̌_r, Č_r      target model                    ``HeterogeneousProtocol.target.A/B/C``
n_q                uniform rank of the target      ``target.n_q``
A_{i,h} … E_{i,h}  pre-compensator of agent i      ``HeterogeneousProtocol.precompensators``
ξ_i                pre-compensator state           first block of x_c
x̂_i, χ_i           collaborative-protocol states   second and third blocks of x_c
=================  ==============================  ========================================
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np

from .design import GenericController, gain_H, gain_K, gains_method
from .errors import DesignError, ModelError
from .models import Agent, Exosystem, as_matrix, spectral_radius


def heterogeneous_controller(pre, target, K: np.ndarray, H: np.ndarray) -> GenericController:
    """Step 4: the combined protocol in generic form, x_c = (ξ, x̂, χ), shared variable χ."""
    Ar, Br, Cr = target.A, target.B, target.C
    nh = pre.A_h.shape[0]
    nt = Ar.shape[0]
    p = Cr.shape[0]
    q = pre.B_h.shape[1]
    m = pre.C_h.shape[0]
    Z = np.zeros
    Ac = np.block([
        [pre.A_h, Z((nh, nt)), -pre.E_h @ K],
        [Z((nt, nh)), Ar - H @ Cr, Z((nt, nt))],
        [Z((nt, nh)), Ar, Ar - Br @ K],
    ])
    B1 = np.vstack([Z((nh, p)), H, Z((nt, p))])
    B2 = np.vstack([Z((nh, nt)), -Br @ K, -Ar])
    Bz = np.vstack([pre.B_h, Z((2 * nt, q))])
    Fc = np.hstack([pre.C_h, Z((m, nt)), -pre.D_h @ K])
    Hc = np.hstack([Z((nt, nh)), Z((nt, nt)), np.eye(nt)])
    return GenericController(Ac, B1, B2, Bz, Fc, Hc)


@dataclass(frozen=True)
class HeterogeneousProtocol:
    """A designed Protocol 3: target model, gains K and H, one pre-compensator per model."""

    target: object
    K: np.ndarray
    H: np.ndarray
    models: tuple
    precompensators: tuple
    controllers_: tuple
    method: str = "dare"
    info: dict = field(default_factory=dict)
    kind: str = "heterogeneous"

    @property
    def heterogeneous(self) -> bool:
        return True

    def controllers(self) -> list[tuple[Agent, GenericController]]:
        return list(zip(self.models, self.controllers_))

    def controller_for(self, agent: Agent) -> GenericController:
        for a, c in zip(self.models, self.controllers_):
            if a.same_model(agent):
                return c
        raise ModelError(f"{agent.name}: this model was not part of the design (design with every model)")

    def verify(self) -> list[dict]:
        """Per model: transfer-function deviation from the target and hidden-mode spectral radius."""
        from .heterogeneous import verify_precompensator

        out = []
        for a, pre in zip(self.models, self.precompensators):
            v = verify_precompensator(a, self.target, pre)
            out.append({"model": a.name, "tf_deviation": float(v["tf_deviation"]),
                        "hidden_spectral_radius": float(v["hidden_spectral_radius"])})
        return out

    def certificate(self) -> dict:
        t = self.target
        return {
            "rho_A": spectral_radius(t.A),
            "rho_A_minus_BK": spectral_radius(t.A - t.B @ self.K),
            "rho_A_minus_HC": spectral_radius(t.A - self.H @ t.C),
            "models": self.verify(),
        }

    def to_dict(self) -> dict:
        t = self.target
        models = []
        for a, pre, ctrl in zip(self.models, self.precompensators, self.controllers_):
            models.append({
                "model": a.name,
                "precompensator": {k: np.asarray(getattr(pre, k)).tolist()
                                   for k in ("A_h", "B_h", "C_h", "D_h", "E_h")},
                "infinite_zero_orders": list(map(int, pre.orders)),
                "invariant_zeros": [[float(np.real(z)), float(np.imag(z))] for z in np.asarray(pre.zeros)],
                "generic": ctrl.to_dict(),
            })
        return {
            "kind": self.kind,
            "method": self.method,
            "gains": self.info.get("gains", {}),
            "target": {"A": t.A.tolist(), "B": t.B.tolist(), "C": t.C.tolist(), "n_q": int(t.n_q)},
            "K": self.K.tolist(),
            "H": self.H.tolist(),
            "models": models,
            "certificate": self.certificate(),
        }

    def to_json(self, **kw) -> str:
        return json.dumps(self.to_dict(), **kw)


def target_from_matrices(A, B, C, exosystem: Exosystem):
    """Accept a user-given target (Ǎ_r, B̌_r, Č_r): uniform rank, and it must generate y_r."""
    from .heterogeneous import Target

    A = as_matrix(A, "protocol.target.A")
    nt = A.shape[0]
    if A.shape[1] != nt:
        raise DesignError(f"matrix protocol.target.A must be square; got shape {A.shape}")
    B = as_matrix(B, "protocol.target.B", rows=nt)
    C = as_matrix(C, "protocol.target.C", cols=nt)
    p = C.shape[0]
    if p != exosystem.p:
        raise DesignError(f"protocol.target.C has {p} outputs; the exosystem has {exosystem.p}")
    if B.shape[1] != p:
        raise DesignError(f"protocol.target.B must have {p} columns (square target)")
    M = B.copy()
    n_q = None
    for t in range(nt):
        CM = C @ M
        if np.linalg.norm(CM) > 1e-12 * max(1.0, np.linalg.norm(C) * np.linalg.norm(M)):
            if np.linalg.matrix_rank(CM) < p:
                raise DesignError("protocol.target is not of uniform rank: the first non-zero Markov parameter "
                                  "C A^t B is singular")
            n_q = t + 1
            break
        M = A @ M
    if n_q is None or nt != p * n_q:
        raise DesignError("protocol.target must be invertible of uniform rank n_q with p·n_q states")
    # Π with Ǎ Π = Π A_r and Č Π = C_r: then x̌_r(0) = Π x_r(0) reproduces y_r
    Ar, Cr = exosystem.A, exosystem.C
    r = Ar.shape[0]
    lhs = np.vstack([np.kron(np.eye(r), A) - np.kron(Ar.T, np.eye(nt)), np.kron(np.eye(r), C)])
    rhs = np.concatenate([np.zeros(nt * r), Cr.reshape(-1, order="F")])
    sol, *_ = np.linalg.lstsq(lhs, rhs, rcond=None)
    if np.linalg.norm(lhs @ sol - rhs) > 1e-8 * max(1.0, np.linalg.norm(rhs)):
        raise DesignError("protocol.target does not generate the exosystem's output (no Π with ǍΠ = ΠA_r, ČΠ = C_r)")
    Pi = sol.reshape(nt, r, order="F")
    from .structure import observability_indices

    return Target(A=A, B=B, C=C, n_q=n_q, Pi=Pi, x0=Pi @ exosystem.x0,
                  observability_indices=tuple(observability_indices(Cr, Ar)), cond_Pi=float(np.linalg.cond(Pi)))


def design_heterogeneous(models, exosystem: Exosystem, *, K=None, H=None, n_q: int | None = None, target=None,
                         method: str = "dare", Q=None, R=None, Q_H=None, R_H=None, poles_K=None,
                         poles_H=None) -> HeterogeneousProtocol:
    """Design Protocol 3 from the agent models and the exosystem alone.

    Parameters
    ----------
    models : sequence of Agent
        The distinct agent models (C^m in ``Agent.Cm``); agents sharing a model share a design.
    exosystem : Exosystem
        (A_r, C_r): observable, eigenvalues in the closed unit disc.
    K, H : array_like, optional
        Gains on the target model (Ǎ_r − B̌_r K and Ǎ_r − H Č_r Schur); designed by DARE if omitted.
    n_q : int, optional
        Uniform rank of the target; default max(largest infinite-zero order, observability indices).
    target : mapping with A, B, C, optional
        A given target (Ǎ_r, B̌_r, Č_r), e.g. the paper's; checked, not remodelled.
    """
    from .heterogeneous import design_precompensator, max_infinite_zero_order, remodel_exosystem

    uniq: list[Agent] = []
    for a in models:
        if not isinstance(a, Agent):
            raise TypeError("design_heterogeneous() takes Agent models and an Exosystem only")
        if not any(a.same_model(b) for b in uniq):
            uniq.append(a)
    if not uniq:
        raise ModelError("models: at least one agent model is needed")
    for a in uniq:
        if a.p != exosystem.p:
            raise ModelError(f"{a.name}.C has {a.p} outputs; the exosystem has {exosystem.p} (requirement R1)")
    if target is not None:
        exosystem.check_heterogeneous()  # (remodel_exosystem checks it itself)
        tgt = target_from_matrices(target["A"], target["B"], target["C"], exosystem)
        if n_q is not None and n_q != tgt.n_q:
            raise DesignError(f"protocol.n_q = {n_q} but the given target has uniform rank {tgt.n_q}")
    else:
        n_ag = max_infinite_zero_order(uniq)
        tgt = remodel_exosystem(exosystem, n_ag=n_ag, n_q=n_q)
    K, how = gain_K(tgt.A, tgt.B, K, method, poles_K, Q, R, "Ǎ_r − B̌_r K")
    H, how_H = gain_H(tgt.A, tgt.C, H, method, poles_H, Q_H, R_H, "Ǎ_r − H Č_r")
    pres = tuple(design_precompensator(a, tgt) for a in uniq)
    ctrls = tuple(heterogeneous_controller(pre, tgt, K, H) for pre in pres)
    return HeterogeneousProtocol(target=tgt, K=K, H=H, models=tuple(uniq), precompensators=pres,
                                 controllers_=ctrls, method=gains_method(how, how_H),
                                 info={"gains": {"K": how, "H": how_H}})
