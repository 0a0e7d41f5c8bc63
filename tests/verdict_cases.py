"""Random verdict cases (issue 17): trees, protocols (generic ones with ρ_network ≥ 1 included) and horizons.

Shared by ``tests/test_verdict_claims.py`` (a bounded number of hypothesis examples) and the campaign
``benchmarks/verdict_campaign.py`` (1 000 and more). A case is drawn from a hypothesis ``data``
object so that hypothesis can shrink it.

Protocols
---------
``p2``        Protocol 2 with the paper's K, H (Example 1).
``p1``        Protocol 1 (full-state) designed by DARE for the Example 1 agent with C = I.
``p3``        Protocol 3 of Example 2 (four heterogeneous models dealt at random).
``scaled``    Protocol 2 in the generic form with F_c scaled by f ∈ [0.5, 2]: ρ_network on both sides of 1.
``hidden``    Protocol 2's generic form plus one controller state η⁺ = λ η + ε ζ̄, u += η, λ ∈ [0.97, 1.08],
              ε ∈ [1e-14, 1e-8]: an unstable (λ ≥ 1) mode so weakly excited that the errors look settled
              at T and diverge by 4T — the overclaim of 0.2.
"""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st

from delaysync import Agent, Exosystem, Tree, design, load_scenario
from delaysync.design.generic import generic_protocol

from conftest import EX1_A, EX1_B, EX1_C, EX1_H, EX1_K

AGENT = Agent(EX1_A, EX1_B, EX1_C)
P2 = design(AGENT, K=EX1_K, H=EX1_H)
EXO = Exosystem(EX1_A, EX1_C, [0.3, 0.1, 0.1])
AGENT_FS = Agent(EX1_A, EX1_B, np.eye(3))
P1 = design(AGENT_FS)
EXO_FS = Exosystem(EX1_A, np.eye(3), [0.3, 0.1, 0.1])
_EX2 = load_scenario("paper-ex2-case1")
P3 = _EX2.design()
KINDS = ("p2", "p1", "p3", "scaled", "hidden")


def scaled(f: float):
    c = P2.controller
    return generic_protocol(AGENT, Ac=c.Ac, B1=c.B1, B2=c.B2, Bz=c.Bz, Fc=c.Fc * f, Hc=c.Hc)


def hidden(lam: float, eps: float):
    """Protocol 2 with one extra controller state η⁺ = λ η + ε ζ̄, u = F_c x_c + η (ρ_network ≥ λ)."""
    c = P2.controller
    nc = c.Ac.shape[0]
    Ac = np.zeros((nc + 1, nc + 1))
    Ac[:nc, :nc], Ac[nc, nc] = c.Ac, lam
    B1 = np.vstack([c.B1, eps * np.ones((1, c.B1.shape[1]))])
    B2 = np.vstack([c.B2, np.zeros((1, c.B2.shape[1]))])
    Bz = np.vstack([c.Bz, np.zeros((1, c.Bz.shape[1]))])
    Fc = np.hstack([c.Fc, np.ones((c.Fc.shape[0], 1))])
    Hc = np.hstack([c.Hc, np.zeros((c.Hc.shape[0], 1))])
    return generic_protocol(AGENT, Ac=Ac, B1=B1, B2=B2, Bz=Bz, Fc=Fc, Hc=Hc)


@st.composite
def trees(draw, max_agents: int = 7):
    n = draw(st.integers(1, max_agents))
    parent = [-1] + [draw(st.integers(0, i - 1)) for i in range(1, n)]
    kap = [0] + [draw(st.integers(0, 8)) for _ in range(1, n)]
    kaph = [0] + [draw(st.one_of(st.integers(0, 8), st.integers(20, 90))) for _ in range(1, n)]
    w = [1.0] + [draw(st.sampled_from([0.3, 0.6, 1.0, 1.7, 2.0])) for _ in range(1, n)]
    return Tree.from_parents(parent, weight=w, delay=kap, protocol_delay=kaph, root_delay=draw(st.integers(0, 4)))


@st.composite
def cases(draw):
    """dict(tree, protocol, exosystem, agents, kind, T, seed, history)."""
    tree = draw(trees())
    kind = draw(st.sampled_from(KINDS))
    agents, exo = None, EXO
    if kind == "p2":
        protocol = P2
    elif kind == "p1":
        protocol, exo = P1, EXO_FS
    elif kind == "p3":
        protocol, exo = P3, _EX2.exosystem
        idx = np.array([draw(st.integers(0, len(_EX2.models) - 1)) for _ in range(tree.n_agents)])
        agents = (_EX2.models, idx)
    elif kind == "scaled":
        protocol = scaled(draw(st.floats(0.5, 2.0)))
    else:
        protocol = hidden(draw(st.floats(0.97, 1.08)), 10.0 ** draw(st.floats(-14, -8)))
    return dict(
        tree=tree,
        protocol=protocol,
        exosystem=exo,
        agents=agents,
        kind=kind,
        T=draw(st.integers(10, 250)),
        seed=draw(st.integers(0, 2**16)),
        history=draw(st.sampled_from(["zero", "initial"])),
    )


def run(case: dict, steps, **kw):
    """simulate() of a case (numpy engine unless told)."""
    from delaysync import simulate

    kw.setdefault("engine", "numpy")
    return simulate(
        case["tree"],
        case["protocol"],
        case["exosystem"],
        steps,
        models=case["agents"],
        seed=case["seed"],
        history=case["history"],
        **kw,
    )
