"""Figures like the paper's: trajectories with the reference, errors on a log scale, the tree.

Library functions return matplotlib Figures and never call ``plt.show()``; figures are written
whole or not at all (:func:`save_figure`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .io.files import atomic_write
from .sweep.summary import observed_growth

__all__ = [
    "draw_tree",
    "links_figure",
    "plot_links",
    "plot_result",
    "plot_sweep",
    "plot_tune",
    "recorded_errors",
    "save_figure",
    "sweep_figure",
    "tree_layout",
    "tune_figure",
]


def _figure(**kw):
    from matplotlib.figure import Figure

    return Figure(**kw)


def tree_layout(tree, max_nodes: int = 400) -> dict:
    """Layered positions (x, −depth) with parents centred over their children.

    Parameters
    ----------
    tree : Tree
    max_nodes : int
        Only the first ``max_nodes`` agents (internal order) are placed.

    Returns
    -------
    dict
        Internal index → (x, −depth).
    """
    N = min(tree.n_agents, max_nodes)
    parent = tree.parent[:N]
    children: list[list[int]] = [[] for _ in range(N)]
    for i in range(1, N):
        children[int(parent[i])].append(i)
    x = np.zeros(N)
    nxt = 0.0
    # assign leaves left-to-right by a depth-first walk
    order, stack = [], [0]
    while stack:
        u = stack.pop()
        order.append(u)
        stack.extend(reversed(children[u]))
    for u in order:
        if not children[u]:
            x[u] = nxt
            nxt += 1.0
    for u in reversed(order):
        if children[u]:
            x[u] = np.mean([x[c] for c in children[u]])
    depth = tree.depths[:N]
    return {i: (float(x[i]), -float(depth[i])) for i in range(N)}


def draw_tree(tree, ax, max_nodes: int = 60) -> None:
    """Draw the tree with κ and κ̂ on every edge and the exosystem above the root.

    Parameters
    ----------
    tree : Tree
    ax : matplotlib.axes.Axes
        Where to draw.
    max_nodes : int
        A larger tree is summarized in one line of text instead (N, depth, max κ_ir).
    """
    N = tree.n_agents
    if N > max_nodes:
        ax.text(
            0.5,
            0.5,
            f"tree of {N} agents\n(depth {tree.depth}, max path delay {int(tree.path_delays.max())})",
            ha="center",
            va="center",
            transform=ax.transAxes,
        )
        ax.set_axis_off()
        return
    pos = tree_layout(tree)
    xs = np.array([p[0] for p in pos.values()])
    rx = float(pos[0][0])
    ax.annotate("", xy=pos[0], xytext=(rx, 1.0), arrowprops=dict(arrowstyle="->", color="0.3"))
    ax.text(rx, 1.0, "r", ha="center", va="center", fontsize=9, bbox=dict(boxstyle="round", fc="0.85", ec="0.3"))
    ax.text(rx + 0.08, 0.5, f"κ={tree.root_delay}", fontsize=7, va="center")
    for i in range(1, N):
        j = int(tree.parent[i])
        ax.annotate("", xy=pos[i], xytext=pos[j], arrowprops=dict(arrowstyle="->", color="0.3", shrinkA=8, shrinkB=8))
        mx, my = (pos[i][0] + pos[j][0]) / 2, (pos[i][1] + pos[j][1]) / 2
        ax.text(
            mx,
            my,
            f"κ={tree.delay[i]}\nκ̂={tree.protocol_delay[i]}",
            fontsize=6,
            ha="center",
            va="center",
            bbox=dict(boxstyle="round,pad=0.1", fc="white", ec="none", alpha=0.8),
        )
    for i, (px, py) in pos.items():
        ax.text(
            px,
            py,
            str(tree.labels[i]),
            ha="center",
            va="center",
            fontsize=8,
            bbox=dict(boxstyle="circle", fc="#cfe3ff", ec="#1f4e99"),
        )
    ax.set_xlim(xs.min() - 0.7, xs.max() + 0.7)
    ax.set_ylim(-tree.depth - 0.6, 1.4)
    ax.set_axis_off()
    ax.set_title("network (κ: output delay, κ̂: protocol delay)", fontsize=9)


def recorded_errors(result, tree) -> np.ndarray:
    """‖e_i(k)‖ for the recorded agents, from their trajectories.

    Parameters
    ----------
    result : SimulationResult
        A run with recorded agents.
    tree : Tree
        Its network (for κ_ir).

    Returns
    -------
    ndarray, shape (T + 1, recorded agents)
        e_i(k) = x_i(k) − x_r(k − κ_ir) (or the outputs'), NaN where k < κ_ir.
    """
    T = result.steps
    R = len(result.recorded_labels)
    out = np.full((T + 1, R), np.nan)
    for r, lab in enumerate(result.recorded_labels):
        kap = int(tree.path_delays[tree.index(lab)])
        if kap > T:
            continue
        if result.error_kind == "state":
            sig = result.states[:, r, : result.reference.shape[1]]
        else:
            sig = result.outputs[:, r]
        e = sig[kap:] - result.reference[: T + 1 - kap]
        out[kap:, r] = np.linalg.norm(e, axis=1)
    return out


def plot_result(result, tree, title: str | None = None):
    """The figure of a run, of the paper's kind: trajectories with the reference, errors, the tree.

    Left, one panel per state (or output) component: every recorded agent's trajectory and the
    reference x_r (dashed). Right, ‖e_i(k)‖ on a log scale with the tolerance bound, and the tree
    with κ and κ̂ on every edge.

    Parameters
    ----------
    result : SimulationResult
        A run that recorded agents (``record=`` of :func:`delaysync.simulate`).
    tree : Tree
        The network it ran on.
    title : str, optional
        Figure title.

    Returns
    -------
    matplotlib.figure.Figure
        Not attached to pyplot (no ``plt.show()``); save it with ``fig.savefig``.

    Examples
    --------
    >>> import delaysync as ds
    >>> sc = ds.load_scenario("paper-ex1-case1")
    >>> result = sc.simulate(record="all")
    >>> fig = ds.plot_result(result, sc.tree, title="paper-ex1-case1")
    >>> len(fig.axes)
    5
    """
    from ._validate import require_type
    from .network import Tree
    from .simulation import SimulationResult

    require_type(result, SimulationResult, "plot_result: result", " (what delaysync.simulate returns)")
    require_type(tree, Tree, "plot_result: tree")
    state = result.error_kind == "state"
    comps = result.reference.shape[1]
    fig = _figure(figsize=(12, max(6.0, 2.2 * comps + 1)), layout="constrained")
    gs = fig.add_gridspec(max(comps, 2), 2, width_ratios=[1.3, 1])
    k = np.arange(result.steps + 1)
    R = len(result.recorded_labels)
    import matplotlib

    cmap = matplotlib.colormaps["viridis"]
    colors = [cmap(i / max(R - 1, 1)) for i in range(R)]
    for c in range(comps):
        ax = fig.add_subplot(gs[c, 0] if comps > 1 else gs[:, 0])
        for r in range(R):
            sig = result.states[:, r, c] if state else result.outputs[:, r, c]
            ax.plot(k, sig, color=colors[r], lw=0.9, label=f"agent {result.recorded_labels[r]}" if c == 0 else None)
        ax.plot(k, result.reference[:, c], "k--", lw=1.4, label="reference" if c == 0 else None)
        ax.set_ylabel(f"{'x' if state else 'y'}$_{{{c + 1}}}$")
        if c == comps - 1:
            ax.set_xlabel("k")
        if c == 0:
            ax.set_title(("states $x_i$" if state else "outputs $y_i$") + " and reference (dashed)", fontsize=9)
            if R <= 12:
                ax.legend(fontsize=6, ncol=2)
    rows = max(comps, 2)
    ax = fig.add_subplot(gs[: rows // 2, 1])
    errs = recorded_errors(result, tree) if R else np.zeros((len(k), 0))
    floor = 1e-300
    for r in range(R):
        ax.semilogy(k, np.maximum(errs[:, r], floor), color=colors[r], lw=0.9)
    ax.semilogy(k, np.maximum(result.max_error, floor), "k", lw=1.6, label="max over all agents")
    ax.axhline(result.bound, color="r", ls=":", lw=1, label="tolerance bound")
    ax.set_title(
        r"$\|e_i(k)\|$, $e_i(k) = $"
        + (r"$x_i(k) - x_r(k-\kappa_{ir})$" if state else r"$y_i(k) - y_r(k-\kappa_{ir})$"),
        fontsize=9,
    )
    ax.set_xlabel("k")
    ax.legend(fontsize=7)
    fin = result.max_error[np.isfinite(result.max_error)]
    if fin.size:
        ax.set_ylim(max(min(fin.min(), result.bound) / 10, 1e-18), fin.max() * 10)
    ax2 = fig.add_subplot(gs[rows // 2 :, 1])
    draw_tree(tree, ax2)
    fig.suptitle(title or f"{result.scenario_name or 'simulation'}: {result.message}", fontsize=10)
    return fig


def save_figure(fig, path, what: str = "--plot") -> None:
    """Write a figure atomically (temporary file, then rename): whole or not at all.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    path : str or pathlib.Path
        The format follows the suffix (``.png``, ``.pdf``, ``.svg``).
    what : str
        The option named in an error message.
    """
    fmt = Path(path).suffix.lstrip(".").lower() or "png"
    atomic_write(path, lambda tmp: fig.savefig(tmp, format=fmt, dpi=110), what=what)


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
    """The observed (least-squares) and the predicted per-hop growth of the transient peak."""
    depth, peak, scale = c["depth"], c["peak"], c["scale"]
    d = np.arange(0, int(depth.max()) + 1)
    dm = depth == depth.min()
    base = float(np.nanmax(peak[dm] / scale[dm]) * np.nanmax(scale))
    g = observed_growth(rows)
    if g:
        ax.plot(d, base * g ** (d - depth.min()), "k--", lw=1, label=f"fit: ×{g:.3g} per hop")
    if growth_rate is not None:
        if growth_rate > 1:
            ax.plot(
                d,
                base * growth_rate ** (d - depth.min()),
                "g:",
                lw=1.2,
                label=f"predicted growth rate ×{growth_rate:.3g} per hop",
            )
        ax.set_ylim(bottom=max(np.nanmin(peak) / 10, 1e-300), top=np.nanmax(peak) * 100)


def sweep_figure(rows, amplification=None, title: str = ""):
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

    Returns
    -------
    matplotlib.figure.Figure
    """
    c = _sweep_columns(rows)
    sync = c["sync"]
    fig = _figure(figsize=(16, 4.8))
    ax = fig.subplots(1, 3)
    for m, colour, lab in ((sync, "tab:blue", "synchronized"), (~sync, "tab:red", "not synchronized")):
        if m.any():
            ax[0].scatter(c["depth"][m] * c["dmax"][m], c["settle"][m], s=6, c=colour, label=lab, alpha=0.6)
            ax[1].scatter(c["N"][m], np.maximum(c["fe"][m], 1e-300), s=6, c=colour, label=lab, alpha=0.6)
            ax[2].scatter(c["depth"][m], c["peak"][m], s=6, c=colour, label=lab, alpha=0.6)
    ax[0].set(xlabel="depth × max delay max(κ, κ̂)", ylabel="settling step", title="settling step")
    ax[1].set(xscale="log", yscale="log", xlabel="N (agents)", ylabel="max_i ‖e_i(T)‖", title="final error")
    if rows:
        ax[1].axhline(max(r.bound for r in rows), color="k", lw=0.8, ls="--", label="tolerance bound")
    ax[2].set(yscale="log", xlabel="tree depth", ylabel="max_k,i ‖e_i(k)‖", title="transient peak")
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


def plot_sweep(rows, path, amplification=None, title: str = "") -> None:
    """Write the sweep figure (:func:`sweep_figure`) to a file, whole or not at all (``sweep --plot``).

    Parameters
    ----------
    rows : sequence of TrialRow
    path : str or pathlib.Path
        PNG, PDF or SVG, by suffix.
    amplification : Amplification or dict, optional
        As for :func:`sweep_figure`.
    title : str
        Figure title.

    Raises
    ------
    DelaysyncError
        If the file cannot be written (nothing is left behind).
    """
    save_figure(sweep_figure(rows, amplification, title), path)


def links_figure(rows_by_protocol: dict, title: str = ""):
    """Error floor against the loss rate and against the jitter bound, one colour per protocol.

    Parameters
    ----------
    rows_by_protocol : dict
        Protocol name → the :class:`~delaysync.sweep.TrialRow` rows of a sweep on non-ideal links
        (``sweep-links``, ``sweep-links-classic``: columns ``loss``, ``jitter``, ``error_floor``).
    title : str
    """
    fig = _figure(figsize=(11, 4.2))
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
        ax.set_ylabel("error floor  max_{k ≥ 3T/4} max_i ||e_i(k)||")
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


def tune_figure(result, marks: dict | None = None, title: str = ""):
    """The Pareto front of :func:`delaysync.tune`: ρ over the weights' range against the hop gain.

    Parameters
    ----------
    result : TuneResult
    marks : dict, optional
        Name → (ρ, hop gain) of designs to mark (the paper's, the classic one).
    title : str
    """
    fig = _figure(figsize=(6.4, 4.4))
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
    ax.set_xlabel("ρ: max of ρ(M(c)) over the weights' range (ρ_network)")
    ax.set_ylabel("hop gain − 1")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    if title:
        ax.set_title(title)
    fig.tight_layout()
    return fig


def plot_tune(result, path, marks: dict | None = None, title: str = "") -> None:
    """:func:`tune_figure`, written to ``path`` whole or not at all."""
    save_figure(tune_figure(result, marks, title), path)
