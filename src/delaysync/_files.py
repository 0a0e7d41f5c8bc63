"""Output files are written whole or not at all (SPEC §6): temporary file, then atomic rename."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path

from .errors import DelaysyncError


def check_output_path(path, suffixes: tuple[str, ...], what: str, error: type = DelaysyncError) -> Path:
    """Refuse, before any work, an output path with the wrong suffix or in a missing folder."""
    p = Path(path)
    if suffixes and p.suffix.lower() not in suffixes:
        raise error(f"{what}: the file must end in {' or '.join(suffixes)}; got {str(path)!r}")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise error(f"{what}: directory {str(parent)!r} does not exist")
    return p


def atomic_write(path, write: Callable[[str], None], suffix: str | None = None) -> None:
    """Call ``write(tmp)`` on a temporary file beside ``path``, fsync it, then rename it over ``path``.

    On any failure the temporary file is removed and ``path`` is left as it was. The result gets
    the mode a plain ``open()`` would give it (mkstemp makes 0600 files).
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=path.suffix if suffix is None else suffix,
                               dir=path.parent if str(path.parent) else ".")
    os.close(fd)
    try:
        write(tmp)
        mask = os.umask(0o22)
        os.umask(mask)
        os.chmod(tmp, 0o666 & ~mask)
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
