"""The step QP's objective as a part: which ½ ωᵀ P ω + qᵀ ω the controller minimises.

The chapter's (3.6) minimises ωᵀω ("kinematic energy"); its Remark 3.2 leaves the objective to
the designer ("this function can be defined according to the designer's preferences or actual
requirements"). ``[controller] objective`` picks one of :data:`OBJECTIVES`:

==================  ===========================================  ===========================
name                objective f(ω) (up to a constant)            P, q
==================  ===========================================  ===========================
``velocity``        ωᵀω, the chapter's (3.6) (default)           2 I, 0
``kinetic``         ½ ωᵀ M(θ) ω, the arm's kinetic energy        M(θ), 0
``repetitive``      ½ ‖ω + κ (θ − θ0)‖²                          I, κ (θ − θ0)
``manipulability``  ωᵀω − κ ∇_θ w(θ)ᵀ ω,  w = √det(J Jᵀ)          2 I, −κ ∇_θ w(θ)
``weighted``        Σ_i w_i ω_i²                                 2 diag(w), 0
==================  ===========================================  ===========================

Scaling convention: P and q are such that ½ ωᵀ P ω + qᵀ ω is exactly the stated f(ω) (minus
its constant), in qpsolvers' form ``min ½ xᵀ P x + qᵀ x``; so ``velocity`` keeps today's
P = 2 I and ``weighted`` with every w_i = 1 is ``velocity``. κ is ``[controller]
objective_gain`` (1/s for ``repetitive``), w ``[controller] joint_weights``. Each objective
writes only the joint block P[:n, :n] and q[:n] of the step problem
(:mod:`forceqp.control.problem`): the relaxed problem keeps its slack block diag(2ρ I).

An objective is built once per controller (:func:`make`), told the start θ0 by :meth:`Objective.start`
(which also writes its constant P, q) and rewrites its changing parts in place each step in
:meth:`Objective.update` (called after the controller's kinematics pass at θ_k): no allocation
in the loop. ``velocity`` writes nothing at all, so the chapter's problems stay bit for bit
those of P = 2 I, q = 0.
"""

from __future__ import annotations

import math
from typing import ClassVar

import numpy as np
from numba import njit

from ..errors import UnknownNameError
from ..robots.base import RobotModel
from ..robots.dynamics import MassMatrix


class Objective:
    """One objective (module docstring). Subclasses set :attr:`name` and :attr:`math` (the
    one-line summary ``forceqp objectives`` prints) and override :meth:`start`/:meth:`update`.

    Args:
        robot: the controller's own model of the arm.
        params0: the controller's initial estimate p̂(0) of its kinematic parameters.
        gain: κ (``objective_gain``).
        weights: w (``joint_weights``), one per joint, or None.
    """

    name: ClassVar[str] = ""
    math: ClassVar[str] = ""
    #: P and q do not depend on θ (written once by :meth:`start`)
    constant: ClassVar[bool] = True

    def __init__(self, robot: RobotModel, params0: np.ndarray, gain: float = 1.0,
                 weights: np.ndarray | None = None) -> None:
        self.robot, self.n = robot, robot.n
        self.gain = float(gain)

    def start(self, theta0: np.ndarray, P: np.ndarray, q: np.ndarray) -> None:
        """The run starts at θ0: write the constant parts of P (n×n) and q (n)."""

    def update(self, theta: np.ndarray, params_hat: np.ndarray, P: np.ndarray, q: np.ndarray) -> None:
        """Rewrite P, q at θ (the robot model's last :meth:`~RobotModel.update` was at θ) with
        the current estimate p̂."""


class Velocity(Objective):
    """The chapter's (3.6): f(ω) = ωᵀω, P = 2 I, q = 0 — the step problem's own defaults,
    written by :class:`~forceqp.control.problem.StepProblemBuffer`; this objective writes nothing.

    Source: the chapter, eq. (3.6) and (3.10).
    """

    name = "velocity"
    math = "ωᵀω (the chapter's 3.6): P = 2I, q = 0"


