"""The controller: a sensed state in, a joint-velocity command out (§3.3, one control period).

Per call of :meth:`Controller.step`, at t_k = k dt, from the reading of θ_k, θ̇_k = ω_{k−1}, the
tool's x_k, ẋ_k, R_k and the force reading F_k:

1. adaptation (:mod:`forceqp.adaptation`): Ŵ = [K̂p, K̂d] by (3.11c) on steps in contact
   (a positive reading and s > 0 on the believed plane), p̂ by (3.11d) every step, with
   Y(θ_k, θ̇_k); a non-finite reading skips both (``adapt_skipped``);
2. the reference velocity ẋ̂_r (3.9) from the updated estimates (:mod:`forceqp.admittance`);
3. the escape-velocity box (§3.3.1, :mod:`forceqp.bounds`);
4. the step problem (3.10) with A = J(θ_k, p̂), written in place (:mod:`forceqp.problem`);
5. the backend's solve; for a QP-solver backend whose status is not ``optimal`` or whose
   output fails the controller's own check (‖Aω − b‖∞ or the box violation above the
   profile's check tolerance), the fallback's answer is applied (``fallback = 1``). The
   chapter's methods (rnn, pjmi, pjmi-clip) are applied as they are.

The controller owns the estimates, the reference, the box, the problem, the backend and the
fallback; it knows nothing of the plant. Everything is built once; a step allocates nothing
beyond what the backend returns.
"""

from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np
import qpsolvers

from .. import solvers
from ..adaptation import ForceAdaptation, LengthAdaptation
from ..admittance import AdmittanceReference
from ..bounds import _escape_box
from ..contact import penetration_and_rate
from ..problem import RELAXED_RHO, StepProblemBuffer
from ..robots.base import RobotModel
from ..scenario import ControllerSpec, Scenario
from ..solvers.base import Backend, StepSolution, Status
from ..solvers.check import residuals
from ..solvers.fallback import make_fallback
from ..trajectory import ForceProfile, Path
from .plant import Sensed

#: Loop facts a backend may declare among its settings; the controller fills them in.
LOOP_SETTINGS = ("dt", "epsilon")


def build_backend(solver: str | Backend, profile: str, settings: Mapping[str, Any] | None,
                  dt: float, epsilon: float) -> Backend:
    """A backend by name (loop facts ``dt``, ``epsilon`` passed when it declares them) or as given."""
    if isinstance(solver, Backend):
        return solver
    settings = dict(settings or {})
    declared = solvers.backend_class(solver).SETTINGS
    for key, value in (("dt", dt), ("epsilon", epsilon)):
        if key in declared:
            settings.setdefault(key, value)
    return solvers.make(solver, profile=profile, **settings)


