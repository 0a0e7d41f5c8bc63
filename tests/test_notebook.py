"""Notebooks, python-control, MATLAB and xarray: short reprs, HTML tables, figures that compose,
tqdm progress, state-space models in and out, .mat and .nc results, matrices from a .mat file."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest
import tomli_w

import delaysync as ds
from delaysync.cli import main
from delaysync.sweep import Context, parse_sweep, run_trial, summarize

control = pytest.importorskip("control")

S3 = np.sqrt(3) / 2
A1 = [[0.5, 1.0, 1.0], [0.0, S3, -0.5], [0.0, 0.5, S3]]  # the paper's Example 1 agent
B1, C1 = [[1.0], [1.0], [0.0]], [[1.0, 0.0, 1.0]]

SWEEP = """
name = "nb"
base = "paper-ex1-case1"
trials = 3
seed = 2
[ranges]
generator = ["random"]
agents = [3, 8]
delay = [1, 4]
protocol_delay = [1, 4]
"""


@pytest.fixture(scope="module")
def case1():
    sc = ds.load_scenario("paper-ex1-case1")
    return sc, sc.design()


# ------------------------------------------------------------------ reprs
def _objects(case1):
    sc, proto = case1
    het = ds.load_scenario("paper-ex2-case1")
    sw = parse_sweep(SWEEP, "nb")
    rows = [run_trial(Context(sw, proto), t) for t in range(sw.trials)]
    return {
        "result": sc.simulate(proto, record="all"),
        "tree": ds.random_tree(1000, delay=(1, 9), seed=4),
        "homogeneous": proto,
        "heterogeneous": het.design(),
        "generic": ds.load_scenario("compare-paper").design(),
        "certificate": ds.certify(sc.tree, proto),
        "sweep": summarize(sw, rows),
    }


@pytest.mark.slow
def test_reprs_are_short_and_html_tables_exist(case1):
    for what, obj in _objects(case1).items():
        r = repr(obj)
        assert len(r) <= 300 and "\n" not in r, what
        h = obj._repr_html_()
        assert h.startswith("<div>") and "<table>" in h, what
    big = repr(ds.random_tree(1000, seed=4))
    assert "1000 agents" in big and "array" not in big  # no parent array


def test_result_repr_names_its_size_and_verdict(case1):
    sc, proto = case1
    res = sc.simulate(proto)
    r = repr(res)
    assert "3 agents" in r and "200 steps" in r and res.verdict.status in r
    assert "data:image/png;base64," in res._repr_html_()  # the inline figure


def test_result_is_frozen_with_the_verdict_once(case1):
    sc, proto = case1
    res = sc.simulate(proto)
    with pytest.raises(AttributeError):
        res.steps = 3
    assert (res.synchronized, res.settling_step, res.bound) == (
        res.verdict.synchronized,
        res.verdict.settling_step,
        res.verdict.bound,
    )
    d = res.to_dict()
    assert d == res.summary() and d["verdict"] == res.verdict.status and d["synchronized"] is True


def test_dir_lists_every_public_name():
    names = dir(ds)
    assert set(ds.__all__) <= set(names)
    assert {"load_scenario", "plot_result", "plot_sweep", "Scenario", "run_sweep"} <= set(names)
    assert "warnings" not in names
    assert "layer" not in (ds.__doc__ or "").lower()


# ------------------------------------------------------------------ progress
class _FakeBar:
    made: list = []

    def __init__(self, total=None, **kw):
        self.total, self.n, self.closed = total, 0, False
        _FakeBar.made.append(self)

    def update(self, d):
        self.n += d

    def close(self):
        self.closed = True


def test_tqdm_drives_progress(case1, monkeypatch):
    tqdm_auto = pytest.importorskip("tqdm.auto")
    monkeypatch.setattr(tqdm_auto, "tqdm", _FakeBar)
    _FakeBar.made = []
    sc, proto = case1
    sc.simulate(proto, steps=120, progress=True)
    (bar,) = _FakeBar.made
    assert bar.total == 120 and bar.n == 120 and bar.closed
    seen = []
    sc.simulate(proto, steps=50, progress=lambda k, T: seen.append((k, T)))  # the callback API stays
    assert seen[-1] == (50, 50)


@pytest.mark.slow
def test_tqdm_drives_sweep_progress(case1, monkeypatch, tmp_path):
    tqdm_auto = pytest.importorskip("tqdm.auto")
    monkeypatch.setattr(tqdm_auto, "tqdm", _FakeBar)
    _FakeBar.made = []
    sw = parse_sweep(SWEEP, "nb")
    rows = ds.run_sweep(sw, tmp_path / "nb.csv", jobs=1, progress=True, protocol=case1[1])
    (bar,) = _FakeBar.made
    assert len(rows) == bar.total == bar.n == 3 and bar.closed


def test_bad_progress_is_bad_input(case1):
    sc, proto = case1
    with pytest.raises(ds.DelaysyncError, match="progress"):
        sc.simulate(proto, progress="yes")


# ------------------------------------------------------------------ plotting
def test_plot_result_returns_a_figure_and_draws_into_an_axes(case1):
    from matplotlib.figure import Figure

    sc, proto = case1
    res = sc.simulate(proto)  # record="auto": every agent of a small network
    assert res.recorded_labels == tuple(sc.tree.labels)
    fig = ds.plot_result(res)
    assert isinstance(fig, Figure) and len(fig.axes) == 5
    ax = Figure().add_subplot()
    assert ds.plot_result(res, ax=ax, agents=[3]) is ax.figure
    (drawn,) = [ln for ln in ax.get_lines() if ln.get_label() == "agent 3"]
    # the drawn error is ‖x_3(k) − x_r(k − κ_3r)‖, computed here from the recordings
    r, kap = res.recorded_labels.index(3), int(sc.tree.path_delays[sc.tree.index(3)])
    e = np.linalg.norm(res.states[kap:, r, :3] - res.reference[: res.steps + 1 - kap], axis=1)
    np.testing.assert_allclose(drawn.get_ydata()[kap:], np.maximum(e, 1e-300), rtol=1e-12)
    with pytest.raises(ds.DelaysyncError, match="agents"):
        ds.plot_result(res, agents=[99])


def test_plot_result_warns_when_nothing_was_recorded(case1):
    sc, proto = case1
    res = sc.simulate(proto, record=None)
    with pytest.warns(UserWarning, match="no agent was recorded"):
        ds.plot_result(res)


def test_auto_record_is_a_readable_subset_on_large_networks(case1):
    _, proto = case1
    tree = ds.random_tree(400, delay=(1, 6), seed=5)
    exo = ds.Exosystem.for_agent(proto.agent, [0.3, 0.1, 0.1])
    res = ds.simulate(tree, proto, exo, 60)
    rec = [tree.index(lab) for lab in res.recorded_labels]
    assert 0 < len(rec) <= 12 and rec[0] == 0  # the root first
    assert int(tree.path_delays.max()) in tree.path_delays[rec]  # a deepest agent among them
    fig = ds.plot_result(res)
    assert "400 agents" in fig.axes[-1].get_title()  # the tree panel, collapsed by depth


@pytest.mark.slow
def test_plot_sweep_returns_the_figure(tmp_path, case1):
    from matplotlib.figure import Figure

    _, proto = case1
    sw = parse_sweep(SWEEP, "nb")
    rows = [run_trial(Context(sw, proto), t) for t in range(sw.trials)]
    assert isinstance(ds.plot_sweep(rows), Figure)
    fig = ds.plot_sweep(rows, tmp_path / "s.png", {"growth_rate": 1e6}, dpi=40)
    assert (tmp_path / "s.png").read_bytes()[:4] == b"\x89PNG"
    # a growth of ×1e6 per hop leaves the axes after one hop: never drawn beyond them
    for ln in fig.axes[2].get_lines():
        if ln.get_label().startswith("upper bound"):
            y = np.asarray(ln.get_ydata(), float)
            assert np.nanmax(y) <= fig.axes[2].get_ylim()[1]
    # where the predicted line is drawn it lies above every trial's peak at that depth
    fig = ds.plot_sweep(rows, None, {"growth_rate": 1.5})
    (bound,) = [ln for ln in fig.axes[2].get_lines() if ln.get_label().startswith("upper bound")]
    for d, y in zip(bound.get_xdata(), bound.get_ydata()):
        peaks = [r.transient_peak for r in rows if r.depth == d]
        if np.isfinite(y) and peaks:
            assert y >= max(peaks) * (1 - 1e-12)


@pytest.mark.slow
def test_cli_dpi(tmp_path, capsys):
    import matplotlib.image as mpimg

    out = tmp_path / "f.png"
    assert main(["run", "paper-ex1-case1", "--plot", str(out), "--dpi", "30", "--quiet"]) == 0
    img = mpimg.imread(out)
    assert img.shape[1] == 12 * 30  # 12 inches wide at 30 dpi
    assert main(["run", "paper-ex1-case1", "--plot", str(out), "--dpi", "0"]) == 2


# ------------------------------------------------------------------ python-control
def test_agent_from_statespace_designs_and_runs():
    agent = ds.Agent.from_statespace(control.ss(A1, B1, C1, 0, True))
    np.testing.assert_array_equal(agent.A, A1)
    proto = ds.design(agent)
    res = ds.simulate(ds.path_tree(4, delay=2), proto, ds.Exosystem.for_agent(agent, [0.3, 0.1, 0.1]), 400)
    assert res.synchronized
    with pytest.raises(ds.ModelError, match="continuous-time"):
        ds.Agent.from_statespace(control.ss(A1, B1, C1, 0))
    with pytest.raises(ds.ModelError, match="D must be zero"):
        ds.Agent.from_statespace(control.ss(A1, B1, C1, 1, True))
    both = ds.Agent.from_statespace(control.ss(A1, B1, np.vstack([C1, np.eye(3)]), 0, True), measured=[1, 2, 3])
    assert (both.p, both.q) == (1, 3) and np.array_equal(both.C, C1)
    exo = ds.Exosystem.from_statespace(control.ss(A1, np.zeros((3, 1)), C1, 0, True), [1, 0, 0])
    assert exo.to_statespace().output_labels == ["y_r[0]"]


def test_statespace_names_connect_agent_and_protocol_and_match_the_simulator(case1):
    """The root alone (κ_1r = 0), closed with python-control's interconnect by signal names:
    ζ̄ = ½(y − y_r), ζ̂ = ½ ξ. Its error must be delaysync's, to round-off."""
    sc, _ = case1
    agent = sc.agent
    proto = ds.design(agent)
    K = proto.to_statespace()
    assert K.input_labels[0] == "zeta_bar[0]" and K.output_labels[0] == "u[0]" and "xi[0]" in K.output_labels
    P = agent.to_statespace()
    n, p, nx = agent.n, agent.p, proto.controller.n_shared
    # the static coupling: zeta_bar = ½ (y − y_r), zeta_hat = ½ ξ
    D = np.zeros((p + nx, 2 * p + nx))
    D[:p, :p], D[:p, p : 2 * p], D[p:, 2 * p :] = 0.5 * np.eye(p), -0.5 * np.eye(p), 0.5 * np.eye(nx)
    names = [f"y[{i}]" for i in range(p)] + [f"y_r[{i}]" for i in range(p)] + [f"xi[{i}]" for i in range(nx)]
    outs = [f"zeta_bar[{i}]" for i in range(p)] + [f"zeta_hat[{i}]" for i in range(nx)]
    S = control.ss([], [], [], D, True, inputs=names, outputs=outs, name="coupling")
    loop = control.interconnect([P, K, S], inplist=[f"y_r[{i}]" for i in range(p)], outlist=["y[0]"], dt=True)
    T, x0 = 80, np.array([0.4, -0.2, 0.7])
    exo = ds.Exosystem.for_agent(agent, [0.3, 0.1, 0.1])
    xr = exo.trajectory(0, T + 1)
    yr = xr @ agent.C.T
    X0 = np.concatenate([x0, np.zeros(proto.controller.nc)])
    resp = control.forced_response(loop, np.arange(T + 1), yr.T, X0=X0, return_x=True)
    x = resp.states[:n].T  # the agent's state comes first in the interconnection
    res = ds.simulate(ds.Tree.from_edges([], root=1), proto, exo, T, initial={1: x0}, record="all")
    np.testing.assert_allclose(res.states[:, 0, :n], x, rtol=1e-9, atol=1e-12)


