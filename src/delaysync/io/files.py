"""Output files are written whole or not at all: a temporary file beside the target, then an atomic rename.

A kill (even SIGKILL) at any moment leaves either the old file or the new one, never a part.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path

from ..errors import DelaysyncError

__all__ = ["atomic_write", "atomic_write_text", "check_output_path"]


def check_output_path(path, suffixes: tuple[str, ...], what: str, error: type = DelaysyncError) -> Path:
    """Refuse, before any work, an output path with the wrong suffix or in a missing folder.

    Parameters
    ----------
    path : str or Path
        The file to be written.
    suffixes : tuple of str
        Allowed suffixes (lower case, with the dot); empty allows any.
    what : str
        The option or field named in the message (``"--out"``).
    error : type
        The :class:`~delaysync.errors.DelaysyncError` subclass raised.
    """
    p = Path(path)
    if suffixes and p.suffix.lower() not in suffixes:
        raise error(f"{what}: the file must end in {' or '.join(suffixes)}; got {str(path)!r}")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise error(f"{what}: directory {str(parent)!r} does not exist")
    return p


def atomic_write(path, write: Callable[[str], None], suffix: str | None = None, what: str = "output") -> None:
    """Call ``write(tmp)`` on a temporary file beside ``path``, fsync it, then rename it over ``path``.

    On any failure the temporary file is removed and ``path`` is left as it was. The result gets
    the mode a plain ``open()`` would give it (mkstemp makes 0600 files). An operating-system
    error (disk full, no permission) is bad input of the option ``what``, not a bug: it is raised
    as :class:`~delaysync.errors.DelaysyncError` naming the option and the file.
    """
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    try:
        fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=path.suffix if suffix is None else suffix, dir=folder)
    except OSError as exc:
        raise DelaysyncError(f"{what}: cannot write {str(path)!r} ({exc.strerror or exc})") from None
    os.close(fd)
    try:
        write(tmp)
        mask = os.umask(0o22)
        os.umask(mask)
        os.chmod(tmp, 0o666 & ~mask)
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        _remove(tmp)
        raise DelaysyncError(f"{what}: cannot write {str(path)!r} ({exc.strerror or exc})") from None
    except BaseException:
        _remove(tmp)
        raise


def atomic_write_text(path, text: str, what: str = "output") -> None:
    """Write ``text`` (UTF-8, ``\\n`` line ends) to ``path`` whole or not at all."""

    def _w(tmp: str) -> None:
        with open(tmp, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)

    atomic_write(path, _w, what=what)


def _remove(tmp: str) -> None:
    if os.path.exists(tmp):
        os.unlink(tmp)
