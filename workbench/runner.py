"""Run a problem, judge its comparisons against the catalogue, write results.

:func:`run_problem` is what ``workbench solve`` and ``workbench reproduce``
call. It times the solve, evaluates every :class:`~workbench.problem.Comparison`
into :class:`EvaluatedRow` objects (ours, published, deviation, pass/fail),
and packages everything as a :class:`RunRecord` whose ``to_dict()`` is the
JSON written with ``--json`` (the problem's ``values`` at the top level).
"""

from __future__ import annotations

import importlib.metadata
import math
import platform
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from workbench.catalogue import PublishedValue, load_catalogue
from workbench.io import atomic_write_json
from workbench.params import to_dict
from workbench.problem import Comparison, Problem, ProblemResult, RunContext
from workbench.results import Result, data_field
from workbench.sweeps import interrupts

__all__ = ["EvaluatedRow", "RunRecord", "evaluate", "run_problem", "versions", "write_record"]

#: Packages whose versions every result records.
RECORDED_PACKAGES = (
    "casadi",
    "numpy",
    "scipy",
    "filterpy",
    "cvxpy",
    "matplotlib",
    "tqdm",
    "distributed",
)

#: Keys the runner itself writes at the top level of the JSON; problem values
#: may not use them.
RESERVED_KEYS = (
    "problem",
    "section",
    "params",
    "quick",
    "status",
    "success",
    "message",
    "comparisons",
    "timings",
    "versions",
)


@dataclass(frozen=True)
class EvaluatedRow:
    """A comparison judged: one method's value against the reference."""

    quantity: str
    method: str
    value: Any
    reference_label: str
    reference_value: Any
    deviation: float | None
    deviation_kind: str
    tolerance: float | None
    passed: bool | None
    source: str = ""
    why: str = ""
    unit: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def _is_bool(x) -> bool:
    import numpy as np

    return isinstance(x, (bool, np.bool_))


def evaluate(
    comparison: Comparison,
    catalogue: dict[str, PublishedValue],
    problem_name: str = "",
    *,
    published_applies: bool = True,
) -> list[EvaluatedRow]:
    """Judge one comparison; one row per method (the reference itself is skipped).

    With ``published_applies=False`` (parameters differ from the published
    case) rows against published values get ``passed=None`` ("n/a").
    """
    rows = []
    if comparison.published is not None:
        try:
            pv = catalogue[comparison.published]
        except KeyError:
            raise KeyError(
                f"problem {problem_name!r}: comparison {comparison.quantity!r} cites "
                f"published key {comparison.published!r}, not in "
                f"validation/{problem_name}.toml (keys: {', '.join(catalogue)})"
            ) from None
        for method, value in comparison.values.items():
            if isinstance(pv.value, bool):
                dev, kind = None, "equal"
            else:
                try:
                    dev, kind = pv.deviation(float(value)), pv.tolerance_kind
                except (TypeError, ValueError):
                    dev, kind = None, pv.tolerance_kind
            rows.append(
                EvaluatedRow(
                    quantity=comparison.quantity,
                    method=method,
                    value=value,
                    reference_label="published",
                    reference_value=pv.value,
                    deviation=dev,
                    deviation_kind=kind,
                    tolerance=None if isinstance(pv.value, bool) else pv.tolerance,
                    passed=pv.within(value) if published_applies else None,
                    source=pv.source,
                    why=comparison.note or pv.why,
                    unit=comparison.unit or pv.unit,
                )
            )
        return rows
    ref = comparison.values[comparison.reference]
    for method, value in comparison.values.items():
        if method == comparison.reference:
            continue
        if _is_bool(ref):
            rows.append(
                EvaluatedRow(
                    comparison.quantity,
                    method,
                    value,
                    comparison.reference,
                    ref,
                    None,
                    "equal",
                    None,
                    bool(value) == bool(ref),
                    why=comparison.note,
                    unit=comparison.unit,
                )
            )
            continue
        rtol = comparison.rtol or 0.0
        atol = comparison.atol or 0.0
        try:
            x, r = float(value), float(ref)
            dev = x - r
            passed = math.isfinite(dev) and abs(dev) <= atol + rtol * abs(r)
            kind = "rel" if comparison.atol is None else "abs"
            shown = dev / abs(r) if kind == "rel" and r != 0 else dev
            tol = rtol if kind == "rel" else atol + rtol * abs(r)
        except (TypeError, ValueError):
            shown, passed, kind, tol = None, False, "abs", atol
        rows.append(
            EvaluatedRow(
                comparison.quantity,
                method,
                value,
                comparison.reference,
                ref,
                shown,
                kind,
                tol,
                passed,
                why=comparison.note,
                unit=comparison.unit,
            )
        )
    return rows


