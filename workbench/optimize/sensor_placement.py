"""E-optimal sensor selection: SDP relaxation, rounding, swap search, brute force.

Choose ``k`` of ``N`` candidate sensors to maximise the smallest eigenvalue
of the summed information matrix ``M(S) = M₀ + Σ_{i∈S} M_i`` (E-optimal
design).  Each ``M_i`` (n × n, symmetric PSD) is the information one sensor
contributes along a reference path — for the lateral line, the exact
gramian of that port's pressure difference (see
:meth:`workbench.observability.GramianEvaluator.exact_per_output`).

1. :func:`e_optimal_relaxation` — the convex relaxation (Joshi & Boyd 2009)
   ``max t  s.t.  M₀ + Σ w_i M_i ⪰ t I,  0 ≤ w ≤ 1,  Σ w = k`` in cvxpy.
   Its optimum is an upper bound on every k-subset's λ_min.
2. :func:`round_top_k` — keep the k largest weights.
3. :func:`swap_search` — best-improvement exchange (one in, one out) until
   no swap improves λ_min; every neighbour set is scored in one batched
   ``eigvalsh``.
4. :func:`brute_force` — all ``C(N, k)`` subsets in batched chunks (16
   candidates, k = 4: 1820 subsets), the certificate for small N.

:func:`place_sensors` runs all four and reports the optimality gaps.

Conditioning: the LMI is solved in congruent form ``T A(w) T − τ s T² ⪰ 0``
with ``T = P^{-1/2}`` (P the uniform feasible point ``w = k/N``) and ``s`` the
λ_min of P (a lower bound of the optimum; ``max_i tr(M_i)/n`` when that is
zero), so the solver sees O(1) data in every direction whatever the physical
units and anisotropy.  The solver's answer is never trusted as a bound: the
reported bound is the dual bound of its dual matrix recomputed with numpy,
checked against λ_min at its weights (the duality gap); a failed or
inaccurate solver is followed by the fallbacks (SCS), and all attempts are
reported.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import cvxpy as cp
import numpy as np

from workbench.params import ParameterError
from workbench.results import Result, data_field

__all__ = [
    "RelaxationResult",
    "SensorPlacementResult",
    "SolverAttempt",
    "brute_force",
    "dual_bound",
    "e_optimal_relaxation",
    "lambda_min_of_subsets",
    "place_sensors",
    "round_top_k",
    "swap_search",
    "DEFAULT_BRUTE_FORCE_LIMIT",
    "DEFAULT_SDP_SOLVER",
    "DEFAULT_FALLBACK_SOLVERS",
    "DEFAULT_GAP_RTOL",
]

#: Largest number of subsets :func:`place_sensors` enumerates by brute force.
DEFAULT_BRUTE_FORCE_LIMIT = 200_000
#: Subsets scored per batched eigvalsh call in :func:`brute_force`.
DEFAULT_CHUNK = 20_000
#: cvxpy solver for the SDP (interior point; SCS is the fallback option).
DEFAULT_SDP_SOLVER = "CLARABEL"
#: A swap must improve λ_min by this relative amount to be taken.
DEFAULT_SWAP_RTOL = 1e-12
#: Largest solver round-off outside [0, 1] accepted in the relaxed weights.
WEIGHT_TOL = 1e-6
#: Symmetry / PSD tolerance (relative to the largest eigenvalue) for inputs.
INPUT_RTOL = 1e-9


def _check_information(M, base=None) -> tuple[np.ndarray, np.ndarray]:
    M = np.asarray(M, dtype=float)
    if M.ndim != 3 or M.shape[1] != M.shape[2] or M.shape[0] < 1:
        raise ParameterError(
            "M",
            f"M must have shape (N, n, n), one information matrix per "
            f"candidate sensor (got shape {M.shape})",
            M.shape,
        )
    if not np.all(np.isfinite(M)):
        raise ParameterError("M", "M must be finite (got non-finite entries)")
    scale = max(np.max(np.abs(M)), np.finfo(float).tiny)
    asym = np.max(np.abs(M - np.swapaxes(M, 1, 2)))
    if asym > INPUT_RTOL * scale:
        raise ParameterError(
            "M", f"M must be symmetric (got max |M - Mᵀ| = {asym:.3g}, {asym / scale:.3g} relative)"
        )
    lam = np.linalg.eigvalsh(0.5 * (M + np.swapaxes(M, 1, 2)))
    if np.min(lam) < -INPUT_RTOL * scale:
        i = int(np.argmin(lam.min(axis=1)))
        raise ParameterError(
            "M",
            f"M must be positive semi-definite (got eigenvalue "
            f"{np.min(lam):.3g} for candidate {i})",
        )
    n = M.shape[1]
    if base is None:
        B = np.zeros((n, n))
    else:
        B = np.asarray(base, dtype=float)
        if B.shape != (n, n) or not np.all(np.isfinite(B)):
            raise ParameterError(
                "base", f"base must be a finite {n}×{n} matrix (got shape {B.shape})", B.shape
            )
        if np.min(np.linalg.eigvalsh(0.5 * (B + B.T))) < -INPUT_RTOL * max(
            scale, np.max(np.abs(B))
        ):
            raise ParameterError("base", "base must be positive semi-definite")
    return 0.5 * (M + np.swapaxes(M, 1, 2)), 0.5 * (B + B.T)


def _check_k(k, N: int) -> int:
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not (1 <= k <= N):
        raise ParameterError(
            "k",
            f"k must be an integer in [1, {N}] (got {k!r}); k is the "
            f"number of sensors chosen from N = {N} candidates",
            k,
        )
    return int(k)


def data_scale(M: np.ndarray, k: int, B: np.ndarray) -> float:
    """Normaliser of the SDP data (see the module docstring)."""
    N, n, _ = M.shape
    uniform = float(np.linalg.eigvalsh(B + (k / N) * M.sum(axis=0))[0])
    trace = float(np.max(np.trace(M, axis1=1, axis2=2))) / n
    if uniform > 1e-9 * trace:
        return uniform
    return max(trace, np.finfo(float).tiny)


#: Relative tolerance of the check "brute force ≤ SDP bound" (solver accuracy).
BOUND_RTOL = 1e-6


def lambda_min_of_subsets(M, subsets, base=None) -> np.ndarray:
    """λ_min of ``base + Σ_{i∈S} M_i`` for every row S of ``subsets`` (batched).

    Parameters
    ----------
    M : array_like, shape (N, n, n)
    subsets : array_like of int, shape (C, k)
    base : array_like, shape (n, n), optional

    Returns
    -------
    numpy.ndarray, shape (C,)
    """
    M = np.asarray(M, dtype=float)
    idx = np.asarray(subsets, dtype=int)
    A = M[idx].sum(axis=1)
    if base is not None:
        A = A + np.asarray(base, dtype=float)
    return np.linalg.eigvalsh(A)[:, 0]


@dataclass(frozen=True)
class SolverAttempt(Result):
    """One cvxpy solve of the relaxation: solver, cvxpy status, outcome message."""

    solver: str


@dataclass(frozen=True)
class RelaxationResult(Result):
    """Solution of the E-optimal SDP relaxation.

    Attributes
    ----------
    weights : numpy.ndarray, shape (N,)
        Relaxed selection ``w ∈ [0, 1]^N`` with ``Σ w = k``.
    value : float
        Certified upper bound on the λ_min of every k-subset (and on the
        relaxation's optimum): the dual bound ``tr(Z B) + (sum of the k largest
        tr(Z M_i))`` of the solver's dual matrix Z (``Z ⪰ 0``, ``tr Z = 1``),
        recomputed with numpy, so it holds whatever the solver's accuracy.
    certificate : float
        λ_min of ``base + Σ w_i M_i`` recomputed with numpy from the weights
        (a lower bound of the relaxation's optimum: ``w`` is feasible).
    solver_value : float
        The solver's own optimum ``t`` in the original units.
    duality_gap : float
        ``(value − certificate) / |value|``.
    status : str
        cvxpy status of the accepted (or last) solve.
    success : bool
        A solver reached ``optimal`` / ``optimal_inaccurate`` and the duality gap
        is ≤ ``gap_rtol``.
    solver : str
        The solver whose solution is reported.
    attempts : tuple of SolverAttempt
        Every solver tried, in order (primary, then fallbacks).
    message : str
    """

    weights: np.ndarray
    value: float
    certificate: float
    solver: str
    solver_value: float = math.nan
    duality_gap: float = math.nan
    attempts: tuple = ()


#: Solvers tried, in order, after the requested one fails (SCS: first-order, robust).
DEFAULT_FALLBACK_SOLVERS = ("SCS",)
#: Solver options: SCS's default accuracy (1e-4) is too loose for a bound certificate.
SOLVER_OPTIONS = {"SCS": {"eps_abs": 1e-9, "eps_rel": 1e-9, "max_iters": 200_000}}
#: Largest relative duality gap (dual bound vs λ_min at the weights) of a successful solve.
DEFAULT_GAP_RTOL = 1e-6
#: Eigenvalue floor of the preconditioner, relative to its largest eigenvalue (keeps
#: ``P^{-1/2}`` finite when the uniform point is singular; double precision resolves no less).
PRECONDITIONER_FLOOR = 1e-15


def _preconditioner(M: np.ndarray, k: int, B: np.ndarray) -> np.ndarray:
    """``T = P^{-1/2}`` with ``P`` the uniform point ``B + (k/N) Σ M_i`` (eigenvalues floored).

    The LMI ``A(w) − t I ⪰ 0`` is solved as the congruent ``T A(w) T − t T² ⪰ 0``
    (same feasible set, T invertible), whose data are O(1) in every direction
    even when the information matrices' eigenvalues span many decades
    (6e6 to 6e15 for the lateral-line ports).
    """
    N = M.shape[0]
    P = B + (k / N) * M.sum(axis=0)
    lam, V = np.linalg.eigh(0.5 * (P + P.T))
    lam = np.maximum(lam, PRECONDITIONER_FLOOR * max(float(lam[-1]), np.finfo(float).tiny))
    return (V / np.sqrt(lam)) @ V.T


def dual_bound(M: np.ndarray, k: int, B: np.ndarray, Z: np.ndarray) -> float:
    """Upper bound ``tr(Z B) + Σ_{top k} tr(Z M_i)`` from any ``Z ⪰ 0`` with ``tr Z = 1``.

    For every feasible w, ``λ_min(A(w)) ≤ tr(Z A(w)) = tr(Z B) + Σ w_i tr(Z M_i)``,
    and the right side is at most the sum of the k largest ``tr(Z M_i)`` over
    ``0 ≤ w ≤ 1, Σ w = k``.  Z is projected onto the PSD cone and normalised first.
    """
    lam, V = np.linalg.eigh(0.5 * (Z + Z.T))
    lam = np.maximum(lam, 0.0)
    if not lam.sum() > 0.0:
        return math.inf
    Z = (V * (lam / lam.sum())) @ V.T
    scores = np.einsum("ab,iab->i", Z, M)
    return float(np.sum(Z * B) + np.sort(scores)[::-1][:k].sum())


def _solve_once(M, k, B, T, s, solver):
    N, n, _ = M.shape
    w = cp.Variable(N)
    tau = cp.Variable()
    TMT = np.einsum("ab,ibc,cd->iad", T, M, T)
    A = T @ B @ T + sum(w[i] * TMT[i] for i in range(N))
    TT = s * (T @ T)
    lmi = 0.5 * (A + A.T) - tau * 0.5 * (TT + TT.T) >> 0
    problem = cp.Problem(cp.Maximize(tau), [lmi, w >= 0, w <= 1, cp.sum(w) == k])
    try:
        problem.solve(solver=solver, **SOLVER_OPTIONS.get(solver, {}))
    except cp.error.SolverError as err:
        return None, SolverAttempt(
            solver, status="solver_error", success=False, message=f"{solver} failed: {err}"
        )
    status = problem.status
    if w.value is None or tau.value is None or lmi.dual_value is None:
        return None, SolverAttempt(
            solver, status=status, success=False, message=f"{solver}: no solution (status {status})"
        )
    if status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
        return None, SolverAttempt(
            solver, status=status, success=False, message=f"{solver}: status {status}"
        )
    Z = T @ np.asarray(lmi.dual_value, dtype=float) @ T  # dual of A(w) - t I >= 0
    return (np.asarray(w.value, dtype=float), float(tau.value) * s, Z, status), None


def e_optimal_relaxation(
    M,
    k: int,
    *,
    base=None,
    solver: str = DEFAULT_SDP_SOLVER,
    fallback_solvers=DEFAULT_FALLBACK_SOLVERS,
    gap_rtol: float = DEFAULT_GAP_RTOL,
) -> RelaxationResult:
    """Solve ``max λ_min(base + Σ w_i M_i)`` over ``0 ≤ w ≤ 1, Σ w = k`` (cvxpy SDP).

    The LMI is preconditioned by congruence with ``T = P^{-1/2}`` (P the uniform
    point) and ``t = s τ`` with ``s`` = :func:`data_scale`, so the solver sees
    O(1) data whatever the scale and anisotropy of the matrices.  ``solver`` is
    tried first, then ``fallback_solvers`` in order until one gives weights in
    [0, 1] and a relative duality gap ≤ ``gap_rtol``; every attempt is recorded.
    The reported ``value`` is the numpy-recomputed dual bound (see
    :class:`RelaxationResult`), a valid upper bound even for an inaccurate solve.

    Examples
    --------
    >>> import numpy as np
    >>> M = np.array([np.diag([1.0, 0.0]), np.diag([0.0, 2.0]), np.diag([0.1, 0.1])])
    >>> r = e_optimal_relaxation(M, 2)      # w = (1, 1/2, 1/2); best 2-subset {0, 1} has 1.0
    >>> r.success, round(r.value, 4)
    (True, 1.05)
    """
    M, B = _check_information(M, base)
    N, n, _ = M.shape
    k = _check_k(k, N)
    installed = cp.installed_solvers()
    order = [solver] + [f for f in fallback_solvers if f != solver]
    for name in order:
        if name not in installed:
            label = "solver" if name == solver else "fallback_solvers"
            raise ParameterError(
                label,
                f"{label} must be one of the installed cvxpy solvers {installed} (got {name!r})",
                name,
            )
    if not (0.0 < gap_rtol < 1.0):
        raise ParameterError(
            "gap_rtol",
            f"gap_rtol must be in (0, 1) (got {gap_rtol!r}); it is "
            "the largest accepted relative duality gap",
            gap_rtol,
        )
    s = data_scale(M, k, B)
    T = _preconditioner(M, k, B)
    attempts, last = [], None
    for name in order:
        sol, failure = _solve_once(M, k, B, T, s, name)
        if failure is not None:
            attempts.append(failure)
            continue
        raw, t_value, Z, status = sol
        out_of_box = float(max(np.max(-raw), np.max(raw - 1.0), 0.0))
        if out_of_box > WEIGHT_TOL:
            attempts.append(
                SolverAttempt(
                    name,
                    status=status,
                    success=False,
                    message=f"{name}: weights leave [0, 1] by "
                    f"{out_of_box:.3g} (> {WEIGHT_TOL:g}): rejected",
                )
            )
            continue
        weights = np.clip(raw, 0.0, 1.0)  # only solver round-off (<= WEIGHT_TOL) is removed
        certificate = float(np.linalg.eigvalsh(B + np.tensordot(weights, M, axes=1))[0])
        bound = dual_bound(M, k, B, Z)
        gap = (bound - certificate) / max(abs(bound), np.finfo(float).tiny)
        ok = bool(np.isfinite(bound) and gap <= gap_rtol)
        msg = (
            f"{name} {status}: dual bound {bound:.9g}, λ_min at the weights {certificate:.9g}, "
            f"relative gap {gap:.2e} ({'<=' if ok else '>'} gap_rtol {gap_rtol:g})"
        )
        attempts.append(SolverAttempt(name, status=status, success=ok, message=msg))
        last = RelaxationResult(
            weights,
            bound,
            certificate,
            name,
            t_value,
            gap,
            tuple(attempts),
            success=ok,
            status=status,
            message=msg,
        )
        if ok:
            return last
    if last is not None:  # a solution with too large a gap: reported, marked failed
        return RelaxationResult(
            last.weights,
            last.value,
            last.certificate,
            last.solver,
            last.solver_value,
            last.duality_gap,
            tuple(attempts),
            success=False,
            status=last.status,
            message="; ".join(a.message for a in attempts),
        )
    return RelaxationResult(
        np.full(N, np.nan),
        np.nan,
        np.nan,
        attempts[-1].solver,
        attempts=tuple(attempts),
        success=False,
        status=attempts[-1].status,
        message="SDP relaxation failed: " + "; ".join(a.message for a in attempts),
    )


def round_top_k(weights, k: int) -> tuple[int, ...]:
    """Indices of the k largest weights (ties broken by index), sorted."""
    weights = np.asarray(weights, dtype=float)
    k = _check_k(k, weights.size)
    if not np.all(np.isfinite(weights)):
        raise ParameterError("weights", "weights must be finite to round them")
    order = np.lexsort((np.arange(weights.size), -weights))
    return tuple(sorted(int(i) for i in order[:k]))


def swap_search(
    M, start, *, base=None, max_swaps: int = 1000, rtol: float = DEFAULT_SWAP_RTOL
) -> tuple[tuple[int, ...], float, int]:
    """Best-improvement one-in/one-out exchange from ``start``.

    Returns
    -------
    subset : tuple of int
        A swap-local optimum (no single exchange improves λ_min by more than
        ``rtol`` relative).
    value : float
        Its λ_min.
    n_swaps : int
        Exchanges made.
    """
    M, B = _check_information(M, base)
    N = M.shape[0]
    S = sorted(set(int(i) for i in start))
    if len(S) != len(start) or not all(0 <= i < N for i in S):
        raise ParameterError(
            "start", f"start must be distinct indices in [0, {N}) (got {list(start)})", start
        )
    current = float(lambda_min_of_subsets(M, [S], B)[0])
    n_swaps = 0
    while n_swaps < max_swaps:
        outside = [j for j in range(N) if j not in S]
        if not outside:
            break
        moves = [(a, j) for a in range(len(S)) for j in outside]
        cand = np.array([S[:a] + S[a + 1 :] + [j] for a, j in moves])
        vals = lambda_min_of_subsets(M, cand, B)
        best = int(np.argmax(vals))
        if vals[best] <= current + rtol * max(abs(current), np.finfo(float).tiny):
            break
        S = sorted(cand[best].tolist())
        current = float(vals[best])
        n_swaps += 1
    return tuple(S), current, n_swaps


def brute_force(
    M,
    k: int,
    *,
    base=None,
    chunk: int = DEFAULT_CHUNK,
    max_subsets: int = DEFAULT_BRUTE_FORCE_LIMIT,
) -> tuple[tuple[int, ...], float, int]:
    """Best k-subset by enumeration of all ``C(N, k)`` subsets.

    Returns
    -------
    subset, value, n_subsets
    """
    M, B = _check_information(M, base)
    N = M.shape[0]
    k = _check_k(k, N)
    total = math.comb(N, k)
    if total > max_subsets:
        raise ParameterError(
            "max_subsets",
            f"brute force over C({N}, {k}) = {total} subsets "
            f"exceeds max_subsets = {max_subsets}; raise it or "
            "rely on the SDP bound",
            total,
        )
    best_val, best_set = -np.inf, None
    combos = itertools.combinations(range(N), k)
    while True:
        block = np.array(list(itertools.islice(combos, chunk)), dtype=int)
        if block.size == 0:
            break
        vals = lambda_min_of_subsets(M, block, B)
        i = int(np.argmax(vals))
        if vals[i] > best_val:
            best_val, best_set = float(vals[i]), tuple(int(v) for v in block[i])
    return best_set, best_val, total


@dataclass(frozen=True)
class SensorPlacementResult(Result):
    """All stages of the E-optimal selection, with gaps.

    ``gap_to_bound = (relaxed − swapped) / |relaxed|`` is a certified bound
    on the suboptimality of the chosen set (when the relaxation is tight it
    can be negative at the round-off level of ``eigvalsh``, ~1e-10 relative
    for condition numbers ~1e9); ``gap_to_bruteforce`` is the true gap when
    brute force ran.
    """

    k: int
    n_candidates: int
    relaxation: RelaxationResult = data_field()
    rounded: tuple[int, ...]
    lambda_min_rounded: float
    swapped: tuple[int, ...]
    lambda_min_swapped: float
    n_swaps: int
    bruteforce: tuple[int, ...] | None
    lambda_min_bruteforce: float
    n_subsets: int

    derived = (
        "lambda_min_relaxed",
        "relaxed_weights",
        "sdp_status",
        "sdp_solver",
        "sdp_duality_gap",
        "sdp_attempts",
        "chosen_sensors",
        "gap_to_bound",
        "gap_to_bruteforce",
    )

    @property
    def chosen(self) -> tuple[int, ...]:
        """The selected sensors: brute-force optimum if enumerated, else swap result."""
        return self.bruteforce if self.bruteforce is not None else self.swapped

    @property
    def lambda_min_relaxed(self) -> float:
        return self.relaxation.value

    @property
    def gap_to_bound(self) -> float:
        r = self.relaxation.value
        return (r - self.lambda_min_swapped) / abs(r) if r else np.nan

    @property
    def gap_to_bruteforce(self) -> float:
        b = self.lambda_min_bruteforce
        return (b - self.lambda_min_swapped) / abs(b) if np.isfinite(b) and b else np.nan

    @property
    def relaxed_weights(self) -> np.ndarray:
        """The relaxation's weights ``w``."""
        return self.relaxation.weights

    @property
    def sdp_status(self) -> str:
        """cvxpy status of the relaxation's accepted (or last) solve."""
        return self.relaxation.status

    @property
    def sdp_solver(self) -> str:
        """The solver whose relaxation is reported."""
        return self.relaxation.solver

    @property
    def sdp_duality_gap(self) -> float:
        """The relaxation's certified relative duality gap."""
        return self.relaxation.duality_gap

    @property
    def sdp_attempts(self) -> tuple[SolverAttempt, ...]:
        """Every cvxpy solve of the relaxation, in order."""
        return self.relaxation.attempts

    @property
    def chosen_sensors(self) -> tuple[int, ...]:
        """Same as :attr:`chosen` (its JSON name)."""
        return self.chosen


def place_sensors(
    M,
    k: int,
    *,
    base=None,
    solver: str = DEFAULT_SDP_SOLVER,
    fallback_solvers=DEFAULT_FALLBACK_SOLVERS,
    gap_rtol: float = DEFAULT_GAP_RTOL,
    brute_force_limit: int = DEFAULT_BRUTE_FORCE_LIMIT,
    max_swaps: int = 1000,
) -> SensorPlacementResult:
    """Relax, round, swap and (when ``C(N, k) ≤ brute_force_limit``) enumerate.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> V = rng.normal(size=(8, 3))
    >>> r = place_sensors(np.einsum("ia,ib->iab", V, V), 3)
    >>> r.success, r.lambda_min_swapped <= r.lambda_min_bruteforce <= r.lambda_min_relaxed + 1e-7
    (True, True)
    """
    M, B = _check_information(M, base)
    N = M.shape[0]
    k = _check_k(k, N)
    relax = e_optimal_relaxation(
        M, k, base=B, solver=solver, fallback_solvers=fallback_solvers, gap_rtol=gap_rtol
    )
    if relax.success:
        rounded = round_top_k(relax.weights, k)
    else:  # still give a feasible set: the k individually most informative sensors
        rounded = round_top_k(np.linalg.eigvalsh(M)[:, -1], k)
    lam_rounded = float(lambda_min_of_subsets(M, [rounded], B)[0])
    swapped, lam_swapped, n_swaps = swap_search(M, rounded, base=B, max_swaps=max_swaps)
    total = math.comb(N, k)
    if total <= brute_force_limit:
        bf, lam_bf, n_sub = brute_force(M, k, base=B, max_subsets=brute_force_limit)
    else:
        bf, lam_bf, n_sub = None, np.nan, 0
    bound_tol = BOUND_RTOL * max(abs(relax.value), data_scale(M, k, B)) if relax.success else 0.0
    bound_ok = not relax.success or not np.isfinite(lam_bf) or lam_bf <= relax.value + bound_tol
    success = relax.success and bound_ok
    msg = relax.message
    if not bound_ok:
        msg += f"; brute force {lam_bf:.6g} exceeds the SDP bound: solver inaccurate"
    return SensorPlacementResult(
        k,
        N,
        relax,
        rounded,
        lam_rounded,
        swapped,
        lam_swapped,
        n_swaps,
        bf,
        float(lam_bf),
        n_sub,
        success=success,
        status="certified" if success else "not-certified",
        message=msg,
    )
