"""The per-agent step, defined once: every engine (numpy, compiled scalar, lanes, links) is made from it.

One agent i of a group (a model with its controller in generic form) advances as

* x⁺ = A x + B u, u = F_c x_c (the agent),
* x_c⁺ = A_c x_c + B_1 ζ̄ + B_2 ζ̂ + B_z z, z = C^m x (the controller),
* ζ̄ = c_i (y − y_par(k − κ_i)), ζ̂ = c_i (ξ − ξ_par(k − κ̂_i)) with (y, ξ) = (C x, H_c x_c) and the
  parent's outputs as received (the exosystem's y_r and ξ = 0 for the root);

stacked on W = (x, x_c) by :func:`~delaysync.closedloop.local_loop`: W⁺ = M W + N (ζ̄, ζ̂),
(y, ξ) = O W. Each step an agent writes its (y, ξ) into its ring (its children read them κ, κ̂
steps later), and its error e = ‖signal − ref(k − κ_ir)‖ (signal: x for identical agents, y for
heterogeneous ones) goes to the run's reductions (per-step maximum, final error, recorded errors,
tail maximum) with its recorded state and outputs.

Two forms of that step live here:

* **arrays** (time-major, all agents of a group at once): :func:`group_matrices`,
  :func:`protocol_step` and :func:`error_norms`, used by :mod:`.numpy_engine` and
  :mod:`.numpy_links`;
* **generated text** (agent-major kernels): :class:`Step` gives each quantity of one agent as an
  expression over *named* operands, the models' non-zero matrix entries as exact float literals,
  every sum a left-to-right chain of explicit ``fma`` (:func:`lin`); its ``emit_*`` methods
  write the statements the scalar kernel (:mod:`.compiled.engine`), the lane kernels
  (:mod:`.compiled.lanes`) and the links kernels (:mod:`.compiled.links`) share. Each kernel
  family only lays out where the operands live (registers per lane, a scratch row, a ring slot).

The two forms agree to rounding, not bit for bit: the array form's matrix products sum in BLAS's
order, the text form in the fixed left-to-right ``fma`` chains, which every kernel shares (so the
compiled kernels agree with each other bit for bit).

Code generation is one approach: a small kernel builder (:class:`KernelBuilder`) that writes
Python source at its current indentation, with every argument list an :class:`Args` table looked
up by name (``without``, ``call`` with renamed operands; a call's values matched by name with
``bind``), compiled by numba. Text rather than numba
closures because (a) the non-zero entries become literal constants in straight-line code, so each
state component stays in a register and zeros cost nothing (a closure over the matrices would
load them and loop over the zeros); (b) the rounding of every sum is fixed by the text itself,
which is what keeps the kernels bit for bit equal (see :mod:`.compiled.common`); (c) the text is
the key of the on-disk kernel cache (:mod:`.kernel_cache`), so a changed model or generator never
loads a stale kernel.

This module imports no numba: the numpy engine uses it too.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np

from ...closedloop import local_loop

__all__ = [
    "ARRAY_TYPES",
    "Args",
    "KernelBuilder",
    "Step",
    "lin",
    "names",
    "group_matrices",
    "protocol_step",
    "error_norms",
]

# ------------------------------------------------------------------------------- code generation

#: numba types of the array codes used in the argument tables
ARRAY_TYPES = {
    "i1": "int64[::1]",
    "i2": "int64[:, ::1]",
    "f1": "float64[::1]",
    "f2": "float64[:, ::1]",
    "f3": "float64[:, :, ::1]",
    "b1": "boolean[::1]",
    "u2": "uint64[:, ::1]",
}


class Args:
    """The argument list of a generated kernel: (name, type) pairs in call order, addressed by name.

    Types are numba scalar names or the codes of :data:`ARRAY_TYPES`. Tables are built by
    concatenation (``+``) and :meth:`without`, never by position, and a call's values are
    matched to the table by name (:meth:`bind`), so inserting an argument cannot shift another's
    meaning.
    """

    def __init__(self, *pairs: tuple[str, str]):
        self.pairs = tuple(pairs)
        if len({nm for nm, _ in self.pairs}) != len(self.pairs):
            raise ValueError(f"duplicate argument names in {self.names()}")

    def __add__(self, other: Args) -> Args:
        return Args(*self.pairs, *other.pairs)

    def without(self, *drop: str) -> Args:
        """The table less the arguments named ``drop``."""
        missing = set(drop) - {nm for nm, _ in self.pairs}
        if missing:
            raise ValueError(f"no arguments {sorted(missing)} in {self.names()}")
        return Args(*(x for x in self.pairs if x[0] not in drop))

    def names(self) -> str:
        """The parameter list of a ``def``."""
        return ", ".join(nm for nm, _ in self.pairs)

    def call(self, **renamed: str) -> str:
        """The arguments of a call that passes its own variables, those in ``renamed`` under other names."""
        unknown = set(renamed) - {nm for nm, _ in self.pairs}
        if unknown:
            raise ValueError(f"no arguments {sorted(unknown)} in {self.names()}")
        return ", ".join(renamed.get(nm, nm) for nm, _ in self.pairs)

    def bind(self, values: Mapping, **more) -> tuple:
        """The values of a call in this table's order, each looked up by its name in ``values`` or ``more``."""
        vals = {**values, **more}
        missing = [nm for nm, _ in self.pairs if nm not in vals]
        if missing:
            raise ValueError(f"no values for the kernel arguments {missing}")
        return tuple(vals[nm] for nm, _ in self.pairs)

    def signature(self) -> str:
        """numba's eager signature ``void(...)``."""
        return "void(" + ", ".join(ARRAY_TYPES.get(t, t) for _, t in self.pairs) + ")"


