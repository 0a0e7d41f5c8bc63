"""The results table of a sweep: CSV (and Parquet beside it when pyarrow is present), and its fingerprint.

After every completed batch the whole table is rewritten through a temporary file and
``os.replace``, so after a kill (even SIGKILL) it holds exactly the rows of the batches that
completed; ``--resume`` reads it back, checks the sweep's fingerprint (``FILE.meta.json``) and
runs the missing trials only.
"""

from __future__ import annotations

import csv
import io
import json
import os
from pathlib import Path

from ..io.files import atomic_write, atomic_write_text
from ..io.toml import read_regular_text
from .row import COLUMNS, TrialRow
from .schema import SweepError

__all__ = ["meta_path", "read_meta", "read_table", "write_meta", "write_table"]

#: Largest results table ``--resume`` reads (bytes; a row is about 300 bytes).
MAX_TABLE_BYTES = 2**30


def meta_path(path: Path) -> Path:
    """The fingerprint file beside the table: ``FILE.meta.json``."""
    return path.with_name(path.name + ".meta.json")


def write_meta(path: Path, meta: dict) -> None:
    atomic_write_text(meta_path(path), json.dumps(meta), what="--out")


def read_meta(path: Path) -> dict:
    """The fingerprint of an existing table (bad input when missing or unreadable)."""
    try:
        meta = json.loads(read_regular_text(meta_path(path), "--resume", SweepError))
    except ValueError:  # SweepError included: missing, not a regular file, too large, not JSON
        raise SweepError(f"--resume: {str(meta_path(path))!r} is missing or unreadable") from None
    if not isinstance(meta, dict):
        raise SweepError(f"--resume: {str(meta_path(path))!r} is not a delaysync sweep fingerprint")
    return meta


def _csv_lines(rows, ids) -> list[str]:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n")
    out = []
    for t in ids:
        w.writerow(rows[t].to_csv())
        out.append(buf.getvalue())
        buf.seek(0)
        buf.truncate()
    return out


def write_table(path: Path, rows: dict[int, TrialRow], lines: dict[int, str] | None = None) -> None:
    """Rewrite the whole table atomically, rows in trial order; Parquet too when pyarrow exists.

    ``lines`` caches each trial's formatted CSV line between calls (a sweep rewrites the table
    after every batch: formatting only the new rows keeps that O(new rows) in Python, not
    O(all rows)); a row must not change once it is in the cache.
    """
    lines = {} if lines is None else lines
    new = [t for t in rows if t not in lines]
    lines.update(zip(new, _csv_lines(rows, new)))
    text = ",".join(COLUMNS) + "\n" + "".join(lines[t] for t in sorted(rows))
    atomic_write_text(path, text, what="--out")
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return
    table = pa.table({c: [getattr(rows[t], c) for t in sorted(rows)] for c in COLUMNS})
    atomic_write(path.with_suffix(".parquet"), lambda tmp: pq.write_table(table, tmp), ".parquet", what="--out")


def read_table(path: Path) -> dict[int, TrialRow]:
    """Rows of an existing table, keyed by trial id ({} when there is no table)."""
    if not os.path.lexists(path):
        return {}
    text = read_regular_text(path, "--resume", SweepError, cap=MAX_TABLE_BYTES)
    rd = csv.DictReader(io.StringIO(text, newline=""))
    try:
        if tuple(rd.fieldnames or ()) != COLUMNS:
            raise SweepError(f"--resume: {str(path)!r} is not a delaysync sweep table (its header differs)")
        rows: dict[int, TrialRow] = {}
        for line, r in enumerate(rd, start=2):
            try:
                row = TrialRow.from_csv(r)
            except (TypeError, ValueError):
                raise SweepError(f"--resume: {str(path)!r} line {line} is malformed") from None
            if row.trial in rows:
                raise SweepError(f"--resume: {str(path)!r} holds trial {row.trial} twice")
            rows[row.trial] = row
    except csv.Error as exc:  # a NUL byte, a field over csv's size limit
        raise SweepError(f"--resume: {str(path)!r} is malformed ({exc})") from None
    return rows
