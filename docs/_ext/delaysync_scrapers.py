"""A sphinx-gallery image scraper for figures that pyplot does not manage.

delaysync's plotting functions return :class:`matplotlib.figure.Figure` objects built without
pyplot (a library must not open windows or keep global state), so sphinx-gallery's matplotlib
scraper, which walks ``pyplot.get_fignums()``, cannot see them. This scraper saves every such
Figure bound to a name in the example's namespace (or in a list/tuple/dict bound to one) the
first time it is seen.
"""

from __future__ import annotations

from matplotlib.figure import Figure
from sphinx_gallery.scrapers import figure_rst

_SEEN_ATTR = "_delaysync_gallery_scraped"


def _figures(value):
    if isinstance(value, Figure):
        yield value
    elif isinstance(value, (list, tuple)):
        for v in value:
            if isinstance(v, Figure):
                yield v
    elif isinstance(value, dict):
        for v in value.values():
            if isinstance(v, Figure):
                yield v


def figure_scraper(block, block_vars, gallery_conf, **kwargs):
    """Save the not-yet-shown, pyplot-free Figures of the example namespace; return their RST."""
    paths = []
    it = block_vars["image_path_iterator"]
    seen_ids = set()
    for value in list(block_vars["example_globals"].values()):
        for fig in _figures(value):
            if id(fig) in seen_ids or getattr(fig, _SEEN_ATTR, False):
                continue
            if fig.canvas.manager is not None:  # pyplot's own: the matplotlib scraper takes it
                continue
            seen_ids.add(id(fig))
            path = next(it)
            fig.savefig(path, dpi=100)
            setattr(fig, _SEEN_ATTR, True)
            paths.append(path)
    return figure_rst(paths, gallery_conf["src_dir"])


def _get_sg_image_scraper():
    """The hook by which sphinx-gallery finds this scraper from the module's name."""
    return figure_scraper