class KernelBuilder:
    """Python source written line by line at the builder's indentation (4 spaces a level)."""

    def __init__(self, *header: str):
        self._lines: list[str] = []
        self._depth = 0
        for text in header:
            self(text)

    def __call__(self, *texts: str) -> None:
        """Add lines (a text may hold several, indented relative to the current level)."""
        for text in texts:
            self._lines.extend("    " * self._depth + ln if ln else "" for ln in text.split("\n"))

    @contextmanager
    def block(self, header: str) -> Iterator[None]:
        """``header`` (an ``if``/``for``/``def`` line), then what is added inside, one level deeper."""
        self(header)
        self._depth += 1
        try:
            yield
        finally:
            self._depth -= 1

    @contextmanager
    def kernel(self, name: str, args: Args, *, inner: bool = False, **options) -> Iterator[None]:
        """``@njit(signature, cache=True, nogil=True, **options)`` and ``def name(args):``, body inside.

        An ``inner`` kernel (one only other kernels call: a model's step, a dispatcher) gets no
        signature: it is compiled, and cached, as part of its callers, and a process that loads
        the callers from numba's cache never loads it on its own (≈ 20 ms a kernel). numba compiles
        it once per argument *type* its callers pass, so every call site must pass the table's types
        (``np.int64(0)``, not the literal ``0``; ``np.int64(c)`` for a ``prange`` index, which is
        unsigned): each extra type is another full compile of the model's step.
        """
        opts = "".join(f", {k}={v!r}" for k, v in options.items())
        sig = "" if inner else f"{args.signature()!r}, "
        self(f"@njit({sig}cache=True, nogil=True{opts})")
        with self.block(f"def {name}({args.names()}):"):
            yield
        self("")

    def dispatch(self, name: str, args: Args, targets: Sequence[str], call: str) -> None:
        """``name(g, args)``: calls ``targets[g](call)`` (one kernel per group; an inner kernel)."""
        with self.kernel(name, Args(("g", "int64")) + args, inner=True):
            for gi, target in enumerate(targets):
                with self.block(f"{'if' if gi == 0 else 'elif'} g == {gi}:"):
                    self(f"{target}({call})")

    def text(self) -> str:
        return "\n".join(self._lines) + "\n"


def names(prefix: str, count: int, lane: int | None = None) -> list[str]:
    """Operand names ``prefix0 .. prefix{count-1}``, suffixed ``_lane`` for one lane of several."""
    suffix = "" if lane is None else f"_{lane}"
    return [f"{prefix}{i}{suffix}" for i in range(count)]


