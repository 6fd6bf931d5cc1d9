"""Sphinx configuration of the sb3-silri documentation site (``python -m sphinx -W -b html docs docs/_build/html``)."""

import os
import sys
from importlib import metadata

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "envs"))

project = "sb3-silri"
author = "the sb3-silri developers"
copyright = "2026, the sb3-silri developers"
try:
    release = metadata.version("sb3-silri")
except metadata.PackageNotFoundError:
    release = "0.2.0"
version = release

extensions = ["myst_parser", "sphinx.ext.autodoc", "sphinx.ext.napoleon", "sphinx.ext.viewcode"]
source_suffix = {".md": "markdown"}
root_doc = "index"
# The experiment records are long lab pages with their own heading style; they are published, not indexed.
exclude_patterns = ["_build"]
myst_heading_anchors = 3
myst_enable_extensions = ["colon_fence"]
suppress_warnings = ["myst.header"]

autodoc_member_order = "bysource"
autodoc_default_options = {"members": True, "show-inheritance": True}
autodoc_typehints = "description"
# Heavy optional packages the reference does not need to import for real.
autodoc_mock_imports = ["ray", "franky", "rtde_control", "rtde_receive", "hid", "pygame", "gym_hil"]
nitpicky = False

html_theme = "furo"
html_title = f"sb3-silri {release}"
