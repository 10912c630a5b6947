"""The chapter's recurrent neural network (eqs. 3.8, 3.11a,b) as per-step backends.

The network (3.11a,b), with Ĵ = ``problem.A``, ẋ̂_r = ``problem.b`` and Ω = [lb, ub]:

    ε ω̇ = −ω + P_Ω(−Ĵᵀλ),          ε λ̇ = Ĵ ω − ẋ̂_r.

Generalised to the step problem ``min ½ xᵀPx + qᵀx  s.t.  Ax = b,  lb ≤ x ≤ ub`` with
P = diag(p), p > 0 (the chapter's case is P = 2I, q = 0; the relaxed variant of
:mod:`forceqp.problem` has P = diag(2I, 2ρI)). Write D = P/2 (so ½xᵀPx = xᵀDx, the
chapter's H(ω) = ωᵀω when D = I). The projection network is

    ε ẋ = −x + P_Ω(−D⁻¹(q/2 + Aᵀλ)),      ε λ̇ = A x − b  (− leak·λ, see below).     (*)

Its fixed points are exactly the KKT points of the QP: x = P_Ω(−P⁻¹(q + Aᵀy)) with y = 2λ,
and Ax = b — Theorem 3.1; with P = 2I and q = 0, (*) is literally (3.11a,b). (The linear
term enters as q/2 because λ is the chapter's multiplier of ``H = xᵀDx``, i.e. half the
multiplier of the ½xᵀPx form; writing D⁻¹(q + Aᵀλ) would solve the QP with linear term 2q.)
The projection onto a box is per coordinate and, P being diagonal, equals the P-weighted one.

**λ scaling and duals.** The state λ is the chapter's λ. The base convention
``P x + q + Aᵀ y + z_box = 0`` has y = 2λ; backends return ``y = 2λ`` and the implied box
multiplier ``z_box = −(P x + q + Aᵀ y)``. Both are exact only at the fixed point (and, with a
leak, are those of the leaky fixed point below).

Backends
--------
``rnn`` (:class:`RNNBackend`, ``is_qp_solver = False``): the network running beside the robot.
(x, λ) persist between control steps; each :meth:`~RNNBackend.solve` integrates (*) over one
control period dt with ``substeps`` sub-steps of h = dt/substeps, with the step's data frozen,
and returns x at the end of the period (what the robot applies over the next period).
The default sub-step is h = ε/80, i.e. substeps = ⌈80·dt/ε⌉ = 40 at dt = 1 ms, ε = 2 ms —
half NOTES.md's known-good ε/40, because the closed loop asks for it: on a 10 s ``circle``
trace, 20 vs 40 sub-steps differ by 1.2e-6 rad in θ, 40 vs 80 by 1.5e-7 rad, 80 vs 160 by
1.1e-7 rad (tests/test_closed_loop_backends.py asserts < 1e-6 rad for the default vs half its
sub-step). Halving h changes outputs by < 1e-6 rad/s on slowly varying sequences
(tests/test_rnn_pjmi.py). Integrators (``integrator`` setting), with r = h/ε, π(λ) = P_Ω(·) of (*),
x̄(π, r) = π + (x − π)(1 − e^{−r})/r the mean over a sub-step of the exact x(t) relaxing towards a
frozen π, and φ(z) = (1 − e^{−z})/z (φ(0) = 1):

- ``expmid`` (default): exponential midpoint. Predict λ_½ = λ + (r/2)φ(leak·r/2)(A x̄(π(λ), r/2)
  − b − leak·λ), freeze π_½ = π(λ_½), then take the exact flow towards π_½ over the sub-step:
  x ← π_½ + (x − π_½)e^{−r},  λ ← λ + r·φ(leak·r)(A x̄(π_½, r) − b − leak·λ). Second order, two
  projections per sub-step. At h = ε/40 it is ~20× closer to the exact flow than ``expeuler``:
  on a 2000-step slowly varying sequence (|ω| ≤ 0.6 rad/s) halving h changes the outputs by
  ≈ 1e-7 rad/s (5e-7 with active bounds), against ≈ 2e-6 (2e-5) for ``expeuler``. In closed loop
  (fixed-point-pjmi-neg, 2 s, contact at full joint speed) 20 vs 40 sub-steps differ by 1e-4 rad/s
  (force 3 mN) with ``expmid`` and by 2.5e-2 rad/s (0.6 N) with ``expeuler``: the non-smooth events
  (bounds switching, impact) dominate there.
- ``expeuler``: exponential Euler, π frozen at the sub-step's start:
  x ← π + (x − π)e^{−r},  λ ← λ + r·φ(leak·r)(A x̄(π(λ), r) − b − leak·λ) — with leak = 0 this
  integrates λ exactly along the frozen-π path. First order.
- ``euler``: explicit Euler on both, x ← x + r(π − x), λ ← λ + r(Ax − b − leak·λ) (old x).
- ``rk4``: classical Runge–Kutta on (*) (4th order where the projection is smooth).

Every integrator has the QP optimum as an exact fixed point (x = π, Ax = b make every update
vanish), so sub-stepping changes the transient, never the converged answer.

Box: after every sub-step x is clipped to [min(x_old, lb), max(x_old, ub)]. For ``expmid`` and
``expeuler`` (and ``euler``, ``rk4`` with h ≤ ε, where their weights are non-negative) the update
is a convex combination of x_old and points of the box, so the clip only removes rounding: x, once in the box, stays in it exactly. A state outside the box
(when the box moves or shrinks between steps: the escape-velocity box depends on θ) is never
pushed further out, but it is *not* forced in — it relaxes towards the box with e^{−t/ε}, as the
continuous network does. ``project_state = true`` clips the carried state into the new box at
the start of each step (a departure from the printed network; off by default).

Status: ``optimal`` when ‖Ax − b‖∞ ≤ check_tol and the box violation ≤ check_tol at the end of the
period, else ``inaccurate``. ``iterations`` = sub-steps done.

**Wind-up and its remedy.** When the step QP is infeasible, b ∉ A(Ω), the residual never vanishes
and λ integrates it without bound (NOTES.md). Two optional remedies, both off by default so the
chapter's network is shown as it is:

- ``lambda_leak`` = ℓ > 0: ε λ̇ = Ax − b − ℓλ. The fixed point becomes the KKT point of
  min xᵀDx + qᵀx + ‖Ax − b‖²/ℓ over the box — the relaxed problem of :mod:`forceqp.problem` with
  ρ = 1/ℓ — so λ stays bounded (‖λ‖∞ ≤ max_{x∈Ω}‖Ax − b‖∞/ℓ, and it settles within ~5ε/ℓ) at
  the price of an equality error ℓ·λ on feasible steps too.
- ``lambda_clamp`` = c > 0: after each sub-step λ is clipped to [−c, c] per entry (0 or inf: off).
  Feasible steps whose optimal |λ| < c are unaffected.

On an LP-certified infeasible 6-row problem held for 2 s: without remedy ‖λ‖∞ = 8.0e3 at 1 s and
1.6e4 at 2 s (linear growth); with ℓ = 0.05 it settles at 318; with c = 20 it stays at 20.

``rnn-converged`` (:class:`RNNConvergedBackend`, ``is_qp_solver = True``): the limit of the
network, integrated each step until the KKT residual max(‖Ax − b‖∞, box violation,
‖x − P_Ω(−D⁻¹(q/2 + Aᵀλ))‖∞) ≤ ``tol`` (default 1e-8, 1e-10 in the high profile; cheap, so tighter
than check_tol) or ``max_substeps`` is reached (status ``iteration_limit``). Because the fixed
point does not depend on ε (Theorem 3.1), it runs in pseudo-time τ = t/ε with a large step
Δτ = ``pseudo_step`` and, with ``precondition`` (default on), replaces ε λ̇ = Ax − b by
ε λ̇ = M(Ax − b), M = (A D⁻¹ Aᵀ + δI)⁻¹: this is the chapter's network for the equivalent
constraint M^{1/2}A x = M^{1/2}b (same fixed point; Theorem 3.1 applies to it) and makes every
singular value of M^{1/2}AD^{-1/2} ≤ 1, removing the slow mode ε/σ² of a near-singular Ĵ.
Sub-step: x ← π + (x − π)e^{−Δτ}, then λ ← λ + Δτ·M(Ax − b) with the new x. Every ``check_every``
sub-steps it also tests the Farkas certificate of infeasibility d = −M(Ax − b):
dᵀb − max_{x∈Ω} dᵀAx > 1e-9‖d‖₂(1 + ‖b‖∞) proves b ∉ A(Ω) (status ``infeasible``). The state is
warm-started from the previous step (``warm_start``), clipped into the new box; after a step
that did not converge λ is reset to 0 so wind-up does not carry over. Convergence is linear and
fast when the optimum is non-degenerate (≈ 50 sub-steps from a cold start on random iiwa
problems); where strict complementarity fails or the free columns of A lose rank (6-row task
with bounds active) it is slow: 8 of 300 random ``active`` problems hit 20000 sub-steps
(``iteration_limit``; the loop then falls back). The relaxed variant with large ρ is slow in the
same way when bounds are active (its slack mode has σ² ~ 1/ρ).
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import qpsolvers
from numba import njit

from ..errors import SettingError
from .base import Backend, StepSolution, Status, positive_diagonal

#: Default sub-step as a fraction of ε: h = ε/80 (module docstring: closed-loop convergence).
H_OVER_EPS = 1.0 / 80.0

INTEGRATORS: dict[str, int] = {"expeuler": 0, "euler": 1, "rk4": 2, "expmid": 3}

# Kernel return codes.
_OK, _BAD_DATA, _BAD_P, _BAD_BOX, _BAD_STATE = 0, 1, 2, 3, 4
_CONVERGED, _ITER_LIMIT, _INFEASIBLE = 0, 5, 6
_MESSAGES = {
    _BAD_DATA: "non-finite entry in A, b or q",
    _BAD_P: "P must be diagonal with finite positive diagonal entries",
    _BAD_BOX: "box bounds must satisfy lb <= ub (no NaN, lb < inf, ub > -inf)",
    _BAD_STATE: "the network state became non-finite (overflow); state reset",
}

# Indices of the scalar results the kernels write into ``out``.
_EQ, _BOX, _STAT, _LAMINF = 0, 1, 2, 3


# ---------------------------------------------------------------------------------------
# numba kernels (all arrays preallocated by the backend; no allocation inside)
# ---------------------------------------------------------------------------------------

@njit(cache=True)
def _prepare(P, q, A, b, lb, ub, dinv, qh):  # pragma: no cover - compiled
    """Validate the data; dinv = D⁻¹ = 2/diag(P), qh = q/2. Returns a code."""
    n = P.shape[0]
    m = A.shape[0]
    if not positive_diagonal(P, dinv):
        return _BAD_P
    for i in range(n):
        dinv[i] = 2.0 / dinv[i]
        if not math.isfinite(q[i]):
            return _BAD_DATA
        qh[i] = 0.5 * q[i]
        lo = lb[i]
        hi = ub[i]
        if not (lo <= hi) or lo == np.inf or hi == -np.inf:
            return _BAD_BOX
    for k in range(m):
        if not math.isfinite(b[k]):
            return _BAD_DATA
        for i in range(n):
            if not math.isfinite(A[k, i]):
                return _BAD_DATA
    return _OK


@njit(cache=True)
def _project(A, lam, dinv, qh, lb, ub, out):  # pragma: no cover - compiled
    """out = P_Ω(−D⁻¹(q/2 + Aᵀλ))."""
    n = out.shape[0]
    m = lam.shape[0]
    for i in range(n):
        s = qh[i]
        for k in range(m):
            s += A[k, i] * lam[k]
        v = -dinv[i] * s
        if v < lb[i]:
            v = lb[i]
        elif v > ub[i]:
            v = ub[i]
        out[i] = v


@njit(cache=True)
def _box_hull(x, xold, lb, ub):  # pragma: no cover - compiled
    """Clip x to [min(x_old, lb), max(x_old, ub)] (rounding guard of the convex update)."""
    for i in range(x.shape[0]):
        lo = lb[i] if lb[i] < xold[i] else xold[i]
        hi = ub[i] if ub[i] > xold[i] else xold[i]
        if x[i] < lo:
            x[i] = lo
        elif x[i] > hi:
            x[i] = hi


@njit(cache=True)
def _clamp_lambda(lam, c):  # pragma: no cover - compiled
    if c > 0.0 and c < np.inf:
        for k in range(lam.shape[0]):
            if lam[k] > c:
                lam[k] = c
            elif lam[k] < -c:
                lam[k] = -c


@njit(cache=True)
def _rhs(A, b, x, lam, leak, dinv, qh, lb, ub, fx, fl):  # pragma: no cover - compiled
    """(*) in pseudo-time: fx = P_Ω(·) − x, fl = Ax − b − leak·λ."""
    _project(A, lam, dinv, qh, lb, ub, fx)
    n = x.shape[0]
    for i in range(n):
        fx[i] -= x[i]
    for k in range(lam.shape[0]):
        s = -b[k] - leak * lam[k]
        for i in range(n):
            s += A[k, i] * x[i]
        fl[k] = s


@njit(cache=True)
def _finish(P, q, A, b, lb, ub, x, lam, dinv, qh, pi, y, z, out):  # pragma: no cover
    """Residuals into out, y = 2λ, z = −(Px + q + Aᵀy); returns _BAD_STATE if not finite."""
    n = x.shape[0]
    m = lam.shape[0]
    for i in range(n):
        if not math.isfinite(x[i]):
            return _BAD_STATE
    laminf = 0.0
    for k in range(m):
        if not math.isfinite(lam[k]):
            return _BAD_STATE
        a = abs(lam[k])
        if a > laminf:
            laminf = a
        y[k] = 2.0 * lam[k]
    eq = 0.0
    for k in range(m):
        s = -b[k]
        for i in range(n):
            s += A[k, i] * x[i]
        a = abs(s)
        if a > eq:
            eq = a
    _project(A, lam, dinv, qh, lb, ub, pi)
    stat = 0.0
    box = 0.0
    for i in range(n):
        a = abs(x[i] - pi[i])
        if a > stat:
            stat = a
        v = lb[i] - x[i]
        if v > box:
            box = v
        v = x[i] - ub[i]
        if v > box:
            box = v
        s = P[i, i] * x[i] + q[i]
        for k in range(m):
            s += A[k, i] * y[k]
        z[i] = -s
    out[_EQ] = eq
    out[_BOX] = box
    out[_STAT] = stat
    out[_LAMINF] = laminf
    return _OK


@njit(cache=True)
def _integrate(P, q, A, b, lb, ub, x, lam, nsub, r, method, leak, clamp,
               wn, wm, y, z, out):  # pragma: no cover - compiled
    """Integrate (*) over nsub sub-steps of r = h/ε; state (x, λ) updated in place.

    wn: (8, n) and wm: (6, m) work arrays.
    """
    code = _prepare(P, q, A, b, lb, ub, wn[0], wn[1])
    if code != _OK:
        return code
    dinv = wn[0]
    qh = wn[1]
    pi = wn[2]
    xold = wn[3]
    n = x.shape[0]
    m = lam.shape[0]
    if method == 0:  # exponential Euler, exact flow with frozen projection
        e = math.exp(-r)
        g = -math.expm1(-r) / r
        lz = leak * r
        cl = r * (-math.expm1(-lz) / lz if lz > 0.0 else 1.0)
        xbar = wn[4]
        for _ in range(nsub):
            _project(A, lam, dinv, qh, lb, ub, pi)
            for i in range(n):
                xi = x[i]
                p = pi[i]
                xold[i] = xi
                xbar[i] = p + (xi - p) * g
                x[i] = p + (xi - p) * e
            _box_hull(x, xold, lb, ub)
            for k in range(m):
                s = -b[k] - leak * lam[k]
                for i in range(n):
                    s += A[k, i] * xbar[i]
                lam[k] += cl * s
            _clamp_lambda(lam, clamp)
    elif method == 3:  # exponential midpoint: the frozen projection taken at a predicted λ(t + h/2)
        e = math.exp(-r)
        g = -math.expm1(-r) / r
        gh = -math.expm1(-0.5 * r) / (0.5 * r)
        lz = leak * r
        cl = r * (-math.expm1(-lz) / lz if lz > 0.0 else 1.0)
        lzh = 0.5 * lz
        clh = 0.5 * r * (-math.expm1(-lzh) / lzh if lzh > 0.0 else 1.0)
        xbar = wn[4]
        lh = wm[0]
        for _ in range(nsub):
            _project(A, lam, dinv, qh, lb, ub, pi)
            for i in range(n):
                xbar[i] = pi[i] + (x[i] - pi[i]) * gh
            for k in range(m):
                s = -b[k] - leak * lam[k]
                for i in range(n):
                    s += A[k, i] * xbar[i]
                lh[k] = lam[k] + clh * s
            _clamp_lambda(lh, clamp)
            _project(A, lh, dinv, qh, lb, ub, pi)
            for i in range(n):
                xi = x[i]
                p = pi[i]
                xold[i] = xi
                xbar[i] = p + (xi - p) * g
                x[i] = p + (xi - p) * e
            _box_hull(x, xold, lb, ub)
            for k in range(m):
                s = -b[k] - leak * lam[k]
                for i in range(n):
                    s += A[k, i] * xbar[i]
                lam[k] += cl * s
            _clamp_lambda(lam, clamp)
    elif method == 1:  # explicit Euler
        fx = wn[4]
        fl = wm[0]
        for _ in range(nsub):
            _rhs(A, b, x, lam, leak, dinv, qh, lb, ub, fx, fl)
            for i in range(n):
                xold[i] = x[i]
                x[i] += r * fx[i]
            _box_hull(x, xold, lb, ub)
            for k in range(m):
                lam[k] += r * fl[k]
            _clamp_lambda(lam, clamp)
    else:  # classical RK4
        k1x, k2x, k3x, k4x = wn[4], wn[5], wn[6], wn[7]
        k1l, k2l, k3l, k4l = wm[0], wm[1], wm[2], wm[3]
        xs = pi  # stage state (pi is free here)
        ls = wm[4]
        for _ in range(nsub):
            _rhs(A, b, x, lam, leak, dinv, qh, lb, ub, k1x, k1l)
            for i in range(n):
                xs[i] = x[i] + 0.5 * r * k1x[i]
            for k in range(m):
                ls[k] = lam[k] + 0.5 * r * k1l[k]
            _rhs(A, b, xs, ls, leak, dinv, qh, lb, ub, k2x, k2l)
            for i in range(n):
                xs[i] = x[i] + 0.5 * r * k2x[i]
            for k in range(m):
                ls[k] = lam[k] + 0.5 * r * k2l[k]
            _rhs(A, b, xs, ls, leak, dinv, qh, lb, ub, k3x, k3l)
            for i in range(n):
                xs[i] = x[i] + r * k3x[i]
            for k in range(m):
                ls[k] = lam[k] + r * k3l[k]
            _rhs(A, b, xs, ls, leak, dinv, qh, lb, ub, k4x, k4l)
            for i in range(n):
                xold[i] = x[i]
                x[i] += r / 6.0 * (k1x[i] + 2.0 * k2x[i] + 2.0 * k3x[i] + k4x[i])
            _box_hull(x, xold, lb, ub)
            for k in range(m):
                lam[k] += r / 6.0 * (k1l[k] + 2.0 * k2l[k] + 2.0 * k3l[k] + k4l[k])
            _clamp_lambda(lam, clamp)
    return _finish(P, q, A, b, lb, ub, x, lam, dinv, qh, pi, y, z, out)


@njit(cache=True)
def _cholesky(K, L):  # pragma: no cover - compiled
    """L Lᵀ = K (lower); returns False on a non-positive pivot."""
    m = K.shape[0]
    for j in range(m):
        s = K[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not (s > 0.0):
            return False
        d = math.sqrt(s)
        L[j, j] = d
        for i in range(j + 1, m):
            t = K[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t / d
        for i in range(j):
            L[i, j] = 0.0
    return True


@njit(cache=True)
def _chol_solve(L, v, tmp):  # pragma: no cover - compiled
    """v ← (L Lᵀ)⁻¹ v in place."""
    m = v.shape[0]
    for i in range(m):
        s = v[i]
        for k in range(i):
            s -= L[i, k] * tmp[k]
        tmp[i] = s / L[i, i]
    for i in range(m - 1, -1, -1):
        s = tmp[i]
        for k in range(i + 1, m):
            s -= L[k, i] * v[k]
        v[i] = s / L[i, i]


@njit(cache=True)
def _converge(P, q, A, b, lb, ub, x, lam, max_sub, dtau, precond, tol, check_every,
              wn, wm, K, L, y, z, out, iters):  # pragma: no cover - compiled
    """Run the (optionally preconditioned) network in pseudo-time to its fixed point."""
    code = _prepare(P, q, A, b, lb, ub, wn[0], wn[1])
    if code != _OK:
        return code
    dinv = wn[0]
    qh = wn[1]
    pi = wn[2]
    xold = wn[3]
    n = x.shape[0]
    m = lam.shape[0]
    dl = wm[0]
    tmp = wm[1]
    # warm start: the carried state, clipped into this step's box
    for i in range(n):
        if not math.isfinite(x[i]):
            x[i] = 0.0
        if x[i] < lb[i]:
            x[i] = lb[i]
        elif x[i] > ub[i]:
            x[i] = ub[i]
    for k in range(m):
        if not math.isfinite(lam[k]):
            lam[k] = 0.0
    if precond and m > 0:
        tr = 0.0
        for k in range(m):
            for l in range(m):
                s = 0.0
                for i in range(n):
                    s += A[k, i] * dinv[i] * A[l, i]
                K[k, l] = s
            tr += K[k, k]
        reg = 1e-12 * max(tr / m, 1.0)  # M = (K + δI)⁻¹ ≼ K⁻¹: δ only slows, never destabilises
        ok = False
        for _ in range(20):
            for k in range(m):
                K[k, k] += reg
            if _cholesky(K, L):
                ok = True
                break
            reg *= 100.0
        if not ok:
            return _BAD_DATA
    bmax = 0.0
    for k in range(m):
        if abs(b[k]) > bmax:
            bmax = abs(b[k])
    e = math.exp(-dtau)
    status = _ITER_LIMIT
    it = 0
    while it < max_sub:
        it += 1
        _project(A, lam, dinv, qh, lb, ub, pi)
        for i in range(n):
            xold[i] = x[i]
            x[i] = pi[i] + (x[i] - pi[i]) * e
        _box_hull(x, xold, lb, ub)
        eq = 0.0
        for k in range(m):
            s = -b[k]
            for i in range(n):
                s += A[k, i] * x[i]
            dl[k] = s
            if abs(s) > eq:
                eq = abs(s)
        if precond and m > 0:
            _chol_solve(L, dl, tmp)
        for k in range(m):
            lam[k] += dtau * dl[k]
        if it % check_every == 0 or it == max_sub:
            _project(A, lam, dinv, qh, lb, ub, pi)
            worst = eq
            for i in range(n):
                a = abs(x[i] - pi[i])
                if a > worst:
                    worst = a
                a = lb[i] - x[i]
                if a > worst:
                    worst = a
                a = x[i] - ub[i]
                if a > worst:
                    worst = a
            if worst <= tol:
                status = _CONVERGED
                break
            if not math.isfinite(worst):
                status = _BAD_STATE
                break
            # Farkas certificate with d = −M(Ax − b): dᵀb > max_{x∈Ω} dᵀAx
            dn = 0.0
            db = 0.0
            for k in range(m):
                dn += dl[k] * dl[k]
                db -= dl[k] * b[k]
            if dn > 0.0:
                sup = 0.0
                for i in range(n):
                    s = 0.0
                    for k in range(m):
                        s -= A[k, i] * dl[k]
                    if s > 0.0:
                        sup += s * ub[i]
                    elif s < 0.0:
                        sup += s * lb[i]
                if db - sup > 1e-9 * math.sqrt(dn) * (1.0 + bmax):
                    status = _INFEASIBLE
                    break
    iters[0] = it
    code = _finish(P, q, A, b, lb, ub, x, lam, dinv, qh, pi, y, z, out)
    if code != _OK:
        return code
    return status


# ---------------------------------------------------------------------------------------
# Python side
# ---------------------------------------------------------------------------------------

class _BadProblem(Exception):
    pass


def _f64(a: Any, ndim: int) -> np.ndarray:
    """``a`` as a C-contiguous float64 array of ``ndim`` dims (the same object when it is one)."""
    if hasattr(a, "toarray"):  # scipy sparse
        a = a.toarray()
    a = np.ascontiguousarray(a, dtype=np.float64)
    if a.ndim != ndim:
        a = a.reshape(-1) if ndim == 1 else a.reshape(1, -1)
    return a


class _NetworkBase(Backend):
    """State handling shared by the RNN backends: buffers, (x, λ), set_state, reset."""

    is_qp_solver = False

    def __init__(self, profile: str = "default", **settings: Any) -> None:
        super().__init__(profile, **settings)
        self._n = -1
        self._m = -1
        self._src: tuple = ()
        self._arr: tuple = ()
        self._x0: np.ndarray | None = None
        self._lam0: np.ndarray | None = None
        self._x = np.zeros(0)
        self._lam = np.zeros(0)

    # -- state ---------------------------------------------------------------------
    def set_state(self, omega: np.ndarray, lam: np.ndarray | None = None) -> None:
        """Set the network state: ω (the first len(omega) variables; others, e.g. slacks, 0)
        and optionally the chapter's λ (else λ is kept, or 0 before the first solve).

        The state set here is also the one :meth:`reset` returns to (the simulator passes
        ω = θ̇0 at the start of a run).
        """
        w = np.array(omega, dtype=float).ravel()
        if not np.all(np.isfinite(w)):
            raise ValueError("set_state: omega must be finite")
        self._x0 = w
        if lam is not None:
            lv = np.array(lam, dtype=float).ravel()
            if not np.all(np.isfinite(lv)):
                raise ValueError("set_state: lam must be finite")
            self._lam0 = lv
        if self._n >= 0:
            self._load_x0()
            if lam is not None:
                self._load_lam0()

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of the current state (x, λ) (λ in the chapter's scaling; y = 2λ)."""
        return self._x.copy(), self._lam.copy()

    def reset(self) -> None:
        """Return to the initial state: x = the set_state ω (else 0), λ = the set_state λ (else 0)."""
        if self._n >= 0:
            self._load_x0()
            self._load_lam0()

    def _load_x0(self) -> None:
        self._x[:] = 0.0
        if self._x0 is not None:
            k = min(self._x0.size, self._n)
            self._x[:k] = self._x0[:k]

    def _load_lam0(self) -> None:
        self._lam[:] = 0.0
        if self._lam0 is not None:
            k = min(self._lam0.size, self._m)
            self._lam[:k] = self._lam0[:k]

    # -- data ----------------------------------------------------------------------
    def _arrays(self, problem: qpsolvers.Problem) -> tuple:
        """(P, q, A, b, lb, ub) as C-contiguous float64, cached while the arrays are the same
        objects (the loop rewrites them in place). Allocates on a shape change."""
        o = self._src
        if (o and problem.P is o[0] and problem.A is o[2] and problem.b is o[3]
                and problem.lb is o[4] and problem.ub is o[5] and problem.q is o[1]):
            return self._arr
        src = (problem.P, problem.q, problem.A, problem.b, problem.lb, problem.ub)
        if getattr(problem, "G", None) is not None:
            raise _BadProblem("inequality constraints G x <= h are not supported by this backend")
        if problem.P is None:
            raise _BadProblem("P is required")
        P = np.ascontiguousarray(problem.P.toarray() if hasattr(problem.P, "toarray") else problem.P,
                                 dtype=np.float64)
        if P.ndim != 2 or P.shape[0] != P.shape[1] or P.shape[0] < 1:
            raise _BadProblem(f"P must be square, got shape {P.shape}")
        n = P.shape[0]
        q = np.zeros(n) if problem.q is None else _f64(problem.q, 1)
        if problem.A is None:
            A, b = np.zeros((0, n)), np.zeros(0)
        else:
            A = _f64(problem.A, 2)
            b = _f64(problem.b, 1) if problem.b is not None else np.zeros(A.shape[0])
        lb = np.full(n, -np.inf) if problem.lb is None else _f64(problem.lb, 1)
        ub = np.full(n, np.inf) if problem.ub is None else _f64(problem.ub, 1)
        m = A.shape[0]
        if q.shape != (n,) or A.shape[1] != n or b.shape != (m,) or lb.shape != (n,) or ub.shape != (n,):
            raise _BadProblem(
                f"inconsistent shapes: P {P.shape}, q {q.shape}, A {A.shape}, b {b.shape}, "
                f"lb {lb.shape}, ub {ub.shape}"
            )
        if (n, m) != (self._n, self._m):
            self._allocate(n, m)
        arr = (P, q, A, b, lb, ub)
        # cache only when no array was copied (else in-place rewrites would be missed)
        same = all(a is s for a, s in zip(arr, src) if s is not None)
        self._src = src if same else ()
        self._arr = arr
        return arr

    def _allocate(self, n: int, m: int) -> None:
        self._n, self._m = n, m
        self._x = np.zeros(n)
        self._lam = np.zeros(m)
        self._wn = np.zeros((8, n))
        self._wm = np.zeros((6, m))
        self._y = np.zeros(m)
        self._z = np.zeros(n)
        self._out = np.zeros(4)
        self._load_x0()
        self._load_lam0()

    def _error(self, message: str, n: int, solve_ns: int = 0) -> StepSolution:
        return StepSolution(x=np.zeros(max(n, 0)), status=Status.ERROR, solve_ns=solve_ns,
                            info={"error": message})

    def _n_of(self, problem: qpsolvers.Problem) -> int:
        try:
            return int(np.shape(problem.P)[0])
        except Exception:  # noqa: BLE001
            return 0


