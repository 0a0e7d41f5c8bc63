"""What the two time-major numpy engines share (:mod:`.numpy_engine`, :mod:`.numpy_links`): the layout
group by group, the initial states and the recordings. The step itself is :mod:`.step`'s array form.
"""

from __future__ import annotations

import numpy as np

from .base import EngineInput

__all__ = ["Recorder", "group_layout", "initial_W", "report_progress"]


def group_layout(tree, groups):
    """(perm, pos, par_node, bounds): agents group by group (perm: internal index of each column,
    pos its inverse), each agent's parent node (0: the exosystem, else column + 1), the groups' columns."""
    perm = np.concatenate([g.index for g in groups]).astype(np.int64)
    N = perm.size
    pos = np.empty(N, np.int64)
    pos[perm] = np.arange(N)
    parent = tree.parent[perm]
    par_node = np.where(parent >= 0, pos[np.maximum(parent, 0)] + 1, 0)  # node 0 = exosystem
    bounds = np.concatenate([[0], np.cumsum([g.index.size for g in groups])])
    return perm, pos, par_node, bounds


class Recorder:
    """Trajectories of the recorded agents and, if asked, every agent's error norm."""

    def __init__(self, inp: EngineInput, pos, bounds, p: int):
        steps, N, rec_idx = inp.steps, inp.tree.n_agents, inp.rec_idx
        self.groups, self.pos, self.bounds = inp.groups, pos, bounds
        self.n_rec = rec_idx.size
        self.rec_pos = pos[rec_idx] if self.n_rec else rec_idx
        n_max = max(g.agent.n for g in inp.groups)
        self.states = np.full((steps + 1, self.n_rec, n_max), np.nan) if self.n_rec else None
        self.outputs = np.empty((steps + 1, self.n_rec, p)) if self.n_rec else None
        self.rec_group = np.searchsorted(bounds, self.rec_pos, side="right") - 1 if self.n_rec else None
        self.errors = np.empty((steps + 1, N)) if inp.record_errors else None
        self.tail_from = inp.tail_from
        self.tail = None if inp.tail_from is None else np.full(N, np.nan)  # layout order; NaN: no error yet

    def extra(self) -> dict:
        """``tail_max`` in the tree's internal order, when asked for (:attr:`EngineInput.tail_from`)."""
        return {} if self.tail is None else {"tail_max": self.tail[self.pos]}

    def record(self, k: int, nrm, y, W) -> None:
        if self.tail is not None and k >= self.tail_from:
            np.fmax(self.tail, nrm, out=self.tail)  # fmax: an agent without an error yet (NaN) keeps its max
        if self.errors is not None:
            self.errors[k] = nrm[self.pos]
        if self.n_rec:
            self.outputs[k] = y[:, self.rec_pos].T
            for r, (sp, gi) in enumerate(zip(self.rec_pos, self.rec_group)):
                n_g = self.groups[gi].agent.n
                self.states[k, r, :n_g] = W[gi][:n_g, sp - self.bounds[gi]]


def initial_W(groups, X0) -> list[np.ndarray]:
    """Per group the stacked states W = (x, x_c) (dim, group size) at k = 0: x from X0, x_c = 0."""
    W = []
    for g, x0 in zip(groups, X0):
        w = np.zeros((g.agent.n + g.controller.nc, g.index.size))
        w[: g.agent.n] = x0.T
        W.append(w)
    return W


def report_progress(inp: EngineInput, k: int, tick: int) -> None:
    """``inp.progress(k, T)`` every ``tick`` steps and at T (when the run asked for progress)."""
    if inp.progress is not None and (k % tick == 0 or k == inp.steps):
        inp.progress(k, inp.steps)
