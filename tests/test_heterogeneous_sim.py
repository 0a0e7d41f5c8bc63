"""Protocol 3 end to end: designed from the models and the exosystem only, simulated on
random trees with random delays, output errors y_i(k) − y_r(k − κ_ir) → 0."""

import json

import numpy as np
import pytest

from delaysync import Agent, Exosystem, design_heterogeneous, random_tree, simulate
from delaysync.cli import main
from delaysync.io import builtin_text, load_scenario

from conftest import HAVE_NUMBA


def rot(th):
    return np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])


def blkdiag(*Ms):
    n = sum(M.shape[0] for M in Ms)
    m = sum(M.shape[1] for M in Ms)
    out = np.zeros((n, m))
    i = j = 0
    for M in Ms:
        out[i : i + M.shape[0], j : j + M.shape[1]] = M
        i, j = i + M.shape[0], j + M.shape[1]
    return out


J1 = np.array([[1.0, 1.0], [0.0, 1.0]])


def pool_siso():
    """Single-output models with different structure."""
    chain3 = Agent([[0, 1, 0], [0, 0, 1], [0, 0, 0]], [[0], [0], [1]], [[1, 0, 0]], name="chain3")  # order 3
    paper_a = Agent(
        [[0, 0, 1, 0], [0, 0, 0, 1], [0, 2, 1, 1], [1, 1, 1, 0]],
        [[0, 0], [0, 0], [1, 0], [0, 1]],
        [[0, 0, 1, 0]],
        name="order1-zero0",
    )  # order 1, zero at 0, m > p
    Ac = np.array([[0, 1, 0], [0, 0, 1], [0.2, -0.5, 1.1]])
    zero = Agent(Ac, [[0], [0], [1]], [[-0.5, 1, 0]], name="stable-zero")  # zero at 0.5, order 2
    nonsq = Agent(
        [[1.2, 0.3, 0], [0, 0.7, 1], [0.4, 0, -0.6]], [[1, 0], [0, 1], [1, 1]], [[1, 0, 0]], name="nonsquare-unstable"
    )  # m = 2 > p = 1, an open-loop pole at ~1.2
    partial = Agent(
        [[1, 1, 0], [0, 1, 1], [0, 0, 0.5]], [[0], [0], [1]], [[1, 0, 0]], Cm=[[1, 0, 0]], name="partial-measurement"
    )  # z = first state only
    return [chain3, paper_a, zero, nonsq, partial]


def pool_mimo():
    """Two-output models."""
    dint = Agent(
        blkdiag(J1, J1),
        blkdiag(np.array([[0], [1.0]]), np.array([[0], [1.0]])),
        blkdiag(np.array([[1.0, 0]]), np.array([[1.0, 0]])),
        name="two-double-integrators",
    )
    dint_partial = Agent(dint.A, dint.B, dint.C, Cm=dint.C, name="two-double-integrators-Cm=C")
    rng = np.random.default_rng(5)
    A = rng.standard_normal((4, 4))
    A *= 0.95 / max(abs(np.linalg.eigvals(A)))
    nonsq = Agent(A, rng.standard_normal((4, 3)), rng.standard_normal((2, 4)), name="mimo-m3-p2")
    mixed = Agent(
        blkdiag(np.array([[0, 1, 0], [0, 0, 1], [0, 0, 0]]), np.array([[0.5]])),
        blkdiag(np.array([[0], [0], [1.0]]), np.array([[1.0]])),
        blkdiag(np.array([[1.0, 0, 0]]), np.array([[1.0]])),
        name="orders-3-and-1",
    )
    return [dint, dint_partial, nonsq, mixed]


EXOSYSTEMS = {
    "paper-ex2": (Exosystem([[0, 1, 0], [0, 0, 1], [1, -1, 1]], [[1, 0, 0]], [0.3, 0.1, 0.1]), pool_siso),
    "irrational-oscillator": (Exosystem(rot(np.sqrt(2)), [[1.0, 0.0]], [1.0, 0.5]), pool_siso),
    "ramp-plus-sinusoid": (Exosystem(blkdiag(J1, rot(1.0)), [[1.0, 0, 1.0, 0]], [0.2, 0.05, 1.0, 0.0]), pool_siso),
    "two-outputs": (Exosystem(blkdiag(rot(0.7), J1), [[1.0, 0, 0, 0], [0, 0, 1.0, 0]], [1.0, 0, 0.3, 0.02]), pool_mimo),
    "rank-deficient-Cr": (
        Exosystem(blkdiag(rot(np.sqrt(3)), J1), [[1.0, 0, 1.0, 0], [2.0, 0, 2.0, 0]], [1.0, 0.2, 0.1, 0.01]),
        pool_mimo,
    ),
}


