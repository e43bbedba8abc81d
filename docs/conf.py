"""Sphinx configuration of the specutils-colorcal documentation.

Build with::

    python -m sphinx -W --keep-going -b html docs docs/_build/html

Nothing here needs the network: intersphinx is enabled but its mapping is empty.
"""

from __future__ import annotations

import datetime

import specutils_colorcal

# -- Project -----------------------------------------------------------------------
project = "specutils-colorcal"
author = "specutils-colorcal developers"
copyright = f"{datetime.date.today().year}, {author}"
release = specutils_colorcal.__version__
version = ".".join(release.split(".")[:2])

# -- General -----------------------------------------------------------------------
extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.intersphinx",
    "sphinx.ext.mathjax",
    "numpydoc",
]

source_suffix = {".rst": "restructuredtext"}
root_doc = "index"
exclude_patterns = ["_build", "Thumbs.db", ".DS_Store"]
templates_path = []

# Single backticks in docstrings (`SensorResponse`, `~astropy.units.Quantity`) are
# cross-references, as in the astropy ecosystem. Targets outside this package stay
# plain text (no intersphinx inventories are fetched), which is not a warning because
# nitpicky mode is off.
default_role = "obj"
nitpicky = False

# -- autodoc / autosummary -----------------------------------------------------------
autodoc_member_order = "bysource"
autodoc_typehints = "none"          # numpydoc's Parameters sections carry the types
autodoc_default_options = {"show-inheritance": True}
autodoc_inherit_docstrings = True
autoclass_content = "class"
# The API page is written by hand (docs/api.rst); autosummary only renders summary
# tables there. Stub pages, if ever requested with :toctree:, go to docs/api/
# (git-ignored).
autosummary_generate = False

# -- numpydoc ------------------------------------------------------------------------
numpydoc_show_class_members = False
numpydoc_show_inherited_class_members = False
numpydoc_class_members_toctree = False
numpydoc_attributes_as_param_list = True
numpydoc_xref_param_type = False
numpydoc_validation_checks = set()

# -- intersphinx: enabled, but no network access, so no inventories -------------------
intersphinx_mapping: dict = {}
intersphinx_disabled_reftypes = ["*"]

# -- HTML ----------------------------------------------------------------------------
html_theme = "alabaster"
html_static_path = ["_static"]
html_title = f"{project} {release}"
html_theme_options = {
    "description": "Wavelength calibration of spectrographs from the colour response "
                   "of Bayer sensors",
    "fixed_sidebar": False,
    "page_width": "1100px",
    "sidebar_width": "230px",
}
html_sidebars = {"**": ["about.html", "navigation.html", "relations.html",
                        "searchbox.html"]}
html_show_sourcelink = False