def versions() -> dict[str, str]:
    """Python, platform, package versions and the git commit, for reproducibility."""
    out = {"python": platform.python_version(), "platform": platform.platform()}
    for pkg in RECORDED_PACKAGES:
        try:
            out[pkg] = importlib.metadata.version(pkg)
        except importlib.metadata.PackageNotFoundError:
            out[pkg] = "not installed"
    try:
        import workbench

        out["workbench"] = workbench.__version__
        repo = Path(workbench.__file__).resolve().parent.parent
        commit = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=repo, capture_output=True, text=True, timeout=5
        )
        if commit.returncode == 0:
            out["git_commit"] = commit.stdout.strip()
            dirty = subprocess.run(
                ["git", "status", "--porcelain", "--untracked-files=no"],
                cwd=repo,
                capture_output=True,
                text=True,
                timeout=5,
            )
            out["git_dirty"] = bool(dirty.stdout.strip())
    except (OSError, subprocess.SubprocessError):
        pass
    return out


@dataclass(frozen=True)
class RunRecord(Result):
    """Everything one problem run produced: a :class:`~workbench.results.Result`.

    ``success`` and ``message`` are the solve's (``result``); ``status`` is
    ``"pass"`` when the solve succeeded and no applicable row failed
    (:attr:`passed`), else ``"fail"``.  Build it with :meth:`judged` (what
    :func:`run_problem` does), which derives the three from the result and
    the rows.  :meth:`to_dict` is the JSON written with ``--json``: the
    problem's ``values`` at the top level, then the run's own keys
    (:data:`RESERVED_KEYS`).
    """

    problem: Problem = data_field()
    params: Any = data_field()
    ctx: RunContext = data_field()
    result: ProblemResult = data_field()
    rows: list[EvaluatedRow] = data_field()
    timings: dict[str, float] = data_field(default_factory=dict)
    #: name -> matplotlib Figure, or its PNG bytes once rendered (updated in place).
    figures: dict[str, Any] = data_field(default_factory=dict)

    @classmethod
    def judged(
        cls,
        problem: Problem,
        params: Any,
        ctx: RunContext,
        result: ProblemResult,
        rows: list[EvaluatedRow],
        timings: dict[str, float] | None = None,
        figures: dict[str, Any] | None = None,
    ) -> RunRecord:
        """A run's record; success, status and message derived from ``result`` and ``rows``."""
        passed = bool(result.success) and all(r.passed is not False for r in rows)
        return cls(
            problem,
            params,
            ctx,
            result,
            list(rows),
            dict(timings or {}),
            dict(figures or {}),
            success=bool(result.success),
            status="pass" if passed else "fail",
            message=result.message,
        )

    @property
    def passed(self) -> bool:
        """The solve succeeded and no applicable row failed."""
        return self.result.success and all(r.passed is not False for r in self.rows)

    def to_dict(self) -> dict[str, Any]:
        """The ``--json`` document (keys: the problem's values, then :data:`RESERVED_KEYS`)."""
        clash = [k for k in self.result.values if k in RESERVED_KEYS]
        if clash:
            raise KeyError(f"problem {self.problem.name!r} uses reserved result keys {clash}")
        base = super().to_dict()  # success, status, message: every other field is data
        out: dict[str, Any] = dict(self.result.values)
        out.update(
            {
                "problem": self.problem.name,
                "section": self.problem.section,
                "params": to_dict(self.params),
                "quick": self.ctx.quick,
                "success": base["success"],
                "message": base["message"],
                "status": base["status"],
                "comparisons": [r.to_dict() for r in self.rows],
                "timings": self.timings,
                "versions": versions(),
            }
        )
        return out


def run_problem(
    problem: Problem, params: Any, ctx: RunContext, *, make_figures: bool = False
) -> RunRecord:
    """Solve ``problem`` with ``params`` and judge its comparisons.

    Parameters
    ----------
    problem : Problem
    params : problem.Params instance
    ctx : RunContext
    make_figures : bool
        Also build the figures (needs matplotlib; done by the report and
        ``--plots``).
    """
    if not isinstance(params, problem.Params):
        raise TypeError(f"params must be {problem.Params.__name__}, got {type(params).__name__}")
    interrupts.check()
    t0 = time.perf_counter()
    result = problem.solve(params, ctx)
    t1 = time.perf_counter()
    # An interrupt that the solve turned into an ordinary failure (CasADi reports a
    # KeyboardInterrupt inside an integrator as a failed step) still ends the run here.
    interrupts.check()
    catalogue = load_catalogue(problem.name)
    applies = problem.is_published_case(params)
    rows = [
        row
        for c in result.comparisons
        for row in evaluate(c, catalogue, problem.name, published_applies=applies)
    ]
    timings = {"solve_s": t1 - t0}
    figures = {}
    if make_figures and problem.figures is not None:
        figures = problem.figures(result)
        timings["figures_s"] = time.perf_counter() - t1
        interrupts.check()
    return RunRecord.judged(problem, params, ctx, result, rows, timings, figures)


def write_record(record: RunRecord, path: str | Path) -> Path:
    """Write ``record.to_dict()`` atomically as JSON."""
    return atomic_write_json(path, record.to_dict())
