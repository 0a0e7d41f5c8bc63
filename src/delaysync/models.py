"""Agent and exosystem models, with validation.

=========================  =======================
paper                      code
=========================  =======================
(A, B, C)                  ``Agent.A``, ``Agent.B``, ``Agent.C``
C_i^m (local measurement)  ``Agent.Cm``
(A_r, C_r), x_r(0)         ``Exosystem.A``, ``Exosystem.C``, ``Exosystem.x0``
=========================  =======================
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ._validate import as_matrix, as_vector
from .errors import ModelError
from .linalg import MEAN_FACTOR, design_tolerance, eigenvalue_clusters, observability_indices

__all__ = [
    "Agent",
    "Exosystem",
    "as_matrix",
    "as_vector",
    "outside_unit_disc",
    "spectral_radius",
    "uncontrollable_unstable_modes",
    "unobservable_unstable_modes",
    "UNIT_TOL",
]

#: Eigenvalues with modulus above ``1 + UNIT_TOL`` count as outside the closed unit disc.
UNIT_TOL = 1e-9


def outside_unit_disc(A: np.ndarray, tol: float = UNIT_TOL) -> np.ndarray:
    """Eigenvalues of A outside the closed unit disc, judged by structure (Assumption 1: |λ| ≤ 1).

    The computed eigenvalues are grouped into the multiple eigenvalues they come from by
    :func:`~delaysync.linalg.eigenvalue_clusters` (a Jordan block at 1 computes as a ring
    1 ± 1.5e-8 that is not evidence of instability; two simple eigenvalues 1.00004 and 0.99996
    are not a ring). Each cluster stands for one eigenvalue, its mean, accurate to ~ε‖A‖, and is
    outside when that mean has modulus above 1 + max(tol, backward error). Returns the means of
    the clusters outside, one entry per eigenvalue (repeated for a multiple one), so a message
    can give their true moduli (1.000000002 for A = [[1.000000002]]).
    """
    A = np.asarray(A, float)
    scale = max(1.0, float(np.linalg.norm(A, 2))) if A.size else 1.0
    tol = max(float(tol), MEAN_FACTOR * np.finfo(float).eps * scale)
    out = []
    for members in eigenvalue_clusters(A):
        lam = complex(np.mean(members))
        if abs(lam) > 1 + tol:
            out.extend([lam] * members.size)
    return np.array(out, complex)


def spectral_radius(M: np.ndarray) -> float:
    """Largest modulus of the eigenvalues of a square matrix (0 for an empty one)."""
    if M.size == 0:
        return 0.0
    return float(np.max(np.abs(np.linalg.eigvals(M))))


def _unstable_modes_controllable(A: np.ndarray, B: np.ndarray, tol: float = 1e-9) -> list[complex]:
    """Eigenvalues with |λ| ≥ 1 that fail the PBH rank test rank[A − λI, B] = n."""
    n = A.shape[0]
    bad = []
    for lam in np.linalg.eigvals(A):
        if abs(lam) < 1 - 1e-9:
            continue
        M = np.hstack([A - lam * np.eye(n), B])
        s = np.linalg.svd(M, compute_uv=False)
        if s.size < n or s[n - 1] <= tol * max(1.0, s[0]):
            bad.append(complex(lam))
    return bad


def uncontrollable_unstable_modes(A, B) -> list[complex]:
    """Modes of A on or outside the unit circle that B cannot reach (empty ⇔ stabilizable)."""
    return _unstable_modes_controllable(np.asarray(A, float), np.asarray(B, float))


def unobservable_unstable_modes(A, C) -> list[complex]:
    """Modes of A on or outside the unit circle that C cannot see (empty ⇔ detectable)."""
    return _unstable_modes_controllable(np.asarray(A, float).T, np.asarray(C, float).T)


def _fmt_eigs(eigs, digits: int = 4) -> str:
    return ", ".join(f"{complex(e).real:.{digits}g}{complex(e).imag:+.{digits}g}j" for e in eigs)


def _outside_message(nm: str, out: np.ndarray) -> str:
    """The eigenvalues outside the disc with enough digits to tell them from 1 (1.000000002, not 1)."""
    rho = float(np.max(np.abs(out)))
    digits = max(6, min(17, 2 - int(np.floor(np.log10(max(rho - 1.0, 1e-17))))))
    uniq = list(dict.fromkeys(complex(e) for e in out))
    return (
        f"matrix {nm}.A has eigenvalues outside the closed unit disc ({_fmt_eigs(uniq, digits)}; "
        f"max |λ| = {rho:.{digits}g})"
    )


def _control():
    try:
        import control
    except ImportError:  # pragma: no cover - depends on the environment
        raise ImportError("this needs python-control: pip install 'delaysync[control]'") from None
    return control


def signal_names(prefix: str, n: int) -> list[str]:
    """Signal names ``prefix[0]``, ``prefix[1]``, … (python-control's own style)."""
    return [f"{prefix}[{i}]" for i in range(n)]


def _statespace_matrices(sys, name: str):
    """A, B, C, D of a discrete-time state-space object, refusing continuous time (dt = 0)."""
    try:
        A, B, C, D = (np.asarray(getattr(sys, k), dtype=float) for k in ("A", "B", "C", "D"))
    except (AttributeError, TypeError, ValueError):
        raise ModelError(f"{name}: expected a state-space system with A, B, C, D; got {type(sys).__name__}") from None
    dt = getattr(sys, "dt", True)
    if dt is not None and not isinstance(dt, bool) and float(dt) == 0.0 or dt is False:
        raise ModelError(f"{name}: a continuous-time system (dt = 0); discretize it first, e.g. control.c2d(sys, Ts)")
    return A, B, C, D


@dataclass(frozen=True, eq=False)
class Agent:
    """A discrete-time agent x(k+1) = A x + B u, y = C x, z = C^m x (eqs. (1), (37) and (38)).

    Parameters
    ----------
    A, B, C : array_like
        State, input and output matrices (n×n, n×m, p×n).
    Cm : array_like, optional
        Local measurement matrix C_i^m (q×n) of an introspective agent; default identity.
    name : str, optional
        Used in error messages (e.g. ``"agent"`` or ``"models[2]"``).

    Shapes and finiteness are checked on construction; the paper's assumptions are checked by
    :meth:`check_homogeneous` (Assumption 1) or by the heterogeneous design (Assumption 2).

    Raises
    ------
    ModelError
        For a matrix that is not a finite 2-D array of numbers, or shapes that do not fit
        (the message names the matrix).

    Examples
    --------
    The agent of the paper's Example 1:

    >>> import numpy as np
    >>> import delaysync as ds
    >>> s = np.sqrt(3) / 2
    >>> A = [[0.5, 1, 1], [0, s, -0.5], [0, 0.5, s]]
    >>> agent = ds.Agent(A, [[1], [1], [0]], [[1, 0, 1]])
    >>> agent.n, agent.m, agent.p, agent.full_state
    (3, 1, 1, False)
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    Cm: np.ndarray | None = None
    name: str = "agent"
    _key: bytes = field(init=False, repr=False)

    def __post_init__(self):
        nm = self.name
        A = as_matrix(self.A, f"{nm}.A")
        if A.shape[0] != A.shape[1]:
            raise ModelError(f"matrix {nm}.A must be square; got shape {A.shape}")
        n = A.shape[0]
        B = as_matrix(self.B, f"{nm}.B", rows=n)
        C = as_matrix(self.C, f"{nm}.C", cols=n)
        Cm = np.eye(n) if self.Cm is None else as_matrix(self.Cm, f"{nm}.Cm", cols=n)
        for attr, val in (("A", A), ("B", B), ("C", C), ("Cm", Cm)):
            val.setflags(write=False)
            object.__setattr__(self, attr, val)
        key = b"".join(np.ascontiguousarray(M).tobytes() + str(M.shape).encode() for M in (A, B, C, Cm))
        object.__setattr__(self, "_key", key)

    @property
    def n(self) -> int:
        """State dimension."""
        return self.A.shape[0]

    @property
    def m(self) -> int:
        """Input dimension."""
        return self.B.shape[1]

    @property
    def p(self) -> int:
        """Output dimension."""
        return self.C.shape[0]

    @property
    def q(self) -> int:
        """Local measurement dimension."""
        return self.Cm.shape[0]

    @property
    def full_state(self) -> bool:
        """True when C = I (full-state coupling)."""
        return self.p == self.n and np.array_equal(self.C, np.eye(self.n))

    def same_model(self, other: Agent) -> bool:
        """True when both agents have identical matrices (they then share one design).

        Parameters
        ----------
        other : Agent

        Returns
        -------
        bool
            The names are not compared.
        """
        return self._key == other._key

    def __hash__(self):
        return hash(self._key)

    def __eq__(self, other):
        return isinstance(other, Agent) and self._key == other._key

    def check_homogeneous(self) -> None:
        """Check the paper's Assumption 1, raising :class:`ModelError` naming the matrix.

        All eigenvalues of A in the closed unit disc; (A, B) stabilizable; (A, C) detectable.
        """
        nm = self.name
        out = outside_unit_disc(self.A)
        if out.size:
            raise ModelError(f"{_outside_message(nm, out)}, violating Assumption 1")
        bad = uncontrollable_unstable_modes(self.A, self.B)
        if bad:
            raise ModelError(
                f"({nm}.A, {nm}.B) is not stabilizable: mode(s) {_fmt_eigs(bad)} cannot be reached by {nm}.B"
            )
        bad = unobservable_unstable_modes(self.A, self.C)
        if bad:
            raise ModelError(f"({nm}.A, {nm}.C) is not detectable: mode(s) {_fmt_eigs(bad)} are not seen by {nm}.C")

    @classmethod
    def from_statespace(cls, sys, measured=None, name: str = "agent") -> Agent:
        """An agent from a discrete-time state-space model (python-control, scipy.signal, or anything
        with ``A``, ``B``, ``C``, ``D``).

        Parameters
        ----------
        sys : control.StateSpace or similar
            Discrete time (``dt`` True or > 0) and strictly proper (D = 0), as the paper's agents.
        measured : None, array_like or sequence of int
            The local measurement z = C^m x of an introspective agent: None (default) for C^m = I;
            a matrix C^m (q×n); or the indices of ``sys``'s outputs that are z — those rows of C
            become C^m and the other rows the output y.
        name : str
            Used in error messages.

        Returns
        -------
        Agent

        Raises
        ------
        ModelError
            For a continuous-time system, a non-zero D, or bad ``measured`` indices.

        Examples
        --------
        >>> import control
        >>> import delaysync as ds
        >>> sys = control.ss([[1, 1], [0, 1]], [[0], [1]], [[1, 0]], 0, True)
        >>> agent = ds.Agent.from_statespace(sys)
        >>> agent.n, agent.m, agent.p
        (2, 1, 1)
        """
        A, B, C, D = _statespace_matrices(sys, name)
        if D.size and np.any(D != 0):
            raise ModelError(f"{name}: D must be zero (the agents are strictly proper); got max |D| = {abs(D).max():g}")
        Cm = None
        if measured is not None:
            arr = np.asarray(measured)
            if arr.ndim == 2:
                Cm = arr
            else:
                rows = [int(i) for i in np.atleast_1d(arr)]
                if not rows or any(not 0 <= i < C.shape[0] for i in rows) or len(set(rows)) != len(rows):
                    raise ModelError(f"{name}: measured must list distinct output indices in 0..{C.shape[0] - 1}")
                Cm, C = C[rows], np.delete(C, rows, axis=0)
        return cls(A, B, C, Cm, name=name)

    def to_statespace(self, dt: float | bool = True):
        """The agent as a python-control ``StateSpace``: input u, outputs y and z (named ``u[i]``, ``y[i]``, ``z[i]``).

        Parameters
        ----------
        dt : float or True
            Sampling period (True: discrete time, unspecified period).

        Returns
        -------
        control.StateSpace
            (A, B, [C; C^m], 0) with states ``x[i]``; the names match those of a protocol's
            :meth:`~delaysync.GenericController.to_statespace`, so ``control.interconnect`` joins them.
        """
        control = _control()
        Cy = np.vstack([self.C, self.Cm])
        return control.ss(
            self.A,
            self.B,
            Cy,
            np.zeros((Cy.shape[0], self.m)),
            dt,
            inputs=signal_names("u", self.m),
            outputs=signal_names("y", self.p) + signal_names("z", self.q),
            states=signal_names("x", self.n),
            name=self.name,
        )

    def to_dict(self) -> dict:
        """The matrices as nested lists.

        Returns
        -------
        dict
            Keys ``A``, ``B``, ``C``, ``Cm``.
        """
        return {"A": self.A.tolist(), "B": self.B.tolist(), "C": self.C.tolist(), "Cm": self.Cm.tolist()}


@dataclass(frozen=True, eq=False)
class Exosystem:
    """The reference generator x_r(k+1) = A_r x_r, y_r = C_r x_r, x_r(0) = x0.

    Eq. (5) of the paper: for identical agents with their own (A, C) (:meth:`for_agent`); for
    heterogeneous agents with matrices (A_r, C_r) of its own, which must satisfy Assumption 3
    (:meth:`check_heterogeneous`).

    Parameters
    ----------
    A : array_like, shape (r, r)
        A_r.
    C : array_like, shape (p, r)
        C_r.
    x0 : array_like, shape (r,)
        x_r(0).
    name : str
        Used in error messages.

    Raises
    ------
    ModelError
        For a matrix that is not a finite array of numbers or shapes that do not fit.

    Examples
    --------
    >>> import delaysync as ds
    >>> exo = ds.Exosystem([[0, 1], [-1, 0]], [[1, 0]], x0=[1, 0])  # a harmonic oscillator
    >>> exo.n, exo.p
    (2, 1)
    >>> exo.trajectory(0, 3)[:, 0]  # x_r(k), first component, k = 0, 1, 2
    array([ 1.,  0., -1.])
    """

    A: np.ndarray
    C: np.ndarray
    x0: np.ndarray
    name: str = "exosystem"

    def __post_init__(self):
        nm = self.name
        A = as_matrix(self.A, f"{nm}.A")
        if A.shape[0] != A.shape[1]:
            raise ModelError(f"matrix {nm}.A must be square; got shape {A.shape}")
        C = as_matrix(self.C, f"{nm}.C", cols=A.shape[0])
        x0 = as_vector(self.x0, f"{nm}.x0", size=A.shape[0])
        for attr, val in (("A", A), ("C", C), ("x0", x0)):
            val.setflags(write=False)
            object.__setattr__(self, attr, val)

    @property
    def n(self) -> int:
        """State dimension r."""
        return self.A.shape[0]

    @property
    def p(self) -> int:
        """Output dimension p."""
        return self.C.shape[0]

    @classmethod
    def from_statespace(cls, sys, x0, name: str = "exosystem") -> Exosystem:
        """The exosystem (A_r, C_r) of a discrete-time state-space model; its B and D are not used.

        Parameters
        ----------
        sys : control.StateSpace or similar
            Discrete time; an autonomous system (no inputs, or B = 0).
        x0 : array_like
            x_r(0).
        name : str

        Returns
        -------
        Exosystem

        Raises
        ------
        ModelError
            For a continuous-time system or one driven by an input (B ≠ 0).
        """
        A, B, C, _ = _statespace_matrices(sys, name)
        if B.size and np.any(B != 0):
            raise ModelError(f"{name}: an exosystem has no input; B must be empty or zero")
        return cls(A, C, x0, name=name)

    def to_statespace(self, dt: float | bool = True):
        """The exosystem as a python-control ``StateSpace``: output ``y_r[i]``, states ``x_r[i]``.

        python-control needs an input: the system has one, ``w[0]``, with B = 0 and D = 0.

        Parameters
        ----------
        dt : float or True

        Returns
        -------
        control.StateSpace
            Simulate it with ``control.initial_response(sys, T, X0=exo.x0)``.
        """
        control = _control()
        return control.ss(
            self.A,
            np.zeros((self.n, 1)),
            self.C,
            np.zeros((self.p, 1)),
            dt,
            inputs=["w[0]"],
            outputs=signal_names("y_r", self.p),
            states=signal_names("x_r", self.n),
            name=self.name,
        )

    @classmethod
    def for_agent(cls, agent: Agent, x0) -> Exosystem:
        """The homogeneous exosystem, eq. (5): the agents' own A and C.

        Parameters
        ----------
        agent : Agent
        x0 : array_like, shape (n,)
            x_r(0).

        Returns
        -------
        Exosystem

        Examples
        --------
        >>> import delaysync as ds
        >>> from delaysync.examples import example1_agent
        >>> exo = ds.Exosystem.for_agent(example1_agent(), x0=[0.3, 0.1, 0.1])
        >>> exo.trajectory(0, 3).round(4)  # x_r(0), x_r(1), x_r(2)
        array([[ 0.3   ,  0.1   ,  0.1   ],
               [ 0.35  ,  0.0366,  0.1366],
               [ 0.3482, -0.0366,  0.1366]])
        """
        return cls(agent.A, agent.C, x0)

    def check_matches(self, agent: Agent) -> None:
        """Homogeneous MAS: the exosystem must use the agents' A and C (eq. (5)).

        Parameters
        ----------
        agent : Agent

        Raises
        ------
        ModelError
            If A or C differ from the agent's.
        """
        if self.A.shape != agent.A.shape or not np.allclose(self.A, agent.A, rtol=0, atol=1e-12):
            raise ModelError(f"matrix {self.name}.A differs from agent.A (identical agents track x_r(k+1) = A x_r)")
        if self.C.shape != agent.C.shape or not np.allclose(self.C, agent.C, rtol=0, atol=1e-12):
            raise ModelError(f"matrix {self.name}.C differs from agent.C (identical agents track y_r = C x_r)")

    def check_heterogeneous(self) -> tuple[int, ...]:
        """Assumption 3 (relaxed to |λ| ≤ 1): eigenvalues in the closed unit disc, (C_r, A_r) observable.

        Returns
        -------
        tuple of int
            The observability indices of (C_r, A_r) (Step 1 of Protocol 3 needs them).

        Raises
        ------
        ModelError
            If a mode lies outside the closed unit disc or (C_r, A_r) is not observable.
        """
        nm = self.name
        out = outside_unit_disc(self.A)
        if out.size:
            raise ModelError(f"{_outside_message(nm, out)}: the reference would diverge")
        r = self.n
        obs = observability_indices(self.C, self.A, design_tolerance(self.A, np.zeros((r, 0)), self.C))
        if sum(obs) != r:
            raise ModelError(
                f"matrix {nm}.C does not observe all of {nm}.A: (C_r, A_r) is not observable, with an unobservable "
                f"subspace of dimension {r - sum(obs)} (remove the unobservable modes from the exosystem)"
            )
        return tuple(obs)

    def trajectory(self, start: int, stop: int) -> np.ndarray:
        """The reference states x_r(k) for k = start, …, stop − 1.

        Parameters
        ----------
        start : int
            First step, ≥ 0.
        stop : int
            One past the last step.

        Returns
        -------
        ndarray, shape (stop − start, n)
        """
        out = np.empty((max(stop - start, 0), self.n))
        x = self.x0.copy()
        for _ in range(start):
            x = self.A @ x
        for i in range(out.shape[0]):
            out[i] = x
            x = self.A @ x
        return out

    def to_dict(self) -> dict:
        """The matrices and x0 as nested lists.

        Returns
        -------
        dict
            Keys ``A``, ``C``, ``x0``.
        """
        return {"A": self.A.tolist(), "C": self.C.tolist(), "x0": self.x0.tolist()}
