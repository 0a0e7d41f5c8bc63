"""The figure of ``delaysync tune``: the Pareto front of ρ_network against the hop gain."""

from __future__ import annotations

import numpy as np

from .common import figure, save_figure

__all__ = ["plot_tune", "tune_figure"]


def tune_figure(result, marks: dict | None = None, title: str = "", *, figsize=None, dpi=None):
    """The Pareto front of :func:`delaysync.tune`: ρ over the weights' range against the hop gain.

    Parameters
    ----------
    result : TuneResult
    marks : dict, optional
        Name → (ρ, hop gain) of designs to mark (the paper's, the classic one).
    title : str
    figsize, dpi : optional
        Passed to the Figure.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig = figure(figsize=figsize or (6.4, 4.4), dpi=dpi)
    ax = fig.subplots()
    pts = sorted(result.front, key=lambda p: p.rho)
    rho = np.array([p.rho for p in pts])
    gain = np.array([p.hop_gain for p in pts])
    ax.plot(rho, gain - 1.0, "o-", color="C0", label="tuned front (observer-based, ζ̄ only)")
    ch = result.chosen
    ax.plot([ch.rho], [ch.hop_gain - 1.0], "*", ms=16, color="C2", label=f"chosen (ρ ≤ {result.max_rho:g})")
    for (name, (r, g)), (m, col) in zip((marks or {}).items(), (("s", "C3"), ("D", "C1"), ("^", "C4"))):
        ax.plot([r], [g - 1.0], m, ms=9, color=col, label=f"{name}: hop gain {g:.4g}")
    ax.axhline(1e-6, color="0.5", ls=":", lw=1)
    ax.text(ax.get_xlim()[0], 1.3e-6, " string-stable below (1 + 1e-6)", fontsize=8, color="0.4")
    ax.set_yscale("log")
    ax.set_xlabel(r"$\rho$: max of $\rho(M(c))$ over the weights' range ($\rho_{network}$)")
    ax.set_ylabel("hop gain − 1")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.02, 1.0))
    if title:
        ax.set_title(title)
    fig.tight_layout()
    return fig


def plot_tune(result, path=None, marks: dict | None = None, title: str = "", *, dpi=None):
    """:func:`tune_figure`, written to ``path`` (whole or not at all) when given; returns the Figure."""
    fig = tune_figure(result, marks, title)
    if path is not None:
        save_figure(fig, path, dpi=dpi)
    return fig
