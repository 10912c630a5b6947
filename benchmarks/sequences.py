"""The recorded closed-loop QP sequences and how they are replayed (shared by the benchmark
suite and the qpbenchmark warm-start track).

A sequence (``benchmarks/data/<scenario>.npz``, recorded once with ``reference`` in the loop,
format in :mod:`forceqp.bench.export`) is written step by step into ONE ``StepProblemBuffer``
problem — the object the loop hands to backends, updated in place — and solved by a backend
reset at the start (warm start from step to step as in the loop), so every backend solves
exactly the same problems in the same order (:func:`replay`).

``daqp-native`` (:class:`DaqpNative`) is the in-run yardstick: DAQP's own Python API
(``daqp.Model``) with one persistent model set up on the first step (simple bounds first, then
the m equality rows with sense 5), then ``update(A, bupper, blower)`` and ``solve()`` each step;
``update`` without ``sense`` keeps the previous solve's working set, i.e. it is warm-started.
Its ``solve`` time is ``Model.update()`` + ``Model.solve()`` (``update`` does the factorisation
work: it refreshes DAQP's LDP transform, so ``solve()`` alone would not be a solve); ``call``
adds the building of the bound vectors. DAQP's own C-core time (``info["solve_time"]``) is kept
as ``core_ns``.
"""

from __future__ import annotations

import time
from pathlib import Path

import daqp
import numpy as np

from forceqp import solvers
from forceqp.bench.export import export_problems
from forceqp.control.problem import StepProblemBuffer
from forceqp.solvers.base import StepSolution, Status

DATA = Path(__file__).parent / "data"

#: Scenarios whose recorded QP sequences are replayed: the chapter's five and two robots' (the
#: 7-joint Panda, the 6-joint UR5e with its square 6×6 pose task).
SCENARIOS: tuple[str, ...] = ("circle", "rhodonea", "fixed-points", "fixed-point-pjmi", "fixed-point-pjmi-neg",
                             "panda-circle", "ur5e-circle")
#: Length of each recorded sequence (s of closed loop with ``reference``, from t = 0: the
#: approach with its infeasible steps, first contact and tracking).
SEQUENCE_SECONDS = 3.0
KEYS = ("P", "q", "A", "b", "lb", "ub", "x", "status", "fallback")


def sequence_path(name: str) -> Path:
    return DATA / f"{name}.npz"


def ensure_sequence(name: str) -> Path:
    """The recorded sequence of ``name`` (regenerated deterministically when missing).

    The committed files were made by ``forceqp export NAME --duration 3 --out
    benchmarks/data/NAME.npz`` (the reference backend in the loop). A deleted file is made
    again the same way on first use.
    """
    path = sequence_path(name)
    if not path.is_file():
        export_problems(name, duration=SEQUENCE_SECONDS, out=path)
    return path


def load_sequence(name: str, steps: int | None = None) -> dict[str, np.ndarray]:
    """The recorded arrays of ``name`` (its first ``steps`` steps), with its ``dt``."""
    with np.load(ensure_sequence(name)) as data:
        K = data["P"].shape[0] if steps is None else min(steps, data["P"].shape[0])
        seq = {k: np.array(data[k][:K]) for k in KEYS}
        seq["dt"] = float(data["dt"])
    return seq


DAQP_NATIVE = "daqp-native"
DAQP_STATUS = {1: Status.OPTIMAL, 2: Status.OPTIMAL, -1: Status.INFEASIBLE, -2: Status.ITERATION_LIMIT}


class DaqpNative:
    """DAQP through its own API with a persistent, warm-started ``daqp.Model``.

    The step QP (3.10) in DAQP's form: min ½xᵀHx + fᵀx s.t. blower ≤ [x; A x] ≤ bupper with
    H = P, f = q, the first n bounds the box and the last m rows equalities (sense 5,
    blower = bupper = b).
    """

    name = DAQP_NATIVE
    is_qp_solver = True

    def __init__(self) -> None:
        self._daqp = daqp
        self._model = None
        self._shape: tuple[int, int] | None = None

    def reset(self) -> None:
        self._model = None

    def solve(self, problem) -> StepSolution:
        n, m = problem.P.shape[0], problem.A.shape[0]
        if self._model is None or self._shape != (n, m):
            self._shape = (n, m)
            self._bu = np.empty(n + m)
            self._bl = np.empty(n + m)
            self._sense = np.concatenate([np.zeros(n), np.full(m, 5)]).astype(np.int32)
        bu, bl = self._bu, self._bl
        bu[:n] = problem.ub
        bu[n:] = problem.b
        bl[:n] = problem.lb
        bl[n:] = problem.b
        t0 = time.perf_counter_ns()
        setup = 0
        try:
            if self._model is None:
                self._model = self._daqp.Model()
                self._model.setup(np.array(problem.P, dtype=float), np.array(problem.q, dtype=float),
                                  np.array(problem.A, dtype=float), bu, bl, self._sense)
                setup = time.perf_counter_ns() - t0
                t1 = time.perf_counter_ns()
            else:
                t1 = t0
                self._model.update(A=problem.A, bupper=bu, blower=bl)
            x, _, flag, info = self._model.solve()
            t2 = time.perf_counter_ns()
        except Exception as exc:  # pragma: no cover
            self._model = None
            return StepSolution(np.zeros(n), Status.ERROR, info={"error": repr(exc)})
        return StepSolution(np.asarray(x, dtype=float), DAQP_STATUS.get(int(flag), Status.ERROR),
                            iterations=int(info.get("iterations", 0)), solve_ns=t2 - t1, setup_ns=setup,
                            info={"core_ns": float(info.get("solve_time", 0.0)) * 1e9})


def make_backend(name: str, dt: float, epsilon: float, profile: str = "default"):
    """The backend ``name`` with a settings profile, told the loop facts it declares as
    settings (``dt``, ``epsilon``); ``daqp-native`` has DAQP's defaults only."""
    if name == DAQP_NATIVE:
        return DaqpNative()
    keys = solvers.backend_class(name).SETTINGS
    loop = {k: v for k, v in (("dt", dt), ("epsilon", epsilon)) if k in keys}
    return solvers.make(name, profile=profile, **loop)


def replay(backend, seq: dict, keep: bool = False) -> dict[str, np.ndarray]:
    """Solve every step of ``seq`` in order on one reused problem; return timings and outputs."""
    P, q, A, b, lb, ub = (seq[k] for k in ("P", "q", "A", "b", "lb", "ub"))
    K, m, n = A.shape
    buf = StepProblemBuffer(m, n)
    pr = buf.problem
    pr.P[:] = P[0]
    pr.q[:] = q[0]
    backend.reset()
    solve_ns = np.empty(K, dtype=np.int64)
    call_ns = np.empty(K, dtype=np.int64)
    X = np.empty((K, n))
    optimal = np.empty(K, dtype=bool)
    core = np.zeros(K)
    sols = [] if keep else None
    clock = time.perf_counter_ns
    for k in range(K):
        buf.update(A[k], b[k], lb[k], ub[k])
        t0 = clock()
        sol = backend.solve(pr)
        t1 = clock()
        call_ns[k] = t1 - t0
        solve_ns[k] = sol.solve_ns
        X[k] = sol.x[:n]
        optimal[k] = sol.status is Status.OPTIMAL
        core[k] = sol.info.get("core_ns", 0.0) if sol.info else 0.0
        if keep:
            sols.append((None if sol.y is None else np.array(sol.y),
                         None if sol.z_box is None else np.array(sol.z_box)))
    return dict(solve_ns=solve_ns, call_ns=call_ns, x=X, optimal=optimal, sols=sols, core_ns=core)
