"""An on-disk memo of a design's string-stability numbers: the up-front line of ``run`` and ``check``.

:func:`~delaysync.analysis.string_stability.string_stability` takes a frequency grid and a bounded
search per coefficient (≈ 0.3 s with scipy.optimize's import, a tenth to a quarter of a
``delaysync run`` of 10⁵–10⁶ agents); its numbers depend only on the agent models, the controller
and the coefficient range. So a second run of the same design reads them from a small JSON file in
the kernel folder (:func:`~delaysync.simulation.engines.kernel_cache.kernel_dir`, private to the
user), named by a SHA-256 of everything the result depends on. The floats are written with
``repr`` and read back exactly: the JSON keys of a run are the same bits either way.

A file that cannot be read or does not parse is ignored and rewritten; no folder, no memo.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from pathlib import Path

from ..analysis.string_stability import (
    CACHED_N_C,
    StringStability,
    cache_key,
    remember,
    string_stability_cached,
)
from ..errors import DelaysyncError

__all__ = ["MEMO_VERSION", "memo_path", "string_stability_memo"]

#: part of every memo's name: bump when :func:`string_stability` computes anything differently
MEMO_VERSION = 1


def memo_path(folder: Path, key: tuple) -> Path:
    """The memo file of ``key`` (:func:`~delaysync.analysis.string_stability.cache_key`) in ``folder``."""
    import numpy
    import scipy

    # the libraries' versions too: another scipy's optimiser may stop a last digit elsewhere, and a
    # memo must give what computing would give now
    tag = f"string-stability v{MEMO_VERSION} n_c={CACHED_N_C} numpy {numpy.__version__} scipy {scipy.__version__}"
    h = hashlib.sha256(tag.encode())
    for part in key:
        h.update(repr(part).encode() if isinstance(part, float) else part)
        h.update(b"\0")
    return folder / f"ssm_{h.hexdigest()[:32]}.json"


def _folder() -> Path | None:
    from ..simulation.engines.kernel_cache import kernel_dir

    try:
        return kernel_dir()
    except (DelaysyncError, OSError):
        return None


def _read(path: Path) -> StringStability | None:
    try:
        d = json.loads(path.read_text())
        d["c_range"] = tuple(float(x) for x in d["c_range"])
        stab = StringStability(**d)
    except (OSError, ValueError, TypeError, KeyError):
        return None
    floats = ("hop_gain", "hop_gain_aligned", "growth_per_hop", "c_at_max", "omega_at_max", "state_gain")
    if not isinstance(stab.string_stable, bool) or not all(isinstance(getattr(stab, k), float) for k in floats):
        return None  # NaN and ±inf come back as floats (json writes NaN, Infinity)
    return stab


def _write(path: Path, stab: StringStability) -> None:
    data = json.dumps({k: (float(v) if isinstance(v, float) else v) for k, v in stab.to_full_dict().items()})
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-", suffix=".json")
        with os.fdopen(fd, "w") as fh:
            fh.write(data)
        os.replace(tmp, path)
    except OSError:  # a full disk or a read-only folder: no memo this time
        if "tmp" in locals() and os.path.lexists(tmp):
            os.unlink(tmp)


def string_stability_memo(pairs, c_min: float, c_max: float) -> StringStability:
    """:func:`~delaysync.analysis.string_stability.string_stability_cached`, remembered across processes."""
    key = cache_key(pairs, c_min, c_max)
    folder = _folder()
    if folder is None:
        return string_stability_cached(pairs, c_min, c_max)
    path = memo_path(folder, key)
    stab = _read(path)
    if stab is not None:
        remember(key, stab)
        return stab
    stab = string_stability_cached(pairs, c_min, c_max)
    _write(path, stab)
    return stab
