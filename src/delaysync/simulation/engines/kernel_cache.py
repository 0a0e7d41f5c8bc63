"""The folder of generated kernels, and loading a generated module from it without trusting its contents.

The compiled engine writes each generated module (``dsk_<hash>.py``) to a cache folder, and numba
keeps the compiled machine code beside it (``__pycache__``, pickles). Whatever is in that folder
runs as the user, so:

* the folder is ``$DELAYSYNC_KERNEL_DIR``, else ``$XDG_CACHE_HOME/delaysync/kernels`` (default
  ``~/.cache``), else ``$TMPDIR/delaysync-kernels-<uid>``; it is created with mode 0700, and an
  existing one is used only when it is a real folder (not a symlink, checked with ``lstat``), owned
  by the user and writable by nobody else. Anything else is refused with a one-line
  :class:`~delaysync.errors.DelaysyncError` naming the folder and the variable to override it:
  another local user who plants ``/tmp/delaysync-kernels-<uid>`` (mode 0777, with a module under
  its predictable name) gets nothing run;
* the module executed is the source generated in this process, compiled from memory: the file on
  disk is only compared with it (read with ``O_NOFOLLOW``) and rewritten atomically when it differs
  (an edited module, a planted symlink), which also changes the source stamp numba keys its cache
  on, so stale machine code is recompiled rather than loaded.

numba's own cache files are trusted because nobody else can write the folder; when loading a module
fails and it has cache entries (a truncated pickle, issue 17), they are deleted and the module is
compiled afresh, once; a ``NUMBA_CACHE_DIR``
set by the user moves them elsewhere, under the user's responsibility.
"""

from __future__ import annotations

import errno
import os
import stat
import sys
import tempfile
import types
from pathlib import Path

from ...errors import DelaysyncError

__all__ = ["KERNEL_DIR_ENV", "kernel_dir", "load_module", "secure_folder"]

#: Environment variable naming the kernel folder (overrides the defaults).
KERNEL_DIR_ENV = "DELAYSYNC_KERNEL_DIR"


def _refuse(folder: Path, why: str) -> DelaysyncError:
    return DelaysyncError(
        f"compiled engine: kernel folder {str(folder)!r} {why}; generated code runs from it, so it must be a "
        f"folder owned by you and writable only by you (chmod 700 it, or set {KERNEL_DIR_ENV} to such a folder)"
    )


def _uid() -> int | None:
    return os.getuid() if hasattr(os, "getuid") else None


def secure_folder(folder: Path) -> Path:
    """Create ``folder`` (mode 0700) if missing, then check it: a real folder, ours, writable only by us.

    Raises ``OSError`` when it cannot be created (the caller may try another place) and
    :class:`~delaysync.errors.DelaysyncError` when it exists but is not safe.
    """
    folder = Path(folder)
    try:
        os.lstat(folder)
    except FileNotFoundError:
        folder.parent.mkdir(parents=True, exist_ok=True)
        try:
            os.mkdir(folder, 0o700)
        except FileExistsError:  # created meanwhile (another run): checked below like any existing one
            pass
    st = os.lstat(folder)
    if stat.S_ISLNK(st.st_mode):
        raise _refuse(folder, "is a symbolic link")
    if not stat.S_ISDIR(st.st_mode):
        raise _refuse(folder, "is not a folder")
    uid = _uid()
    if uid is not None and st.st_uid != uid:
        raise _refuse(folder, f"is owned by uid {st.st_uid}, not by you (uid {uid})")
    if uid is not None and st.st_mode & 0o022:
        raise _refuse(folder, f"is writable by others (mode {stat.S_IMODE(st.st_mode):o})")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise PermissionError(errno.EACCES, "not writable", str(folder))
    return folder


def kernel_dir() -> Path:
    """The checked kernel folder (see the module docstring for the order and the checks)."""
    env = os.environ.get(KERNEL_DIR_ENV)
    if env:
        cands = [Path(env)]
    else:
        cache = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
        cands = [
            Path(cache) / "delaysync" / "kernels",
            Path(tempfile.gettempdir()) / f"delaysync-kernels-{_uid() or 0}",
        ]
    for d in cands:
        try:
            folder = secure_folder(d)
            secure_folder(folder / "__pycache__")  # numba's cache of the machine code (pickles)
            return folder
        except OSError:
            continue
    where = " or ".join(repr(str(d)) for d in cands)
    raise DelaysyncError(f"compiled engine: cannot create a writable kernel folder {where} (set {KERNEL_DIR_ENV})")


def _read_nofollow(path: Path) -> bytes | None:
    """The bytes of the regular file ``path`` (ours), or None if it is missing, a symlink or anything else."""
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))
    except OSError:  # missing, a symlink (ELOOP), unreadable: rewritten by the caller
        return None
    with os.fdopen(fd, "rb") as fh:
        st = os.fstat(fh.fileno())
        uid = _uid()
        if not stat.S_ISREG(st.st_mode) or (uid is not None and st.st_uid != uid):
            return None
        return fh.read()


def _write_atomic(path: Path, data: bytes) -> None:
    """Replace ``path`` (a planted symlink included, which is replaced, not followed) by ``data``."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-", suffix=".py")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    except BaseException:
        if os.path.lexists(tmp):
            os.unlink(tmp)
        raise


def load_module(src: str, file_name: str, module_name: str) -> types.ModuleType:
    """Execute the generated ``src`` as module ``module_name``, backed by ``kernel_dir() / file_name``.

    The code run is ``src`` itself, compiled from memory; the file is rewritten when its bytes
    differ, so numba's cache (keyed on the file's path and stamp) belongs to this very source.
    """
    path = kernel_dir() / file_name
    data = src.encode("utf-8")
    if _read_nofollow(path) != data:
        try:
            _write_atomic(path, data)
        except OSError as exc:
            raise DelaysyncError(
                f"compiled engine: cannot write kernel {str(path)!r} ({exc.strerror or exc}; set {KERNEL_DIR_ENV})"
            ) from None
    code = compile(src, str(path), "exec")
    try:
        return _exec_module(code, path, module_name)
    except Exception:
        # a corrupt cache entry (a pickle cut off by a full disk or a killed copy) fails every later
        # load the same way: delete this module's entries and compile afresh, once (issue 17)
        if not _purge_numba_cache(path):
            raise
    return _exec_module(code, path, module_name)


def _exec_module(code, path: Path, module_name: str) -> types.ModuleType:
    mod = types.ModuleType(module_name)
    mod.__file__ = str(path)
    sys.modules[module_name] = mod
    try:
        exec(code, mod.__dict__)  # eager signatures: compiles, or loads numba's cache
    except BaseException:
        sys.modules.pop(module_name, None)
        raise
    return mod


def _purge_numba_cache(path: Path) -> bool:
    """Delete numba's cache files (index ``.nbi``, data ``.nbc``) of the module ``path``; True if any were there."""
    found = False
    for f in (path.parent / "__pycache__").glob(f"{path.stem}.*"):
        if f.suffix in (".nbi", ".nbc"):
            found = True
            try:
                f.unlink()
            except FileNotFoundError:  # removed meanwhile by another run
                pass
    return found