def lin(row, operands: Sequence[str]) -> str:
    """Left-to-right sum of the non-zero terms coefficient · operand, with exact float literals.

    The first term is a product (or ±operand); every later one is folded in by an explicit
    ``fma(coefficient, operand, sum)`` (coefficient ±1 included: exact product, one rounding), so
    the rounding of each step is fixed by this text, not by the compiler.
    """
    acc = None
    for v, nm in zip(row, operands):
        v = float(v)
        if v == 0.0:
            continue
        if acc is None:
            acc = nm if v == 1.0 else (f"-{nm}" if v == -1.0 else f"{v!r} * {nm}")
        else:
            acc = f"fma({v!r}, {nm}, {acc})"
    return acc if acc is not None else "0.0"


#: (register, per-agent array) of :meth:`Step.emit_load_agent`
_AGENT_PARAMETERS = (
    ("ca", "cvec"),
    ("kappa_i", "kappa"),
    ("kappa_hat_i", "kappa_hat"),
    ("kappa_ir", "pd"),
    ("parent_row", "hpar"),
    ("own_row", "hrow"),
    ("rr", "rec_row"),
)


@dataclass(frozen=True)
class Step:
    """One group's step as expressions over named operands (the text form; see the module notes).

    Attributes
    ----------
    n, nc, p, nxi : int
        Sizes of x, x_c, y and ξ; ``nw = n + nc`` (the stacked state W), ``q = p + nxi`` (what a
        ring slot holds).
    M, N, O : ndarray
        W⁺ = M W + N (ζ̄, ζ̂), (y, ξ) = O W (:func:`~delaysync.closedloop.local_loop` at c = 0).
    """

    n: int
    nc: int
    p: int
    nxi: int
    M: np.ndarray
    N: np.ndarray
    O: np.ndarray  # noqa: E741 - the paper's name

    @classmethod
    def of(cls, group) -> Step:
        """The step of a group (its ``agent`` and ``controller``)."""
        a, k = group.agent, group.controller
        M, N, O = local_loop(a, k)
        return cls(a.n, k.nc, a.p, k.n_shared, M, N, O)

    @property
    def nw(self) -> int:
        return self.n + self.nc

    @property
    def q(self) -> int:
        return self.p + self.nxi

    def outputs(self, w: Sequence[str]) -> list[str]:
        """(y, ξ) = O W: one expression per component of (y, ξ), W the operands ``w``."""
        return [lin(self.O[r], w) for r in range(self.q)]

    def update(self, w: Sequence[str], zbar: Sequence[str], zhat: Sequence[str]) -> list[str]:
        """W⁺ = M W + N (ζ̄, ζ̂) = [M N] (W, ζ̄, ζ̂): one expression per component of W⁺."""
        U = np.hstack([self.M, self.N])
        ops = [*w, *zbar, *zhat]
        return [lin(U[r], ops) for r in range(self.nw)]

    @staticmethod
    def innovation(own: str, received: str, c: str) -> str:
        """ζ̄ (or ζ̂) of one component: c · (own output − the parent's as received)."""
        return f"({own} - {received}) * {c}"

    def emit_outputs(self, b: KernelBuilder, dst: Sequence[str], w: Sequence[str]) -> None:
        """``dst`` = (y, ξ) of the state ``w``, one assignment per component."""
        for d, e in zip(dst, self.outputs(w), strict=True):
            b(f"{d} = {e}")

    def emit_innovations(
        self, b: KernelBuilder, dst: Sequence[str], own: Sequence[str], received: Sequence[str], c: str
    ) -> None:
        """``dst`` = c (own − received), component by component (ζ̄ then ζ̂, or either alone)."""
        for d, o, r in zip(dst, own, received, strict=True):
            b(f"{d} = {self.innovation(o, r, c)}")

    def emit_update(self, b: KernelBuilder, dst: Sequence[str], w, zbar, zhat) -> None:
        """``dst`` = W⁺ of the state ``w`` and innovations ``zbar`` (ζ̄), ``zhat`` (ζ̂)."""
        for d, e in zip(dst, self.update(w, zbar, zhat), strict=True):
            b(f"{d} = {e}")

    def emit_own_step(
        self, b: KernelBuilder, lanes: Sequence, w, o, *, slot: str, col: str, state_errors: bool, nsig: int, fused=True
    ) -> None:
        """Step k of each lane's agent up to its parent's input (scalar-kernel layout; lane None: no suffix).

        Its outputs (y, ξ) = O W into ``o``, written to its ring at ``slot`` (every lane stores
        before any lane reads, so a lane may be an earlier lane's child), from k ≥ κ_ir its error
        into the reductions (``col``: the step's column of ``cm``), its recorded state and output.
        The error's signal is W's first ``nsig`` components (``state_errors``) or (y, ξ)'s; ``fused``:
        see :meth:`emit_error_norm`.
        """
        sfx = [("" if ln is None else f"_{ln}") for ln in lanes]
        for i in range(len(lanes)):
            self.emit_outputs(b, o[i], w[i])
        for i in range(len(lanes)):
            self.emit_ring_write(b, f"own_row{sfx[i]}", slot, o[i])
        for i, ln in enumerate(lanes):
            with b.block(f"if k >= kappa_ir{sfx[i]}:"):
                b(f"jr = k - kappa_ir{sfx[i]}")
                sig = (w if state_errors else o)[i][:nsig]
                self.emit_error_norm(b, sig, [f"ref[jr, {r}]" for r in range(nsig)], fused)
                self.emit_error_reduction(b, "a" if ln is None else f"a{ln}", col)
            with b.block(f"if rr{sfx[i]} >= 0:"):
                self.emit_record(b, f"rr{sfx[i]}", w[i], o[i])

    def emit_update_lanes(self, b: KernelBuilder, lanes: Sequence, w, zbar, zhat) -> None:
        """W⁺ of each lane into ``n…``, component by component with the lanes interleaved (independent
        chains hide each other's latency), then W = W⁺."""
        n = [names("n", self.nw, ln) for ln in lanes]
        upd = [self.update(w[i], zbar[i], zhat[i]) for i in range(len(lanes))]
        for r in range(self.nw):
            b(*(f"{n[i][r]} = {upd[i][r]}" for i in range(len(lanes))))
        for i in range(len(lanes)):
            b(*(f"{v} = {n[i][r]}" for r, v in enumerate(w[i])))

    def emit_load_agent(self, b: KernelBuilder, lane: int | None = None) -> None:
        """Agent ``a`` (lane l: ``a + l``, suffix ``_l``): its state W into registers ``w``, its parameters
        ``ca`` (c_i), ``kappa_i``/``kappa_hat_i`` (κ, κ̂), ``kappa_ir`` (κ_ir), ``parent_row``/``own_row``
        (parent's and own ring rows, −1: none) and ``rr`` (record row, −1: not recorded), from the
        per-agent arrays of the scalar layout."""
        sfx, a = ("", "a") if lane is None else (f"_{lane}", f"a{lane}")
        if lane is not None:
            b(f"{a} = a + {lane}")
        b(*(f"{w} = W[{a}, {i}]" for i, w in enumerate(names("w", self.nw, lane))))
        for nm, arr in _AGENT_PARAMETERS:
            b(f"{nm}{sfx} = {arr}[{a}]")

    def emit_ring_write(self, b: KernelBuilder, row: str, slot: str, values: Sequence[str]) -> None:
        """The agent's (y, ξ) into its ring ``hist[row, slot]`` when it has one (``row`` ≥ 0: it has children)."""
        with b.block(f"if {row} >= 0:"):
            b(*(f"hist[{row}, {slot}, {r}] = {v}" for r, v in enumerate(values)))

    def emit_error_norm(self, b: KernelBuilder, signal: Sequence[str], ref: Sequence[str], fused: bool = True) -> None:
        """``e`` = ‖signal − ref‖: the squares summed in component order, then the square root.

        ``fused``: each square folded in by ``fma(d, d, e)`` (every ideal kernel); else ``e += d * d``
        (a product rounded, then the sum), what the links kernels do: kept so their results stay the
        same bits as before this module (changing it is a change of results, for its own commit).
        """
        b("e = 0.0")
        for s, r in zip(signal, ref, strict=True):
            b(f"d = {s} - {r}", "e = fma(d, d, e)" if fused else "e += d * d")
        b("e = np.sqrt(e)")

    def emit_error_reduction(self, b: KernelBuilder, agent: str, col: str) -> None:
        """One agent's error ``e`` of step k into the run's reductions (scalar-kernel layout).

        ``cm[crow, col]`` the block's largest error at step k, ``ef[agent]`` the final error,
        ``errors[k, agent]`` when every error is recorded, ``tm[agent]`` the largest over k ≥ tq.
        """
        with b.block(f"if e > cm[crow, {col}]:"):
            b(f"cm[crow, {col}] = e")
        with b.block("if k == T:"):
            b(f"ef[{agent}] = e")
        with b.block("if rec_err:"):
            b(f"errors[k, {agent}] = e")
        with b.block(f"if k >= tq and e > tm[{agent}]:"):
            b(f"tm[{agent}] = e")

    def emit_record(self, b: KernelBuilder, row: str, w: Sequence[str], o: Sequence[str]) -> None:
        """The recorded agent's state x (the first n of ``w``) and output y (the first p of ``o``) of step k
        into ``states[k, row]``, ``outputs[k, row]``."""
        for i, v in enumerate(w[: self.n]):
            b(f"states[k, {row}, {i}] = {v}")
        for i, v in enumerate(o[: self.p]):
            b(f"outputs[k, {row}, {i}] = {v}")


