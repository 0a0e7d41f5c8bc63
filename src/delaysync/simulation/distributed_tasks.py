"""The worker side of a run over a Dask cluster: the tasks :mod:`.distributed` and :mod:`.distributed_counter` submit.

Pure functions of their arguments (so Dask can rerun them on another worker): redraw a slice of
the initial states from a generator state, pick one task's rows, run one forest with the compiled
lane kernels on one thread.
"""

from __future__ import annotations

import numpy as np

__all__ = ["draw_task", "pick", "forest_task", "preload", "warm"]


def draw_task(state, rows: int, n: int, scale: float, task_of_row, n_tasks: int, override):
    """Redraw one slice of the initial states from the generator's ``state``; rows per task."""
    rng = np.random.default_rng()
    rng.bit_generator.state = state
    x = rng.standard_normal((rows, n))
    if scale != 1.0:
        with np.errstate(over="ignore"):
            np.multiply(x, scale, out=x)
    for r, vec in (override or {}).items():
        x[r] = vec
    # one stable grouping (a radix sort of the small task numbers) instead of a mask pass per task:
    # each task's rows stay in increasing order
    order = np.argsort(task_of_row, kind="stable")
    ends = np.cumsum(np.bincount(task_of_row, minlength=n_tasks)[:n_tasks])
    x = x[order]
    return [x[a:b] for a, b in zip(np.concatenate(([0], ends[:-1])), ends)]


def pick(parts, t: int):
    return parts[t]


_WORKER_KERNELS: dict = {}


def preload() -> None:
    """Import what a forest task runs (the forest engine, the lane kernels' module, numba) on this worker."""
    from .engines import subtree  # noqa: F401
    from .engines.compiled import lanes  # noqa: F401
    from .engines.compiled.common import numba

    if numba is not None and numba.get_num_threads() != 1:
        numba.set_num_threads(1)


def warm(models, hetero: bool, nsig: int, forest=None) -> None:
    """Load the lane kernels of ``models`` (and import the forest engine) on this worker, ahead of its first forest.

    ``forest`` (``(common, fa, x0_parts)`` of a tiny forest with the run's array types, or None)
    is run once, so that every compiled helper a forest calls (schedules, sweeps: ≈ 0.35 s of
    loads from numba's cache) is loaded before the first chunk, not inside it.
    """
    from ..closedloop import Group
    from .engines.compiled import lanes as compiled_lanes

    preload()  # (the forest engine imported now: the first forest task need not)
    compiled_lanes.get_kernel([Group(a, k, np.zeros(0, np.int64)) for a, k in models], hetero, nsig)
    if forest is not None:
        forest_task(*forest, None)


def _forest_reads(fa: dict) -> tuple[np.ndarray, np.ndarray]:
    """(κ_ir, ext) of a forest: as sent, or rebuilt from its roots alone (what the driver sends for a
    chunk: κ_ir of the roots and ext of the agents whose parent is outside, a few per subtree).

    κ_ir of an agent inside is its parent's plus its own κ (parents come first): integers, exact.
    """
    if "pd" in fa:
        return fa["pd"], fa["ext"]
    from .engines.compiled.common import numba

    parent = fa["parent"]
    ext = np.full(parent.size, -1, parent.dtype)
    ext[fa["outside"]] = fa["ext_out"]
    if fa["tree_root"]:
        ext[0] = -2
    pd = np.empty(parent.size, np.int64)
    _kernels(numba)["path_delays"](parent, fa["delay"], fa["roots"], fa["root_pd"], pd)
    return pd, ext


_KERNELS: dict = {}


def _kernels(numba) -> dict:
    if not _KERNELS:

        @numba.njit(cache=True, nogil=True)
        def path_delays(parent, delay, roots, root_pd, out):
            for j in range(roots.size):
                out[roots[j]] = root_pd[j]
            for j in range(parent.size):
                if parent[j] >= 0:
                    out[j] = out[parent[j]] + delay[j]

        _KERNELS["path_delays"] = path_delays
    return _KERNELS


