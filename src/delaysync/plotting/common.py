"""What every figure shares: a Figure not attached to pyplot, the palette, and writing it whole."""

from __future__ import annotations

from pathlib import Path

from ..io.files import atomic_write

__all__ = ["DEFAULT_DPI", "figure", "palette", "save_figure"]

#: Resolution of written raster figures (PNG, JPEG) unless ``dpi`` is given: print quality.
DEFAULT_DPI = 200


def figure(figsize=None, dpi=None, **kw):
    """A matplotlib Figure not attached to pyplot (``fig.show()`` needs pyplot; display it in Jupyter
    as the cell's value or save it with :func:`save_figure`)."""
    from matplotlib.figure import Figure

    return Figure(figsize=figsize, dpi=dpi, **kw)


def palette(n: int) -> list:
    """``n`` colours that can be told apart: tab10 up to 10, tab20 beyond (cycled)."""
    import matplotlib

    cmap = matplotlib.colormaps["tab10" if n <= 10 else "tab20"]
    return [cmap(i % cmap.N) for i in range(n)]


def save_figure(fig, path, what: str = "--plot", dpi: int | None = None) -> None:
    """Write a figure atomically (temporary file, then rename): whole or not at all.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    path : str or pathlib.Path
        The format follows the suffix (``.png``, ``.pdf``, ``.svg``).
    what : str
        The option named in an error message.
    dpi : int, optional
        Raster resolution (default :data:`DEFAULT_DPI`).
    """
    fmt = Path(path).suffix.lstrip(".").lower() or "png"
    atomic_write(path, lambda tmp: fig.savefig(tmp, format=fmt, dpi=dpi or DEFAULT_DPI), what=what)
