"""JSON output: one object per command, valid JSON always (NaN and ±inf become ``null``)."""

from __future__ import annotations

import json

import numpy as np

__all__ = ["dumps_json", "json_safe"]


def json_safe(obj):
    """JSON-safe copy: NaN and ±inf become None (JSON has no such numbers), numpy scalars Python ones.

    Objects with a ``to_dict()`` method (the typed results) are converted through it.
    """
    if hasattr(obj, "to_dict") and not isinstance(obj, type):
        obj = obj.to_dict()
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, (float, np.floating)):
        return float(obj) if np.isfinite(obj) else None
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


def dumps_json(obj) -> str:
    """One line of strict JSON (``allow_nan=False``) of :func:`json_safe` of ``obj``."""
    return json.dumps(json_safe(obj), allow_nan=False, default=str)
