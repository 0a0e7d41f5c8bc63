"""TOML in and out: sources (a path or a built-in name), strict key checks, and the writer (tomli-w).

Reading uses the standard library's ``tomllib``; writing uses ``tomli-w``, which escapes every
string TOML needs escaped (control characters such as U+007F included), so whatever delaysync
writes reads back to the same values.
"""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path

import numpy as np
import tomli_w

from ..errors import ScenarioError

__all__ = ["builtin_files", "builtin_text", "check_keys", "dump_toml", "parse_toml", "read_toml_source"]

#: The package folder holding the built-in TOML files (``scenarios/``, ``sweeps/``).
BUILTIN = "builtin"


def builtin_files(folder: str) -> list[str]:
    """Names of the TOML files shipped in ``delaysync/builtin/<folder>/`` (without the suffix)."""
    files = resources.files("delaysync").joinpath(BUILTIN, folder)
    try:
        return sorted(p.name[:-5] for p in files.iterdir() if p.name.endswith(".toml"))
    except (FileNotFoundError, NotADirectoryError):
        return []


def builtin_text(folder: str, name: str) -> str:
    """The text of the built-in file ``name`` of ``folder`` (the caller checked that it exists)."""
    return resources.files("delaysync").joinpath(BUILTIN, folder, f"{name}.toml").read_text(encoding="utf-8")


def read_toml_source(source, folder: str, what: str, error: type, hint: str) -> tuple[str, str]:
    """(text, default name) of a TOML path or of a built-in file of ``folder``; errors say ``what``.

    A source ending in ``.toml`` or naming an existing file is a path; otherwise it must be the
    name of a built-in file.
    """
    p = Path(str(source))
    if p.suffix == ".toml" or p.exists():
        try:
            return p.read_text(encoding="utf-8"), p.stem
        except FileNotFoundError:
            raise error(f"{what}: file {str(source)!r} not found") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise error(f"{what}: cannot read {str(source)!r} ({exc})") from None
    if str(source) in builtin_files(folder):
        return builtin_text(folder, str(source)), str(source)
    raise error(f"{what}: {str(source)!r} is neither a file nor a built-in {what} ({hint})")


def parse_toml(text: str, what: str, error: type = ScenarioError) -> dict:
    """``tomllib.loads`` with a one-line error naming ``what``."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{what}: invalid TOML ({exc})") from None


def check_keys(d, allowed, where: str, error: type = ScenarioError) -> None:
    """A table whose keys are all allowed: unknown keys are errors (a typo must not be ignored)."""
    if not isinstance(d, dict):
        raise error(f"{where} must be a table")
    unknown = sorted(set(d) - set(allowed), key=str)
    if unknown:
        raise error(
            f"{where}: unknown key(s) {', '.join(repr(k) for k in unknown)} (allowed: {', '.join(sorted(allowed))})"
        )


def _plain(v):
    """numpy values and tuples as the Python values tomli-w writes; None entries dropped from tables."""
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items() if x is not None}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, np.ndarray):
        return _plain(v.tolist())
    if isinstance(v, np.bool_):
        return bool(v)
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.floating):
        return float(v)
    return v


def dump_toml(d: dict, header: str = "") -> str:
    """TOML text of the table ``d`` (tomli-w), after ``header`` written as ``#`` comment lines.

    A value with no TOML form raises ``TypeError``: delaysync builds these tables itself, so that
    is a bug, not bad input.
    """
    body = tomli_w.dumps(_plain(d))
    comments = "".join(f"# {line}\n" for line in header.splitlines())
    return comments + ("\n" if comments else "") + body
