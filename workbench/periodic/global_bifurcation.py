"""The global bifurcation of the reduced pendulum Eq. 4.12 and the Fig. 4.5 map.

``theta'' = -a omega^3 + K1 omega - K2 sin(theta)`` has an unstable focus at
the origin surrounded (for small ``K1``) by the desired librating limit cycle,
and saddles at ``theta = +-pi``.  Increasing ``K1`` grows the cycle until it
meets the saddles: a heteroclinic loop (on the cylinder, a homoclinic orbit),
beyond which trajectories from the origin spin (Fig. 4.3b, 4.4).

Two independent ways to find ``K1_max(K2; a)``:

* **simulation** (the dissertation's criterion, §4.1.3): from ``(theta, omega)
  = (theta_0, 0)`` near the origin simulate for a long time; ``|theta| > pi``
  at the end means spinning.  Bisection in ``K1``.
* **connection** (continuation to the global bifurcation): the splitting
  function ``S(K1)`` follows the upper branch of the unstable manifold of the
  saddle ``(-pi, 0)``; ``S = theta - pi < 0`` where it first turns back
  (``omega = 0``) short of ``theta = pi`` and ``S = omega > 0`` where it
  overshoots ``theta = pi``.  ``S = 0`` is the heteroclinic connection.  Its
  root is traced along ``K2`` by natural continuation (secant predictor,
  bracketed Brent corrector).

Both integrate with CVODES through :class:`~workbench.numeric.flow_map.FlowMap`.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from workbench.models.sleigh import pendulum_function
from workbench.numeric.flow_map import FlowMap, IntegratorOptions
from workbench.params import ParameterError, check_int, check_positive

__all__ = [
    "BoundaryOptions",
    "splitting_function",
    "spins_from_origin",
    "eq_4_15_flow",
    "k1_max_by_simulation",
    "k1_max_by_connection",
    "boundary_by_continuation",
    "a_star",
    "pendulum_flow",
]


@dataclass(frozen=True)
class BoundaryOptions:
    """Numerical settings of the two boundary methods.

    Parameters
    ----------
    k1_tol : float
        Absolute tolerance on ``K1_max`` for both bisection and Brent (default 1e-5 1/s).
    manifold_offset : float
        Distance from the saddle along its unstable eigenvector where the
        manifold is started (default 1e-7; the linear approximation errs by
        its square).
    manifold_grid : int
        Output grid points over one manifold integration horizon, used to
        bracket its first crossing before Newton refinement (default 256).
    start_offset : float
        Initial heading ``theta_0`` [rad] of the simulation criterion (default 1e-3).
    sim_periods : float
        Simulated natural periods in the simulation criterion (default 100).
    sim_growth : float
        Extra simulated e-folding times ``2 / K1`` times ``ln(1/theta_0)`` so
        the spiral from near the origin reaches the cycle (default 3).
    sim_reltol : float
        CVODES tolerance for the simulation criterion (default 1e-8).
    bracket_rel : float
        Initial relative half-width of the bracket around a continuation
        prediction (default 0.01; doubled until the sign changes).
    crossing_tol : float
        Tolerance on ``|omega|`` (turn) or ``|theta - pi|`` (pass) at the
        refined first event of the manifold (default 1e-13).
    crossing_max_iter : int
        Newton/bisection steps of that refinement (default 30).
    manifold_restarts : int
        Horizons the manifold is continued from its end point while it still
        lingers near the saddle before the splitting function fails (default 40).
    """

    k1_tol: float = 1e-5
    manifold_offset: float = 1e-7
    manifold_grid: int = 256
    start_offset: float = 1e-3
    sim_periods: float = 100.0
    sim_growth: float = 3.0
    sim_reltol: float = 1e-8
    bracket_rel: float = 0.01
    crossing_tol: float = 1e-13
    crossing_max_iter: int = 30
    manifold_restarts: int = 40

    def __post_init__(self) -> None:
        for name in (
            "k1_tol",
            "manifold_offset",
            "start_offset",
            "sim_periods",
            "sim_growth",
            "sim_reltol",
            "bracket_rel",
            "crossing_tol",
        ):
            check_positive(name, getattr(self, name), what="boundary-method setting")
        for name in ("crossing_max_iter", "manifold_restarts"):
            check_int(name, getattr(self, name), minimum=1, what="boundary-method setting")
        if not isinstance(self.manifold_grid, int) or self.manifold_grid < 16:
            raise ParameterError(
                "manifold_grid",
                f"manifold_grid must be an integer >= 16 (got {self.manifold_grid!r})",
                self.manifold_grid,
            )


@functools.lru_cache(maxsize=None)
def pendulum_flow(reltol: float = 1e-10) -> FlowMap:
    """Flow map of Eq. 4.12 at the given CVODES tolerance (built once per tolerance)."""
    return FlowMap(pendulum_function(), IntegratorOptions(reltol=reltol, abstol=reltol))


def _check_apk(a: float, K1: float, K2: float) -> None:
    check_positive("a", a, what="cubic damping m l^2/(b d) in s, Eq. 4.12")
    check_positive("K1", K1, what="rate gain in 1/s, Eq. 4.12")
    check_positive("K2", K2, what="heading gain in 1/s^2, Eq. 4.12")


def splitting_function(
    a: float, K1: float, K2: float, options: BoundaryOptions | None = None
) -> float:
    """Signed miss of the saddle's unstable manifold at the opposite saddle.

    The upper branch of the unstable manifold of ``(-pi, 0)`` is integrated
    forward (well conditioned: the flow near the cycle is attracting) to its
    first event: ``omega = 0`` short of ``theta = pi`` (it turns back, inside
    the basin of the desired cycle) or ``theta = pi`` with ``omega > 0`` (it
    passes over the saddle: spinning).

    Returns
    -------
    float
        ``theta_turn - pi < 0`` or ``omega_pass > 0``; continuous, zero exactly
        at the heteroclinic connection, smooth on each side (with a kink at the
        root, which :func:`_root_one_sided_secant` exploits).
    """
    options = options or BoundaryOptions()
    _check_apk(a, K1, K2)
    flow = pendulum_flow()
    p = np.array([a, K1, K2])
    lam_u = 0.5 * K1 + math.sqrt(0.25 * K1**2 + K2)  # saddle Jacobian [[0,1],[K2,K1]]
    u = np.array([1.0, lam_u]) / math.hypot(1.0, lam_u)
    x = np.array([-math.pi, 0.0]) + options.manifold_offset * u
    period = 2.0 * math.pi / math.sqrt(K2)
    # escape from the saddle takes ~ln(1/offset)/lam_u, then about half a period
    horizon = math.log(1.0 / options.manifold_offset) / lam_u + period
    steps = options.manifold_grid
    for _ in range(options.manifold_restarts):
        traj = flow.trajectory(x, p, horizon, steps)
        turned = np.nonzero(traj[1:, 1] <= 0.0)[0]
        passed = np.nonzero(traj[1:, 0] >= math.pi)[0]
        k_turn = turned[0] if turned.size else steps
        k_pass = passed[0] if passed.size else steps
        if k_turn < steps or k_pass < steps:
            dt = horizon / steps
            if k_turn <= k_pass:  # omega crosses 0 in (t_k, t_k+1)
                xc, _ = flow.section_crossing(
                    traj[k_turn],
                    p,
                    dt,
                    index=1,
                    tol=options.crossing_tol,
                    max_iter=options.crossing_max_iter,
                )
                if xc[0] < math.pi:
                    return float(xc[0] - math.pi)
            xc, _ = flow.section_crossing(
                traj[k_pass],
                p,
                dt,
                index=0,
                level=math.pi,
                tol=options.crossing_tol,
                max_iter=options.crossing_max_iter,
            )
            return float(xc[1])
        x = traj[-1]  # still near the saddle: continue from the end point
    raise RuntimeError(
        f"splitting function: no event after {options.manifold_restarts} "
        "horizons (BoundaryOptions.manifold_restarts); the manifold stays near "
        "the saddle"
    )


def _root_one_sided_secant(
    fun, lo: float, hi: float, f_lo: float, f_hi: float, xtol: float, max_eval: int = 60
) -> tuple[float, int]:
    """Root of a continuous function that is smooth on each side of its root.

    Secant steps through the two latest points on one side converge
    superlinearly even when the slopes differ across the root (where Brent
    degrades to bisection); a step of ``xtol`` past the estimate then closes
    the bracket.  Falls back to bisection when a step leaves the bracket.

    Returns
    -------
    (root, n_evaluations)
    """
    if not (f_lo < 0.0 < f_hi):
        raise ValueError(f"need f(lo) < 0 < f(hi) (got {f_lo:.3g}, {f_hi:.3g})")
    neg = [(lo, f_lo)]
    pos = [(hi, f_hi)]
    sides: list[bool] = []
    n_eval = 0
    while hi - lo > xtol and n_eval < max_eval:
        cands = []
        for side in (neg, pos):
            if len(side) >= 2:
                (x1, f1), (x2, f2) = side[-2], side[-1]
                if f2 != f1:
                    cands.append((abs(f2), x2 - f2 * (x2 - x1) / (f2 - f1)))
        if cands:
            x_new = min(cands)[1]
        else:
            x_new = lo - f_lo * (hi - lo) / (f_hi - f_lo)
        if not lo < x_new < hi:
            x_new = 0.5 * (lo + hi)
        # step just past the estimate to close the bracket from the other side
        if x_new - lo < 0.5 * xtol:
            x_new = min(lo + xtol * 0.75, 0.5 * (lo + hi))
        elif hi - x_new < 0.5 * xtol:
            x_new = max(hi - xtol * 0.75, 0.5 * (lo + hi))
        f_new = fun(x_new)
        n_eval += 1
        if f_new < 0:
            lo, f_lo = x_new, f_new
            neg.append((x_new, f_new))
        elif f_new > 0:
            hi, f_hi = x_new, f_new
            pos.append((x_new, f_new))
        else:
            return x_new, n_eval
        sides.append(f_new < 0)
        if len(sides) >= 4 and len(set(sides[-4:])) == 1:
            # four steps on one side: the secant is stagnating, bisect once
            mid = 0.5 * (lo + hi)
            f_mid = fun(mid)
            n_eval += 1
            sides.append(f_mid < 0)
            if f_mid < 0:
                lo, f_lo = mid, f_mid
                neg.append((mid, f_mid))
            else:
                hi, f_hi = mid, f_mid
                pos.append((mid, f_mid))
    return 0.5 * (lo + hi), n_eval


def spins_from_origin(
    a: float, K1: float, K2: float, options: BoundaryOptions | None = None
) -> bool:
    """The dissertation's criterion: ``|theta| > pi`` after a long simulation.

    Parameters
    ----------
    a, K1, K2 : float
        Parameters of Eq. 4.12.
    options : BoundaryOptions, optional

    Returns
    -------
    bool
        True when the trajectory from ``(theta_0, 0)`` ends with ``|theta| > pi``.
    """
    options = options or BoundaryOptions()
    _check_apk(a, K1, K2)
    flow = pendulum_flow(options.sim_reltol)
    t_end = options.sim_periods * 2.0 * math.pi / math.sqrt(K2) + options.sim_growth * (
        2.0 / K1
    ) * math.log(1.0 / options.start_offset)
    x_end = np.asarray(
        flow.flow(x0=[options.start_offset, 0.0], p=[a, K1, K2], tau=t_end)["xf"]
    ).ravel()
    return bool(abs(x_end[0]) > math.pi)


def _expand_bracket(pred, lo, hi, k1_guess, grow=2.0, max_expand=40):
    """Find ``lo < hi`` with ``pred(lo)`` False and ``pred(hi)`` True."""
    k = k1_guess
    if pred(k):
        hi = k
        for _ in range(max_expand):
            k /= grow
            if not pred(k):
                return k, hi
        raise RuntimeError(f"no K1 without spinning found down to {k:.3g}")
    lo = k
    hi = None
    for _ in range(max_expand):
        k *= grow
        if pred(k):
            return lo, k
        lo = k
    raise RuntimeError(f"no spinning found up to K1 = {k:.3g}")


def k1_max_by_simulation(
    a: float, K2: float, options: BoundaryOptions | None = None, k1_guess: float | None = None
) -> float:
    """``K1_max(K2; a)`` by bisection on the simulation criterion (§4.1.3).

    Returns
    -------
    float
        Midpoint of the final bracket, width below ``options.k1_tol``.
    """
    options = options or BoundaryOptions()
    pred = functools.partial(_spins_k1, a=a, K2=K2, options=options)
    lo, hi = _expand_bracket(pred, 0.0, np.inf, k1_guess or a * math.sqrt(K2))
    while hi - lo > options.k1_tol:
        mid = 0.5 * (lo + hi)
        if pred(mid):
            hi = mid
        else:
            lo = mid
    return 0.5 * (lo + hi)


def _spins_k1(K1, a, K2, options):
    return spins_from_origin(a, K1, K2, options)


def k1_max_by_connection(
    a: float, K2: float, options: BoundaryOptions | None = None, k1_guess: float | None = None
) -> float:
    """``K1_max(K2; a)`` as the root of the splitting function (Brent)."""
    options = options or BoundaryOptions()
    split = functools.partial(_split_k1, a=a, K2=K2, options=options)
    lo, hi, f_lo, f_hi = _bracket_around(
        split, k1_guess or a * math.sqrt(K2), options.bracket_rel if k1_guess else 0.3
    )
    root, _ = _root_one_sided_secant(split, lo, hi, f_lo, f_hi, options.k1_tol)
    return float(root)


def _bracket_around(fun, guess, rel, max_expand=30):
    """A sign-change bracket of ``fun`` grown geometrically around ``guess``."""
    lo, hi = guess * (1.0 - rel), guess * (1.0 + rel)
    f_lo, f_hi = fun(lo), fun(hi)
    for _ in range(max_expand):
        if f_lo <= 0.0 <= f_hi:
            return lo, hi, f_lo, f_hi
        rel *= 2.0
        if f_lo > 0:
            lo, f_lo = max(guess * (1.0 - rel), 0.5 * lo), None
            f_lo = fun(lo)
        else:
            hi = guess * (1.0 + rel)
            f_hi = fun(hi)
    raise RuntimeError(f"no sign change of the splitting function near K1 = {guess:.6g}")


def _linearised_split(a: float, K1: float, K2: float, options: BoundaryOptions) -> float:
    """The splitting function made linear at its root.

    The manifold enters the saddle's neighbourhood a distance ``delta`` (linear in
    the parameter) from the stable manifold and leaves it where ``xi_u ~ xi_s``, so
    the measured miss scales like ``|delta|^nu`` with ``nu = |lam_s| / (lam_u +
    |lam_s|)`` (about 1/2): a square-root root that the secant resolves slowly.
    ``sign(S) |S|^(1/nu)`` is linear in ``delta``.
    """
    disc = math.sqrt(0.25 * K1**2 + K2)
    lam_u, lam_s = 0.5 * K1 + disc, 0.5 * K1 - disc
    nu = -lam_s / (lam_u - lam_s)
    S = splitting_function(a, K1, K2, options)
    return math.copysign(abs(S) ** (1.0 / nu), S)


def _split_k1(K1, a, K2, options):
    return _linearised_split(a, K1, K2, options)


def boundary_by_continuation(
    a: float, K2_values, options: BoundaryOptions | None = None
) -> np.ndarray:
    """Trace ``K1_max(K2; a)`` along ``K2_values`` by natural continuation.

    The secant through the last two boundary points predicts the next one and
    seeds the bracketed Brent corrector on the splitting function.

    Returns
    -------
    numpy.ndarray
        ``K1_max`` for each ``K2`` in the given order.
    """
    options = options or BoundaryOptions()
    K2_values = [float(k) for k in K2_values]
    out: list[float] = []
    for i, K2 in enumerate(K2_values):
        if i == 0:
            guess = None
        elif i == 1:
            guess = out[0] * math.sqrt(K2 / K2_values[0])
        else:
            s = (out[-1] - out[-2]) / (K2_values[i - 1] - K2_values[i - 2])
            guess = out[-1] + s * (K2 - K2_values[i - 1])
            if not guess > 0:
                guess = out[-1]
        out.append(k1_max_by_connection(a, K2, options, k1_guess=guess))
    return np.array(out)


def a_star(
    K2: float = 1.0,
    options: BoundaryOptions | None = None,
    bracket: tuple[float, float] | None = None,
) -> float:
    """The global bifurcation ``a*`` of Eq. 4.15 (``K1 = a``), §4.1.3.

    Returns
    -------
    float
        The ``a`` at which the cycle of Eqs. 4.14–4.15 meets the saddles.
    """
    options = options or BoundaryOptions()
    check_positive("K2", K2, what="heading gain in 1/s^2, Eq. 4.15")
    f = functools.partial(_split_a, K2=K2, options=options)
    lo, hi = bracket or (0.05 * math.sqrt(K2), 20.0 * math.sqrt(K2))
    root, _ = _root_one_sided_secant(f, lo, hi, f(lo), f(hi), options.k1_tol)
    return float(root)


def _split_a(a, K2, options):
    return _linearised_split(a, a, K2, options)


@functools.lru_cache(maxsize=None)
def eq_4_15_flow(reltol: float = 1e-10) -> FlowMap:
    """Flow of Eqs. 4.14–4.15 (``K1 = a``) with ``p = (a, K2)``, for continuation in ``a``."""
    import casadi as ca

    x = ca.SX.sym("x", 2)
    p = ca.SX.sym("p", 2)
    xdot = pendulum_function()(x=x, p=ca.vertcat(p[0], p[0], p[1]))["xdot"]
    f = ca.Function("sleigh_pendulum_eq_4_15", [x, p], [xdot], ["x", "p"], ["xdot"])
    return FlowMap(f, IntegratorOptions(reltol=reltol, abstol=reltol))
