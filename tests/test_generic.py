"""kind = "generic": your own protocol in the generic form, checked for shape, simulated and certified
like the designed ones; the built-in side-by-side pair compare-paper / compare-classic."""

import numpy as np
import pytest

import delaysync as ds
from delaysync.cli import main
from delaysync.design import GenericProtocol, generic_protocol
from delaysync.errors import DelaysyncError
from delaysync.io.scenario import design_protocol, parse_scenario, read_scenario_text


def _engines():
    from delaysync.simulation.engines import compiled_available

    return ["numpy"] + (["compiled"] if compiled_available() else [])


def test_exported_in_the_api():
    from delaysync.design import GenericController

    assert ds.GenericController is GenericController and ds.GenericProtocol is GenericProtocol
    assert "GenericProtocol" in ds.__all__ and "GenericController" in ds.__all__


@pytest.mark.parametrize("engine", _engines())
def test_generic_with_the_designed_matrices_gives_the_designed_run(engine):
    sc = ds.load_scenario("paper-ex1-case3")
    designed = sc.design()
    c = designed.controller
    mine = generic_protocol(sc.agent, Ac=c.Ac, B1=c.B1, B2=c.B2, Bz=c.Bz, Fc=c.Fc, Hc=c.Hc)
    kw = dict(record="all", record_errors=True, engine=engine, steps=300)
    a, b = sc.simulate(designed, **kw), sc.simulate(mine, **kw)
    scale = max(1.0, a.transient_peak)
    assert np.nanmax(np.abs(a.errors - b.errors)) <= 1e-12 * scale
    assert np.abs(a.states - b.states).max() <= 1e-12 * scale
    assert b.protocol_kind == "generic" and b.synchronized


def test_compare_paper_is_paper_ex1_case3_written_as_generic():
    a = ds.load_scenario("paper-ex1-case3").simulate(steps=400, record_errors=True, engine="numpy")
    sc = ds.load_scenario("compare-paper")
    assert sc.kind == "generic"
    b = sc.simulate(steps=400, record_errors=True, engine="numpy")
    assert np.nanmax(np.abs(a.errors - b.errors)) <= 1e-12 * max(1.0, a.transient_peak)


def test_compare_classic_has_no_protocol_channel_and_is_certified_by_rho_network(capsys):
    sc = ds.load_scenario("compare-classic")
    ctrl = sc.design().controller
    assert not np.any(ctrl.B2) and not np.any(ctrl.Hc)
    assert sc.tree.delay.tolist() != sc.tree.protocol_delay.tolist()  # kappa != hat-kappa somewhere
    assert ds.load_scenario("compare-paper").tree.delay.tolist() == sc.tree.delay.tolist()
    cert = ds.certify(sc.tree, sc.design())
    # the local loops written out: M(c) = [[A, B Fc], [B1 c C, Ac]] (B2 = 0, Hc = 0), c = 1/2 and 1/3
    A, B, C = sc.agent.A, sc.agent.B, sc.agent.C
    rho = max(
        np.abs(np.linalg.eigvals(np.block([[A, B @ ctrl.Fc], [c * ctrl.B1 @ C, ctrl.Ac]]))).max() for c in (0.5, 1 / 3)
    )
    assert cert.conditions_met and cert.rho_network == pytest.approx(rho, rel=1e-9)
    assert main(["check", "compare-classic"]) == 0
    assert "rho_network" in capsys.readouterr().out


def test_generic_run_and_design_commands(capsys):
    assert main(["run", "compare-classic"]) == 0
    assert "protocol generic" in capsys.readouterr().out
    assert main(["design", "compare-paper", "--json"]) == 0
    assert '"kind": "generic"' in capsys.readouterr().out


BAD = [
    ("Ac = [[1.0, 0.0]]", "protocol.Ac"),
    ("Ac = [[1.0]]", "protocol.Hc"),
    ("B1 = [[1.0], [2.0]]", "protocol.B1"),
    ("Fc = [[1.0, 2.0]]", "protocol.Fc"),
    ("B2 = [[1.0]]", "protocol.B2"),
    ("Bz = [[1.0, 2.0]]", "protocol.Bz"),
    ('Hc = [["a"]]', "protocol.Hc"),
]


def _classic_with(line: str) -> str:
    text = read_scenario_text("compare-classic")[0]
    key = line.split(" = ")[0]
    lines = [ln for ln in text.splitlines() if not ln.startswith(f"{key} = ")]
    i = lines.index('kind = "generic"')
    return "\n".join(lines[: i + 1] + [line] + lines[i + 1 :]) + "\n"


@pytest.mark.parametrize("line, name", BAD)
def test_wrong_shapes_are_one_line_errors_naming_the_matrix(line, name):
    with pytest.raises(DelaysyncError) as e:
        parse_scenario(_classic_with(line)).design()
    assert name in str(e.value) and "\n" not in str(e.value)


def test_generic_table_keys_are_checked():
    text = read_scenario_text("compare-classic")[0]
    with pytest.raises(DelaysyncError, match="protocol: unknown key.*'K'"):
        parse_scenario(text.replace('kind = "generic"', 'kind = "generic"\nK = [[1.0, 2.0, 3.0]]'))
    without = "\n".join(ln for ln in text.splitlines() if not ln.startswith("Fc = "))
    with pytest.raises(DelaysyncError, match="protocol.Fc is missing"):
        parse_scenario(without)
    het = ds.load_scenario("paper-ex2-case1")
    opts = {"kind": "generic", "Ac": 1, "B1": 1, "Fc": 1, "Hc": 1}
    with pytest.raises(DelaysyncError, match="'generic' needs a single"):
        design_protocol(None, het.models, het.exosystem, opts)


def test_generic_protocol_positional_order_is_deprecated_but_maps_the_old_order():
    sc = ds.load_scenario("paper-ex1-case3")
    c = sc.design().controller
    with pytest.warns(DeprecationWarning, match="removed in 0.4"):
        old = generic_protocol(sc.agent, c.Ac, c.B1, c.Fc, c.Hc, c.B2, c.Bz)
    for name in ("Ac", "B1", "B2", "Bz", "Fc", "Hc"):
        np.testing.assert_array_equal(getattr(old.controller, name), getattr(c, name))
    with pytest.raises(TypeError, match="Hc="):
        generic_protocol(sc.agent, Ac=c.Ac, B1=c.B1, Fc=c.Fc)
