"""A seeded fuzz of the QP backends on step problems (3.10), with an independent oracle.

Shared by the test suite (``tests/test_fuzz.py``, a few hundred problems) and the benchmark
suite (``benchmarks/test_fuzz.py``, ≥ 10 000 problems in full mode).

Problems are built as the loop builds them: A = J(θ, a) of the iiwa (:mod:`forceqp.robot`) at
a random θ, the escape-velocity box at θ (:mod:`forceqp.control.bounds`), P = 2I, q = 0
(:func:`forceqp.control.problem.step_problem`), except in the ``dense`` family. Families (:data:`FAMILIES`):

- ``inactive`` — b = A ω₀ with ω₀ well inside the box (feasible, bounds inactive);
- ``active`` — ω₀ on one to three bounds and large (feasible, bounds active at the optimum);
- ``infeasible`` — b = A ω₀ with ω₀ far outside the box, kept only when an LP finds the set
  {A x = b, lb ≤ x ≤ ub} empty;
- ``near_singular`` — θ₂, θ₄, θ₆ (some of them) within 10⁻¹⁴…10⁻³ of 0, where J loses rank
  (stretched arm, aligned wrist); b = A ω₀, ω₀ in the box (feasible);
- ``degenerate_box`` — lb = ub on one to three joints, and bounds within 10⁻⁶…10⁻³ of 0 on
  others; b = A ω₀ with ω₀ in that box (feasible);
- ``scaled_b`` — b = s·A ω₀, ω₀ in the box, s = 10^U(−8, 2): tiny references (feasible) and
  large ones (feasible or not: the oracle decides);
- ``dense`` — a problem of the inactive, active, infeasible or degenerate_box family with a
  dense symmetric positive definite P (:func:`random_spd`: condition 10^U(0, 6), scale
  10^U(−2, 1), like an arm's mass matrix or the relaxed block diag(M, 2ρI) without its
  structure) and a linear term q (zero, or Gaussian with scale 10^U(−3, 1)); its feasibility
  is the base family's (P and q do not change the feasible set). Drawn from its own stream
  (seed, 20) so that the other families' problems do not depend on it;
- ``bad_input`` — problems that break the step-problem contract (:mod:`.solvers.check`):
  A = None with b given, a 1-D A, a column-vector b, lb > ub by a gap of 10^U(−10, −4),
  NaN in A, a non-positive or non-symmetric P, inequality rows G, h. Every backend must answer
  these with status ``error`` (never ``optimal``, never an exception).

The oracle (:func:`oracle`) calls no forceqp solver: r* = min over the box of ‖A x − b‖∞
from an LP (scipy HiGHS, variables (x, t): min t s.t. −t ≤ A x − b ≤ t, lb ≤ x ≤ ub), and
when r* ≤ :data:`FEASIBLE_TOL` the optimum x* from DAQP called directly (``daqp.solve``),
accepted when its primal-dual triple passes a plain-numpy KKT check (:func:`kkt_violation`)
at :data:`ORACLE_KKT_TOL`, else from Clarabel called directly under the same test (daqp and
clarabel are imported by the oracle's functions, when an oracle is asked for).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from fractions import Fraction
from typing import Any, Callable, Iterable, Sequence

import numpy as np
import qpsolvers

from ..control.problem import step_problem
from .problems import is_feasible, random_box, random_configuration, random_jacobian
from .. import solvers

FAMILIES: tuple[str, ...] = ("inactive", "active", "infeasible", "near_singular", "degenerate_box",
                             "scaled_b", "dense", "bad_input")

#: r* (min over the box of ‖A x − b‖∞) at or below which the oracle calls a problem feasible
#: (the reference's feasibility tolerance).
FEASIBLE_TOL = 1e-9
#: Distance ‖x − x*‖∞ from the oracle optimum above which an ``optimal`` answer is wrong.
WRONG_TOL = 1e-6

BAD_KINDS: tuple[str, ...] = ("A_none", "A_1d", "b_column", "lb_gt_ub", "A_nan", "P_nonpositive",
                              "P_offdiagonal", "G_rows")


@dataclass
class FuzzCase:
    """One generated step problem.

    Attributes:
        family: one of :data:`FAMILIES`.
        index: position in the generated list (stable for a seed).
        problem: the ``qpsolvers.Problem`` handed to every backend (never modified).
        feasible: True/False when known by construction (or LP certificate), None when the
            oracle decides (scaled_b); None for bad input.
        bad: the bad-input kind (one of :data:`BAD_KINDS`), or None.
    """

    family: str
    index: int
    problem: qpsolvers.Problem
    feasible: bool | None
    bad: str | None = None


def _rows(rng: np.random.Generator) -> int:
    return 3 if rng.random() < 0.5 else 6


def _feasible(rng: np.random.Generator, theta: np.ndarray, rows: int, lb: np.ndarray, ub: np.ndarray,
              shrink: float = 1.0) -> qpsolvers.Problem:
    J = random_jacobian(rng, theta, rows)
    w0 = rng.uniform(lb, ub) * shrink
    return step_problem(J, J @ w0, lb, ub)


def _inactive(rng):
    theta = random_configuration(rng)
    lb, ub = random_box(rng, theta)
    return _feasible(rng, theta, _rows(rng), lb, ub, shrink=rng.uniform(0.05, 0.5)), True


def _active(rng):
    theta = random_configuration(rng)
    lb, ub = random_box(rng, theta)
    J = random_jacobian(rng, theta, _rows(rng))
    w0 = rng.uniform(lb, ub)
    k = int(rng.integers(1, 4))
    idx = rng.choice(7, size=k, replace=False)
    w0[idx] = np.where(rng.random(k) < 0.5, lb[idx], ub[idx])
    return step_problem(J, J @ w0, lb, ub), True


def _infeasible(rng):
    while True:
        theta = random_configuration(rng)
        lb, ub = random_box(rng, theta)
        J = random_jacobian(rng, theta, _rows(rng))
        w0 = rng.uniform(-1, 1, 7) * rng.uniform(3.0, 10.0)
        pr = step_problem(J, J @ w0, lb, ub)
        if not is_feasible(pr):
            return pr, False


def _near_singular(rng):
    theta = random_configuration(rng, margin=0.3)
    joints = [j for j in (1, 3, 5) if rng.random() < 0.6] or [3]
    for j in joints:
        theta[j] = rng.choice((-1.0, 1.0)) * 10.0 ** rng.uniform(-14, -3)
    lb, ub = random_box(rng, theta)
    return _feasible(rng, theta, _rows(rng), lb, ub, shrink=rng.uniform(0.1, 1.0)), True


def _degenerate_box(rng):
    theta = random_configuration(rng)
    lb, ub = random_box(rng, theta)
    lb, ub = lb.copy(), ub.copy()
    order = rng.permutation(7)
    k = int(rng.integers(1, 4))
    w0 = rng.uniform(lb, ub)
    fixed = order[:k]
    lb[fixed] = ub[fixed] = w0[fixed]
    for j in order[k:k + int(rng.integers(1, 4))]:
        tiny = 10.0 ** rng.uniform(-6, -3)
        if rng.random() < 0.5:
            ub[j] = min(ub[j], tiny)
            lb[j] = min(lb[j], ub[j])
        else:
            lb[j] = max(lb[j], -tiny)
            ub[j] = max(ub[j], lb[j])
        w0[j] = rng.uniform(lb[j], ub[j])
    J = random_jacobian(rng, theta, _rows(rng))
    return step_problem(J, J @ w0, lb, ub), True


def _scaled_b(rng):
    theta = random_configuration(rng)
    lb, ub = random_box(rng, theta)
    J = random_jacobian(rng, theta, _rows(rng))
    s = 10.0 ** rng.uniform(-8, 2)
    w0 = rng.uniform(lb, ub)
    return step_problem(J, s * (J @ w0), lb, ub), (True if s <= 1.0 else None)


def bad_problem(rng: np.random.Generator, kind: str) -> qpsolvers.Problem:
    """A problem that breaks the step-problem contract in the way ``kind`` names.

    The defect is written into the attributes of a valid ``qpsolvers.Problem`` after it is
    built (as a caller that rewrites a problem in place would), because the constructor itself
    reshapes a 1-D A and a column b into valid arrays.
    """
    pr, _ = _inactive(rng)
    if kind == "A_none":
        pr.A = None
    elif kind == "A_1d":
        pr.A, pr.b = pr.A[0].copy(), pr.b[:1].copy()
    elif kind == "b_column":
        pr.b = pr.b.reshape(-1, 1).copy()
    elif kind == "lb_gt_ub":
        j = int(rng.integers(7))
        gap = 10.0 ** rng.uniform(-10, -4)
        mid = 0.5 * (pr.lb[j] + pr.ub[j])
        pr.lb[j], pr.ub[j] = mid + 0.5 * gap, mid - 0.5 * gap
    elif kind == "A_nan":
        pr.A[int(rng.integers(pr.A.shape[0])), int(rng.integers(7))] = np.nan
    elif kind == "P_nonpositive":
        j = int(rng.integers(7))
        pr.P[j, j] = 0.0 if rng.random() < 0.5 else -2.0
    elif kind == "P_offdiagonal":
        pr.P[0, 1] = 0.5  # non-symmetric: bad for a diagonal and a dense P alike
    elif kind == "G_rows":
        pr.G, pr.h = np.eye(7), np.ones(7)
    else:  # pragma: no cover - programming error
        raise ValueError(f"unknown bad-input kind {kind!r}")
    return pr


def random_spd(rng: np.random.Generator, n: int, cond: float, scale: float = 1.0) -> np.ndarray:
    """Q diag(scale · 10^linspace(0, log10 cond)) Qᵀ with Q a random orthogonal matrix, made
    exactly symmetric."""
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    P = (Q * (scale * np.logspace(0.0, np.log10(cond), n))) @ Q.T
    return 0.5 * (P + P.T)


def spd_sequence(seed: int, steps: int, n: int = 9, m: int = 3, cond: float = 1e4,
                 rate: float = 2e-3) -> dict[str, np.ndarray]:
    """A seeded, slowly varying sequence of dense step problems (arrays of shape (steps, ...)
    keyed P, q, A, b, lb, ub): P_k = Q_k diag(10^linspace(0, log10 cond)) Q_kᵀ with
    Q_{k+1} = expm(rate·S) Q_k (S a fixed random skew matrix), q_k, A_k and the target w_k
    drifting sinusoidally, b_k = A_k w_k with w_k reaching 1.3× the box (active bounds, and
    infeasible steps where A_k w = b_k leaves the box), box ±U(0.5, 1.5)."""
    from scipy.linalg import expm

    rng = np.random.default_rng([seed, 21])
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    S = rng.standard_normal((n, n))
    R = expm(rate * (S - S.T))
    ev = np.logspace(0.0, np.log10(cond), n)
    A0, A1 = rng.standard_normal((m, n)), rng.standard_normal((m, n))
    q0, q1 = rng.standard_normal(n), rng.standard_normal(n)
    w0, w1 = rng.uniform(-0.5, 0.5, n), rng.uniform(-1.0, 1.0, n)
    ub = rng.uniform(0.5, 1.5, n)
    lb = -rng.uniform(0.5, 1.5, n)
    out = {k: [] for k in ("P", "q", "A", "b", "lb", "ub")}
    for k in range(steps):
        t = rate * k
        P = (Q * ev) @ Q.T
        out["P"].append(0.5 * (P + P.T))
        out["q"].append(q0 + np.sin(3.0 * t) * q1)
        Ak = A0 + 0.2 * np.sin(t) * A1
        out["A"].append(Ak)
        w = w0 + np.sin(5.0 * t) * w1 * 1.3 * np.where(w1 > 0, ub, -lb)
        out["b"].append(Ak @ w)
        out["lb"].append(lb.copy())
        out["ub"].append(ub.copy())
        Q = R @ Q
    return {k: np.array(v) for k, v in out.items()}


def _dense(rng):
    base = ("inactive", "active", "infeasible", "degenerate_box")[int(rng.integers(4))]
    pr, feas = _MAKERS[base](rng)
    n = pr.q.shape[0]
    pr.P = random_spd(rng, n, 10.0 ** rng.uniform(0.0, 6.0), 10.0 ** rng.uniform(-2.0, 1.0))
    if rng.random() < 0.75:
        pr.q = rng.standard_normal(n) * 10.0 ** rng.uniform(-3.0, 1.0)
    return pr, feas


_MAKERS = {"inactive": _inactive, "active": _active, "infeasible": _infeasible,
           "near_singular": _near_singular, "degenerate_box": _degenerate_box, "scaled_b": _scaled_b}


def generate(seed: int, per_family: int, families: Sequence[str] = FAMILIES) -> list[FuzzCase]:
    """``per_family`` problems of each family, interleaved (family order cycles), seeded.

    The same (seed, per_family, families) always gives the same problems.
    """
    rng = np.random.default_rng(seed)
    rng_dense = np.random.default_rng([seed, 20])
    out: list[FuzzCase] = []
    for k in range(per_family):
        for fam in families:
            if fam == "dense":
                pr, feas = _dense(rng_dense)
                out.append(FuzzCase(fam, len(out), pr, feas))
            elif fam == "bad_input":
                kind = BAD_KINDS[k % len(BAD_KINDS)]
                out.append(FuzzCase(fam, len(out), bad_problem(rng, kind), None, kind))
            else:
                pr, feas = _MAKERS[fam](rng)
                out.append(FuzzCase(fam, len(out), pr, feas))
    return out


# ---------------------------------------------------------------------------------------
# the oracle


@dataclass
class Oracle:
    """What the oracle knows about one (valid) problem: r* and, when feasible, x*."""

    r_star: float
    x_star: np.ndarray | None
    by: str  # "daqp", "clarabel" (whose KKT check passed), "none" (infeasible or no certificate)

    @property
    def feasible(self) -> bool:
        return self.r_star <= FEASIBLE_TOL


def min_residual(problem: qpsolvers.Problem) -> float:
    """r* = min_{lb ≤ x ≤ ub} ‖A x − b‖∞ by an LP (scipy HiGHS); inf if the LP fails."""
    from scipy.optimize import linprog

    A, b = problem.A, problem.b
    m, n = A.shape
    c = np.zeros(n + 1)
    c[n] = 1.0
    one = np.ones((m, 1))
    A_ub = np.block([[A, -one], [-A, -one]])
    b_ub = np.concatenate([b, -b])
    bounds = list(zip(problem.lb, problem.ub)) + [(0.0, None)]
    res = linprog(c, A_ub=A_ub, b_ub=b_ub, bounds=bounds, method="highs")
    if res.status != 0:
        return float("inf")
    # the LP's own rounding: recompute the residual of its x
    x = np.clip(res.x[:n], problem.lb, problem.ub)
    return float(min(res.x[n], np.max(np.abs(A @ x - b)))) if m else 0.0


#: KKT violation (:func:`kkt_violation`) under which the oracle trusts a solver's optimum.
ORACLE_KKT_TOL = 1e-9


def daqp_optimum(problem: qpsolvers.Problem) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(x, y, z_box) from DAQP's own API (simple bounds, then the m rows as equalities, sense
    5), or None when DAQP reports no solution. DAQP's λ has forceqp's sign convention
    (P x + q + Aᵀ y + z_box = 0, z_box > 0 at an upper bound)."""
    import daqp

    n, m = problem.q.shape[0], problem.A.shape[0]
    bu = np.concatenate([problem.ub, problem.b])
    bl = np.concatenate([problem.lb, problem.b])
    sense = np.concatenate([np.zeros(n), np.full(m, 5)]).astype(np.int32)
    x, _, flag, info = daqp.solve(np.array(problem.P), np.array(problem.q), np.array(problem.A), bu, bl, sense)
    if int(flag) not in (1, 2):
        return None
    lam = np.asarray(info["lam"], dtype=float)
    return np.asarray(x, dtype=float), lam[n:], lam[:n]


