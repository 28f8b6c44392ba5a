"""One base for every result type: success, status, message, ``to_dict``.

A result says how it was obtained and whether to trust it (scipy's
``OptimizeResult``): ``success`` (may the caller use it?), ``status`` (a
short machine-readable word such as ``"converged"`` or the IPOPT return
status) and ``message`` (one human-readable line).  Every result type of
the workbench is a frozen dataclass deriving from :class:`Result`, so
``to_dict()`` is written once: the fields, encoded by
:func:`workbench.io.to_jsonable` (numpy to lists, non-finite floats to
``"inf"``/``"nan"``), less the fields declared with :func:`data_field`
(trajectories and objects kept for figures), plus the properties a type
names in ``derived``.  A field whose JSON form is not its plain encoding
(e.g. a value reported as a bound where it is not resolved) is declared with
:func:`encoded_field`: same key, same place, its own encoder.

Examples
--------
>>> import numpy as np
>>> from dataclasses import dataclass
>>> @dataclass(frozen=True)
... class RootResult(Result):
...     x: float
...     iterations: int
...     history: np.ndarray = data_field(default=None)
...     derived = ("x_squared",)
...
...     @property
...     def x_squared(self) -> float:
...         return self.x ** 2
>>> r = RootResult(1.5, 4, history=np.ones(3), status="converged",
...                message="|f(x)| < 1e-12 after 4 iterations")
>>> r.to_dict()  # doctest: +NORMALIZE_WHITESPACE
{'success': True, 'status': 'converged', 'message': '|f(x)| < 1e-12 after 4 iterations',
 'x': 1.5, 'iterations': 4, 'x_squared': 2.25}
>>> RootResult(float("nan"), 50, success=False, status="max-iterations").to_dict()["x"]
'nan'
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Callable, ClassVar

from workbench.io import to_jsonable

__all__ = ["Result", "data_field", "encoded_field"]

_IN_DICT = "workbench.results.in_dict"
_ENCODE = "workbench.results.encode"


def data_field(**kwargs: Any) -> Any:
    """A dataclass field kept out of :meth:`Result.to_dict`.

    For arrays and objects a result carries for figures and further
    analysis (time series, trajectories, model objects) but that are not
    part of its JSON summary.  Keyword arguments go to
    :func:`dataclasses.field`.
    """
    metadata = dict(kwargs.pop("metadata", None) or {})
    metadata[_IN_DICT] = False
    return dataclasses.field(metadata=metadata, **kwargs)


def encoded_field(encode: Callable[[Any], Any], **kwargs: Any) -> Any:
    """A dataclass field that :meth:`Result.to_dict` writes as ``encode(result)``.

    For a field whose JSON form depends on the result as a whole or differs
    from the plain encoding (the attribute keeps its Python value; only the
    summary changes).  The encoder's output still goes through
    :func:`workbench.io.to_jsonable`.  Keyword arguments go to
    :func:`dataclasses.field`.

    Parameters
    ----------
    encode : callable
        ``encode(result) -> JSON-able value`` for this field's key.

    Examples
    --------
    >>> from dataclasses import dataclass
    >>> @dataclass(frozen=True)
    ... class Roots(Result):
    ...     roots: tuple = encoded_field(lambda r: [[z.real, z.imag] for z in r.roots])
    >>> Roots((2 + 1j, 2 - 1j)).to_dict()["roots"]
    [[2.0, 1.0], [2.0, -1.0]]
    """
    if not callable(encode):
        raise TypeError(f"encode must be callable (got {type(encode).__name__})")
    metadata = dict(kwargs.pop("metadata", None) or {})
    metadata[_ENCODE] = encode
    return dataclasses.field(metadata=metadata, **kwargs)


@dataclass(frozen=True, kw_only=True)
class Result:
    """Base of every result type.

    Parameters
    ----------
    success : bool
        Whether the result may be used as the answer (a solver converged, a
        certificate holds).  A failed solve is a result with
        ``success=False``, never an exception and never silently used.
    status : str
        Short machine-readable outcome (``"ok"`` by default; e.g.
        ``"converged"``, ``"Solve_Succeeded"``, ``"max-iterations"``).
    message : str
        One human-readable line: what happened, and why when it failed.

    Notes
    -----
    The three fields are keyword-only, so a subclass declares its own
    fields positionally in front of them.  ``derived`` (a class attribute)
    names properties added to :meth:`to_dict` after the fields.
    """

    success: bool = True
    status: str = "ok"
    message: str = ""

    #: Names of properties :meth:`to_dict` adds after the fields.
    derived: ClassVar[tuple[str, ...]] = ()

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able data: the fields (less :func:`data_field` ones, :func:`encoded_field`
        ones by their encoder) and ``derived``."""
        out = {}
        for f in dataclasses.fields(self):
            if not f.metadata.get(_IN_DICT, True):
                continue
            encode = f.metadata.get(_ENCODE)
            out[f.name] = to_jsonable(getattr(self, f.name) if encode is None else encode(self))
        for name in self.derived:
            out[name] = to_jsonable(getattr(self, name))
        return out
