"""Solver-only benchmark: the recorded closed-loop QP sequences replayed through every backend.

Each scenario's sequence (``benchmarks/data/<scenario>.npz``, recorded once with ``reference``
in the loop, format in :mod:`forceqp.bench.export`) is written step by step into ONE
``StepProblemBuffer`` problem — the object the loop hands to backends, updated in place — and
solved by a fresh backend (``reset()`` at the start of each round, warm start from step to step
as in the loop). Every backend therefore solves exactly the same problems (3.10) in the same
order. Per solve we keep

- ``solve``: ``StepSolution.solve_ns`` (the backend's own timing of its native call), and
- ``call``: wall time of ``backend.solve(problem)`` (data update, wrapper, output checks),

and report median and p99 over all rounds in ``benchmark.extra_info`` (µs). The first step
of each round (cold: setup, no warm start) is left out of the statistics.

``daqp-native`` is the in-run yardstick: DAQP's own Python API (``daqp.Model``) with one
persistent model set up on the first step (simple bounds first, then the m equality rows with
sense 5), then ``update(A, bupper, blower)`` and ``solve()`` each step; ``update`` without
``sense`` keeps the previous solve's working set, i.e. it is warm-started. Its ``solve`` time
is ``Model.update()`` + ``Model.solve()`` (``update`` does the factorisation work: it refreshes
DAQP's LDP transform, so ``solve()`` alone would not be a solve); ``call`` adds the building of
the bound vectors. DAQP's own C-core time (``info["solve_time"]``) is kept as ``core_ns``.

Statistics over *optimal steps* (steps the recording marks ``optimal``) are kept apart: on
the infeasible steps the exact backends differ in work (``reference`` computes the
least-squares compromise, DAQP stops at the infeasibility certificate), so the p99 over all
steps (≈ 1.4 % are infeasible) mixes two different jobs.
"""

from __future__ import annotations


import numpy as np

from forceqp.control.problem import StepProblemBuffer
from forceqp.scenario import load_scenario
from sequences import DAQP_NATIVE, DaqpNative, make_backend, replay

def test_replay(benchmark, replay_solver, scenario_name, sequences, bench_cfg, record_result):
    seq = sequences[scenario_name]
    eps = load_scenario(scenario_name).controller.epsilon
    backend = make_backend(replay_solver, seq["dt"], eps)
    runs: list[dict] = []

    def one_round():
        runs.append(replay(backend, seq, keep=not runs))

    benchmark.pedantic(one_round, rounds=bench_cfg.replay_rounds, iterations=1, warmup_rounds=0)
    first = runs[0]
    ref_ok = seq["status"] == "optimal"
    solve = np.concatenate([r["solve_ns"][1:] for r in runs])
    call = np.concatenate([r["call_ns"][1:] for r in runs])
    opt_mask = np.concatenate([ref_ok[1:] for _ in runs])
    both = ref_ok & first["optimal"]
    err = np.abs(first["x"] - seq["x"]).max(axis=1)
    max_err = float(err[both].max()) if both.any() else float("nan")
    wrong = int((err[both] > 1e-6).sum())
    # steps off the recorded solution: every step (optimal or not) more than 1e-9 from the
    # recorded x, and the optimal steps more than 1e-6 from it ('wrong')
    off = int((err > 1e-9).sum())
    kkt = None
    if replay_solver == "reference":
        from forceqp.solvers.reference import kkt_certificate
        import qpsolvers

        kkt = 0.0
        for k in np.flatnonzero(first["optimal"]):
            pr = qpsolvers.Problem(seq["P"][k], seq["q"][k], None, None, seq["A"][k], seq["b"][k],
                                   seq["lb"][k], seq["ub"][k])
            y, z = first["sols"][k]
            kkt = max(kkt, kkt_certificate(pr, first["x"][k], y, z)["max"])
        # the reference certifies every optimal step and reproduces its own recording (same
        # problems, same warm-start history; the recording's infeasible steps are the loop's
        # cold fallback call, the replay's the backend's warm compromise: same answer)
        assert kkt <= 1e-10
        assert np.array_equal(first["optimal"], ref_ok)
        assert off == 0, f"{off} steps off the recording (max {float(err.max()):.2e})"
        # the replay is deterministic: every round gives the same answers as the first
        assert all(np.array_equal(r["x"], first["x"]) for r in runs)
    if replay_solver == DAQP_NATIVE:
        # DAQP solves the same QPs exactly: its optimal steps are the reference's
        assert wrong == 0 and np.array_equal(first["optimal"], ref_ok), (wrong, int((first["optimal"] != ref_ok).sum()))
    infeas = np.concatenate([~ref_ok[1:] for _ in runs])
    stats = dict(
        solve_med_us=float(np.median(solve)) / 1e3, solve_p99_us=float(np.percentile(solve, 99)) / 1e3,
        call_med_us=float(np.median(call)) / 1e3, call_p99_us=float(np.percentile(call, 99)) / 1e3,
        solve_opt_med_us=float(np.median(solve[opt_mask])) / 1e3 if opt_mask.any() else None,
        solve_opt_p99_us=float(np.percentile(solve[opt_mask], 99)) / 1e3 if opt_mask.any() else None,
        solve_infeas_med_us=float(np.median(solve[infeas])) / 1e3 if infeas.any() else None,
        solve_infeas_p99_us=float(np.percentile(solve[infeas], 99)) / 1e3 if infeas.any() else None,
        steps=int(seq["A"].shape[0]), rounds=len(runs), off_recording=off,
        non_optimal=int((~first["optimal"]).sum()), ref_non_optimal=int((~ref_ok).sum()),
        wrong_gt_1e6=wrong, max_err=max_err, kkt_max=kkt,
    )
    if replay_solver == DAQP_NATIVE:
        core = np.concatenate([r["core_ns"][1:] for r in runs])
        stats["core_med_us"] = float(np.median(core)) / 1e3
        stats["core_p99_us"] = float(np.percentile(core, 99)) / 1e3
    benchmark.extra_info.update(stats)
    record_result("solvers", solver=replay_solver, scenario=scenario_name, solve_ns=solve, call_ns=call,
                  solve_opt_ns=solve[opt_mask], solve_infeas_ns=solve[infeas], core_med_us=stats.get("core_med_us"),
                  n=len(solve), non_optimal=stats["non_optimal"], wrong=wrong, max_err=max_err, kkt_max=kkt)
    # every backend returns a finite velocity on every step
    assert np.isfinite(first["x"]).all()


