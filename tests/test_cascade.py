"""The exact cascade certificate: rho_network, the all-networks certificate, the per-hop gain (issue 9)."""

import numpy as np
import pytest

from delaysync import Agent, Exosystem, GenericController, Tree, design, path_tree, simulate
from delaysync.analysis import closed_loop_matrix
from delaysync.analysis.cascade import C_MAX, all_networks_certificate, hop_gain, local_loops, rho_network
from delaysync.analysis.horizon import information_horizon
from delaysync.closedloop import local_loop, make_groups
from delaysync.io.scenario import load_scenario

from conftest import EX1_A, EX1_B, EX1_C, EX1_H, EX1_K

AGENT = Agent(EX1_A, EX1_B, EX1_C)
PROTOCOL = design(AGENT, K=EX1_K, H=EX1_H)
EXO = Exosystem(EX1_A, EX1_C, [0.3, 0.1, 0.1])


# ------------------------------------------------------------------ the full delayed loop, by hand
def delayed_error_matrix(tree, A, B, C, K, H=None):
    """The delayed closed loop of Protocol 1 (H None) or 2 with y_r ≡ 0, written from the paper.

    State: per agent x_i, (x̂_i), χ_i; per non-root link the delay lines y_p(k−1..k−κ_i) and
    χ_p(k−1..k−κ̂_i). Protocol 2: x⁺ = Ax − BKχ, x̂⁺ = (A − HC)x̂ − BKζ̂ + Hζ̄,
    χ⁺ = Ax̂ + (A − BK)χ − Aζ̂; Protocol 1: χ⁺ = (A − BK)χ + Aζ̄ − Aζ̂ with C = I;
    ζ̄ = c(Cx − y_p(k − κ)), ζ̂ = c(χ − χ_p(k − κ̂)), c = 1/2 (root) or a/(2 + a).
    """
    n, p = A.shape[0], C.shape[0]
    labels = list(tree.labels)
    parent = {ch: (par, w, d, pd) for par, ch, w, d, pd in tree.edges()}
    blocks, size = {}, 0

    def add(name, dim):
        nonlocal size
        blocks[name] = (size, dim)
        size += dim

    for i in labels:
        add(("x", i), n)
        if H is not None:
            add(("xh", i), n)
        add(("chi", i), n)
    for i in labels[1:]:
        _, _, d, pd = parent[i]
        for s in range(1, d + 1):
            add(("ybuf", i, s), p)
        for s in range(1, pd + 1):
            add(("cbuf", i, s), n)
    J = np.zeros((size, size))

    def put(row, col, mat):
        r, dr = blocks[row]
        c, dc = blocks[col]
        J[r : r + dr, c : c + dc] += mat

    for i in labels:
        if i == tree.root:
            c, ypar, cpar = 0.5, [], []  # y_r ≡ 0, ξ_0 ≡ 0
        else:
            par, w, d, pd = parent[i]
            c = w / (2 + w)
            ypar = [(("x", par), C)] if d == 0 else [(("ybuf", i, d), np.eye(p))]
            cpar = [(("chi", par), np.eye(n))] if pd == 0 else [(("cbuf", i, pd), np.eye(n))]
        # ζ̄ = c C x_i − c y_par ; ζ̂ = c χ_i − c χ_par, as lists of (block, coefficient)
        zbar = [(("x", i), c * C)] + [(b, -c * m) for b, m in ypar]
        zhat = [(("chi", i), c * np.eye(n))] + [(b, -c * m) for b, m in cpar]
        put(("x", i), ("x", i), A)
        put(("x", i), ("chi", i), -B @ K)
        if H is None:
            put(("chi", i), ("chi", i), A - B @ K)
            for b, m in zbar:
                put(("chi", i), b, A @ m)
            for b, m in zhat:
                put(("chi", i), b, -A @ m)
        else:
            put(("xh", i), ("xh", i), A - H @ C)
            for b, m in zhat:
                put(("xh", i), b, -B @ K @ m)
            for b, m in zbar:
                put(("xh", i), b, H @ m)
            put(("chi", i), ("xh", i), A)
            put(("chi", i), ("chi", i), A - B @ K)
            for b, m in zhat:
                put(("chi", i), b, -A @ m)
        if i != tree.root:
            par, _, d, pd = parent[i]
            for s in range(1, d + 1):
                put(("ybuf", i, s), ("x", par) if s == 1 else ("ybuf", i, s - 1), C if s == 1 else np.eye(p))
            for s in range(1, pd + 1):
                put(("cbuf", i, s), ("chi", par) if s == 1 else ("cbuf", i, s - 1), np.eye(n))
    return J


