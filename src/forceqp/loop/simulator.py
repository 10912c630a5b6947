"""The closed loop of §3.4: plant.sense → controller.step → record → plant.step, per period.

The loop is causal: at step k it reads the plant at t_k = k dt (θ_k, θ̇_k = ω_{k−1}, the tool
pose and velocity, the force), the controller turns the reading into ω_k
(:mod:`forceqp.control.controller`), the row is recorded, and the plant holds ω_k over
[t_k, t_k + dt). A run whose command is non-finite or whose state runs away stops there
(``trace.attrs["diverged"]``). The loop knows no joint count (n comes from the robot model)
and no backend by name.
"""

from __future__ import annotations

import gc
import time
from typing import Any, Callable, Mapping

import numpy as np
from numba import njit

from ..control.controller import Controller
from ..control.problem import RELAXED_RHO
from ..plants.base import Plant
from ..scenario import Scenario, load_scenario
from ..scenario.build import build
from ..solvers.base import Backend, StepSolution
from ..solvers.residual import box_gap
from .recorder import Recorder
from .warmup import WARMUP_STEPS, warm_up

#: observer(k, problem, solution, omega_applied, fallback) — called after each timed step.
Observer = Callable[[int, Any, StepSolution, np.ndarray, int], None]


@njit(cache=True)
def _velocity_reading(dtheta, omega_prev):
    """(‖θ̇‖, max_i |θ̇_i − ω_prev,i|): the measured joint speed and how far it is from the last
    command (0 on the kinematic plant, whose θ̇ is the command)."""
    acc = 0.0
    err = 0.0
    for i in range(dtheta.shape[0]):
        acc += dtheta[i] * dtheta[i]
        err = max(err, abs(dtheta[i] - omega_prev[i]))
    return np.sqrt(acc), err


def run_steps(controller: Controller, plant: Plant, theta0: np.ndarray, dt: float, steps: int,
              trace: Recorder | None = None, observer: Observer | None = None,
              progress: Callable[[int, int], None] | None = None,
              progress_every: int = 500) -> tuple[int, bool, int]:
    """Reset plant and controller at θ0 and run ``steps`` periods; return (steps run, diverged,
    backend setup ns). Rows go to ``trace`` when given: ``step_us`` is the time from the
    reading to the recorded row (sensing, control, solve, check, record), ``period_us`` the
    whole period, the plant's step (MuJoCo's physics included) added; the observer and the
    progress callback are outside both."""
    plant.reset(theta0)
    controller.reset(theta0)
    lim = controller.robot.limits
    rec = controller.record
    measured = plant.measures_velocity  # velocity_violation on the measured θ̇, else on ω
    omega_prev = np.zeros(controller.n)
    setup_ns = 0
    clock = time.perf_counter_ns
    for k in range(steps):
        t0 = clock()
        s = plant.sense()
        omega = controller.step(s)
        setup_ns += rec.setup_ns
        if trace is not None:
            qdot_norm, qdot_err = _velocity_reading(s.dtheta, omega_prev)
            trace.record(k, s, omega, rec, box_gap(lim.theta_min, lim.theta_max, s.theta),
                         box_gap(lim.dtheta_min, lim.dtheta_max, s.dtheta if measured else omega),
                         qdot_norm, qdot_err)
            t1 = clock()
            trace.set_step_us(k, (t1 - t0) * 1e-3)
            if observer is not None:  # measurement, outside the timed step
                observer(k, controller.problem, controller.solution, omega, rec.fell_back)
            if progress is not None and (k % progress_every == 0 or k == steps - 1):
                progress(k + 1, steps)
            t2 = clock()
        omega_prev[:] = omega
        alive = plant.step(omega, dt)
        if trace is not None:
            trace.set_period_us(k, ((t1 - t0) + (clock() - t2)) * 1e-3)
        if not alive:
            return k + 1, True, setup_ns
    return steps, False, setup_ns


