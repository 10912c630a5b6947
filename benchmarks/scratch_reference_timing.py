"""Timing of the ``reference`` backend against DAQP's native persistent model (not a test).

    /work/venv/bin/python benchmarks/scratch_reference_timing.py [--steps N] [--seed S]

Sequences (each solved by both, in one run, interleaved per step so that machine noise hits
both alike):

- ``random-6`` / ``random-3``: independent random feasible problems of forceqp.testing
  (half with active bounds);
- ``loop-6`` / ``loop-3``: closed-loop-like sequences: θ and the reference ẋ̂_r drift
  slowly (random walk) so that consecutive problems are near-identical, with bounds
  sometimes active and occasional infeasible steps.

- ``rec:<scenario>``: the recorded closed-loop sequences of ``benchmarks/data/*.npz`` (the
  ones the benchmark suite replays), with the median / p99 of ``ref.solve`` also over the
  recorded infeasible steps alone (the least-squares compromise).

Per step the reference backend gets the step problem rewritten in place (as in the loop);
DAQP gets ``Model.update(A, bupper, blower)`` + ``Model.solve()`` on a model set up once
(its warm start is the previous active set). Times: ``ref.solve`` = the backend's
``solve_ns`` (around the compiled core), ``ref.call`` = the whole ``backend.solve`` Python
call, ``daqp.call`` = update + solve Python calls, ``daqp.native`` = DAQP's reported solve
time. Median and p99 in µs.
"""

from __future__ import annotations

import argparse
import time
from ctypes import c_int

import daqp
import numpy as np

from forceqp import testing
from forceqp.problem import StepProblemBuffer
from forceqp.solvers.reference import ReferenceBackend


def random_sequence(rng, rows, steps):
    out = []
    for k in range(steps):
        pr = testing.random_feasible_problem(rng, rows, active=bool(k % 2))
        out.append((pr.A.copy(), pr.b.copy(), pr.lb.copy(), pr.ub.copy()))
    return out


def loop_sequence(rng, rows, steps):
    theta = testing.random_configuration(rng, margin=0.3)
    a = testing.TRUE_LENGTHS.copy()
    w = rng.uniform(-1.0, 1.0, 7) * 0.5
    kin = testing._kin()
    out = []
    for _ in range(steps):
        theta = np.clip(theta + 1e-3 * w + rng.normal(0, 2e-4, 7), -1.9, 1.9)
        w = np.clip(w + rng.normal(0, 0.02, 7), -2.5, 2.5)
        lb, ub = testing.random_box(rng, theta)
        J = kin.jacobian(theta, a, rows=rows)
        out.append((J, J @ w, lb, ub))  # w may leave the box: active bounds, some infeasible
    return out


def recorded_sequences():
    from pathlib import Path

    out = {}
    for path in sorted((Path(__file__).parent / "data").glob("*.npz")):
        with np.load(path) as data:
            seq = [(np.array(data["A"][k]), np.array(data["b"][k]), np.array(data["lb"][k]),
                    np.array(data["ub"][k])) for k in range(data["A"].shape[0])]
            out[path.stem] = (seq, np.asarray(data["status"]) != "optimal")
    return out


def run(seq, rows):
    buf = StepProblemBuffer(rows)
    pr = buf.problem
    be = ReferenceBackend()
    model = daqp.Model()
    n = 7
    H = 2.0 * np.eye(n)
    f = np.zeros(n)
    sense = np.zeros(n + rows, dtype=c_int)
    sense[n:] = 5
    A0, b0, lb0, ub0 = seq[0]
    bu = np.concatenate([ub0, b0])
    bl = np.concatenate([lb0, b0])
    model.setup(H, f, np.ascontiguousarray(A0), bu, bl, sense)
    ref_solve, ref_call, d_call, d_native, iters, stat = [], [], [], [], [], {}
    for A, b, lb, ub in seq:
        buf.update(A, b, lb, ub)
        t0 = time.perf_counter_ns()
        sol = be.solve(pr)
        t1 = time.perf_counter_ns()
        ref_call.append(t1 - t0)
        ref_solve.append(sol.solve_ns)
        iters.append(sol.iterations)
        stat[str(sol.status)] = stat.get(str(sol.status), 0) + 1
        bu[:n] = ub
        bu[n:] = b
        bl[:n] = lb
        bl[n:] = b
        t0 = time.perf_counter_ns()
        model.update(A=A, bupper=bu, blower=bl)
        x, fval, flag, info = model.solve()
        t1 = time.perf_counter_ns()
        d_call.append(t1 - t0)
        d_native.append(info["solve_time"] * 1e9)
    return ref_solve, ref_call, d_call, d_native, iters, stat


def q(v, p):
    return float(np.percentile(np.asarray(v[10:], float), p)) / 1e3


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=5000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    ReferenceBackend().solve(testing.random_feasible_problem(rng, 6))  # compile / load cache
    print(f"{'sequence':10s} {'ref.solve':>17s} {'ref.call':>17s} {'daqp.call':>17s} "
          f"{'daqp.native':>17s}   (median / p99, µs)  ref iters mean/max, statuses")
    for name, gen, rows in (("random-6", random_sequence, 6), ("random-3", random_sequence, 3),
                            ("loop-6", loop_sequence, 6), ("loop-3", loop_sequence, 3)):
        steps = args.steps if name.startswith("loop") else max(args.steps // 5, 200)
        seq = gen(rng, rows, steps)
        rs, rc, dc, dn, it, st = run(seq, rows)
        cols = " ".join(f"{q(v, 50):7.2f} / {q(v, 99):7.2f}" for v in (rs, rc, dc, dn))
        print(f"{name:10s} {cols}   {np.mean(it):.2f}/{max(it)} {st}")
    pooled_ref, pooled_daqp, pooled_inf = [], [], []
    for name, (seq, infeasible) in recorded_sequences().items():
        rows = seq[0][0].shape[0]
        rs, rc, dc, dn, it, st = run(seq, rows)
        cols = " ".join(f"{q(v, 50):7.2f} / {q(v, 99):7.2f}" for v in (rs, rc, dc, dn))
        inf = np.asarray(rs, float)[infeasible]
        print(f"rec:{name[:12]:12s} {cols}   {np.mean(it):.2f}/{max(it)} {st}"
              f"  infeasible steps: {np.median(inf) / 1e3:.2f} / {np.percentile(inf, 99) / 1e3:.2f}")
        pooled_ref += rs[1:]
        pooled_daqp += dc[1:]
        pooled_inf += list(inf)
    if pooled_ref:
        r, dq = np.asarray(pooled_ref, float), np.asarray(pooled_daqp, float)
        print(f"recorded, pooled: ref.solve {np.median(r) / 1e3:.2f} / {np.percentile(r, 99) / 1e3:.2f}, "
              f"daqp.call {np.median(dq) / 1e3:.2f} / {np.percentile(dq, 99) / 1e3:.2f} "
              f"(ratios {np.median(r) / np.median(dq):.2f} / "
              f"{np.percentile(r, 99) / np.percentile(dq, 99):.2f}); infeasible steps "
              f"{np.median(pooled_inf) / 1e3:.2f} / {np.percentile(pooled_inf, 99) / 1e3:.2f}")


if __name__ == "__main__":
    main()
