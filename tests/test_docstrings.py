"""Numpydoc coverage of the public API (issue 13: ≥ 95 % of public callables with parameters).

The public callables are the names of ``delaysync.__all__`` and the public methods of its
classes (inherited ones included when they are defined in delaysync). A callable counts when it
takes at least one parameter besides ``self``/``cls``; it is documented when numpydoc's parser
finds a Parameters section in its docstring. For a class the callable is its constructor, and
a dataclass may document its fields under Attributes instead (numpydoc's convention for
dataclasses). Exceptions are left out: their constructor is ``Exception``'s message.
"""

from __future__ import annotations

import inspect

from numpydoc import docscrape  # in the test extra, so this measure never skips silently

import delaysync

MIN_COVERAGE = 0.95


def _parameters(fn) -> list[str]:
    try:
        sig = inspect.signature(fn)
    except (TypeError, ValueError):  # builtins without a signature
        return []
    return [n for n in sig.parameters if n not in ("self", "cls") and not n.startswith("_")]


def _methods(cls):
    for name, _ in inspect.getmembers(cls):
        if name.startswith("_"):
            continue
        raw = inspect.getattr_static(cls, name)
        if isinstance(raw, property):
            continue
        fn = raw.__func__ if isinstance(raw, (staticmethod, classmethod)) else raw
        if inspect.isfunction(fn) and fn.__module__.startswith("delaysync"):
            yield name, getattr(cls, name)


def public_callables() -> list[tuple[str, object, bool]]:
    """(qualified name, object, is_class) of every public callable with parameters."""
    out = []
    for name in dict.fromkeys(delaysync.__all__):
        obj = getattr(delaysync, name)
        if inspect.isclass(obj):
            if issubclass(obj, BaseException):
                continue
            if _parameters(obj):
                out.append((name, obj, True))
            out += [(f"{name}.{m}", fn, False) for m, fn in _methods(obj) if _parameters(fn)]
        elif callable(obj) and _parameters(obj):
            out.append((name, obj, False))
    return out


def documented(obj, is_class: bool) -> bool:
    doc = docscrape.NumpyDocString(inspect.getdoc(obj) or "")
    return bool(doc["Parameters"]) or (is_class and bool(doc["Attributes"]))


def test_the_measure_sees_the_api():
    names = {q for q, _, _ in public_callables()}
    # a constructor, a function, a classmethod, a method inherited from the base class
    assert {"Agent", "simulate", "Tree.from_edges", "HomogeneousProtocol.controller_for"} <= names
    assert not any(q.split(".")[-1].startswith("_") for q in names)


def test_undocumented_callable_is_counted_as_such():
    def f(x):
        """No sections."""

    def g(x):
        """Summary.

        Parameters
        ----------
        x : int
        """

    assert not documented(f, False) and documented(g, False)


def test_numpydoc_parameters_coverage():
    items = public_callables()
    missing = [q for q, obj, is_class in items if not documented(obj, is_class)]
    coverage = 1 - len(missing) / len(items)
    assert coverage >= MIN_COVERAGE, (
        f"{coverage:.1%} of {len(items)} public callables with parameters have a numpydoc "
        f"Parameters section (≥ {MIN_COVERAGE:.0%} asked); missing: {', '.join(missing)}"
    )
