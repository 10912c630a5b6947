"""The chapter's claims as data: verdicts follow the numbers, on synthetic bench evidence.

Each claim is judged on two synthetic matrices written by hand from the chapter's statements
(§3.4): one where the chapter holds, one where it must not hold. A judge that always answers
"supported" (or always "not supported") fails here.
"""

from __future__ import annotations

import pytest

from forceqp.bench import claims
from forceqp.bench.report import claim_lines

SCENARIOS = ("fixed-point-pjmi", "fixed-points", "circle")
LABELS = ("rnn", "pjmi", "reference")


def _estimates(kp_range: float, a_range: float) -> dict:
    est = {"kp_hat": {"initial": 4500.0, "final": 5000.0, "tail_range": kp_range},
           "kd_hat": {"initial": 15.0, "final": 20.0, "tail_range": 0.01}}
    for i in range(1, 5):
        est[f"a_hat_{i}"] = {"initial": 0.4, "final": 0.4, "tail_range": a_range}
    return est


def matrix(good: bool) -> tuple[list[dict], dict]:
    """Summary rows and cell records; ``good``: every claim of the chapter holds."""
    rows, cells = [], {}
    for sc in SCENARIOS:
        for lab in LABELS:
            row = {"scenario": sc, "solver": lab, "profile": "default", "pos_rmse_m": 1e-6,
                   "settle_time_s": 0.5, "peak_qdot_norm": 3.0, "violation_steps": 0,
                   "max_angle_violation_rad": 0.0, "max_velocity_violation_rad_s": 0.0,
                   "lengths_err_final_m": 1e-3}
            stats = {"peak_qdot_t": 0.1, "angle_excursions": [], "segment_settle_s": [0.45, 0.5],
                     "ori_settle_0.01rad_s": 0.3, "pos_settle_1mm_s": 0.6,
                     "estimates": _estimates(kp_range=1.0, a_range=1e-5)}
            if lab == "pjmi" and sc == "fixed-point-pjmi":
                row.update(peak_qdot_norm=22.0, violation_steps=500, max_angle_violation_rad=0.3,
                           max_velocity_violation_rad_s=20.0, settle_time_s=0.3)
                stats["angle_excursions"] = [{"joint": 6, "side": "upper", "max_excess": 0.3,
                                              "first_t": 0.25, "last_t": 0.9}]
            if not good:
                row["settle_time_s"] = 3.0
                if lab == "pjmi" and sc == "fixed-point-pjmi":
                    row.update(peak_qdot_norm=95.0, settle_time_s=float("nan"))
                    stats["angle_excursions"] = []
                if lab == "rnn":
                    row.update(max_velocity_violation_rad_s=0.2, violation_steps=40)
                stats["segment_settle_s"] = [2.5, 3.0]
                stats["ori_settle_0.01rad_s"] = 2.0
                stats["estimates"] = _estimates(kp_range=400.0, a_range=0.05)
            rows.append(row)
            cells[(sc, lab)] = {"label": lab, "solver": lab, "is_qp_solver": lab == "reference",
                                "scenario_info": {"name": sc, "stiffness": 5000.0, "damping": 20.0},
                                "stats": stats}
    return rows, cells


def verdicts(good: bool) -> dict[str, str]:
    rows, cells = matrix(good)
    return {c.says: f.verdict for c, f in claims.evaluate(rows, cells)}


def test_every_claim_is_supported_where_the_chapter_holds():
    v = verdicts(good=True)
    assert len(v) == len(claims.CLAIMS) == 7
    assert set(v.values()) == {claims.SUPPORTED}, v


def test_every_claim_is_not_supported_where_the_numbers_contradict_it():
    v = verdicts(good=False)
    assert set(v.values()) == {claims.NOT_SUPPORTED}, v


@pytest.mark.parametrize("peak, verdict", [(9.9, "not supported"), (10.0, "supported"), (40.0, "supported"),
                                           (40.1, "not supported")])