class RNNBackend(_NetworkBase):
    """The chapter's RNN (3.11a,b) running beside the robot, one control period per solve.

    See the module docstring for the dynamics (*), the integrators, the box guarantee and the
    wind-up remedies. Settings:

    - ``dt`` (s, 0.001), ``epsilon`` (s, 0.002): control period and network time constant ε;
      :meth:`bind_loop` overrides them unless given here.
    - ``substeps`` (40): sub-steps per period; when not given, ⌈dt/(ε/80)⌉ (h = ε/80).
    - ``integrator`` ("expmid" (default) | "expeuler" | "euler" | "rk4").
    - ``lambda_leak`` (0.0: off), ``lambda_clamp`` (inf: off; 0 also means off).
    - ``project_state`` (false): clip the carried ω into each new box first.
    """

    name = "rnn"
    is_qp_solver = False
    SETTINGS = {
        "dt": 0.001,
        "epsilon": 0.002,
        "substeps": 40,
        "integrator": "expmid",
        "lambda_leak": 0.0,
        "lambda_clamp": math.inf,
        "project_state": False,
    }

    def __init__(self, profile: str = "default", **settings: Any) -> None:
        super().__init__(profile, **settings)
        s = self.settings
        if s["integrator"] not in INTEGRATORS:
            raise SettingError(
                f"setting 'integrator' of solver '{self.name}' must be one of "
                f"{', '.join(INTEGRATORS)}, got {s['integrator']!r}"
            )
        if not s["lambda_leak"] >= 0.0:
            raise SettingError(f"setting 'lambda_leak' of solver '{self.name}' must be >= 0")
        if math.isnan(s["lambda_clamp"]) or s["lambda_clamp"] < 0.0:
            raise SettingError(f"setting 'lambda_clamp' of solver '{self.name}' must be >= 0 (0 or inf: off)")
        self._method = INTEGRATORS[s["integrator"]]
        self._leak = float(s["lambda_leak"])
        self._clamp = float(s["lambda_clamp"])
        self._project_state = bool(s["project_state"])
        self._configure(s["dt"], s["epsilon"])

    def _configure(self, dt: float, epsilon: float) -> None:
        if not (dt > 0.0 and math.isfinite(dt)):
            raise SettingError(f"setting 'dt' of solver '{self.name}' must be > 0, got {dt!r}")
        if not (epsilon > 0.0 and math.isfinite(epsilon)):
            raise SettingError(f"setting 'epsilon' of solver '{self.name}' must be > 0, got {epsilon!r}")
        self.dt = float(dt)
        self.epsilon = float(epsilon)
        if "substeps" in self.user_settings:
            sub = int(self.settings["substeps"])
            if sub < 1:
                raise SettingError(f"setting 'substeps' of solver '{self.name}' must be >= 1")
        else:
            sub = max(1, math.ceil(dt / (H_OVER_EPS * epsilon) - 1e-9))
        self.substeps = sub
        #: h/ε of one sub-step
        self.h_over_eps = self.dt / (sub * self.epsilon)

    def bind_loop(self, dt: float, epsilon: float) -> None:
        """Adopt the loop's dt and ε (unless given as settings) and re-derive ``substeps``."""
        self._configure(self.settings["dt"] if "dt" in self.user_settings else dt,
                        self.settings["epsilon"] if "epsilon" in self.user_settings else epsilon)

    def solve(self, problem: qpsolvers.Problem) -> StepSolution:
        """Integrate the network over one control period; return ω at its end."""
        t0 = time.perf_counter_ns()
        try:
            shape = (self._n, self._m)
            P, q, A, b, lb, ub = self._arrays(problem)
        except _BadProblem as exc:
            return self._error(str(exc), self._n_of(problem))
        except Exception as exc:  # noqa: BLE001 - bad input must not crash the loop
            return self._error(f"bad problem data: {exc}", self._n_of(problem))
        setup_ns = 0
        if shape != (self._n, self._m):
            self._warm_kernel(P, q, A, b, lb, ub)
            setup_ns = time.perf_counter_ns() - t0
        x, lam = self._x, self._lam
        try:
            if self._project_state:
                np.clip(x, lb, ub, out=x)
            t1 = time.perf_counter_ns()
            code = _integrate(P, q, A, b, lb, ub, x, lam, self.substeps, self.h_over_eps,
                              self._method, self._leak, self._clamp,
                              self._wn, self._wm, self._y, self._z, self._out)
            solve_ns = time.perf_counter_ns() - t1
        except Exception as exc:  # noqa: BLE001
            return self._error(f"rnn kernel failed: {exc}", self._n)
        if code != _OK:
            if code == _BAD_STATE:
                self.reset()
            return self._error(_MESSAGES[code], self._n, solve_ns)
        out = self._out
        tol = self.check_tol
        ok = out[_EQ] <= tol and out[_BOX] <= tol
        return StepSolution(
            x=x.copy(), status=Status.OPTIMAL if ok else Status.INACCURATE,
            iterations=self.substeps, y=self._y.copy(), z_box=self._z.copy(),
            solve_ns=solve_ns, setup_ns=setup_ns,
            info={"eq_residual": float(out[_EQ]), "box_violation": float(out[_BOX]),
                  "stationarity": float(out[_STAT]), "lambda_inf": float(out[_LAMINF])},
        )

    def _warm_kernel(self, P, q, A, b, lb, ub) -> None:
        """Compile / load the kernel for these shapes outside the timed call (0 sub-steps)."""
        _integrate(P.copy(), q.copy(), A.copy(), b.copy(), lb.copy(), ub.copy(),
                   np.zeros(self._n), np.zeros(self._m), 0, self.h_over_eps, self._method, 0.0,
                   math.inf, self._wn.copy(), self._wm.copy(), self._y.copy(), self._z.copy(),
                   self._out.copy())


