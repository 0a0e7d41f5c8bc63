"""A run as labelled arrays (xarray): errors over (step, agent) with label, depth and path delay.

xarray is optional (the extra ``xarray``); it is imported when a conversion is asked for. The
Dataset holds only what netCDF can store — numbers, strings and plain attributes — so that
``ds.to_netcdf(path)`` writes it with any backend (scipy's netCDF-3 writer needs nothing more).
"""

from __future__ import annotations

import json

import numpy as np

__all__ = ["result_to_xarray"]


def _xarray():
    try:
        import xarray
    except ImportError:
        raise ImportError("to_xarray needs xarray: pip install 'delaysync[xarray]'") from None
    return xarray


def _attr(v):
    """A netCDF attribute: numbers and strings as they are, None → "", bool → int, others as JSON."""
    if v is None:
        return ""
    if isinstance(v, bool | np.bool_):
        return int(v)
    if isinstance(v, int | float | str | np.integer | np.floating):
        return v
    return json.dumps(v, default=str)


def result_to_xarray(result):
    """The run as an ``xarray.Dataset``.

    Parameters
    ----------
    result : SimulationResult

    Returns
    -------
    xarray.Dataset
        Coordinates ``step`` (0..T), ``agent`` (the labels as text, internal order) with
        ``path_delay`` (κ_ir), ``depth`` and ``model`` along it; variables ``max_error`` (step),
        ``errors_final`` (agent), ``reference`` (step, component), ``errors`` (step, agent) when
        they were recorded, and ``states``/``outputs`` (step, recorded, component) of the recorded
        agents; attributes: the JSON summary's scalars (``verdict``, ``synchronized``, …; None as "")
        and the scenario's text.

    Raises
    ------
    ImportError
        Without xarray.
    """
    xr = _xarray()
    T = result.steps
    agent = np.array([str(lab) for lab in result.labels])
    coords = {
        "step": np.arange(T + 1),
        "agent": agent,
        "path_delay": ("agent", np.asarray(result.path_delays, np.int64)),
    }
    if result.tree is not None:
        coords["depth"] = ("agent", np.asarray(result.tree.depths, np.int64))
    if result.model_index is not None:
        coords["model"] = ("agent", np.asarray(result.model_index, np.int64))
    data = {
        "max_error": (("step",), result.max_error),
        "errors_final": (("agent",), result.errors_final),
        "reference": (("step", "component"), result.reference),
    }
    if result.errors is not None:
        data["errors"] = (("step", "agent"), result.errors)
    if result.recorded_labels:
        coords["recorded"] = np.array([str(lab) for lab in result.recorded_labels])
        if result.states is not None:
            data["states"] = (("step", "recorded", "state"), result.states)
        if result.outputs is not None:
            data["outputs"] = (("step", "recorded", "output"), result.outputs)
    summary = result.to_dict(errors_limit=0)
    attrs = {k: _attr(v) for k, v in summary.items()}
    attrs["scenario_text"] = result.scenario_text or ""
    attrs["model_names"] = json.dumps(list(result.model_names))
    ds = xr.Dataset(data, coords=coords, attrs=attrs)
    ds["max_error"].attrs["long_name"] = "max_i ||e_i(k)|| over agents with k >= kappa_ir"
    if "errors" in ds:
        ds["errors"].attrs["long_name"] = "||e_i(k)||, NaN where k < kappa_ir"
    return ds
