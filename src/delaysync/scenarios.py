"""Deprecated module (0.2.0, removed in 0.4): scenario files live in :mod:`delaysync.io`.

``from delaysync.scenarios import load_scenario`` keeps working with a DeprecationWarning;
import from ``delaysync`` or ``delaysync.io`` instead.
"""

import warnings

from .io.scenario import (
    Scenario,
    build_scenario,
    builtin_names,
    builtin_text,
    load_scenario,
    parse_scenario,
    read_scenario_text,
)
from .io.toml import builtin_files, check_keys, read_toml_source

__all__ = [
    "Scenario",
    "build_scenario",
    "builtin_files",
    "builtin_names",
    "builtin_text",
    "check_keys",
    "load_scenario",
    "parse_scenario",
    "read_scenario_text",
    "read_toml_source",
]

warnings.warn(
    "delaysync.scenarios is deprecated and removed in 0.4; import from delaysync.io (or delaysync)",
    DeprecationWarning,
    stacklevel=2,
)
