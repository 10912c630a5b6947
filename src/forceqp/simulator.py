"""The closed loop of §3.4 at control period dt, with any backend in the QP's place.

Per step k (t_k = k dt), with ω_{−1} = θ̇0 = 0 and sensing causal:

1. kinematics at θ_k (one Pinocchio pass, :mod:`forceqp.robot`);
2. sensing on the true arm a: x_k = x(θ_k, a), ẋ_k = J(θ_k, a) ω_{k−1} = Y(θ_k, ω_{k−1}) a,
   the true force F_k = max(0, k_p s_k + k_d ṡ_k) for s_k > 0 (:mod:`forceqp.contact`) and its
   sensor reading;
3. adaptation (3.11c) on steps with a positive reading in contact and (3.11d) every step
   (:mod:`forceqp.adaptation`); a non-finite reading skips the update (``adapt_skipped``);
4. reference velocity (3.9) from the updated estimates (:mod:`forceqp.admittance`), the
   escape-velocity box (:mod:`forceqp.bounds`), J(θ_k, â) — the step problem (3.10)
   (:mod:`forceqp.problem`), updated in place;
5. the backend's solve; for QP-solver backends, the fallback (below) if needed;
6. θ_{k+1} = θ_k + dt ω_k (joint velocities held over the period).

Fallback: when a QP-solver backend's status is not ``optimal``, or the loop's own check of its
output fails (‖Aω − b‖∞ or the box violation above the profile's check tolerance, 1e-4 in
``default``, 1e-7 in ``high``), the loop applies the least-squares compromise inside the box
(min ‖Ĵω − ẋ̂_r‖², then ‖ω‖²) from the reference solver, and records ``fallback = 1``. The
backend's state is not touched. The chapter's methods (rnn, pjmi, pjmi-clip) are applied as
they are. A run whose applied ω is non-finite stops there (``trace.attrs["diverged"]``).
"""

from __future__ import annotations

import gc
import math
import time
from typing import Any, Callable, Mapping

import numpy as np
from numba import njit

from . import solvers
from .adaptation import ForceAdaptation, LengthAdaptation
from .admittance import AdmittanceReference
from .bounds import _escape_box, escape_velocity_bounds
from .contact import ForceSensor, Surface, penetration_and_rate
from .problem import RELAXED_RHO, StepProblemBuffer
from .robot import IiwaKinematics
from .scenario import Scenario, load_scenario
from .solvers.base import Backend, StepSolution, Status
from .solvers.check import residuals
from .trace import COL, COLUMNS, STATUS_CODE, TraceBuffer
from .trajectory import ForceProfile, Path

#: observer(k, problem, solution, omega_applied, fallback) — called after each timed step.
Observer = Callable[[int, Any, StepSolution, np.ndarray, int], None]
STEP_US = COL["step_us"]
#: Steps of the run replayed (and discarded) before it, to load every code path they take.
WARMUP_STEPS = 50
#: A joint angle beyond this (rad) counts as divergence.
DIVERGENCE_RAD = 1.0e3


@njit(cache=True)
def _violation(v, lo, hi):
    """max(0, lo − v, v − hi)∞."""
    out = 0.0
    for i in range(v.shape[0]):
        out = max(out, lo[i] - v[i], v[i] - hi[i])
    return out


@njit(cache=True)
def _record(row, t, theta, omega, x, x_d, ori, f_meas, f_true, fd, kp, kd, a_hat, eqr, boxv,
            angle_v, vel_v, status, fallback, skipped, solve_us, step_us):
    """Write one trace row in the order of :data:`forceqp.trace.COLUMNS`."""
    row[0] = t
    for i in range(7):
        row[1 + i] = theta[i]
        row[8 + i] = omega[i]
    for i in range(3):
        row[15 + i] = x[i]
        row[18 + i] = x_d[i]
    row[21] = ori
    row[22] = f_meas
    row[23] = f_true
    row[24] = fd
    row[25] = kp
    row[26] = kd
    for i in range(4):
        row[27 + i] = a_hat[i]
    row[31] = eqr
    row[32] = boxv
    row[33] = angle_v
    row[34] = vel_v
    row[35] = status
    row[36] = fallback
    row[37] = skipped
    row[38] = solve_us
    row[39] = step_us


