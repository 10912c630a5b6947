"""Time integrators of the network (*) (3.11a,b) over one control period, one function each.

Each integrator takes ``nsub`` sub-steps of h, with r = h/ε, on the step's frozen data and
updates the state (x, λ) in place. Notation (see :mod:`~forceqp.solvers.rnn.network`):
π(λ) = P_Ω(−D⁻¹(q/2 + Aᵀλ)), ℓ the leak, φ(z) = (1 − e^{−z})/z, and

    x̄(π, r) = π + (x − π) φ(r)

the mean over a sub-step of the exact solution x(t) of (3.11a) relaxing towards a frozen π
(x(t) = π + (x − π) e^{−t/ε}). After each sub-step x is clipped to its box hull
(:func:`~forceqp.solvers.rnn.network.box_hull`) and λ clamped when ``lambda_clamp`` is on.

- :func:`exp_midpoint` (``expmid``, the default): exponential midpoint, second order, two
  projections per sub-step. Predict λ_½ = λ + (r/2) φ(ℓr/2) (A x̄(π(λ), r/2) − b − ℓλ), freeze
  π_½ = π(λ_½), then take the exact flow towards π_½ over the sub-step:
  x ← π_½ + (x − π_½) e^{−r},  λ ← λ + r φ(ℓr) (A x̄(π_½, r) − b − ℓλ).
- :func:`exp_euler` (``expeuler``): exponential Euler, π frozen at the sub-step's start:
  x ← π + (x − π) e^{−r},  λ ← λ + r φ(ℓr) (A x̄(π(λ), r) − b − ℓλ) — with ℓ = 0 this
  integrates λ exactly along the frozen-π path. First order.
- :func:`euler` (``euler``): explicit Euler on both, x ← x + r(π − x), λ ← λ + r(Ax − b − ℓλ)
  (with the old x).
- :func:`rk4` (``rk4``): classical Runge–Kutta on (*) (fourth order where π is smooth).

Every scheme has the QP optimum as an exact fixed point (x = π and Ax = b make every update
vanish), so the sub-step changes the transient, never the converged answer.

For a dense P the same four schemes integrate the projection network (**) of
:mod:`~forceqp.solvers.rnn.network` (ε ẋ = −x + x̃(x, λ), ε λ̇ = A x̃ − b − ℓλ): the exponential
ones freeze x̃ over a (half) sub-step exactly as they freeze π above (x ← x̃ + (x − x̃)e^{−r}, a
convex combination of x and a point of the box, so the box hull holds as for (*)), and λ
integrates A x̃ − b − ℓλ with x̃ frozen (exact for the frozen x̃). The KKT point is again an exact
fixed point of every scheme (x = x̃, A x̃ = b).

:func:`run_period` is the compiled entry point of the ``rnn`` backend: the value check of the
step problem, then one period with the chosen scheme on (*) or (**), then the outputs. Its
arguments are the problem's six arrays and the one workspace array of
:mod:`~forceqp.solvers.rnn.workspace` (state, settings, scratch and outputs).
"""

from __future__ import annotations

import math

from numba import njit

from ..check import value_defect
from .network import (
    OK,
    PRECONDITIONER_FAILED,
    box_hull,
    clamp_lambda,
    clip_into_box,
    dense_rate,
    finish,
    finish_dense,
    is_diagonal,
    lambda_rate,
    phi,
    preconditioner,
    prepare,
    prepare_dense,
    project,
    project_dense,
    vector_field,
    vector_field_dense,
)
from .workspace import (
    CLAMP,
    DENSE,
    DINV,
    H_OVER_EPS,
    K_MAT,
    KL,
    KX,
    L_MAT,
    LAM,
    LAM_HALF,
    LEAK,
    LSTAGE,
    METHOD,
    NSUB,
    PI,
    PROJECT_STATE,
    QH,
    RATE,
    RECORD,
    SCALE,
    SOLVE_TMP,
    VECTORS,
    XBAR,
    XOLD,
    XSTAGE,
    Y,
    Z,
    X,
)

