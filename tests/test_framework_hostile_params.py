"""Hostile-but-fair parameters for all eleven problems: refused up front, by kind.

Two layers:

* ``ROWS`` -- the table of the defect kinds found by the hostile pass (each a
  real problem, a JSON object as a user writes it, and what the one-line
  refusal must say), run through the API (``from_mapping``) and through the
  CLI (exit 2, one line, nothing solved);
* sweeps over *every* field of *every* problem's parameters, which remove
  each kind for good rather than case by case: an infinite number anywhere
  (top level, nested objects, tuple entries, matrix rows), an integer beyond
  any size (``10**12``, ``10**400``), an empty list, a ragged matrix -- each is
  refused with a :class:`ParameterError` naming the dotted key the user wrote.
"""

from __future__ import annotations

import dataclasses
import math
import re
import types
from typing import Literal, Union, get_args, get_origin, get_type_hints

import pytest

from workbench import cli
from workbench.io import InputFileError
from workbench.params import ParameterError, from_mapping, to_dict
from workbench.problem import discover_problems

PROBLEMS = discover_problems()

#: Tuple fields where an empty list is a valid choice (and what it means).
EMPTY_ALLOWED = {
    ("estimator-benchmark", "faults"): "no faults injected (the fault table is left out)",
    ("estimator-benchmark", "fault_estimators"): "no estimator run under faults",
}

#: Integer fields that are not sizes: any non-negative integer is a valid seed.
NOT_SIZES = {"seed"}


@dataclasses.dataclass
class Row:
    id: str
    problem: str
    params: dict
    key: str          # ParameterError.key (or InputFileError for files)
    match: str        # the one-line message


def _bad_csv(tmp_path):
    path = tmp_path / "trials.csv"
    path.write_bytes(b"trial_id,t,x_p,y_p,x_t,y_t\n\xff\xfe,0,0,0,1,1\n")
    return str(path)


