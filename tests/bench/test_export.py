"""forceqp.bench.export: the recorded per-step problems (3.10) as an .npz file, and its round trip."""

from __future__ import annotations

import numpy as np
import pytest
import qpsolvers

from forceqp.cli import main
from forceqp.bench.export import ARRAYS, export_problems, load_problems, record_problems
from forceqp.solvers.base import Status

DUR = 0.8  # s of circle: the approach (infeasible steps), first contact, tracking


@pytest.fixture(scope="module")
def circle_file(tmp_path_factory):
    out = tmp_path_factory.mktemp("export") / "circle.npz"
    path = export_problems("circle", duration=DUR, out=out)
    assert path == out
    return out


def test_format(circle_file):
    with np.load(circle_file) as d:  # no pickle needed
        for k in ARRAYS + ("scenario", "solver", "task", "dt", "format_version"):
            assert k in d.files, k
        K = d["P"].shape[0]
        assert K == round(DUR / 0.001)
        assert d["P"].shape == (K, 7, 7) and d["q"].shape == (K, 7)
        assert d["A"].shape == (K, 6, 7) and d["b"].shape == (K, 6)
        assert d["lb"].shape == d["ub"].shape == d["x"].shape == (K, 7)
        assert d["status"].shape == d["fallback"].shape == d["t"].shape == (K,)
        assert str(d["scenario"]) == "circle" and str(d["solver"]) == "reference"
        assert str(d["task"]) == "pose" and float(d["dt"]) == 0.001 and int(d["format_version"]) == 1
        assert "omega_loop" not in d.files
        # P = 2I and q = 0 on every step (3.10); the box is finite
        assert np.array_equal(d["P"], np.broadcast_to(2.0 * np.eye(7), (K, 7, 7)))
        assert not d["q"].any()
        assert np.isfinite(d["lb"]).all() and np.isfinite(d["ub"]).all()
        assert set(np.unique(d["status"])) <= {s.value for s in Status}
        np.testing.assert_allclose(d["t"], np.arange(K) * 0.001)
        # arrays were copied per step, not aliased to the loop's reused problem
        assert not np.array_equal(d["A"][0], d["A"][-1])
        assert not np.array_equal(d["b"][1], d["b"][-1])


def test_solutions_and_status(circle_file):
    with np.load(circle_file) as d:
        A, b, lb, ub, x, st, fb = (d[k] for k in ("A", "b", "lb", "ub", "x", "status", "fallback"))
    opt = st == "optimal"
    assert opt.sum() > 0.5 * len(st)
    assert (~opt).sum() > 0  # the approach has infeasible steps (the test needs both kinds)
    assert np.array_equal(fb == 1, ~opt)
    res = np.abs(np.einsum("kij,kj->ki", A, x) - b).max(axis=1)
    assert res[opt].max() <= 1e-9
    # the compromise misses the equality but stays in the box
    assert res[~opt].min() > 1e-9
    assert (x >= lb - 1e-12).all() and (x <= ub + 1e-12).all()


def test_round_trip_daqp(circle_file):
    """Rebuild qpsolvers Problems from the file and solve a few with DAQP: same x."""
    with np.load(circle_file) as d:
        x, st = d["x"], d["status"]
        problems = load_problems(d)
        P, q, A, b, lb, ub = (d[k] for k in ("P", "q", "A", "b", "lb", "ub"))
    assert len(problems) == len(x)
    opt = np.flatnonzero(st == "optimal")
    picks = opt[np.linspace(0, len(opt) - 1, 12).astype(int)]
    for k in picks:
        sol = qpsolvers.solve_problem(problems[k], solver="daqp")
        assert sol.found
        np.testing.assert_allclose(sol.x, x[k], atol=1e-8)
        # by hand, as the docstring says
        pr = qpsolvers.Problem(P[k], q[k], None, None, A[k], b[k], lb[k], ub[k])
        np.testing.assert_allclose(qpsolvers.solve_problem(pr, solver="daqp").x, x[k], atol=1e-8)
    # DAQP does not find an exact solution on a step the reference calls infeasible
    k = int(np.flatnonzero(st != "optimal")[0])
    sol = qpsolvers.solve_problem(problems[k], solver="daqp")
    if sol.found:
        assert np.abs(A[k] @ sol.x - b[k]).max() > 1e-6 or (sol.x < lb[k] - 1e-6).any() or (sol.x > ub[k] + 1e-6).any()


