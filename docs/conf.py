"""Sphinx configuration of the delaysync documentation.

Build (what CI runs, see README.md):

    pip install ".[docs]" && sphinx-build -W --keep-going -b html docs docs/_build/html

Three things here are generated so they cannot drift from the code:

* ``api/_public.rst`` — the API index, one autosummary entry per name of ``delaysync.__all__``;
* the CLI reference — rendered by sphinx-argparse from the parser that ``delaysync.cli`` builds
  (see ``_ext/delaysync_cli_doc.py`` for the function name it relies on);
* the gallery and the tutorials — sphinx-gallery runs every script at build time.
"""

from __future__ import annotations

import os
import re
import sys
import time
import zlib
from pathlib import Path

import delaysync

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "_ext"))
os.environ.setdefault("MPLBACKEND", "Agg")
os.environ.setdefault("CI", "1")  # no progress bars in the executed examples

project = "delaysync"
author = "the delaysync authors"
copyright = f"{time.strftime('%Y')}, {author}"
release = delaysync.__version__
version = ".".join(release.split(".")[:2])

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.intersphinx",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "numpydoc",
    "sphinx_gallery.gen_gallery",
    "sphinxarg.ext",
]

templates_path = ["_templates"]
exclude_patterns = [
    "_build",
    "api/_public.rst",
    "**/README.txt",
    "auto_*/*.ipynb",
    "auto_*/*.py",
    "auto_*/*.zip",
    "auto_*/*.md5",
    "auto_*/*.json",
]
root_doc = "index"
# MathJax comes from its CDN, as for numpy's and scipy's docs. Offline (DELAYSYNC_DOCS_OFFLINE=1,
# see the Install page) a local MathJax 3 is copied into the site, so that equations render
# without network when the site is built and when it is read: DELAYSYNC_DOCS_MATHJAX names the
# file (a tex-svg.js, self-contained), or it is looked for in node_modules/mathjax (``npm install
# mathjax@3``) under docs/_build/npm, docs/ or the checkout. A URL in DELAYSYNC_DOCS_MATHJAX is
# used as it is (e.g. Debian's libjs-mathjax, MathJax 2:
# file:///usr/share/javascript/mathjax/MathJax.js?config=TeX-AMS-MML_HTMLorMML).
_MATHJAX_STATIC = HERE / "_build" / "_mathjax"


def _local_mathjax() -> str | None:
    given = os.environ.get("DELAYSYNC_DOCS_MATHJAX", "")
    if "://" in given:
        return given
    candidates = [Path(given)] if given else []
    for base in (HERE / "_build" / "npm", HERE, HERE.parent):
        candidates.append(base / "node_modules" / "mathjax" / "es5" / "tex-svg.js")
    for f in candidates:
        if f.is_file():
            _MATHJAX_STATIC.mkdir(parents=True, exist_ok=True)
            (_MATHJAX_STATIC / "tex-svg.js").write_bytes(f.read_bytes())
            return "tex-svg.js"
    if given or os.environ.get("DELAYSYNC_DOCS_OFFLINE"):
        raise RuntimeError(
            "offline docs need a local MathJax 3: npm install --prefix docs/_build/npm mathjax@3 "
            "(or DELAYSYNC_DOCS_MATHJAX=/path/to/tex-svg.js)"
        )
    return None


_mj = _local_mathjax()
if _mj is not None:
    mathjax_path = _mj
nitpicky = False
default_role = "math"  # `x_i` in prose is math, as in the paper