# ------------------------------------------------------------------ MATLAB and netCDF
def test_run_out_mat_loads_in_scipy(tmp_path, capsys):
    from scipy.io import loadmat

    mat, npz = tmp_path / "x.mat", tmp_path / "x.npz"
    assert main(["run", "paper-ex1-case3", "--out", str(mat), "--quiet"]) == 0
    assert main(["run", "paper-ex1-case3", "--out", str(npz), "--quiet"]) == 0
    m, z = loadmat(mat), np.load(npz)
    np.testing.assert_array_equal(m["errors"], z["errors"])
    np.testing.assert_array_equal(m["path_delays"].ravel(), z["path_delays"])
    assert [s.strip() for s in m["labels"]] == [str(i) for i in range(1, 11)]
    assert m["states"].shape == z["states"].shape and str(m["scenario"][0]).startswith('name = "paper-ex1-case3"')
    assert not list(tmp_path.glob(".tmp-*"))


@pytest.mark.slow
def test_to_xarray_round_trips_through_netcdf(tmp_path, case1):
    xr = pytest.importorskip("xarray")
    sc, proto = case1
    res = sc.simulate(proto, record_errors=True)
    data = res.to_xarray()
    assert data["errors"].dims == ("step", "agent")
    assert data["agent"].values.tolist() == ["1", "2", "3"]
    assert data["path_delay"].values.tolist() == [2, 5, 4] and data["depth"].values.tolist() == [0, 1, 1]
    np.testing.assert_array_equal(data["errors"].sel(agent="2").values, res.error_of(2))
    f = tmp_path / "r.nc"
    data.to_netcdf(f, engine="scipy")
    with xr.open_dataset(f, engine="scipy") as back:
        xr.testing.assert_identical(data, back.load())
    out = tmp_path / "run.nc"
    assert main(["run", "paper-ex1-case1", "--out", str(out), "--quiet"]) == 0
    with xr.open_dataset(out) as run:
        assert run.attrs["verdict"] == "synchronized" and run["parent"].values.tolist() == [-1, 0, 0]


