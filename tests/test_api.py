"""The public surface: one strict input checker, label-based grouping, exports and deprecations."""

import importlib
import inspect
import re
import sys
import types
import warnings

import numpy as np
import pytest

import delaysync
from delaysync import Agent, DelaysyncError, ModelError, NetworkError, Tree, design_heterogeneous, examples
from delaysync._validate import as_float, as_int, as_matrix, as_vector
from delaysync.closedloop import make_groups


# ------------------------------------------------------------------ the one checker
@pytest.mark.parametrize(
    "value, pattern",
    [
        ([["1"]], r"matrix agent\.B must hold numbers, not strings"),
        ([[True]], r"matrix agent\.B must hold numbers, not booleans"),
        (np.array([["1.0"]]), r"matrix agent\.B must hold numbers, not strings"),
        ([[2**70]], r"matrix agent\.B must hold numbers, not integers beyond 64 bits"),
        ([[10**400]], r"matrix agent\.B must hold numbers, not integers beyond 64 bits"),
        ([[float("nan")]], r"matrix agent\.B has non-finite entries"),
        ([[1.0], [1.0, 2.0]], r"matrix agent\.B must be a list of rows of numbers"),
        ([[]], r"matrix agent\.B is empty"),
    ],
)
def test_as_matrix_is_strict_and_names_the_field(value, pattern):
    with pytest.raises(ModelError, match=pattern):
        as_matrix(value, "agent.B")


def test_agent_refuses_text_entries():
    with pytest.raises(ModelError, match=r"matrix agent\.B must hold numbers, not strings"):
        Agent([[1.0]], [["1"]], [[1.0]])
    assert as_vector([[1], [2]], "x0").tolist() == [1.0, 2.0]
    with pytest.raises(ModelError, match=r"vector exosystem\.x0 must hold numbers, not booleans"):
        as_vector([1, True], "exosystem.x0")


def test_as_int_and_as_float():
    assert as_int(3, "steps", low=0) == 3 and as_int(3.0, "delay", low=0, integral_float=True) == 3
    for bad, pattern in [
        (True, r"steps must be an integer ≥ 0; got True"),
        ("3", r"steps must be an integer ≥ 0"),
        (3.0, r"steps must be an integer ≥ 0; got 3\.0"),
        (-1, r"steps must be ≥ 0; got -1"),
        (2**64, r"steps = \d+ is too large \(beyond 64 bits\)"),
    ]:
        with pytest.raises(DelaysyncError, match=pattern):
            as_int(bad, "steps", low=0)
    with pytest.raises(NetworkError, match=r"network\.agents must be a positive integer; got 0"):
        as_int(0, "network.agents", low=1, error=NetworkError)
    assert as_float(2, "tolerance", positive=True) == 2.0
    for bad in (0, float("inf"), "1e-6", False):
        with pytest.raises(DelaysyncError, match="tolerance must be"):
            as_float(bad, "tolerance", positive=True)
    with pytest.raises(DelaysyncError, match="too large for double precision"):
        as_float(10**400, "tolerance")


# ------------------------------------------------------------------ label → Agent grouping
def test_make_groups_from_a_label_mapping():
    models = examples.example2_models()
    proto = design_heterogeneous(models, examples.example2_exosystem())
    tree = Tree.from_edges([("r", 7), (7, "x"), ("r", 3)])
    by_label = {"r": models[2], 7: models[0], "x": models[2], "3": models[1]}  # "3": as written in a file
    groups = make_groups(tree, proto, by_label)
    got = {tree.labels[i]: g.agent.name for g in groups for i in g.index}
    assert got == {"r": "type-c", 7: "type-a", "x": "type-c", 3: "type-b"}
    assert all(g.controller is proto.controller_for(g.agent) for g in groups)
    assert all(np.all(np.diff(g.index) > 0) for g in groups)  # sorted internal indices
    with pytest.raises(ModelError, match=r"models: node 3 has no model"):
        make_groups(tree, proto, {"r": models[0], 7: models[0], "x": models[0]})
    with pytest.raises(ModelError, match=r"node 'x' is mapped to str, not an Agent"):
        make_groups(tree, proto, {**by_label, "x": "type-c"})
    with pytest.raises(ModelError, match=r"not part of the design"):
        make_groups(tree, proto, {lab: examples.example1_agent() for lab in tree.labels})


def test_tree_lookups():
    t = Tree.from_edges([(1, 2), (2, "b")])
    assert t.index(2) == t.find("2") == 1 and t.find("b") == 2
    with pytest.raises(NetworkError, match="node '2' is not in the network"):
        t.index("2")  # exact labels only
    assert t.find("nope") is None


