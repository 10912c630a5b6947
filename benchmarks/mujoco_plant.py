"""Closed-loop numbers of the physics plant (issue 12), one row per scenario × backend.

    PYTHONPATH=src python benchmarks/mujoco_plant.py [--duration 20]
        [--scenarios circle-mujoco panda-circle-mujoco] [--solvers reference proxqp ...]
        [--exact] [--out results/physics/closed_loop.csv]

``--exact``: the estimates start at the truth (k_p, k_d, the robot's parameters) and the
adaptation is off, so the force error is the physics' alone (the issue's "estimates equal the
truth" target). ``--friction MU`` overrides the scenarios' tool–surface friction.

Per run: tangential and force RMSE after the scenario's settle time (true force against F_d),
the impact peak (max true force in the 0.5 s after the first contact), the number of control
samples without contact from 50 ms after the first contact on, max |θ̇_k − ω_{k−1}| after 0.1,
0.2 and 0.5 s (measured joint velocity against the command it follows), the first-5-ms
overshoot of the measured θ̇ (max over joints of |θ̇| / its limit in t ≤ 5 ms), the largest
measured-θ̇ limit excursion after 0.1 s, the largest angle-limit excursion, wall and process CPU
time of the run (on a shared machine the CPU time is the code's cost) and the median and p99 time
of one control step plus its physics (sense → control → record → plant.step).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import pathlib
import time

import numpy as np

from forceqp.loop.simulator import Simulation
from forceqp.bench.metrics import steady_state_mask, tangential_error
from forceqp.scenario import load_scenario


def _max(a) -> float:
    a = np.asarray(a, float)
    return float(a.max()) if a.size else float("nan")


def _rms(a) -> float:
    a = np.asarray(a, float)
    return float(np.sqrt(np.mean(a**2))) if a.size else float("nan")


def exact_estimates(scenario):
    """The scenario with its estimates at the truth and the adaptation off."""
    sc = load_scenario(scenario)
    surface = dataclasses.replace(sc.surface, stiffness_estimate=sc.surface.stiffness,
                                  damping_estimate=sc.surface.damping)
    robot = dataclasses.replace(sc.robot, lengths_estimate=np.array(sc.robot.lengths, float))
    controller = dataclasses.replace(sc.controller, adapt=False)
    return dataclasses.replace(sc, surface=surface, robot=robot, controller=controller)


def with_friction(sc, mu: float):
    """The scenario with the tool–surface friction coefficient μ."""
    return dataclasses.replace(sc, plant=dataclasses.replace(sc.plant, friction=mu))


def run(scenario: str, solver: str, duration: float | None, exact: bool = False,
        friction: float | None = None) -> dict:
    sc = exact_estimates(scenario) if exact else load_scenario(scenario)
    if friction is not None:
        sc = with_friction(sc, friction)
    sim = Simulation(sc, solver, duration=duration)
    row = {"scenario": scenario, "estimates": "exact" if exact else "scenario",
           "friction": sc.plant.friction}
    row.update(measure(sim.scenario, sim.controller, sim.plant,
                       lambda obs: sim.run(observer=obs), solver))
    return row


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
    gap = np.abs(dq[1:] - cmd[:-1])
    track = _max(gap[late[1:]])
    track_02 = _max(gap[t[1:] >= 0.2])
    track_05 = _max(gap[t[1:] >= 0.5])
    held = t >= (t[touch[0]] + 0.05 if touch.size else np.inf)
    lost = int(np.sum(f_true[held] <= 0.0))
    lim = controller.robot.limits
    ratio = np.maximum(dq / lim.dtheta_max, dq / lim.dtheta_min)
    early = t <= 0.005 + 1e-12
    vel_exc = np.maximum(0.0, np.maximum(dq - lim.dtheta_max, lim.dtheta_min - dq))
    return {
        "solver": solver, "diverged": bool(df.attrs["diverged"]), "t_end": float(t[-1]),
        "pos_rmse_mm": 1e3 * _rms(e_t[ss]),
        "force_rmse_n": _rms(ferr[ss]),
        "impact_peak_n": impact,
        "contact_lost_samples": lost,
        "qdot_track_err_max": track,
        "qdot_track_err_after_0.2s": track_02,
        "qdot_track_err_after_0.5s": track_05,
        "qdot_over_limit_5ms": _max(ratio[early]),
        "qdot_excess_after_0.1s": _max(vel_exc[late]),
        "angle_violation_max": float(df["angle_violation"].max()),
        "fallback_steps": int(df["fallback"].sum()),
        "wall_s": wall,
        "cpu_s": cpu,
        "step_plus_physics_us_median": float(np.median(t_step[1:])) if t.size > 1 else float("nan"),
        "step_plus_physics_us_p99": float(np.percentile(t_step[1:], 99)) if t.size > 1 else float("nan"),
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenarios", nargs="+", default=["circle-mujoco", "panda-circle-mujoco"])
    ap.add_argument("--duration", type=float, default=None)
    ap.add_argument("--solvers", nargs="+",
                    default=["reference", "proxqp", "osqp", "clarabel", "rnn", "pjmi"])
    ap.add_argument("--exact", action="store_true", help="estimates at the truth, adaptation off")
    ap.add_argument("--friction", type=float, default=None, help="override the scenario's μ")
    ap.add_argument("--out", type=pathlib.Path, default=None, help="also write the rows to CSV")
    a = ap.parse_args()
    rows = []
    for scenario in a.scenarios:
        for solver in a.solvers:
            row = run(scenario, solver, a.duration, a.exact, a.friction)
            rows.append(row)
            print(" ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                           for k, v in row.items()), flush=True)
    if a.out is not None:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        with a.out.open("w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)


if __name__ == "__main__":
    main()
