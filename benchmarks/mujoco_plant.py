"""Closed-loop numbers of the physics plant (issue 12), one row per backend.

    PYTHONPATH=src python benchmarks/mujoco_plant.py [--duration 20] [--scenario circle-mujoco]
        [--solvers reference,proxqp,osqp,clarabel,rnn,pjmi]

``--scenario panda-circle-mujoco`` runs the test-side Panda scenario of
``tests/test_mujoco_panda.py`` (example-robot-data's Panda; its robot model is test-side).

Per run: tangential and force RMSE after the scenario's settle time (true force against F_d),
the impact peak (max true force in the 0.5 s after the first contact), max |θ̇_k − ω_{k−1}|
after 0.1 s (measured joint velocity against the command it follows), the first-5-ms overshoot
of the measured θ̇ (max over joints of |θ̇| / its limit in t ≤ 5 ms), the largest measured-θ̇
limit excursion after 0.1 s, the largest angle-limit excursion, wall and process CPU time of the
run (on a shared machine the CPU time is the code's cost) and the median time of one control
step plus its physics (sense → control → record → plant.step).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from forceqp.loop.simulator import Simulation
from forceqp.metrics import steady_state_mask, tangential_error


def _max(a) -> float:
    a = np.asarray(a, float)
    return float(a.max()) if a.size else float("nan")


def _rms(a) -> float:
    a = np.asarray(a, float)
    return float(np.sqrt(np.mean(a**2))) if a.size else float("nan")


def run(scenario: str, solver: str, duration: float | None) -> dict:
    if scenario == "panda-circle-mujoco":  # test-side (tests/test_mujoco_panda.py)
        return run_panda(solver, duration)
    sim = Simulation(scenario, solver, duration=duration)
    return measure(sim.scenario, sim.controller, sim.plant, lambda obs: sim.run(observer=obs), solver)


def run_panda(solver: str, duration: float | None) -> dict:
    import pathlib
    import sys

    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "tests"))
    from test_mujoco_panda import panda_arm, panda_scenario

    from forceqp.loop.controller import Controller
    from forceqp.loop.mujoco_plant import mujoco_plant_from_scenario
    from forceqp.loop.simulator import run_steps
    from forceqp.loop.warmup import warm_up
    from forceqp.trace import TraceBuffer

    model, tool = panda_arm()
    sc, robot = panda_scenario(model, tool, duration or 20.0)
    ctl = Controller.from_scenario(sc, solver, robot=robot)
    plant = mujoco_plant_from_scenario(sc, model=model, tool_frame=tool)
    warm_up(ctl, plant, sc.robot.theta0, sc.dt, run_steps, steps=50)

    def go(observer):
        trace = TraceBuffer(sc.steps, 7, 4)
        _, diverged, _ = run_steps(ctl, plant, sc.robot.theta0, sc.dt, sc.steps, trace, observer)
        df = trace.to_frame()
        df.attrs["diverged"] = diverged
        return df

    return measure(sc, ctl, plant, go, solver)


def measure(sc, controller, plant, run_loop, solver: str) -> dict:
    steps, n = sc.steps, plant.n
    dq = np.zeros((steps, n))
    cmd = np.zeros((steps, n))
    t_step = np.zeros(steps)
    last = [time.perf_counter_ns()]
    # the observer runs after the row is recorded and before plant.step: the time between two
    # observer calls is one control step plus its physics
    sensed = plant._sensed  # the reading the step used (written in place by sense)

    def observer(k, problem, solution, omega, fallback):
        now = time.perf_counter_ns()
        t_step[k] = (now - last[0]) * 1e-3
        dq[k] = sensed.dtheta
        cmd[k] = omega
        last[0] = time.perf_counter_ns()

    t0, c0 = time.perf_counter(), time.process_time()
    last[0] = time.perf_counter_ns()
    df = run_loop(observer)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    t = df["t"].to_numpy()
    dq, cmd, t_step = dq[: t.size], cmd[: t.size], t_step[: t.size]  # a diverged run stops early
    ss = steady_state_mask(t, sc.segment_starts(), sc.settle_time)
    e_t = tangential_error(df, sc.surface.normal)
    f_true = df["force_true_n"].to_numpy()
    ferr = f_true - df["force_d_n"].to_numpy()
    touch = np.nonzero(f_true > 0)[0]
    impact = _max(f_true[touch[0]:][t[touch[0]:] <= t[touch[0]] + 0.5]) if touch.size else 0.0
    late = t >= 0.1
    track = _max(np.abs(dq[1:] - cmd[:-1])[late[1:]])
    lim = controller.robot.limits
    ratio = np.maximum(dq / lim.dtheta_max, dq / lim.dtheta_min)
    early = t <= 0.005 + 1e-12
    vel_exc = np.maximum(0.0, np.maximum(dq - lim.dtheta_max, lim.dtheta_min - dq))
    return {
        "solver": solver, "diverged": bool(df.attrs["diverged"]), "t_end": float(t[-1]),
        "pos_rmse_mm": 1e3 * _rms(e_t[ss]),
        "force_rmse_n": _rms(ferr[ss]),
        "impact_peak_n": impact,
        "qdot_track_err_max": track,
        "qdot_over_limit_5ms": _max(ratio[early]),
        "qdot_excess_after_0.1s": _max(vel_exc[late]),
        "angle_violation_max": float(df["angle_violation"].max()),
        "fallback_steps": int(df["fallback"].sum()),
        "wall_s": wall,
        "cpu_s": cpu,
        "step_plus_physics_us_median": float(np.median(t_step[1:])) if t.size > 1 else float("nan"),
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenario", default="circle-mujoco")
    ap.add_argument("--duration", type=float, default=None)
    ap.add_argument("--solvers", default="reference,proxqp,osqp,clarabel,rnn,pjmi")
    a = ap.parse_args()
    for solver in a.solvers.split(","):
        row = run(a.scenario, solver, a.duration)
        print(" ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in row.items()),
              flush=True)


if __name__ == "__main__":
    main()
