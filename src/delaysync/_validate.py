"""The one checker for user-given numbers: matrices, vectors, integers, floats and booleans.

Every function takes the value and the name of the field it came from (``"agent.A"``,
``"network.root_delay"``, ...) and either returns a clean Python/numpy value or raises a
:class:`~delaysync.errors.DelaysyncError` subclass whose one-line message names that field.
Strict on purpose: booleans and strings are not numbers (``B = [["1"]]`` is refused), integers
beyond int64 and values that overflow double precision are refused, and so are NaN and inf.
"""

from __future__ import annotations

import math
import numbers
import warnings

import numpy as np

from .errors import DelaysyncError, ModelError

__all__ = [
    "MAX_ENTRY",
    "as_matrix",
    "as_vector",
    "as_int",
    "as_float",
    "as_bool",
    "require_protocol",
    "require_type",
    "models_keyword",
]

_INT64 = 2**63

#: Largest modulus of a matrix entry: a product of three such entries is still finite, so a model's
#: analysis and design (norms, Schur forms, Riccati equations) do not overflow on a finite input.
MAX_ENTRY = 1e100


def _bad_leaf(value) -> str | None:
    """Why a scalar is not a number, or None when it is one."""
    if isinstance(value, (bool, np.bool_)):
        return "booleans"
    if isinstance(value, (str, bytes)):
        return "strings"
    if isinstance(value, numbers.Integral) and not -_INT64 <= int(value) < _INT64:
        return "integers beyond 64 bits"
    return None


def _bad_entries(value) -> str | None:
    """Walk nested lists/tuples (and object arrays) for entries that are not numbers."""
    if isinstance(value, np.ndarray):
        if value.dtype == bool:
            return "booleans"
        if value.dtype.kind in "USV":
            return "strings"
        if value.dtype.kind != "O":
            return None
        value = value.tolist()
    if isinstance(value, (list, tuple)):
        for v in value:
            why = _bad_entries(v)
            if why:
                return why
        return None
    return _bad_leaf(value)


def _real_part(value, what: str, error: type[DelaysyncError]):
    """``value`` itself, or the real part of a complex array whose imaginary part is zero.

    numpy's float conversion drops an imaginary part with a warning only (issue 17: ``Agent(A * 1j,
    B, C)`` became the zero matrix); a model with complex entries is not a real system, so refused.
    """
    if not isinstance(value, (list, tuple, np.ndarray, complex, np.complexfloating)):
        return value
    try:
        arr = np.asarray(value)  # one C pass over nested lists
    except (TypeError, ValueError):  # ragged: reported by the caller
        return value
    if arr.dtype.kind != "c":
        return value
    with np.errstate(invalid="ignore"):
        if np.any(arr.imag != 0):
            raise error(f"{what} must be real; it has complex entries (e.g. {arr.flat[np.flatnonzero(arr.imag)[0]]})")
    return arr.real.copy()


def require_type(value, cls, name: str, hint: str = ""):
    """``value`` if it is an instance of ``cls``, else a ``TypeError`` naming the argument ``name``.

    For the Python API's object arguments (a tree, an exosystem, a result): ``None`` or a wrong
    object is refused at the boundary instead of an ``AttributeError`` from deep inside.
    """
    if not isinstance(value, cls):
        kinds = " or ".join(c.__name__ for c in (cls if isinstance(cls, tuple) else (cls,)))
        raise TypeError(f"{name} must be a {kinds}{hint}; got {type(value).__name__}")
    return value


def require_protocol(protocol, name: str = "protocol"):
    """``protocol`` if it is a designed protocol (what :func:`delaysync.design` returns), else a ``TypeError``.

    Duck-typed on the protocol's interface, so this lowest layer does not import the design layer.
    """
    if not all(callable(getattr(protocol, m, None)) for m in ("controllers", "design_certificate")) or not hasattr(
        protocol, "heterogeneous"
    ):
        raise TypeError(
            f"{name} must be a designed protocol (from delaysync.design or design_heterogeneous); "
            f"got {type(protocol).__name__}"
        )
    return protocol


def _to_float_array(value, what: str, error: type[DelaysyncError]) -> np.ndarray:
    why = _bad_entries(value)
    if why:
        raise error(f"{what} must hold numbers, not {why}")
    value = _real_part(value, what, error)
    try:
        with np.errstate(over="raise"):
            return np.array(value, dtype=float)
    except (OverflowError, FloatingPointError):
        raise error(f"{what} has entries too large for double precision") from None
    except (TypeError, ValueError):
        return None