#: Integrator ids (the ``integrator`` setting → the id :func:`run_period` dispatches on).
EXP_EULER, EULER, RK4, EXP_MIDPOINT = 0, 1, 2, 3
INTEGRATORS: dict[str, int] = {"expeuler": EXP_EULER, "euler": EULER, "rk4": RK4,
                               "expmid": EXP_MIDPOINT}


@njit(cache=True)
def exact_flow(x, pi, e, g, xold, xbar):  # pragma: no cover - compiled
    """One sub-step of the exact solution of (3.11a) towards a frozen π:
    x_old ← x, x̄ ← π + (x − π) g, x ← π + (x − π) e, with e = e^{−r}, g = φ(r)."""
    for i in range(x.shape[0]):
        xi = x[i]
        p = pi[i]
        xold[i] = xi
        xbar[i] = p + (xi - p) * g
        x[i] = p + (xi - p) * e


@njit(cache=True)
def exp_euler(A, b, lb, ub, x, lam, dinv, qh, nsub, r, leak, clamp,
              pi, xold, xbar, rate):  # pragma: no cover - compiled
    """``nsub`` exponential-Euler sub-steps (module docstring)."""
    e = math.exp(-r)
    g = phi(r)
    cl = r * phi(leak * r)
    for _ in range(nsub):
        project(A, lam, dinv, qh, lb, ub, pi)
        exact_flow(x, pi, e, g, xold, xbar)
        box_hull(x, xold, lb, ub)
        lambda_rate(A, b, xbar, lam, leak, rate)
        for k in range(lam.shape[0]):
            lam[k] += cl * rate[k]
        clamp_lambda(lam, clamp)


@njit(cache=True)
def exp_midpoint(A, b, lb, ub, x, lam, dinv, qh, nsub, r, leak, clamp,
                 pi, xold, xbar, lam_half, rate):  # pragma: no cover - compiled
    """``nsub`` exponential-midpoint sub-steps (module docstring)."""
    e = math.exp(-r)
    g = phi(r)
    g_half = phi(0.5 * r)
    lz = leak * r
    cl = r * phi(lz)
    cl_half = 0.5 * r * phi(0.5 * lz)
    n = x.shape[0]
    m = lam.shape[0]
    for _ in range(nsub):
        # predictor: λ at the sub-step's midpoint along the flow towards π(λ)
        project(A, lam, dinv, qh, lb, ub, pi)
        for i in range(n):
            xbar[i] = pi[i] + (x[i] - pi[i]) * g_half
        lambda_rate(A, b, xbar, lam, leak, rate)
        for k in range(m):
            lam_half[k] = lam[k] + cl_half * rate[k]
        clamp_lambda(lam_half, clamp)
        # corrector: the exact flow towards π(λ_½) over the whole sub-step
        project(A, lam_half, dinv, qh, lb, ub, pi)
        exact_flow(x, pi, e, g, xold, xbar)
        box_hull(x, xold, lb, ub)
        lambda_rate(A, b, xbar, lam, leak, rate)
        for k in range(m):
            lam[k] += cl * rate[k]
        clamp_lambda(lam, clamp)


@njit(cache=True)
def euler(A, b, lb, ub, x, lam, dinv, qh, nsub, r, leak, clamp,
          xold, fx, fl):  # pragma: no cover - compiled
    """``nsub`` explicit-Euler sub-steps (module docstring)."""
    for _ in range(nsub):
        vector_field(A, b, x, lam, leak, dinv, qh, lb, ub, fx, fl)
        for i in range(x.shape[0]):
            xold[i] = x[i]
            x[i] += r * fx[i]
        box_hull(x, xold, lb, ub)
        for k in range(lam.shape[0]):
            lam[k] += r * fl[k]
        clamp_lambda(lam, clamp)