@pytest.mark.parametrize("name", sorted(EXOSYSTEMS))
def test_random_trees_over_a_model_pool_synchronize(name):
    exo, pool = EXOSYSTEMS[name]
    models = pool()
    protocol = design_heterogeneous(models, exo)  # before any network exists
    for ver in protocol.check_models():
        assert ver.tf_deviation < 1e-8 and ver.hidden_spectral_radius < 1
    for trial in range(3):
        seed = 100 * trial + len(name)
        rng = np.random.default_rng(seed)
        N = int(rng.integers(5, 60))
        tree = random_tree(
            N, delay=[0, 15], protocol_delay=[0, 15], root_delay=int(rng.integers(0, 10)), weight=[0.5, 2.0], seed=seed
        )
        which = rng.integers(0, len(models), N)
        which[: len(models)] = np.arange(len(models))[:N]  # every model appears
        T = int(tree.path_delays.max()) + 250 + 40 * tree.depth
        res = simulate(tree, protocol, exo, T, models=(models, which), seed=seed, initial_scale=0.5)
        assert res.error_kind == "output"
        assert res.synchronized, (name, trial, res.message, res.transient_peak)


def test_output_errors_use_path_delays():
    exo, pool = EXOSYSTEMS["ramp-plus-sinusoid"]  # not periodic
    models = pool()[:2]
    protocol = design_heterogeneous(models, exo)
    tree = random_tree(6, delay=[1, 5], protocol_delay=[1, 5], root_delay=3, seed=2)
    which = np.arange(6) % 2
    res = simulate(tree, protocol, exo, 500, models=(models, which), record="all")
    assert res.synchronized
    for r, lab in enumerate(res.recorded_labels):
        kap = int(tree.path_delays[tree.index(lab)])
        right = res.outputs[-1, r] - res.reference_output[500 - kap]
        wrong = res.outputs[-1, r] - res.reference_output[500 - kap - 1]
        assert np.linalg.norm(right) < 1e-8 < 1e-3 < np.linalg.norm(wrong)


@pytest.mark.parametrize("case", [1, 2, 3])
def test_paper_example2_cases_synchronize(case, capsys):
    code = main(["run", f"paper-ex2-case{case}", "--json"])
    d = json.loads(capsys.readouterr().out)
    assert code == 0 and d["synchronized"] and d["max_error_final"] < 1e-12 and d["protocol"] == "heterogeneous"