def test_scenario_reads_matrices_from_a_mat_file(tmp_path):
    from scipy.io import savemat

    text = ds.load_scenario("paper-ex1-case3").text
    table = tomllib.loads(text)
    agent = table.pop("agent")
    sub = tmp_path / "models"
    sub.mkdir()
    savemat(sub / "plant.mat", {"Phi": np.array(agent["A"]), "B": np.array(agent["B"]), "C": np.array(agent["C"])})
    table["agent"] = {"mat": "models/plant.mat", "A": "Phi"}
    f = tmp_path / "from-mat.toml"
    f.write_text(tomli_w.dumps(table))
    got = ds.load_scenario(f).simulate(record=None)
    want = ds.load_scenario("paper-ex1-case3").simulate(record=None)
    np.testing.assert_array_equal(got.errors_final, want.errors_final)
    table["agent"]["A"] = "Psi"
    f.write_text(tomli_w.dumps(table))
    with pytest.raises(ds.ScenarioError, match=r"agent\.A: variable 'Psi'.*Phi"):
        ds.load_scenario(f)
    table["agent"] = {"mat": "nowhere.mat"}
    f.write_text(tomli_w.dumps(table))
    with pytest.raises(ds.ScenarioError, match=r"agent\.mat: file .*not found"):
        ds.load_scenario(f)


# ------------------------------------------------------------------ the one schema, documented
def test_every_scenario_key_is_documented():
    from delaysync.io.schema import KEY_DOCS, TABLES

    for header, keys, blurb in TABLES:
        assert blurb and header in KEY_DOCS
        missing = set(keys) - set(KEY_DOCS[header])
        assert not missing, f"{header}: describe {sorted(missing)} in delaysync.io.schema.KEY_DOCS"


def test_run_json_is_to_dict(capsys):
    import json

    assert main(["run", "paper-ex1-case1", "--json", "--quiet"]) == 0
    printed = json.loads(capsys.readouterr().out)
    d = ds.load_scenario("paper-ex1-case1").simulate(record=None).to_dict()
    assert set(printed) == set(d)
    assert json.loads(json.dumps({k: d[k] for k in d if k not in ("simulate_seconds", "setup_seconds")})) == {
        k: printed[k] for k in d if k not in ("simulate_seconds", "setup_seconds")
    }
