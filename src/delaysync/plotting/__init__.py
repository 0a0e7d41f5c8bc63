"""Figures like the paper's: trajectories with the reference, errors on a log scale, the tree; sweeps.

Library functions return matplotlib Figures (not attached to pyplot: a notebook shows a Figure
as a cell's value, ``fig.savefig`` writes it) and never call ``plt.show()``; given a path they
also write it, whole or not at all (:func:`save_figure`, 200 dpi unless ``dpi`` is given).
"""

from .common import DEFAULT_DPI, palette, save_figure
from .result import draw_errors, plot_result, recorded_errors
from .sweep import links_figure, plot_links, plot_sweep, sweep_figure
from .tree import draw_tree, tree_layout
from .tune import plot_tune, tune_figure

__all__ = [
    "DEFAULT_DPI",
    "draw_errors",
    "draw_tree",
    "links_figure",
    "palette",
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