def test_the_peak_threshold_is_the_claims_own(peak, verdict):
    rows, cells = matrix(good=True)
    next(r for r in rows if r["scenario"] == "fixed-point-pjmi" and r["solver"] == "pjmi")["peak_qdot_norm"] = peak
    claim = next(c for c in claims.CLAIMS if "peak" in c.says)
    assert claim.threshold == {"low": 10.0, "high": 40.0}
    assert claim.evaluate(claims.Evidence(rows, cells)).verdict == verdict


def test_partly_supported_and_not_run():
    rows, cells = matrix(good=True)
    # θ2 instead of θ6: PJMI breaks a limit, not the one the chapter names
    cells[("fixed-point-pjmi", "pjmi")]["stats"]["angle_excursions"] = [
        {"joint": 2, "side": "lower", "max_excess": 0.1, "first_t": 0.3, "last_t": 0.8}]
    # one backend of three settles too slowly in fixed-points
    cells[("fixed-points", "rnn")]["stats"]["segment_settle_s"] = [0.4, 2.0]
    v = {c.says: f.verdict for c, f in claims.evaluate(rows, cells)}
    assert v["θ6 exceeds its upper bound during 0.2–1 s with PJMI"] == claims.PARTLY
    assert v["Settling takes ≈ 0.5 s in fixed-points"] == claims.PARTLY
    only_circle = {k: m for k, m in cells.items() if k[0] == "circle"}
    v = {c.says: f.verdict for c, f in claims.evaluate([r for r in rows if r["scenario"] == "circle"], only_circle)}
    assert v["PJMI's peak joint speed ‖θ̇‖ is ≈ 20 rad/s"] == claims.NOT_RUN
    assert v["Settling takes ≈ 0.5 s in fixed-points"] == claims.NOT_RUN


def test_the_report_renders_verdict_numbers_and_measurement():
    rows, cells = matrix(good=False)
    lines = claim_lines(rows, cells)
    assert len(lines) == len(claims.CLAIMS)
    peak = next(x for x in lines if "peak joint speed" in x)
    assert "— not supported: peak 95 rad/s" in peak and "within [10, 40] rad/s" in peak
    bounds = next(x for x in lines if "keep every bound" in x)
    assert "`rnn` on `circle`: angle 0 rad, velocity 0.2 rad/s over 40 steps" in bounds
    assert "≤ 1e-06" in bounds


def test_robot_scenarios_beside_the_chapters_do_not_change_its_verdicts():
    """Issue #11: the default bench runs robot scenarios beside the chapter's; the chapter's
    claims are judged on the chapter's arm (``robot`` = iiwa-dh) only."""
    rows, cells = matrix(good=True)
    for lab in LABELS:  # a panda run that breaks bounds and never settles its estimates
        rows.append({"scenario": "panda-circle", "robot": "panda", "solver": lab, "profile": "default",
                     "pos_rmse_m": 1e-3, "settle_time_s": 9.0, "peak_qdot_norm": 3.0, "violation_steps": 99,
                     "max_angle_violation_rad": 0.5, "max_velocity_violation_rad_s": 0.5,
                     "lengths_err_final_m": 0.1})
        cells[("panda-circle", lab)] = {
            "label": lab, "solver": lab, "is_qp_solver": lab == "reference",
            "scenario_info": {"name": "panda-circle", "robot": "panda", "stiffness": 5000.0, "damping": 20.0},
            "stats": {"estimates": _estimates(kp_range=400.0, a_range=0.05)}}
    v = {c.says: f.verdict for c, f in claims.evaluate(rows, cells)}
    assert set(v.values()) == {claims.SUPPORTED}, v
    # the same runs on the chapter's arm count
    ev = claims.chapter_evidence(rows, {**cells, ("panda-circle", "rnn"): dict(
        cells[("panda-circle", "rnn")], scenario_info={"name": "panda-circle", "stiffness": 5000.0,
                                                       "damping": 20.0})})
    assert ("panda-circle", "rnn") in ev.cells and ("panda-circle", "pjmi") not in ev.cells