assert COLUMNS[1] == "theta_1" and COLUMNS[15] == "x" and COLUMNS[27] == "a_hat_1" \
    and COLUMNS[39] == "step_us" and len(COLUMNS) == 40, "update _record with the trace columns"


@njit(cache=True)
def _advance(theta, omega_prev, omega, dt, limit):
    """θ ← θ + dt ω and ω_prev ← ω in place; False if ω is not finite or |θ| exceeds limit."""
    for i in range(theta.shape[0]):
        if not np.isfinite(omega[i]):
            return False
    ok = True
    for i in range(theta.shape[0]):
        theta[i] += dt * omega[i]
        omega_prev[i] = omega[i]
        if abs(theta[i]) > limit:
            ok = False
    return ok


def _fallback_solver() -> Callable[[Any], StepSolution]:
    from .solvers.reference import least_squares_in_box

    return least_squares_in_box


class Simulation:
    """One closed-loop run of a scenario with one backend (built once, reusable via :meth:`run`).

    Args:
        scenario: a :class:`Scenario`, a shipped name, or a path to a TOML file.
        solver: a backend name (see ``forceqp.solvers.available()``) or a Backend instance.
        profile: settings profile, ``"default"`` or ``"high"``.
        settings: backend settings (keyword arguments of ``solvers.make``).
        relaxed: solve the always-feasible relaxed problem (slack on the equality).
        duration, dt: override the scenario's.
    """

    def __init__(self, scenario: Scenario | str, solver: str | Backend = "reference",
                 profile: str = "default", settings: Mapping[str, Any] | None = None,
                 relaxed: bool = False, rho: float = RELAXED_RHO,
                 duration: float | None = None, dt: float | None = None) -> None:
        sc = load_scenario(scenario).with_overrides(duration=duration, dt=dt)
        self.scenario = sc
        if isinstance(solver, Backend):
            self.backend = solver
            self.solver_name = solver.name
        else:
            given = dict(settings or {})
            declared = solvers.backend_class(solver).SETTINGS  # the loop's facts, if it takes them
            for key, value in (("dt", sc.dt), ("epsilon", sc.controller.epsilon)):
                if key in declared:
                    given.setdefault(key, value)
            self.backend = solvers.make(solver, profile=profile, **given)
            self.solver_name = solver
        self.profile = self.backend.profile
        self.relaxed = relaxed
        self.kin = IiwaKinematics()
        self.buffer = StepProblemBuffer(sc.rows, relaxed=relaxed, rho=rho)
        self._fallback = _fallback_solver() if self.backend.is_qp_solver else None
        self._warmup_setup_ns = self._warm_up()

    def _warm_up(self) -> int:
        """Solve a few throw-away problems of this run's shape before the loop; return the
        backend setup time it spent (ns).

        Compiled kernels (forceqp's own, and some solvers') are loaded on first use, and a
        solver that branches on the problem (feasible, active bounds, infeasible) loads each
        branch's code the first time it takes it: without this the first steps of a run pay
        tens of milliseconds — missed deadlines that say nothing about the solver. The
        problems are J(θ0, â0) with a right-hand side reachable inside the box, one that needs
        joints on their bounds, and an unreachable one, then the run's own first
        :data:`WARMUP_STEPS` steps; the backend is reset afterwards.
        """
        sc, buf = self.scenario, self.buffer
        scratch = StepProblemBuffer(buf.rows, buf.n, buf.relaxed, buf.rho)
        theta0 = sc.robot.theta0.astype(float)
        self.kin.update(theta0)
        J = self.kin.jacobian_at(sc.robot.lengths_estimate, buf.rows)
        lb, ub = escape_velocity_bounds(theta0, sc.robot.theta_min, sc.robot.theta_max,
                                        sc.robot.dtheta_min, sc.robot.dtheta_max,
                                        sc.controller.alpha)
        w_in = 0.5 * (lb + ub) + 0.05 * (ub - lb)
        w_edge = np.where(np.arange(buf.n) % 2 == 0, ub, lb)
        rhs = (J @ w_in, J @ w_edge, 50.0 * np.ones(buf.rows) + J @ (3.0 * ub))
        setup_ns = 0
        for b in rhs:
            problem = scratch.update(J, b, lb, ub)
            try:
                setup_ns += self.backend.solve(problem).setup_ns
            except Exception:  # the loop records backend errors; the warm-up must not raise
                pass
            if self._fallback is not None:
                self._fallback(problem)
        # and the run's own first steps (the approach and its infeasible steps), discarded
        first = self._run(None, None, 0, max_steps=min(WARMUP_STEPS, self.scenario.steps))
        self.backend.reset()
        return setup_ns + int(first.attrs["setup_us"] * 1e3)

    def run(self, observer: Observer | None = None,
            progress: Callable[[int, int], None] | None = None, progress_every: int = 500):
        """Run the loop from the scenario's initial state; return the trace DataFrame.

        ``trace.attrs`` holds ``scenario``, ``solver``, ``profile``, ``relaxed``, ``dt``,
        ``diverged``, ``setup_us`` (backend setup time summed, the warm-up before the loop
        included) and ``settings``.

        Python's cyclic garbage collector is paused during the loop (the step allocates no
        cycles; a full collection can take milliseconds, i.e. a missed 1 kHz deadline) and
        restored afterwards.
        """
        was_enabled = gc.isenabled()
        gc.disable()
        try:
            return self._run(observer, progress, progress_every)
        finally:
            if was_enabled:
                gc.enable()

    def _run(self, observer, progress, progress_every, max_steps=None):
        sc = self.scenario
        rb, sf, ct = sc.robot, sc.surface, sc.controller
        kin, backend, buf = self.kin, self.backend, self.buffer
        backend.reset()
        n, rows, dt, steps = 7, sc.rows, sc.dt, sc.steps if max_steps is None else max_steps
        a_true = rb.lengths.copy()
        surface = Surface(sf, sc.faults)
        sensor = ForceSensor(sc.faults)
        path, force_d = Path(sc.path), ForceProfile(sc.force)
        ref = AdmittanceReference(sf.normal, float(sf.normal @ sf.point), ct.tangential_gain,
                                  ct.orientation_gain, rows)
        normal, plane_offset = ref.n, ref.offset
        fadapt = ForceAdaptation(sf.stiffness_estimate, sf.damping_estimate, ct.gamma_w,
                                 ct.stiffness_range, ct.damping_range)
        ladapt = LengthAdaptation(rb.lengths_estimate, ct.gamma_a, ct.length_range)
        adapt, printed_eta = ct.adapt, ct.eta == "printed"
        tmin, tmax, dmin, dmax, alpha = rb.theta_min, rb.theta_max, rb.dtheta_min, rb.dtheta_max, ct.alpha
        tol = backend.check_tol
        fallback_fn = self._fallback
        is_qp = backend.is_qp_solver

        theta = rb.theta0.astype(float).copy()
        omega_prev = np.zeros(n)
        kin.update(theta)
        R_d = kin.rotation().copy()
        x_d, xdot_d = np.zeros(3), np.zeros(3)
        x, xdot, Y = np.zeros(3), np.zeros(3), np.zeros((3, 4))
        lb, ub = np.zeros(n), np.zeros(n)
        J = np.zeros((rows, n))
        trace = TraceBuffer(steps)
        data = trace.data
        setup_ns = 0 if max_steps is not None else self._warmup_setup_ns
        diverged = False
        optimal = Status.OPTIMAL

        for k in range(steps):
            t0 = time.perf_counter_ns()
            t = k * dt
            # 1-2. kinematics and sensing on the true arm
            kin.update(theta)
            kin.position_at(a_true, x)
            R = kin.rotation()
            kin.regressor(omega_prev, Y)
            np.dot(Y, a_true, out=xdot)
            f_true, _, _ = surface.force(x, xdot, t)
            f_meas = sensor.measure(f_true, t)
            path.evaluate(t, x_d, xdot_d)
            fd = force_d(t)
            # 3. adaptation (estimates after this step's update are used below)
            skipped = 0
            if adapt:
                if math.isfinite(f_meas):
                    s, sdot = penetration_and_rate(plane_offset, normal, x, xdot)
                    if f_meas > 0.0 and s > 0.0:
                        if printed_eta:
                            eta1 = ref.normal_rate(s, fd, fadapt.W[0], fadapt.W[1])
                        else:
                            eta1 = sdot
                        fadapt.update(s, eta1, f_meas, dt)
                    ladapt.update(Y, xdot, dt)
                else:
                    skipped = 1
            kp_hat, kd_hat = fadapt.W[0], fadapt.W[1]
            a_hat = ladapt.a
            # 4. step problem
            b = ref.compute(x, x_d, xdot_d, R, R_d, fd, kp_hat, kd_hat)
            _escape_box(theta, tmin, tmax, dmin, dmax, alpha, lb, ub)
            kin.jacobian_at(a_hat, rows, out=J)
            problem = buf.update(J, b, lb, ub)
            # 5. solve (+ fallback)
            try:
                sol = backend.solve(problem)
            except Exception as exc:  # a backend bug must not end the run silently
                sol = StepSolution(np.zeros(problem.P.shape[0]), Status.ERROR, info={"error": repr(exc)})
            setup_ns += sol.setup_ns
            xs = sol.x
            omega = xs[:n]
            eqr, boxv = residuals(problem.A, problem.b, problem.lb, problem.ub, xs)
            fell_back = 0
            if is_qp and (sol.status is not optimal or eqr > tol or boxv > tol):
                omega = fallback_fn(problem).x[:n]
                fell_back = 1
            # trace row (step_us is filled in once the step's time is known)
            oe = ref.ori_err
            _record(data[k], t, theta, omega, x, x_d,
                    math.sqrt(oe[0] * oe[0] + oe[1] * oe[1] + oe[2] * oe[2]), f_meas, f_true, fd,
                    kp_hat, kd_hat, a_hat, eqr, boxv, _violation(theta, tmin, tmax),
                    _violation(omega, dmin, dmax), STATUS_CODE[sol.status.value], fell_back,
                    skipped, sol.solve_ns * 1e-3, 0.0)
            data[k, STEP_US] = (time.perf_counter_ns() - t0) * 1e-3
            if observer is not None:  # measurement, outside the timed step
                observer(k, problem, sol, omega, fell_back)
            trace.rows = k + 1
            if progress is not None and (k % progress_every == 0 or k == steps - 1):
                progress(k + 1, steps)
            # 6. integrate θ ← θ + dt ω in place (stops on a non-finite or runaway state)
            if not _advance(theta, omega_prev, omega, dt, DIVERGENCE_RAD):
                diverged = True
                break

        df = trace.to_frame()
        df.attrs.update(
            scenario=sc.name, solver=self.solver_name, profile=self.profile, relaxed=self.relaxed,
            dt=dt, task=sc.task, diverged=diverged, setup_us=setup_ns * 1e-3,
            settings=dict(backend.settings),
        )
        return df


def simulate(scenario: Scenario | str, solver: str | Backend = "reference", profile: str = "default",
             settings: Mapping[str, Any] | None = None, relaxed: bool = False,
             duration: float | None = None, dt: float | None = None,
             observer: Observer | None = None, progress: Callable[[int, int], None] | None = None):
    """Run a scenario with a backend and return its trace (a ``pandas.DataFrame``).

    >>> trace = simulate("circle", solver="osqp", duration=2.0)
    """
    sim = Simulation(scenario, solver, profile=profile, settings=settings, relaxed=relaxed,
                     duration=duration, dt=dt)
    return sim.run(observer=observer, progress=progress)
