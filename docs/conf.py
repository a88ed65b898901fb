"""Sphinx configuration of the cstrctl documentation site.

Build it from the repository root (README, "Documentation"; CI's tier 3 runs the same):

    python3 -m sphinx -W --keep-going -b html docs docs/_build/html

The user guide is the design document and the other Markdown pages of ``docs/`` (parsed by
MyST); the notebooks (``docs/notebooks`` is a link to ``notebooks/``, stored without
outputs) are executed by myst-nb during the build, with their outputs cached under
``docs/_build/.jupyter_cache`` keyed on their code; the API reference is generated from
each public module's ``__all__`` by the local extension ``_ext/cstrctl_api.py``.
"""

import os
import sys

import cstrctl

# The local extension that writes the API pages (Sphinx's documented way to load an
# extension kept beside conf.py).
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "_ext"))

project = "cstrctl"
author = "the cstrctl authors"
copyright = "the cstrctl authors, BSD-3-Clause"
release = cstrctl.__version__
version = release

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "numpydoc",
    "myst_nb",
    "sphinx-mathjax-offline",  # MathJax served from _static: math renders offline too
    "cstrctl_api",
]

exclude_patterns = ["_build", "**.ipynb_checkpoints", "_templates"]
templates_path = ["_templates"]
source_suffix = {".rst": "restructuredtext", ".md": "myst-nb", ".ipynb": "myst-nb"}
root_doc = "index"

# -- API reference (autodoc, autosummary, numpydoc) -------------------------------------
# The module pages are written by _ext/cstrctl_api.py (API_MODULES, in this order) into
# docs/api/generated/, and autosummary writes one page per class or function beside them.
cstrctl_api_modules = [
    "cstrctl",
    "cstrctl.plant",
    "cstrctl.excitation",
    "cstrctl.data",
    "cstrctl.narx",
    "cstrctl.validation",
    "cstrctl.controllers",
    "cstrctl.metrics",
    "cstrctl.scenarios",
    "cstrctl.simulation",
    "cstrctl.testing",
    "cstrctl.reports",
    "cstrctl.notebook_pdfs",
    "cstrctl.workflow",
    "cstrctl.sweep",
]
autosummary_generate = True
autosummary_ignore_module_all = False
autodoc_typehints = "none"  # the numpydoc Parameters sections carry the types
autodoc_member_order = "bysource"
numpydoc_show_class_members = False  # autodoc lists the members on each class page
numpydoc_class_members_toctree = False
numpydoc_attributes_as_param_list = True

# -- MyST and notebooks (myst-nb) -------------------------------------------------------
myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence", "deflist"]
myst_heading_anchors = 3
# Execute each notebook once and reuse its outputs until its code changes (the cache is
# keyed on the code cells: after a change to the package, `rm -rf docs/_build` re-runs
# them). A cell that raises fails the build; a cell has 900 s, as in tests/test_notebooks.py
# (notebook 06 fits its control model in one cell: minutes on a loaded 2-core machine).
nb_execution_mode = "cache"
nb_execution_timeout = 900
nb_execution_raise_on_error = True
nb_execution_show_tb = True
nb_merge_streams = True

# -- HTML -------------------------------------------------------------------------------
html_theme = "pydata_sphinx_theme"
html_title = f"cstrctl {release}"
html_theme_options = {
    "navigation_with_keys": False,
    "show_toc_level": 2,
    "footer_start": ["copyright"],
    "footer_end": ["sphinx-version"],
    "secondary_sidebar_items": ["page-toc"],
}
html_sidebars = {"index": []}
html_show_sourcelink = False
html_static_path = ["_static"]
html_css_files = ["cstrctl.css"]
