"""The ranking up front (forceqp.bench.ranking) on rows written by hand: families, order, and
reasons that name the deciding key with both numbers."""

from __future__ import annotations

from forceqp.bench.ranking import family, ranking_lines, standings


def row(solver, *, robot="iiwa-dh", plant="kinematic", force=0.1, pos=1e-4, err=1e-12, solve=5.0,
        p99=20.0, fallbacks=3, objective=None):
    r = {"scenario": "s", "solver": solver, "robot": robot, "plant": plant, "force_rmse_n": force,
         "pos_rmse_m": pos, "max_angle_violation_rad": 0.0, "max_velocity_violation_rad_s": 0.0,
         "sol_err_median": err, "solve_us_median": solve, "solve_us_p99": p99, "fallback_steps": fallbacks}
    if objective is not None:
        r["objective"] = objective
    return r


def test_families_follow_the_rules():
    assert family(row("a")) == "chapter"
    assert family(row("a", robot="panda")) == "robots"
    assert family(row("a", robot="panda", plant="mujoco")) == "physics"
    assert family(row("a", objective="kinetic")) == "objectives"
    assert family(row("a", objective="velocity")) == "chapter"


def test_order_is_criteria_then_accuracy_then_speed():
    rows = [row("slow", solve=50.0), row("fast", solve=5.0), row("sloppy", err=1e-3, solve=1.0),
            row("failing", force=3.0, solve=0.5),
            row("fast", solve=6.0, fallbacks=2)]
    ranked = standings(rows)["chapter"]
    assert [s.solver for s in ranked] == ["fast", "slow", "sloppy", "failing"]
    fast = ranked[0]
    assert (fast.cells, fast.within, fast.fallbacks, fast.solve_us_median) == (2, 2, 5, 5.5)
    text = "\n".join(ranking_lines(rows))
    assert "faster (solve median 5.5 µs against 50 µs)" in text
    assert "more accurate (median ‖ω − ω*‖∞ 1e-12 against 0.001 rad/s)" in text
    assert "more cells within the criteria (1/1) than `failing` (0/1)" in text
    assert text.index("`fast`") < text.index("`slow`") < text.index("`sloppy`") < text.index("`failing`")
