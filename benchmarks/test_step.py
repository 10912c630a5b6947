"""Control-step benchmark: one step of the loop (§3.4) without the solver, and with each backend.

Without the solver: the ``circle`` scenario is first run with ``reference``; the velocities it
applied are then fed back, step by step, by :class:`ReplayBackend` (a trivial backend that
returns the precomputed ω, ``is_qp_solver = False`` so the loop neither checks nor falls back).
The loop then drives exactly the reference trajectory (asserted) while doing everything a step
does — kinematics with the current â, sensing, adaptation (3.11c,d), the reference (3.9), the
escape-velocity box, the in-place problem update, the residual checks, the trace row and the
integration — except solving.

Per-step times come from the observer, which the loop calls once per step at the same point
(after the step's timing): the *period* of step k is the time between two consecutive observer
calls (the whole step, trace row and integration included; the observer's own cost, a clock
read and a store, is included too). Each backend is wrapped in :class:`TimedBackend`, which
times ``backend.solve()``; *loop* = period − that call, i.e. everything but the solver call.
``trace step_us`` is the loop's own timing of a step (see :mod:`forceqp.loop.simulator`; it stops
before the observer call and the integration θ ← θ + dt ω).
pytest-benchmark times the whole ``Simulation.run`` (DataFrame included).
"""

from __future__ import annotations

import time

import numpy as np

from forceqp import solvers
from forceqp.loop import Simulation
from forceqp.solvers.base import Backend, StepSolution, Status

SCENARIO = "circle"


class ReplayBackend(Backend):
    """Returns precomputed velocities ω_k in order (no solving); a chapter-method style backend."""

    name = "no-solver"
    is_qp_solver = False

    def __init__(self, omegas: np.ndarray) -> None:
        super().__init__("default")
        self._sols = [StepSolution(np.array(w), Status.OPTIMAL) for w in omegas]
        self._k = 0

    def reset(self) -> None:
        self._k = 0

    def solve(self, problem) -> StepSolution:
        sol = self._sols[self._k]
        self._k += 1
        return sol


class TimedBackend(Backend):
    """Wraps a backend and records the wall time of each ``solve()`` call (ns)."""

    def __init__(self, inner: Backend, steps: int) -> None:  # no super().__init__: mirror inner
        self.inner = inner
        self.name = inner.name
        self.is_qp_solver = inner.is_qp_solver
        self.profile, self.check_tol = inner.profile, inner.check_tol
        self.settings, self.user_settings = inner.settings, inner.user_settings
        self.call_ns = np.zeros(steps + 1, dtype=np.int64)
        self._k = 0

    def reset(self) -> None:
        self._k = 0
        self.inner.reset()

    def solve(self, problem) -> StepSolution:
        t0 = time.perf_counter_ns()
        sol = self.inner.solve(problem)
        self.call_ns[self._k] = time.perf_counter_ns() - t0
        self._k += 1
        return sol


def _timed_run(sim: Simulation, steps: int):
    stamps = np.zeros(steps, dtype=np.int64)
    clock = time.perf_counter_ns

    def observer(k, problem, solution, omega, fallback):
        stamps[k] = clock()

    trace = sim.run(observer=observer)
    return trace, stamps


def _measure(benchmark, backend: Backend, steps: int, rounds: int):
    timed = TimedBackend(backend, steps)
    sim = Simulation(SCENARIO, timed, duration=steps / 1000.0)
    runs = []

    def one_round():
        runs.append(_timed_run(sim, sim.scenario.steps))

    benchmark.pedantic(one_round, rounds=rounds, iterations=1, warmup_rounds=0)
    trace, stamps = runs[-1]
    K = len(trace)
    period = np.diff(stamps[:K]) / 1e3            # µs, steps 1..K-1
    loop = period - timed.call_ns[1:K] / 1e3       # minus the solve() call inside that period
    stats = dict(
        period_med=float(np.median(period)), period_p99=float(np.percentile(period, 99)),
        loop_med=float(np.median(loop)), loop_p99=float(np.percentile(loop, 99)),
        solve_med=float(trace["solve_us"].median()), step_us_med=float(trace["step_us"].median()),
        steps=K,
    )
    if benchmark.stats is not None and not benchmark.disabled:
        stats["wall_per_step"] = float(benchmark.stats.stats.median) * 1e6 / K
    else:
        stats["wall_per_step"] = None
    return trace, stats


def test_step_without_solver(benchmark, bench_cfg, record_result):
    steps = int(round(bench_cfg.step_duration * 1000))
    ref = Simulation(SCENARIO, "reference", duration=steps / 1000.0)
    omegas = np.zeros((steps, 7))

    def keep(k, problem, solution, omega, fallback):
        omegas[k] = omega

    ref_trace = ref.run(observer=keep)
    trace, stats = _measure(benchmark, ReplayBackend(omegas), steps, bench_cfg.step_rounds)
    # the replay drives exactly the reference trajectory
    th = [f"theta_{i}" for i in range(1, 8)]
    assert np.abs(trace[th].to_numpy() - ref_trace[th].to_numpy()).max() <= 1e-12
    benchmark.extra_info.update(stats)
    record_result("step", solver="(no solver)", **stats)


def test_step_with_backend(benchmark, solver_name, bench_cfg, record_result):
    steps = int(round(bench_cfg.step_duration * 1000))
    trace, stats = _measure(benchmark, solvers.make(solver_name), steps, bench_cfg.step_rounds)
    assert len(trace) == steps and not trace.attrs["diverged"]
    benchmark.extra_info.update(stats)
    record_result("step", solver=solver_name, **stats)
