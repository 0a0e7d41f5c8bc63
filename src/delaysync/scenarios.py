"""Scenario files — kept for ``from delaysync.scenarios import load_scenario``; the code is in :mod:`delaysync.io`."""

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
