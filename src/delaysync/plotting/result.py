"""The figure of a run, of the paper's kind: trajectories with the reference, errors on a log scale, the tree.

:func:`plot_result` returns a Figure (and writes it when given a path), or draws the error panel
into an Axes of yours (``ax=``), so that it composes with other figures. At most ten agents are
drawn, in colours that can be told apart (tab10), with the legend outside the data.
"""

from __future__ import annotations

import textwrap
import warnings

import numpy as np

from .._validate import require_type
from ..errors import DelaysyncError
from ..simulation.run import readable_subset
from .common import figure, palette, save_figure
from .tree import draw_tree

__all__ = ["draw_errors", "plot_result", "recorded_errors"]

#: Agents drawn by default (the deepest and some in between, :func:`~delaysync.simulation.readable_subset`).
MAX_DRAWN = 10

#: A trajectory panel whose transient exceeds this many times the reference's amplitude gets a
#: symmetric-log axis (linear within ± the reference's amplitude), so the steady state stays visible.
TRANSIENT_RATIO = 100.0


def recorded_errors(result, tree=None) -> np.ndarray:
    """‖e_i(k)‖ for the recorded agents, from their trajectories.

    Parameters
    ----------
    result : SimulationResult
        A run with recorded agents.
    tree : Tree, optional
        Its network (for κ_ir); default the result's.

    Returns
    -------
    ndarray, shape (T + 1, recorded agents)
        e_i(k) = x_i(k) − x_r(k − κ_ir) (or the outputs'), NaN where k < κ_ir.
    """
    tree = result.tree if tree is None else tree
    T = result.steps
    R = len(result.recorded_labels)
    out = np.full((T + 1, R), np.nan)
    for r, lab in enumerate(result.recorded_labels):
        kappa = int(tree.path_delays[tree.index(lab)])
        if kappa > T:
            continue
        if result.error_kind == "state":
            sig = result.states[:, r, : result.reference.shape[1]]
        else:
            sig = result.outputs[:, r]
        e = sig[kappa:] - result.reference[: T + 1 - kappa]
        out[kappa:, r] = np.linalg.norm(e, axis=1)
    return out


def _shown(result, tree, agents) -> list:
    """The labels to draw: ``agents`` as given (checked), else a readable subset of what was recorded."""
    have = set(result.recorded_labels) | (set(result.labels) if result.errors is not None else set())
    if agents is not None:
        agents = list(agents)
        for lab in agents:
            if lab not in have:
                raise DelaysyncError(f"agents: {lab!r} was not recorded (simulate(..., record=[...]))")
        return agents
    rec = list(result.recorded_labels)
    if len(rec) <= MAX_DRAWN:
        return rec
    kappa = np.array([tree.path_delays[tree.index(lab)] for lab in rec])
    return [rec[i] for i in readable_subset(kappa, MAX_DRAWN)]


def _errors_of(result, tree, labels) -> np.ndarray:
    """‖e_i(k)‖ of ``labels``: the recorded errors when kept, else from the recorded trajectories."""
    if result.errors is not None:
        return np.column_stack([result.error_of(lab) for lab in labels]) if labels else np.zeros((result.steps + 1, 0))
    errs = recorded_errors(result, tree)
    pos = {lab: r for r, lab in enumerate(result.recorded_labels)}
    return errs[:, [pos[lab] for lab in labels]]


def draw_errors(result, ax, agents=None, tree=None, colours=None) -> list:
    """‖e_i(k)‖ on a log scale into ``ax``: the agents drawn, the max over all agents, the tolerance bound.

    Parameters
    ----------
    result : SimulationResult
    ax : matplotlib.axes.Axes
    agents : sequence of labels, optional
        Default: a readable subset of the recorded agents.
    tree : Tree, optional
        Default the result's network.
    colours : list, optional
        One colour per agent (default tab10).

    Returns
    -------
    list of labels
        The agents drawn.
    """
    tree = result.tree if tree is None else tree
    shown = _shown(result, tree, agents)
    colours = palette(len(shown)) if colours is None else colours
    k = np.arange(result.steps + 1)
    floor = 1e-300
    errs = _errors_of(result, tree, shown)
    for r, lab in enumerate(shown):
        ax.semilogy(k, np.maximum(errs[:, r], floor), color=colours[r], lw=0.9, label=f"agent {lab}")
    ax.semilogy(k, np.maximum(result.max_error, floor), "k", lw=1.6, label=r"$\max_i\,\|e_i(k)\|$ (all agents)")
    ax.axhline(result.bound, color="tab:red", ls=":", lw=1.2, label="tolerance bound")
    kind = r"x_i(k) - x_r(k-\kappa_{ir})" if result.error_kind == "state" else r"y_i(k) - y_r(k-\kappa_{ir})"
    ax.set_title(rf"$\|e_i(k)\|$, $e_i(k) = {kind}$", fontsize=9)
    ax.set_xlabel("$k$")
    ax.set_ylabel(r"$\|e_i(k)\|$")
    fin = result.max_error[np.isfinite(result.max_error) & (result.max_error > 0)]
    if fin.size:
        ax.set_ylim(max(min(fin.min(), result.bound) / 10, 1e-18), fin.max() * 10)
    ax.grid(True, which="major", alpha=0.3)
    return shown