ROWS = [
    Row("ragged-Sigma_v", "bluefish-pursuit", {"Sigma_v": [[0.2849, 0.107], [0.107]]},
        "Sigma_v", r"Sigma_v must be 2x2"),
    Row("trials_csv-not-utf8", "bluefish-pursuit", {"trials_csv": "{csv}"}, "",
        r"trials\.csv, line 2: the trials CSV is not UTF-8 text \(byte 0xff at column 1\)"),
    Row("n_monte_carlo-1e12-bluefish", "bluefish-pursuit", {"n_monte_carlo": 10**12},
        "n_monte_carlo", r"n_monte_carlo must be an integer in \[1000, 2000000000\] "
                         r"\(got 1000000000000\)"),
    Row("n_monte_carlo-1e12-zebrafish", "zebrafish-escape", {"n_monte_carlo": 10**12},
        "n_monte_carlo", r"n_monte_carlo must be an integer in \[1000, 2000000000\]"),
    Row("n_prey-1e400", "zebrafish-escape", {"n_prey": 10**400}, "n_prey",
        r"n_prey must be an integer in \[100, 200000000\] \(got 10\*\*400-ish \(an integer "
        r"of 401 digits\)\)"),
    Row("mc_batch-memory", "zebrafish-escape", {"mc_batch": 10**8, "n_monte_carlo": 10**8},
        "mc_batch", r"mc_batch needs about 2\.56e\+10 B \(23\.8 GiB\), above max_memory_bytes "
                    r"= 2e\+09 B"),
    Row("quad-panels-memory", "zebrafish-escape", {"quad_panel_width": 1e-9},
        "quad_panel_width", r"quad_panel_width needs about .* TiB\), above max_memory_bytes"),
    Row("short-term-map", "observability-map", {"n_phi": 100000, "n_y_v": 100000}, "n_phi",
        r"n_phi x n_y_v needs about 1e\+10 short-term gramians, above MAX_SHORT_CELLS = 1e\+06"),
    Row("grid-2^21-overflow", "vortex-street-tracking",
        {"grid": {"m_phi": 2**21, "m_y": 2**21, "m_gamma": 2**21}}, "grid",
        r"grid 2097152x2097152x2097152 needs about 1\.4e\+21 B .*above max_grid_bytes = "
        r"1e\+09 B .*\(grid\.m_phi x grid\.m_y x grid\.m_gamma\)"),
    Row("grid-2^21-overflow-benchmark", "estimator-benchmark",
        {"grid": {"m_phi": 2**21, "m_y": 2**21, "m_gamma": 2**21}}, "grid",
        r"needs about .* B .*above max_grid_bytes"),
    Row("n_particles-1e10", "vortex-street-tracking", {"n_particles": 10**10}, "n_particles",
        r"n_particles must be an integer in \[2, 10000000\]"),
    Row("n_particles-1e10-benchmark", "estimator-benchmark", {"n_particles": [500, 10**10]},
        "n_particles[1]", r"n_particles\[1\] must be an integer in \[2, 10000000\]"),
    Row("n_grid-1e6", "foil-flow", {"n_grid": 10**6}, "n_grid",
        r"n_grid must be an integer in \[11, 100000\]"),
    Row("n_grid-memory", "foil-flow", {"n_grid": 90_000}, "n_grid",
        r"n_grid needs about 1\.56e\+12 B \(1\.41 TiB\), above max_memory_bytes = 2e\+09 B"),
    Row("closed-loop-steps", "foil-flow", {"t_final": 1e9}, "t_final",
        r"t_final / control_period needs about 2e\+10 controller steps, above MAX_STEPS"),
    Row("figure_state-infinity", "foil-flow", {"figure_state": [math.inf, -0.06, 0.0605, 0.1]},
        "figure_state.phi", r"figure_state\.phi must be finite \(got inf\)"),
    Row("states-infinity", "foil-flow", {"states": [[0.0, -0.08, 0.06, 0.0],
                                                    [0.0, -0.08, math.inf, 0.0]]},
        "states[1].gamma", r"states\[1\]\.gamma must be finite \(got inf\)"),
    Row("sweep_turn_rates-infinity", "sleigh-pursuit", {"sweep_turn_rates": [0.0, math.inf]},
        "sweep_turn_rates[1]", r"sweep_turn_rates\[1\] must be >= 0 and finite \(got inf\)"),
    Row("truth-nested", "vortex-street-tracking", {"truth": {"phi0": math.inf}}, "truth.phi0",
        r"truth\.phi0 must be in \[-3\.14159, 3\.14159\] and finite \(got inf\)"),
    Row("fine_grid-nested", "estimator-benchmark", {"fine_grid": {"m_phi": 1}},
        "fine_grid.m_phi", r"fine_grid\.m_phi must be >= 2 \(got 1\)"),
    Row("prior-top-level-keys", "estimator-benchmark", {"y_v_min": 1.0}, "y_v_min",
        r"^y_v_min must be < y_v_max"),
    Row("empty-sweep_speed_ratios", "sleigh-pursuit", {"sweep_speed_ratios": []},
        "sweep_speed_ratios", r"sweep_speed_ratios must list 1 to 1000 values \(got 0\); an "
                              r"empty sweep validates nothing"),
    Row("empty-sweep_turn_rates", "sleigh-pursuit", {"sweep_turn_rates": []},
        "sweep_turn_rates", r"sweep_turn_rates must list 1 to 1000 values \(got 0\)"),
    Row("report_dir-below-a-file", "estimator-benchmark", {"report_dir": "{file}/r"},
        "report_dir", r"report_dir .*/f/r: .*/f is a file, not a folder"),
    Row("float-1e400", "foil-flow", {"chord": 10**400}, "chord",
        r"chord must be a finite number \(got 10\*\*400-ish"),
]


def _subs(value, tmp_path):
    if isinstance(value, str):
        return value.replace("{csv}", _bad_csv(tmp_path)).replace("{file}", str(tmp_path / "f"))
    if isinstance(value, dict):
        return {k: _subs(v, tmp_path) for k, v in value.items()}
    return value


@pytest.fixture
def afile(tmp_path):
    (tmp_path / "f").write_text("x")
    return tmp_path


@pytest.mark.parametrize("row", ROWS, ids=[r.id for r in ROWS])
def test_api_refuses(row, afile):
    params = _subs(row.params, afile)
    expected = ParameterError if row.key else InputFileError
    with pytest.raises(expected) as info:
        from_mapping(PROBLEMS[row.problem].Params, params)
    if row.key:
        assert info.value.key == row.key
    assert re.search(row.match, str(info.value)), str(info.value)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("row", ROWS, ids=[r.id for r in ROWS])
