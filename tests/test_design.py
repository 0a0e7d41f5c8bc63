import inspect

import numpy as np
import pytest

from delaysync import Agent, DesignError, design
from delaysync.models import spectral_radius

from conftest import EX1_H, EX1_K, random_assumption1_agent


def test_design_takes_agent_models_only(ex1_agent):
    from delaysync import random_tree
    from delaysync.design import design_heterogeneous

    banned = {
        "tree",
        "network",
        "graph",
        "G",
        "N",
        "n",
        "n_agents",
        "agents",
        "delay",
        "delays",
        "kappa",
        "protocol_delay",
        "root_delay",
        "weights",
        "edges",
    }
    for fn in (design, design_heterogeneous):
        params = inspect.signature(fn).parameters
        assert not set(params) & banned, fn.__name__
        assert not any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())  # no **kw door either
    tree = random_tree(3, seed=0)
    with pytest.raises(DesignError, match=r"design\(\) takes an Agent .*not Tree"):
        design(tree)
    with pytest.raises(DesignError, match=r"design\(\) takes an Agent .*not DiGraph"):
        design(tree.to_networkx())
    with pytest.raises(DesignError, match=r"design_heterogeneous\(\) takes Agent models .*got Tree"):
        design_heterogeneous([ex1_agent, tree], None)


def test_auto_picks_protocol_1_for_full_state_and_2_otherwise(ex1_agent):
    fs = design(Agent(ex1_agent.A, ex1_agent.B, np.eye(3)))
    assert fs.kind == "full-state" and fs.H is None and fs.controller.nc == 3
    ps = design(ex1_agent)
    assert ps.kind == "partial-state" and ps.controller.nc == 6
    for p in (fs, ps):
        assert spectral_radius(p.agent.A - p.agent.B @ p.K) < 1
    assert spectral_radius(ex1_agent.A - ps.H @ ex1_agent.C) < 1
    with pytest.raises(DesignError, match="full-state coupling needs C = I"):
        design(ex1_agent, "full-state")


def test_generic_form_of_protocol_2_is_the_papers_formula(ex1_agent):
    p = design(ex1_agent, K=EX1_K, H=EX1_H)
    A, B, C, K, H = ex1_agent.A, ex1_agent.B, ex1_agent.C, p.K, p.H
    g = p.controller
    rng = np.random.default_rng(1)
    xh, chi, zb, zh = rng.standard_normal(3), rng.standard_normal(3), rng.standard_normal(1), rng.standard_normal(3)
    xc = np.concatenate([xh, chi])
    nxt = g.Ac @ xc + g.B1 @ zb + g.B2 @ zh
    xh1 = A @ xh - B @ K @ zh + H @ (zb - C @ xh)
    chi1 = A @ chi + B @ (-K @ chi) + A @ xh - A @ zh
    assert np.allclose(nxt, np.concatenate([xh1, chi1]), atol=1e-14)
    assert np.allclose(g.Fc @ xc, -K @ chi) and np.allclose(g.Hc @ xc, chi)


def test_user_gains_are_checked_and_the_error_gives_the_spectral_radius(ex1_agent):
    with pytest.raises(DesignError, match=r"A − BK .*not Schur stable: spectral radius 1 ≥ 1"):
        design(ex1_agent, K=[[0.0, 0.0, 0.0]], H=EX1_H)
    with pytest.raises(DesignError, match=r"A − HC .*spectral radius"):
        design(ex1_agent, K=EX1_K, H=[[0.0], [0.0], [0.0]])
    with pytest.raises(DesignError, match=r"matrix protocol\.K has 2 rows, expected 1"):
        design(ex1_agent, K=np.ones((2, 3)))
    with pytest.raises(DesignError, match=r"matrix protocol\.H must hold numbers, not strings"):
        design(ex1_agent, K=EX1_K, H=[["1"], ["2"], ["3"]])
    with pytest.raises(DesignError, match=r"matrix protocol\.Q_H has 2 rows, expected 3"):
        design(ex1_agent, Q_H=np.eye(2))


def test_pole_placement(ex1_agent):
    p = design(ex1_agent, method="place", poles_K=[0.1, 0.2, 0.3], poles_H=[0.4, 0.5, 0.6])
    assert np.allclose(np.sort(np.linalg.eigvals(ex1_agent.A - ex1_agent.B @ p.K).real), [0.1, 0.2, 0.3])
    assert np.allclose(np.sort(np.linalg.eigvals(ex1_agent.A - p.H @ ex1_agent.C).real), [0.4, 0.5, 0.6])
    with pytest.raises(DesignError, match="poles_K"):
        design(ex1_agent, method="place")


def test_dare_on_random_marginal_agents():
    rng = np.random.default_rng(3)
    for _ in range(30):
        a = random_assumption1_agent(rng)
        p = design(a)
        assert spectral_radius(a.A - a.B @ p.K) < 1 and spectral_radius(a.A - p.H @ a.C) < 1


def test_exports(ex1_protocol):
    d = ex1_protocol.to_dict()
    assert set(d["generic"]) == {"Ac", "B1", "B2", "Bz", "Fc", "Hc"}
    control = pytest.importorskip("control")
    ss = ex1_protocol.to_statespace()
    assert isinstance(ss, control.StateSpace) and ss.nstates == 6 and ss.ninputs == 1 + 3 + 3