def test_design_json_has_target_and_precompensators(capsys):
    assert main(["design", "paper-ex2-case3", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    t = d["target"]
    assert t["n_q"] == 3 and np.allclose(t["A"], [[0, 1, 0], [0, 0, 1], [1, -1, 1]])
    assert np.allclose(t["B"], [[0], [0], [1]]) and np.allclose(t["C"], [[1, 0, 0]])
    assert len(d["models"]) == 4
    for m in d["models"]:
        assert set(m["precompensator"]) == {"A_h", "B_h", "C_h", "D_h", "E_h"}
    assert main(["check", "paper-ex2-case3", "--json"]) == 0
    c = json.loads(capsys.readouterr().out)
    assert all(m["tf_deviation"] < 1e-10 and m["hidden_spectral_radius"] < 1 for m in c["models"])


def test_everything_designed_from_the_exosystem_alone(tmp_path, capsys):
    text = builtin_text("paper-ex2-case3")
    start = text.index("[protocol]")
    end = text.index("[simulation]")
    text = text[:start] + text[end:]
    f = tmp_path / "s.toml"
    f.write_text(text)
    sc = load_scenario(f)
    proto = sc.design()
    # Step 1 reproduces the paper's target; the gains come from the DARE
    assert proto.target.n_q == 3 and np.allclose(proto.target.A, [[0, 1, 0], [0, 0, 1], [1, -1, 1]])
    assert proto.method == "dare"
    res = sc.simulate(proto, steps=300)
    assert res.synchronized


def _hetero_scenario(models_toml, exo="A = [[0.0, 1.0], [-1.0, 0.0]]\nC = [[1.0, 0.0]]\nx0 = [1.0, 0.0]"):
    return f"""name = "bad"
[exosystem]
{exo}
{models_toml}
[network]
root = 1
edges = [ {{ parent = 1, child = 2, delay = 1 }} ]
"""


CHAIN = "A = [[0.0, 1.0], [0.0, 0.0]]\nB = [[0.0], [1.0]]"


@pytest.mark.parametrize(
    "models, exo, pattern",
    [
        (f"[[models]]\n{CHAIN}\nC = [[-2.0, 1.0]]\n", None, r"R4 failed.*minimum phase.*2\+0j.*no pre-compensator"),
        (f"[[models]]\n{CHAIN}\nC = [[1.0, 1.0]]\n", None, r"R4 failed.*-1\+0j"),
        (f"[[models]]\n{CHAIN}\nC = [[1.0, 0.0], [0.0, 1.0]]\n", None, r"2 outputs; the exosystem has 1"),
        (
            "[[models]]\nA = [[1.0, 0.0], [0.0, 0.5]]\nB = [[1.0], [0.0]]\nC = [[1.0, 1.0]]\nCm = [[0.0, 1.0]]\n",
            None,
            r"R5|detectable",
        ),
        (
            f"[[models]]\n{CHAIN}\nC = [[1.0, 0.0]]\n",
            "A = [[1.5]]\nC = [[1.0]]\nx0 = [1.0]",
            r"exosystem\.A has eigenvalues outside",
        ),
        (
            f"[[models]]\n{CHAIN}\nC = [[1.0, 0.0]]\n",
            "A = [[1.0, 0.0], [0.0, -1.0]]\nC = [[1.0, 0.0]]\nx0 = [1.0, 1.0]",
            r"not observable",
        ),
    ],
)
def test_rejections_exit_2_with_the_requirement(tmp_path, capsys, models, exo, pattern):
    import re

    f = tmp_path / "s.toml"
    f.write_text(_hetero_scenario(models, exo) if exo else _hetero_scenario(models))
    code = main(["run", str(f)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "\n" not in err and re.search(pattern, err), err


def test_non_right_invertible_agent_is_rejected(tmp_path, capsys):
    models = (
        "[[models]]\nA = [[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]]\nB = [[0.0], [0.0], [1.0]]\n"
        "C = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]\n"
    )
    exo = "A = [[1.0, 0.0], [0.0, 1.0]]\nC = [[1.0, 0.0], [0.0, 1.0]]\nx0 = [1.0, 2.0]"
    f = tmp_path / "s.toml"
    f.write_text(_hetero_scenario(models, exo))
    code = main(["run", str(f)])
    err = capsys.readouterr().err
    assert code == 2 and "R2" in err and "right-invertible" in err


def test_unlabelled_models_with_explicit_edges_are_dealt_in_label_order():
    from delaysync.io import parse_scenario

    text = builtin_text("paper-ex2-case2")
    for labs in ("labels = [1]\n", "labels = [2]\n", "labels = [3, 4]\n", "labels = [5]\n"):
        text = text.replace(labs, "", 1)
    # list the links in another order: dealing must not depend on it
    a = parse_scenario(text)
    e2 = "{ parent = 1, child = 2, delay = 2, protocol_delay = 2 },"
    e5 = "{ parent = 3, child = 5, delay = 2, protocol_delay = 2 },"
    assert e2 in text and e5 in text
    b = parse_scenario(text.replace(e2, "@").replace(e5, e2).replace("@", e5))
    assert b.tree.labels != a.tree.labels  # a different internal order
    for sc in (a, b):
        got = {lab: sc.models[i].name for lab, i in zip(sc.tree.labels, sc.model_index)}
        assert got == {1: "type-a", 2: "type-b", 3: "type-c", 4: "type-d", 5: "type-a"}


@pytest.mark.skipif(not HAVE_NUMBA, reason="needs numba")
@pytest.mark.parametrize(
    "kernel,links",
    [("scalar", None), ("simd", None), ("auto", {"jitter": [0, 2], "loss": 0.1, "seed": 1})],
)
def test_a_pool_with_an_unused_model_gives_the_subsets_bits(monkeypatch, kernel, links):
    """agents = (models, model_index) hands the compiled engine every model of the pool (empty groups for
    the unused ones: one kernel module per pool, not per subset); against a mapping of the agents present."""
    monkeypatch.setenv("DELAYSYNC_KERNEL", kernel)
    sc = load_scenario("paper-ex2-case3")
    proto = sc.design()
    tree = random_tree(9, delay=[1, 5], protocol_delay=[1, 7], seed=2)
    # ideal links: the sweep's 4-model pool (its kernel is shared with the sweep tests), models 1 and 3 unused;
    # lossy links: a pool of two, the second unused (a links kernel of its own: keep it small)
    models = sc.models if links is None else sc.models[:2]
    which = np.array([0, 2, 0, 2, 0, 2, 2, 0, 0]) if links is None else np.zeros(9, dtype=np.int64)
    pooled = simulate(tree, proto, sc.exosystem, 250, models=(models, which), engine="compiled", links=links)
    mapping = {lab: models[which[i]] for i, lab in enumerate(tree.labels)}
    direct = simulate(tree, proto, sc.exosystem, 250, models=mapping, engine="compiled", links=links)
    assert np.array_equal(pooled.max_error, direct.max_error, equal_nan=True)
    assert np.array_equal(pooled.errors_final, direct.errors_final, equal_nan=True)
    assert pooled.verdict == direct.verdict and pooled.rho_network == direct.rho_network
