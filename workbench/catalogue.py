"""The validation catalogue: published values, their sources and tolerances.

One TOML file per problem, ``validation/<problem-name>.toml``, with a
``[[value]]`` table per published number (see ``docs/architecture.md``). The
report, the runner and the tests read it from here; problem code never
repeats a published number.
"""

from __future__ import annotations

import functools
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["PublishedValue", "CatalogueError", "catalogue_dir", "load_catalogue", "published"]

_REQUIRED = ("key", "quantity", "value", "source", "tolerance", "tolerance_kind", "why")
_OPTIONAL = ("unit",)


class CatalogueError(ValueError):
    """A catalogue file is malformed or an entry is missing."""


@dataclass(frozen=True)
class PublishedValue:
    """A published number (or qualitative finding) with its tolerance.

    Attributes
    ----------
    key : str
        Identifier used by :class:`workbench.problem.Comparison`.
    quantity : str
        What it is.
    value : float or bool
        The published value (bool for qualitative findings).
    source : str
        Figure / table / equation / page.
    tolerance : float
        Allowed deviation (ignored for booleans).
    tolerance_kind : str
        ``"abs"`` or ``"rel"``.
    why : str
        Why this tolerance (precision printed, read off a figure, ...).
    unit : str
        Unit of ``value``.
    """

    key: str
    quantity: str
    value: float | bool
    source: str
    tolerance: float
    tolerance_kind: str
    why: str
    unit: str = ""

    def deviation(self, x: float) -> float:
        """Signed deviation of ``x``: absolute, or relative for ``"rel"``."""
        if isinstance(self.value, bool):
            return 0.0 if isinstance(x, (bool, np.bool_)) and bool(x) == self.value else math.inf
        d = float(x) - float(self.value)
        if self.tolerance_kind == "rel":
            return d / abs(float(self.value)) if self.value != 0 else math.copysign(math.inf, d)
        return d

    def within(self, x) -> bool:
        """True when ``x`` agrees with the published value within tolerance."""
        if isinstance(self.value, bool):
            return isinstance(x, (bool, np.bool_)) and bool(x) == self.value
        try:
            xf = float(x)
        except (TypeError, ValueError):
            return False
        if not math.isfinite(xf):
            return False
        return abs(self.deviation(xf)) <= self.tolerance


def catalogue_dir() -> Path:
    """The ``validation/`` folder at the repository root."""
    return Path(__file__).resolve().parent.parent / "validation"


@functools.lru_cache(maxsize=None)
def _load(path: Path) -> dict[str, PublishedValue]:
    with open(path, "rb") as fh:
        try:
            data = tomllib.load(fh)
        except tomllib.TOMLDecodeError as exc:
            raise CatalogueError(f"{path}: {exc}") from None
    entries = data.get("value", [])
    out: dict[str, PublishedValue] = {}
    for i, e in enumerate(entries):
        missing = [k for k in _REQUIRED if k not in e]
        extra = [k for k in e if k not in _REQUIRED + _OPTIONAL]
        if missing or extra:
            raise CatalogueError(
                f"{path}: entry {i} ({e.get('key', '?')}): missing {missing}, unknown {extra}"
            )
        if e["tolerance_kind"] not in ("abs", "rel"):
            raise CatalogueError(f"{path}: entry {e['key']}: tolerance_kind must be 'abs' or 'rel'")
        if not isinstance(e["value"], (bool, int, float)):
            raise CatalogueError(f"{path}: entry {e['key']}: value must be a number or boolean")
        if e["key"] in out:
            raise CatalogueError(f"{path}: duplicate key {e['key']!r}")
        value = e["value"] if isinstance(e["value"], bool) else float(e["value"])
        out[e["key"]] = PublishedValue(
            key=e["key"],
            quantity=e["quantity"],
            value=value,
            source=e["source"],
            tolerance=float(e["tolerance"]),
            tolerance_kind=e["tolerance_kind"],
            why=e["why"],
            unit=e.get("unit", ""),
        )
    return out


def load_catalogue(problem_name: str, directory: Path | None = None) -> dict[str, PublishedValue]:
    """All published values of one problem (empty if it has no catalogue file)."""
    path = (directory or catalogue_dir()) / f"{problem_name}.toml"
    if not path.exists():
        return {}
    return dict(_load(path))


def published(problem_name: str, key: str, directory: Path | None = None) -> PublishedValue:
    """One published value; a missing key is a :class:`CatalogueError`."""
    cat = load_catalogue(problem_name, directory)
    try:
        return cat[key]
    except KeyError:
        raise CatalogueError(
            f"validation/{problem_name}.toml has no key {key!r}; "
            f"keys are: {', '.join(cat) or '(none)'}"
        ) from None
