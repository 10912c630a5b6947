"""The controller: a sensed state in, a joint-velocity command out (§3.3, one control period).

Per call of :meth:`Controller.step`, at t_k = k dt, from the reading of θ_k, θ̇_k = ω_{k−1}, the
tool's x_k, ẋ_k, R_k and the force reading F_k:

0. the contact state (:mod:`forceqp.control.recovery`): approach, contact or search (and
   landing, with a guarded approach); when the contact returns after a search, the believed
   plane is moved to where it returned: n·p̂₀ = n·x_k + F_k/K̂p (the penetration the reading
   implies). On a curved believed surface, or with the normal estimated from the force, s, ṡ
   and n̂ are evaluated at the tool first (:mod:`forceqp.control.surface`), and the path is
   projected onto the believed surface (:class:`~forceqp.control.trajectory.ProjectedPath`);
1. adaptation by the scenario's law (:mod:`forceqp.adaptation`: ``chapter`` (3.11c, d),
   ``normalized``, ``rls``): Ŵ = [K̂p, K̂d] from η = [s, ṡ] on steps in contact (a positive
   reading and s > 0 on the believed plane, not searching), p̂ every step from Y(θ_k, θ̇_k) and
   ẋ_k; a non-finite reading skips both (``adapt_skipped``). With surface-offset estimation
   Ŵ = [K̂p, K̂d, (kδ)^] from η = [s_nom, ṡ, 1] (F = k(s_nom + δ) + c ṡ, s_nom on the believed
   plane) on steps in contact state with a reading above the contact threshold, and
   δ̂ = (kδ)^/K̂p (clipped to ±OFFSET_RANGE_M);
2. the reference velocity ẋ̂_r (3.9) from the updated estimates with s = s_nom + δ̂
   (:mod:`forceqp.control.admittance`), or the search motion along −n while searching. Sampled at
   dt, (3.9) moves s by dt·(K̂p/K̂d)·(F_d/K̂p − s) per step: it overshoots for K̂d < dt·K̂p and
   diverges for K̂d < dt·K̂p/2 (a stiff contact identified exactly, with a light damping). For
   every law but ``chapter`` the admittance therefore uses max(K̂d, dt·K̂p); ``chapter``
   keeps the chapter's (3.9) as printed;
3. the escape-velocity box (§3.3.1, :mod:`forceqp.control.bounds`), intersected with the
   acceleration-level bounds when ``acceleration_bounds`` is "box" or "viable" (ω_{k−1} ± ā dt
   and position viability, ω_{k−1} the previous applied command, 0 after a reset); with these
   bounds on, the applied command is clipped to the box, so that an answer a backend accepts
   within its tolerance (box violation ≤ the check tolerance) never commands more than ā
   (the trace's ``box_violation`` keeps the backend's own);
4. the step problem (3.10) with A = J(θ_k, p̂), written in place (:mod:`forceqp.control.problem`),
   and its objective's P, q (:mod:`forceqp.control.objectives`; "velocity", the chapter's,
   writes nothing: P = 2 I, q = 0);
5. the backend's solve; for a QP-solver backend whose status is not ``optimal`` or whose
   output fails the controller's own check (‖Aω − b‖∞ or the box violation above the
   profile's check tolerance), the fallback's answer is applied (``fallback = 1``). The
   chapter's methods (rnn, pjmi, pjmi-clip) are applied as they are.

The controller owns the estimates, the reference, the box, the problem, the backend and the
fallback; it knows nothing of the plant or of scenario files (its configuration is the typed
:class:`~forceqp.control.config.ControllerConfig`; :func:`forceqp.scenario.build.controller`
builds one from a scenario). What a step did besides ω is :attr:`Controller.record`
(:class:`~forceqp.control.record.StepRecord`). Everything is built once; a step allocates
nothing beyond what the backend returns.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import qpsolvers

from .. import adaptation
from ..adaptation import ForceLaw, Law, LawGains, ParamLaw
from ..plants.base import Sensed
from ..plants.contact import SurfaceGeometry, penetration_and_rate
from ..robots.base import RobotModel
from ..solvers.base import Backend, StepSolution, Status
from ..solvers.check import residuals
from ..solvers.fallback import make_fallback
from .admittance import AdmittanceReference
from . import objectives
from .bounds import acceleration_box, escape_box
from .config import ControllerConfig
from .problem import RELAXED_RHO, StepProblemBuffer
from .record import StepRecord
from .recovery import CONTACT, SEARCH, ContactRecovery
from .surface import BelievedSurface
from .trajectory import ForceProfile, Path, ProjectedPath

#: Surface-offset estimation: |δ̂| is kept below this (m) ...
OFFSET_RANGE_M = 0.1
#: ... and the third entry kδ of Ŵ has the gain Γ₁[0]·OFFSET_SCALE_M² (gradient laws) or the
#: prior covariance rls_p0[0]·OFFSET_SCALE_M² (rls): a prior offset of a few centimetres.
OFFSET_SCALE_M = 0.05


def _per_param(values: np.ndarray, count: int, what: str) -> np.ndarray:
    """A vector of ``count`` entries from one of that size or a constant one."""
    v = np.asarray(values, float).ravel()
    if v.size == count:
        return v.copy()
    if v.size and np.all(v == v[0]):
        return np.full(count, float(v[0]))
    raise ValueError(f"{what} has {v.size} entries; the robot model has {count} parameters")


class Controller:
    """The adaptive force controller of the chapter with any backend in the QP's place.

    Args:
        robot: the controller's kinematic model (its own instance).
        params0: initial estimate p̂ of the kinematic parameters.
        plane_point, plane_normal: the believed surface (unit normal towards the tool; the
            scenario's ``point_estimate``).
        stiffness0, damping0: initial estimates K̂p (N/m), K̂d (N·s/m).
        path, force: the desired path x_d(t) and force F_d(t).
        config: gains, adaptation law, rates and ranges, offset estimation, recovery.
        rows: task rows m (6 "pose", 3 "position").
        dt: control period (s).
        backend: the step-QP backend.
        fallback: name or object with ``solve(problem)`` (``"reference"``: the least-squares
            compromise), applied to QP-solver backends' unusable answers.
        relaxed, rho: solve the always-feasible relaxed problem (slack weight ρ).
        params_range: projection box of p̂ as a (2, n_params) array (default: the config's
            ``length_range`` on every parameter).
        law: the adaptation law (default: the registry's ``config.adaptation``).
        acceleration_limits: the joint acceleration limits ā (rad/s², one per joint), needed
            when ``config.acceleration_bounds`` is not "none".
        objective: the objective part (default: built from ``config.objective``).
        surface: the believed surface when it is not the plane (``plane_point``,
            ``plane_normal``): a sphere or cylinder (:class:`~forceqp.plants.contact.SurfaceGeometry`).
    """

    def __init__(self, robot: RobotModel, params0: np.ndarray, plane_point: np.ndarray,
                 plane_normal: np.ndarray, stiffness0: float, damping0: float, path: Path,
                 force: ForceProfile, config: ControllerConfig, rows: int, dt: float,
                 backend: Backend, fallback: str | Any = "reference", relaxed: bool = False,
                 rho: float = RELAXED_RHO, params_range: np.ndarray | None = None,
                 law: Law | None = None, acceleration_limits: np.ndarray | None = None,
                 objective: objectives.Objective | None = None,
                 surface: SurfaceGeometry | None = None) -> None:
        self.robot, self.n, self.rows, self.dt = robot, robot.n, rows, float(dt)
        self.config = config
        self.path, self.force_profile = path, force
        self.backend = backend
        self.fallback = make_fallback(fallback, backend.profile) if backend.is_qp_solver else None
        self.buffer = StepProblemBuffer(rows, robot.n, relaxed=relaxed, rho=rho)
        normal = np.asarray(plane_normal, float)
        self._offset0 = float(normal @ np.asarray(plane_point, float))
        self.reference = AdmittanceReference(normal, self._offset0, config.tangential_gain,
                                             config.orientation_gain, rows)
        self.law = adaptation.get(config.adaptation) if law is None else law
        # admittance damping floor dt·K̂p (step 2 of the module docstring), 0 for a printed one
        self._kd_floor_per_kp = 0.0 if self.law.printed_admittance else self.dt
        self.estimate_offset = bool(config.estimate_surface_offset)
        #: whether a lost contact is searched for: the config's ``contact_recovery``, else the law's
        self.recovers_contact = bool(self.law.recovers_contact if config.contact_recovery is None
                                     else config.contact_recovery)
        # recovery off: a timeout that never expires (the contact state is still tracked)
        self.recovery = ContactRecovery(config.contact_timeout if self.recovers_contact else math.inf,
                                        config.search_speed, config.approach_speed,
                                        config.force_ramp_time)
        self._init_surface(surface, np.asarray(plane_point, float), normal)
        self._p0 = np.array(params0, float)
        self._p_range = config.length_range if params_range is None else np.asarray(params_range, float)
        self._w0 = (float(stiffness0), float(damping0))
        self._eta = np.zeros(3 if self.estimate_offset else 2)
        self.force_law: ForceLaw
        self.param_law: ParamLaw
        n = robot.n
        self._Y = np.zeros((3, robot.n_params))
        self._own = Sensed(robot.n)  # the reading of step(theta, dtheta, force)
        self._J = np.zeros((rows, n))
        self.lb, self.ub = np.zeros(n), np.zeros(n)
        self.x_d, self.xdot_d = np.zeros(3), np.zeros(3)
        self.R_d = np.eye(3)
        self.force_d = 0.0
        self._k = 0
        # what the last step did
        self.problem: qpsolvers.Problem = self.buffer.problem
        self.solution: StepSolution | None = None
        self._reset_estimates()
        self.record = StepRecord(x_d=self.x_d, params_hat=self.param_law.a, n_hat=self.belief.n_hat)
        self._setup_objective(params0, acceleration_limits, objective)

    # -- state ----------------------------------------------------------------------------
    def _reset_estimates(self) -> None:
        """New laws at the initial estimates; the believed surface and the contact state back
        to the scenario's."""
        ct = self.config
        kr, dr = ct.stiffness_range, ct.damping_range
        w0 = [self._w0[0], self._w0[1]]
        lo, hi = [kr[0], dr[0]], [kr[1], dr[1]]
        gamma, p0 = list(ct.gamma_w), list(ct.rls_p0)
        if self.estimate_offset:  # third entry kδ, prior δ = 0 (module constants)
            w0.append(0.0)
            lo.append(-kr[1] * OFFSET_RANGE_M)
            hi.append(kr[1] * OFFSET_RANGE_M)
            gamma.append(ct.gamma_w[0] * OFFSET_SCALE_M**2)
            p0.append(ct.rls_p0[0] * OFFSET_SCALE_M**2)
        self.force_law = self.law.force(np.array(w0), np.array(lo), np.array(hi),
                                        LawGains(np.array(gamma), np.array(p0), ct.forgetting_time))
        npar = self.robot.n_params
        rng = np.asarray(self._p_range, float)  # one [lo, hi] pair, or (2, n_params) bounds
        if rng.ndim == 1:
            rng = np.repeat(rng[:, None], npar, axis=1)
        plo, phi = rng[0].copy(), rng[1].copy()
        self.param_law = self.law.params(
            _per_param(self._p0, npar, "the initial parameter estimate"), plo, phi,
            LawGains(_per_param(ct.gamma_a, npar, "gamma_a"), (phi - plo) ** 2, ct.forgetting_time))
        self.reference.offset = self._offset0
        self.recovery.reset()
        self.belief.reset()

    def reset(self, theta0: np.ndarray, rotation_d: np.ndarray | None = None) -> None:
        """Start a run at θ0: estimates back to their initial values, the backend's state
        forgotten, the clock at 0, the desired orientation R_d = R(θ0) (or ``rotation_d``)."""
        self._reset_estimates()
        self.backend.reset()
        if self.fallback is not None and hasattr(self.fallback, "reset"):
            self.fallback.reset()
        self._k = 0
        self._start_objective(theta0)
        if rotation_d is None:
            self.robot.update(np.asarray(theta0, float))
            rotation_d = self.robot.rotation()
        self.R_d[:] = rotation_d

    @property
    def params0(self) -> np.ndarray:
        """The initial estimate p̂(0) (a copy)."""
        return self._p0.copy()

    @property
    def kp_hat(self) -> float:
        return float(self.force_law.W[0])

    @property
    def kd_hat(self) -> float:
        return float(self.force_law.W[1])

    @property
    def offset_hat(self) -> float:
        """δ̂ (m): the estimated offset of the surface from the believed plane along n (0 when
        not estimated)."""
        if not self.estimate_offset:
            return 0.0
        W = self.force_law.W
        return min(max(W[2] / W[0], -OFFSET_RANGE_M), OFFSET_RANGE_M)

    @property
    def admittance_damping(self) -> float:
        """The damping (3.9) divides by: K̂d, or max(K̂d, dt·K̂p) for the laws other than
        ``chapter`` (module docstring, step 2)."""
        W = self.force_law.W
        return max(W[1], self._kd_floor_per_kp * W[0])

    @property
    def contact_state(self) -> int:
        """0 approach, 1 contact, 2 search, 3 landing (:mod:`forceqp.control.recovery`)."""
        return self.recovery.state

    def _init_surface(self, surface: SurfaceGeometry | None, point: np.ndarray,
                      normal: np.ndarray) -> None:
        """The believed surface and n̂ (:mod:`forceqp.control.surface`); on a curved one the
        path is projected onto it."""
        ct = self.config
        geometry = SurfaceGeometry("plane", point, normal) if surface is None else surface
        self.belief = BelievedSurface(geometry, ct.normal_estimation, ct.normal_filter_time)
        if geometry.curved:
            self.path = ProjectedPath(self.path, geometry)

    def _surface_at(self, s: Sensed, fd: float) -> None:
        """n̂ and the offset of the admittance at the tool (n̂·x + s(x)) for this step."""
        ref, rec, b = self.reference, self.recovery, self.belief
        n, r = ref.n, ref.b  # ṡ_r of the previous step: b[:3]·n = −ṡ_r
        rate = -(n[0] * r[0] + n[1] * r[1] + n[2] * r[2])
        pen = b.update(s.x, s.xdot, s.force_vec, rec.state == CONTACT, rec.threshold(fd), self.dt,
                       rate)
        b.transport(self.xdot_d, pen)
        n = b.n_hat
        ref.n[:] = n
        ref.offset = pen + (n[0] * s.x[0] + n[1] * s.x[1] + n[2] * s.x[2])

    @property
    def n_hat(self) -> np.ndarray:
        """n̂ of the last step (a live view)."""
        return self.belief.n_hat

    @property
    def params_hat(self) -> np.ndarray:
        """p̂ (a live view: it changes with each step)."""
        return self.param_law.a

    # -- one control period ---------------------------------------------------------------
    def step(self, s: Sensed | np.ndarray, dtheta: np.ndarray | None = None,
             force: float | None = None, *, x: np.ndarray | None = None,
             xdot: np.ndarray | None = None, rotation: np.ndarray | None = None,
             force_vector: np.ndarray | None = None) -> np.ndarray:
        """ω_k for one reading (module docstring); a view valid until the next step.

        Either a plant's :class:`Sensed` reading, or, in a user's own loop, the joint angles θ
        (rad), joint velocities θ̇ (rad/s) and the force sensor's normal reading (N):
        ``omega = controller.step(theta, dtheta, force)``. The tool's position, velocity and
        rotation may be passed too (``x``, ``xdot``, ``rotation``, e.g. from an external
        measurement); otherwise they are the controller's own model of the arm with the current
        estimate p̂: x = x(θ, p̂), ẋ = J_pos(θ, p̂) θ̇ = Y(θ, θ̇) p̂, R = R(θ).
        ``force_vector``: the sensor's world-frame force on the tool (N), which
        ``normal_estimation = "force"`` needs (default: none, n̂ then stays the model's).
        """
        if not isinstance(s, Sensed):
            s = self._reading(s, dtheta, force, x, xdot, rotation)
            if force_vector is None:
                s.force_vec[:] = math.nan
            else:
                s.force_vec[:] = force_vector
        return self._step(s)

    def _reading(self, theta, dtheta, force, x, xdot, rotation) -> Sensed:
        """Fill the controller's own :class:`Sensed` from a user's measurements (checked)."""
        r, n, robot = self._own, self.n, self.robot
        for name, v in (("theta", theta), ("dtheta", dtheta)):
            if v is None or np.shape(v) != (n,):
                raise ValueError(f"{name} must have {n} entries (one per joint), got shape {np.shape(v)}")
        r.theta[:] = theta
        r.dtheta[:] = dtheta
        if not (np.isfinite(r.theta).all() and np.isfinite(r.dtheta).all()):
            raise ValueError("theta and dtheta must be finite (a NaN force reading is allowed: "
                             "the adaptation then skips the step)")
        r.force = math.nan if force is None else float(force)
        r.force_true = math.nan
        r.t = self._k * self.dt
        robot.update(r.theta)
        if x is None:
            robot.position_at(self.param_law.a, r.x)
        else:
            r.x[:] = x
        r.R[:] = robot.rotation() if rotation is None else rotation
        if xdot is None:
            np.dot(robot.regressor(r.dtheta, self._Y), self.param_law.a, out=r.xdot)
        else:
            r.xdot[:] = xdot
        return r

    def _step(self, s: Sensed) -> np.ndarray:
        ct, robot, ref, dt = self.config, self.robot, self.reference, self.dt
        t = self._k * dt
        self._k += 1
        robot.update(s.theta)
        Y = robot.regressor(s.dtheta, self._Y)
        self.path.evaluate(t, self.x_d, self.xdot_d)
        fd = self.force_profile(t)
        self.force_d = fd
        W = self.force_law.W
        f = s.force
        finite = math.isfinite(f)
        # 0. contact state; the believed plane moves to where a searched-for contact returns
        delta = self.offset_hat
        if self.belief.per_step:
            self._surface_at(s, fd)
        pen_nom, pen_rate = penetration_and_rate(ref.offset, ref.n, s.x, s.xdot)
        pen = pen_nom + delta
        rec = self.recovery
        if rec.update(f, fd, pen, dt):
            moved = f / W[0] - pen_nom
            ref.offset += moved
            self.belief.shift += moved
            if self.estimate_offset:
                W[2] = 0.0
            delta = 0.0
            pen_nom = pen = f / W[0]
        # 1. adaptation
        skipped = 0
        if ct.adapt:
            if finite:
                if self.estimate_offset:
                    gate = rec.state == CONTACT and f > rec.threshold(fd)
                else:
                    gate = f > 0.0 and pen > 0.0 and rec.state != SEARCH
                if gate:
                    eta = self._eta
                    eta[0] = pen_nom
                    if ct.eta == "printed":
                        eta[1] = ref.normal_rate(pen, fd, W[0], self.admittance_damping)
                    else:
                        eta[1] = pen_rate
                    if self.estimate_offset:
                        eta[2] = 1.0
                    self.force_law.update(eta, f, dt)
                    delta = self.offset_hat
                self.param_law.update(Y, s.xdot, dt)
            else:
                skipped = 1
        # 2-4. reference, box, step problem
        b = ref.compute(s.x, self.x_d, self.xdot_d, s.R, self.R_d, rec.force_reference(fd), W[0],
                        self.admittance_damping, delta, rec.search_rate, rec.rate_limit)
        rb = robot.limits
        escape_box(s.theta, rb.theta_min, rb.theta_max, rb.dtheta_min, rb.dtheta_max, ct.alpha,
                    self.lb, self.ub)
        if self._accel is not None:
            acceleration_box(self._omega_prev, self._accel, dt, self._viable, s.theta,
                             rb.theta_min, rb.theta_max, ct.alpha, self.lb, self.ub)
        robot.jacobian_at(self.param_law.a, self.rows, out=self._J)
        problem = self.buffer.update(self._J, b, self.lb, self.ub)
        if not self.objective.constant:
            self.objective.update(s.theta, self.param_law.a, self._P_joint, self._q_joint)
        # 5. solve, check, fallback
        try:
            sol = self.backend.solve(problem)
        except Exception as exc:  # a backend bug is recorded, not raised into the user's loop
            sol = StepSolution(np.zeros(problem.P.shape[0]), Status.ERROR, info={"error": repr(exc)})
        self.solution = sol
        omega = sol.x[: self.n]
        eqr, boxv = residuals(problem.A, problem.b, problem.lb, problem.ub, sol.x)
        fell_back = 0
        if self.fallback is not None:
            tol = self.backend.check_tol
            if sol.status is not Status.OPTIMAL or eqr > tol or boxv > tol:
                omega = self.fallback.solve(problem).x[: self.n]
                fell_back = 1
        # 6. the step's record
        r = self.record
        r.t, r.force_d = t, fd
        r.orientation_error = self.orientation_error
        W = self.force_law.W
        r.kp_hat, r.kd_hat = W[0], W[1]
        r.params_hat = self.param_law.a
        r.eq_residual, r.box_violation = eqr, boxv
        r.status, r.fell_back, r.adapt_skipped = sol.status, fell_back, skipped
        r.contact_state = rec.state
        r.n_hat = self.belief.n_hat
        r.solve_ns, r.setup_ns = sol.solve_ns, sol.setup_ns
        if self._accel is not None:  # the applied command never leaves the acceleration box
            np.clip(omega, self.lb, self.ub, out=self._omega_applied)
            omega = self._omega_applied
        self._omega_prev[:] = omega
        return omega

    # -- the objective and the acceleration-level bounds ----------------------------------
    def _setup_objective(self, params0: np.ndarray, acceleration_limits: np.ndarray | None,
                         objective: objectives.Objective | None) -> None:
        """The objective part (``config.objective``) writing the joint block of the step
        problem's P and q, and the acceleration limits ā when ``acceleration_bounds`` asks for
        them (ValueError: an unknown choice, or bounds without limits)."""
        ct, n = self.config, self.n
        pr = self.buffer.problem
        self._P_joint, self._q_joint = pr.P[:n, :n], pr.q[:n]  # views, made once
        if objective is None:
            objective = objectives.make(ct.objective, self.robot, np.asarray(params0, float),
                                        ct.objective_gain, ct.joint_weights, rows=self.rows)
        elif objective.n != n:
            raise ValueError(f"the objective is for {objective.n} joints, the arm has {n}")
        self.objective = objective
        self._omega_prev = np.zeros(n)
        self._omega_applied = np.zeros(n)
        mode = ct.acceleration_bounds
        if mode not in ("none", "box", "viable"):
            raise ValueError(f"acceleration_bounds must be 'none', 'box' or 'viable', got {mode!r}")
        self._accel: np.ndarray | None = None
        self._viable = mode == "viable"
        if mode != "none":
            if acceleration_limits is None:
                raise ValueError(f"acceleration_bounds = {mode!r} needs the robot's acceleration "
                                 "limits (none given)")
            a = np.asarray(acceleration_limits, float)
            if a.shape != (n,) or not np.all(np.isfinite(a)) or not np.all(a > 0):
                raise ValueError(f"acceleration_limits must be {n} finite numbers > 0, got {a.tolist()}")
            self._accel = a.copy()
        self._start_objective(np.zeros(n))

    def _start_objective(self, theta0: np.ndarray) -> None:
        """A run starts at θ0: the objective's constant P, q; the previous command 0."""
        self.objective.start(np.asarray(theta0, float), self._P_joint, self._q_joint)
        self._omega_prev[:] = 0.0

    @property
    def fell_back(self) -> int:
        """1 when the last step applied the fallback's answer."""
        return self.record.fell_back

    @property
    def adapt_skipped(self) -> int:
        """1 when the last step's non-finite reading skipped the adaptation."""
        return self.record.adapt_skipped

    @property
    def eq_residual(self) -> float:
        """‖Aω − b‖∞ of the backend's last answer."""
        return self.record.eq_residual

    @property
    def box_violation(self) -> float:
        """Largest box violation of the backend's last answer."""
        return self.record.box_violation

    @property
    def orientation_error(self) -> float:
        """‖log(R_d Rᵀ)‖ (rad) of the last step."""
        e = self.reference.ori_err
        return math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
