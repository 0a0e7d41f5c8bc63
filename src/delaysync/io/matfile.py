"""Model matrices read from a MATLAB ``.mat`` file named in a scenario (``[agent] mat = "model.mat"``).

A model table (``[agent]``, each ``[[models]]``, ``[exosystem]``) may name a ``.mat`` file with
``mat``; its matrices are then MATLAB variables of that file: by default the variables named
like the keys (``A``, ``B``, ``C``, and ``Cm`` when the file has one; ``A``, ``C``, ``x0`` for the
exosystem), or the variables a key names (``A = "Ad"``). A key given as numbers keeps them. The
path is relative to the scenario file's folder. The file is read before the tables are
validated, so every later check (shapes, assumptions) names the field as usual.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import ScenarioError

__all__ = ["MAT_KEY", "resolve_mat_tables"]

#: The key of a model table that names its ``.mat`` file.
MAT_KEY = "mat"

#: Per table: the matrix keys a ``.mat`` file can give, and those it must give.
_KEYS = {"agent": (("A", "B", "C", "Cm"), ("A", "B", "C")), "exosystem": (("A", "C", "x0"), ())}


def _load(path: Path, where: str) -> dict:
    from scipy.io import loadmat

    if not path.is_file():
        raise ScenarioError(f"{where}.{MAT_KEY}: file {str(path)!r} not found")
    try:
        data = loadmat(path)
    except Exception as exc:  # noqa: BLE001 — scipy raises several types for a file that is not MATLAB's
        raise ScenarioError(f"{where}.{MAT_KEY}: cannot read {str(path)!r} as a MATLAB file ({exc})") from None
    return {k: v for k, v in data.items() if not k.startswith("__")}


def _resolve(table: dict, kind: str, where: str, base: Path) -> dict:
    """The table with its ``mat`` reference replaced by the matrices read from the file."""
    ref = table[MAT_KEY]
    if not isinstance(ref, str) or not ref.strip():
        raise ScenarioError(f"{where}.{MAT_KEY} must be the name of a .mat file")
    variables = _load(base / ref, where)
    keys, required = _KEYS[kind]
    out = {k: v for k, v in table.items() if k != MAT_KEY}
    for key in keys:
        given = table.get(key)
        if given is not None and not isinstance(given, str):
            continue  # numbers written in the scenario win
        var = key if given is None else given
        if var not in variables:
            if given is None and key not in required:
                continue
            have = ", ".join(sorted(variables)) or "none"
            raise ScenarioError(f"{where}.{key}: variable {var!r} is not in {ref!r} (it holds: {have})")
        value = np.asarray(variables[var])
        if not np.issubdtype(value.dtype, np.number):
            raise ScenarioError(f"{where}.{key}: variable {var!r} of {ref!r} is not numeric")
        value = value.astype(float)
        out[key] = value.ravel().tolist() if key == "x0" else np.atleast_2d(value).tolist()
    return out


def resolve_mat_tables(table: dict, base: str | Path | None) -> dict:
    """Replace the ``mat`` references of a scenario's (or sweep's) model tables by the matrices.

    Parameters
    ----------
    table : dict
        The parsed TOML.
    base : str or Path or None
        The scenario file's folder (None: the working directory).

    Returns
    -------
    dict
        The same tables (a copy where something was read), without ``mat`` keys.

    Raises
    ------
    ScenarioError
        For a missing or unreadable file, a missing variable, or a non-numeric one.
    """
    base = Path(".") if base is None else Path(base)
    out = dict(table)
    for key in ("agent", "exosystem"):
        t = table.get(key)
        if isinstance(t, dict) and MAT_KEY in t:
            out[key] = _resolve(t, key, key, base)
    models = table.get("models")
    if isinstance(models, list):
        out["models"] = [
            _resolve(t, "agent", f"models[{i}]", base) if isinstance(t, dict) and MAT_KEY in t else t
            for i, t in enumerate(models)
        ]
    return out