class Weighted(Objective):
    """f(ω) = Σ_i w_i ω_i² = ωᵀ W ω with W = diag(w), w_i > 0 (``joint_weights``): P = 2 W, q = 0.

    The classical weighted least-norm resolution (Whitney 1969; Chan and Dubey, IEEE T-RA 11(2),
    1995, with a constant W): a heavy weight makes a joint move less. Every w_i = 1 gives the
    chapter's (3.6).
    """

    name = "weighted"
    math = "Σ w_i ω_i² (joint_weights w): P = 2 diag(w), q = 0"

    def __init__(self, robot: RobotModel, params0: np.ndarray, gain: float = 1.0,
                 weights: np.ndarray | None = None) -> None:
        super().__init__(robot, params0, gain, weights)
        if weights is None:
            raise ValueError("objective 'weighted' needs joint_weights (one positive weight per joint)")
        w = np.asarray(weights, float)
        if w.shape != (self.n,) or not np.all(np.isfinite(w)) or not np.all(w > 0):
            raise ValueError(f"joint_weights must be {self.n} finite numbers > 0, got {w.tolist()}")
        self.weights = w.copy()

    def start(self, theta0: np.ndarray, P: np.ndarray, q: np.ndarray) -> None:
        P[:] = 0.0
        for i in range(self.n):
            P[i, i] = 2.0 * self.weights[i]
        q[:] = 0.0


class Kinetic(Objective):
    """f(ω) = ½ ωᵀ M(θ) ω, the arm's kinetic energy at the commanded velocity: P = M(θ), q = 0.

    M(θ) is the joint-space mass matrix of the controller's model of the arm with its initial
    estimate p̂(0) (:class:`~forceqp.robots.dynamics.MassMatrix`: Pinocchio's CRBA on
    ``robot.pinocchio_model(p̂(0))``, built once, its data reused, the result symmetrised in place
    into P). The chapter calls ωᵀω the "kinematic energy" (3.6); this is the physical one, the
    inertia-weighted least-norm resolution of Khatib (IJRR 1987's dynamically consistent
    inverse, W = M) and of Whitney's weighted pseudo-inverse.
    """

    name = "kinetic"
    math = "½ ωᵀ M(θ) ω, the arm's kinetic energy (Pinocchio's CRBA): P = M(θ), q = 0"
    constant = False

    def __init__(self, robot: RobotModel, params0: np.ndarray, gain: float = 1.0,
                 weights: np.ndarray | None = None) -> None:
        super().__init__(robot, params0, gain, weights)
        self.mass = MassMatrix(robot, np.asarray(params0, float))

    def start(self, theta0: np.ndarray, P: np.ndarray, q: np.ndarray) -> None:
        q[:] = 0.0
        self.mass.compute(theta0, P)

    def update(self, theta: np.ndarray, params_hat: np.ndarray, P: np.ndarray, q: np.ndarray) -> None:
        self.mass.compute(theta, P)


@njit(cache=True)
def _repetitive_q(theta, theta0, kappa, q):
    for i in range(theta.shape[0]):
        q[i] = kappa * (theta[i] - theta0[i])


class Repetitive(Objective):
    """f(ω) = ½ ‖ω + κ (θ − θ0)‖², κ = ``objective_gain`` (1/s), θ0 the run's start:
    P = I, q = κ (θ − θ0).

    The repetitive-motion (drift-free) criterion of Zhang, Wang and Xia (IEEE T-SMC B 2009,
    "repetitive motion planning of redundant manipulators"): without a task the minimiser is
    ω = −κ (θ − θ0), a first-order return of every joint to its start, so a closed path is
    tracked with closed joint paths.
    """

    name = "repetitive"
    math = "½‖ω + κ(θ − θ0)‖² (κ = objective_gain 1/s, θ0 the start): P = I, q = κ(θ − θ0)"
    constant = False

    def __init__(self, robot: RobotModel, params0: np.ndarray, gain: float = 1.0,
                 weights: np.ndarray | None = None) -> None:
        super().__init__(robot, params0, gain, weights)
        self.theta0 = np.zeros(self.n)

    def start(self, theta0: np.ndarray, P: np.ndarray, q: np.ndarray) -> None:
        self.theta0[:] = theta0
        P[:] = 0.0
        for i in range(self.n):
            P[i, i] = 1.0
        q[:] = 0.0

    def update(self, theta: np.ndarray, params_hat: np.ndarray, P: np.ndarray, q: np.ndarray) -> None:
        _repetitive_q(theta, self.theta0, self.gain, q)


