"""The tree panel: every agent with κ and κ̂ on its link for small networks, collapsed by depth beyond."""

from __future__ import annotations

import numpy as np

from .common import palette

__all__ = ["draw_tree", "tree_layout"]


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


def _model_colours(n_models: int) -> list:
    """Light fills, one per model (the same order as the palette of the trajectories, lightened)."""
    return [tuple(0.55 + 0.45 * np.array(c[:3])) for c in palette(max(n_models, 1))]


def draw_tree(tree, ax, max_nodes: int = 40, model_index=None, model_names=()) -> None:
    """Draw the tree with κ and κ̂ on every edge and the exosystem above the root.

    Parameters
    ----------
    tree : Tree
    ax : matplotlib.axes.Axes
        Where to draw.
    max_nodes : int
        A larger tree is collapsed by depth (:func:`_draw_by_depth`): agents per depth,
        stacked by model, with the largest κ_ir at each depth.
    model_index : ndarray (N,), optional
        The model of every agent (internal order); nodes are filled by model.
    model_names : sequence of str
        The models' names, for the legend (drawn when there are several models).
    """
    models = np.zeros(tree.n_agents, int) if model_index is None else np.asarray(model_index)
    names = list(model_names) or [f"model {i + 1}" for i in range(int(models.max()) + 1)]
    if tree.n_agents > max_nodes:
        _draw_by_depth(tree, ax, models, names)
        return
    fills = _model_colours(len(names))
    pos = tree_layout(tree)
    xs = np.array([p[0] for p in pos.values()])
    rx = float(pos[0][0])
    ax.annotate("", xy=pos[0], xytext=(rx, 1.0), arrowprops=dict(arrowstyle="->", color="0.3"))
    ax.text(rx, 1.0, "r", ha="center", va="center", fontsize=9, bbox=dict(boxstyle="round", fc="0.85", ec="0.3"))
    ax.text(rx + 0.08, 0.5, rf"$\kappa$={tree.root_delay}", fontsize=7, va="center")
    for i in range(1, tree.n_agents):
        j = int(tree.parent[i])
        ax.annotate("", xy=pos[i], xytext=pos[j], arrowprops=dict(arrowstyle="->", color="0.3", shrinkA=8, shrinkB=8))
        mx, my = (pos[i][0] + pos[j][0]) / 2, (pos[i][1] + pos[j][1]) / 2
        ax.text(
            mx,
            my,
            rf"$\kappa$={tree.delay[i]}" + "\n" + rf"$\hat\kappa$={tree.protocol_delay[i]}",
            fontsize=6,
            ha="center",
            va="center",
            bbox=dict(boxstyle="round,pad=0.1", fc="white", ec="none", alpha=0.8),
        )
    for i, (px, py) in pos.items():
        fc = fills[int(models[i]) % len(fills)]
        circle = dict(boxstyle="circle", fc=fc, ec="0.25")
        ax.text(px, py, str(tree.labels[i]), ha="center", va="center", fontsize=8, bbox=circle)
    if len(names) > 1:
        from matplotlib.patches import Patch

        handles = [Patch(fc=fills[m], ec="0.25", label=names[m]) for m in range(len(names))]
        ax.legend(handles=handles, fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0), frameon=False)
    ax.set_xlim(xs.min() - 0.7, xs.max() + 0.7)
    ax.set_ylim(-tree.depth - 0.6, 1.4)
    ax.set_axis_off()
    ax.set_title(r"network ($\kappa$: output delay, $\hat\kappa$: protocol delay)", fontsize=9)


def _draw_by_depth(tree, ax, models: np.ndarray, names: list) -> None:
    """A large tree, collapsed by depth: agents per depth (stacked by model), largest κ_ir per depth."""
    depth = np.asarray(tree.depths)
    D = int(depth.max())
    fills = _model_colours(len(names))
    left = np.zeros(D + 1)
    for m, name in enumerate(names):
        counts = np.bincount(depth[models == m], minlength=D + 1)[: D + 1].astype(float)
        if counts.any():
            ax.barh(np.arange(D + 1), counts, left=left, color=fills[m], ec="0.3", lw=0.4, label=name, height=0.8)
        left += counts
    kmax = np.full(D + 1, -1)
    np.maximum.at(kmax, depth, np.asarray(tree.path_delays))
    for d in range(D + 1 if D <= 40 else 0):  # a label per depth while they stay legible
        ax.text(left[d], d, rf" $\kappa_{{ir}}\leq${kmax[d]}", va="center", fontsize=6)
    ax.set_xscale("log" if left.max() / max(left.min(), 1) > 1000 else "linear")
    ax.set_ylim(D + 0.7, -0.7)
    ax.set_ylabel("depth (0 = root)", fontsize=8)
    ax.set_xlabel("agents at that depth", fontsize=8)
    ax.tick_params(labelsize=7)
    if len(names) > 1:
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0), frameon=False)
    ax.set_title(
        f"network of {tree.n_agents} agents, depth {D}, max path delay {int(np.max(tree.path_delays))}", fontsize=9
    )
