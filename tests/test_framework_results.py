"""The results base (workbench.results), StreetSetup and the public-name contract."""

from __future__ import annotations

import ast
import dataclasses
import importlib
import json
import math
from pathlib import Path

import numpy as np
import pytest

from workbench.flow import H_ROW, VON_KARMAN_RATIO, FoilInStreet, StreetSetup
from workbench.params import ParameterError
from workbench.results import Result, data_field

ROOT = Path(__file__).resolve().parents[1]


@dataclasses.dataclass(frozen=True)
class _Demo(Result):
    x: float
    trace: np.ndarray = data_field(default=None)
    derived = ("twice",)

    @property
    def twice(self) -> float:
        return 2 * self.x


def test_result_to_dict_encodes_fields_and_skips_data_fields():
    r = _Demo(math.inf, trace=np.arange(3.0), success=False, status="diverged", message="why")
    d = r.to_dict()
    assert d == {
        "success": False,
        "status": "diverged",
        "message": "why",
        "x": "inf",
        "twice": "inf",
    }
    json.dumps(d, allow_nan=False)
    with pytest.raises(dataclasses.FrozenInstanceError):
        r.x = 1.0  # results are frozen: problems keep display data apart


def test_result_defaults_and_keyword_only_base_fields():
    r = _Demo(2.0)
    assert (r.success, r.status, r.message) == (True, "ok", "")
    with pytest.raises(TypeError):
        _Demo(2.0, None, True)  # success/status/message are keyword-only


def _result_types():
    """Every dataclass named *Result / *Fit / *Optimum / *Assessment / *Statistics in the
    subpackages this issue converts, imported through their public packages."""
    out = []
    for pkg in ("workbench.pam", "workbench.pursuit", "workbench.models"):
        mod = importlib.import_module(pkg)
        for name in mod.__all__:
            obj = getattr(mod, name)
            if (
                isinstance(obj, type)
                and dataclasses.is_dataclass(obj)
                and name.endswith(
                    ("Result", "Fit", "Optimum", "Assessment", "Statistics", "Capture")
                )
            ):
                out.append(obj)
    return out


def test_converted_result_types_derive_from_the_base():
    types = _result_types()
    assert len(types) >= 10
    for cls in types:
        assert issubclass(cls, Result), cls
        assert "to_dict" not in cls.__dict__ or cls.__name__ == "ClosedLoopResult", cls


def test_street_setup_is_the_5_5_1_testbed():
    s = StreetSetup()
    assert (s.chord, s.thickness, s.U, s.spacing, s.gamma, s.R_p) == (
        0.15,
        0.02,
        0.15,
        0.6,
        0.0605,
        49.0,
    )
    # h = a asinh(1)/pi (von Karman's stable street, §5.2.5), written out independently
    assert H_ROW == s.h == pytest.approx(0.6 * math.log(1 + math.sqrt(2)) / math.pi, rel=1e-15)
    assert StreetSetup.ratio == VON_KARMAN_RATIO
    assert s.omega == pytest.approx(2 * math.pi * 0.15 / 0.6)
    m = s.model()
    assert m is s.model()  # built once
    d = FoilInStreet()
    assert (d.foil.chord, d.foil.thickness, d.U, d.street.spacing, d.rho) == (
        s.chord,
        s.thickness,
        s.U,
        s.spacing,
        s.rho,
    )
    np.testing.assert_allclose(
        m.pressure_differences(0.3, -0.05, 0.06, 0.1),
        d.pressure_differences(0.3, -0.05, 0.06, 0.1),
        rtol=0,
        atol=0,
    )


def test_street_setup_sensors_and_errors():
    sensors = FoilInStreet().sensors
    s = StreetSetup(sensors=tuple(sensors))
    np.testing.assert_allclose(s.model().sensors, sensors, atol=1e-12)
    hash(s)
    with pytest.raises(ParameterError, match=r"spacing must be > 0"):
        StreetSetup(spacing=-1.0)
    with pytest.raises(ParameterError, match=r"gamma must be finite and nonzero"):
        StreetSetup(gamma=0.0)


@pytest.mark.parametrize(
    "pkg",
    [
        "workbench.flow",
        "workbench.periodic",
        "workbench.pam",
        "workbench.models",
        "workbench.pursuit",
        "workbench.estimation",
        "workbench.observability",
    ],
)
def test_package_init_lists_its_public_names(pkg):
    mod = importlib.import_module(pkg)
    assert mod.__all__ and len(set(mod.__all__)) == len(mod.__all__)
    for name in mod.__all__:
        assert not name.startswith("_") and hasattr(mod, name), name


def _private_imports(path: Path):
    tree = ast.parse(path.read_text(encoding="utf-8"))
    for node in ast.walk(tree):
        if (
            isinstance(node, ast.ImportFrom)
            and node.module
            and node.module.startswith(("workbench", "problems"))
        ):
            if any(part.startswith("_") for part in node.module.split(".")):
                yield f"{path.name}: from {node.module}"
            for alias in node.names:
                if alias.name.startswith("_"):
                    yield f"{path.name}: {alias.name} from {node.module}"


#: Private imports still tolerated (none left; the list only shrinks).  A private import
#: (``from workbench.x._y`` / ``from problems._y`` / ``import _name``) fails this test.
KNOWN_PRIVATE_IMPORTS: set[str] = set()


@pytest.mark.parametrize("folder", ["tests", "examples"])
def test_no_private_workbench_names_imported(folder):
    files = sorted((ROOT / folder).glob("*.py"))
    if folder == "examples" and not files:
        pytest.skip("no examples/ yet")
    bad = [hit for f in files for hit in _private_imports(f) if hit not in KNOWN_PRIVATE_IMPORTS]
    assert not bad, bad


def test_tracking_problem_returns_display_data_apart_from_the_run():
    """Problems keep their figures' display data beside the library's result, not in it."""
    import problems.vortex_street_tracking as vst

    p = vst.VortexStreetTrackingParams(n_steps=20)
    item = (p, 1, "estimate", p.damping)
    run, display = vst.display_worker(item)
    full = vst.loop_worker(item)
    assert run.marginals is None and full.marginals is not None  # the copy is stripped ...
    assert run.display is None and full.display is None  # ... and nothing is written into it
    np.testing.assert_array_equal(run.truth, full.truth)
    np.testing.assert_array_equal(run.estimate_mode, full.estimate_mode)
    assert {"t", "nodes", "marginals", "truth", "x_v_error", "y_v_error"} <= set(display)
    assert display["y_v_error"].shape == run.t.shape
    assert vst.display_worker((p, 1, "true", p.damping))[1] is None
