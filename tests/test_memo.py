"""The on-disk memo of the string-stability numbers (``delaysync.io.memo``): the same bits as computing them,
read without computing, a damaged file recomputed, one file per design and range, no folder no memo."""

import json
import math

import pytest

import delaysync as ds
from delaysync.analysis import string_stability as ss
from delaysync.examples import EX1_H, EX1_K, example1_agent
from delaysync.io import memo


@pytest.fixture
def pairs():
    return list(ds.design(example1_agent(), K=EX1_K, H=EX1_H).controllers())


@pytest.fixture
def folder(tmp_path, monkeypatch):
    d = tmp_path / "kernels"
    monkeypatch.setenv("DELAYSYNC_KERNEL_DIR", str(d))
    monkeypatch.setattr(ss, "_CACHE", {})
    return d


def _same(a, b):
    da, db = a.to_full_dict(), b.to_full_dict()
    assert da.keys() == db.keys()
    for k in da:
        x, y = da[k], db[k]
        assert x == y or (isinstance(x, float) and math.isnan(x) and math.isnan(y)), k
        assert type(x) is type(y), k


def test_memo_is_read_back_bit_for_bit_without_computing(pairs, folder, monkeypatch):
    computed = ss.string_stability(pairs, 1 / 3, 1 / 2, n_c=ss.CACHED_N_C)  # independent of both caches
    first = memo.string_stability_memo(pairs, 1 / 3, 1 / 2)
    _same(first, computed)
    files = list(folder.glob("ssm_*.json"))
    assert len(files) == 1
    monkeypatch.setattr(ss, "_CACHE", {})

    def boom(*a, **k):
        raise AssertionError("computed again")

    monkeypatch.setattr(ss, "string_stability", boom)
    again = memo.string_stability_memo(pairs, 1 / 3, 1 / 2)
    _same(again, computed)
    assert ss.string_stability_cached(pairs, 1 / 3, 1 / 2) is again  # the in-process memo holds it too


def test_damaged_memo_is_recomputed_and_rewritten(pairs, folder):
    good = memo.string_stability_memo(pairs, 1 / 3, 1 / 3)
    (path,) = folder.glob("ssm_*.json")
    wrong_type = {**good.to_full_dict(), "hop_gain": "1.0"}
    damages = ("{not json", json.dumps({"hop_gain": 1.0}), json.dumps({**good.to_full_dict(), "extra": 1}))
    for damage in damages + (json.dumps(wrong_type), json.dumps({**good.to_full_dict(), "string_stable": 1})):
        path.write_text(damage)
        ss._CACHE.clear()
        _same(memo.string_stability_memo(pairs, 1 / 3, 1 / 3), good)
        _same(memo._read(path), good)


def test_one_memo_per_design_and_range(pairs, folder):
    other = list(ds.design(example1_agent(), "partial-state").controllers())
    memo.string_stability_memo(pairs, 1 / 3, 1 / 3)
    memo.string_stability_memo(pairs, 1 / 3, 1 / 2)
    memo.string_stability_memo(other, 1 / 3, 1 / 3)
    keys = [ss.cache_key(pairs, 1 / 3, 1 / 3), ss.cache_key(pairs, 1 / 3, 1 / 2), ss.cache_key(other, 1 / 3, 1 / 3)]
    names = {memo.memo_path(folder, k).name for k in keys}
    assert len(names) == 3 and names == {p.name for p in folder.glob("ssm_*.json")}


def test_no_usable_folder_no_memo(pairs, tmp_path, monkeypatch):
    monkeypatch.setattr(ss, "_CACHE", {})
    bad = tmp_path / "not-a-folder"
    bad.write_text("")
    monkeypatch.setenv("DELAYSYNC_KERNEL_DIR", str(bad))
    stab = memo.string_stability_memo(pairs, 1 / 3, 1 / 3)
    _same(stab, ss.string_stability(pairs, 1 / 3, 1 / 3, n_c=ss.CACHED_N_C))


def test_memo_names_change_with_the_libraries(pairs, folder, monkeypatch):
    """A memo written under another numpy or scipy is not read: computing now might end a digit elsewhere."""
    import numpy
    import scipy

    key = ss.cache_key(pairs, 1 / 3, 1 / 3)
    here = memo.memo_path(folder, key)
    for lib in (numpy, scipy):
        with monkeypatch.context() as m:
            m.setattr(lib, "__version__", lib.__version__ + ".other")
            assert memo.memo_path(folder, key) != here, lib.__name__
    assert memo.memo_path(folder, key) == here
