"""The step module (simulation/engines/step.py): argument tables by name, the kernel builder, the fma
chains, and the step's expressions against the matrices they stand for. No numba needed."""

import numpy as np
import pytest

from delaysync import Agent, design, make_groups, random_tree
from delaysync.simulation.engines.step import Args, KernelBuilder, Step, lin, names

from conftest import EX1_A, EX1_B, EX1_C, EX1_H, EX1_K


def test_args_are_addressed_by_name():
    a = Args(("x", "int64"), ("W", "f2"), ("crow", "int64"))
    assert a.names() == "x, W, crow"
    assert a.without("crow").names() == "x, W"
    assert a.call(crow="cc") == "x, W, cc"
    assert a.signature() == "void(int64, float64[:, ::1], int64)"
    assert a.bind({"W": 2, "extra": 9}, x=1, crow=3) == (1, 2, 3)
    assert (a + Args(("y", "f1"))).names() == "x, W, crow, y"
    with pytest.raises(ValueError, match="crow"):
        a.bind({"x": 1, "W": 2})
    with pytest.raises(ValueError, match="duplicate"):
        a + Args(("x", "int64"))
    with pytest.raises(ValueError, match="nope"):
        a.without("nope")
    with pytest.raises(ValueError, match="nope"):
        a.call(nope="z")


def test_kernel_builder_indents_by_block():
    b = KernelBuilder("import numpy as np")
    with b.kernel("k", Args(("n", "int64")), fastmath=False):
        b("s = 0")
        with b.block("for i in range(n):"):
            b("s += i\nt = s")
    assert b.text().splitlines() == [
        "import numpy as np",
        "@njit('void(int64)', cache=True, nogil=True, fastmath=False)",
        "def k(n):",
        "    s = 0",
        "    for i in range(n):",
        "        s += i",
        "        t = s",
        "",
    ]


def test_lin_is_a_left_to_right_fma_chain_of_the_nonzero_entries():
    assert lin([0.0, 1.0, -1.0, 0.5], ["a", "b", "c", "d"]) == "fma(0.5, d, fma(-1.0, c, b))"
    assert lin([-1.0, 0.0], ["a", "b"]) == "-a"
    assert lin([2.0], ["a"]) == "2.0 * a"
    assert lin([0.0, 0.0], ["a", "b"]) == "0.0"
    assert names("w", 2) == ["w0", "w1"] and names("w", 2, 1) == ["w0_1", "w1_1"]


def _evaluate(exprs, env):
    scope = dict(env, fma=lambda a, b, c: a * b + c)
    return np.array([eval(e, {}, scope) for e in exprs])  # noqa: S307 - our own generated text


def test_step_expressions_are_the_local_loop():
    """Evaluated (fma as a·b + c), the step's text gives O W and M W + N (ζ̄, ζ̂) to rounding."""
    groups = make_groups(random_tree(3, seed=1), design(Agent(EX1_A, EX1_B, EX1_C), K=EX1_K, H=EX1_H))
    st = Step.of(groups[0])
    rng = np.random.default_rng(0)
    W, z = rng.standard_normal(st.nw), rng.standard_normal(st.q)
    env = {f"w{i}": v for i, v in enumerate(W)} | {f"z{i}": v for i, v in enumerate(z)}
    w, zs = names("w", st.nw), names("z", st.q)
    assert np.allclose(_evaluate(st.outputs(w), env), st.O @ W, rtol=1e-14, atol=1e-14)
    upd = _evaluate(st.update(w, zs[: st.p], zs[st.p :]), env)
    assert np.allclose(upd, st.M @ W + st.N @ z, rtol=1e-13, atol=1e-13)
    assert st.innovation("o0", "y0", "ca") == "(o0 - y0) * ca"