def _random_tree(rng, n_max=6, max_delay=4):
    n = int(rng.integers(2, n_max + 1))
    parent = [-1] + [int(rng.integers(0, i)) for i in range(1, n)]
    w = rng.uniform(0.2, 1.5, n)
    return Tree.from_parents(
        parent,
        weight=w,
        delay=rng.integers(0, max_delay + 1, n),
        protocol_delay=rng.integers(0, max_delay + 1, n),
        root_delay=int(rng.integers(0, 3)),
    )


def _full_state_agent(rng, n=3):
    """A diagonalisable A with a rotation on the unit circle and stable modes (Assumption 1)."""
    th = rng.uniform(0.2, 2.5)
    J = np.zeros((n, n))
    J[:2, :2] = [[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]]
    for k in range(2, n):
        J[k, k] = rng.uniform(-0.8, 0.8)
    T = rng.standard_normal((n, n)) + 2 * np.eye(n)
    A = T @ J @ np.linalg.inv(T)
    return Agent(A, rng.standard_normal((n, 2)), np.eye(n))


@pytest.mark.parametrize("seed", range(8))
def test_rho_network_equals_the_full_delayed_matrix_protocol_2(seed):
    rng = np.random.default_rng(seed)
    tree = _random_tree(rng)
    J = delayed_error_matrix(tree, EX1_A, EX1_B, EX1_C, EX1_K, EX1_H)
    rho_full = float(np.max(np.abs(np.linalg.eigvals(J))))
    cert = rho_network(tree, make_groups(tree, PROTOCOL))
    assert abs(rho_full - cert.rho_network) < 1e-8
    assert cert.distinct_local_loops == np.unique(tree.coefficients).size


@pytest.mark.parametrize("seed", range(6))
def test_rho_network_equals_the_full_delayed_matrix_protocol_1(seed):
    rng = np.random.default_rng(100 + seed)
    agent = _full_state_agent(rng)
    pr = design(agent)
    tree = _random_tree(rng)
    J = delayed_error_matrix(tree, agent.A, agent.B, agent.C, pr.K)
    rho_full = float(np.max(np.abs(np.linalg.eigvals(J))))
    cert = rho_network(tree, make_groups(tree, pr))
    assert abs(rho_full - cert.rho_network) < 1e-8
    # and without the separation shortcut: one eigenvalue problem per distinct coefficient
    slow = local_loops(agent, pr.controller, separation=False).radius(np.unique(tree.coefficients)).max()
    assert abs(slow - cert.rho_network) < 1e-10