@njit(cache=True)
def rk4(A, b, lb, ub, x, lam, dinv, qh, nsub, r, leak, clamp,
        xold, xs, kx, ls, kl):  # pragma: no cover - compiled
    """``nsub`` classical RK4 sub-steps; kx (4, n) and kl (4, m) hold the stage slopes."""
    n = x.shape[0]
    m = lam.shape[0]
    k1x, k2x, k3x, k4x = kx[0], kx[1], kx[2], kx[3]
    k1l, k2l, k3l, k4l = kl[0], kl[1], kl[2], kl[3]
    for _ in range(nsub):
        vector_field(A, b, x, lam, leak, dinv, qh, lb, ub, k1x, k1l)
        for i in range(n):
            xs[i] = x[i] + 0.5 * r * k1x[i]
        for k in range(m):
            ls[k] = lam[k] + 0.5 * r * k1l[k]
        vector_field(A, b, xs, ls, leak, dinv, qh, lb, ub, k2x, k2l)
        for i in range(n):
            xs[i] = x[i] + 0.5 * r * k2x[i]
        for k in range(m):
            ls[k] = lam[k] + 0.5 * r * k2l[k]
        vector_field(A, b, xs, ls, leak, dinv, qh, lb, ub, k3x, k3l)
        for i in range(n):
            xs[i] = x[i] + r * k3x[i]
        for k in range(m):
            ls[k] = lam[k] + r * k3l[k]
        vector_field(A, b, xs, ls, leak, dinv, qh, lb, ub, k4x, k4l)
        for i in range(n):
            xold[i] = x[i]
            x[i] += r / 6.0 * (k1x[i] + 2.0 * k2x[i] + 2.0 * k3x[i] + k4x[i])
        box_hull(x, xold, lb, ub)
        for k in range(m):
            lam[k] += r / 6.0 * (k1l[k] + 2.0 * k2l[k] + 2.0 * k3l[k] + k4l[k])
        clamp_lambda(lam, clamp)


# --- the dense-P network (**): the same four schemes, x relaxing towards x̃(x, λ) ----------


@njit(cache=True)
def relax(x, xt, e, xold):  # pragma: no cover - compiled
    """x_old ← x, x ← x̃ + (x − x̃) e: the exact flow of ε ẋ = −x + x̃ with x̃ frozen."""
    for i in range(x.shape[0]):
        xold[i] = x[i]
        x[i] = xt[i] + (x[i] - xt[i]) * e


@njit(cache=True)
def dense_exp_euler(P, q, A, b, lb, ub, x, lam, s, L, nsub, r, leak, clamp,
                    xt, xold, rate, tmp):  # pragma: no cover - compiled
    """``nsub`` exponential-Euler sub-steps of (**): x̃ frozen at the sub-step's start,
    x ← x̃ + (x − x̃)e^{−r}, λ ← λ + r φ(ℓr) G(A x̃ − b − ℓλ) (exact for the frozen x̃ when
    ℓ = 0)."""
    e = math.exp(-r)
    cl = r * phi(leak * r)
    for _ in range(nsub):
        project_dense(P, q, A, x, lam, s, lb, ub, xt)
        relax(x, xt, e, xold)
        box_hull(x, xold, lb, ub)
        dense_rate(A, b, xt, lam, leak, L, tmp, rate)
        for k in range(lam.shape[0]):
            lam[k] += cl * rate[k]
        clamp_lambda(lam, clamp)