def as_matrix(
    value, name: str, *, rows: int | None = None, cols: int | None = None, error: type[DelaysyncError] = ModelError
) -> np.ndarray:
    """A finite 2-D float array from ``value``, or ``error`` naming the matrix ``name``.

    A scalar counts as a 1×1 matrix; a flat list counts as one row when ``cols`` says so. Entries
    beyond ±:data:`MAX_ENTRY` are refused (a model with them overflows double precision).
    """
    what = f"matrix {name}"
    arr = _to_float_array(value, what, error)
    if arr is None:
        raise error(f"{what} must be a list of rows of numbers")
    if arr.ndim == 1 and arr.size and rows is None and cols is not None and cols == arr.size:
        arr = arr.reshape(1, -1)
    if arr.ndim == 0:
        arr = arr.reshape(1, 1)
    if arr.ndim != 2:
        raise error(f"{what} must be 2-D (a list of rows); got {arr.ndim} dimensions")
    if arr.size == 0:
        raise error(f"{what} is empty")
    if not np.all(np.isfinite(arr)):
        raise error(f"{what} has non-finite entries (NaN or inf)")
    if np.max(np.abs(arr)) > MAX_ENTRY:
        raise error(f"{what} has entries beyond ±{MAX_ENTRY:g} (max |entry| = {np.max(np.abs(arr)):.3g})")
    if rows is not None and arr.shape[0] != rows:
        raise error(f"{what} has {arr.shape[0]} rows, expected {rows} (shape {arr.shape})")
    if cols is not None and arr.shape[1] != cols:
        raise error(f"{what} has {arr.shape[1]} columns, expected {cols} (shape {arr.shape})")
    return arr


def as_vector(value, name: str, *, size: int | None = None, error: type[DelaysyncError] = ModelError) -> np.ndarray:
    """A finite 1-D float array from ``value`` (a row or column matrix is flattened), or ``error``."""
    what = f"vector {name}"
    arr = _to_float_array(value, what, error)
    if arr is None or arr.ndim > 2 or (arr.ndim == 2 and min(arr.shape) != 1):
        raise error(f"{what} must be a list of numbers")
    arr = arr.reshape(-1)
    if not np.all(np.isfinite(arr)):
        raise error(f"{what} has non-finite entries (NaN or inf)")
    if size is not None and arr.size != size:
        raise error(f"{what} has {arr.size} entries, expected {size}")
    return arr


def _range_text(low) -> str:
    if low == 1:
        return "a positive integer"
    return "an integer" if low is None else f"an integer ≥ {low}"


def as_int(
    value,
    name: str,
    *,
    low: int | None = None,
    high: int | None = None,
    integral_float: bool = False,
    error: type[DelaysyncError] = DelaysyncError,
) -> int:
    """A Python int from ``value`` with ``low ≤ value ≤ high``, or ``error`` naming ``name``.

    Booleans and strings are refused; a float with an integral value (``3.0``) is accepted only
    with ``integral_float=True`` (scenario files may write delays that way). Beyond ``high`` the
    message says the value is too large rather than out of range.
    """
    want = _range_text(low)
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise error(f"{name} must be {want}; got {value!r}")
    if not isinstance(value, numbers.Integral):
        if not (integral_float and math.isfinite(value) and float(value).is_integer()):
            raise error(f"{name} must be {want}; got {value!r}")
    value_int = int(value)
    if low is not None and value_int < low:
        raise error(f"{name} must be {want if low == 1 else f'≥ {low}'}; got {value!r}")
    if high is not None and value_int > high:
        raise error(f"{name} = {value!r} is too large (at most {high})")
    if not -_INT64 <= value_int < _INT64:
        raise error(f"{name} = {value!r} is too large (beyond 64 bits)")
    return value_int


def as_float(
    value, name: str, *, positive: bool = False, nonnegative: bool = False, error: type[DelaysyncError] = DelaysyncError
) -> float:
    """A finite Python float from ``value`` (optionally > 0 or ≥ 0), or ``error`` naming ``name``."""
    want = "a positive number" if positive else ("a number ≥ 0" if nonnegative else "a number")
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise error(f"{name} must be {want}; got {value!r}")
    try:
        out = float(value)
    except OverflowError:
        raise error(f"{name} = {value!r} is too large for double precision") from None
    if not math.isfinite(out):
        raise error(f"{name} must be {want}; got {value!r}")
    if (positive and not out > 0) or (nonnegative and not out >= 0):
        raise error(f"{name} must be {'positive' if positive else '≥ 0'}; got {value!r}")
    return out


def as_bool(value, name: str, *, error: type[DelaysyncError] = DelaysyncError) -> bool:
    """``value`` if it is a boolean (true/false in TOML), else ``error`` naming ``name``."""
    if not isinstance(value, (bool, np.bool_)):
        raise error(f"{name} must be true or false; got {value!r}")
    return bool(value)


def models_keyword(func: str, models, agents):
    """``models=``, or 0.3's ``agents=`` with a DeprecationWarning (removed in 0.4).

    ``agents`` was a count in ``generate()`` and scenario files but the per-agent models in
    ``simulate``/``certify``/``make_groups``; the models are now ``models=``.
    """
    if agents is None:
        return models
    if models is not None:
        raise TypeError(f"{func}() got both models= and its deprecated name agents=; pass models= only")
    warnings.warn(
        f"{func}(agents=...) is deprecated and removed in 0.4; pass the models as models=",
        DeprecationWarning,
        stacklevel=3,
    )
    return agents