# ------------------------------------------------------------------ exports and deprecations
def test_public_names_are_exported():
    """Every name in ``__all__`` is the object of that name in its home module: a class or function
    (never a module a shim put in its place), defined inside delaysync, documented, listed once."""
    names = [n for n in delaysync.__all__ if n != "__version__"]
    assert len(names) == len(set(names))
    for name in names:
        obj = getattr(delaysync, name)
        assert isinstance(obj, type) or inspect.isfunction(obj), (name, type(obj))
        assert obj.__name__ == name and obj.__module__.startswith("delaysync."), (name, obj.__module__)
        assert getattr(importlib.import_module(obj.__module__), name) is obj, name
        assert (obj.__doc__ or "").strip(), name
    ns: dict = {}
    exec("from delaysync import *", ns)
    assert set(ns) - {"__builtins__"} == set(delaysync.__all__)
    assert re.fullmatch(r"\d+\.\d+\.\d+", delaysync.__version__)


def test_deprecated_names_warn_and_still_work():
    with pytest.warns(DeprecationWarning, match="HomogeneousProtocol"):
        assert delaysync.Protocol is delaysync.HomogeneousProtocol
    design_pkg = importlib.import_module("delaysync.design")  # (delaysync.design is the function)

    with pytest.warns(DeprecationWarning, match="HomogeneousProtocol"):
        assert design_pkg.Protocol is delaysync.HomogeneousProtocol
    for old, new in [
        ("delaysync.design_heterogeneous", "design_heterogeneous"),
        ("delaysync.heterogeneous", None),
        ("delaysync.structure", None),
        ("delaysync.scenarios", None),
    ]:
        sys.modules.pop(old, None)
        with pytest.warns(DeprecationWarning, match="removed in 0.4"):
            mod = importlib.import_module(old)
        if new:
            assert getattr(mod, new) is importlib.import_module("delaysync.design").design_heterogeneous
    # importing the 0.2 module must not replace the public function of the same name
    assert delaysync.design_heterogeneous is importlib.import_module("delaysync.design").design_heterogeneous
    assert isinstance(delaysync.design_heterogeneous, types.FunctionType)
    proto = design_heterogeneous(examples.example2_models(), examples.example2_exosystem())
    with pytest.warns(DeprecationWarning, match="check_models"):
        assert proto.verify() == [m.to_dict() for m in proto.check_models()]


def test_agents_keyword_renamed_models_warns_and_gives_the_same_run():
    # 0.3: the per-agent models are models= (agents is a count in generate() and scenario files)
    sc = delaysync.load_scenario("paper-ex2-case3")
    proto = sc.design()
    new = delaysync.simulate(sc.tree, proto, sc.exosystem, 60, models=sc.models_arg())
    with pytest.warns(DeprecationWarning, match=r"simulate\(agents=\.\.\.\) is deprecated and removed in 0.4"):
        old = delaysync.simulate(sc.tree, proto, sc.exosystem, 60, agents=sc.models_arg())
    assert np.array_equal(new.errors_final, old.errors_final) and new.settling_step == old.settling_step
    with pytest.warns(DeprecationWarning, match=r"certify\(agents="):
        assert delaysync.certify(sc.tree, proto, agents=sc.models_arg()).rho_network == pytest.approx(
            delaysync.certify(sc.tree, proto, sc.models_arg()).rho_network, rel=0
        )
    with pytest.warns(DeprecationWarning, match=r"make_groups\(agents="):
        assert len(delaysync.make_groups(sc.tree, proto, agents=sc.models_arg())) == len(
            delaysync.make_groups(sc.tree, proto, models=sc.models_arg())
        )
    with pytest.warns(DeprecationWarning, match="models_arg"):
        assert sc.agents_arg()[1].tolist() == sc.models_arg()[1].tolist()
    with pytest.raises(TypeError, match="both models= and its deprecated name agents="):
        delaysync.simulate(sc.tree, proto, sc.exosystem, 60, models=sc.models_arg(), agents=sc.models_arg())
    with pytest.raises(delaysync.ModelError, match="heterogeneous agents need"):  # models= is what is read
        delaysync.simulate(sc.tree, proto, sc.exosystem, 60)


def test_no_deprecation_warning_on_the_main_path():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        agent = examples.example1_agent()
        proto = delaysync.design(agent)
        delaysync.simulate(delaysync.random_tree(5, seed=1), proto, examples.example1_exosystem(), 20)
        delaysync.certify(delaysync.random_tree(5, seed=1), proto)