class Controller:
    """The adaptive force controller of the chapter with any backend in the QP's place.

    Args:
        robot: the controller's kinematic model (its own instance).
        params0: initial estimate p̂ of the kinematic parameters.
        plane_point, plane_normal: the believed surface (unit normal towards the tool).
        stiffness0, damping0: initial estimates K̂p (N/m), K̂d (N·s/m).
        path, force: the desired path x_d(t) and force F_d(t).
        config: gains, adaptation rates and ranges (the scenario's ``[controller]``).
        rows: task rows m (6 "pose", 3 "position").
        dt: control period (s).
        backend: the step-QP backend.
        fallback: name or object with ``solve(problem)`` (``"reference"``: the least-squares
            compromise), applied to QP-solver backends' unusable answers.
        relaxed, rho: solve the always-feasible relaxed problem (slack weight ρ).
        params_range: projection box of p̂ as a (2, n_params) array (default: the config's
            ``length_range`` on every parameter).
    """

    def __init__(self, robot: RobotModel, params0: np.ndarray, plane_point: np.ndarray,
                 plane_normal: np.ndarray, stiffness0: float, damping0: float, path: Path,
                 force: ForceProfile, config: ControllerSpec, rows: int, dt: float,
                 backend: Backend, fallback: str | Any = "reference", relaxed: bool = False,
                 rho: float = RELAXED_RHO, params_range: np.ndarray | None = None) -> None:
        self.robot, self.n, self.rows, self.dt = robot, robot.n, rows, float(dt)
        self.config = config
        self.path, self.force_profile = path, force
        self.backend = backend
        self.fallback = make_fallback(fallback, backend.profile) if backend.is_qp_solver else None
        self.buffer = StepProblemBuffer(rows, robot.n, relaxed=relaxed, rho=rho)
        normal = np.asarray(plane_normal, float)
        self.reference = AdmittanceReference(normal, float(normal @ np.asarray(plane_point, float)),
                                             config.tangential_gain, config.orientation_gain, rows)
        self._p0 = np.array(params0, float)
        self._p_range = config.length_range if params_range is None else np.asarray(params_range, float)
        self._w0 = (float(stiffness0), float(damping0))
        self.force_law: ForceAdaptation
        self.param_law: LengthAdaptation
        n = robot.n
        self._Y = np.zeros((3, robot.n_params))
        self._J = np.zeros((rows, n))
        self.lb, self.ub = np.zeros(n), np.zeros(n)
        self.x_d, self.xdot_d = np.zeros(3), np.zeros(3)
        self.R_d = np.eye(3)
        self.force_d = 0.0
        self._k = 0
        # what the last step did (read by the recorder)
        self.problem: qpsolvers.Problem = self.buffer.problem
        self.solution: StepSolution | None = None
        self.eq_residual = self.box_violation = 0.0
        self.fell_back = 0
        self.adapt_skipped = 0
        self._reset_estimates()

    @classmethod
    def from_scenario(cls, scenario: Scenario | str, solver: str | Backend = "reference",
                      profile: str = "default", settings: Mapping[str, Any] | None = None,
                      relaxed: bool = False, rho: float = RELAXED_RHO,
                      fallback: str | Any = "reference", robot: RobotModel | None = None,
                      ) -> "Controller":
        """The scenario's controller (its believed surface, initial estimates and gains)."""
        from .assemble import params_estimate, params_range, robot_model
        from ..scenario import load_scenario

        sc = load_scenario(scenario)
        ct, sf = sc.controller, sc.surface
        backend = build_backend(solver, profile, settings, sc.dt, ct.epsilon)
        robot = robot if robot is not None else robot_model(sc)
        return cls(robot, params_estimate(sc), sf.point, sf.normal, sf.stiffness_estimate,
                   sf.damping_estimate, sc.path, sc.force, ct, sc.rows, sc.dt, backend,
                   fallback=fallback, relaxed=relaxed, rho=rho, params_range=params_range(sc))

    # -- state ----------------------------------------------------------------------------
    def _reset_estimates(self) -> None:
        ct = self.config
        self.force_law = ForceAdaptation(self._w0[0], self._w0[1], ct.gamma_w, ct.stiffness_range,
                                         ct.damping_range)
        self.param_law = LengthAdaptation(self._p0, ct.gamma_a, self._p_range)

    def reset(self, theta0: np.ndarray, rotation_d: np.ndarray | None = None) -> None:
        """Start a run at θ0: estimates back to their initial values, the backend's state
        forgotten, the clock at 0, the desired orientation R_d = R(θ0) (or ``rotation_d``)."""
        self._reset_estimates()
        self.backend.reset()
        if self.fallback is not None and hasattr(self.fallback, "reset"):
            self.fallback.reset()
        self._k = 0
        if rotation_d is None:
            self.robot.update(np.asarray(theta0, float))
            rotation_d = self.robot.rotation()
        self.R_d[:] = rotation_d

    @property
    def kp_hat(self) -> float:
        return float(self.force_law.W[0])

    @property
    def kd_hat(self) -> float:
        return float(self.force_law.W[1])

    @property
    def params_hat(self) -> np.ndarray:
        """p̂ (a live view: it changes with each step)."""
        return self.param_law.a

    # -- one control period ---------------------------------------------------------------
    def step(self, s: Sensed) -> np.ndarray:
        """ω_k for the reading ``s`` (module docstring); a view valid until the next step."""
        ct, robot, ref, dt = self.config, self.robot, self.reference, self.dt
        t = self._k * dt
        self._k += 1
        robot.update(s.theta)
        Y = robot.regressor(s.dtheta, self._Y)
        self.path.evaluate(t, self.x_d, self.xdot_d)
        fd = self.force_profile(t)
        self.force_d = fd
        W = self.force_law.W
        # 1. adaptation
        skipped = 0
        if ct.adapt:
            f = s.force
            if math.isfinite(f):
                pen, pen_rate = penetration_and_rate(ref.offset, ref.n, s.x, s.xdot)
                if f > 0.0 and pen > 0.0:
                    if ct.eta == "printed":
                        eta1 = ref.normal_rate(pen, fd, W[0], W[1])
                    else:
                        eta1 = pen_rate
                    self.force_law.update(pen, eta1, f, dt)
                self.param_law.update(Y, s.xdot, dt)
            else:
                skipped = 1
        self.adapt_skipped = skipped
        # 2-4. reference, box, step problem
        b = ref.compute(s.x, self.x_d, self.xdot_d, s.R, self.R_d, fd, W[0], W[1])
        rb = robot.limits
        _escape_box(s.theta, rb.theta_min, rb.theta_max, rb.dtheta_min, rb.dtheta_max, ct.alpha,
                    self.lb, self.ub)
        robot.jacobian_at(self.param_law.a, self.rows, out=self._J)
        problem = self.buffer.update(self._J, b, self.lb, self.ub)
        # 5. solve, check, fallback
        try:
            sol = self.backend.solve(problem)
        except Exception as exc:  # a backend bug is recorded, not raised into the user's loop
            sol = StepSolution(np.zeros(problem.P.shape[0]), Status.ERROR, info={"error": repr(exc)})
        self.solution = sol
        omega = sol.x[: self.n]
        eqr, boxv = residuals(problem.A, problem.b, problem.lb, problem.ub, sol.x)
        self.eq_residual, self.box_violation = eqr, boxv
        fell_back = 0
        if self.fallback is not None:
            tol = self.backend.check_tol
            if sol.status is not Status.OPTIMAL or eqr > tol or boxv > tol:
                omega = self.fallback.solve(problem).x[: self.n]
                fell_back = 1
        self.fell_back = fell_back
        return omega

    @property
    def orientation_error(self) -> float:
        """‖log(R_d Rᵀ)‖ (rad) of the last step."""
        e = self.reference.ori_err
        return math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