# ---------------------------------------------------------------- HTML
html_theme = "pydata_sphinx_theme"
html_title = f"delaysync {release}"
html_static_path = ["_static"] + ([str(_MATHJAX_STATIC)] if _mj == "tex-svg.js" else [])
html_css_files = ["delaysync.css"]
html_theme_options = {
    "navigation_with_keys": False,
    "show_toc_level": 2,
    "header_links_before_dropdown": 7,
    "navbar_align": "left",
    "footer_start": ["copyright"],
    "footer_end": ["sphinx-version"],
}
# Executed pages show code and wide figures: their on-page contents move to the left sidebar,
# so that the article gets the width of the right one.
html_sidebars = {
    "index": [],
    "cli/index": [],
    "auto_tutorials/*": ["sidebar-nav-bs", "page-toc"],
    "auto_examples/*": ["sidebar-nav-bs", "page-toc"],
}
html_theme_options["secondary_sidebar_items"] = {
    "index": [],
    "theory/*": ["page-toc"],
    "cli/*": ["page-toc"],
    "api/**": ["page-toc"],
    "auto_tutorials/*": [],
    "auto_examples/*": [],
}
html_show_sourcelink = False

# ---------------------------------------------------------------- autodoc / numpydoc
autosummary_generate = ["api/_public.rst"]
autosummary_imported_members = True
autodoc_default_options = {"member-order": "bysource"}
autodoc_typehints = "none"  # numpydoc's Parameters sections carry the types
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
# Types in Parameters/Returns link to their pages: delaysync's own names by their short name,
# the rest through intersphinx (plain text when offline); words like "optional" stay words.
numpydoc_xref_param_type = True
_OWN = [name for name in delaysync.__all__ if name[0].isupper()]
# numpydoc's defaults send "sequence", "array_like", "bool", ... to glossary terms and
# labels, which warn when the inventories are offline, and spell builtins "python:int";
# object references fall back to plain text instead.
_BUILTINS = "bool int float complex str bytes tuple list dict set object type range slice None True False"
numpydoc_xref_aliases = {name: f"delaysync.{name}" for name in _OWN}
numpydoc_xref_aliases.update({t: t for t in _BUILTINS.split()})
numpydoc_xref_aliases.update(
    {
        "ndarray": "numpy.ndarray",
        "array_like": "numpy.typing.ArrayLike",
        "sequence": "collections.abc.Sequence",
        "iterable": "collections.abc.Iterable",
        "mapping": "collections.abc.Mapping",
        "callable": "collections.abc.Callable",
        "hashable": "collections.abc.Hashable",
        "dict-like": "dict",
        "file-like": "io.IOBase",
        "Generator": "numpy.random.Generator",
        "Figure": "matplotlib.figure.Figure",
        "DiGraph": "networkx.DiGraph",
    }
)
numpydoc_xref_ignore = set("optional or of default shape to with and the a an any".split())

# ---------------------------------------------------------------- intersphinx
# Decision (CI may be offline): every project lists its online inventory first and then an
# empty local inventory. Online, links resolve as usual; offline, Sphinx falls back to the
# empty file and reports the unreachable site at INFO level, so `-W` does not fail and the
# references render as plain text. DELAYSYNC_DOCS_OFFLINE=1 skips the network altogether
# (no connection attempts, no timeouts).
_EMPTY_INV = HERE / "_build" / "_empty-objects.inv"


def _write_empty_inventory(path: Path) -> str:
    path.parent.mkdir(parents=True, exist_ok=True)
    header = (
        b"# Sphinx inventory version 2\n# Project: none\n# Version: 0\n"
        b"# The remainder of this file is compressed using zlib.\n"
    )
    path.write_bytes(header + zlib.compress(b""))
    return str(path)


_ONLINE = {
    "python": "https://docs.python.org/3/",
    "numpy": "https://numpy.org/doc/stable/",
    "scipy": "https://docs.scipy.org/doc/scipy/",
    "networkx": "https://networkx.org/documentation/stable/",
    "matplotlib": "https://matplotlib.org/stable/",
    "control": "https://python-control.readthedocs.io/en/latest/",
    "joblib": "https://joblib.readthedocs.io/en/stable/",
    "distributed": "https://distributed.dask.org/en/stable/",
}
if os.environ.get("DELAYSYNC_DOCS_OFFLINE"):
    intersphinx_mapping = {}
