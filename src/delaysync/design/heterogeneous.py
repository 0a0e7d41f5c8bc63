"""Protocol 3: heterogeneous introspective agents (paper Steps 1–4), from models and exosystem alone.

Step 1 (:mod:`.target`) remodels the exosystem into a target (Ǎ_r, B̌_r, Č_r) of uniform rank
n_q; Step 2 (:mod:`.precompensator`) designs one pre-compensator per distinct agent model so the
compensated agent behaves as the target (up to a decaying ρ_i); Steps 3–4 put Protocol 2's
collaborative part on top, on the target model (paper eqs. (46) and (47)). Inputs: the
agent models and the exosystem only — never the network.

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

import warnings
from dataclasses import dataclass, field

import numpy as np

from ..errors import DesignError, ModelError
from ..models import Agent, Exosystem
from .base import DesignCertificate, DesignedProtocol, GenericController
from .gains import gain_H, gain_K, gains_method
from .precompensator import design_precompensator, max_infinite_zero_order, verify_precompensator
from .target import Target, remodel_exosystem, target_from_matrices

__all__ = ["HeterogeneousProtocol", "ModelCheck", "design_heterogeneous", "heterogeneous_controller"]


def heterogeneous_controller(pre, target, K: np.ndarray, H: np.ndarray) -> GenericController:
    """Step 4 (paper eq. (47)): pre-compensator and Protocol 2 on the target, in generic form.

    x_c = (ξ, x̂, χ) with ξ the pre-compensator state; the shared variable is χ. With v = −Kχ,
    ξ⁺ = A_h ξ + B_h z − E_h K χ, x̂⁺ = (Ǎ_r − HČ_r)x̂ − B̌_r K ζ̂ + H ζ̄, χ⁺ = Ǎ_r x̂ + (Ǎ_r − B̌_r K)χ − Ǎ_r ζ̂
    and u = C_h ξ − D_h K χ.

    Parameters
    ----------
    pre : Precompensator
        Step 2's pre-compensator (43) of the agent's model.
    target : Target
        Step 1's target model (42).
    K, H : ndarray
        Ǎ_r − B̌_r K and Ǎ_r − H Č_r Schur.

    Returns
    -------
    GenericController
    """
    Ar, Br, Cr = target.A, target.B, target.C
    nh = pre.A_h.shape[0]
    nt = Ar.shape[0]
    p = Cr.shape[0]
    q = pre.B_h.shape[1]
    m = pre.C_h.shape[0]
    Z = np.zeros
    Ac = np.block(
        [
            [pre.A_h, Z((nh, nt)), -pre.E_h @ K],
            [Z((nt, nh)), Ar - H @ Cr, Z((nt, nt))],
            [Z((nt, nh)), Ar, Ar - Br @ K],
        ]
    )
    B1 = np.vstack([Z((nh, p)), H, Z((nt, p))])
    B2 = np.vstack([Z((nh, nt)), -Br @ K, -Ar])
    Bz = np.vstack([pre.B_h, Z((2 * nt, q))])
    Fc = np.hstack([pre.C_h, Z((m, nt)), -pre.D_h @ K])
    Hc = np.hstack([Z((nt, nh)), Z((nt, nt)), np.eye(nt)])
    return GenericController(Ac, B1, B2, Bz, Fc, Hc)


@dataclass(frozen=True)
class ModelCheck:
    """Step 2 verified for one model (eqs. (43)–(45)).

    Attributes
    ----------
    model : str
        The model's name.
    tf_deviation : float
        max |G_compensated − G_target| at random points of the complex plane: the compensated
        agent's transfer matrix from v to y against Č_r (zI − Ǎ_r)⁻¹ B̌_r (about 1e-12 when
        the model matching holds).
    hidden_spectral_radius : float
        ρ_i, the spectral radius of the modes hidden from v → y (A_{i,s} of eq. (45)); must be < 1.
    """

    model: str
    tf_deviation: float
    hidden_spectral_radius: float

    def to_dict(self) -> dict:
        """The check under the JSON keys of ``check --json``'s ``models`` entries.

        Returns
        -------
        dict
        """
        return {
            "model": self.model,
            "tf_deviation": self.tf_deviation,
            "hidden_spectral_radius": self.hidden_spectral_radius,
        }


@dataclass(frozen=True, repr=False)
class HeterogeneousProtocol(DesignedProtocol):
    """A designed Protocol 3: target model, gains K and H, one pre-compensator per model.

    Attributes
    ----------
    target : Target
        The remodelled exosystem (Ǎ_r, B̌_r, Č_r) of uniform rank n_q (Step 1, eq. (42)).
    K, H : ndarray
        Gains on the target model: Ǎ_r − B̌_r K and Ǎ_r − H Č_r Schur (Step 3).
    models : tuple of Agent
        The distinct agent models of the design.
    precompensators : tuple of Precompensator
        One per model (Step 2, eq. (43)).
    controllers_ : tuple of GenericController
        One per model: pre-compensator and collaborative protocol, eq. (47), in the generic form.
    method : str
        How the gains were obtained.
    info : dict
        Per gain, how it was obtained.
    kind : str
        ``"heterogeneous"``.

    See Also
    --------
    design_heterogeneous : makes it.

    Examples
    --------
    >>> import delaysync as ds
    >>> protocol = ds.load_scenario("paper-ex2-case1").design()
    >>> protocol.kind, len(protocol.models), protocol.heterogeneous
    ('heterogeneous', 3, True)
    """

    target: Target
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
        """True."""
        return True

    def controllers(self) -> list[tuple[Agent, GenericController]]:
        """Every model with its controller in the generic form (13).

        Returns
        -------
        list of (Agent, GenericController)
        """
        return list(zip(self.models, self.controllers_))

    def check_models(self) -> tuple[ModelCheck, ...]:
        """Step 2's claim checked for every model: it behaves as the target, up to decaying modes.

        Returns
        -------
        tuple of ModelCheck
            Per model, the transfer-matrix deviation from the target and ρ_i of its hidden modes.

        Examples
        --------
        The paper's Example 2, four agent models:

        >>> import delaysync as ds
        >>> from delaysync.examples import example2_exosystem, example2_models
        >>> protocol = ds.design_heterogeneous(example2_models(), example2_exosystem())
        >>> for c in protocol.check_models():
        ...     print(c.model, c.tf_deviation < 1e-9, c.hidden_spectral_radius < 1)
        type-a True True
        type-b True True
        type-c True True
        type-d True True
        """
        out = []
        for a, pre in zip(self.models, self.precompensators):
            v = verify_precompensator(a, self.target, pre)
            out.append(ModelCheck(a.name, float(v["tf_deviation"]), float(v["hidden_spectral_radius"])))
        return tuple(out)

    def verify(self) -> list[dict]:
        """Deprecated: :meth:`check_models` as a list of dicts."""
        warnings.warn(
            "HeterogeneousProtocol.verify() is deprecated and removed in 0.4; use check_models()",
            DeprecationWarning,
            stacklevel=2,
        )
        return [m.to_dict() for m in self.check_models()]

    def design_certificate(self) -> DesignCertificate:
        """ρ(Ǎ_r), ρ(Ǎ_r − B̌_r K), ρ(Ǎ_r − H Č_r) and the per-model checks of Step 2.

        Returns
        -------
        DesignCertificate
        """
        t = self.target
        return DesignCertificate.of(t.A, t.B, t.C, self.K, self.H, self.check_models())

    def _model_dict(self, a: Agent, pre, ctrl: GenericController) -> dict:
        return {
            "model": a.name,
            "precompensator": {k: np.asarray(getattr(pre, k)).tolist() for k in ("A_h", "B_h", "C_h", "D_h", "E_h")},
            "infinite_zero_orders": list(map(int, pre.orders)),
            "invariant_zeros": [[float(np.real(z)), float(np.imag(z))] for z in np.asarray(pre.zeros)],
            "generic": ctrl.to_dict(),
        }

    def to_dict(self) -> dict:
        """What ``delaysync design --json`` prints for Protocol 3.

        Returns
        -------
        dict
            Keys ``kind``, ``method``, ``gains``, ``target``, ``K``, ``H``, ``models`` (per model
            its pre-compensator, infinite-zero orders, invariant zeros and generic form) and
            ``certificate``.
        """
        t = self.target
        return {
            "kind": self.kind,
            "method": self.method,
            "gains": self.gains,
            "target": {"A": t.A.tolist(), "B": t.B.tolist(), "C": t.C.tolist(), "n_q": int(t.n_q)},
            "K": self.K.tolist(),
            "H": self.H.tolist(),
            "models": [self._model_dict(*m) for m in zip(self.models, self.precompensators, self.controllers_)],
            "certificate": self.certificate(),
        }


def _distinct_models(models, exosystem: Exosystem) -> list[Agent]:
    """The distinct models, in order of first appearance, each with as many outputs as y_r (R1)."""
    uniq: list[Agent] = []
    for a in models:
        if not isinstance(a, Agent):
            raise DesignError(f"design_heterogeneous() takes Agent models and an Exosystem; got {type(a).__name__}")
        if not any(a.same_model(b) for b in uniq):
            uniq.append(a)
    if not uniq:
        raise ModelError("models: at least one agent model is needed")
    for a in uniq:
        if a.p != exosystem.p:
            raise ModelError(f"{a.name}.C has {a.p} outputs; the exosystem has {exosystem.p} (requirement R1)")
    return uniq


def _target(uniq: list[Agent], exosystem: Exosystem, target, n_q: int | None):
    """Step 1: the given target (checked) or the exosystem remodelled to uniform rank n_q (42)."""
    if target is None:
        return remodel_exosystem(exosystem, n_ag=max_infinite_zero_order(uniq), n_q=n_q)
    exosystem.check_heterogeneous()  # (remodel_exosystem checks it itself)
    tgt = target_from_matrices(target["A"], target["B"], target["C"], exosystem)
    if n_q is not None and n_q != tgt.n_q:
        raise DesignError(f"protocol.n_q = {n_q} but the given target has uniform rank {tgt.n_q}")
    return tgt


def design_heterogeneous(
    models,
    exosystem: Exosystem,
    *,
    K=None,
    H=None,
    n_q: int | None = None,
    target=None,
    method: str = "dare",
    Q=None,
    R=None,
    Q_H=None,
    R_H=None,
    poles_K=None,
    poles_H=None,
) -> HeterogeneousProtocol:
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
    method : {"dare", "place"}
        How missing gains are computed.
    Q, R, Q_H, R_H : array_like, optional
        Riccati weights for K and for H.
    poles_K, poles_H : array_like, optional
        Eigenvalues of Ǎ_r − B̌_r K and Ǎ_r − H Č_r for ``method="place"``.

    Returns
    -------
    HeterogeneousProtocol

    Raises
    ------
    ModelError
        If a model or the exosystem violates Assumptions 2–3: wrong number of outputs, not
        right-invertible, (C^m, A) not detectable, exosystem not observable or with a mode
        outside the unit disc.
    DesignError
        If a model has an invariant zero on or outside the unit circle (not minimum phase: its
        pre-compensator would have to cancel it), ``n_q`` is too small, a given target or gain
        is invalid, or a model is not an :class:`Agent`.

    Notes
    -----
    Steps 1–4 of the paper: remodel the exosystem into a target of uniform rank n_q (42), one
    pre-compensator (43) per model making it behave as the target (44)–(45), then Protocol 2's
    collaborative part on the target (46), combined per model into the generic form (47).
    Nothing here depends on the network, N or the delays.

    Examples
    --------
    A zero outside the unit circle cannot be compensated:

    >>> import delaysync as ds
    >>> A_r = [[0, 1, 0], [0, 0, 1], [1, -1, 1]]  # the paper's Example 2
    >>> exo = ds.Exosystem(A_r, [[1, 0, 0]], x0=[0.3, 0.1, 0.1])
    >>> agent = ds.Agent([[0, 1], [0, 0]], [[0], [1]], [[-2, 1]], name="zero-at-2")
    >>> ds.design_heterogeneous([agent], exo)
    Traceback (most recent call last):
    ...
    delaysync.errors.DesignError: zero-at-2: requirement R4 failed: the agent is not minimum phase, ...
    """
    uniq = _distinct_models(models, exosystem)
    tgt = _target(uniq, exosystem, target, n_q)
    K, how = gain_K(tgt.A, tgt.B, K, method, poles_K, Q, R, "Ǎ_r − B̌_r K")
    H, how_H = gain_H(tgt.A, tgt.C, H, method, poles_H, Q_H, R_H, "Ǎ_r − H Č_r")
    pres = tuple(design_precompensator(a, tgt) for a in uniq)
    ctrls = tuple(heterogeneous_controller(pre, tgt, K, H) for pre in pres)
    return HeterogeneousProtocol(
        target=tgt,
        K=K,
        H=H,
        models=tuple(uniq),
        precompensators=pres,
        controllers_=ctrls,
        method=gains_method(how, how_H),
        info={"gains": {"K": how, "H": how_H}},
    )
