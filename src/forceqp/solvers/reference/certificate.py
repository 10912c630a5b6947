"""The one KKT certificate of the step QP (3.10), compiled, and the rule that calls a step optimal.

At (x, y, z_box), in the convention P x + q + Aᵀy + z_box = 0 (see :mod:`forceqp.solvers.base`)
with P = diag(d) (a dense P: :func:`.dense.kkt_residuals_dense`, the same parts), the
residuals are (∞-norms)

- stationarity ‖P x + q + Aᵀy + z_box‖,
- primal_eq ‖A x − b‖,
- primal_box max(0, lb − x, x − ub),
- complementarity max_i |z_i|·min(1, δ_i), δ_i the distance of x_i to the bound that the sign
  of z_i declares active (ub_i for z_i > 0, lb_i for z_i < 0; ∞ when that bound is infinite),
- dual_sign max_i |z_i| where the sign of z_i names an infinite bound.

:func:`kkt_residuals` computes them in one pass, with two rounding floors: the dual floor
64 ε maxᵢ(|d_i x_i| + |q_i| + Σ_k |A_ki y_k|), the rounding of the stationarity sum, and the
primal floor 64 ε (‖b‖∞ + max_k Σ_i |A_ki x_i|), the rounding of A x − b. A step is
certified optimal (:func:`certified`) when the dual parts are within cert_tol + dual floor,
‖A x − b‖∞ within cert_tol·(1 + ‖b‖∞) + primal floor, the box within cert_tol and, in any
case, both primal parts within the profile's check tolerance: huge multipliers (b near the boundary of A·box) raise the dual floor, never
the tolerance on A x = b.
"""

from __future__ import annotations

import numpy as np
from numba import njit

EPS64 = 64.0 * 2.220446049250313e-16

#: names of the entries of ``parts`` (the order :func:`kkt_residuals` writes them in)
PARTS = ("stationarity", "primal_eq", "primal_box", "complementarity", "dual_sign")


@njit(cache=True, error_model="numpy", inline="always")
def kkt_residuals(d, q, A, b, lb, ub, x, y, z, parts):
    """parts[:5] ← the residuals of :data:`PARTS` at (x, y, z); returns (max, dual floor,
    primal floor) (module docstring)."""
    m, n = A.shape
    stat = 0.0
    box = 0.0
    comp = 0.0
    sign = 0.0
    dscale = 0.0
    for i in range(n):
        xi = x[i]
        dx = d[i] * xi
        acc = dx + q[i] + z[i]
        mag = abs(dx) + abs(q[i])
        for k in range(m):
            t = A[k, i] * y[k]
            acc += t
            mag += abs(t)
        dscale = max(dscale, mag)
        stat = max(stat, abs(acc))
        box = max(box, lb[i] - xi, xi - ub[i])
        zi = z[i]
        if zi > 0.0:
            if ub[i] == np.inf:
                sign = max(sign, zi)
                comp = max(comp, zi)
            else:
                comp = max(comp, zi * min(1.0, abs(ub[i] - xi)))
        elif zi < 0.0:
            if lb[i] == -np.inf:
                sign = max(sign, -zi)
                comp = max(comp, -zi)
            else:
                comp = max(comp, -zi * min(1.0, abs(xi - lb[i])))
    eq = 0.0
    pscale = 0.0
    for k in range(m):
        acc = -b[k]
        mag = abs(b[k])
        for i in range(n):
            t = A[k, i] * x[i]
            acc += t
            mag += abs(t)
        eq = max(eq, abs(acc))
        pscale = max(pscale, mag)
    parts[0] = stat
    parts[1] = eq
    parts[2] = box
    parts[3] = comp
    parts[4] = sign
    worst = max(stat, eq, box, comp, sign)
    return worst, EPS64 * dscale, EPS64 * pscale


@njit(cache=True, error_model="numpy", inline="always")
def certified(parts, dual_floor, primal_floor, cert_tol, b_norm, check_tol):
    """The rule of ``optimal``: dual parts ≤ cert_tol + dual floor; ‖A x − b‖∞ ≤
    cert_tol·(1 + ‖b‖∞) + primal floor; box violation ≤ cert_tol; both primal parts ≤
    check_tol."""
    dual = max(parts[0], parts[3], parts[4])
    if not dual <= cert_tol + dual_floor:
        return False
    if not parts[1] <= min(cert_tol * (1.0 + b_norm) + primal_floor, check_tol):
        return False
    return parts[2] <= min(cert_tol, check_tol)
