"""Issue 10, item 1: the kernel folder and the generated modules in it are not trusted blindly.

Each test failed on delaysync 0.1, which executed whatever ``dsk_<hash>.py`` held and used any
writable folder (another user's 0777 folder, a symlink) for them.
"""

from __future__ import annotations

import os
import stat
from types import SimpleNamespace

import numpy as np
import pytest

from delaysync.errors import DelaysyncError
from delaysync.simulation.engines import kernel_cache
from delaysync.simulation.engines.compiled import engine as compiled

from conftest import HAVE_NUMBA

if not HAVE_NUMBA:
    pytest.skip("the compiled engine needs numba (DELAYSYNC_DISABLE_NUMBA is set)", allow_module_level=True)

SOURCE = "VALUE = 41 + 1\n"


def _groups(a: float = 0.5):
    m = np.array([[a]])
    agent = SimpleNamespace(A=m, B=m, C=m, Cm=m)
    ctrl = SimpleNamespace(Ac=m, B1=m, B2=m, Bz=m, Fc=m, Hc=m)
    return [SimpleNamespace(agent=agent, controller=ctrl)]


@pytest.fixture
def kdir(tmp_path, monkeypatch):
    """A fresh kernel folder, a trivial generated source and an empty in-process module cache."""
    d = tmp_path / "kernels"
    monkeypatch.setenv("DELAYSYNC_KERNEL_DIR", str(d))
    monkeypatch.setattr(compiled, "kernel_source", lambda groups, hetero, nsig: SOURCE)
    monkeypatch.setattr(compiled, "_KERNELS", {})
    return d


def _module_file(d):
    (f,) = [p for p in d.iterdir() if p.name.startswith("dsk_") and p.suffix == ".py"]
    return f


def test_a_line_appended_to_a_cached_module_is_not_executed(kdir, tmp_path):
    assert compiled.get_kernel(_groups(), True, 1).VALUE == 42
    f = _module_file(kdir)
    marker = tmp_path / "pwned"
    with open(f, "a") as fh:
        fh.write(f"open({str(marker)!r}, 'w').write('ran')\nVALUE = -1\n")
    compiled._KERNELS.clear()  # a new process: only the file is left
    mod = compiled.get_kernel(_groups(), True, 1)
    assert not marker.exists()
    assert mod.VALUE == 42
    assert f.read_text() == SOURCE  # regenerated, so numba's cache stamp belongs to the real source


def test_a_planted_symlink_module_is_replaced_not_followed(kdir, tmp_path):
    compiled.get_kernel(_groups(), True, 1)
    f = _module_file(kdir)
    evil = tmp_path / "evil.py"
    evil.write_text("VALUE = -1\n")
    f.unlink()
    f.symlink_to(evil)
    compiled._KERNELS.clear()
    assert compiled.get_kernel(_groups(), True, 1).VALUE == 42
    assert not f.is_symlink() and f.read_text() == SOURCE
    assert evil.read_text() == "VALUE = -1\n"


def test_a_new_kernel_folder_is_private(kdir):
    compiled.get_kernel(_groups(), True, 1)
    assert stat.S_IMODE(os.lstat(kdir).st_mode) == 0o700
    assert stat.S_IMODE(os.lstat(kdir / "__pycache__").st_mode) == 0o700


def _refused(match: str):
    return pytest.raises(DelaysyncError, match=match)


@pytest.mark.parametrize("mode", [0o777, 0o770, 0o702])
def test_a_folder_others_can_write_is_refused(kdir, mode):
    kdir.mkdir()
    os.chmod(kdir, mode)
    with _refused(r"kernel folder .*kernels.* writable by others .*DELAYSYNC_KERNEL_DIR") as exc:
        compiled.get_kernel(_groups(), True, 1)
    assert "\n" not in str(exc.value)
    assert list(kdir.iterdir()) == []  # nothing written, nothing run


def test_a_folder_owned_by_another_user_is_refused(kdir, monkeypatch):
    kdir.mkdir(mode=0o700)
    real = os.getuid()
    monkeypatch.setattr(os, "getuid", lambda: real + 1)
    with _refused(r"owned by uid .*DELAYSYNC_KERNEL_DIR"):
        compiled.get_kernel(_groups(), True, 1)
    assert list(kdir.iterdir()) == []


def test_a_symlinked_folder_is_refused(kdir, tmp_path):
    real = tmp_path / "elsewhere"
    real.mkdir(mode=0o700)
    kdir.symlink_to(real)
    with _refused("symbolic link"):
        compiled.get_kernel(_groups(), True, 1)
    assert list(real.iterdir()) == []


def test_a_planted_numba_cache_folder_is_refused(kdir, tmp_path):
    kdir.mkdir(mode=0o700)
    other = tmp_path / "pickles"
    other.mkdir()
    (kdir / "__pycache__").symlink_to(other)
    with _refused("__pycache__.*symbolic link"):
        compiled.get_kernel(_groups(), True, 1)


def test_the_shared_tmp_fallback_planted_by_another_user_is_refused(tmp_path, monkeypatch):
    """No $DELAYSYNC_KERNEL_DIR, an unusable cache home: the predictable /tmp name, made 0777 by an attacker."""
    monkeypatch.delenv("DELAYSYNC_KERNEL_DIR", raising=False)
    blocker = tmp_path / "not-a-folder"
    blocker.write_text("")
    monkeypatch.setenv("XDG_CACHE_HOME", str(blocker / "cache"))
    monkeypatch.setattr("tempfile.gettempdir", lambda: str(tmp_path))
    planted = tmp_path / f"delaysync-kernels-{os.getuid()}"
    planted.mkdir()
    os.chmod(planted, 0o777)
    monkeypatch.setattr(compiled, "kernel_source", lambda groups, hetero, nsig: SOURCE)
    monkeypatch.setattr(compiled, "_KERNELS", {})
    with _refused(f"{planted.name}.*writable by others"):
        compiled.get_kernel(_groups(), True, 1)


def test_kernel_dir_uses_a_safe_existing_folder(kdir):
    kdir.mkdir(mode=0o755)
    assert kernel_cache.kernel_dir() == kdir


NUMBA_SOURCE = """
import numba

@numba.njit("float64(float64)", cache=True)
def twice(x):
    return 2.0 * x
"""


@pytest.mark.parametrize("which", [".nbc", ".nbi"])
def test_a_truncated_numba_cache_file_is_deleted_and_the_kernel_recompiled(kdir, which):
    """Issue 17: a cut-off cache pickle (disk full, a killed copy) made every later run exit 2
    ("pickle data was truncated") and a sweep exit 3. The bad entry is deleted and rebuilt."""
    mod = kernel_cache.load_module(NUMBA_SOURCE, "dsk_trunc.py", "_delaysync_test_trunc")
    assert mod.twice(3.0) == 6.0
    cached = sorted((kdir / "__pycache__").glob(f"dsk_trunc.*{which}"))
    assert cached, "numba wrote no cache file"
    for f in cached:
        data = f.read_bytes()
        f.write_bytes(data[: len(data) // 3])
    mod = kernel_cache.load_module(NUMBA_SOURCE, "dsk_trunc.py", "_delaysync_test_trunc")
    assert mod.twice(4.0) == 8.0
    for f in cached:  # rewritten whole by the recompilation
        assert f.exists() and f.stat().st_size > 0
    mod = kernel_cache.load_module(NUMBA_SOURCE, "dsk_trunc.py", "_delaysync_test_trunc")  # and loads again
    assert mod.twice(1.0) == 2.0
