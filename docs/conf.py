"""Sphinx configuration of forceqp's documentation (furo theme, Markdown pages via myst-parser,
the API reference by autodoc from the docstrings, registry pages generated at build time by
``_ext/forceqp_docs.py``). Build: ``sphinx-build -W -b html docs docs/_build/html``."""

from __future__ import annotations

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
# the checkout's sources first: the documentation describes this tree, installed or not
sys.path[:0] = [str(HERE.parent / "src"), str(HERE / "_ext")]

import forceqp  # noqa: E402
import forceqp_docs  # noqa: E402

project = "forceqp"
author = "the forceqp authors"
copyright = "the forceqp authors, BSD-3-Clause"
release = forceqp.__version__
version = release

extensions = ["myst_parser", "sphinx.ext.autodoc", "sphinx.ext.napoleon", "sphinx.ext.viewcode", "forceqp_docs"]
source_suffix = {".md": "markdown", ".rst": "restructuredtext"}
exclude_patterns = ["_build", "README.md"]
myst_enable_extensions = ["colon_fence", "dollarmath"]
myst_heading_anchors = 3

html_theme = "furo"
html_title = f"forceqp {release}"

autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_default_options = {"members": True, "show-inheritance": True}
napoleon_google_docstring = True
napoleon_numpy_docstring = False
napoleon_use_ivar = True

# registry pages and the scenario reference, written before the sources are read
forceqp_docs.generate(HERE / "generated")
