"""Files in and out: TOML sources and the one typed scenario schema, scenarios, JSON, npz, atomic writes.

``toml`` (read a path or a built-in name, strict keys, write with tomli-w) · ``schema`` (the
typed tables shared by scenarios and sweeps) · ``scenario`` (resolve a scenario into models,
tree and options) · ``jsonout`` (valid JSON always) · ``npz`` (``run --out``) · ``files``
(written whole or not at all). May import the layers below it: models, network, design,
simulation; never ``sweep``, ``plotting`` or ``cli``.
"""

from .files import atomic_write, atomic_write_text, check_output_path
from .jsonout import dumps_json, json_safe
from .npz import run_arrays, write_npz_atomic
from .scenario import (
    Scenario,
    build_scenario,
    builtin_names,
    builtin_text,
    load_scenario,
    parse_scenario,
    read_scenario_text,
)
from .schema import ExosystemSpec, ModelSpec, NetworkSpec, ProtocolSpec, ScenarioSpec, SimulationSpec, SystemSpec
from .toml import builtin_files, check_keys, dump_toml, parse_toml, read_toml_source

__all__ = [
    "Scenario",
    "ScenarioSpec",
    "SystemSpec",
    "ModelSpec",
    "ExosystemSpec",
    "ProtocolSpec",
    "NetworkSpec",
    "SimulationSpec",
    "load_scenario",
    "parse_scenario",
    "build_scenario",
    "read_scenario_text",
    "builtin_names",
    "builtin_text",
    "builtin_files",
    "read_toml_source",
    "parse_toml",
    "check_keys",
    "dump_toml",
    "dumps_json",
    "json_safe",
    "run_arrays",
    "write_npz_atomic",
    "atomic_write",
    "atomic_write_text",
    "check_output_path",
]
