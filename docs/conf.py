"""Sphinx configuration of jose_gym's documentation (``make docs``: docs/_build/html).

The API pages (``api/``) are autodoc directives over the installed package, whose docstrings
are Google style (napoleon); the front page includes the README (its ``./`` links, written
for GitHub from the repository root, made relative to ``docs/`` by the include's
``relative-docs``); the guide pages are ``guide/``; the tutorials are the
notebooks of ``tutorials/`` (copied into ``docs/tutorials/``, which git ignores), shown with
their stored outputs and not executed (the test suite runs them: ``tests/test_tutorials.py``).
Warnings are errors (``sphinx-build -W``).
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import jose_gym

DOCS = Path(__file__).resolve().parent
sys.path.insert(0, str(DOCS / "_ext"))


def copy_tutorials(
    source: Path = DOCS.parent / "tutorials", target: Path = DOCS / "tutorials"
) -> None:
    """Mirror the notebooks of ``tutorials/`` and their index into ``docs/tutorials/``.

    Sphinx reads sources inside ``docs/`` only (a symlink resolves outside it, and MyST then
    cannot resolve the index's links to the notebooks). Files are copied only when changed, so
    that incremental builds stay incremental; a notebook deleted from ``tutorials/`` goes too.
    """
    wanted = {path.name: path for path in [source / "README.md", *source.glob("*.ipynb")]}
    target.mkdir(exist_ok=True)
    for stale in target.iterdir():
        if stale.name not in wanted:
            stale.unlink()
    for name, path in wanted.items():
        copy = target / name
        if not copy.exists() or copy.read_bytes() != path.read_bytes():
            shutil.copy2(path, copy)


copy_tutorials()

project = "jose_gym"
author = "jose_gym developers"
copyright = "jose_gym developers"
release = version = jose_gym.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.viewcode",
    "myst_nb",  # MyST Markdown (README, tutorials index) and the notebooks; brings myst_parser
    "markdown_docstrings",  # docs/_ext: the docstrings' ``## Headings`` and pipe tables
]

exclude_patterns = ["_build", "**/.ipynb_checkpoints"]

# autodoc and napoleon: Google-style docstrings, members in source order, defaults as written
# (``TABLE_II.rank``, not the number it holds).
napoleon_google_docstring = True
napoleon_numpy_docstring = False
napoleon_use_ivar = True
autodoc_default_options = {"members": True, "member-order": "bysource", "show-inheritance": True}
autodoc_typehints = "signature"
autodoc_typehints_format = "short"
autodoc_preserve_defaults = True
# Only jose_gym's own docstrings: an override without one (an env's ``step``) shows no text
# rather than Gymnasium's or Stable-Baselines3's.
autodoc_inherit_docstrings = False

# MyST and myst-nb: notebooks keep the outputs they were saved with.
nb_execution_mode = "off"
myst_heading_anchors = 3

html_theme = "furo"
html_title = f"jose_gym {release}"

# Repository files that the docs render as pages of their own (docs/benchmarks/RESULTS.md
# includes benchmarks/RESULTS.md). The README and the guide pages link to the repository's file,
# as GitHub shows it (``benchmarks/RESULTS.md#section``); Sphinx reads such a link as a document
# outside docs/, which it does not know. Each is pointed at its page here, anchor included.
MIRRORED = {str(DOCS.parent / "benchmarks" / "RESULTS"): "benchmarks/RESULTS"}


def point_links_at_mirrors(app, doctree) -> None:
    """Send MyST links to a mirrored repository file to the page that renders it."""
    from sphinx import addnodes

    for node in doctree.findall(addnodes.pending_xref):
        if node.get("refdomain") == "doc" and node.get("reftarget") in MIRRORED:
            node["reftarget"] = MIRRORED[node["reftarget"]]


def setup(app) -> None:
    app.connect("doctree-read", point_links_at_mirrors)
