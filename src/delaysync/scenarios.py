"""Deprecated module (0.2.0, removed in 0.4): scenario files live in :mod:`delaysync.io`.

``from delaysync.scenarios import load_scenario`` keeps working with a DeprecationWarning;
import from ``delaysync`` or ``delaysync.io`` instead.
"""

import warnings

from .io import scenario as _scenario
from .io import toml as _toml

# 0.2's names, each forwarded to the module that holds it now (the lists live there, once)
_HOME = dict.fromkeys(
    ("Scenario", "build_scenario", "builtin_names", "builtin_text", "load_scenario", "parse_scenario"), _scenario
)
_HOME.update(read_scenario_text=_scenario, builtin_files=_toml, check_keys=_toml, read_toml_source=_toml)
__all__ = sorted(_HOME)


def __getattr__(name: str):
    if name in _HOME:
        return getattr(_HOME[name], name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return __all__


warnings.warn(
    "delaysync.scenarios is deprecated and removed in 0.4; import from delaysync.io (or delaysync)",
    DeprecationWarning,
    stacklevel=2,
)
