"""Problems: declared once, discovered from ``problems/``, run by the runner.

A problem module defines ``PROBLEM = Problem(...)``: a name, a one-line
summary, the dissertation section it reproduces, its parameter dataclass, a
``solve(params, ctx) -> ProblemResult`` and optionally a
``figures(result) -> dict[str, Figure]``. See ``docs/architecture.md``.
"""

from __future__ import annotations

import dataclasses
import importlib
import pkgutil
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

from workbench.results import Result, data_field

__all__ = [
    "Comparison",
    "ProblemResult",
    "Problem",
    "RunContext",
    "UnknownProblemError",
    "discover_problems",
    "get_problem",
]


class UnknownProblemError(ValueError):
    """No problem of that name; the message lists the known ones."""


@dataclass(frozen=True)
class Comparison:
    """One row of a solve-and-compare table.

    Parameters
    ----------
    quantity : str
        Human-readable name of the quantity, with its symbol.
    values : Mapping[str, float | bool]
        Our value by method label (e.g. ``{"analytic (Eq. 3.11)": 0.071,
        "Monte Carlo": 0.0709}``).
    published : str, optional
        Key of the published value in ``validation/<problem>.toml``. Each of
        ``values`` is then judged against it under the catalogue tolerance.
    reference : str, optional
        Without ``published``: the method label the others are compared with
        (cross-method agreement) under ``rtol``/``atol``.
    rtol, atol : float, optional
        Agreement tolerances for ``reference`` comparisons (both may be set;
        pass if ``|x - ref| <= atol + rtol*|ref|``).
    unit : str
        Unit shown in the table.
    note : str
        Why the tolerance, or what a deviation means.
    """

    quantity: str
    values: Mapping[str, Any]
    published: str | None = None
    reference: str | None = None
    rtol: float | None = None
    atol: float | None = None
    unit: str = ""
    note: str = ""

    def __post_init__(self):
        if not self.values:
            raise ValueError(f"comparison {self.quantity!r} has no values")
        if self.published is None and self.reference is None:
            raise ValueError(f"comparison {self.quantity!r} needs `published` or `reference`")
        if self.published is None:
            if self.reference not in self.values:
                raise ValueError(
                    f"comparison {self.quantity!r}: reference {self.reference!r} "
                    f"is not one of {list(self.values)}"
                )
            if (
                self.rtol is None
                and self.atol is None
                and not all(isinstance(v, bool) for v in self.values.values())
            ):
                raise ValueError(f"comparison {self.quantity!r} needs rtol or atol")


@dataclass(frozen=True)
class ProblemResult(Result):
    """What a problem's ``solve`` returns (a :class:`~workbench.results.Result`).

    Attributes
    ----------
    values : dict
        The JSON result keys named in the issue (written at the top level of
        ``--json`` output).
    comparisons : list[Comparison]
        Rows of the solve-and-compare table.
    data : dict
        Arrays and objects the figures need (not written to JSON).
    success : bool
        False when any solve inside failed; ``message`` says which and why
        (keyword-only, from the results base, like ``status`` and ``message``).
    tables : dict[str, str]
        Named Markdown tables beyond the comparison rows (e.g. an estimator
        benchmark's results); printed by ``workbench solve`` and laid out in
        the report.
    """

    values: dict[str, Any]
    comparisons: list[Comparison] = field(default_factory=list)
    data: dict[str, Any] = data_field(default_factory=dict)
    tables: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class RunContext:
    """How a problem is run (not what it computes).

    Parameters
    ----------
    quick : bool
        Shrink the work to a smoke-sized run (< ~30 s per problem).
    executor : str or concurrent.futures.Executor or None
        Where sweeps run (see :func:`workbench.sweeps.run_sweep`).
    progress : bool
        Show progress bars.
    """

    quick: bool = False
    executor: Any = None
    progress: bool = True

    def sweep(
        self, fn: Callable, items: Iterable, *, desc: str | None = None, chunksize: int = 1
    ) -> list:
        """Map ``fn`` over ``items`` on this run's executor, in input order."""
        from workbench.sweeps import run_sweep

        return run_sweep(
            fn,
            items,
            executor=self.executor,
            desc=desc,
            progress=self.progress,
            chunksize=chunksize,
        )

    def progress_bar(
        self, iterable: Iterable, *, desc: str | None = None, total: int | None = None
    ):
        """Wrap ``iterable`` in a tqdm bar (disabled when ``progress`` is off)."""
        from tqdm.auto import tqdm

        return tqdm(
            iterable,
            desc=desc,
            total=total,
            disable=not self.progress,
            leave=False,
            dynamic_ncols=True,
        )


@dataclass(frozen=True)
class Problem:
    """A reproducible published result.

    Parameters
    ----------
    name : str
        CLI name, e.g. ``"zebrafish-escape"``; also the catalogue file stem.
    summary : str
        One line for ``workbench list``.
    section : str
        Dissertation section, figure or table reproduced.
    Params : type
        Frozen parameter dataclass (defaults = dissertation values).
    solve : callable
        ``solve(params, ctx) -> ProblemResult``.
    figures : callable, optional
        ``figures(result) -> dict[str, matplotlib.figure.Figure]``.
    numerical_fields : tuple of str
        Parameter fields that set how accurately, not what, is computed
        (seeds, sample counts, grid sizes, tolerances). Comparisons with
        published values apply only when every *other* field has its default
        (the dissertation's case); otherwise those rows are reported as not
        applicable instead of failing.
    """

    name: str
    summary: str
    section: str
    Params: type
    solve: Callable[[Any, RunContext], ProblemResult]
    figures: Callable[[ProblemResult], dict] | None = None
    numerical_fields: tuple[str, ...] = ()

    def __post_init__(self):
        if not dataclasses.is_dataclass(self.Params):
            raise TypeError(f"problem {self.name!r}: Params must be a dataclass")
        names = {f.name for f in dataclasses.fields(self.Params)}
        unknown = [n for n in self.numerical_fields if n not in names]
        if unknown:
            raise TypeError(
                f"problem {self.name!r}: numerical_fields {unknown} are not fields "
                f"of {self.Params.__name__}"
            )

    def is_published_case(self, params: Any) -> bool:
        """True when ``params`` equals the defaults in every non-numerical field."""
        default = self.Params()
        return all(
            getattr(params, f.name) == getattr(default, f.name)
            for f in dataclasses.fields(self.Params)
            if f.name not in self.numerical_fields
        )


def discover_problems(package: str = "problems") -> dict[str, Problem]:
    """Import every module of ``package`` and collect their ``PROBLEM``.

    Returns
    -------
    dict
        Problems by name, sorted by name.
    """
    pkg = importlib.import_module(package)
    found: dict[str, Problem] = {}
    for info in sorted(pkgutil.iter_modules(pkg.__path__), key=lambda i: i.name):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"{package}.{info.name}")
        problem = getattr(module, "PROBLEM", None)
        if problem is None:
            continue
        if not isinstance(problem, Problem):
            raise TypeError(f"{package}.{info.name}.PROBLEM is not a Problem")
        if problem.name in found:
            raise ValueError(f"two problems named {problem.name!r}")
        found[problem.name] = problem
    return dict(sorted(found.items()))


def get_problem(name: str, problems: Mapping[str, Problem] | None = None) -> Problem:
    """Look a problem up by name; unknown names list the valid ones."""
    problems = discover_problems() if problems is None else problems
    try:
        return problems[name]
    except KeyError:
        valid = ", ".join(problems) or "(none)"
        raise UnknownProblemError(
            f"unknown problem {name!r}; valid problems are: {valid}"
        ) from None
