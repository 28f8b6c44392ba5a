"""Sphinx configuration: API reference (autodoc + numpydoc) and the gallery (sphinx-gallery).

Built by ``make docs`` with warnings as errors; the gallery runs every
``examples/plot_*.py`` (each checks itself and fails the build when it
disagrees with its reference).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("MPLBACKEND", "Agg")

import workbench  # noqa: E402

project = "Pursuit workbench"
author = "The pursuit workbench developers"
copyright = "2026, the pursuit workbench developers"  # noqa: A001
version = release = workbench.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "numpydoc",
    "sphinx_gallery.gen_gallery",
]
source_suffix = {".rst": "restructuredtext"}
exclude_patterns = ["_build", "*.md", "auto_examples/*.ipynb", "auto_examples/*.py",
                    "auto_examples/*.zip", "auto_examples/*.md5", "auto_examples/*.json",
                    "sg_execution_times.rst"]
templates_path: list[str] = []

autodoc_default_options = {"members": True, "show-inheritance": True}
autodoc_member_order = "bysource"
autodoc_inherit_docstrings = False  # stdlib docstrings (Executor.submit) are not numpydoc
autodoc_typehints = "none"  # numpydoc's Parameters sections carry the types
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False

sphinx_gallery_conf = {
    "examples_dirs": str(ROOT / "examples"),
    "gallery_dirs": "auto_examples",
    "filename_pattern": r"/plot_",
    "download_all_examples": False,
    "abort_on_example_error": True,
    "remove_config_comments": True,
    "matplotlib_animations": False,
    "show_memory": False,
}

html_theme = "alabaster"
html_title = f"Pursuit workbench {release}"
html_static_path: list[str] = []
suppress_warnings = ["config.cache"]