def test_loaded_problems_are_independent(circle_file):
    problems = load_problems(circle_file)
    problems[0].A[:] = 0.0
    assert np.abs(problems[1].A).max() > 0


def test_deterministic(circle_file, tmp_path):
    again = export_problems("circle", duration=DUR, out=tmp_path / "again.npz")
    with np.load(circle_file) as a, np.load(again) as b:
        for k in ARRAYS:
            assert np.array_equal(a[k], b[k]), k


def test_other_solver_in_loop():
    """With pjmi driving, x is still the reference solution of each recorded problem."""
    d = record_problems("fixed-point-pjmi-neg", duration=0.8, solver="pjmi")
    assert str(d["solver"]) == "pjmi" and str(d["task"]) == "position"
    assert d["A"].shape[1:] == (3, 7)
    assert d["omega_loop"].shape == d["x"].shape
    opt = d["status"] == "optimal"
    assert opt.any()
    res = np.abs(np.einsum("kij,kj->ki", d["A"], d["x"]) - d["b"]).max(axis=1)
    assert res[opt].max() <= 1e-9
    assert (d["x"] >= d["lb"] - 1e-12).all() and (d["x"] <= d["ub"] + 1e-12).all()
    # pjmi ignores the box, the reference does not: they differ somewhere
    assert np.abs(d["omega_loop"] - d["x"]).max() > 1e-6


def test_cli(tmp_path, capsys):
    out = tmp_path / "sub" / "c.npz"
    assert main(["export", "circle", "--duration", "0.05", "--out", str(out)]) == 0
    assert "50 steps" in capsys.readouterr().out
    with np.load(out) as d:
        assert d["P"].shape[0] == 50
    assert [p.name for p in out.parent.iterdir()] == ["c.npz"]  # no temporary left behind


@pytest.mark.parametrize("argv, needle", [
    (["export", "no-such-scenario", "--duration", "0.05"], "no-such-scenario"),
    (["export", "circle", "--duration", "0.05", "--solver", "nope"], "nope"),
    (["export", "circle", "--duration", "-1"], "duration"),
    (["export", "circle", "--duration", "0.05", "--profile", "tight"], "tight"),
])
def test_cli_errors(tmp_path, capsys, argv, needle):
    out = tmp_path / "e.npz"
    assert main(argv + ["--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and len(err.splitlines()) == 1
    assert not out.exists()


def test_cli_unwritable(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["export", "circle", "--duration", "0.05", "--out", str(blocker / "c.npz")]) == 2
    err = capsys.readouterr().err
    assert "cannot" in err and str(blocker) in err and err.count("\n") == 1


@pytest.mark.parametrize("solver", ["reference", "osqp"])
def test_six_joint_arm_exports_square_problems(solver):
    """Issue #11: the ur5e's problems are 6 × 6 (n = 6 joints, m = 6 rows), solved (DAQP,
    independently of the reference) to the recorded x where the reference found the optimum."""
    d = record_problems("ur5e-circle", duration=0.3, solver=solver)
    K = d["P"].shape[0]
    assert K == 300
    assert d["P"].shape == (K, 6, 6) and d["A"].shape == (K, 6, 6) and d["x"].shape == (K, 6)
    assert d["lb"].shape == d["ub"].shape == (K, 6)
    if solver != "reference":
        assert d["omega_loop"].shape == (K, 6)
    opt = np.nonzero(d["status"] == "optimal")[0]
    assert opt.size > 0.5 * K
    for k in opt[:: max(1, opt.size // 20)]:
        xs = qpsolvers.solve_qp(d["P"][k], d["q"][k], None, None, d["A"][k], d["b"][k], d["lb"][k],
                                d["ub"][k], solver="daqp")
        np.testing.assert_allclose(d["x"][k], xs, atol=1e-8)
