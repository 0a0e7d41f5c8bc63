"""Lane kernels in time blocks: deep trees (a path of 10⁴ agents over 2·10⁵ steps) in lock-step lanes.

The lane kernels (:mod:`.lanes`) keep every ring over the whole horizon, so a deep tree over a
long horizon does not fit (10⁴ rings of 2·10⁵ steps: 26 GB); the scalar kernel's levels schedule
runs it in time blocks instead, one agent at a time — on a chain, a latency-bound ≈ 22 ns per
agent-step. Here the same lane kernels run it in time blocks:

* **Batches of a chain.** Agents are taken in breadth-first order (a path: its own order) and
  cut into batches of up to :data:`~.lanes_schedule.LANES` consecutive agents of one model. A
  batch may hold an agent *and its parent*: a link delayed by κ, κ̂ ≥ 1 reads the parent's
  (y, ξ) of step k − κ, written by an earlier step of the same lock-step loop. Only a link with a
  zero delay (κ = 0 or κ̂ = 0) starts a new batch.
* **Time blocks.** Each agent with children has a ring of D + B + 1 slots: the D steps before
  the block (loaded from a saved history of D slots per parent) and the block's own steps
  t0 .. t1. A block runs every batch in turn from the state its last block left (x(t1)); the
  next starts at t1 again, so step t1 is computed twice, with the same bits. This is the lane
  kernels' continuation (:class:`~..base.EngineState`) applied block after block.
* **Two threads.** As for the scalar chain (:mod:`.pipeline`), the first half of the batches
  runs block b + 1 while the second runs block b. A parent in the first half with a child in
  the second gets one ring per block in flight (``slack + 1``, by block parity), so the first
  half never overwrites what the second still reads.

Every lane computes the step of the scalar kernel in the same order, so the results are those of
the scalar levels run, bit for bit. Memory: rings (parents + crossing parents) · (D + B + 1) · q
doubles, the saved histories parents · D · q, within the history budget, never O(N · T).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from . import lanes as compiled_lanes
from .common import max_link_delay, numba, own, recordings
from .lanes_schedule import LANES
from .pipeline import PIPELINE_MIN_AGENTS, PIPELINE_MIN_BLOCKS, PIPELINE_SLACK, pipeline_split, run_pipelined

__all__ = ["LANE_BLOCK", "MIN_LANE_BLOCK", "chain_batches", "run_lane_blocks"]

#: time block of the lane blocks: the rings of a batch (8 · (D + B + 1) · q doubles) stay in L2
LANE_BLOCK = 256
#: below this block (a tree too large for the history budget) the scalar levels schedule runs
#: instead: the saved histories (D slots per parent, loaded and stored once a block) would cost
#: more than the lanes save
MIN_LANE_BLOCK = 32

if numba is not None:

    @numba.njit(cache=True, nogil=True)
    def _cut(seq, parent, gid, kappa, kappa_hat, lanes):
        bid = np.full(parent.size, -1, np.int64)
        ptr = np.empty(seq.size + 1, np.int64)
        nb, p0 = 0, 0
        ptr[0] = 0
        for i in range(seq.size):
            a = seq[i]
            pa = parent[a]
            new = i == 0 or i - p0 == lanes or gid[a] != gid[seq[p0]]
            if not new and pa >= 0 and bid[pa] == nb - 1 and (kappa[a] == 0 or kappa_hat[a] == 0):
                new = True
            if new:
                ptr[nb] = i
                nb += 1
                p0 = i
            bid[a] = nb - 1
        ptr[nb] = seq.size
        return ptr[: nb + 1].copy()


def chain_batches(seq, parent, gid, kappa, kappa_hat, lanes: int = LANES) -> np.ndarray:
    """``bat_ptr``: ``seq`` (parent-first) cut into batches of ≤ ``lanes`` consecutive agents of one model.

    A batch ends where the next agent is of another model, where it is full, and before an agent
    whose parent is in the batch over a link with κ = 0 or κ̂ = 0 (lock-step lanes read their
    parent's step k − κ, which for κ = 0 is not written yet). Batch b is ``seq[ptr[b]:ptr[b + 1]]``.
    """
    as64 = [np.ascontiguousarray(x, dtype=np.int64) for x in (seq, parent, gid, kappa, kappa_hat)]
    if as64[0].size == 0:
        return np.zeros(1, np.int64)
    return _cut(*as64, int(lanes))


def _block_length(steps: int, D: int, D0: int, rows: int, parents: int, q: int, budget: int) -> int:
    """B: :data:`LANE_BLOCK`, or the largest block whose ``hist`` (``rows`` rings of D + B + 1 slots
    and the exosystem's region of D0 + B + 1) and saved histories (D slots per parent) fit in ``budget``."""
    fixed = 8 * q * (parents * D + rows * (D + 1) + D0 + 1)
    return int(max(0, min(LANE_BLOCK, steps, (budget - fixed) // (8 * q * (rows + 1)))))


@dataclass
class _Plan:
    """The batches, the two halves, the rings by block parity and the block of a lane-blocks run."""

    seq: np.ndarray  #: agents in batch order
    bat_ptr: np.ndarray  #: batch b is seq[bat_ptr[b]:bat_ptr[b + 1]]
    bat_g: np.ndarray  #: the model of every batch
    parents: np.ndarray  #: agents with children (internal order); srow numbers them
    srow: np.ndarray  #: own ring row and saved-history row of every parent (−1: a leaf)
    bs: int  #: the first batch of the second half (nb: one thread)
    prows: list  #: ring rows by block parity (the crossing parents' differ)
    rows: int  #: ring rows in all
    B: int  #: time block (steps t0 .. t0 + B)

    @property
    def nb(self) -> int:
        return self.bat_ptr.size - 1

    @property
    def pipelined(self) -> bool:
        return self.bs < self.nb


def _plan(inp, order, threads: int, budget: int, k0: int, D: int, q: int) -> _Plan | None:
    """Batches of ``order``, the halves and the block; None where the lanes would stay mostly empty
    (:data:`~.lanes.MIN_FILL`) or the block would be shorter than :data:`MIN_LANE_BLOCK`."""
    tree, groups = inp.tree, inp.groups
    N, T = tree.n_agents, int(inp.steps)
    parent = np.ascontiguousarray(tree.parent, dtype=np.int64)
    gid = np.empty(N, np.int64)
    for gi, g in enumerate(groups):
        gid[g.index] = gi
    seq = np.ascontiguousarray(order, dtype=np.int64)
    bat_ptr = chain_batches(seq, parent, gid, tree.delay, tree.protocol_delay, LANES)
    nb = bat_ptr.size - 1
    if nb == 0 or N / nb < compiled_lanes.MIN_FILL:
        return None
    bat_g = np.ascontiguousarray(gid[seq[bat_ptr[:-1]]])
    kids = np.bincount(parent[1:], minlength=N) if N > 1 else np.zeros(N, np.int64)
    parents = np.flatnonzero(kids)
    srow = np.full(N, -1, np.int64)
    srow[parents] = np.arange(parents.size)
    nbuf = PIPELINE_SLACK + 1
    # (a batch costs its model's state size, as an agent of the scalar chain does)
    bs = pipeline_split(bat_g, groups) if threads >= 2 and N >= PIPELINE_MIN_AGENTS and nb >= 2 else nb
    crossing = _crossing(parent, seq, int(bat_ptr[bs])) if bs < nb else np.zeros(0, np.int64)
    D0 = int(max(min(tree.delay[0], T + 1), min(tree.protocol_delay[0], T + 1)))  # as lanes._read_bases
    B = _block_length(T - k0, D, D0, parents.size + crossing.size * (nbuf - 1), parents.size, q, budget)
    if bs < nb and -(-(T - k0) // max(B, 1)) < PIPELINE_MIN_BLOCKS:  # too few blocks to pipeline: one thread
        bs, crossing = nb, np.zeros(0, np.int64)
        B = _block_length(T - k0, D, D0, parents.size, parents.size, q, budget)
    if B < min(MIN_LANE_BLOCK, T - k0):
        return None
    rows = parents.size + crossing.size * (nbuf - 1)
    prows = []
    for j in range(nbuf):
        r = srow.copy()
        if j and crossing.size:
            r[crossing] = parents.size + (j - 1) * crossing.size + np.arange(crossing.size)
        prows.append(r)
    return _Plan(seq, bat_ptr, bat_g, parents, srow, bs, prows, rows, B)


def _crossing(parent, seq, cut: int) -> np.ndarray:
    """Agents at positions before ``cut`` with a child at or after it (read by the other half)."""
    pos = np.empty(parent.size, np.int64)
    pos[seq] = np.arange(parent.size)
    child = np.arange(1, parent.size)
    far = (pos[child] >= cut) & (pos[parent[child]] < cut)
    return np.unique(parent[child][far]).astype(np.int64)


def run_lane_blocks(inp, W, k0: int, sv_in, keep: bool, *, order, threads: int, budget: int):
    """The lane kernels over time blocks, batches cut from ``order`` (parent-first, e.g. breadth-first).

    ``W`` (internal order) is updated to x(T); ``sv_in`` is a continued run's saved history
    (parents in internal order, D slots each), else None. Returns None (the caller takes another
    schedule) when the batches would be mostly padding (:data:`~.lanes.MIN_FILL`) or the block
    would be shorter than :data:`MIN_LANE_BLOCK`; else the dict of :func:`.lanes.run_lanes` with
    ``schedule`` ("lane blocks", "lane blocks pipelined") and ``block``.
    """
    tree, groups = inp.tree, inp.groups
    N, T = tree.n_agents, int(inp.steps)
    t_setup = time.perf_counter()
    ref = own(inp.reference, np.float64)
    nsig, p = ref.shape[1], groups[0].agent.p
    q = p + groups[0].controller.n_shared
    D = max_link_delay(tree)
    plan = _plan(inp, order, threads, budget, k0, D, q)
    if plan is None:
        return None
    kern = compiled_lanes.get_kernel(groups, inp.hetero, nsig, LANES)
    B, R = plan.B, (D + plan.B + 1) * q
    exo_at = plan.rows * R
    # where each agent's reads start, by block parity (ybase, xbase) and the exosystem region's D0
    reads = [compiled_lanes._read_bases(tree, r, R, D, q, T, k0, exo_at) for r in plan.prows]
    bases, D0 = [(yb, xb) for yb, xb, _ in reads], reads[0][2]
    init_hist = inp.history == "initial"
    hist = np.zeros(exo_at + (D0 + B + 1) * q)
    sv = np.zeros(plan.parents.size * D * q)  # every parent's D steps before the block
    if sv_in is not None:
        sv[:] = own(sv_in, np.float64).ravel()
    errors, rec_row, states, outputs = recordings(inp, np.arange(N), T, N, p, all_rows=False)
    cms = [np.full((T + 1) * LANES, -1.0) for _ in range(2 if plan.pipelined else 1)]  # one per thread
    tm, ef = np.full(N, -1.0), np.full(N, np.nan)
    ref_full, yr = compiled_lanes.lane_reference(ref, T), own(inp.yr, np.float64)
    values = dict(bat_g=plan.bat_g, D=D, R=R, init_hist=init_hist, seq=plan.seq, bat_ptr=plan.bat_ptr, W=W)
    values.update(cvec=own(tree.coefficients, np.float64), pd=own(tree.path_delays, np.int64), srow=plan.srow)
    values.update(sv_in=sv, sv_out=sv, ef=ef, errors=errors, rec_row=rec_row, states=states, outputs=outputs)
    values.update(tq=T + 1 if inp.tail_from is None else int(inp.tail_from), tm=tm, lanes=LANES, hist=hist)
    setup_seconds = time.perf_counter() - t_setup

    def block(b0: int, b1: int, t0: int, t1: int) -> None:
        """Batches [b0, b1) over steps t0 .. t1 (t1 included: the next block starts from x(t1))."""
        j = ((t0 - k0) // max(B, 1)) % len(plan.prows)
        if b0 == 0:  # the root's channel: y_r over the block's D0 steps before and its own steps
            ex = compiled_lanes.exo_region(yr, D0, t1, t0, q, init_hist)
            hist[exo_at : exo_at + ex.size] = ex
        more = dict(b0=b0, b1=b1, T=t1, k0=t0, cont=sv_in is not None or t0 > k0, cm=cms[1 if b0 else 0])
        more.update(ref=ref_full[(T - t1) * nsig :], ybase=bases[j][0], xbase=bases[j][1], row=plan.prows[j])
        kern.run_serial(*compiled_lanes.SERIAL_ARGS.bind(values, **more))

    _run_blocks(block, plan, k0, T, inp.progress)
    out = {
        "errors_final": ef,
        "max_error_raw": compiled_lanes.largest_errors(np.concatenate(cms), T, LANES),
        "errors": errors,
        "states": states,
        "outputs": outputs,
        "ring_bytes": int(hist.nbytes + sv.nbytes),
        "lane_fill": N / plan.nb,
        "setup_seconds": setup_seconds,
        "tail_max": compiled_lanes._roots(tm),
        "schedule": "lane blocks" + (" pipelined" if plan.pipelined else ""),
        "block": B,
    }
    if keep:
        out.update(parents=plan.parents, history=sv.reshape(plan.parents.size, D, q))
    return out


def _run_blocks(block, plan: _Plan, k0: int, T: int, progress) -> None:
    """Every block in turn on one thread, or the two halves pipelined (:func:`.pipeline.run_pipelined`)."""
    if plan.pipelined:  # its blocks [t0, t1) end where the next starts: steps t0 .. t1 here
        run_pipelined(
            lambda b0, b1, t0, t1, _cm: block(b0, b1, t0, min(t1, T)),
            plan.bs,
            plan.nb,
            T - 1,
            plan.B,
            progress,
            slack=PIPELINE_SLACK,
            k0=k0,
        )
        return
    for t0 in range(k0, max(T, k0 + 1), max(plan.B, 1)):
        t1 = min(T, t0 + plan.B)
        block(0, plan.nb, t0, t1)
        if progress is not None and t1 < T:
            progress(t1, T)