# ------------------------------------------------------------------------------- array form


def group_matrices(g) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(M, N_1, N_2, O) of group g: W⁺ = M W + N_1 ζ̄ + N_2 ζ̂, (y, ξ) = O W (contiguous, for matmul)."""
    st = Step.of(g)
    return tuple(np.ascontiguousarray(m) for m in (st.M, st.N[:, : st.p], st.N[:, st.p :], st.O))


def _advance(W, Wn, mats, tmp, bounds, zbar, zhat) -> None:
    """W⁺ = M W + N_1 ζ̄ + N_2 ζ̂, group by group, into Wn."""
    for gi, (w, wn, m, t) in enumerate(zip(W, Wn, mats, tmp)):
        s, e = bounds[gi], bounds[gi + 1]
        np.matmul(m[0], w, out=wn)
        np.matmul(m[1], zbar[:, s:e], out=t)
        wn += t
        np.matmul(m[2], zhat[:, s:e], out=t)
        wn += t


def protocol_step(W, Wn, mats, tmp, bounds, c, y, ypar, xi, xipar, zbar, zhat) -> None:
    """ζ̄ = c (y − y_par) and ζ̂ = c (ξ − ξ_par) for every agent (columns; y_par, ξ_par as received),
    then W⁺ = M W + N_1 ζ̄ + N_2 ζ̂ group by group (``bounds``: each group's columns) into Wn."""
    np.subtract(y, ypar, out=zbar)
    zbar *= c
    np.subtract(xi, xipar, out=zhat)
    zhat *= c
    _advance(W, Wn, mats, tmp, bounds, zbar, zhat)


def error_norms(k: int, sig, refT, pd, pd_max: int, diff, sq, max_error) -> np.ndarray:
    """‖e_i(k)‖ = ‖signal_i(k) − ref(k − κ_ir)‖ per agent (NaN for k < κ_ir); sets max_error[k]."""
    j = k - pd
    if k >= pd_max:
        np.take(refT, j, axis=1, out=diff)
        np.subtract(sig, diff, out=diff)
        np.einsum("ij,ij->j", diff, diff, out=sq)
        nrm = np.sqrt(sq)
        max_error[k] = nrm.max()
        return nrm
    valid = j >= 0
    np.take(refT, np.maximum(j, 0), axis=1, out=diff)
    np.subtract(sig, diff, out=diff)
    nrm = np.sqrt(np.einsum("ij,ij->j", diff, diff))
    nrm[~valid] = np.nan
    if valid.any():
        max_error[k] = nrm[valid].max()
    return nrm
