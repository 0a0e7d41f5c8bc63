"""The figures of sweeps: settling step, final error and transient peak over many random trials."""

from __future__ import annotations

import numpy as np

from ..sweep.summary import observed_growth
from .common import figure, save_figure

__all__ = ["links_figure", "plot_links", "plot_sweep", "sweep_figure"]


def _null_formatter():
    from matplotlib.ticker import NullFormatter

    return NullFormatter()


def _sweep_columns(rows) -> dict:
    """The rows' columns as float arrays (None → NaN) for the sweep figure."""

    def col(get):
        return np.array([np.nan if get(r) is None else get(r) for r in rows], float)

    return {
        "sync": np.array([r.synchronized for r in rows], bool),
        "depth": col(lambda r: r.depth),
        "dmax": col(lambda r: max(r.max_delay, r.max_protocol_delay)),
        "settle": col(lambda r: r.settling_step),
        "fe": col(lambda r: r.final_error),
        "N": col(lambda r: r.N),
        "peak": col(lambda r: r.transient_peak),
        "scale": col(lambda r: r.initial_scale or 1.0),
    }


def _growth_lines(ax, rows, c: dict, growth_rate: float | None) -> None:
    """The observed (least-squares) growth of the transient peak, and the predicted bound where it is one.

    The predicted line, C · rate^(depth − d₀) from the per-hop gain, takes the smallest C that puts
    every observed peak under it (so it is an upper bound wherever it is drawn), and stops where
    it would leave the axes.
    """
    depth, peak, scale = c["depth"], c["peak"], c["scale"]
    d = np.arange(0, int(depth.max()) + 1)
    dm = depth == depth.min()
    base = float(np.nanmax(peak[dm] / scale[dm]) * np.nanmax(scale))
    top = float(np.nanmax(peak)) * 100
    g = observed_growth(rows)
    if g:
        ax.plot(d, base * g ** (d - depth.min()), "k--", lw=1, label=f"fit: ×{g:.3g} per hop")
    if growth_rate is not None:
        fin = np.isfinite(peak) & (peak > 0)
        if growth_rate > 1 and fin.any():
            # the smallest constant C with peak ≤ C·rate^(depth − d₀) for every trial: a bound by construction
            lift = float(np.max(peak[fin] / growth_rate ** (depth[fin] - depth.min())))
            line = lift * growth_rate ** (d - depth.min())
            ok = (line <= top) & (d >= depth.min())
            if ok.any():
                ax.plot(
                    np.where(ok, d, np.nan),
                    np.where(ok, line, np.nan),
                    "g:",
                    lw=1.4,
                    label=f"upper bound, per-hop gain ×{growth_rate:.3g} per hop",
                )
        ax.set_ylim(bottom=max(np.nanmin(peak) / 10, 1e-300), top=top)


