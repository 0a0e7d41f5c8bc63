"""Memory of the compiled engine, computed without numba (a numpy run must not load it).

The engine keeps, besides per-agent state and parameters, one ring of its last L = D + B
outputs (y, ξ) per agent with children (D the largest link delay, B the time block); see
:mod:`delaysync.simulation.engines.compiled`.
"""

from __future__ import annotations

from ..base import MemorySpec

__all__ = [
    "DEFAULT_HISTORY_BUDGET",
    "MAX_BLOCK",
    "history_rows_bound",
    "fixed_bytes",
    "ring_bytes",
    "choose_block",
    "estimate_memory",
]

#: default cap on the bytes of the per-agent output rings (the block length B follows from it)
DEFAULT_HISTORY_BUDGET = 1024 * 2**20
#: longest time block (steps per agent between ring hand-overs)
MAX_BLOCK = 512


def history_rows_bound(N: int) -> int:
    """Agents with children: at most N − 1 (a tree with N agents has N − 1 links)."""
    return max(N - 1, 0)


def fixed_bytes(
    N: int, steps: int, nw: int, q: int, n_state: int, p: int, record_errors: bool = False, n_recorded: int = 0
) -> int:
    """Bytes the compiled engine needs besides the output rings."""
    per_agent = 8 * nw + 8 * 18 + 8 * n_state  # state W; per-agent index/parameter arrays; initial states
    rec = 8 * (2 * (steps + 1) * (N if record_errors else 0) + (steps + 1) * n_recorded * (n_state + p + 1))
    ref = 8 * (steps + 1) * (n_state + p) * 3
    return int(N * per_agent + rec + ref + (1 << 20))


def ring_bytes(n_rows: int, q: int, length: int) -> int:
    return int(8 * n_rows * q * length)


def choose_block(steps: int, max_delay: int, n_rows: int, q: int, budget: int) -> int:
    """Block length B: the whole horizon (T + 1) if its rings fit in ``budget``, else the largest that fits.

    B is capped at :data:`MAX_BLOCK`: longer blocks save nothing measurable (the per-block cost
    is a few loads per agent) and would only hold more memory.
    """
    per_slot = max(8 * n_rows * q, 1)
    L = budget // per_slot
    B = int(L - max_delay)
    return int(max(1, min(steps + 1, B, MAX_BLOCK)))


def estimate_memory(s: MemorySpec) -> int:
    """Peak bytes at the engine's smallest block (it grows its block only into memory that is free)."""
    D = max(int(s.max_delay), int(s.max_protocol_delay))
    q = s.p + s.n_shared
    return int(
        fixed_bytes(s.N, s.steps, s.n_state + s.n_ctrl, q, s.n_state, s.p, s.record_errors, s.n_recorded)
        + ring_bytes(history_rows_bound(s.N), q, D + 1)
        + 8 * 12 * s.N
    )