class Simulation:
    """One closed-loop run of a scenario with one backend (built once, reusable via :meth:`run`).

    Args:
        scenario: a :class:`Scenario`, a shipped name, or a path to a TOML file.
        solver: a backend name (see ``forceqp.solvers.available()``) or a Backend instance.
        profile: settings profile, ``"default"`` or ``"high"``.
        settings: backend settings (keyword arguments of ``solvers.make``).
        relaxed: solve the always-feasible relaxed problem (slack on the equality).
        duration, dt: override the scenario's.
        fallback: the fallback for QP-solver backends (``"reference"``: least-squares compromise).
        plant: the plant (default: the scenario's).
    """

    def __init__(self, scenario: Scenario | str, solver: str | Backend = "reference",
                 profile: str = "default", settings: Mapping[str, Any] | None = None,
                 relaxed: bool = False, rho: float = RELAXED_RHO,
                 duration: float | None = None, dt: float | None = None,
                 fallback: str | Any = "reference", plant: Plant | None = None) -> None:
        sc = load_scenario(scenario).with_overrides(duration=duration, dt=dt)
        self.scenario = sc
        parts = build(sc, solver, profile=profile, settings=settings, relaxed=relaxed, rho=rho,
                      fallback=fallback, plant=plant)
        self.controller, self.plant = parts.controller, parts.plant
        self.backend = self.controller.backend
        self.solver_name = solver.name if isinstance(solver, Backend) else solver
        self.profile = self.backend.profile
        self.relaxed = relaxed
        self._warmup_setup_ns = warm_up(self.controller, self.plant, sc.robot.theta0, sc.dt,
                                        run_steps, steps=min(WARMUP_STEPS, sc.steps))

    def run(self, observer: Observer | None = None,
            progress: Callable[[int, int], None] | None = None, progress_every: int = 500):
        """Run the loop from the scenario's initial state; return the trace DataFrame.

        ``trace.attrs`` holds ``scenario``, ``solver``, ``profile``, ``relaxed``, ``dt``,
        ``task``, ``diverged``, ``setup_us`` (backend setup time summed, the warm-up before the
        loop included) and ``settings``.

        Python's cyclic garbage collector is paused during the loop (the step allocates no
        cycles; a full collection can take milliseconds, i.e. a missed 1 kHz deadline) and
        restored afterwards.
        """
        sc, ctl = self.scenario, self.controller
        trace = Recorder(sc.steps, ctl.n, ctl.robot.n_params)
        was_enabled = gc.isenabled()
        gc.disable()
        try:
            _, diverged, setup_ns = run_steps(ctl, self.plant, sc.robot.theta0, sc.dt, sc.steps,
                                              trace, observer, progress, progress_every)
        finally:
            if was_enabled:
                gc.enable()
        df = trace.to_frame()
        df.attrs.update(
            scenario=sc.name, solver=self.solver_name, profile=self.profile, relaxed=self.relaxed,
            dt=sc.dt, task=sc.task, diverged=diverged,
            setup_us=(self._warmup_setup_ns + setup_ns) * 1e-3,
            settings=dict(self.backend.settings),
        )
        return df


def simulate(scenario: Scenario | str, solver: str | Backend = "reference", profile: str = "default",
             settings: Mapping[str, Any] | None = None, relaxed: bool = False,
             duration: float | None = None, dt: float | None = None,
             observer: Observer | None = None, progress: Callable[[int, int], None] | None = None,
             fallback: str | Any = "reference"):
    """Run a scenario with a backend and return its trace (a ``pandas.DataFrame``).

    >>> trace = simulate("circle", solver="osqp", duration=2.0)
    """
    sim = Simulation(scenario, solver, profile=profile, settings=settings, relaxed=relaxed,
                     duration=duration, dt=dt, fallback=fallback)
    return sim.run(observer=observer, progress=progress)