def _physics(rows, cells, good: bool):
    """MuJoCo copies of the circle cells (``circle-mujoco``); ``good``: they settle in 1 s."""
    out_rows, out_cells = list(rows), dict(cells)
    for lab in LABELS:
        r = dict(next(r for r in rows if r["scenario"] == "circle" and r["solver"] == lab))
        r.update(scenario="circle-mujoco", plant="mujoco", settle_time_s=0.5 if good else 4.0)
        out_rows.append(r)
        m = cells[("circle", lab)]
        out_cells[("circle-mujoco", lab)] = dict(m, scenario_info=dict(m["scenario_info"], name="circle-mujoco",
                                                                        plant="mujoco"))
    return out_rows, out_cells


def test_under_physics_is_recomputed_on_the_mujoco_runs_only():
    from forceqp.bench.report import claim_table

    rows, cells = matrix(good=True)
    circle = "On the circle, position and orientation errors converge within 1 s"
    # no physics run: every claim "not run" under physics
    assert {f.verdict for _, f in claims.evaluate_physics(rows, cells)} == {claims.NOT_RUN}
    for good, want in ((True, claims.SUPPORTED), (False, claims.NOT_SUPPORTED)):
        prow, pcells = _physics(rows, cells, good)
        phys = {c.says: f.verdict for c, f in claims.evaluate_physics(prow, pcells)}
        assert phys[circle] == want                      # circle-mujoco judged as circle
        assert phys["Settling takes ≈ 0.5 s in fixed-points"] == claims.NOT_RUN
        # the kinematic verdicts ignore the physics runs
        assert {f.verdict for _, f in claims.evaluate(prow, pcells)} == {claims.SUPPORTED}
    table = claim_table(*_physics(rows, cells, False))
    assert table.splitlines()[0] == "| claim | where | verdict | under physics |"
    assert f"| {circle} | §3.4.3 (2) | supported | not supported |" in table


def test_a_diverged_run_does_not_count_as_settled_estimates():
    """A run that stopped early (the physics diverged) has a flat, short tail: not "converged"."""
    rows, cells = matrix(good=True)
    says = "The estimates K̂p, K̂d, â converge"
    assert {c.says: f.verdict for c, f in claims.evaluate(rows, cells)}[says] == claims.SUPPORTED
    cells[("circle", "pjmi")]["diverged"] = True
    finding = {c.says: f for c, f in claims.evaluate(rows, cells)}[says]
    assert finding.verdict == claims.PARTLY
    assert "`pjmi` on `circle`" in finding.numbers and "diverged" in finding.numbers


def test_other_laws_are_not_the_chapters_claims():
    rows, cells = matrix(good=True)
    bad_rows, bad_cells = matrix(good=False)
    for r in bad_rows:
        r["adaptation"] = "rls"
    rows += [dict(r, solver=r["solver"]) for r in bad_rows]
    cells.update({(s, lab + "+rls"): dict(m, scenario_info=dict(m["scenario_info"], adaptation="rls"))
                  for (s, lab), m in bad_cells.items()})
    assert {f.verdict for _, f in claims.evaluate(rows, cells)} == {claims.SUPPORTED}


def test_the_laws_section_is_computed_from_rows_and_records():
    from forceqp.bench.report import law_lines

    rows, cells = [], {}
    for law, kp, rmse, t1 in (("chapter", 4600.0, 0.9, float("nan")), ("rls", 5001.0, 0.01, 0.04)):
        for solver in ("reference", "rnn", "osqp"):
            lab = solver if law == "chapter" else f"{solver}+{law}"
            rows.append({"scenario": "circle", "solver": solver, "profile": "default", "adaptation": law,
                         "force_rmse_n": rmse, "kp_hat_final": kp})
            cells[("circle", lab)] = {"label": lab, "solver": solver, "profile": "default",
                                      "scenario_info": {"name": "circle", "stiffness": 5000.0, "adaptation": law},
                                      "stats": {"force_within_1N_after_contact_s": t1}}
    text = "\n".join(law_lines(rows, cells))
    assert "| circle | chapter | reference | 0.9 | nan | -400 | 0.08 |" in text
    assert "| circle | rls | rnn | 0.01 | 0.04 | 1 | 0.0002 |" in text
    assert "osqp" not in text.split("Not run")[0]                    # reference and rnn only
    assert "(2 of 6 combinations): `normalized` × `reference` on every scenario; `normalized` × `rnn` on every scenario" in text
