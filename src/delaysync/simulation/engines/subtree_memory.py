"""Memory of the subtree engine (:mod:`.subtree`), computed without numba (estimates come first)."""

from __future__ import annotations

from .base import MemorySpec

__all__ = [
    "PIECE_AGENTS",
    "PIECE_BYTES_PER_AGENT",
    "PLANNED_BYTES_PER_AGENT",
    "DRIVER_BYTES_PER_AGENT",
    "INFLOW_ROWS_BOUND",
    "estimate_memory",
]

#: agents per piece: big enough that the kernels' start-up per piece is small against its work
PIECE_AGENTS = 1 << 20
#: bytes per agent of one piece in flight (lane schedule, kernel arrays, W, CSR): an upper bound (≈ 300
#: measured); 640 until the lane kernels stopped allocating per-agent recording and saved-history
#: rows, when the whole estimate came to 1.59× the measured peak at 10⁶ agents (1.43× now)
PIECE_BYTES_PER_AGENT = 560
#: bytes per agent of the next piece, planned while one runs (schedule, ring bases, parameters; its
#: initial states are counted apart): an upper bound, ≈ 50 measured at 10⁷ agents (peak 1.04 → 1.17 GB)
PLANNED_BYTES_PER_AGENT = 160
#: bytes per agent kept by the driver besides the initial states: parent 4, κ and κ̂ 2, final
#: error 8, κ_ir 4, preorder position, agent and last child 12, the model groups' index 8
DRIVER_BYTES_PER_AGENT = 38
#: full-horizon inflow rows assumed held at once (the tree's depth bounds them; a random recursive
#: tree of 10⁹ agents has depth ≈ 60, a path needs one)
INFLOW_ROWS_BOUND = 256


def estimate_memory(s: MemorySpec, piece: int | None = None) -> int:
    """Peak bytes of a subtree run: driver arrays per agent, the pieces in flight, the inflow rows.

    With more than one piece the next is planned (its schedule, parameters and initial states,
    :data:`PLANNED_BYTES_PER_AGENT`) while the current one runs.
    """
    piece = min(PIECE_AGENTS if piece is None else int(piece), s.N)
    D = max(int(s.max_delay), int(s.max_protocol_delay))
    q = s.p + s.n_shared
    row = 8 * q * (D + s.steps + 1)
    per_agent = DRIVER_BYTES_PER_AGENT + 8 * (s.n_state + 1)  # + 8: the initial states' draw
    rec = 8 * ((s.steps + 1) * (s.N if s.record_errors else 0) + (s.steps + 1) * s.n_recorded * (s.n_state + s.p))
    rec_piece = 8 * (s.steps + 1) * piece if s.record_errors else 0
    per_piece = PIECE_BYTES_PER_AGENT + 8 * (s.n_state + s.n_ctrl)
    # the next piece, planned while this one runs: its schedule, parameters and initial states
    ahead = (PLANNED_BYTES_PER_AGENT + 8 * (s.n_state + s.n_ctrl)) * min(piece, s.N - piece) if s.N > piece else 0
    flight = piece * per_piece + ahead + rec_piece + INFLOW_ROWS_BOUND * row
    return int(s.N * per_agent + rec + flight + 8 * 64 * (s.steps + 1) + (1 << 22))