def test_rho_network_heterogeneous_equals_full_generic_delayed_matrix():
    """Protocol 3: the delayed loop built from the generic form (SPEC §3), not from closedloop.local_loop."""
    sc = load_scenario("paper-ex2-case2")
    pr = sc.design()
    rng = np.random.default_rng(5)
    tree = sc.tree
    tree = Tree.from_parents(
        tree.parent,
        weight=rng.uniform(0.2, 1.5, tree.n_agents),
        delay=tree.delay,
        protocol_delay=tree.protocol_delay,
        root_delay=tree.root_delay,
    )
    groups = make_groups(tree, pr, sc.models_arg())
    model = {}
    for g in groups:
        for i in g.index:
            model[int(i)] = (g.agent, g.controller)
    sizes = [model[i][0].n + model[i][1].nc for i in range(tree.n_agents)]
    p = model[0][0].p
    nxi = model[0][1].n_shared
    off = np.concatenate([[0], np.cumsum(sizes)]).astype(int)
    lines = []  # (child, channel, slot) after the agents
    for i in range(1, tree.n_agents):
        lines += [(i, "y", s) for s in range(1, int(tree.delay[i]) + 1)]
        lines += [(i, "xi", s) for s in range(1, int(tree.protocol_delay[i]) + 1)]
    pos, o = {}, off[-1]
    for key in lines:
        pos[key] = o
        o += p if key[1] == "y" else nxi
    J = np.zeros((o, o))
    c = tree.coefficients
    for i in range(tree.n_agents):
        a, k = model[i]
        xs, cs_ = slice(off[i], off[i] + a.n), slice(off[i] + a.n, off[i + 1])
        # x⁺ = A x + B F_c x_c ; x_c⁺ = A_c x_c + B_1 ζ̄ + B_2 ζ̂ + B_z C^m x
        J[xs, xs] += a.A
        J[xs, cs_] += a.B @ k.Fc
        J[cs_, cs_] += k.Ac
        J[cs_, xs] += k.Bz @ a.Cm
        J[cs_, xs] += c[i] * k.B1 @ a.C
        J[cs_, cs_] += c[i] * k.B2 @ k.Hc
        j = int(tree.parent[i])
        if j < 0:
            continue
        aj, kj = model[j]
        pxs, pcs = slice(off[j], off[j] + aj.n), slice(off[j] + aj.n, off[j + 1])
        d, dh = int(tree.delay[i]), int(tree.protocol_delay[i])
        if d == 0:
            J[cs_, pxs] -= c[i] * k.B1 @ aj.C
        else:
            J[cs_, pos[(i, "y", d)] : pos[(i, "y", d)] + p] -= c[i] * k.B1
            J[pos[(i, "y", 1)] : pos[(i, "y", 1)] + p, pxs] += aj.C
            for s in range(2, d + 1):
                J[pos[(i, "y", s)] : pos[(i, "y", s)] + p, pos[(i, "y", s - 1)] : pos[(i, "y", s - 1)] + p] += np.eye(p)
        if dh == 0:
            J[cs_, pcs] -= c[i] * k.B2 @ kj.Hc
        else:
            J[cs_, pos[(i, "xi", dh)] : pos[(i, "xi", dh)] + nxi] -= c[i] * k.B2
            J[pos[(i, "xi", 1)] : pos[(i, "xi", 1)] + nxi, pcs] += kj.Hc
            for s in range(2, dh + 1):
                J[pos[(i, "xi", s)] : pos[(i, "xi", s)] + nxi, pos[(i, "xi", s - 1)] : pos[(i, "xi", s - 1)] + nxi] += (
                    np.eye(nxi)
                )
    rho_full = float(np.max(np.abs(np.linalg.eigvals(J))))
    assert abs(rho_full - rho_network(tree, groups).rho_network) < 1e-8


def test_separation_is_rejected_for_a_controller_without_it():
    rng = np.random.default_rng(1)
    a = Agent(EX1_A, EX1_B, EX1_C)
    base = PROTOCOL.controller
    ctrl = GenericController(
        base.Ac, base.B1 + 0.3 * rng.standard_normal(base.B1.shape), base.B2, base.Bz, base.Fc, base.Hc
    )
    loops = local_loops(a, ctrl)
    assert not loops.separated
    cs = np.array([0.05, 0.2, 1 / 3, 0.5])
    want = [max(abs(np.linalg.eigvals(loops.M + c * loops.NO))) for c in cs]
    assert np.allclose(loops.radius(cs), want, rtol=0, atol=1e-13)
    assert local_loops(a, base).separated


# ------------------------------------------------------------------ the dense delay-free matrix is off
def test_dense_delay_free_matrix_is_off_by_jordan_chains_on_case3():
    sc = load_scenario("paper-ex1-case3")
    pr = sc.design()
    groups = make_groups(sc.tree, pr)
    triples = [(g.agent, g.controller, g.index) for g in groups]
    dense = float(np.max(np.abs(np.linalg.eigvals(closed_loop_matrix(sc.tree, triples)))))
    exact = rho_network(sc.tree, groups).rho_network
    assert exact == pytest.approx(2 / 3, abs=1e-14)  # (1 − c)·ρ(A), c = 1/3, ρ(A) = 1
    assert 5e-5 < dense - exact < 5e-4  # the measured 1.28e-4
    # the discrepancy is numerical: distinct weights (no repeated loop, no Jordan chain) remove it
    w = 0.5 + 0.15 * np.arange(sc.tree.n_agents)
    t2 = Tree.from_parents(
        sc.tree.parent,
        weight=w,
        delay=sc.tree.delay,
        protocol_delay=sc.tree.protocol_delay,
        root_delay=sc.tree.root_delay,
    )
    g2 = make_groups(t2, pr)
    dense2 = float(
        np.max(np.abs(np.linalg.eigvals(closed_loop_matrix(t2, [(g.agent, g.controller, g.index) for g in g2]))))
    )
    assert abs(dense2 - rho_network(t2, g2).rho_network) < 1e-9