def test_reference_vs_daqp_interleaved(benchmark, scenario_name, sequences, bench_cfg, record_result):
    """The speed target of ``reference`` (median ≤ 0.6×, p99 ≤ 1× DAQP native), measured
    interleaved: each recorded step is solved by ``reference`` and by DAQP native one right
    after the other (each with its own problem buffer and warm start), so that the load of a
    shared machine hits both alike. Both must reproduce the recording (reference: x to 1e-9
    on every step; DAQP: x to 1e-6 on the optimal steps)."""
    seq = sequences[scenario_name]
    P, q, A, b, lb, ub = (seq[k] for k in ("P", "q", "A", "b", "lb", "ub"))
    K, m, n = A.shape
    eps = load_scenario(scenario_name).controller.epsilon
    backends = {"reference": make_backend("reference", seq["dt"], eps), DAQP_NATIVE: DaqpNative()}
    times = {name: [] for name in backends}
    errors = {name: [] for name in backends}
    ref_ok = seq["status"] == "optimal"

    def one_round():
        bufs = {}
        for name, be in backends.items():
            bufs[name] = StepProblemBuffer(m, n)
            bufs[name].problem.P[:] = P[0]
            bufs[name].problem.q[:] = q[0]
            be.reset()
        for k in range(K):
            for name, be in backends.items():
                buf = bufs[name]
                buf.update(A[k], b[k], lb[k], ub[k])
                sol = be.solve(buf.problem)
                if k:
                    times[name].append(sol.solve_ns)
                errors[name].append(float(np.max(np.abs(sol.x - seq["x"][k]))))

    benchmark.pedantic(one_round, rounds=bench_cfg.replay_rounds, iterations=1, warmup_rounds=0)
    err_ref = np.array(errors["reference"])
    err_daqp = np.array(errors[DAQP_NATIVE]).reshape(-1, K)[:, ref_ok]
    assert int((err_ref > 1e-9).sum()) == 0, float(err_ref.max())
    assert int((err_daqp > 1e-6).sum()) == 0, float(err_daqp.max())
    r, d = np.array(times["reference"]), np.array(times[DAQP_NATIVE])
    stats = dict(ref_med_us=float(np.median(r)) / 1e3, daqp_med_us=float(np.median(d)) / 1e3,
                 ref_p99_us=float(np.percentile(r, 99)) / 1e3, daqp_p99_us=float(np.percentile(d, 99)) / 1e3)
    stats["med_ratio"] = stats["ref_med_us"] / stats["daqp_med_us"]
    stats["p99_ratio"] = stats["ref_p99_us"] / stats["daqp_p99_us"]
    benchmark.extra_info.update(stats)
    record_result("interleaved", scenario=scenario_name, ref_ns=r, daqp_ns=d)