else:
    _empty = _write_empty_inventory(_EMPTY_INV)
    intersphinx_mapping = {name: (url, (None, _empty)) for name, url in _ONLINE.items()}
intersphinx_timeout = 5

# ---------------------------------------------------------------- the API index from __all__
# Sections of the API page; a public name missing here lands in "Other names", so a name added
# to delaysync.__all__ appears in the index without anyone editing the docs.
API_SECTIONS = [
    (
        "Models",
        "Agents (eqs. (1) and (37)) and the exosystem (eqs. (5) and (42)).",
        ["Agent", "Exosystem"],
    ),
    (
        "Networks",
        "Directed spanning trees with per-link delays κ, κ̂ and the root delay κ_1r.",
        ["Tree", "random_tree", "path_tree", "star_tree", "kary_tree", "generate"],
    ),
    (
        "Design",
        "Protocols 1–3 from the agent model(s) alone, returned in the generic form (13).",
        [
            "design",
            "design_heterogeneous",
            "HomogeneousProtocol",
            "HeterogeneousProtocol",
            "DesignedProtocol",
            "GenericController",
        ],
    ),
    (
        "Closed loop",
        "One agent closed with its protocol, and the groups of agents that share a local loop.",
        ["local_loop", "make_groups"],
    ),
    (
        "Simulation and verification",
        "The delayed closed loop, the verdict, the certificate and the per-hop amplification.",
        [
            "simulate",
            "SimulationResult",
            "Verdict",
            "certify",
            "Certificate",
            "hop_amplification",
            "Amplification",
            "string_stability",
            "StringStability",
        ],
    ),
    (
        "Tuning for string stability",
        "A design from the agent model alone with the least hop gain under the all-networks certificate.",
        ["tune", "TuneResult"],
    ),
    (
        "Scenarios and sweeps",
        "TOML scenarios and sweeps of random trials (the files of ``delaysync run`` and ``delaysync sweep``).",
        ["load_scenario", "Scenario", "load_sweep", "run_sweep", "TrialRow", "SweepSummary"],
    ),
    (
        "Figures",
        "Figures of the paper's kind, and the sweep's figure.",
        ["plot_result", "plot_sweep"],
    ),
    (
        "Errors",
        "Every error a user can cause is a DelaysyncError with a one-line message.",
        [
            "DelaysyncError",
            "ModelError",
            "NetworkError",
            "DesignError",
            "ScenarioError",
            "MemoryEstimateError",
        ],
    ),
    ("Version", "", ["__version__"]),
]


def public_names() -> list[str]:
    return list(dict.fromkeys(delaysync.__all__))


def api_index_rst(names: list[str]) -> str:
    placed: set[str] = set()
    out = [".. currentmodule:: delaysync", ""]
    for title, blurb, members in API_SECTIONS + [("Other names", "", names)]:
        members = [m for m in members if m in names and m not in placed]
        if not members:
            continue
        placed.update(members)
        out += [title, "-" * len(title), ""]
        if blurb:
            out += [blurb, ""]
        out += [".. autosummary::", "   :toctree: generated", "   :nosignatures:", ""]
        out += [f"   {m}" for m in members] + [""]
    return "\n".join(out)


def _write_if_changed(path: Path, text: str) -> None:
    if not path.exists() or path.read_text(encoding="utf-8") != text:
        path.write_text(text, encoding="utf-8")


_write_if_changed(HERE / "api" / "_public.rst", api_index_rst(public_names()))


# ---------------------------------------------------------------- the scenario-file reference
def scenario_reference_rst() -> str:
    """Every table and key a scenario file takes, from delaysync.io.schema (TABLES, KEY_DOCS)."""
    from delaysync.io.schema import KEY_DOCS, TABLES

    out = []
    for header, keys, blurb in TABLES:
        out += [
            header,
            "-" * len(header),
            "",
            blurb,
            "",
            ".. list-table::",
            "   :widths: 20 80",
            "",
        ]
        docs = KEY_DOCS.get(header, {})
        for k in sorted(
            keys, key=lambda k: (k not in docs, list(docs).index(k) if k in docs else 0, k)
        ):
            out += [f"   * - ``{k}``", f"     - {docs.get(k, '(not described yet)')}"]
        out.append("")
    return "\n".join(out)


