"""Shared pieces of the benchmarks: the Example 1 problem, a naive per-agent loop, the python-control route.

Run the benchmarks from the repository root, e.g. ``python benchmarks/bench_scale.py``.
"""

from __future__ import annotations

import time

import numpy as np

from delaysync import Agent, Exosystem, design, examples, random_tree
from delaysync.closedloop import local_loop, make_groups
from delaysync.simulation import initial_states as _initial_states

EX1_A, EX1_B, EX1_C, EX1_K, EX1_H = (
    examples.matrix(M) for M in (examples.EX1_A, examples.EX1_B, examples.EX1_C, examples.EX1_K, examples.EX1_H)
)
XR0 = list(examples.XR0)
T_DEFAULT = 200


def example1():
    """(agent, protocol, exosystem) of the paper's Example 1 with its K and H (Protocol 2)."""
    agent = Agent(EX1_A, EX1_B, EX1_C)
    return agent, design(agent, "partial-state", K=EX1_K, H=EX1_H), Exosystem.for_agent(agent, XR0)


def tree_for(N: int, seed: int = 1):
    """Random recursive tree, delays 1–10 (protocol delays the same), κ_1r = 2."""
    return random_tree(N, delay=[1, 10], root_delay=2, seed=seed)


def closed_loop_matrices(protocol):
    """(M, B̄, B̂, O): W⁺ = M W + B̄ ζ̄ + B̂ ζ̂, [y; ξ] = O W for W = [x; x_c]."""
    M, N, O = local_loop(protocol.agent, protocol.controller)
    p = protocol.agent.p
    return M, N[:, :p], N[:, p:], O


def initial_states(tree, protocol, seed=0):
    groups = make_groups(tree, protocol)
    return _initial_states(tree, groups, None, seed, 1.0)[0]


# ------------------------------------------------------------------------------ naive loop
def naive_loop(tree, protocol, exo, steps, X0, n_agents=None):
    """A straightforward per-agent Python loop (small numpy products per agent and step).

    Every agent keeps its whole (y, ξ) history in Python lists. ``n_agents`` runs only the first
    agents in parent-first order (they form a tree of their own), for extrapolating the cost.
    Returns (errors_final over those agents, build seconds, simulate seconds).
    """
    t0 = time.perf_counter()
    N = tree.n_agents if n_agents is None else int(n_agents)
    M, Bbar, Bhat, O = closed_loop_matrices(protocol)
    p = protocol.agent.p
    n = protocol.agent.n
    xr = exo.trajectory(0, steps + 1)
    yr = xr @ exo.C.T
    parent = tree.parent.tolist()
    kap = tree.delay.tolist()
    kaph = tree.protocol_delay.tolist()
    c = tree.coefficients.tolist()
    pd = tree.path_delays.tolist()
    W = [np.concatenate([X0[i], np.zeros(M.shape[0] - n)]) for i in range(N)]
    ys = [[] for _ in range(N)]
    xis = [[] for _ in range(N)]
    zero_xi = np.zeros(O.shape[0] - p)
    t1 = time.perf_counter()
    for k in range(steps + 1):
        for i in range(N):
            out = O @ W[i]
            ys[i].append(out[:p])
            xis[i].append(out[p:])
        if k == steps:
            break
        for i in range(N):
            j = parent[i]
            ky, kx = k - kap[i], k - kaph[i]
            if j < 0:
                ypar = yr[ky] if ky >= 0 else np.zeros(p)
                xipar = zero_xi
            else:
                ypar = ys[j][ky] if ky >= 0 else np.zeros(p)
                xipar = xis[j][kx] if kx >= 0 else zero_xi
            zbar = c[i] * (ys[i][k] - ypar)
            zhat = c[i] * (xis[i][k] - xipar)
            W[i] = M @ W[i] + Bbar @ zbar + Bhat @ zhat
    ef = np.array([np.linalg.norm(W[i][:n] - xr[steps - pd[i]]) if pd[i] <= steps else np.nan for i in range(N)])
    t2 = time.perf_counter()
    return ef, t1 - t0, t2 - t1


