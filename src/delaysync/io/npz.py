"""The ``--out`` results file of ``delaysync run`` (.npz, .mat or .nc), written whole or not at all."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .._version import __version__
from ..errors import DelaysyncError
from .files import atomic_write, check_output_path
from .jsonout import json_safe

__all__ = ["RUN_SUFFIXES", "check_run_output", "run_arrays", "write_npz_atomic", "write_run_file"]


def write_npz_atomic(path: str | Path, **arrays) -> None:
    """Write an .npz through a temporary file and an atomic rename: whole or not at all."""
    path = check_output_path(path, (".npz",), "--out")
    atomic_write(path, lambda tmp: np.savez_compressed(tmp, **arrays), what="--out")


def run_arrays(result, scenario, protocol, summary: dict) -> dict:
    """The arrays of a run's .npz: errors, recorded trajectories, the scenario and the resolved run.

    The resolved run is the network actually simulated (internal order, ``parent`` = index,
    −1 = the exosystem) and the effective options, whatever the file or the command line said.
    """
    res, sc, tree = result, scenario, scenario.tree
    empty = np.zeros((res.steps + 1, 0, 0))
    resolved = {
        "steps": res.steps,
        "seed": res.seed,
        "history": sc.history,
        "tolerance": sc.tolerance,
        "initial_scale": sc.initial_scale,
        "engine": res.engine,
        "root_delay": tree.root_delay,
        "protocol": protocol.to_dict(),
    }
    return dict(
        labels=np.array([str(lab) for lab in res.labels]),
        errors=res.errors,
        path_delays=np.asarray(res.path_delays),
        max_error=res.max_error,
        errors_final=res.errors_final,
        reference=res.reference,
        recorded_labels=np.array([str(lab) for lab in res.recorded_labels]),
        states=res.states if res.states is not None else empty,
        outputs=res.outputs if res.outputs is not None else empty,
        scenario=np.array(sc.text),
        seed=np.array(-1 if res.seed is None else res.seed),
        parent=np.asarray(tree.parent),
        weight=np.asarray(tree.weight),
        delay=np.asarray(tree.delay),
        protocol_delay=np.asarray(tree.protocol_delay),
        resolved=np.array(json.dumps(resolved, default=str)),
        version=np.array(__version__),
        summary=np.array(json.dumps(json_safe(summary), allow_nan=False)),
    )


#: The formats of ``run --out``, by suffix.
RUN_SUFFIXES = (".npz", ".mat", ".nc")


def check_run_output(path) -> Path:
    """Refuse, before the run, a ``--out`` that could not be written: the suffix, the folder, and
    for ``.nc`` the optional xarray."""
    p = check_output_path(path, RUN_SUFFIXES, "--out")
    if p.suffix.lower() == ".nc":
        try:
            import xarray  # noqa: F401
        except ImportError:
            raise DelaysyncError("--out: a .nc file needs xarray: pip install 'delaysync[xarray]'") from None
    return p


def write_run_file(path, result, scenario, protocol, summary: dict) -> None:
    """Write ``run --out`` whole or not at all: .npz (numpy), .mat (MATLAB, scipy.io.savemat) or .nc (netCDF).

    The .npz and .mat files hold the same variables (:func:`run_arrays`); the .nc file holds
    :meth:`SimulationResult.to_xarray` plus the tree (``parent``, ``weight``, ``delay``,
    ``protocol_delay``) and the resolved run and summary as JSON attributes.
    """
    p = check_run_output(path)
    arrays = run_arrays(result, scenario, protocol, summary)
    kind = p.suffix.lower()
    if kind == ".npz":
        write_npz_atomic(p, **arrays)
    elif kind == ".mat":
        atomic_write(p, lambda tmp: _savemat(tmp, arrays), what="--out")
    else:
        data = result.to_xarray()
        for k in ("parent", "weight", "delay", "protocol_delay"):
            data[k] = ("agent", arrays[k])
        data.attrs.update(resolved=str(arrays["resolved"]), summary=str(arrays["summary"]), version=__version__)
        atomic_write(p, lambda tmp: data.to_netcdf(tmp), what="--out")


def _savemat(tmp: str, arrays: dict) -> None:
    """MATLAB v5 (``load results.mat`` in MATLAB or Octave); ``None`` entries are left out."""
    from scipy.io import savemat

    with open(tmp, "wb") as fh:
        savemat(fh, {k: v for k, v in arrays.items() if v is not None}, do_compression=True, oned_as="column")
