"""Every engine path's output arrays, saved to an .npz, to check a refactoring keeps the numbers bit for bit.

Usage (from the repository root)::

    python benchmarks/engine_bits.py save /tmp/engine-bits-before.npz
    # ... change the engines ...
    python benchmarks/engine_bits.py save /tmp/engine-bits-after.npz
    python benchmarks/engine_bits.py compare /tmp/engine-bits-before.npz /tmp/engine-bits-after.npz

``save`` runs a fixed set of small cases, each on one engine path: the compiled scalar kernel
(subtrees, levels in short time blocks, the pipelined chain), the lane kernels, the subtree
engine, non-ideal links (jitter, loss, a wide window, a pattern, ``packets = "joint"``,
``align``; the whole-run ``lfast`` path and the time-block ``ladv`` path), continued runs
(``resume_from``) and the numpy engine (ideal and on links). Every array a run returns is kept
(final and per-step errors, recorded states and outputs, best-lag errors, tail maxima, the
continued state) with the verdict's numbers. ``compare`` checks every array with
``np.array_equal`` (NaNs equal, so bitwise for finite values) and prints the ones that differ
with their largest relative difference; exit status 1 when any differs or is missing.

A case also records the schedule the engine reports, so a refactoring that sent a case down
another path (and so compared nothing) shows up as a difference too.
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np

import delaysync as ds
from delaysync.network import path_tree, random_tree
from delaysync.simulation import initial_states
from delaysync.simulation.engines import EngineInput
from delaysync.simulation.links import Links, aligned_tree

#: the DELAYSYNC_KERNEL values the compiled engine is run under (lanes forced with "simd")
KERNELS = ("scalar", "simd")
#: scenarios: Protocol 2 (identical agents, state errors), the classic generic protocol (no ξ
#: channel), Protocol 3 (heterogeneous, output errors)
SCENARIOS = ("paper-ex1-case1", "paper-ex1-case3", "compare-classic", "paper-ex2-case3")
LINK_TABLES = {
    "jitter": {"jitter": [1, 3], "loss": 0.3, "seed": 11},
    "wide": {"jitter": [2, 13], "loss": 0.2, "seed": 4},
    "pattern": {"jitter_pattern": [0, 2, 1], "loss": 0.2, "seed": 2},
    "joint": {"jitter": [1, 3], "loss": 0.3, "seed": 11, "packets": "joint"},
    "align": {"jitter": [1, 3], "loss": 0.3, "seed": 11, "align": True},
    "joint-align": {"jitter": [1, 3], "loss": 0.3, "seed": 11, "packets": "joint", "align": True},
    "align-wide": {"jitter": [2, 13], "loss": 0.2, "seed": 4, "align": True},
}
_RESULT_ARRAYS = ("errors_final", "max_error", "errors", "states", "outputs", "best_lag_errors")


def _kernel(kernel: str):
    os.environ["DELAYSYNC_KERNEL"] = kernel


def _result(out: dict, name: str, res) -> None:
    for f in _RESULT_ARRAYS:
        v = getattr(res, f, None)
        if v is not None:
            out[f"{name}/{f}"] = np.asarray(v)
    v = res.verdict
    nums = [
        res.settling_step if res.settling_step is not None else -1,
        v.bound,
        res.transient_peak,
        res.roundoff_floor,
        float(res.synchronized),
    ]
    if res.error_floor is not None:
        nums.append(res.error_floor)
    out[f"{name}/verdict"] = np.asarray(nums, dtype=np.float64)
    out[f"{name}/schedule"] = np.asarray(str(res.extra.get("schedule", res.engine)))
    st = res.engine_state
    if st is not None:
        out[f"{name}/state_W"], out[f"{name}/state_history"] = st.W, st.history


def _engine_output(out: dict, name: str, eo) -> None:
    for f in ("errors_final", "max_error", "errors", "states", "outputs"):
        v = getattr(eo, f, None)
        if v is not None:
            out[f"{name}/{f}"] = np.asarray(v)
    for f in ("best_lag_errors", "tail_max"):
        if f in eo.extra:
            out[f"{name}/{f}"] = np.asarray(eo.extra[f])
    out[f"{name}/schedule"] = np.asarray(str(eo.extra.get("schedule", eo.engine)))
    if eo.state is not None:
        out[f"{name}/state_W"], out[f"{name}/state_history"] = eo.state.W, eo.state.history


def _scenario(name: str):
    sc = ds.load_scenario(name)
    return sc, sc.design()


def _sim(sc, protocol, T: int, record: bool = True, **kw):
    rec = dict(record="all", record_errors=True) if record else dict(record=None)
    return ds.simulate(sc.tree, protocol, sc.exosystem, T, models=sc.models_arg(), seed=3, **rec, **kw)


def _input(sc, protocol, T: int, links=None, tail_from=None, tree=None, **kw) -> EngineInput:
    """The EngineInput simulate() would build (identical agents only), to call an engine with its options."""
    tree = sc.tree if tree is None else tree
    groups = ds.make_groups(tree, protocol)
    X0 = initial_states(tree, groups, None, 3, 1.0)
    xr = sc.exosystem.trajectory(0, T + 1)
    lk = None if links is None else Links.from_table(links)
    if lk is not None and lk.align:
        kw["nominal_tree"], tree = tree, aligned_tree(tree)
        groups = ds.make_groups(tree, protocol)
    return EngineInput(
        tree,
        groups,
        X0,
        xr,
        xr @ sc.exosystem.C.T,
        T,
        False,
        "zero",
        record_errors="state" not in kw,
        rec_idx=np.arange(min(4, tree.n_agents)) if "state" not in kw else np.zeros(0, np.int64),
        links=lk,
        tail_from=tail_from,
        **kw,
    )


def cases() -> dict:
    """Run every case; {name/field: array}."""
    from delaysync.simulation.engines import subtree
    from delaysync.simulation.engines.compiled import engine as compiled
    from delaysync.simulation.engines.compiled import links as compiled_links

    out: dict = {}
    T = 160
    for name in SCENARIOS:
        sc, protocol = _scenario(name)
        for kernel in KERNELS:
            _kernel(kernel)
            _result(out, f"{name}/compiled-{kernel}", _sim(sc, protocol, T, engine="compiled"))
            a = _sim(sc, protocol, 70, False, engine="compiled", keep_state=True)
            _result(
                out,
                f"{name}/resumed-{kernel}",
                _sim(sc, protocol, T, False, engine="compiled", keep_state=True, resume_from=a.engine_state),
            )
        _kernel("auto")
        _result(out, f"{name}/numpy", _sim(sc, protocol, T, engine="numpy"))
        a = _sim(sc, protocol, 70, False, engine="numpy", keep_state=True)
        _result(
            out,
            f"{name}/numpy-resumed",
            _sim(sc, protocol, T, False, engine="numpy", keep_state=True, resume_from=a.engine_state),
        )
        _result(out, f"{name}/subtree", _sim(sc, protocol, T, engine="subtree"))
        for lname in ("jitter", "joint", "align"):
            _result(
                out,
                f"{name}/links-{lname}/compiled",
                _sim(sc, protocol, T, engine="compiled", links=LINK_TABLES[lname]),
            )
            _result(out, f"{name}/links-{lname}/numpy", _sim(sc, protocol, T, engine="numpy", links=LINK_TABLES[lname]))
    # a larger identical-agent tree: the scalar kernel's two-agent pairs, subtrees and levels in short blocks
    sc, protocol = _scenario("paper-ex1-case3")
    big = random_tree(400, delay=[1, 6], protocol_delay=[0, 5], root_delay=2, seed=5)
    _kernel("scalar")
    for layout, budget in (("subtrees", None), ("levels", 1), ("levels", None)):
        inp = _input(sc, protocol, T, tree=big, tail_from=T // 2)
        _engine_output(out, f"big/scalar-{layout}-{budget}", compiled.run(inp, layout=layout, history_budget=budget))
    _kernel("simd")
    _engine_output(out, "big/lanes", compiled.run(_input(sc, protocol, T, tree=big, tail_from=T // 2)))
    _engine_output(out, "big/subtree-pieces", subtree.run(_input(sc, protocol, T, tree=big), piece=37, threads=1))
    # every link table, on the whole-run path (lfast, two lanes) and in short time blocks (ladv)
    for lname, table in LINK_TABLES.items():
        for layout, budget in (("auto", None), ("levels", 1)):
            inp = _input(sc, protocol, T, links=table, tail_from=T // 2, tree=big)
            _engine_output(
                out,
                f"big/links-{lname}/{layout}-{budget}",
                compiled_links.run(inp, layout=layout, history_budget=budget),
            )
    # the pipelined chain (levels on two threads): a path of 300 agents over 2600 steps (kernel auto: the
    # lanes would stay empty; at least 4 blocks of B/2), kept and continued from step 1100
    chain = path_tree(300, delay=[1, 6], protocol_delay=[0, 5], root_delay=2, seed=2)
    _kernel("auto")
    long = compiled.run(_input(sc, protocol, 2600, tree=chain, keep_state=True), threads=2)
    _engine_output(out, "chain/pipelined", long)
    a = compiled.run(_input(sc, protocol, 1100, tree=chain, keep_state=True), threads=2)
    resumed = compiled.run(_input(sc, protocol, 2600, tree=chain, keep_state=True, state=a.state), threads=2)
    _engine_output(out, "chain/pipelined-resumed", resumed)
    return out


def save(path: str) -> None:
    t = time.perf_counter()
    out = cases()
    np.savez(path, **out)
    sched = sorted({str(v) for k, v in out.items() if k.endswith("/schedule")})
    print(f"{len(out)} arrays in {path} ({time.perf_counter() - t:.0f} s); schedules: {', '.join(sched)}")


def compare(a_path: str, b_path: str) -> int:
    a, b = np.load(a_path), np.load(b_path)
    bad = 0
    for k in sorted(set(a.files) | set(b.files)):
        if k not in a.files or k not in b.files:
            print(f"MISSING {k} in {'first' if k not in a.files else 'second'}")
            bad += 1
            continue
        x, y = a[k], b[k]
        if x.dtype.kind in "US":
            same = x.shape == y.shape and bool(np.all(x == y))
        else:
            same = x.shape == y.shape and np.array_equal(x, y, equal_nan=True)
        if not same:
            bad += 1
            detail = ""
            if x.shape == y.shape and x.dtype.kind == "f":
                d = np.abs(x - y)
                scale = np.nanmax(np.abs(x)) if np.any(np.isfinite(x)) else 1.0
                detail = f" max |diff| {np.nanmax(d):.3g} (relative {np.nanmax(d) / max(scale, 1e-300):.3g})"
            print(f"DIFFERS {k}: {x.shape} vs {y.shape}{detail}")
    print(f"{len(set(a.files) | set(b.files))} arrays, {bad} differ")
    return 1 if bad else 0


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "save":
        save(sys.argv[2])
    elif len(sys.argv) == 4 and sys.argv[1] == "compare":
        sys.exit(compare(sys.argv[2], sys.argv[3]))
    else:
        print(__doc__)
        sys.exit(2)
