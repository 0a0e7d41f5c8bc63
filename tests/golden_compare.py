"""Comparing an output with its golden by meaning, not by round-off digits (for tests only).

A golden pins what a run *says*: verdicts, statuses, settling steps, path delays, horizons and
every other integer, boolean or string exactly; bounds, ρ, peaks, gains and design matrices to
1e-9 relative (these are computed once by linear algebra, far above float64's ε). Errors are
different: after a transient of size *peak* float64 resolves an error only down to its round-off
floor, ``FLOOR_FACTOR · ε · max(peak, 1)`` (the rule delaysync's verdicts use, written out here
independently), and below it the digits are noise that changes with the operation order of an
engine (numpy vs compiled kernels, a BLAS, a numpy version). So an error is compared as

* "below the floor" when both values are at or below it (equal, whatever their digits), else
* |want − got| ≤ floor + 1e-9 · |want| (above the floor the noise is at most the floor).

The tolerance is derived from the floor of the document itself (its transient peak), never a
fixed absolute number: a fixed ``abs_tol = 1e-12`` let a 100× wrong round-off floor (6e-14 vs
6e-16) pass.

Three more quantities are zero in exact arithmetic, so their digits are round-off too (they
changed between two machines with the same numpy and scipy, from OpenBLAS's kernels alone):

* a matrix entry is judged against the *whole matrix's* largest entry (a structural zero of a
  column vector ``[[1e-15], [0.07]]`` comes out 8e-16 on one machine and 1.5e-15 on another);
* a residual of :data:`RESIDUAL_KEYS` (``tf_deviation``: how far a model's transfer is from the
  target's, 1e-14 when it matches) is compared as "at most its tolerance" or its value;
* a spectral radius that may be zero (keys for which :func:`unit_scale` holds:
  ``hidden_spectral_radius``) is judged on the scale of the unit circle it is compared with: to
  1e-9 absolute (2e-17 and 1.9e-17 are one nilpotent block). The ``rho_*`` keys (ρ(A), ρ_network,
  …, never near zero) keep 1e-9 relative.
"""

from __future__ import annotations

import math

#: float64 machine epsilon, written out (2⁻⁵²)
EPS = 2.0**-52
#: the round-off floor is FLOOR_FACTOR · ε · max(peak, 1) (SPEC §7: "≈ ε · transient peak", with margin)
FLOOR_FACTOR = 100.0
#: relative tolerance of every float that is not an error
REL = 1e-9
#: keys whose values are delayed-regulation errors ‖e_i(k)‖ (or dicts / lists of them)
ERROR_KEYS = frozenset({"max_error_final", "errors_final", "final_error", "worst_error"})
#: residuals that are zero in exact arithmetic → the tolerance below which their digits mean nothing
RESIDUAL_KEYS = {"tf_deviation": 1e-9}


def unit_scale(key: str) -> bool:
    """Spectral radii that may be zero: their scale is the unit circle (stability), not their own size."""
    return key.endswith("spectral_radius")


def roundoff_floor(peak) -> float:
    """FLOOR_FACTOR · ε · max(peak, 1); infinite for a missing or non-finite peak."""
    if peak is None or not math.isfinite(peak):
        return math.inf
    return FLOOR_FACTOR * EPS * max(float(peak), 1.0)


def document_floor(doc: dict) -> float:
    """The round-off floor of a ``run --json`` document, a sweep row or a sweep summary (from its peak)."""
    for key in ("transient_peak", "max_transient_peak"):
        if key in doc:
            return roundoff_floor(doc[key])
    return 0.0  # no errors in this document (design, check)


