"""Sphinx configuration: ``make docs`` builds the HTML site with warnings as errors."""

import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
sys.path.insert(0, str(DOCS.parent))   # the toolkit of this checkout, installed or not
sys.path.insert(0, str(DOCS))

import apigen  # noqa: E402  (after the path)

apigen.write(DOCS)   # api.rst from toolkit.__all__: a new export appears without editing a page

project = "multiloop-pid"
author = "the toolkit's authors"
copyright = "the toolkit's authors, MIT license"
release = version = __import__("toolkit").__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.mathjax",
    "numpydoc",
    "myst_parser",
]
# No internet where the docs are built: no intersphinx, and MathJax from its default CDN only in
# the browser that reads the pages.
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
master_doc = "index"
exclude_patterns = ["_build", "examples"]
nitpicky = False

autodoc_member_order = "bysource"
autodoc_typehints = "none"          # numpydoc's Parameters sections carry the types
autodoc_default_options = {"show-inheritance": False}
numpydoc_show_class_members = False  # autoclass :members: lists them (no autosummary stubs)
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False

myst_heading_anchors = 3

html_theme = "alabaster"
html_theme_options = {"description": "Multiloop PID tuning for delayed multivariable plants",
                      "page_width": "1100px", "body_max_width": "none"}
html_static_path = []
