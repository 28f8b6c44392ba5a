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

import importlib  # noqa: E402

import workbench  # noqa: E402

project = "Pursuit workbench"
author = "The pursuit workbench developers"
copyright = "2026, the pursuit workbench developers"  # noqa: A001
version = release = workbench.__version__

# ---------------------------------------------------------------- API pages
#: One page per public subpackage: (module, title, extra submodules documented whole).
#: A package is documented through its ``__all__``; a name it re-exports from another
#: documented package is left to that package's page (no duplicate descriptions).
API_PAGES = {
    "params": ("workbench.params", "Parameters and validation", ()),
    "results": ("workbench.results", "Result types", ()),
    "numeric": ("workbench.numeric", "Numeric helpers", ("workbench.numeric.backend",)),
    "models": ("workbench.models", "Models", ()),
    "flow": ("workbench.flow", "Potential flow", ()),
    "pam": ("workbench.pam", "Probabilistic analytical modeling", ()),
    "periodic": ("workbench.periodic", "Periodic orbits", ()),
    "pursuit": ("workbench.pursuit", "Pursuit with the Chaplygin fish", ()),
    "observability": ("workbench.observability", "Observability", ()),
    "estimation": ("workbench.estimation", "Estimation", ("workbench.estimation.mhe",)),
    "optimize": (
        "workbench.optimize",
        "Optimisation",
        (
            "workbench.optimize.fourier_path",
            "workbench.optimize.path_constraints",
            "workbench.optimize.observability_path",
            "workbench.optimize.sensor_placement",
        ),
    ),
    "sweeps": ("workbench.sweeps", "Sweeps", ()),
    "problems": (
        "workbench.problem",
        "Problems, runs and the catalogue",
        ("workbench.catalogue", "workbench.runner", "workbench.io"),
    ),
    "reporting": (
        "workbench.reporting",
        "Reporting",
        (
            "workbench.reporting.report",
            "workbench.reporting.tables",
            "workbench.reporting.figures",
            "workbench.reporting.timings",
            "workbench.reporting.browser_check",
        ),
    ),
}


def _discover_subpackages() -> None:
    """Give every public subpackage of ``workbench`` a page, listed or not (e.g. a new one)."""
    import pkgutil

    listed = {m for m, _, _ in API_PAGES.values()}
    for info in pkgutil.iter_modules(workbench.__path__):
        name = f"workbench.{info.name}"
        if info.ispkg and not info.name.startswith("_") and name not in listed:
            mod = importlib.import_module(name)
            title = (mod.__doc__ or info.name).strip().splitlines()[0].rstrip(".")
            API_PAGES[info.name] = (name, title, ())


_discover_subpackages()


def _home(obj) -> str | None:
    """The documented package an object is defined in (longest match), if any."""
    mod = getattr(obj, "__module__", None) or getattr(obj, "__name__", "")
    homes = [m for m, _, _ in API_PAGES.values() if mod == m or mod.startswith(m + ".")]
    return max(homes, key=len) if homes else None


def api_pages() -> dict[str, str]:
    """The reST source of ``api/index.rst`` and of one page per public subpackage."""
    pages = {}
    index = [
        "API reference",
        "=============",
        "",
        "One page per public subpackage.  Import from the package",
        "(``from workbench.flow import StreetSetup``); submodules are implementation detail.",
        "",
        ".. toctree::",
        "   :maxdepth: 1",
        "",
    ]
    for page, (name, title, extra) in API_PAGES.items():
        index.append(f"   {page}")
        heading = f"``{name}`` — {title}"
        lines = [heading, "=" * len(heading), "", f".. automodule:: {name}"]
        mod = importlib.import_module(name)
        public = getattr(mod, "__all__", None)
        if public is None:
            lines.append("   :no-members:")
        else:
            skip = sorted(
                n
                for n in public
                if isinstance(getattr(mod, n), type(mod))  # submodules
                or _home(getattr(mod, n)) not in (None, name)
                and not _home(getattr(mod, n)).startswith(name + ".")
            )
            if skip:
                lines.append("   :exclude-members: " + ", ".join(skip))
        lines.append("")
        for sub in extra:
            lines += [f".. automodule:: {sub}", ""]
            if sub == "workbench.reporting.figures":
                lines[-1:] = ["   :exclude-members: Figure", ""]
        pages[f"{page}.rst"] = "\n".join(lines)
    pages["index.rst"] = "\n".join(index) + "\n"
    return pages


def _write_api_pages(folder: Path) -> None:
    """Write the generated pages (untracked) and delete any other ``*.rst`` left in ``folder``.

    A page of a subpackage that is gone (or exists only on another branch that
    built in this checkout) would otherwise break the build.
    """
    folder.mkdir(exist_ok=True)
    pages = api_pages()
    for stale in folder.glob("*.rst"):
        if stale.name not in pages:  # the folder is generated: a page whose package is gone
            stale.unlink()  # (e.g. left by a build of another branch) would fail the build
    for fname, text in pages.items():
        path = folder / fname
        if not path.exists() or path.read_text(encoding="utf-8") != text:
            path.write_text(text, encoding="utf-8")  # only on change: keeps rebuilds incremental


_write_api_pages(Path(__file__).resolve().parent / "api")

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.mathjax",
    "sphinx-mathjax-offline",  # MathJax shipped in the package, copied into _static/: no CDN
    "sphinx.ext.viewcode",
    "numpydoc",
    "sphinx_gallery.gen_gallery",
]
source_suffix = {".rst": "restructuredtext"}
exclude_patterns = [
    "_build",
    "*.md",
    "auto_examples/*.ipynb",
    "auto_examples/*.py",
    "auto_examples/*.zip",
    "auto_examples/*.md5",
    "auto_examples/*.json",
    "sg_execution_times.rst",
    "auto_examples/sg_execution_times.rst",  # left by builds before write_computation_times
]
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
    "within_subsection_order": "FileNameSortKey",  # plot_01 ... plot_06, as the issue lists them
    # Its sg_execution_times page loads jQuery/DataTables from a CDN; each example page
    # states its own running time.
    "write_computation_times": False,
}

html_theme = "alabaster"
html_title = f"Pursuit workbench {release}"
html_static_path: list[str] = []
suppress_warnings = ["config.cache"]


# ------------------------------------------------------- the pages, offline
def _check_built_pages(app, exc) -> None:
    """Fail the build when a page it wrote needs the network, misses a file or shows raw TeX.

    Every page must be readable offline: no resource from a host, every local file
    there; with Chromium installed, every formula typeset by the bundled MathJax with
    the network cut off and no console message
    (:func:`workbench.reporting.browser_check.docs_problems`).
    """
    if exc is not None or app.builder.format != "html":
        return
    from sphinx.util import logging

    from workbench.reporting import browser_check

    log = logging.getLogger("workbench.docs")
    outdir = Path(app.outdir)
    pages = [Path(app.builder.get_outfilename(doc)) for doc in sorted(app.env.found_docs)]
    if browser_check.find_chromium() is None:
        problems = browser_check.offline_problems(pages, root=outdir)
        log.info("docs: no Chromium, formulas not render-checked (apt-get install chromium)")
    else:
        problems = browser_check.docs_problems(pages, root=outdir)
        log.info("docs: %d pages offline, their formulas typeset in Chromium", len(pages))
    for line in problems:
        log.warning("docs page broken offline: %s", line)


def setup(app):
    # After sphinx-mathjax-offline has copied MathJax into _static/ (default priority 500).
    app.connect("build-finished", _check_built_pages, priority=900)
