"""Export a closed-loop sequence of step problems (3.10) for other QP benchmarks.

``forceqp export SCENARIO [--duration S] [--dt DT] [--solver reference] --out FILE.npz`` (:mod:`forceqp.cli`) runs
the scenario's closed loop (§3.4) with a backend in the loop (``reference`` by default),
records every step's problem through the simulator's observer, and writes one ``.npz`` file
(``numpy.savez_compressed``; load it with ``numpy.load``, no pickle needed).

Every step k is the problem of eq. (3.10) in qpsolvers' form (see :mod:`forceqp.control.problem`)

    min_x ½ xᵀ P_k x + q_kᵀ x   s.t.   A_k x = b_k,   lb_k ≤ x ≤ ub_k

with P_k = 2 I (½ xᵀ P x = ωᵀω), q_k = 0, A_k = J(θ_k, p̂_k) (m × n, n the arm's joint count; m = 6 for the "pose" task,
3 for "position"), b_k = ẋ̂_r,k (the admittance reference (3.9)) and the escape-velocity box
lb_k, ub_k (finite). There are no inequality rows (qpsolvers' G, h are None).

File format (``format_version`` 1), K = number of recorded steps, n = the arm's joint count (7 for the
chapter's iiwa, 6 for the ur5e), m = rows:

=================  ===============  ==========================================================
array              shape, dtype     meaning
=================  ===============  ==========================================================
``P``              (K, n, n) f8     cost matrix of each step
``q``              (K, n) f8        cost vector
``A``              (K, m, n) f8     equality matrix Ĵ
``b``              (K, m) f8        equality right-hand side ẋ̂_r
``lb``, ``ub``     (K, n) f8        box bounds
``x``              (K, n) f8        the reference solution of each step: the exact optimum of
                                    (3.10) where ``status`` is ``"optimal"``; on the other
                                    steps (the box makes Ĵω = ẋ̂_r unsatisfiable) the
                                    least-squares compromise inside the box (min ‖Ax − b‖²,
                                    then ‖x‖²), i.e. what the loop applied
``status``         (K,) <U16        the reference backend's status of each step
                                    (``optimal``, ``infeasible``, ``inaccurate``, …)
``fallback``       (K,) i1          1 where ``x`` is the least-squares compromise
``t``              (K,) f8          time of the step (s), t_k = k dt
``omega_loop``     (K, n) f8        only when ``--solver`` is not ``reference``: the velocity
                                    the loop's own backend applied (the trajectory it drove)
``scenario``,      0-d <U           scenario name, backend in the loop, task ("pose" /
``solver``,                         "position")
``task``
``dt``             0-d f8           control period (s)
``diverged``       0-d bool         the loop stopped early (non-finite or runaway θ)
``format_version`` 0-d i8           1
=================  ===============  ==========================================================

The problems are recorded in the loop's order, so a replay in order reproduces the warm-start
conditions a backend meets in the closed loop. Rebuild them for qpsolvers with
:func:`load_problems` (or by hand: ``qpsolvers.Problem(P[k], q[k], None, None, A[k], b[k],
lb[k], ub[k])``).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
from .. import solvers
from ..scenario import load_scenario
from ..loop import Simulation
from ..solvers.base import Status
from ..solvers.reference import least_squares_in_box
from .io import atomic_write_bytes, ensure_dir

FORMAT_VERSION = 1
#: Array names every export file holds (besides the scalar metadata).
ARRAYS: tuple[str, ...] = ("P", "q", "A", "b", "lb", "ub", "x", "status", "fallback", "t")


def record_problems(scenario: Any, duration: float | None = None, solver: str = "reference",
                    dt: float | None = None, profile: str = "default") -> dict[str, np.ndarray]:
    """Run the closed loop and return the recorded step problems as stacked arrays.

    Args:
        scenario: a shipped scenario name, a TOML path or a :class:`~forceqp.scenario.Scenario`.
        duration, dt: override the scenario's (s).
        solver: the backend in the loop (drives the trajectory). ``x`` is always the
            ``reference`` solution of each recorded problem; with another backend in the loop a
            separate reference instance solves each problem and ``omega_loop`` is added.
        profile: settings profile of the loop's backend.

    Returns:
        name → array, in the format of the module docstring (scalars as 0-d arrays).
    """

    sc = load_scenario(scenario).with_overrides(duration=duration, dt=dt)
    sim = Simulation(sc, solver, profile=profile)
    steps, n, m = sc.steps, int(sim.controller.n), sc.rows
    P = np.empty((steps, n, n))
    q = np.empty((steps, n))
    A = np.empty((steps, m, n))
    b = np.empty((steps, m))
    lb = np.empty((steps, n))
    ub = np.empty((steps, n))
    x = np.empty((steps, n))
    status = np.empty(steps, dtype="<U16")
    fallback = np.zeros(steps, dtype=np.int8)
    in_loop = solver == "reference"
    omega_loop = None if in_loop else np.empty((steps, n))
    ref = None
    if not in_loop:

        ref = solvers.make("reference")
        tol = ref.check_tol
    count = 0

    def observer(k: int, problem: Any, solution: Any, omega_applied: np.ndarray, fell_back: int) -> None:
        nonlocal count
        P[k] = problem.P
        q[k] = problem.q
        A[k] = problem.A
        b[k] = problem.b
        lb[k] = problem.lb
        ub[k] = problem.ub
        if in_loop:
            x[k] = omega_applied
            status[k] = solution.status.value
            fallback[k] = fell_back
        else:
            omega_loop[k] = omega_applied
            sol = ref.solve(problem)
            xs = sol.x
            ok = sol.status is Status.OPTIMAL and bool(np.isfinite(xs).all())
            if ok:
                ok = (float(np.abs(problem.A @ xs - problem.b).max()) <= tol
                      and float(max((problem.lb - xs).max(), (xs - problem.ub).max())) <= tol)
            if not ok:
                xs = least_squares_in_box(problem).x
                fallback[k] = 1
            x[k] = xs[:n]
            status[k] = sol.status.value
        count = k + 1

    trace = sim.run(observer=observer)
    K = count
    out: dict[str, np.ndarray] = {
        "P": P[:K], "q": q[:K], "A": A[:K], "b": b[:K], "lb": lb[:K], "ub": ub[:K],
        "x": x[:K], "status": status[:K], "fallback": fallback[:K],
        "t": np.arange(K) * sc.dt,
        "scenario": np.array(sc.name), "solver": np.array(str(solver)), "task": np.array(sc.task),
        "dt": np.array(sc.dt), "format_version": np.array(FORMAT_VERSION, dtype=np.int64),
    }
    if omega_loop is not None:
        out["omega_loop"] = omega_loop[:K]
    out["diverged"] = np.array(bool(trace.attrs.get("diverged", False)))
    return out


def save_problems(data: dict[str, np.ndarray], out: str | os.PathLike) -> Path:
    """Write ``data`` (as returned by :func:`record_problems`) to ``out`` atomically.

    The file is written to a temporary name in the same folder, then renamed, so an
    interrupted export never leaves a truncated file. Raises :class:`OutputError`.
    """
    import io as _io


    path = Path(out)
    ensure_dir(path.parent if str(path.parent) else Path("."))
    buf = _io.BytesIO()
    np.savez_compressed(buf, **data)
    atomic_write_bytes(path, buf.getvalue())
    return path


def export_problems(scenario: Any, duration: float | None = None, out: str | os.PathLike = "problems.npz",
                    solver: str = "reference", dt: float | None = None, profile: str = "default") -> Path:
    """Record the scenario's step problems (see :func:`record_problems`) and write ``out``.

    >>> export_problems("circle", duration=2.0, out="circle.npz")  # doctest: +SKIP

    Returns the path written.
    """
    data = record_problems(scenario, duration=duration, solver=solver, dt=dt, profile=profile)
    return save_problems(data, out)


def load_problems(source: str | os.PathLike | Any) -> list:
    """Rebuild the ``qpsolvers.Problem`` of every step of an export file (or loaded npz).

    Each problem owns copies of its arrays (safe to keep). The reference solutions are
    ``numpy.load(file)["x"]``.
    """
    import qpsolvers

    data = np.load(source) if isinstance(source, (str, os.PathLike)) else source
    P, q, A, b, lb, ub = (np.asarray(data[k]) for k in ("P", "q", "A", "b", "lb", "ub"))
    return [
        qpsolvers.Problem(P[k].copy(), q[k].copy(), None, None, A[k].copy(), b[k].copy(),
                          lb[k].copy(), ub[k].copy())
        for k in range(P.shape[0])
    ]
