"""Tooling contracts: the version in one place, ruff configured, docs sources present."""

from __future__ import annotations

import importlib.metadata
import re
import tomllib
from pathlib import Path

import workbench

ROOT = Path(__file__).resolve().parents[1]


def test_version_has_one_source():
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    project = meta["project"]
    assert "version" not in project and "version" in project["dynamic"]
    assert meta["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "workbench.__version__"}
    assert re.fullmatch(r"\d+\.\d+\.\d+", workbench.__version__)
    assert importlib.metadata.version("pursuit-workbench") == workbench.__version__


def test_ruff_is_configured_at_100_columns_and_run_by_make_test():
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    assert meta["tool"]["ruff"]["line-length"] == 100
    assert "F" in meta["tool"]["ruff"]["lint"]["select"]
    makefile = (ROOT / "Makefile").read_text(encoding="utf-8")
    assert re.search(r"^test: .*\blint\b", makefile, re.M)
    assert "ruff check" in makefile


def test_every_public_subpackage_has_an_api_page_and_each_name_one_home():
    import runpy

    conf = runpy.run_path(str(ROOT / "docs" / "conf.py"))
    pages = conf["api_pages"]()
    for pkg in (
        "flow",
        "models",
        "pam",
        "periodic",
        "pursuit",
        "observability",
        "estimation",
        "optimize",
        "numeric",
        "sweeps",
        "reporting",
        "params",
        "results",
    ):
        assert f"{pkg}.rst" in pages, pkg
    import pkgutil

    for info in pkgutil.iter_modules(workbench.__path__):  # new subpackages get a page too
        if info.ispkg and not info.name.startswith("_"):
            assert f"{info.name}.rst" in pages, info.name
    # a re-exported name is documented once, on the page of the package that defines it
    assert ":exclude-members: FlowMap, IntegratorOptions" in pages["periodic.rst"]
    assert "ParameterError" in pages["flow.rst"].split("exclude-members:")[1]
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    assert ci.index("make test") < ci.index("make docs")
