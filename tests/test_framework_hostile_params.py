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
  refused with a :class:`ParameterError` naming the dotted key the user wrote;
* a second sweep over every field with negative numbers, zero, strings where
  numbers belong (``"abc"``, ``"1.5"``, ``""``, ``true``), numbers where
  strings belong, unknown and empty ``Literal`` choices, and the same inside
  tuples and matrix rows: each is refused with a ``ParameterError`` naming the
  dotted key, or -- for a sign or a zero -- accepted where the table
  ``NONPOSITIVE_OK`` says why that is a valid value.  Never a traceback or
  another exception.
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
    key: str  # ParameterError.key (or InputFileError for files)
    match: str  # the one-line message


def _bad_csv(tmp_path):
    path = tmp_path / "trials.csv"
    path.write_bytes(b"trial_id,t,x_p,y_p,x_t,y_t\n\xff\xfe,0,0,0,1,1\n")
    return str(path)


ROWS = [
    Row(
        "ragged-Sigma_v",
        "bluefish-pursuit",
        {"Sigma_v": [[0.2849, 0.107], [0.107]]},
        "Sigma_v",
        r"Sigma_v must be 2x2",
    ),
    Row(
        "trials_csv-not-utf8",
        "bluefish-pursuit",
        {"trials_csv": "{csv}"},
        "",
        r"trials\.csv, line 2: the trials CSV is not UTF-8 text \(byte 0xff at column 1\)",
    ),
    Row(
        "n_monte_carlo-1e12-bluefish",
        "bluefish-pursuit",
        {"n_monte_carlo": 10**12},
        "n_monte_carlo",
        r"n_monte_carlo must be an integer in \[1000, 2000000000\] "
        r"\(got 1000000000000\)",
    ),
    Row(
        "n_monte_carlo-1e12-zebrafish",
        "zebrafish-escape",
        {"n_monte_carlo": 10**12},
        "n_monte_carlo",
        r"n_monte_carlo must be an integer in \[1000, 2000000000\]",
    ),
    Row(
        "n_prey-1e400",
        "zebrafish-escape",
        {"n_prey": 10**400},
        "n_prey",
        r"n_prey must be an integer in \[100, 200000000\] \(got 10\*\*400-ish \(an integer "
        r"of 401 digits\)\)",
    ),
    Row(
        "mc_batch-memory",
        "zebrafish-escape",
        {"mc_batch": 10**8, "n_monte_carlo": 10**8},
        "mc_batch",
        r"mc_batch needs about 2\.56e\+10 B \(23\.8 GiB\), above max_memory_bytes "
        r"= 2e\+09 B",
    ),
    Row(
        "quad-panels-memory",
        "zebrafish-escape",
        {"quad_panel_width": 1e-9},
        "quad_panel_width",
        r"quad_panel_width needs about .* TiB\), above max_memory_bytes",
    ),
    Row(
        "short-term-map",
        "observability-map",
        {"n_phi": 100000, "n_y_v": 100000},
        "n_phi",
        r"n_phi x n_y_v needs about 1e\+10 short-term gramians, above MAX_SHORT_CELLS = 1e\+06",
    ),
    Row(
        "grid-2^21-overflow",
        "vortex-street-tracking",
        {"grid": {"m_phi": 2**21, "m_y": 2**21, "m_gamma": 2**21}},
        "grid",
        r"grid 2097152x2097152x2097152 needs about 1\.4e\+21 B .*above max_grid_bytes = "
        r"1e\+09 B .*\(grid\.m_phi x grid\.m_y x grid\.m_gamma\)",
    ),
    Row(
        "grid-2^21-overflow-benchmark",
        "estimator-benchmark",
        {"grid": {"m_phi": 2**21, "m_y": 2**21, "m_gamma": 2**21}},
        "grid",
        r"needs about .* B .*above max_grid_bytes",
    ),
    Row(
        "n_particles-1e10",
        "vortex-street-tracking",
        {"n_particles": 10**10},
        "n_particles",
        r"n_particles must be an integer in \[2, 10000000\]",
    ),
    Row(
        "n_particles-1e10-benchmark",
        "estimator-benchmark",
        {"n_particles": [500, 10**10]},
        "n_particles[1]",
        r"n_particles\[1\] must be an integer in \[2, 10000000\]",
    ),
    Row(
        "n_grid-1e6",
        "foil-flow",
        {"n_grid": 10**6},
        "n_grid",
        r"n_grid must be an integer in \[11, 100000\]",
    ),
    Row(
        "n_grid-memory",
        "foil-flow",
        {"n_grid": 90_000},
        "n_grid",
        r"n_grid needs about 1\.56e\+12 B \(1\.41 TiB\), above max_memory_bytes = 2e\+09 B",
    ),
    Row(
        "closed-loop-steps",
        "foil-flow",
        {"t_final": 1e9},
        "t_final",
        r"t_final / control_period needs about 2e\+10 controller steps, above MAX_STEPS",
    ),
    Row(
        "figure_state-infinity",
        "foil-flow",
        {"figure_state": [math.inf, -0.06, 0.0605, 0.1]},
        "figure_state.phi",
        r"figure_state\.phi must be finite \(got inf\)",
    ),
    Row(
        "states-infinity",
        "foil-flow",
        {"states": [[0.0, -0.08, 0.06, 0.0], [0.0, -0.08, math.inf, 0.0]]},
        "states[1].gamma",
        r"states\[1\]\.gamma must be finite \(got inf\)",
    ),
    Row(
        "sweep_turn_rates-infinity",
        "sleigh-pursuit",
        {"sweep_turn_rates": [0.0, math.inf]},
        "sweep_turn_rates[1]",
        r"sweep_turn_rates\[1\] must be >= 0 and finite \(got inf\)",
    ),
    Row(
        "truth-nested",
        "vortex-street-tracking",
        {"truth": {"phi0": math.inf}},
        "truth.phi0",
        r"truth\.phi0 must be in \[-3\.14159, 3\.14159\] and finite \(got inf\)",
    ),
    Row(
        "fine_grid-nested",
        "estimator-benchmark",
        {"fine_grid": {"m_phi": 1}},
        "fine_grid.m_phi",
        r"fine_grid\.m_phi must be >= 2 \(got 1\)",
    ),
    Row(
        "prior-top-level-keys",
        "estimator-benchmark",
        {"y_v_min": 1.0},
        "y_v_min",
        r"^y_v_min must be < y_v_max",
    ),
    Row(
        "empty-sweep_speed_ratios",
        "sleigh-pursuit",
        {"sweep_speed_ratios": []},
        "sweep_speed_ratios",
        r"sweep_speed_ratios must list 1 to 1000 values \(got 0\); an "
        r"empty sweep validates nothing",
    ),
    Row(
        "empty-sweep_turn_rates",
        "sleigh-pursuit",
        {"sweep_turn_rates": []},
        "sweep_turn_rates",
        r"sweep_turn_rates must list 1 to 1000 values \(got 0\)",
    ),
    Row(
        "report_dir-below-a-file",
        "estimator-benchmark",
        {"report_dir": "{file}/r"},
        "report_dir",
        r"report_dir .*/f/r: .*/f is a file, not a folder",
    ),
    Row(
        "float-1e400",
        "foil-flow",
        {"chord": 10**400},
        "chord",
        r"chord must be a finite number \(got 10\*\*400-ish",
    ),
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
    problem = dataclasses.replace(PROBLEMS[row.problem], solve=lambda p, ctx: solved.append(p))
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
        numbers = default and all(
            isinstance(x, (int, float)) and not isinstance(x, bool) for x in default
        )
        if numbers and any(isinstance(x, float) for x in default):
            out.append(("inf-entry", default[:-1] + [math.inf]))
        if default and all(isinstance(x, list) and x for x in default):
            out.append(("inf-in-row", [default[0][:-1] + [math.inf]] + default[1:]))
            out.append(("ragged", [default[0], default[0][:-1]] + default[1:]))
    return out


def _leaves_with_defaults(name):
    """(path, type, default value as JSON data) of every leaf field of a problem's Params."""
    default = to_dict(PROBLEMS[name].Params())
    for path, tp in _leaves(PROBLEMS[name].Params):
        value = default
        for k in path:
            value = value[k]
        yield path, tp, value


def _hostile_cases(name):
    for path, tp, value in _leaves_with_defaults(name):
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
    # over several fields of one object -- that object, with the field named in the text,
    # or -- for an ordering of two fields (y_v_min < y_v_max) -- the other field of the
    # same object, with this one named in the text.
    names_field = key == dotted or key.startswith((dotted + "[", dotted + "."))
    names_object = dotted.startswith(key + ".") and dotted in text
    parent, _, leaf = dotted.rpartition(".")
    names_relation = (
        key.rpartition(".")[0] == parent and re.search(rf"\b{re.escape(leaf)}\b", text) is not None
    )
    if not (names_field or names_object or names_relation):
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
    defects = [
        (".".join(path), label, problem)
        for path, label, bad in cases
        if (problem := _refusal_problem(Params, path, bad)) is not None
    ]
    assert not defects, defects


def test_allowed_empty_lists_are_really_accepted():
    for (name, field), _why in EMPTY_ALLOWED.items():
        assert getattr(from_mapping(PROBLEMS[name].Params, {field: []}), field) == ()


# ------------------------------------------------- every field: signs, zeros, wrong types

SIGNED, ZERO = "signed", "zero"

#: Fields where a negative number (SIGNED: and zero) or zero alone (ZERO) is a valid value,
#: and why.  Every other numeric field must refuse them (any ``seed`` may be 0).
NONPOSITIVE_OK = {
    "active-sensing": {
        "gamma": SIGNED,
        "y_v_min": SIGNED,
        "y_v_max": SIGNED,  # signed circulation, position
        "b": ZERO,
        "wall_margin": ZERO,  # undamped foil; no clearance kept
        "min_sensor_vortex_distance": ZERO,
        "min_vortex_body_clearance": ZERO,
        "min_vortex_trailing_edge_distance": ZERO,  # 0 = that constraint is off
        "weights": ZERO,  # w = 0: the controller only tracks (the task path's baseline)
        "effort_weight": ZERO,  # no effort penalty
        "plan_harmonics": ZERO,  # the planned deviation is its two Hermite terms only
        "diffusion": ZERO,  # a deterministic component of the state
        "control_start": ZERO,  # the controller from the first step
    },
    "bluefish-pursuit": {
        "mu_delta": SIGNED,  # mean pursuit angle, rad: either side of the line of sight
        "theta0": SIGNED,  # initial prey bearing, rad
        "mu_v": SIGNED,  # means of (ln v_p, ln v_t): speeds below 1 m/s have ln v < 0
        "kappa_delta": ZERO,  # von Mises concentration 0 is the uniform density
        "trial_noise": ZERO,  # noise-free synthetic trials
    },
    "estimator-benchmark": {
        "y_v_min": SIGNED,
        "y_v_max": SIGNED,  # prior bounds on a signed lateral position, m
        "dead_reading": SIGNED,  # a stuck gauge's pressure difference, Pa (signed)
        "dead_sensor": ZERO,  # index of the dead sensor
        "fine_grid_seeds": ZERO,  # no fine-grid runs
        "fault_fraction": ZERO,  # no faulty steps
    },
    "foil-flow": {
        "gamma": SIGNED,  # circulation of a street vortex: its sign is its sense
        "states": SIGNED,
        "figure_state": SIGNED,  # (phi, y_v, gamma, ...) are signed
        "b": ZERO,
        "b_trackable": ZERO,  # an undamped foil is a valid model
        "control_period": ZERO,  # 0 = continuous feedback (documented)
    },
    "observability-map": {
        "gamma": SIGNED,
        "y_v_min": SIGNED,
        "y_v_max": SIGNED,  # signed circulation, position
        "b": ZERO,
        "wall_margin": ZERO,  # undamped foil; no clearance kept
    },
    "observability-path": {
        "gamma": SIGNED,
        "b": ZERO,
        "wall_margin": ZERO,
        "start_spread": ZERO,  # no clearance; no perturbation
        "min_sensor_vortex_distance": ZERO,
        "min_vortex_body_clearance": ZERO,
        "min_vortex_trailing_edge_distance": ZERO,  # 0 = that constraint is off
    },
    "sensor-placement": {"gamma": SIGNED, "b": ZERO},
    "sleigh-pursuit": {
        "delta_star_dpp": SIGNED,
        "theta0": SIGNED,
        "prey_heading": SIGNED,  # angles, rad
        "drift_deg_per_min": SIGNED,  # an IMU drift rate has a sense
        "step_deg": SIGNED,  # a heading step either way (0: the hold response)
        "v2": ZERO,
        "omega2": ZERO,
        "sweep_turn_rates": ZERO,  # a resting or straight prey
    },
    "vortex-street-tracking": {
        "truth.phi0": SIGNED,
        "truth.y_v0": SIGNED,  # a signed phase and position
        "prior.y_v_min": SIGNED,
        "prior.y_v_max": SIGNED,
        "process_noise.q_phi": ZERO,
        "process_noise.q_y_v": ZERO,  # a deterministic
        "process_noise.q_gamma": ZERO,  # component of the state
        "control_start": ZERO,  # feedback from the first step
    },
    "zebrafish-escape": {
        "mu_s": SIGNED,
        "mu_l": SIGNED,
        "mu_eta": SIGNED,  # means of logs of lengths, times
        "rho": SIGNED,
        "rho0": SIGNED,  # correlation coefficients
        "theta_escape": SIGNED,  # escape direction, rad
        "chi": ZERO,  # v_t reached at once
    },
}

#: String fields where the empty string is a valid value, and what it means.
EMPTY_STRING_OK = {("estimator-benchmark", "report_dir"): "no benchmark report is written"}


def _is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _fuzz_values(tp, default):
    """(label, value, kind) for every sign / zero / type fuzz that fits the field.

    ``kind`` is "sign" (may be accepted where SIGNED), "zero" (where SIGNED or ZERO) or
    "type" (never accepted, but for EMPTY_STRING_OK).
    """
    kinds = _kinds(tp)
    out = []
    if kinds & {"float", "int"}:
        integer = "float" not in kinds
        out += [
            ("negative", -1 if integer else -1.0, "sign"),
            ("zero", 0 if integer else 0.0, "zero"),
            ("string", "abc", "type"),
            ("number-as-string", "1.5", "type"),
            ("empty-string", "", "type"),
            ("bool", True, "type"),
        ]
        if not integer:
            out.append(("tiny-negative", -1e-9, "sign"))
    if "str" in kinds:
        out += [("empty-string", "", "type"), ("number", 3, "type"), ("list", ["a"], "type")]
    if "literal" in kinds:
        out += [
            ("unknown-choice", "no-such-choice", "type"),
            ("empty-string", "", "type"),
            ("number", 3, "type"),
        ]
    if "bool" in kinds:
        out += [("string", "yes", "type"), ("number", 1, "type")]
    if "tuple" in kinds and isinstance(default, list):
        out += [("string", "abc", "type"), ("empty-string", "", "type")]
        if default and all(_is_number(x) for x in default):
            neg = -1.0 if any(isinstance(x, float) for x in default) else -1
            out += [
                ("negative-entry", default[:-1] + [neg], "sign"),
                ("zero-entry", default[:-1] + [0 * neg], "zero"),
                ("string-entry", default[:-1] + ["abc"], "type"),
            ]
        if default and all(isinstance(x, str) for x in default):
            out += [
                ("empty-string-entry", default[:-1] + [""], "type"),
                ("unknown-entry", default[:-1] + ["no-such-choice"], "type"),
                ("number-entry", default[:-1] + [3], "type"),
            ]
        if default and all(isinstance(x, list) and x and all(map(_is_number, x)) for x in default):
            out += [
                ("negative-in-row", [default[0][:-1] + [-1.0]] + default[1:], "sign"),
                ("zero-in-row", [default[0][:-1] + [0.0]] + default[1:], "zero"),
                ("string-in-row", [default[0][:-1] + ["abc"]] + default[1:], "type"),
            ]
        if default and all(isinstance(x, dict) for x in default):
            out.append(("string-entry", ["abc"] + default[1:], "type"))
    return out


def _fuzz_cases(name):
    for path, tp, value in _leaves_with_defaults(name):
        for label, bad, kind in _fuzz_values(tp, value):
            yield path, label, bad, kind


def _acceptable(name: str, dotted: str, label: str, kind: str) -> bool:
    """May ``from_mapping`` accept this fuzz value (see NONPOSITIVE_OK, EMPTY_STRING_OK)?"""
    allowed = NONPOSITIVE_OK.get(name, {}).get(dotted)
    if kind == "sign":
        return allowed == SIGNED
    if kind == "zero":
        return allowed in (SIGNED, ZERO) or dotted.rpartition(".")[2] in NOT_SIZES
    return label == "empty-string" and (name, dotted) in EMPTY_STRING_OK


@pytest.mark.parametrize("name", list(PROBLEMS))
def test_every_field_refuses_signs_zeros_and_wrong_types_naming_its_key(name):
    Params = PROBLEMS[name].Params
    cases = list(_fuzz_cases(name))
    assert len(cases) >= 40
    defects = []
    for path, label, bad, kind in cases:
        dotted = ".".join(path)
        problem = _refusal_problem(Params, path, bad)
        if problem is None or (problem == "accepted" and _acceptable(name, dotted, label, kind)):
            continue
        defects.append((dotted, label, bad, problem))
    assert not defects, defects


def test_nonpositive_table_lists_only_fields_that_accept():
    """Every NONPOSITIVE_OK entry is a real field that takes what the table says."""
    for name, fields in NONPOSITIVE_OK.items():
        Params = PROBLEMS[name].Params
        leaves = {".".join(path): (tp, value) for path, tp, value in _leaves_with_defaults(name)}
        for dotted, allowed in fields.items():
            assert dotted in leaves, (name, dotted)
            fuzz = {label: bad for label, bad, _ in _fuzz_values(*leaves[dotted])}
            probe = [fuzz[k] for k in ("zero", "zero-entry", "zero-in-row") if k in fuzz]
            if allowed == SIGNED:
                probe = [
                    fuzz[k]
                    for k in ("negative", "tiny-negative", "negative-entry", "negative-in-row")
                    if k in fuzz
                ]
            assert probe, (name, dotted)
            accepted = [
                b
                for b in probe
                if _refusal_problem(Params, tuple(dotted.split(".")), b) == "accepted"
            ]
            assert accepted, (name, dotted, allowed, probe)