@njit(cache=True)
def dense_exp_midpoint(P, q, A, b, lb, ub, x, lam, s, L, nsub, r, leak, clamp,
                       xt, xold, xhalf, lam_half, rate, tmp):  # pragma: no cover - compiled
    """``nsub`` exponential-midpoint sub-steps of (**): predict the state at the sub-step's
    midpoint by the frozen-x̃ flow (x_½ = x̃ + (x − x̃)e^{−r/2}, λ_½ = λ + (r/2)φ(ℓr/2) G(A x̃ − b
    − ℓλ)), freeze x̃_½ = x̃(x_½, λ_½), take the frozen-x̃_½ flow over the whole sub-step."""
    e = math.exp(-r)
    e_half = math.exp(-0.5 * r)
    lz = leak * r
    cl = r * phi(lz)
    cl_half = 0.5 * r * phi(0.5 * lz)
    n = x.shape[0]
    m = lam.shape[0]
    for _ in range(nsub):
        project_dense(P, q, A, x, lam, s, lb, ub, xt)
        for i in range(n):
            xhalf[i] = xt[i] + (x[i] - xt[i]) * e_half
        dense_rate(A, b, xt, lam, leak, L, tmp, rate)
        for k in range(m):
            lam_half[k] = lam[k] + cl_half * rate[k]
        clamp_lambda(lam_half, clamp)
        project_dense(P, q, A, xhalf, lam_half, s, lb, ub, xt)
        relax(x, xt, e, xold)
        box_hull(x, xold, lb, ub)
        dense_rate(A, b, xt, lam, leak, L, tmp, rate)
        for k in range(m):
            lam[k] += cl * rate[k]
        clamp_lambda(lam, clamp)


@njit(cache=True)
def dense_euler(P, q, A, b, lb, ub, x, lam, s, L, nsub, r, leak, clamp,
                xold, fx, fl, tmp):  # pragma: no cover - compiled
    """``nsub`` explicit-Euler sub-steps of (**): x ← x + r(x̃ − x), λ ← λ + r G(A x̃ − b − ℓλ)."""
    for _ in range(nsub):
        vector_field_dense(P, q, A, b, x, lam, leak, s, lb, ub, L, tmp, fx, fl)
        for i in range(x.shape[0]):
            xold[i] = x[i]
            x[i] += r * fx[i]
        box_hull(x, xold, lb, ub)
        for k in range(lam.shape[0]):
            lam[k] += r * fl[k]
        clamp_lambda(lam, clamp)


@njit(cache=True)
def dense_rk4(P, q, A, b, lb, ub, x, lam, s, L, nsub, r, leak, clamp,
              xold, xs, kx, ls, kl, tmp):  # pragma: no cover - compiled
    """``nsub`` classical RK4 sub-steps of (**); kx (4, n) and kl (4, m) hold the slopes."""
    n = x.shape[0]
    m = lam.shape[0]
    k1x, k2x, k3x, k4x = kx[0], kx[1], kx[2], kx[3]
    k1l, k2l, k3l, k4l = kl[0], kl[1], kl[2], kl[3]
    for _ in range(nsub):
        vector_field_dense(P, q, A, b, x, lam, leak, s, lb, ub, L, tmp, k1x, k1l)
        for i in range(n):
            xs[i] = x[i] + 0.5 * r * k1x[i]
        for k in range(m):
            ls[k] = lam[k] + 0.5 * r * k1l[k]
        vector_field_dense(P, q, A, b, xs, ls, leak, s, lb, ub, L, tmp, k2x, k2l)
        for i in range(n):
            xs[i] = x[i] + 0.5 * r * k2x[i]
        for k in range(m):
            ls[k] = lam[k] + 0.5 * r * k2l[k]
        vector_field_dense(P, q, A, b, xs, ls, leak, s, lb, ub, L, tmp, k3x, k3l)
        for i in range(n):
            xs[i] = x[i] + r * k3x[i]
        for k in range(m):
            ls[k] = lam[k] + r * k3l[k]
        vector_field_dense(P, q, A, b, xs, ls, leak, s, lb, ub, L, tmp, k4x, k4l)
        for i in range(n):
            xold[i] = x[i]
            x[i] += r / 6.0 * (k1x[i] + 2.0 * k2x[i] + 2.0 * k3x[i] + k4x[i])
        box_hull(x, xold, lb, ub)
        for k in range(m):
            lam[k] += r / 6.0 * (k1l[k] + 2.0 * k2l[k] + 2.0 * k3l[k] + k4l[k])
        clamp_lambda(lam, clamp)


# --- the entry point ---------------------------------------------------------------------


