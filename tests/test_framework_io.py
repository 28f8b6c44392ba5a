"""Atomic writes and JSON encoding (workbench.io), and the catalogue reader."""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass

import numpy as np
import pytest

from workbench import catalogue
from workbench.catalogue import CatalogueError, load_catalogue, published
from workbench.io import (
    InputFileError,
    atomic_write_json,
    atomic_write_text,
    from_jsonable_float,
    to_jsonable,
)


def test_atomic_write_replaces_and_leaves_no_temp(tmp_path):
    path = tmp_path / "sub" / "out.json"
    atomic_write_json(path, {"a": 1})
    atomic_write_json(path, {"a": 2})
    assert json.loads(path.read_text()) == {"a": 2}
    assert os.listdir(path.parent) == ["out.json"]


def test_interrupted_write_keeps_old_file(tmp_path, monkeypatch):
    path = tmp_path / "out.txt"
    atomic_write_text(path, "old")

    def boom(src, dst):
        raise KeyboardInterrupt  # an interrupt between write and rename

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(KeyboardInterrupt):
        atomic_write_text(path, "new content")
    monkeypatch.undo()
    assert path.read_text() == "old"
    assert os.listdir(tmp_path) == ["out.txt"]


def test_unencodable_object_leaves_no_file(tmp_path):
    with pytest.raises(TypeError, match="cannot encode"):
        atomic_write_json(tmp_path / "x.json", {"f": object()})
    assert not (tmp_path / "x.json").exists()


@dataclass
class _Row:
    x: float
    y: tuple


def test_jsonable_conventions():
    data = to_jsonable(
        {
            "inf": math.inf,
            "ninf": -np.inf,
            "nan": np.float64("nan"),
            "arr": np.arange(3.0),
            "i": np.int64(4),
            "b": np.bool_(True),
            "c": 1 + 2j,
            "row": _Row(1.5, (1, 2)),
        }
    )
    assert data == {
        "inf": "inf",
        "ninf": "-inf",
        "nan": "nan",
        "arr": [0.0, 1.0, 2.0],
        "i": 4,
        "b": True,
        "c": {"re": 1.0, "im": 2.0},
        "row": {"x": 1.5, "y": [1, 2]},
    }
    json.dumps(data, allow_nan=False)
    assert from_jsonable_float("inf") == math.inf and math.isnan(from_jsonable_float("nan"))


def test_input_file_error_names_line_and_column():
    err = InputFileError("trials.csv", "not a number: 'abc'", line=7, column="prey_x")
    assert str(err) == "trials.csv, line 7, column 'prey_x': not a number: 'abc'"
    assert isinstance(err, ValueError)


CAT = """
[[value]]
key = "p"
quantity = "probability"
value = 0.07
source = "Eq. 3.11"
tolerance = 0.005
tolerance_kind = "abs"
why = "two decimals"

[[value]]
key = "speed"
quantity = "mean speed"
value = 1.38
unit = "m/s"
source = "Table 3.1"
tolerance = 0.05
tolerance_kind = "rel"
why = "fitted density vs sample mean"

[[value]]
key = "finding"
quantity = "sensing range matters most"
value = true
source = "Fig. 3.10"
tolerance = 0
tolerance_kind = "abs"
why = "qualitative"
"""


def test_catalogue_reads_and_judges(tmp_path):
    (tmp_path / "demo.toml").write_text(CAT)
    cat = load_catalogue("demo", tmp_path)
    assert set(cat) == {"p", "speed", "finding"}
    p = cat["p"]
    assert p.within(0.074) and not p.within(0.0751) and not p.within(math.nan)
    assert cat["speed"].within(1.38 * 1.049) and not cat["speed"].within(1.38 * 1.051)
    assert cat["speed"].deviation(1.449) == pytest.approx(0.05)
    assert cat["finding"].within(True) and not cat["finding"].within(False)
    assert not cat["finding"].within(1)  # a number is not a finding
    assert published("demo", "speed", tmp_path).unit == "m/s"
    with pytest.raises(CatalogueError, match="has no key 'q'; keys are: p, speed, finding"):
        published("demo", "q", tmp_path)
    assert load_catalogue("absent", tmp_path) == {}


def test_catalogue_rejects_malformed(tmp_path):
    (tmp_path / "bad.toml").write_text('[[value]]\nkey = "p"\nvalue = 1\n')
    with pytest.raises(CatalogueError, match="missing"):
        load_catalogue("bad", tmp_path)


def test_repository_catalogue_files_are_valid():
    """Every shipped validation/*.toml parses and each entry is complete."""
    files = sorted(catalogue.catalogue_dir().glob("*.toml"))
    for f in files:
        entries = load_catalogue(f.stem)
        for pv in entries.values():
            assert pv.source and pv.why, f"{f.name}:{pv.key} needs a source and a why"
            assert pv.tolerance >= 0
