"""Dense-P benchmark (issue 20): ``reference``'s dense path against DAQP native on slowly
varying dense step problems, interleaved step by step.

Sequences (:func:`dense_sequences`), each a list of problems (3.10) solved in order:

- ``panda-kinetic``: the recorded ``panda-circle`` problems (A = J, b, box; m = 6, n = 7) with
  P = M(θ_k), the Panda's mass matrix (Pinocchio's CRBA on the shipped URDF) along the
  recorded joint path θ_k = θ0 + Σ_{j<k} ω_j dt, q = 0 (the objective ½ωᵀMω);
- ``panda-kinetic-q``: the same with q = κ M(θ_k)(θ_k − θ0), κ = 4 1/s;
- ``panda-kinetic-relaxed``: the relaxed variant, x = [ω; δ] (n = 13), P = diag(M(θ_k), 2ρI),
  A = [J, −I], δ unbounded, ρ = 1e6 (:data:`forceqp.control.problem.RELAXED_RHO`);
- ``spd-9x3``: :func:`forceqp.bench.fuzz.spd_sequence` (n = 9, m = 3, condition 1e4, a rotating
  eigenbasis, active bounds).

Each step is solved by ``reference`` (one backend object, warm start as in the loop) and by
DAQP native (a persistent ``daqp.Model``, ``update(H, f, A, bupper, blower)`` + ``solve()``
per step, warm-started: ``update`` without ``sense`` keeps the working set), one right after
the other. Asserted: on every step DAQP solves, ``reference`` is optimal, agrees with it to
1e-8 (‖x − x_DAQP‖∞ / (1 + ‖x_DAQP‖∞)) and passes the plain-numpy KKT check
(:func:`forceqp.bench.fuzz.kkt_violation`) at 1e-10 (its certificate's max is reported); ``reference`` never says optimal where DAQP says infeasible. Reported (extra_info and
the table printed at the end; with ``-s``): median and p99 of each backend's own solve time
and their ratios, and the p99 ratio over the steps DAQP solves (on its infeasible steps
``reference`` computes the least-squares compromise, DAQP stops at its verdict).
"""

from __future__ import annotations

import time

import numpy as np
import pytest
import qpsolvers

from forceqp.bench import fuzz
from forceqp.control.problem import RELAXED_RHO
from forceqp.solvers.base import Status
from forceqp.solvers.reference import ReferenceBackend, kkt_certificate

from sequences import ensure_sequence

SEQUENCES = ("panda-kinetic", "panda-kinetic-q", "panda-kinetic-relaxed", "spd-9x3")
ROWS: list[dict] = []


def panda_mass() -> callable:
    """θ ↦ M(θ) of the shipped Panda (Pinocchio's CRBA, made symmetric)."""
    import pinocchio as pin

    from forceqp.plants.mujoco_model import configuration
    from forceqp.robots.registry import ROBOTS
    from forceqp.robots.urdf import UrdfRobot

    info = ROBOTS["panda"]
    model = UrdfRobot(info.path, info.end_effector).pinocchio_model()
    data = model.createData()

    def mass(theta: np.ndarray) -> np.ndarray:
        M = pin.crba(model, data, configuration(model, theta))
        M = np.triu(M) + np.triu(M, 1).T
        return np.ascontiguousarray(M)

    return mass


def dense_sequences(steps: int) -> dict[str, dict[str, np.ndarray]]:
    """The sequences of the module docstring, ``steps`` long each."""
    from forceqp.scenario import load_scenario

    with np.load(ensure_sequence("panda-circle")) as data:
        K = min(steps, data["A"].shape[0])
        A, b, lb, ub, x = (np.array(data[k][:K]) for k in ("A", "b", "lb", "ub", "x"))
        dt = float(data["dt"])
    theta0 = np.asarray(load_scenario("panda-circle").robot.theta0, float)
    theta = theta0 + np.vstack([np.zeros(7), np.cumsum(x[:-1], axis=0) * dt])
    mass = panda_mass()
    M = np.array([mass(t) for t in theta])
    m, n = A.shape[1], A.shape[2]
    out = {"panda-kinetic": dict(P=M, q=np.zeros((K, n)), A=A, b=b, lb=lb, ub=ub)}
    q = 4.0 * np.einsum("kij,kj->ki", M, theta - theta0)
    out["panda-kinetic-q"] = dict(P=M, q=q, A=A, b=b, lb=lb, ub=ub)
    nr = n + m
    Pr = np.zeros((K, nr, nr))
    Pr[:, :n, :n] = M
    Pr[:, n:, n:] = 2.0 * RELAXED_RHO * np.eye(m)
    Ar = np.concatenate([A, np.broadcast_to(-np.eye(m), (K, m, m))], axis=2)
    inf = np.full((K, m), np.inf)
    out["panda-kinetic-relaxed"] = dict(P=Pr, q=np.zeros((K, nr)), A=Ar, b=b,
                                        lb=np.concatenate([lb, -inf], axis=1),
                                        ub=np.concatenate([ub, inf], axis=1))
    out["spd-9x3"] = fuzz.spd_sequence(3, K, n=9, m=3, cond=1e4)
    return out


