"""Output files are written whole or not at all: a temporary file beside the target, then an atomic rename.

A kill (even SIGKILL) at any moment leaves either the old file or the new one, never a part; the
temporary file it may leave (``.tmp-<stem>-<random><suffix>``, a name only :func:`atomic_write`
makes) is removed by the next write of the same target once it is stale (untouched for
:data:`STALE_SECONDS`, so a write in progress in another process is left alone).
"""

from __future__ import annotations

import os
import re
import stat
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from ..errors import DelaysyncError

__all__ = ["STALE_SECONDS", "atomic_write", "atomic_write_text", "check_output_path", "remove_stale_temps"]

#: A temporary file of ours not modified for this long was left by a killed writer.
STALE_SECONDS = 600.0

#: mkstemp's random part: 8 characters from this set.
_RANDOM = "[a-z0-9_]{8}"


def check_output_path(path, suffixes: tuple[str, ...], what: str, error: type = DelaysyncError) -> Path:
    """Refuse, before any work, an output path that could not be written whole.

    Refused: an empty name, the wrong suffix, a missing or unwritable folder, an existing folder,
    and an existing file without write permission (a read-only file is not silently replaced).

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
    if not str(path).strip():
        raise error(f"{what}: the file name is empty")
    p = Path(path)
    if p.is_dir():
        raise error(f"{what}: {str(path)!r} is a directory, not a file")
    if suffixes and p.suffix.lower() not in suffixes:
        raise error(f"{what}: the file must end in {' or '.join(suffixes)}; got {str(path)!r}")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise error(f"{what}: directory {str(parent)!r} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise error(f"{what}: cannot write in directory {str(parent)!r} (permission denied)")
    try:
        st = os.stat(p)
    except OSError:
        st = None
    if st is not None and (not st.st_mode & 0o222 or not os.access(p, os.W_OK)):
        raise error(f"{what}: {str(path)!r} exists and is read-only; not replaced")
    _probe_folder(p, parent, what, error)
    return p


def _probe_folder(path: Path, folder: Path, what: str, error: type) -> None:
    """Create and remove a temporary file in ``folder`` exactly as :func:`atomic_write` will (issue 17).

    ``os.access`` answers for the permission bits only: ``/proc``, ``/sys``, a read-only mount, a
    full quota or a FUSE folder may say "writable" and still refuse a new file, which 0.2 found
    out only after the simulation.
    """
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".tmp-{_stem(path)}-", suffix=path.suffix, dir=folder)
    except OSError as exc:
        raise error(f"{what}: cannot create a file in directory {str(folder)!r} ({exc.strerror or exc})") from None
    os.close(fd)
    try:
        os.unlink(tmp)
    except OSError:
        pass


def _temp_pattern(path: Path, suffix: str) -> re.Pattern:
    return re.compile(rf"\.tmp-{re.escape(_stem(path))}-{_RANDOM}{re.escape(suffix)}")


def _stem(path: Path) -> str:
    return path.stem[:40]  # keeps the temporary name within the file system's limit


def remove_stale_temps(path, suffix: str | None = None, older_than: float = STALE_SECONDS) -> list[Path]:
    """Remove the temporary files of ``path`` left by a killed :func:`atomic_write`; returns them.

    Only regular files (not symlinks) owned by this user, named like ours for this very target
    and untouched for ``older_than`` seconds.
    """
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    pat = _temp_pattern(path, path.suffix if suffix is None else suffix)
    now, removed = time.time(), []
    try:
        names = [n for n in os.listdir(folder) if pat.fullmatch(n)]
    except OSError:
        return removed
    for n in names:
        f = folder / n
        try:
            st = os.lstat(f)
            ours = not hasattr(os, "getuid") or st.st_uid == os.getuid()
            if stat.S_ISREG(st.st_mode) and ours and now - st.st_mtime > older_than:
                os.unlink(f)
                removed.append(f)
        except OSError:  # gone meanwhile, or not ours to remove
            continue
    return removed


def atomic_write(path, write: Callable[[str], None], suffix: str | None = None, what: str = "output") -> None:
    """Call ``write(tmp)`` on a temporary file beside ``path``, fsync it, then rename it over ``path``.

    On any failure the temporary file is removed and ``path`` is left as it was. The result gets
    the mode a plain ``open()`` would give it (mkstemp makes 0600 files). An operating-system
    error (disk full, no permission) is bad input of the option ``what``, not a bug: it is raised
    as :class:`~delaysync.errors.DelaysyncError` naming the option and the file.
    """
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    suffix = path.suffix if suffix is None else suffix
    remove_stale_temps(path, suffix)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".tmp-{_stem(path)}-", suffix=suffix, dir=folder)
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
