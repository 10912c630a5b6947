"""Writes tests/data/diag_p_answers.npz: the native QP backends' (and pjmi's) answers on P = 2I, q = 0 step
problems (and their relaxed variant), as computed by the code BEFORE dense P was supported
(commit 23b2a3b). tests/solvers/test_dense_qp.py and tests/solvers/test_pjmi_general.py assert today's code
gives the same answers.

    git archive 23b2a3b src | tar -x -C /tmp/old
    PYTHONPATH=/tmp/old/src python tests/data/make_diag_p_answers.py tests/data/diag_p_answers.npz

Problems: 24 in one warm sequence per backend (iiwa Jacobians, 3 and 6 rows, with and without
active bounds, every 4th one relaxed), stored with the answers so the file does not depend on
forceqp.bench.problems staying the same.
"""

from __future__ import annotations

import sys

import numpy as np

from forceqp import solvers
from forceqp.control.problem import step_problem
from forceqp.bench.problems import random_feasible_problem

BACKENDS = ["osqp", "proxqp", "clarabel"] + ["qpsolvers:" + s for s in
                                             ("clarabel", "daqp", "highs", "osqp", "piqp", "proxqp", "quadprog")] + ["pjmi", "pjmi-clip"]


def problems():
    rng = np.random.default_rng(2026)
    out = []
    for k in range(24):
        pr = random_feasible_problem(rng, 3 if k % 3 == 0 else 6, active=k % 2 == 1)
        out.append((pr.A, pr.b, pr.lb, pr.ub, k % 4 == 3))
    return out


def main(path: str) -> None:
    data: dict[str, np.ndarray] = {}
    probs = problems()
    for k, (A, b, lb, ub, relaxed) in enumerate(probs):
        data[f"A{k}"], data[f"b{k}"], data[f"lb{k}"], data[f"ub{k}"] = A, b, lb, ub
        data[f"relaxed{k}"] = np.array(relaxed)
    for name in BACKENDS:
        for profile in ("default", "high"):
            be = solvers.make(name, profile=profile)
            xs, st, it = [], [], []
            for A, b, lb, ub, relaxed in probs:
                sol = be.solve(step_problem(A, b, lb, ub, relaxed=relaxed))
                xs.append(np.pad(sol.x, (0, 13 - sol.x.size), constant_values=np.nan))
                st.append(str(sol.status))
                it.append(sol.iterations)
            data[f"{name}|{profile}|x"] = np.array(xs)
            data[f"{name}|{profile}|status"] = np.array(st)
            data[f"{name}|{profile}|iterations"] = np.array(it)
    np.savez_compressed(path, **data)


if __name__ == "__main__":
    main(sys.argv[1])
