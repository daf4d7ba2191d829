"""Sphinx configuration of the sb3-criticpi2 documentation (``make docs``)."""

import sb3_criticpi2

project = "sb3-criticpi2"
author = "sb3-criticpi2 contributors"
copyright = "2026, sb3-criticpi2 contributors"
release = sb3_criticpi2.__version__
version = release

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.intersphinx",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "sphinx-mathjax-offline",  # MathJax shipped with the site: equations render without a network
]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build", "results/*.md", "results/**/*.md"]  # the report's tables, shown inside results.md
myst_enable_extensions = ["dollarmath", "colon_fence"]
myst_heading_anchors = 3

autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_default_options = {"members": True, "show-inheritance": True}
# Type aliases and third-party types that the docstrings name but no inventory here resolves (no network).
nitpicky = False
intersphinx_mapping: dict = {}

html_theme = "furo"
html_title = f"sb3-criticpi2 {release}"