@njit(cache=True)
def period(P, q, A, b, lb, ub, work):  # pragma: no cover - compiled
    """One control period of the ``rnn`` backend on a checked problem (:func:`run_period`
    without the value check): (**) when P has a non-zero off-diagonal entry, else (*)."""
    n = P.shape[0]
    m = A.shape[0]
    vec = work[VECTORS]
    rec = vec[RECORD]
    x, lam, y, z = vec[X, :n], vec[LAM, :m], vec[Y, :m], vec[Z, :n]
    dinv, qh, pi, xold, xbar = vec[DINV, :n], vec[QH, :n], vec[PI, :n], vec[XOLD, :n], vec[XBAR, :n]
    lam_half, rate, lstage = vec[LAM_HALF, :m], vec[RATE, :m], vec[LSTAGE, :m]
    xstage = vec[XSTAGE, :n]
    kx, kl = vec[KX:KX + 4, :n], vec[KL:KL + 4, :m]
    nsub = int(rec[NSUB])
    r = rec[H_OVER_EPS]
    method = int(rec[METHOD])
    leak = rec[LEAK]
    clamp = rec[CLAMP]
    if rec[PROJECT_STATE] != 0.0:
        clip_into_box(x, lb, ub)
    if is_diagonal(P):
        rec[DENSE] = 0.0
        prepare(P, q, dinv, qh)
        if method == EXP_MIDPOINT:
            exp_midpoint(A, b, lb, ub, x, lam, dinv, qh, nsub, r, leak, clamp,
                         pi, xold, xbar, lam_half, rate)
        elif method == EXP_EULER:
            exp_euler(A, b, lb, ub, x, lam, dinv, qh, nsub, r, leak, clamp, pi, xold, xbar, rate)
        elif method == EULER:
            euler(A, b, lb, ub, x, lam, dinv, qh, nsub, r, leak, clamp, xold, xbar, rate)
        else:
            rk4(A, b, lb, ub, x, lam, dinv, qh, nsub, r, leak, clamp, xold, xstage, kx, lstage, kl)
        return finish(P, q, A, b, lb, ub, x, lam, dinv, qh, pi, y, z, rec)
    rec[DENSE] = 1.0
    s = vec[SCALE, :n]
    tmp = vec[SOLVE_TMP, :m]
    K, L = work[K_MAT, :m, :m], work[L_MAT, :m, :m]
    prepare_dense(P, q, s, dinv, qh)
    if m > 0 and not preconditioner(A, dinv, K, L):
        return PRECONDITIONER_FAILED
    if method == EXP_MIDPOINT:
        dense_exp_midpoint(P, q, A, b, lb, ub, x, lam, s, L, nsub, r, leak, clamp,
                           pi, xold, xstage, lam_half, rate, tmp)
    elif method == EXP_EULER:
        dense_exp_euler(P, q, A, b, lb, ub, x, lam, s, L, nsub, r, leak, clamp, pi, xold, rate,
                        tmp)
    elif method == EULER:
        dense_euler(P, q, A, b, lb, ub, x, lam, s, L, nsub, r, leak, clamp, xold, xbar, rate, tmp)
    else:
        dense_rk4(P, q, A, b, lb, ub, x, lam, s, L, nsub, r, leak, clamp,
                  xold, xstage, kx, lstage, kl, tmp)
    return finish_dense(P, q, A, b, lb, ub, x, lam, s, pi, y, z, rec)


@njit(cache=True)
def run_period(P, q, A, b, lb, ub, work):  # pragma: no cover - compiled
    """One control period of the ``rnn`` backend; the state (x, λ) in ``work`` updated in place
    (:mod:`~forceqp.solvers.rnn.workspace`: the settings are read from its record, the outputs
    written there and to its rows Y, Z).

    Returns the problem's value defect (1..5, state untouched), or
    :data:`~forceqp.solvers.rnn.network.STATE_NOT_FINITE`, or ``OK``. ``project_state`` first
    clips the carried x into this step's box (a departure from the printed network).
    """
    code = value_defect(P, q, A, b, lb, ub)
    if code != OK:
        return code
    return period(P, q, A, b, lb, ub, work)