def naive_equations_loop(tree, protocol, exo, steps, X0, n_agents=None):
    """The textbook loop: Protocol 2's equations per agent and step, histories in Python lists.

    x⁺ = Ax + Bu, u = −Kχ; x̂⁺ = (A − HC)x̂ − BKζ̂ + Hζ̄; χ⁺ = Ax̂ + (A − BK)χ − Aζ̂ (SPEC §3).
    Returns (errors_final, build seconds, simulate seconds) like :func:`naive_loop`.
    """
    t0 = time.perf_counter()
    N = tree.n_agents if n_agents is None else int(n_agents)
    A, B, C = protocol.agent.A, protocol.agent.B, protocol.agent.C
    K, H = protocol.K, protocol.H
    n = A.shape[0]
    xr = [np.asarray(exo.x0, float)]
    for _ in range(steps):
        xr.append(A @ xr[-1])
    x = [[np.asarray(X0[i], float)] for i in range(N)]
    xh = [[np.zeros(n)] for _ in range(N)]
    chi = [[np.zeros(n)] for _ in range(N)]
    parent = tree.parent.tolist()
    kap, kaph = tree.delay.tolist(), tree.protocol_delay.tolist()
    c = tree.coefficients.tolist()
    t1 = time.perf_counter()
    for k in range(steps):
        for i in range(N):
            j = parent[i]
            ky, kx = k - kap[i], k - kaph[i]
            if j < 0:
                ypar = C @ xr[ky] if ky >= 0 else np.zeros(C.shape[0])
                chipar = np.zeros(n)
            else:
                ypar = C @ x[j][ky] if ky >= 0 else np.zeros(C.shape[0])
                chipar = chi[j][kx] if kx >= 0 else np.zeros(n)
            zbar = c[i] * (C @ x[i][k] - ypar)
            zhat = c[i] * (chi[i][k] - chipar)
            u = -K @ chi[i][k]
            xh[i].append(A @ xh[i][k] - B @ K @ zhat + H @ (zbar - C @ xh[i][k]))
            chi[i].append(A @ chi[i][k] + B @ u + A @ xh[i][k] - A @ zhat)
            x[i].append(A @ x[i][k] + B @ u)
    pd = tree.path_delays
    ef = np.array([np.linalg.norm(x[i][steps] - xr[steps - pd[i]]) if pd[i] <= steps else np.nan for i in range(N)])
    t2 = time.perf_counter()
    return ef, t1 - t0, t2 - t1