def _draw_components(result, fig, gs, shown, colours) -> None:
    """One panel per state (or output) component: the drawn agents' trajectories and the reference."""
    state = result.error_kind == "state"
    comps = result.reference.shape[1]
    k = np.arange(result.steps + 1)
    pos = {lab: r for r, lab in enumerate(result.recorded_labels)}
    traj = [(lab, colours[i]) for i, lab in enumerate(shown) if lab in pos]
    for c in range(comps):
        ax = fig.add_subplot(gs[c, 0] if comps > 1 else gs[:, 0])
        ref = result.reference[:, c]
        peak = 0.0
        for lab, colour in traj:
            sig = result.states[:, pos[lab], c] if state else result.outputs[:, pos[lab], c]
            ax.plot(k, sig, color=colour, lw=0.9)
            peak = max(peak, float(np.nanmax(np.abs(sig), initial=0.0)))
        ax.plot(k, ref, "k--", lw=1.4)
        amp = float(np.nanmax(np.abs(ref), initial=0.0))
        if peak > TRANSIENT_RATIO * max(amp, 1e-12):  # the transient would flatten the steady state
            ax.set_yscale("symlog", linthresh=max(amp, 1e-12))
        name = "x" if state else "y"
        ax.set_ylabel(rf"${name}_{{i,{c + 1}}}(k)$")
        ax.grid(True, alpha=0.3)
        if c == comps - 1:
            ax.set_xlabel("$k$")
        if c == 0:
            what = "states $x_i(k)$" if state else "outputs $y_i(k)$"
            ax.set_title(f"{what} and the reference (dashed)", fontsize=9)


def _default_title(result) -> str:
    """The scenario and the verdict, in mathtext when synchronized (else the verdict's own sentence)."""
    name = result.scenario_name or "simulation"
    if result.synchronized:
        return (
            rf"{name}: synchronized, $\max_i\,\|e_i(k)\| \leq$ {result.bound:.3g} from $k$ = {result.settling_step} on"
        )
    return f"{name}: {result.message}"


def plot_result(
    result, tree=None, title: str | None = None, *, ax=None, agents=None, figsize=None, dpi=None, path=None
):
    """The figure of a run, of the paper's kind: trajectories with the reference, errors, the tree.

    Left, one panel per state (or output) component: the drawn agents' trajectories and the
    reference (dashed); a symmetric-log axis when the transient dwarfs the steady state. Right,
    ‖e_i(k)‖ on a log scale with the tolerance bound, and the tree with κ and κ̂ on every edge
    (collapsed by depth beyond 40 agents, coloured by model). The legend sits outside the data.

    Parameters
    ----------
    result : SimulationResult
        A run; ``simulate()`` records a readable subset of agents by default.
    tree : Tree, optional
        The network it ran on (default: the result's).
    title : str, optional
        Figure title (default: the scenario's name and the verdict).
    ax : matplotlib.axes.Axes, optional
        Draw only the error panel (:func:`draw_errors`) into this Axes, and return its figure.
    agents : sequence of labels, optional
        The agents to draw (recorded ones); default up to 10: the deepest and some in between.
    figsize : (float, float), optional
        Inches; default fits the number of components.
    dpi : int, optional
        Resolution of the figure (and of the written file, default 200).
    path : str or pathlib.Path, optional
        Also write the figure there (PNG, PDF, SVG), whole or not at all.

    Returns
    -------
    matplotlib.figure.Figure
        Not attached to pyplot: a notebook shows it as the cell's value; ``fig.savefig`` writes it.

    Warns
    -----
    UserWarning
        When no agent was recorded (``simulate(..., record=None)``): only the reference and the
        maximum error can be drawn.

    Examples
    --------
    >>> import delaysync as ds
    >>> result = ds.load_scenario("paper-ex1-case1").simulate()
    >>> fig = ds.plot_result(result)
    >>> len(fig.axes)
    5
    >>> from matplotlib.figure import Figure
    >>> ax = Figure().add_subplot()
    >>> ds.plot_result(result, ax=ax) is ax.figure
    True
    """
    from ..network import Tree
    from ..simulation.result import SimulationResult

    require_type(result, SimulationResult, "result", " (what simulate() returns)")
    tree = result.tree if tree is None else require_type(tree, Tree, "tree")
    if tree is None:
        raise DelaysyncError("plot_result: the result carries no tree; pass plot_result(result, tree)")
    if not result.recorded_labels and result.errors is None and agents is None:
        warnings.warn(
            "plot_result: no agent was recorded, only the reference and the maximum error are drawn; "
            "simulate(..., record='auto' or a list of labels)",
            UserWarning,
            stacklevel=2,
        )
    if ax is not None:
        shown = draw_errors(result, ax, agents, tree)
        if shown:
            ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
        return ax.figure
    comps = result.reference.shape[1]
    fig = figure(figsize=figsize or (12, max(6.0, 2.0 * comps + 1.5)), dpi=dpi, layout="constrained")
    rows = max(comps, 2)
    gs = fig.add_gridspec(rows, 2, width_ratios=[1.3, 1])
    shown = _shown(result, tree, agents)
    colours = palette(len(shown))
    _draw_components(result, fig, gs, shown, colours)
    draw_errors(result, fig.add_subplot(gs[: rows // 2, 1]), shown, tree, colours)
    draw_tree(tree, fig.add_subplot(gs[rows // 2 :, 1]), model_index=result.model_index, model_names=result.model_names)
    handles, labels = fig.axes[comps].get_legend_handles_labels()
    from matplotlib.lines import Line2D

    handles.append(Line2D([], [], color="k", ls="--", lw=1.4))
    labels.append("reference")
    fig.legend(handles, labels, loc="outside right upper", fontsize=7, frameon=False)
    fig.suptitle(textwrap.fill(title or _default_title(result), 140), fontsize=10)
    if path is not None:
        save_figure(fig, path, dpi=dpi)
    return fig