@njit(cache=True)
def _cross_into(a0, a1, a2, b0, b1, b2, out, r):
    out[r] = a1 * b2 - a2 * b1
    out[r + 1] = a2 * b0 - a0 * b2
    out[r + 2] = a0 * b1 - a1 * b0


@njit(cache=True)
def manipulability_gradient(J, revolute, rows, grad, H, A, B):
    """w = √det(J_t J_tᵀ) of the task rows J_t = J[:rows] of the world-aligned 6×n Jacobian J
    (rows 0–2 linear at the tool point, 3–5 angular), and ∇_θ w written into ``grad``; returns w.

    With A = J_t J_tᵀ, d det A = det A · tr(A⁻¹ dA) and dA = dJ J_tᵀ + J_t dJᵀ give

        ∂w/∂θ_k = w · tr(A⁻¹ (∂J_t/∂θ_k) J_tᵀ) = w · Σ_{c,b} (∂J_t/∂θ_k)[c, b] (A⁻¹ J_t)[c, b].

    The Jacobian's derivative is exact from J itself (a serial chain's kinematic Hessian; z_k
    the axis of revolute joint k, the angular column J_ang,k; J_lin,k = z_k for a prismatic one):
    column j of ∂J/∂θ_k is [z_k × J_lin,j; z_k × J_ang,j] for a revolute k ≤ j,
    [z_j × J_lin,k; 0] for k > j and a revolute j, and 0 otherwise (a prismatic k ≤ j translates
    joint j's frame and the tool together; a prismatic j's axis does not move with later joints).

    A singular A (a Cholesky pivot ≤ 1e-300) gives w = 0 and a zero gradient. Work arrays:
    H (6, n), A (rows, rows), B (rows, n).
    """
    n = J.shape[1]
    m = rows
    for a in range(m):
        for c in range(m):
            s = 0.0
            for j in range(n):
                s += J[a, j] * J[c, j]
            A[a, c] = s
    # Cholesky A = L Lᵀ in place (lower), det A = Π L_ii²
    logdet = 0.0
    for c in range(m):
        s = A[c, c]
        for k in range(c):
            s -= A[c, k] * A[c, k]
        if s <= 1e-300:
            for k in range(n):
                grad[k] = 0.0
            return 0.0
        d = math.sqrt(s)
        A[c, c] = d
        logdet += 2.0 * math.log(d)
        for r in range(c + 1, m):
            s = A[r, c]
            for k in range(c):
                s -= A[r, k] * A[c, k]
            A[r, c] = s / d
    w = math.exp(0.5 * logdet)
    # B = A⁻¹ J_t by forward and back substitution, column by column
    for j in range(n):
        for r in range(m):
            s = J[r, j]
            for k in range(r):
                s -= A[r, k] * B[k, j]
            B[r, j] = s / A[r, r]
        for r in range(m - 1, -1, -1):
            s = B[r, j]
            for k in range(r + 1, m):
                s -= A[k, r] * B[k, j]
            B[r, j] = s / A[r, r]
    for k in range(n):
        # H = ∂J/∂θ_k (6 × n)
        for j in range(n):
            if k <= j:
                if revolute[k]:
                    _cross_into(J[3, k], J[4, k], J[5, k], J[0, j], J[1, j], J[2, j], H[:, j], 0)
                    _cross_into(J[3, k], J[4, k], J[5, k], J[3, j], J[4, j], J[5, j], H[:, j], 3)
                else:
                    for r in range(6):
                        H[r, j] = 0.0
            else:
                if revolute[j]:
                    _cross_into(J[3, j], J[4, j], J[5, j], J[0, k], J[1, k], J[2, k], H[:, j], 0)
                else:
                    H[0, j] = 0.0
                    H[1, j] = 0.0
                    H[2, j] = 0.0
                H[3, j] = 0.0
                H[4, j] = 0.0
                H[5, j] = 0.0
        s = 0.0
        for c in range(m):
            for j in range(n):
                s += H[c, j] * B[c, j]
        grad[k] = w * s
    return w