def _is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _error_diff(want, got, floor: float, path: str) -> list[str]:
    if want is None or got is None:
        return [] if want is got else [f"{path}: {want!r} vs {got!r}"]
    if not _is_number(got):
        return [f"{path}: {want!r} vs {got!r} (not a number)"]
    if math.isnan(want) or math.isnan(got):
        return [] if math.isnan(want) and math.isnan(got) else [f"{path}: {want!r} vs {got!r}"]
    if abs(want) <= floor and abs(got) <= floor:
        return []  # both below the round-off floor: the same meaning, whatever the digits
    if abs(want - got) <= floor + REL * abs(want):
        return []
    return [f"{path}: error {want!r} vs {got!r} (floor {floor:.3g})"]


def _float_diff(want: float, got, scale: float, path: str) -> list[str]:
    if not _is_number(got):
        return [f"{path}: {want!r} vs {got!r} (not a number)"]
    if math.isnan(want) or math.isnan(got):
        return [] if math.isnan(want) and math.isnan(got) else [f"{path}: {want!r} vs {got!r}"]
    if math.isinf(want) or math.isinf(got):
        return [] if want == got else [f"{path}: {want!r} vs {got!r}"]
    # a matrix entry is judged against the matrix's largest entry (a structural zero may come out 1e-17)
    if math.isclose(want, got, rel_tol=REL, abs_tol=REL * 1e-3 * scale):
        return []
    return [f"{path}: {want!r} vs {got!r}"]


def _scale(values: list) -> float:
    """Largest magnitude among the numbers of a (nested) list: the amplitude of a matrix or vector."""
    out = 0.0
    for v in values:
        if isinstance(v, list):
            out = max(out, _scale(v))
        elif _is_number(v) and math.isfinite(v):
            out = max(out, abs(float(v)))
    return out


def diff(want, got, *, ignored=frozenset(), floor: float | None = None, error=False, scale=0.0, path="") -> list[str]:
    """Every difference in meaning between ``want`` (the golden) and ``got``, as readable lines.

    ``floor`` defaults to the document's own round-off floor (:func:`document_floor` of the
    top-level dict); values under :data:`ERROR_KEYS` are compared against it, in ratios
    (``worst_error_over_bound``) against floor / bound.
    """
    if isinstance(want, dict):
        if floor is None:
            floor = document_floor(want)
        if not isinstance(got, dict):
            return [f"{path}: {type(got).__name__}, not an object"]
        out = [f"{path}.{k}: only in one" for k in sorted(set(want) ^ set(got), key=str) if k not in ignored]
        for k in want:
            if k in ignored or k not in got:
                continue
            sub_floor, sub_error = floor, error or k in ERROR_KEYS
            if k == "worst_error_over_bound" and _is_number(want.get("worst_error")) and want[k]:
                sub_floor, sub_error = floor * want[k] / want["worst_error"], True  # floor / bound
            if k in RESIDUAL_KEYS:
                sub_floor, sub_error = RESIDUAL_KEYS[k], True
            sub_scale = 1e3 if unit_scale(str(k)) else 0.0  # a matrix of scale 1e3 has abs_tol REL·1e-3·1e3 = REL
            out += diff(
                want[k], got[k], ignored=ignored, floor=sub_floor, error=sub_error, scale=sub_scale, path=f"{path}.{k}"
            )
        return out
    if isinstance(want, list):
        if not isinstance(got, list) or len(want) != len(got):
            return [f"{path}: {want!r} vs {got!r}"]
        s = max(scale, _scale(want))  # a row of a matrix is judged against the whole matrix
        return [
            d
            for i, (w, g) in enumerate(zip(want, got))
            for d in diff(w, g, ignored=ignored, floor=floor, error=error, scale=s, path=f"{path}[{i}]")
        ]
    if error and (want is None or _is_number(want)):
        return _error_diff(want, got, 0.0 if floor is None else floor, path)
    if isinstance(want, float):
        return _float_diff(want, got, scale, path)
    if _is_number(want) and _is_number(got) and isinstance(got, float):
        return [] if want == got else [f"{path}: {want!r} vs {got!r}"]  # 2 written as 2.0: same integer
    return [] if want == got and type(want) is type(got) else [f"{path}: {want!r} vs {got!r}"]