class DaqpDense:
    """DAQP native with a persistent, warm-started model for problems whose P, q change."""

    def __init__(self) -> None:
        import daqp

        self._daqp = daqp
        self.model = None

    def solve(self, P, q, A, b, lb, ub):
        n, m = q.shape[0], b.shape[0]
        bu = np.concatenate([ub, b])
        bl = np.concatenate([lb, b])
        t0 = time.perf_counter_ns()
        if self.model is None:
            sense = np.concatenate([np.zeros(n), np.full(m, 5)]).astype(np.int32)
            self.model = self._daqp.Model()
            self.model.setup(P, q, A, bu, bl, sense)
        else:
            self.model.update(H=P, f=q, A=A, bupper=bu, blower=bl)
        xs, _, flag, info = self.model.solve()
        return np.asarray(xs, dtype=float), int(flag), time.perf_counter_ns() - t0


@pytest.fixture(scope="module")
def dense_seqs(bench_cfg):
    return dense_sequences(bench_cfg.seq_steps)


@pytest.mark.parametrize("name", SEQUENCES)
def test_dense_vs_daqp_interleaved(benchmark, name, dense_seqs, bench_cfg):
    seq = dense_seqs[name]
    P, q, A, b, lb, ub = (np.ascontiguousarray(seq[k]) for k in ("P", "q", "A", "b", "lb", "ub"))
    K = A.shape[0]
    ref = ReferenceBackend()
    pr = qpsolvers.Problem(P[0].copy(), q[0].copy(), None, None, A[0].copy(), b[0].copy(),
                           lb[0].copy(), ub[0].copy())
    t_ref: list[int] = []
    t_daqp: list[int] = []
    feasible: list[bool] = []
    worst = {"err": 0.0, "kkt": 0.0}
    counts = {"feasible": 0, "infeasible": 0}

    def one_round():
        ref.reset()
        dq = DaqpDense()
        for k in range(K):
            pr.P[:] = P[k]
            pr.q[:] = q[k]
            pr.A[:] = A[k]
            pr.b[:] = b[k]
            pr.lb[:] = lb[k]
            pr.ub[:] = ub[k]
            sol = ref.solve(pr)
            xd, flag, ns = dq.solve(P[k], q[k], A[k], b[k], lb[k], ub[k])
            if k:
                t_ref.append(sol.solve_ns)
                t_daqp.append(ns)
                feasible.append(flag in (1, 2))
            if flag in (1, 2):
                assert sol.status is Status.OPTIMAL, (name, k, sol.status, sol.info)
                err = float(np.max(np.abs(sol.x - xd)) / (1.0 + np.max(np.abs(xd))))
                assert err <= 1e-8, (name, k, err)
                # the certificate's max (absolute) is reported; asserted: the plain-numpy KKT
                # check with stationarity relative to 1 + ‖Aᵀy‖∞ (relaxed rows: 2ρ = 2e6)
                kkt = kkt_certificate(pr, sol.x, sol.y, sol.z_box)["max"]
                rel = fuzz.kkt_violation(pr, sol.x, sol.y, sol.z_box)
                assert rel <= 1e-10, (name, k, rel, kkt)
                worst["err"] = max(worst["err"], err)
                worst["kkt"] = max(worst["kkt"], kkt)
                counts["feasible"] += 1
            else:
                assert sol.status is not Status.OPTIMAL, (name, k, flag)
                counts["infeasible"] += 1

    benchmark.pedantic(one_round, rounds=bench_cfg.replay_rounds, iterations=1, warmup_rounds=0)
    r, d = np.array(t_ref) / 1e3, np.array(t_daqp) / 1e3
    f = np.array(feasible)
    row = dict(sequence=name, n=int(A.shape[2]), m=int(A.shape[1]), solves=len(r),
               ref_med_us=float(np.median(r)), daqp_med_us=float(np.median(d)),
               ref_p99_us=float(np.percentile(r, 99)), daqp_p99_us=float(np.percentile(d, 99)),
               max_err=worst["err"], kkt_max=worst["kkt"], **counts)
    row["med_ratio"] = row["ref_med_us"] / row["daqp_med_us"]
    row["p99_ratio"] = row["ref_p99_us"] / row["daqp_p99_us"]
    # p99 over the steps DAQP solves: on infeasible steps reference computes the compromise,
    # DAQP stops at its verdict (two different jobs)
    row["p99_feasible_ratio"] = float(np.percentile(r[f], 99) / np.percentile(d[f], 99))
    benchmark.extra_info.update(row)
    ROWS.append(row)
    if len(ROWS) == len(SEQUENCES):
        print("\n| sequence | n | m | solves | feasible / infeasible | ref med µs | DAQP med µs | med ratio | "
              "ref p99 µs | DAQP p99 µs | p99 ratio | p99 ratio, feasible steps | max err vs DAQP | "
              "ref KKT max |")
        print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
        for w in ROWS:
            print(f"| {w['sequence']} | {w['n']} | {w['m']} | {w['solves']} | "
                  f"{w['feasible']} / {w['infeasible']} | {w['ref_med_us']:.2f} | "
                  f"{w['daqp_med_us']:.2f} | {w['med_ratio']:.2f} | {w['ref_p99_us']:.2f} | "
                  f"{w['daqp_p99_us']:.2f} | {w['p99_ratio']:.2f} | {w['p99_feasible_ratio']:.2f} | "
                  f"{w['max_err']:.1e} | {w['kkt_max']:.1e} |")