def sweep_figure(rows, amplification=None, title: str = "", *, figsize=None, dpi=None):
    """The sweep's figure: settling step vs depth × max delay, final error vs N, peak vs depth.

    Parameters
    ----------
    rows : sequence of TrialRow
        As returned by :func:`delaysync.run_sweep`.
    amplification : Amplification or dict, optional
        The predicted per-hop amplification; its growth rate is drawn over the observed peaks
        (third panel, log scale) next to the least-squares fit.
    title : str
        Figure title.
    figsize : (float, float), optional
    dpi : int, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    c = _sweep_columns(rows)
    sync = c["sync"]
    fig = figure(figsize=figsize or (16, 4.8), dpi=dpi)
    ax = fig.subplots(1, 3)
    for m, colour, lab in ((sync, "tab:blue", "synchronized"), (~sync, "tab:red", "not synchronized")):
        if m.any():
            ax[0].scatter(c["depth"][m] * c["dmax"][m], c["settle"][m], s=6, c=colour, label=lab, alpha=0.6)
            ax[1].scatter(c["N"][m], np.maximum(c["fe"][m], 1e-300), s=6, c=colour, label=lab, alpha=0.6)
            ax[2].scatter(c["depth"][m], c["peak"][m], s=6, c=colour, label=lab, alpha=0.6)
    ax[0].set(xlabel=r"depth × max delay $\max(\kappa, \hat\kappa)$", ylabel="settling step", title="settling step")
    ax[1].set(xscale="log", yscale="log", xlabel="$N$ (agents)", ylabel=r"$\max_i\,\|e_i(T)\|$", title="final error")
    ax[1].xaxis.set_minor_formatter(_null_formatter())  # 3×10¹ 4×10¹ … would overlap
    if rows:
        ax[1].axhline(max(r.bound for r in rows), color="k", lw=0.8, ls="--", label="tolerance bound")
    ax[2].set(yscale="log", xlabel="tree depth", ylabel=r"$\max_{k,i}\,\|e_i(k)\|$", title="transient peak")
    if c["depth"].size and np.isfinite(c["peak"]).any():
        gr = None
        if amplification is not None:
            gr = amplification.get("growth_rate") if isinstance(amplification, dict) else amplification.growth_rate
        _growth_lines(ax[2], rows, c, gr)
    for a in ax:
        a.grid(True, alpha=0.3)
        a.legend(fontsize=8, loc="best")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig


def plot_sweep(rows, path=None, amplification=None, title: str = "", *, figsize=None, dpi=None):
    """The sweep's figure (:func:`sweep_figure`), also written to ``path`` when given (``sweep --plot``).

    Parameters
    ----------
    rows : sequence of TrialRow
    path : str or pathlib.Path, optional
        PNG, PDF or SVG, by suffix; written whole or not at all.
    amplification : Amplification or dict, optional
        As for :func:`sweep_figure`.
    title : str
        Figure title.
    figsize : (float, float), optional
    dpi : int, optional
        Figure and file resolution (the file's default is 200).

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    DelaysyncError
        If the file cannot be written (nothing is left behind).
    """
    fig = sweep_figure(rows, amplification, title, figsize=figsize, dpi=dpi)
    if path is not None:
        save_figure(fig, path, dpi=dpi)
    return fig


def links_figure(rows_by_protocol: dict, title: str = ""):
    """Error floor against the loss rate and against the jitter bound, one colour per protocol.

    Parameters
    ----------
    rows_by_protocol : dict
        Protocol name → the :class:`~delaysync.sweep.TrialRow` rows of a sweep on non-ideal links
        (``sweep-links``, ``sweep-links-classic``: columns ``loss``, ``jitter``, ``error_floor``).
    title : str
    """
    fig = figure(figsize=(11, 4.2))
    axes = fig.subplots(1, 2)
    for (name, rows), color in zip(rows_by_protocol.items(), ("C0", "C3", "C2", "C1")):
        rows = [r for r in rows if r.loss is not None and r.error_floor is not None and np.isfinite(r.error_floor)]
        loss = np.array([r.loss for r in rows])
        jit = np.array([r.jitter for r in rows])
        floor = np.array([max(r.error_floor, 1e-300) for r in rows])
        axes[0].scatter(loss, floor, s=14, color=color, alpha=0.7, label=name)
        axes[1].scatter(jit + (0.08 if color == "C3" else -0.08), floor, s=14, color=color, alpha=0.7, label=name)
        for J in np.unique(jit):
            axes[1].plot([J - 0.3, J + 0.3], [np.median(floor[jit == J])] * 2, color=color, lw=2)
    for ax, xl in zip(axes, ("loss rate", "jitter bound J (extra delay 0..J steps)")):
        ax.set_yscale("log")
        ax.set_xlabel(xl)
        ax.set_ylabel(r"error floor $\max_{k \geq 3T/4}\,\max_i\,\|e_i(k)\|$")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
    axes[1].set_title("bars: median per J")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig


def plot_links(rows_by_protocol: dict, path, title: str = "") -> None:
    """:func:`links_figure`, written to ``path`` whole or not at all."""
    save_figure(links_figure(rows_by_protocol, title), path)
