"""How the library's objects show themselves in a notebook: a short ``repr`` and a compact HTML table.

Every public result object (a run, a tree, a protocol, a certificate, a sweep summary) keeps its
``repr`` to one line of at most :data:`REPR_LIMIT` characters — what it is, its size, its verdict —
because a notebook prints the ``repr`` of the last expression of a cell, and a parent array of a
million agents or a 20 000-character dump of arrays hides the answer. ``_repr_html_`` gives the same
facts as a small table (Jupyter shows it instead of the ``repr``). Only numpy and the standard
library here; matplotlib is imported when a figure is asked for.
"""

from __future__ import annotations

import base64
import html
import io

import numpy as np

__all__ = ["REPR_LIMIT", "fmt", "html_table", "one_line", "png_base64"]

#: The longest ``repr`` of a result object.
REPR_LIMIT = 300


def fmt(v) -> str:
    """A number in 4 significant digits (``None`` → "—", NaN → "nan"), anything else as ``str``."""
    if v is None:
        return "—"
    if isinstance(v, bool | np.bool_):
        return str(bool(v))
    if isinstance(v, int | np.integer):
        return str(int(v))
    if isinstance(v, float | np.floating):
        return f"{float(v):.4g}"
    return str(v)


def one_line(cls: str, *parts: str) -> str:
    """``cls(part, part, …)``, cut to :data:`REPR_LIMIT` characters with an ellipsis."""
    text = f"{cls}({', '.join(p for p in parts if p)})"
    return text if len(text) <= REPR_LIMIT else text[: REPR_LIMIT - 2] + "…)"


def html_table(title: str, rows, footer: str = "") -> str:
    """A two-column HTML table (name, value) under a bold title; values are escaped.

    Parameters
    ----------
    title : str
        The object's one-line description (escaped).
    rows : iterable of (str, object)
        Name and value; the value goes through :func:`fmt`.
    footer : str
        Raw HTML placed after the table (an inline figure).
    """
    cells = "".join(
        f"<tr><th style='text-align:left;padding-right:1em'>{html.escape(str(k))}</th>"
        f"<td style='text-align:left'>{html.escape(fmt(v))}</td></tr>"
        for k, v in rows
    )
    return f"<div><b>{html.escape(title)}</b><table>{cells}</table>{footer}</div>"


def png_base64(draw, figsize=(4.0, 1.8), dpi: int = 80) -> str:
    """An ``<img>`` tag with the figure drawn by ``draw(ax)`` inlined as a base64 PNG ("" if matplotlib fails)."""
    try:
        from matplotlib.figure import Figure

        fig = Figure(figsize=figsize, dpi=dpi, layout="constrained")
        draw(fig.add_subplot())
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=dpi)
    except Exception:  # noqa: BLE001 — a figure is a nicety: the table is shown without it
        return ""
    data = base64.b64encode(buf.getvalue()).decode("ascii")
    return f"<img alt='max error' src='data:image/png;base64,{data}'/>"
