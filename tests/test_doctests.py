"""Run the Examples sections of the docstrings as doctests (issue 13: ≥ 10, all run by the suite).

Every module of the installed package is collected by walking it, so modules added or moved by
a restructure are picked up without editing this file. ``__main__`` is skipped (importing it
runs the CLI). Numbers print as in numpy < 2 (``1.0``, not ``np.float64(1.0)``), so examples
read like the paper's values.
"""

from __future__ import annotations

import doctest
import importlib
import pkgutil
import warnings

import numpy as np
import pytest

import delaysync

MIN_EXAMPLES = 10
FLAGS = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE


def _module_names() -> list[str]:
    names = [delaysync.__name__]
    for info in pkgutil.walk_packages(delaysync.__path__, prefix=delaysync.__name__ + "."):
        if info.name.rsplit(".", 1)[-1] != "__main__":
            names.append(info.name)
    return sorted(names)


def _import(name: str):
    # the 0.1 module names kept as shims (structure, scenarios, ...) warn on import, by design
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        return importlib.import_module(name)


def _tests(name: str) -> list[doctest.DocTest]:
    module = _import(name)
    finder = doctest.DocTestFinder(exclude_empty=True)
    # only docstrings defined in this module: a re-export is tested where it is defined
    return [t for t in finder.find(module, name) if t.examples and _defined_in(t, module)]


def _defined_in(test: doctest.DocTest, module) -> bool:
    return test.filename is None or test.filename == getattr(module, "__file__", None)


@pytest.fixture
def numpy_legacy_print():
    old = np.get_printoptions()
    np.set_printoptions(legacy="1.25")
    yield
    np.set_printoptions(**old)


@pytest.mark.parametrize("name", _module_names())
def test_docstring_examples(name, numpy_legacy_print):
    runner = doctest.DocTestRunner(optionflags=FLAGS)
    for t in _tests(name):
        runner.run(t)
    res = runner.summarize(verbose=False)
    assert res.failed == 0, f"{res.failed} of {res.attempted} docstring examples failed in {name} (output above)"


def test_enough_docstring_examples():
    total = sum(len(_tests(name)) for name in _module_names())  # docstrings with an Examples section
    assert total >= MIN_EXAMPLES, f"{total} docstrings with examples in the package; issue 13 asks for ≥ {MIN_EXAMPLES}"