def clarabel_optimum(problem: qpsolvers.Problem) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(x, y, z_box) from Clarabel's own API at tolerances 1e-12 (C = [A; I; −I],
    d = [b; ub; −lb], cones {0}^m × R₊^2n), or None when it does not report Solved."""
    import clarabel
    import scipy.sparse as sp

    n, m = problem.q.shape[0], problem.A.shape[0]
    I = np.eye(n)
    C = sp.csc_matrix(np.vstack([problem.A, I, -I]))
    d = np.concatenate([problem.b, problem.ub, -problem.lb])
    st = clarabel.DefaultSettings()
    st.verbose = False
    st.tol_gap_abs = st.tol_gap_rel = st.tol_feas = 1e-12
    st.max_iter = 500
    cones = ([clarabel.ZeroConeT(m)] if m else []) + [clarabel.NonnegativeConeT(2 * n)]
    sol = clarabel.DefaultSolver(sp.csc_matrix(np.triu(problem.P)), np.array(problem.q), C, d, cones, st).solve()
    if str(sol.status) not in ("Solved", "AlmostSolved"):
        return None
    z = np.asarray(sol.z, dtype=float)
    return np.asarray(sol.x, dtype=float), z[:m], z[m:m + n] - z[m + n:]


def oracle(problem: qpsolvers.Problem, exact: bool = False) -> Oracle:
    """r* by LP; when r* ≤ FEASIBLE_TOL, x* = DAQP's optimum when its (x, y, z_box) passes
    :func:`kkt_violation` at :data:`ORACLE_KKT_TOL`, else Clarabel's under the same test, else
    unknown.

    With ``exact`` (the near-singular family, where a floating-point optimum that passes the
    KKT check at 1e-9 can lie far from x*: ‖x − x*‖ is up to ‖A x − b‖/σ_min): x* is the
    exact optimum of the problem's floating-point data, :func:`exact_optimum` started from
    DAQP's, then Clarabel's active set (``by`` = "exact"), else unknown."""
    r = min_residual(problem)
    if r > FEASIBLE_TOL:
        return Oracle(r, None, "none")
    for by, solve in (("daqp", daqp_optimum), ("clarabel", clarabel_optimum)):
        out = solve(problem)
        if exact:
            if out is not None:
                x = exact_optimum(problem, out[0])
                if x is not None:
                    return Oracle(r, x, "exact")
        elif out is not None and kkt_violation(problem, *out) <= ORACLE_KKT_TOL:
            return Oracle(r, out[0], by)
    return Oracle(r, None, "none")


def oracles(cases: Iterable[FuzzCase]) -> dict[int, Oracle]:
    """index → :func:`oracle` of every valid case, exact on the near-singular family."""
    return {c.index: oracle(c.problem, exact=c.family == "near_singular") for c in cases
            if c.bad is None}


# ---------------------------------------------------------------------------------------
# the exact optimum (rational arithmetic)


def _exact_on_active_set(A, b, d, q, lb, ub, act):
    """For the active set ``act`` (i → its bound, a Fraction), the exact solution of the KKT
    equations of (3.10) with x_W = the bounds: on the free set F, P_F x_F + q_F + A_Fᵀ y = 0
    and A_F x_F = b − A_W x_W, solved in Fractions on a maximal set of independent rows
    (y = 0 on the others); None when the rows are inconsistent. Returns (x, z) with
    z = −(P x + q + Aᵀ y) (zero on F)."""
    m, n = len(A), len(d)
    F = [i for i in range(n) if i not in act]
    x = [Fraction(0)] * n
    for i, v in act.items():
        x[i] = v
    c = [b[k] - sum(A[k][i] * x[i] for i in act) for k in range(m)]
    # x_F = −P_F⁻¹(q_F + A_Fᵀ y): A_F P_F⁻¹ A_Fᵀ y = −c − A_F P_F⁻¹ q_F on independent rows
    rows = _independent_rows([[A[k][i] for i in F] for k in range(m)])
    G = [[sum(A[k][i] * A[j][i] / d[i] for i in F) for j in rows] for k in rows]
    rhs = [-c[k] - sum(A[k][i] * q[i] / d[i] for i in F) for k in rows]
    yr = _solve_exact(G, rhs)
    if yr is None:
        return None
    y = [Fraction(0)] * m
    for k, v in zip(rows, yr):
        y[k] = v
    for i in F:
        x[i] = -(q[i] + sum(A[k][i] * y[k] for k in range(m))) / d[i]
    if any(sum(A[k][i] * x[i] for i in range(n)) != b[k] for k in range(m)):
        return None  # the dependent rows are not met
    z = [-(d[i] * x[i] + q[i] + sum(A[k][i] * y[k] for k in range(m))) if i in act
         else Fraction(0) for i in range(n)]
    return x, z


def _independent_rows(M):
    """Indices of a maximal set of linearly independent rows of M (Fractions), in order."""
    basis: list[list] = []   # reduced rows, each with its pivot column
    pivots: list[int] = []
    keep = []
    for k, row in enumerate(M):
        v = list(row)
        for piv, bv in zip(pivots, basis):
            if v[piv] != 0:
                f = v[piv] / bv[piv]
                v = [a - f * w for a, w in zip(v, bv)]
        p = next((j for j, a in enumerate(v) if a != 0), None)
        if p is not None:
            basis.append(v)
            pivots.append(p)
            keep.append(k)
    return keep


def _solve_exact(G, rhs):
    """G y = rhs by Gauss–Jordan elimination in Fractions; None if G is singular."""
    n = len(G)
    M = [list(row) + [r] for row, r in zip(G, rhs)]
    for col in range(n):
        p = next((r for r in range(col, n) if M[r][col] != 0), None)
        if p is None:
            return None
        M[col], M[p] = M[p], M[col]
        for r in range(n):
            if r != col and M[r][col] != 0:
                f = M[r][col] / M[col][col]
                M[r] = [a - f * w for a, w in zip(M[r], M[col])]
    return [M[i][n] / M[i][i] for i in range(n)]


def exact_optimum(problem: qpsolvers.Problem, guess: np.ndarray, max_changes: int = 60) -> np.ndarray | None:
    """The exact optimum x* of (3.10) for the problem's floating-point data (P diagonal),
    rounded to floats, or None.

    Rational arithmetic (``fractions``): from the active set of ``guess`` (coordinates within
    1e-9 of a bound), the KKT equations on the active set are solved exactly
    (:func:`_exact_on_active_set`); a free coordinate outside the box joins the active set
    (the most violating first), else a bound coordinate whose multiplier has the wrong sign
    leaves it. A point that meets every KKT condition exactly is THE optimum (P ≻ 0: the
    optimum is unique), whatever the conditioning of A.
    """
    P = np.asarray(problem.P, dtype=float)
    n = P.shape[0]
    d = [Fraction(float(v)) for v in np.diagonal(P)]
    q = [Fraction(float(v)) for v in problem.q]
    A = [[Fraction(float(v)) for v in row] for row in np.asarray(problem.A, dtype=float)]
    b = [Fraction(float(v)) for v in problem.b]
    lbf, ubf = np.asarray(problem.lb, dtype=float), np.asarray(problem.ub, dtype=float)
    lb = [Fraction(float(v)) for v in lbf]
    ub = [Fraction(float(v)) for v in ubf]
    act: dict[int, Fraction] = {}
    for i in range(n):
        if abs(guess[i] - lbf[i]) <= 1e-9 * (1.0 + abs(lbf[i])):
            act[i] = lb[i]
        elif abs(guess[i] - ubf[i]) <= 1e-9 * (1.0 + abs(ubf[i])):
            act[i] = ub[i]
    for _ in range(max_changes):
        out = _exact_on_active_set(A, b, d, q, lb, ub, act)
        if out is None:
            return None
        x, z = out
        out_of_box = [(max(lb[i] - x[i], x[i] - ub[i]), i) for i in range(n)
                      if i not in act and not lb[i] <= x[i] <= ub[i]]
        if out_of_box:
            i = max(out_of_box)[1]
            act[i] = lb[i] if x[i] < lb[i] else ub[i]
            continue
        # z_i > 0 must sit on ub_i, z_i < 0 on lb_i (a fixed joint, lb = ub, takes either)
        wrong = [(abs(z[i]), i) for i in act if lb[i] < ub[i]
                 and ((z[i] > 0 and act[i] != ub[i]) or (z[i] < 0 and act[i] != lb[i]))]
        if not wrong:
            return np.array([float(v) for v in x])
        del act[max(wrong)[1]]
    return None


# ---------------------------------------------------------------------------------------
# an independent KKT check


def kkt_violation(problem: qpsolvers.Problem, x: np.ndarray, y: np.ndarray | None,
                  z: np.ndarray | None) -> float:
    """The largest violation of the KKT conditions of (3.10) at (x, y, z_box), plain numpy.

    Primal: ‖A x − b‖∞ and the box violation. Stationarity: ‖P x + q + Aᵀ y + z‖∞ /
    (1 + ‖Aᵀ y‖∞). Sign and complementarity: z_i > 0 only at x_i = ub_i, z_i < 0 only at
    x_i = lb_i, measured as |z_i|·(distance of x_i to that bound), and the wrong-signed part
    of z where no bound could hold it. inf when y or z is missing or not finite.
    """
    if y is None or z is None or not (np.all(np.isfinite(y)) and np.all(np.isfinite(z))):
        return float("inf")
    A, b, lb, ub = problem.A, problem.b, problem.lb, problem.ub
    primal = max(float(np.max(np.abs(A @ x - b), initial=0.0)),
                 float(np.max(np.maximum(lb - x, x - ub), initial=0.0)), 0.0)
    aty = A.T @ y
    stat = float(np.max(np.abs(problem.P @ x + problem.q + aty + z))) / (1.0 + float(np.max(np.abs(aty))))
    up, lo = z > 0.0, z < 0.0  # z_i > 0 must sit on ub_i, z_i < 0 on lb_i (inf if that is ±inf)
    comp = max(float(np.max(np.where(up, z * np.abs(ub - x), 0.0))),
               float(np.max(np.where(lo, -z * np.abs(x - lb), 0.0))))
    return max(primal, stat, comp)


# ---------------------------------------------------------------------------------------
# running backends over the cases


def qp_backends() -> list[str]:
    """Every QP-solver backend forceqp has: reference, the native three, every installed
    qpsolvers solver, and rnn-converged."""
    return (["reference", "osqp", "proxqp", "clarabel"]
            + ["qpsolvers:" + s for s in sorted(qpsolvers.available_solvers)] + ["rnn-converged"])


#: the backends that solve a dense P today: the ``dense`` family runs on these only
#: (:func:`cases_for`) until every backend accepts the general objective (issue 20)
DENSE_BACKENDS: tuple[str, ...] = ("reference",)


def cases_for(name: str, cases: Sequence[FuzzCase]) -> list[FuzzCase]:
    """The cases backend ``name`` is fuzzed on: all, less the ``dense`` family for a backend
    not in :data:`DENSE_BACKENDS`."""
    return [c for c in cases if c.family != "dense" or name in DENSE_BACKENDS]


@dataclass
class Outcome:
    """One solve of one case by one backend."""

    backend: str
    profile: str
    mode: str          # "fresh" (a new backend per problem) or "warm" (one over the sequence)
    family: str
    index: int
    status: str        # Status value, or "crash"
    error: str | None = None
    residual: float = float("nan")   # max(‖A x − b‖∞, box violation) of the returned x
    distance: float = float("nan")   # ‖x − x*‖∞ when the oracle has x*
    kkt: float = float("nan")        # kkt_violation of the returned (x, y, z_box)
    extra: dict[str, Any] = field(default_factory=dict)


def run(name: str, profile: str, mode: str, cases: Iterable[FuzzCase],
        oracles: dict[int, Oracle]) -> list[Outcome]:
    """Solve every case with backend ``name``: fresh (a new backend object per case) or warm
    (one backend object over the whole sequence, bad input included). Exceptions out of
    ``solve`` are caught and recorded as status ``crash``."""

    backend = solvers.make(name, profile=profile) if mode == "warm" else None
    out = []
    for case in cases:
        b = backend if backend is not None else solvers.make(name, profile=profile)
        o = Outcome(name, profile, mode, case.family, case.index, "crash")
        try:
            sol = b.solve(case.problem)
        except Exception as exc:
            o.error = f"{type(exc).__name__}: {exc}"
            out.append(o)
            continue
        o.status = str(sol.status)
        o.error = sol.info.get("error") if sol.info else None
        if case.bad is None:
            pr = case.problem
            x = np.asarray(sol.x, dtype=float)[: pr.q.shape[0]]
            if x.shape == pr.q.shape and np.all(np.isfinite(x)):
                o.residual = max(float(np.max(np.abs(pr.A @ x - pr.b))),
                                 float(np.max(np.maximum(pr.lb - x, x - pr.ub))), 0.0)
                orc = oracles.get(case.index)
                if orc is not None and orc.x_star is not None:
                    o.distance = float(np.max(np.abs(x - orc.x_star)))
                o.kkt = kkt_violation(pr, x, sol.y, sol.z_box)
            else:
                o.residual = float("inf")
        out.append(o)
    return out


COUNT_KEYS: tuple[str, ...] = ("solves", "crashes", "optimal_wrong", "false_infeasible", "bad_accepted",
                               "optimal_over_tol")


def by_family(o: Outcome) -> tuple[str, str]:
    return (o.backend, o.family)


def by_setting(o: Outcome) -> tuple[str, str]:
    return (o.backend, f"{o.profile} {o.mode}")


def counts(outcomes: Iterable[Outcome], cases: Sequence[FuzzCase], oracles: dict[int, Oracle],
           check_tol: dict[str, float], key: Callable[[Outcome], tuple[str, str]] = by_family,
           ) -> dict[tuple[str, str], dict[str, int]]:
    """key(outcome) (default (backend, family)) → counts: solves, crashes, optimal-but-wrong
    (‖x − x*‖∞ > WRONG_TOL), false infeasible (``infeasible`` on a problem feasible by
    construction or by the oracle), bad input accepted (any status but ``error``), optimal with
    residual above the profile's check tolerance."""
    by_index = {c.index: c for c in cases}
    table: dict[tuple[str, str], dict[str, int]] = {}
    for o in outcomes:
        c = by_index[o.index]
        row = table.setdefault(key(o), dict.fromkeys(COUNT_KEYS, 0))
        row["solves"] += 1
        if o.status == "crash":
            row["crashes"] += 1
            continue
        if c.bad is not None:
            row["bad_accepted"] += o.status != "error"
            continue
        orc = oracles.get(c.index)
        feasible = c.feasible is True or (orc is not None and orc.feasible)
        if o.status == "infeasible" and feasible:
            row["false_infeasible"] += 1
        if o.status == "optimal":
            row["optimal_wrong"] += bool(o.distance > WRONG_TOL)
            row["optimal_over_tol"] += bool(o.residual > check_tol[o.profile])
    return table


def markdown_table(table: dict[tuple[str, str], dict[str, int]], columns: Sequence[str] = FAMILIES) -> list[str]:
    """The counts as a Markdown table: one row per backend, one column per family (or per
    setting), each cell "crashes / optimal-but-wrong / false infeasible", and for bad input
    "crashes / accepted"."""
    backends = sorted({k[0] for k in table}, key=lambda s: (s != "reference", s))
    cols = [f for f in columns if any(k[1] == f for k in table)]
    head = ["backend", "solves"] + cols
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join(["---"] + ["---:"] * (len(head) - 1)) + "|"]
    for be in backends:
        solves = sum(table.get((be, f), {}).get("solves", 0) for f in cols)
        cells = [be, str(solves)]
        for f in cols:
            r = table.get((be, f))
            if r is None:
                cells.append("—")
            elif f == "bad_input":
                cells.append(f"{r['crashes']} / {r['bad_accepted']}")
            else:
                cells.append(f"{r['crashes']} / {r['optimal_wrong']} / {r['false_infeasible']}")
        lines.append("| " + " | ".join(cells) + " |")
    return lines


SETTINGS_COLUMNS: tuple[str, ...] = ("default fresh", "default warm", "high fresh", "high warm")