_write_if_changed(HERE / "scenario_keys.inc", scenario_reference_rst())


# ---------------------------------------------------------------- the changelog page
def changelog_rst(md: str) -> str:
    """CHANGELOG.md as reStructuredText: headings, bullets, code, links; internal tracker
    references ("(issue 12)") are left out, readers of the site have no tracker."""
    text = re.sub(r"\s*\((?:issues?|items?) [^)]*\)", "", md)
    text = re.sub(r"\[([^\]]+)\]\(([^)]+)\)", r"`\1 <\2>`__", text)
    # `code` → ``code``, spanning lines within a paragraph; "\ " lets it touch any character
    text = re.sub(r"(?<!`)`([^`]+?)`(?!`|_)", r"\\ ``\1``\\ ", text)
    out, marks = [], {2: "=", 3: "-"}
    for line in text.splitlines():
        m = re.match(r"^(#+)\s+(.*)$", line)
        if m and len(m.group(1)) == 1:
            continue  # the page has its own title
        if m:
            title = m.group(2).strip()
            out += ["", title, marks.get(len(m.group(1)), "~") * len(title), ""]
        else:
            out.append(line)
    return "\n".join(out).strip() + "\n"


_write_if_changed(
    HERE / "changelog.inc",
    changelog_rst((HERE.parent / "CHANGELOG.md").read_text(encoding="utf-8")),
)
# the stub for __version__ would be an autodata of a str; give it a page of its own words
autosummary_context = {"delaysync_version": release}

# ---------------------------------------------------------------- sphinx-gallery
sphinx_gallery_conf = {
    "examples_dirs": ["../examples", "tutorials"],
    "gallery_dirs": ["auto_examples", "auto_tutorials"],
    "filename_pattern": r"/plot_",
    "within_subsection_order": "FileNameSortKey",
    # names, not objects, so that Sphinx can pickle the configuration
    "image_scrapers": ("matplotlib", "delaysync_scrapers"),
    "reset_modules": ("matplotlib", "seaborn"),
    "download_all_examples": False,
    "remove_config_comments": True,
    "show_memory": False,
    "min_reported_time": 1,
    "abort_on_example_error": True,
    "only_warn_on_example_error": False,
    "matplotlib_animations": False,
    "write_computation_times": True,
    "reference_url": {"delaysync": None},
    "doc_module": ("delaysync",),
    "backreferences_dir": None,
    "plot_gallery": "True",
}

suppress_warnings: list[str] = []

# ---------------------------------------------------------------- docstring hygiene
# Docstrings write absolute values and norms as in the paper, |λ| and ‖e‖. In reStructuredText
# |λ| is a substitution reference, so escape every |word| that is not a defined substitution.
_SUBSTITUTION = re.compile(r"(?<![\\|])\|(?=\S)([^|\n`]*?\S)\|(?![|_\w])")


def _escape_bars(app, what, name, obj, options, lines):
    for i, line in enumerate(lines):
        if "|" in line and not line.lstrip().startswith(("|", "+")):
            lines[i] = _SUBSTITUTION.sub(r"\\|\1\\|", line)


# Dataclass fields with a leading underscore (caches) are not API: keep them out of signatures.
_PRIVATE_PARAM = re.compile(r",\s*_\w+(?:\s*=\s*[^,)]*)?(?=[,)])")


def _drop_private_params(app, what, name, obj, options, signature, return_annotation):
    if signature and "_" in signature:
        signature = _PRIVATE_PARAM.sub("", signature)
    return signature, return_annotation


def setup(app):
    app.connect("autodoc-process-docstring", _escape_bars)
    app.connect("autodoc-process-signature", _drop_private_params)