def test_cli_refuses(row, afile, capsys, monkeypatch):
    import json

    solved = []
    problem = dataclasses.replace(PROBLEMS[row.problem],
                                  solve=lambda p, ctx: solved.append(p))
    monkeypatch.setattr(cli, "discover_problems", lambda: {row.problem: problem})
    path = afile / "p.json"
    path.write_text(json.dumps(_subs(row.params, afile)))
    code = cli.main(["solve", row.problem, "--params", str(path), "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert re.search(row.match.lstrip("^"), lines[0]), lines[0]
    assert not solved


# ---------------------------------------------------------------- every field, by kind

def _leaves(cls, prefix=()):
    hints = get_type_hints(cls)
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        if dataclasses.is_dataclass(tp):
            yield from _leaves(tp, prefix + (f.name,))
        else:
            yield prefix + (f.name,), tp


def _kinds(tp) -> set:
    origin = get_origin(tp)
    if origin in (Union, types.UnionType):
        return set().union(*(_kinds(a) for a in get_args(tp)))
    if origin is tuple:
        return {"tuple"}
    if origin is Literal:
        return {"literal"}
    return {getattr(tp, "__name__", str(tp))}


def _nest(path, value):
    for k in reversed(path):
        value = {k: value}
    return value


def _hostile_values(path, tp, default):
    """(label, value) pairs that no valid parameter set may contain at ``path``."""
    kinds = _kinds(tp)
    out = []
    if "float" in kinds:
        out += [("inf", math.inf), ("-inf", -math.inf), ("int-1e400", 10**400)]
    if "int" in kinds and path[-1] not in NOT_SIZES:
        out += [("1e12", 10**12), ("1e400", 10**400)]
    if "tuple" in kinds and isinstance(default, list):
        out.append(("empty", []))
        numbers = default and all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                  for x in default)
        if numbers and any(isinstance(x, float) for x in default):
            out.append(("inf-entry", default[:-1] + [math.inf]))
        if default and all(isinstance(x, list) and x for x in default):
            out.append(("inf-in-row", [default[0][:-1] + [math.inf]] + default[1:]))
            out.append(("ragged", [default[0], default[0][:-1]] + default[1:]))
    return out


def _hostile_cases(name):
    problem = PROBLEMS[name]
    default = to_dict(problem.Params())
    for path, tp in _leaves(problem.Params):
        value = default
        for k in path:
            value = value[k]
        for label, bad in _hostile_values(path, tp, value):
            if label == "empty" and (name, ".".join(path)) in EMPTY_ALLOWED:
                continue
            yield path, label, bad


def _refusal_problem(Params, path, bad) -> str | None:
    """What is wrong with the refusal of ``bad`` at ``path`` (None: refused correctly)."""
    dotted = ".".join(path)
    try:
        from_mapping(Params, _nest(path, bad))
    except ParameterError as exc:
        key, text = exc.key, str(exc)
    except Exception as exc:  # noqa: BLE001 - any other exception is the defect
        return f"{type(exc).__name__}: {exc}"
    else:
        return "accepted"
    # The key is the field, an entry of it ([i], .component), or -- for a size estimate
    # over several fields of one object -- that object, with the field named in the text.
    names_field = key == dotted or key.startswith((dotted + "[", dotted + "."))
    names_object = dotted.startswith(key + ".") and dotted in text
    if not (names_field or names_object):
        return f"names {key!r}: {text}"
    if not text.startswith(key):
        return f"message does not start with its key {key!r}: {text}"
    if "\n" in text or len(text) > 600:
        return f"not one short line: {text!r}"
    return None


@pytest.mark.parametrize("name", list(PROBLEMS))
def test_every_field_refuses_hostile_values_naming_its_key(name):
    Params = PROBLEMS[name].Params
    cases = list(_hostile_cases(name))
    assert len(cases) >= 10  # every problem has that many numeric fields at least
    defects = [(".".join(path), label, problem) for path, label, bad in cases
               if (problem := _refusal_problem(Params, path, bad)) is not None]
    assert not defects, defects


def test_allowed_empty_lists_are_really_accepted():
    for (name, field), _why in EMPTY_ALLOWED.items():
        assert getattr(from_mapping(PROBLEMS[name].Params, {field: []}), field) == ()