class RNNConvergedBackend(_NetworkBase):
    """The RNN integrated to its fixed point each step: the QP optimum (Theorem 3.1).

    Settings: ``tol`` (1e-8; high profile 1e-10) on max(‖Ax − b‖∞, box violation,
    ‖x − P_Ω(−D⁻¹(q/2 + Aᵀλ))‖∞); ``max_substeps`` (20000); ``pseudo_step`` Δτ = h/ε (1.0);
    ``precondition`` (true); ``check_every`` (5 sub-steps); ``warm_start`` (true).
    See the module docstring.
    """

    name = "rnn-converged"
    is_qp_solver = True
    SETTINGS = {
        "tol": 1e-8,
        "max_substeps": 20000,
        "pseudo_step": 1.0,
        "precondition": True,
        "check_every": 5,
        "warm_start": True,
    }
    PROFILE_SETTINGS = {"high": {"tol": 1e-10}}

    def __init__(self, profile: str = "default", **settings: Any) -> None:
        super().__init__(profile, **settings)
        s = self.settings
        if not s["tol"] > 0.0:
            raise SettingError(f"setting 'tol' of solver '{self.name}' must be > 0")
        if s["max_substeps"] < 1 or s["check_every"] < 1:
            raise SettingError(f"settings 'max_substeps' and 'check_every' of solver '{self.name}' must be >= 1")
        if not (s["pseudo_step"] > 0.0 and math.isfinite(s["pseudo_step"])):
            raise SettingError(f"setting 'pseudo_step' of solver '{self.name}' must be > 0")
        self._iters = np.zeros(1, dtype=np.int64)

    def _allocate(self, n: int, m: int) -> None:
        super()._allocate(n, m)
        self._K = np.zeros((m, m))
        self._L = np.zeros((m, m))

    def solve(self, problem: qpsolvers.Problem) -> StepSolution:
        """Integrate the network in pseudo-time until the KKT residual is below ``tol``."""
        t0 = time.perf_counter_ns()
        try:
            shape = (self._n, self._m)
            P, q, A, b, lb, ub = self._arrays(problem)
        except _BadProblem as exc:
            return self._error(str(exc), self._n_of(problem))
        except Exception as exc:  # noqa: BLE001
            return self._error(f"bad problem data: {exc}", self._n_of(problem))
        setup_ns = 0
        if shape != (self._n, self._m):
            self._warm_kernel(P, q, A, b, lb, ub)
            setup_ns = time.perf_counter_ns() - t0
        s = self.settings
        x, lam = self._x, self._lam
        if not s["warm_start"]:
            x[:] = 0.0
            lam[:] = 0.0
        try:
            t1 = time.perf_counter_ns()
            code = _converge(P, q, A, b, lb, ub, x, lam, s["max_substeps"], s["pseudo_step"],
                             s["precondition"], s["tol"], s["check_every"], self._wn, self._wm,
                             self._K, self._L, self._y, self._z, self._out, self._iters)
            solve_ns = time.perf_counter_ns() - t1
        except Exception as exc:  # noqa: BLE001
            return self._error(f"rnn-converged kernel failed: {exc}", self._n)
        if code in _MESSAGES:
            if code == _BAD_STATE:
                self.reset()
            return self._error(_MESSAGES[code], self._n, solve_ns)
        out = self._out
        status = {_CONVERGED: Status.OPTIMAL, _ITER_LIMIT: Status.ITERATION_LIMIT,
                  _INFEASIBLE: Status.INFEASIBLE}[code]
        sol = StepSolution(
            x=x.copy(), status=status, iterations=int(self._iters[0]),
            y=self._y.copy(), z_box=self._z.copy(), solve_ns=solve_ns, setup_ns=setup_ns,
            info={"eq_residual": float(out[_EQ]), "box_violation": float(out[_BOX]),
                  "stationarity": float(out[_STAT]), "lambda_inf": float(out[_LAMINF])},
        )
        if status is not Status.OPTIMAL:
            lam[:] = 0.0  # no wind-up carried into the next step
        return sol

    def _warm_kernel(self, P, q, A, b, lb, ub) -> None:
        _converge(P.copy(), q.copy(), A.copy(), b.copy(), lb.copy(), ub.copy(),
                  np.zeros(self._n), np.zeros(self._m), 1, 1.0, True, 1.0, 1,
                  self._wn.copy(), self._wm.copy(), self._K.copy(), self._L.copy(),
                  self._y.copy(), self._z.copy(), self._out.copy(), self._iters.copy())
