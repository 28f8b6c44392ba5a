"""First-order sensitivities of ODE solutions (variational equations) and CVODES options.

One helper, :func:`with_sensitivities`, takes an ODE right-hand side
``x' = f(x, p)`` -- a ``casadi.Function`` called positionally (first input the
state, optional second input the parameters, first output the derivative; any
names) or SX/MX expressions with their symbols -- and returns a
:class:`SensitivityODE`: the same ODE augmented, in one state vector

    z = (x, vec S, vec P),    S' = f_x S,    P' = f_x P + f_p[:, wrt_p],

where ``S`` (``n x k``) carries the sensitivities to ``k`` initial-state
directions (seeded by the caller; the identity gives the state transition
matrix) and ``P`` (``n x m``) those to ``m`` chosen parameters (zero at the
start of an integration).  ``f_x`` and ``f_p`` come from CasADi's AD of the
expression graph; the augmented system is integrated as ordinary states, with
the integrator's own error control on ``S`` and ``P``.

Why not differentiate the integrator call: CasADi 3.7-3.8 returns wrong
Jacobians from a ``cvodes`` integrator in some joint-sensitivity requests
(docs/numerics.md); integrating the variational equations as states is also an
order of magnitude faster for the monodromy (benchmarks/bench_sleigh.py).

Uses
----
* flow maps and monodromy matrices (:class:`workbench.numeric.flow_map.FlowMap`,
  time-normalised ``dx/ds = tau f``, sensitivity to ``tau`` as a parameter);
* observability gramians along a trajectory with inputs held over intervals
  (pass the held input as ``p``; chain intervals by passing the end state ``z``
  of one interval as the start of the next, which carries ``S`` across -- the
  variational equations are linear in ``S``; for the sensitivity to the input of
  interval ``k`` start ``P`` at zero on that interval and propagate it through the
  later intervals with their ``S``);
* the fold system of Eq. 4.12 (one state direction, two parameters).

Integrals: with ``log_det=True`` the integral of ``tr f_x`` is carried as a
further state (Liouville: it equals ``log det S(t)`` when ``S(0) = I``, exactly,
however small ``det S`` is), followed by any ``quadrature`` integrands; they
sit at the end of ``z`` (:meth:`SensitivityODE.integrals`).  They are states,
not CVODES quadratures: CasADi's separate quadrature callbacks cost ~40 % more
per step on the fold system (measured), and the error control on them is wanted.

:func:`cvodes_options` is the one place CVODES settings are spelled out.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np

from workbench.params import ParameterError, check_int, check_positive

__all__ = [
    "MULTISTEP_METHODS",
    "cvodes_options",
    "vector_field",
    "with_sensitivities",
    "SensitivityODE",
]

#: Linear multistep methods of CVODES: BDF (stiff problems, Newton iteration) and
#: Adams-Moulton (non-stiff problems, functional iteration).
MULTISTEP_METHODS = ("bdf", "adams")


def cvodes_options(
    *,
    reltol: float = 1e-10,
    abstol: float | None = None,
    max_num_steps: int = 100_000,
    multistep: str = "bdf",
    quiet: bool = False,
) -> dict:
    """Options dict of a CasADi ``cvodes`` integrator.

    Parameters
    ----------
    reltol : float
        Relative local error tolerance (default 1e-10).
    abstol : float, optional
        Absolute local error tolerance (default: ``reltol``).
    max_num_steps : int
        Internal step limit per call (default 100000).
    multistep : {"bdf", "adams"}
        ``"bdf"`` with Newton iteration (stiff problems, the CVODES default) or
        ``"adams"`` with functional iteration (non-stiff problems: no Jacobian
        factorisations, typically 1.2-3x cheaper, measured on Eq. 4.12).
    quiet : bool
        Silence CVODES' own warnings (for Newton trials that may fail to
        integrate and are rejected by a line search; default false).

    Returns
    -------
    dict

    Examples
    --------
    >>> cvodes_options(reltol=1e-8, multistep="adams")["nonlinear_solver_iteration"]
    'functional'
    """
    check_positive("reltol", reltol, what="the CVODES relative tolerance")
    abstol = reltol if abstol is None else abstol
    check_positive("abstol", abstol, what="the CVODES absolute tolerance")
    check_int("max_num_steps", max_num_steps, minimum=1, what="the CVODES step limit")
    if multistep not in MULTISTEP_METHODS:
        raise ParameterError(
            "multistep",
            f"multistep must be one of {list(MULTISTEP_METHODS)} (got {multistep!r})",
            multistep,
        )
    opts = {
        "reltol": float(reltol),
        "abstol": float(abstol),
        "max_num_steps": int(max_num_steps),
        "linear_multistep_method": multistep,
        "nonlinear_solver_iteration": "newton" if multistep == "bdf" else "functional",
    }
    if quiet:
        opts.update(disable_internal_warnings=True, show_eval_warnings=False)
    return opts


def _is_column(sym) -> bool:
    return sym.size2() == 1 or sym.numel() == 0


def vector_field(rhs, x=None, p=None, *, name: str | None = None) -> ca.Function:
    """The right-hand side ``x' = f(x, p)`` as a Function ``name(x, p) -> (xdot)``.

    Parameters
    ----------
    rhs : casadi.Function or casadi.SX or casadi.MX
        A Function with inputs ``(state)`` or ``(state, parameters)`` taken by
        position (any names; column vectors) whose first output is the state
        derivative; or an SX/MX expression of the derivative in the symbols
        ``x`` (and ``p``).
    x, p : casadi.SX or casadi.MX, optional
        The state and parameter symbols of an expression ``rhs`` (``p`` may be
        omitted for an ODE without parameters); not allowed with a Function.
    name : str, optional
        Name of the returned Function (default: the Function's own, or ``"f"``).

    Returns
    -------
    casadi.Function
        ``name(x[n], p[n_p]) -> (xdot[n])`` with exactly these I/O names
        (``n_p = 0`` for an ODE without parameters).

    Raises
    ------
    ParameterError
        On the wrong type, wrong number of inputs, non-column inputs, a
        derivative whose size differs from the state's, or an expression that
        depends on symbols other than ``x`` and ``p``.

    Examples
    --------
    >>> import casadi as ca
    >>> y = ca.SX.sym("y", 2); k = ca.SX.sym("k")
    >>> f = vector_field(ca.vertcat(y[1], -k * y[0]), y, k, name="spring")
    >>> f.name_in(), f.name_out()
    (['x', 'p'], ['xdot'])
    """
    if isinstance(rhs, ca.Function):
        if x is not None or p is not None:
            raise ParameterError(
                "x",
                "x and p are the symbols of an expression right-hand "
                "side; a casadi.Function brings its own inputs (pass rhs alone)",
            )
        fname = name or rhs.name()
        if rhs.n_in() not in (1, 2) or rhs.n_out() < 1:
            raise ParameterError(
                "rhs",
                f"rhs must take (x) or (x, p) by position and return xdot first (got "
                f"{rhs.n_in()} inputs {rhs.name_in()} and {rhs.n_out()} outputs); fix extra "
                f"inputs at numbers or append them to p",
                rhs.name(),
            )
        for k in range(rhs.n_in()):
            if rhs.size2_in(k) != 1 and rhs.numel_in(k) != 0:
                raise ParameterError(
                    "rhs",
                    f"rhs input {k} ({rhs.name_in(k)!r}) must be a column "
                    f"vector (got shape {rhs.size_in(k)})",
                    rhs.name(),
                )
        n = rhs.size1_in(0)
        if rhs.size_out(0) != (n, 1):
            raise ParameterError(
                "rhs",
                f"rhs output 0 ({rhs.name_out(0)!r}) must have the state's shape ({n}, 1) "
                f"(got {rhs.size_out(0)})",
                rhs.name(),
            )
        n_p = rhs.size1_in(1) if rhs.n_in() == 2 else 0
        sym = ca.SX if rhs.is_a("SXFunction") else ca.MX
        xs, ps = sym.sym("x", n), sym.sym("p", n_p)
        xdot = rhs.call([xs, ps] if rhs.n_in() == 2 else [xs])[0]
        return ca.Function(fname, [xs, ps], [xdot], ["x", "p"], ["xdot"])
    if not isinstance(rhs, (ca.SX, ca.MX)):
        raise ParameterError(
            "rhs",
            f"rhs must be a casadi.Function or an SX/MX expression (got {type(rhs).__name__})",
            rhs,
        )
    if x is None:
        raise ParameterError("x", "an expression right-hand side needs its state symbol x", None)
    if p is None:
        p = type(rhs).sym("p", 0)
    for label, s in (("x", x), ("p", p)):
        if type(s) is not type(rhs):
            raise ParameterError(
                label,
                f"{label} must be a {type(rhs).__name__} symbol like the "
                f"expression (got {type(s).__name__})",
                s,
            )
        if not (s.is_valid_input() and _is_column(s)):
            raise ParameterError(
                label,
                f"{label} must be a column vector of purely symbolic entries (got shape {s.shape})",
                s,
            )
    if rhs.shape != (x.numel(), 1):
        raise ParameterError(
            "rhs",
            f"the derivative expression must have the state's shape "
            f"({x.numel()}, 1) (got {rhs.shape})",
            rhs.shape,
        )
    try:
        return ca.Function(name or "f", [x, p], [rhs], ["x", "p"], ["xdot"])
    except RuntimeError as exc:
        raise ParameterError(
            "rhs",
            "the derivative expression depends on symbols other than x "
            f"and p ({str(exc).splitlines()[-1][:160]})",
            None,
        ) from None


@dataclass(frozen=True)
class SensitivityODE:
    """An ODE augmented with its first-order variational equations.

    Built by :func:`with_sensitivities`; the augmented state is
    ``z = (x, vec S, vec P)`` (column-major ``vec``).

    Attributes
    ----------
    rhs : casadi.Function
        The plain vector field ``f(x, p) -> (xdot)``.
    ode : casadi.Function
        The augmented field ``<name>_variational(z, p) -> (zdot)``.
    n, n_p : int
        State and parameter dimensions.
    n_directions : int
        Columns ``k`` of ``S``.
    wrt_p : tuple of int
        Parameter indices of the columns of ``P``.
    log_det : bool
        Whether ``z`` carries the integral of ``tr f_x`` (first integral state).
    divergence : casadi.Function
        ``tr f_x``: ``<name>_divergence(x, p) -> (div)``.
    quadrature : casadi.Function or None
        Further integrands ``q(x, p)`` (integral states after ``log det``).
    n_integrals : int
        Number of integral states at the end of ``z``.
    """

    rhs: ca.Function
    ode: ca.Function
    n: int
    n_p: int
    n_directions: int
    wrt_p: tuple[int, ...]
    log_det: bool
    divergence: ca.Function
    quadrature: ca.Function | None = None
    n_integrals: int = 0

    @property
    def n_z(self) -> int:
        """Size of the augmented state."""
        return self.n * (1 + self.n_directions + len(self.wrt_p)) + self.n_integrals

    def dae(self) -> dict:
        """Symbolic DAE dict ``{"x", "p", "ode"}`` of the augmented system."""
        sym = ca.SX if self.ode.is_a("SXFunction") else ca.MX
        z, p = sym.sym("z", self.n_z), sym.sym("p", self.n_p)
        return {"x": z, "p": p, "ode": self.ode(z, p)}

    def integrator(self, name: str, grid, options: dict) -> ca.Function:
        """A CVODES integrator of the augmented system from ``t = 0``.

        Parameters
        ----------
        name : str
        grid : float or sequence of float
            End time, or the output times (all > 0, increasing).
        options : dict
            CVODES options (:func:`cvodes_options`).
        """
        grid = float(grid) if np.ndim(grid) == 0 else [float(t) for t in grid]
        return ca.integrator(name, "cvodes", self.dae(), 0.0, grid, options)

    def initial(self, x0, S0=None, P0=None):
        """Augmented start ``z0 = (x0, vec S0, vec P0)``.

        ``S0`` defaults to the identity (needs ``n_directions == n``), ``P0`` to
        zero.  Works on numpy arrays and CasADi ``DM``/``MX`` alike.
        """
        n, k, m = self.n, self.n_directions, len(self.wrt_p)
        if S0 is None:
            if k != n:
                raise ParameterError(
                    "S0",
                    f"S0 (n x {k} seed directions) is required when n_directions != n = {n}",
                    None,
                )
            S0 = ca.DM.eye(n)
        parts = [x0, S0, ca.DM.zeros(n, m) if P0 is None else P0]
        if any(isinstance(v, ca.MX) for v in parts):
            return ca.vertcat(
                ca.vec(parts[0]), ca.vec(parts[1]), ca.vec(parts[2]), ca.DM.zeros(self.n_integrals)
            )
        arrs = [np.asarray(v, dtype=float) for v in parts]
        shapes = [(n,), (n, k), (n, m)]
        for label, a, shp in zip(("x0", "S0", "P0"), arrs, shapes):
            if a.size != int(np.prod(shp)):
                raise ParameterError(
                    label, f"{label} must have shape {shp} (got {a.shape})", a.shape
                )
        return np.concatenate(
            [
                arrs[0].ravel(),
                arrs[1].reshape(n, k).ravel(order="F"),
                arrs[2].reshape(n, m).ravel(order="F"),
                np.zeros(self.n_integrals),
            ]
        )

    def split(self, z):
        """``(x, S, P)`` from an augmented state (numpy array, ``DM`` or ``MX``).

        For a numpy array ``z`` of shape ``(n_z, N)`` (``N`` columns, e.g. an output
        grid or a mapped call) returns arrays of shapes ``(n, N)``, ``(N, n, k)``,
        ``(N, n, m)``; for a vector ``(n,)``, ``(n, k)``, ``(n, m)``.  The integral
        states are left out (:meth:`integrals`).
        """
        n, k, m = self.n, self.n_directions, len(self.wrt_p)
        e = n * (1 + k + m)
        if isinstance(z, (ca.MX, ca.SX)):
            return (z[:n], ca.reshape(z[n : n + n * k], n, k), ca.reshape(z[n + n * k : e], n, m))
        a = np.asarray(z, dtype=float)
        if a.ndim == 2 and a.shape[1] == 1:
            a = a[:, 0]
        if a.ndim == 1:
            return (a[:n], a[n : n + n * k].reshape(k, n).T, a[n + n * k : e].reshape(m, n).T)
        N = a.shape[1]
        S = a[n : n + n * k].reshape(k, n, N).transpose(2, 1, 0)
        P = a[n + n * k : e].reshape(m, n, N).transpose(2, 1, 0)
        return a[:n], S, P

    def integrals(self, z):
        """The integral states (``log det`` first if carried, then the quadratures)."""
        if isinstance(z, (ca.MX, ca.SX)):
            return z[self.n_z - self.n_integrals :]
        a = np.asarray(z, dtype=float)
        if a.ndim == 2 and a.shape[1] == 1:
            a = a[:, 0]
        return a[self.n_z - self.n_integrals :]


def with_sensitivities(
    rhs,
    x=None,
    p=None,
    *,
    n_directions: int | None = None,
    wrt_p: Sequence[int] | str = (),
    log_det: bool = False,
    quadrature: ca.Function | None = None,
    name: str | None = None,
) -> SensitivityODE:
    """Add first-order state and parameter sensitivities to an ODE right-hand side.

    Parameters
    ----------
    rhs : casadi.Function or casadi.SX or casadi.MX
        ``x' = f(x, p)``: a Function with positional inputs ``(x)`` or ``(x, p)``
        and the derivative as first output (any names), or an expression with
        its symbols ``x`` (and ``p``); see :func:`vector_field`.
    x, p : casadi.SX or casadi.MX, optional
        Symbols of an expression ``rhs``.
    n_directions : int, optional
        Columns of the state sensitivity ``S`` (default ``n``: with the
        identity seed, ``S`` is the state transition matrix); ``0`` for
        parameter sensitivities only.
    wrt_p : sequence of int or "all"
        Parameter indices whose sensitivities ``P`` are carried, in this column
        order (default none).
    log_det : bool
        Also integrate ``tr f_x`` (Liouville's ``log det S``) as an integral state.
    quadrature : casadi.Function, optional
        Further integrands ``q(x, p)`` (positional, column output) integrated
        alongside without sensitivities, after ``log det``.
    name : str, optional
        Base name of the Functions.

    Returns
    -------
    SensitivityODE

    Raises
    ------
    ParameterError
        For a malformed ``rhs`` (see :func:`vector_field`), ``n_directions``
        outside ``[0, n]`` or a parameter index out of range or repeated.

    Examples
    --------
    The flow of ``x' = -k x`` over ``t = 2`` and its sensitivities
    ``dx/dx0 = exp(-2 k)``, ``dx/dk = -2 x0 exp(-2 k)``:

    >>> import casadi as ca, numpy as np
    >>> x = ca.SX.sym("x"); k = ca.SX.sym("k")
    >>> sens = with_sensitivities(-k * x, x, k, wrt_p="all", log_det=True)
    >>> integ = sens.integrator("decay", 2.0, cvodes_options(reltol=1e-12))
    >>> zf = integ(x0=sens.initial([3.0]), p=0.5)["xf"]
    >>> xf, S, P = sens.split(zf)
    >>> bool(np.allclose([S[0, 0], P[0, 0]], [np.exp(-1.0), -6 * np.exp(-1.0)]))
    True
    >>> float(sens.integrals(zf)[0])          # log det S = integral of tr f_x = -k t
    -1.0
    """
    f = vector_field(rhs, x, p, name=name)
    n, n_p = f.size1_in(0), f.size1_in(1)
    k = n if n_directions is None else n_directions
    check_int("n_directions", k, minimum=0, maximum=n, what="the number of state seed directions")
    if isinstance(wrt_p, str):
        if wrt_p != "all":
            raise ParameterError(
                "wrt_p",
                f"wrt_p must be 'all' or a list of parameter indices (got {wrt_p!r})",
                wrt_p,
            )
        idx = tuple(range(n_p))
    else:
        idx = tuple(int(i) for i in wrt_p)
        for i in idx:
            if not 0 <= i < n_p:
                raise ParameterError(
                    "wrt_p",
                    f"parameter index {i} out of range [0, {n_p}) (got wrt_p={list(idx)})",
                    i,
                )
        if len(set(idx)) != len(idx):
            raise ParameterError("wrt_p", f"wrt_p has repeated indices (got {list(idx)})", idx)
    sym = ca.SX
    if not f.is_a("SXFunction"):
        try:
            f = f.expand()  # SX graphs are faster to evaluate inside CVODES
        except RuntimeError:
            sym = ca.MX  # nodes without an SX form (e.g. external calls)
    m = len(idx)
    xs, ps = sym.sym("x", n), sym.sym("p", n_p)
    S, P = sym.sym("S", n, k), sym.sym("P", n, m)
    fx = f(xs, ps)
    J = ca.jacobian(fx, xs)
    parts = [fx, ca.vec(J @ S)]
    if m:
        Jp = ca.jacobian(fx, ps)
        parts.append(ca.vec(J @ P + ca.horzcat(*[Jp[:, i] for i in idx])))
    base = f.name()
    div = ca.Function(f"{base}_divergence", [xs, ps], [ca.trace(J)], ["x", "p"], ["div"])
    quad = None
    integrands = [ca.trace(J)] if log_det else []
    if quadrature is not None:
        if (
            not isinstance(quadrature, ca.Function)
            or quadrature.n_in() != 2
            or quadrature.size_in(0) != (n, 1)
            or quadrature.size_in(1) != (n_p, 1)
            or quadrature.size2_out(0) != 1
        ):
            raise ParameterError(
                "quadrature",
                f"quadrature must be a casadi.Function q(x[{n}], "
                f"p[{n_p}]) -> column vector (got {quadrature!r})",
                quadrature,
            )
        quad = ca.Function(f"{base}_quadrature", [xs, ps], [quadrature(xs, ps)], ["x", "p"], ["q"])
        integrands.append(quad(xs, ps))
    Q = ca.vertcat(*integrands) if integrands else sym(0, 1)
    Qs = sym.sym("Q", Q.numel())
    z = ca.vertcat(xs, ca.vec(S), ca.vec(P), Qs)
    ode = ca.Function(f"{base}_variational", [z, ps], [ca.vertcat(*parts, Q)], ["z", "p"], ["zdot"])
    return SensitivityODE(f, ode, n, n_p, k, idx, bool(log_det), div, quad, int(Q.numel()))
