"""Physics-plant benchmark: one control step plus its MuJoCo physics on ``circle-mujoco``.

The loop runs the shipped scenario (reference backend by default, every ``--bench-solvers``
backend that is a QP solver or the RNN) with the plant's ``step`` wrapped to time it. Per step:
*period* = the time between two consecutive observer calls (sense → control → trace row →
plant.step, the issue-12 "control step + physics"); *physics* = the ``plant.step`` call alone
(two MuJoCo steps with the servo ramp and the Coulomb friction); *control* = period − physics.
pytest-benchmark times the whole ``Simulation.run``.
"""

from __future__ import annotations

import time

import numpy as np

from forceqp.loop import Simulation

SCENARIO = "circle-mujoco"
#: Backends the physics step is timed with (those of ``--bench-solvers`` in this list).
PHYSICS_SOLVERS = ("reference", "proxqp", "osqp", "clarabel", "rnn")


def test_physics_step(benchmark, bench_cfg, record_result):
    names = [s for s in bench_cfg.solvers if s in PHYSICS_SOLVERS] or ["reference"]
    for name in names:
        steps = int(round(bench_cfg.step_duration * 1000))
        sim = Simulation(SCENARIO, name, duration=steps / 1000.0)
        plant = sim.plant
        inner = plant.step
        physics_ns = np.zeros(steps, dtype=np.int64)
        stamps = np.zeros(steps, dtype=np.int64)
        k_step = [0]
        clock = time.perf_counter_ns

        def timed_step(omega, dt):
            t0 = clock()
            ok = inner(omega, dt)
            physics_ns[k_step[0]] = clock() - t0
            k_step[0] += 1
            return ok

        def observer(k, problem, solution, omega, fallback):
            stamps[k] = clock()

        plant.step = timed_step
        traces = []

        def one_round():
            k_step[0] = 0
            traces.append(sim.run(observer=observer))

        if name == names[0]:
            benchmark.pedantic(one_round, rounds=bench_cfg.step_rounds, iterations=1, warmup_rounds=0)
        else:
            for _ in range(bench_cfg.step_rounds):
                one_round()
        trace = traces[-1]
        assert len(trace) == steps and not trace.attrs["diverged"]
        K = len(trace)
        period = np.diff(stamps[:K]) / 1e3        # µs, steps 1..K-1
        physics = physics_ns[:K - 1] / 1e3          # plant.step of steps 0..K-2, inside those periods
        stats = dict(period_med=float(np.median(period)), period_p99=float(np.percentile(period, 99)),
                     physics_med=float(np.median(physics)), physics_p99=float(np.percentile(physics, 99)),
                     control_med=float(np.median(period - physics)), steps=K)
        if name == names[0]:
            benchmark.extra_info.update(stats)
        record_result("physics", solver=name, **stats)