# ------------------------------------------------------------------ decay of long runs
def _tail_rate(e, start, floor):
    k = np.arange(e.size)
    keep = (k >= start) & np.isfinite(e) & (e > floor)
    slope = np.polyfit(k[keep], np.log(e[keep]), 1)[0]
    return float(np.exp(slope)), int(keep.sum())


@pytest.mark.parametrize("case", ["one light link", "tiny weight"])
def test_tail_decay_rate_of_a_long_run_is_rho_network(case):
    if case == "one light link":  # c = 0.048 on one link: ρ_network = 0.952, the next loop 0.77
        tree = Tree.from_parents(
            [-1, 0, 1, 1, 2],
            weight=[1, 0.1, 1, 1.5, 0.6],
            delay=[0, 2, 5, 1, 3],
            protocol_delay=[0, 9, 1, 20, 3],
            root_delay=2,
        )
    else:  # c ≈ 0.0099: ρ ≈ 0.990, slow but stable
        tree = path_tree(2, delay=3, protocol_delay=7, weight=0.02)
    cert = rho_network(tree, make_groups(tree, PROTOCOL))
    res = simulate(tree, PROTOCOL, EXO, 2500, engine="numpy")
    H = information_horizon(tree).horizon
    rate, used = _tail_rate(res.max_error, H + 100, 1e-10 * res.transient_peak)
    assert used > 200
    assert abs(rate - cert.rho_network) < 2e-3
    assert rate < 1.0


# ------------------------------------------------------------------ every tree at once
def test_all_networks_certificate_for_the_paper_designs():
    for name in ("paper-ex1-case1", "paper-ex2-case1"):
        pr = load_scenario(name).design()
        cert = all_networks_certificate(pr)
        assert cert.all_below_one and cert.first_violation is None
        assert cert.rho_limit_c0 == pytest.approx(1.0, abs=1e-9)  # M(0) carries A's (unit-circle) modes
        assert cert.slope_c0 == pytest.approx(1.0, rel=1e-6)  # ρ(M(c)) = 1 − c near 0
        assert cert.rho_max < 1.0
        d = cert.to_dict()
        assert d["points"] >= 2000 and d["c_max"] == C_MAX
        assert cert.closed_form and cert.rho_max_half <= cert.rho_max < 1.0
        assert cert.rho_limit_c1 < 1.0  # infinitely heavy weights: only the c-independent modes remain
    # independent: full eigenvalues at random coefficients never exceed the certified maximum
    rng = np.random.default_rng(0)
    cert = all_networks_certificate(PROTOCOL)
    M, N, O = local_loop(AGENT, PROTOCOL.controller)
    for c in rng.uniform(1e-6, 1.0, 50):
        assert max(abs(np.linalg.eigvals(M + c * N @ O))) <= cert.rho_max + 1e-12


def test_all_networks_certificate_finds_a_violation():
    a = Agent(EX1_A, EX1_B, np.eye(3))
    good = design(a)
    k = good.controller
    bad = GenericController(k.Ac, 5 * k.B1, 5 * k.B2, k.Bz, k.Fc, k.Hc)  # eigenvalues (1 − 5c)·λ(A)
    cert = all_networks_certificate([(a, bad)])
    assert not cert.all_below_one
    assert cert.first_violation == pytest.approx(0.4, abs=2e-3)  # |1 − 5c| ≥ 1 from c = 0.4
    wide = all_networks_certificate(good, c_max=0.99)
    assert wide.all_below_one and wide.c_max == 0.99


def test_hop_gain_is_the_peak_gain_of_one_link():
    control = pytest.importorskip("control")
    c = 1 / 3
    # the link from the parent's (y, ξ) to the child's, written from Protocol 2's equations
    A, B, C, K, H = EX1_A, EX1_B, EX1_C, EX1_K, EX1_H
    Z = np.zeros((3, 3))
    Acl = np.block([[A, Z, -B @ K], [c * H @ C, A - H @ C, -c * B @ K], [Z, A, A - B @ K - c * A]])
    Bcl = -c * np.block([[np.zeros((3, 1)), Z], [H, -B @ K], [np.zeros((3, 1)), -A]])
    Ccl = np.block([[C, np.zeros((1, 6))], [Z, Z, np.eye(3)]])
    want = control.linfnorm(control.ss(Acl, Bcl, Ccl, np.zeros((4, 4)), True))[0]
    assert hop_gain(AGENT, PROTOCOL.controller, c, points=4096) == pytest.approx(want, rel=1e-4)