# ------------------------------------------------------------------------ python-control route
def control_route(tree, protocol, exo, steps, X0):
    """The whole closed loop as one discrete StateSpace, delays as shift registers; forced_response.

    State: [x_r; W_1 … W_N; delay registers]. A link with delay κ ≥ 1 gets κ registers per
    channel component (s_1⁺ = sender, s_j⁺ = s_{j−1}, so s_κ(k) = sender(k − κ)); zero history.
    Returns (errors_final, build seconds, simulate seconds).
    """
    import control

    t0 = time.perf_counter()
    M, Bbar, Bhat, O = closed_loop_matrices(protocol)
    N = tree.n_agents
    n = protocol.agent.n
    nw = M.shape[0]
    p = protocol.agent.p
    nxi = O.shape[0] - p
    kap, kaph = tree.delay, tree.protocol_delay
    if np.any(kap[1:] < 1) or np.any(kaph[1:] < 1) or kap[0] < 1:
        raise ValueError("control_route: delays must be ≥ 1")
    nx = n + N * nw + p * int(kap.sum()) + nxi * int(kaph[1:].sum())
    A = np.zeros((nx, nx))
    x0 = np.zeros(nx)
    Ar = exo.A
    A[:n, :n] = Ar
    x0[:n] = exo.x0
    wofs = n + nw * np.arange(N)
    nxt = n + N * nw

    def chain(src_rows, dim, length):
        """Registers for one channel; src_rows (dim, nx) gives the sender's value; returns the last register's slice."""
        nonlocal nxt
        first = nxt
        A[first : first + dim, :] += src_rows
        for j in range(1, length):
            A[first + j * dim : first + (j + 1) * dim, first + (j - 1) * dim : first + j * dim] = np.eye(dim)
        nxt += dim * length
        return slice(first + (length - 1) * dim, first + length * dim)

    Oy, Ox = O[:p], O[p:]
    for i in range(N):
        w = slice(wofs[i], wofs[i] + nw)
        x0[wofs[i] : wofs[i] + n] = X0[i]
        A[w, w] += M
        c = tree.coefficients[i]
        # ζ̄ = c (y_i − y_p(k − κ)),  ζ̂ = c (ξ_i − ξ_p(k − κ̂))
        A[w, w] += c * (Bbar @ Oy + Bhat @ Ox)
        src = np.zeros((p, nx))
        if i == 0:
            src[:, :n] = exo.C
        else:
            j = tree.parent[i]
            src[:, wofs[j] : wofs[j] + nw] = Oy
        sy = chain(src, p, int(kap[i]))
        A[w, sy] -= c * Bbar
        if i > 0:
            j = tree.parent[i]
            srx = np.zeros((nxi, nx))
            srx[:, wofs[j] : wofs[j] + nw] = Ox
            sx = chain(srx, nxi, int(kaph[i]))
            A[w, sx] -= c * Bhat
    # outputs: every agent's x and the reference x_r
    Cout = np.zeros((n * (N + 1), nx))
    Cout[:n, :n] = np.eye(n)
    for i in range(N):
        Cout[n * (i + 1) : n * (i + 2), wofs[i] : wofs[i] + n] = np.eye(n)
    sys = control.ss(A, np.zeros((nx, 1)), Cout, np.zeros((Cout.shape[0], 1)), True)
    t1 = time.perf_counter()
    res = control.forced_response(sys, T=np.arange(steps + 1), U=np.zeros((1, steps + 1)), X0=x0)
    Y = np.asarray(res.outputs)
    xr = Y[:n]
    pd = tree.path_delays
    ef = np.array(
        [
            np.linalg.norm(Y[n * (i + 1) : n * (i + 2), steps] - xr[:, steps - pd[i]]) if pd[i] <= steps else np.nan
            for i in range(N)
        ]
    )
    t2 = time.perf_counter()
    return ef, t1 - t0, t2 - t1


def flops_and_bytes(protocol, tree=None, block: int | None = None):
    """Per agent-step: floating-point operations of the compiled kernel and bytes it moves.

    Flops: the non-zero products and sums of [y; ξ] = O W and W⁺ = [M B̄ B̂][W; ζ̄; ζ̂] (×1 and
    ×(−1) cost no product), the input differences, and the error norm. Bytes (compiled engine):
    its (y, ξ) ring write for agents with children, the parent ring read, and the state and
    per-agent parameters loaded/stored once per block.
    """
    M, Bbar, Bhat, O = closed_loop_matrices(protocol)
    U = np.hstack([M, Bbar, Bhat])

    def cost(mat):
        nz = mat != 0
        mults = int(np.count_nonzero(nz & (np.abs(mat) != 1.0)))
        adds = int(sum(max(0, r - 1) for r in nz.sum(axis=1)))
        return mults + adds

    q, nw, n = O.shape[0], M.shape[0], protocol.agent.n
    flops = cost(O) + cost(U) + 2 * q + 3 * n + 1
    frac_parents = 0.5
    if tree is not None and tree.n_agents > 1:
        frac_parents = np.count_nonzero(np.bincount(tree.parent[1:], minlength=tree.n_agents)) / tree.n_agents
    B = 20 if block is None else block
    bytes_ = 8 * q * frac_parents + 8 * q * frac_parents + (2 * 8 * nw + 8 * 8) / B
    time_major = 190  # the figure for any engine that sweeps all agents once per step
    return {
        "flops": flops,
        "bytes_compiled": float(bytes_),
        "bytes_time_major": time_major,
        "parents": frac_parents,
        "block": B,
    }


def memory_bandwidth(nbytes: int = 512 * 2**20) -> float:
    """Copy bandwidth of this machine (read + write bytes per second, one numpy copy)."""
    a = np.ones(nbytes // 8)
    b = np.empty_like(a)
    best = 0.0
    for _ in range(3):
        t = time.perf_counter()
        np.copyto(b, a)
        best = max(best, 2 * a.nbytes / (time.perf_counter() - t))
    return best