@njit(cache=True)
def _scaled_negative(grad, kappa, q):
    for i in range(grad.shape[0]):
        q[i] = -kappa * grad[i]


class Manipulability(Objective):
    """f(ω) = ωᵀω − κ ∇_θ w(θ)ᵀ ω with Yoshikawa's manipulability w = √det(J Jᵀ) of the task
    Jacobian (the task rows of J(θ, p̂)): P = 2 I, q = −κ ∇_θ w(θ).

    The gradient-projection criterion (Liégeois, IEEE T-SMC 1977; Yoshikawa, IJRR 1985): the
    least-norm velocity plus a step up the manipulability gradient in the task's null space
    (the chapter's review, [32]). ∇_θ w is exact (:func:`manipulability_gradient`), from the
    controller's own 6-row Jacobian with its current estimate p̂. κ = ``objective_gain``.
    """

    name = "manipulability"
    math = "ωᵀω − κ ∇w(θ)ᵀω, w = √det(J Jᵀ) (κ = objective_gain): P = 2I, q = −κ∇w"
    constant = False

    def __init__(self, robot: RobotModel, params0: np.ndarray, gain: float = 1.0,
                 weights: np.ndarray | None = None, rows: int = 6) -> None:
        super().__init__(robot, params0, gain, weights)
        n = self.n
        self.rows = int(rows)
        self._revolute = np.ascontiguousarray(robot.revolute, dtype=np.bool_)
        self._J = np.zeros((6, n))
        self._H = np.zeros((6, n))
        self._A = np.zeros((self.rows, self.rows))
        self._B = np.zeros((self.rows, n))
        self.grad = np.zeros(n)
        #: w(θ) of the last update
        self.value = 0.0

    def evaluate(self, params_hat: np.ndarray) -> float:
        """w and ∇w (into :attr:`grad`) at the robot model's last θ with parameters p̂."""
        self.robot.jacobian_at(params_hat, 6, out=self._J)
        self.value = manipulability_gradient(self._J, self._revolute, self.rows, self.grad,
                                             self._H, self._A, self._B)
        return self.value

    def update(self, theta: np.ndarray, params_hat: np.ndarray, P: np.ndarray, q: np.ndarray) -> None:
        self.evaluate(params_hat)
        _scaled_negative(self.grad, self.gain, q)


#: name → objective class, in the order ``forceqp objectives`` lists them.
OBJECTIVES: dict[str, type[Objective]] = {
    cls.name: cls for cls in (Velocity, Kinetic, Repetitive, Manipulability, Weighted)
}


def available() -> dict[str, str]:
    """Objective name → its one-line math."""
    return {k: cls.math for k, cls in OBJECTIVES.items()}


def get(name: str) -> type[Objective]:
    """The objective class of ``name`` (an unknown name lists the registered ones)."""
    try:
        return OBJECTIVES[name]
    except KeyError:
        raise UnknownNameError("objective", name, OBJECTIVES) from None


def make(name: str, robot: RobotModel, params0: np.ndarray, gain: float = 1.0,
         weights: np.ndarray | None = None, rows: int = 6) -> Objective:
    """Build objective ``name`` for the controller's arm (ValueError for bad parameters, e.g.
    ``kinetic`` on a model without inertias or ``weighted`` without weights)."""
    cls = get(name)
    if cls is Manipulability:
        return Manipulability(robot, params0, gain, weights, rows=rows)
    return cls(robot, params0, gain, weights)
