"""Warm-up before a timed run: load every compiled code path the run will take, then forget.

Compiled kernels (forceqp's own and some solvers') are loaded on first use, and a solver that
branches on the problem (feasible, active bounds, infeasible) loads each branch's code the
first time it takes it: without a warm-up the first steps of a run pay tens of milliseconds —
missed deadlines that say nothing about the solver. :func:`warm_up` solves three throw-away
problems of the run's shape, J(θ0, p̂0) with a right-hand side reachable inside the box, one
that needs joints on their bounds and an unreachable one (through the backend and the
fallback), then runs the loop's own first steps untimed and unrecorded. The run that follows
resets the plant, the controller and the backend.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from ..control.bounds import escape_velocity_bounds
from ..control.controller import Controller
from ..control.problem import StepProblemBuffer
from ..plants.base import Plant

#: Steps of the run replayed (and discarded) before it.
WARMUP_STEPS = 50


def warm_up(controller: Controller, plant: Plant, theta0: np.ndarray, dt: float,
            run_steps: Callable[..., tuple[int, bool, int]], steps: int = WARMUP_STEPS) -> int:
    """Warm the backend, the fallback and the loop's kernels up; return the backend setup time
    spent (ns). ``run_steps`` is the loop itself (:func:`forceqp.loop.simulator.run_steps`)."""
    buf, robot, lim = controller.buffer, controller.robot, controller.robot.limits
    scratch = StepProblemBuffer(buf.rows, buf.n, buf.relaxed, buf.rho)
    theta0 = np.asarray(theta0, float)
    robot.update(theta0)
    J = robot.jacobian_at(controller.params0, buf.rows)
    lb, ub = escape_velocity_bounds(theta0, lim.theta_min, lim.theta_max, lim.dtheta_min,
                                    lim.dtheta_max, controller.config.alpha)
    w_in = 0.5 * (lb + ub) + 0.05 * (ub - lb)
    w_edge = np.where(np.arange(buf.n) % 2 == 0, ub, lb)
    setup_ns = 0
    for b in (J @ w_in, J @ w_edge, 50.0 * np.ones(buf.rows) + J @ (3.0 * ub)):
        problem = scratch.update(J, b, lb, ub)
        try:
            setup_ns += controller.backend.solve(problem).setup_ns
        except Exception:  # the loop records backend errors; the warm-up must not raise
            pass
        if controller.fallback is not None:
            controller.fallback.solve(problem)
    _, _, first_setup = run_steps(controller, plant, theta0, dt, steps)
    controller.backend.reset()
    return setup_ns + first_setup