def _initial_states(X: list, gid, M: int, ns: list):
    """``init(idx, out)`` of a forest of M agents: x_i(0) into ``out[:, :n]`` (the rest left as it is, 0).

    ``X[g]`` holds group g's rows of this forest in increasing local index (one group: all of them).
    """
    if gid is None:
        x, n = X[0], ns[0]

        def init(idx, out):
            out[:, :n] = np.take(x, idx, axis=0)  # np.take: 3x fancy indexing on rows read scattered

        return init
    gid = np.asarray(gid)
    rank = np.empty(M, np.int64)  # each agent's row among its group's
    for gi in range(len(X)):
        sel = np.flatnonzero(gid == gi)
        rank[sel] = np.arange(sel.size)

    def init(idx, out):
        gl = gid[idx]
        for gi, x in enumerate(X):
            sel = np.flatnonzero(gl == gi)
            if sel.size:
                out[sel, : ns[gi]] = np.take(x, rank[idx[sel]], axis=0)

    return init


def forest_task(common: dict, fa: dict, x0_parts, top_result):
    """Run one forest on a worker (one thread: the workers fill the cores)."""
    from ..closedloop import Group
    from .engines import subtree
    from .engines.compiled import lanes as compiled_lanes
    from .engines.compiled.common import numba

    if numba.get_num_threads() != 1:
        numba.set_num_threads(1)
    groups = [Group(a, k, np.zeros(0, np.int64)) for a, k in common["models"]]
    kern = compiled_lanes.get_kernel(groups, common["hetero"], common["nsig"])
    T = common["T"]
    n_rec = common["n_rec"]
    states = np.full((T + 1, n_rec, common["n_max"]), np.nan) if n_rec else np.zeros((0, 0, 0))
    p = groups[0].agent.p
    outputs = np.empty((T + 1, n_rec, p)) if n_rec else np.zeros((0, 0, 0))
    st = subtree.Setting(
        T,
        common["D"],
        common["q"],
        common["nwmax"],
        kern,
        common["ref"],
        common["exo"],
        common["root_reads"],
        common["init_hist"],
        common["record_errors"],
        states,
        outputs,
        1,
        subtree.PIECE_AGENTS,
    )
    ids = fa.get("ids")  # the top's (its rows go out by global id); a chunk's ids stay with the driver
    pd, ext = _forest_reads(fa)
    M = pd.size
    gid = fa["gid"]
    # initial states: the draws' rows of this task, in increasing global index within each group;
    # a piece takes its agents' x_i(0) from them as one process does (the controller part stays 0)
    X = []
    for gi in range(len(common["models"])):
        mine = [x for x, g_ in zip(x0_parts, common["draw_groups"]) if g_ == gi]
        X.append(mine[0] if len(mine) == 1 else np.concatenate(mine) if mine else None)
    init = _initial_states(X, gid, M, [a.n for a, _ in common["models"]])

    w = fa["weight"]
    weight = np.broadcast_to(np.float64(w[1]), (M,)) if isinstance(w, tuple) else w
    inflows = []
    if fa["need"].size:
        rows = top_result["rows"]
        inflows = [rows[int(u)] for u in fa["need"]]
    f = subtree.Forest(
        fa["parent"],
        fa["delay"],
        fa["protocol_delay"],
        weight,
        pd,
        gid,
        init,
        ext,
        inflows,
        None,
        fa["rec"],
    )
    keep = fa["keep_out"]
    if keep is not None:
        f.keep_out = keep
    ef, m, errors, rows_out, _ = subtree.run_forest(f, st)
    out = {"ids": ids, "ef": ef, "m": m, "errors": errors, "states": states, "outputs": outputs}
    if keep is not None:
        out["rows"] = {int(ids[k]): r for k, r in rows_out.items()}
    return out
