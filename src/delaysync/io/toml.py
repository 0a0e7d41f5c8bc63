"""TOML in and out: sources (a path or a built-in name), strict key checks, and the writer (tomli-w).

Reading uses the standard library's ``tomllib``; writing uses ``tomli-w``, which escapes every
string TOML needs escaped (control characters such as U+007F included), so whatever delaysync
writes reads back to the same values.
"""

from __future__ import annotations

import os
import stat
import tomllib
from importlib import resources
from pathlib import Path

import numpy as np
import tomli_w

from ..errors import ScenarioError

__all__ = [
    "builtin_files",
    "builtin_text",
    "check_keys",
    "dump_toml",
    "parse_toml",
    "read_regular_text",
    "read_toml_source",
]

#: Largest scenario or sweep file read (bytes): the largest sensible one is a few hundred KiB.
MAX_TOML_BYTES = 16 * 2**20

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
        return read_regular_text(p, what, error), p.stem
    if str(source) in builtin_files(folder):
        return builtin_text(folder, str(source)), str(source)
    raise error(f"{what}: {str(source)!r} is neither a file nor a built-in {what} ({hint})")


def read_regular_text(path, what: str, error: type = ScenarioError, cap: int = MAX_TOML_BYTES) -> str:
    """The UTF-8 text of the regular file ``path``, at most ``cap`` bytes, else a one-line ``error``.

    A device (``/dev/zero``), a FIFO or a socket is refused without reading it: it is opened
    non-blocking (a FIFO without a writer would block the open) and checked with ``fstat`` on the
    open descriptor, so what is checked is what is read. At most ``cap + 1`` bytes are read, so a
    file growing meanwhile cannot exhaust memory either (issue 17).
    """
    name = str(path)
    try:
        fd = os.open(name, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except FileNotFoundError:
        raise error(f"{what}: file {name!r} not found") from None
    except OSError as exc:
        raise error(f"{what}: cannot read {name!r} ({exc.strerror or exc})") from None
    with os.fdopen(fd, "rb") as fh:
        try:
            st = os.fstat(fd)
            if not stat.S_ISREG(st.st_mode):
                raise error(f"{what}: {name!r} is not a regular file")
            if st.st_size > cap:
                raise error(f"{what}: file {name!r} is larger than {cap // 2**20} MiB ({st.st_size} bytes)")
            data = fh.read(cap + 1)
        except OSError as exc:
            raise error(f"{what}: cannot read {name!r} ({exc.strerror or exc})") from None
    if len(data) > cap:
        raise error(f"{what}: file {name!r} is larger than {cap // 2**20} MiB")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{what}: cannot read {name!r} (not UTF-8: {exc.reason} at byte {exc.start})") from None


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
