"""Issue 13's targets in the closed loop with the reference backend (kinematic plant): the
``rls`` law on ``circle`` and ``rhodonea`` over their full durations, with a noisy sensor, after
a ×4 stiffness jump, with the surface away from where the scenario believes it (offset
estimation), and a NaN reading skipping adaptation with every law. Each threshold is the
issue's target tightened to within ~3x of the value measured when the test was written (the
measured value in the comment)."""

from __future__ import annotations

import copy
import tomllib
from importlib import resources

import numpy as np
import pytest

import forceqp
from forceqp.bench import metrics
from forceqp.loop import Simulation
from forceqp.scenario import scenario_from_dict


def shipped(name: str) -> dict:
    text = resources.files("forceqp.scenario.shipped").joinpath(f"{name}.toml").read_text("utf-8")
    return copy.deepcopy(tomllib.loads(text))


def run(d: dict, law: str = "rls", solver: str = "reference"):
    d["controller"]["adaptation"] = law
    sc = scenario_from_dict(d, source="<test>")
    sim = Simulation(sc, solver)
    return sc, sim, sim.run()


def force_rmse(sc, trace) -> float:
    row = metrics.summarize(trace, metrics.scenario_info(sc), solver="reference", profile="default")
    return float(row["force_rmse_n"])


def time_until_within(trace, t_from: float, band: float = 1.0) -> float:
    """Time after t_from from which |F − F_d| < band for good (true force)."""
    t = trace["t"].to_numpy()
    e = np.abs((trace["force_true_n"] - trace["force_d_n"]).to_numpy())
    bad = np.nonzero((e >= band) & (t >= t_from))[0]
    return float(t[bad[-1]] + 1e-3 - t_from) if len(bad) else 0.0


@pytest.fixture(scope="module", params=["circle", "rhodonea"])
def rls_run(request):
    sc, sim, tr = run(shipped(request.param))
    return sc, sim, tr


def test_rls_force_rmse_after_settle(rls_run):
    sc, sim, tr = rls_run
    assert len(tr) == sc.steps and not tr.attrs["diverged"]
    # issue target 0.05 N (the chapter's law: 0.95 / 0.76 N); measured 2.6e-5 / 7.3e-5 N
    assert force_rmse(sc, tr) <= 2e-4


def test_rls_force_within_1n_soon_after_first_contact(rls_run):
    sc, sim, tr = rls_run
    f = tr["force_true_n"].to_numpy()
    t_contact = float(tr["t"].to_numpy()[np.argmax(f > 0)])
    # issue target: from 0.5 s after first contact on; measured 7 ms
    assert time_until_within(tr, t_contact) <= 0.02
    # the law identified the true contact: k_p = 5000 N/m (the initial estimate is 4500)
    assert tr["kp_hat"].iloc[-1] == pytest.approx(5000.0, rel=2e-4)  # measured 5e-5


@pytest.mark.parametrize("name", ["circle", "rhodonea"])
def test_rls_with_a_noisy_sensor(name):
    d = shipped(name)
    d["duration"] = 6.0
    d["faults"] = {"force_noise_std": 0.5, "seed": 7}
    sc, sim, tr = run(d)
    # issue target 0.25 N; measured 0.010 / 0.011 N (the reading's own noise is 0.5 N)
    assert force_rmse(sc, tr) <= 0.03


def test_rls_with_a_noisy_sensor_and_a_tighter_damping_prior():
    """Steady contact hardly excites ṡ, so with the default prior (rls_p0 = [1e9, 1e4]) and a
    0.5 N noise K̂d is poorly determined and wanders (down to its floor at times: measured);
    a tighter prior on the damping keeps it near its initial value."""
    d = shipped("circle")
    d["duration"] = 6.0
    d["faults"] = {"force_noise_std": 0.5, "seed": 7}
    d["controller"]["rls_p0"] = [1.0e9, 1.0e2]
    sc, sim, tr = run(d)
    assert force_rmse(sc, tr) <= 0.05
    kd = tr["kd_hat"].to_numpy()
    assert kd.min() > 10.0 and kd.max() < 25.0


def test_rls_after_a_stiffness_jump():
    d = shipped("circle")
    d["duration"] = 4.0
    d["faults"] = {"stiffness_jump_time": 2.0, "stiffness_jump_factor": 4.0}
    sc, sim, tr = run(d)
    # issue target 0.5 s; measured 3 ms (one covariance reset)
    assert time_until_within(tr, 2.0) <= 0.01
    assert sim.controller.force_law.resets >= 1
    assert tr["kp_hat"].iloc[-1] == pytest.approx(20000.0, rel=1e-3)
    after = tr["t"].to_numpy() >= 2.0
    lo = sc.controller.damping_range[0]
    assert tr["kd_hat"].to_numpy()[after].min() > 10 * lo  # measured 19.99 N·s/m, floor 0.5


def test_stiff_contact_identified_exactly_keeps_the_sampled_admittance_stable():
    """k = 47 300 N/m, c = 19 N·s/m (sweep sample 29): with K̂ = (k, c) exactly, (3.9) sampled
    at 1 ms has the gain dt·K̂p/K̂d ≈ 2.5 > 2 per step and diverges; the admittance damping
    floor dt·K̂p of the non-chapter laws keeps it stable."""
    d = shipped("circle")
    d["duration"] = 4.0
    d["surface"].update(stiffness=47300.0, damping=19.0)
    d["faults"] = {"force_noise_std": 0.45, "seed": 1}
    sc, sim, tr = run(d)
    assert force_rmse(sc, tr) <= 0.04  # measured 0.013 N (without the floor: 51 N)
    assert tr["kp_hat"].iloc[-1] == pytest.approx(47300.0, rel=0.01)
    ctl = sim.controller
    assert ctl.admittance_damping == max(ctl.kd_hat, sc.dt * ctl.kp_hat)


def test_the_chapter_law_divides_by_its_own_kd():
    sc = scenario_from_dict(shipped("circle"))
    from forceqp.loop import Controller

    ctl = Controller.from_scenario(sc)
    ctl.force_law.W[:] = [47300.0, 0.5]  # dt·K̂p = 47.3 > K̂d
    assert ctl.admittance_damping == 0.5


def offset_case(dz: float, estimate: bool, law: str = "rls"):
    """The surface dz lower (dz < 0: higher) than the scenario believes."""
    d = shipped("circle")
    d["duration"] = 6.0
    d["surface"]["point"] = [0.0, 0.0, 0.094 - dz]
    d["surface"]["point_estimate"] = [0.0, 0.0, 0.094]
    d["controller"]["estimate_surface_offset"] = estimate
    return run(d, law)


def test_surface_20mm_lower_than_believed():
    """The tool stops 4 mm under the believed plane, 16 mm above the true one: the contact
    search finds it, the believed plane moves there, rls + offset estimation settles."""
    sc, sim, tr = offset_case(0.02, True)
    # issue target 0.1 N; measured 2.6e-5 N
    assert force_rmse(sc, tr) <= 1e-4
    assert 2 in set(tr["contact_state"])
    # the belief (plane + δ̂) within 1 mm of the truth (measured 0.55 mm: K̂p and δ̂ are fitted
    # together at one operating point, so K̂p stays near its prior and δ̂ absorbs the rest)
    assert sim.controller.reference.offset + sim.controller.offset_hat == pytest.approx(0.074, abs=1e-3)


def test_surface_20mm_higher_than_believed_needs_offset_estimation():
    """In contact from the start, 20 mm deeper than believed: s_nom on the believed plane is
    20 mm off the true penetration. Offset estimation learns δ̂ ≈ +20 mm and regulates the
    force; without it the loop presses with ~100 N (the model F = K̂p s_nom cannot fit)."""
    sc, sim, tr = offset_case(-0.02, True)
    assert force_rmse(sc, tr) <= 1e-4              # measured 1.8e-5 N
    assert sim.controller.offset_hat == pytest.approx(0.02, abs=2e-3)  # measured 21.0 mm
    sc0, sim0, tr0 = offset_case(-0.02, False)
    assert force_rmse(sc0, tr0) > 10.0             # measured 93 N


def test_a_searched_for_contact_returns_with_offset_estimation_normalized():
    """The normalized law (no covariance reset to hide a stale kδ), the surface 20 mm higher
    than believed (δ̂ ≈ 20 mm learned in contact), then a 3 cm loss at t = 1 s: when the
    searched-for contact returns the believed plane moves there and kδ is zeroed (the old δ̂
    would be counted twice); the force is regulated again."""
    d = shipped("circle")
    d["duration"] = 3.0
    d["surface"]["point"] = [0.0, 0.0, 0.114]
    d["surface"]["point_estimate"] = [0.0, 0.0, 0.094]
    d["controller"]["estimate_surface_offset"] = True
    d["faults"] = {"contact_loss_time": 1.0, "contact_loss_distance": 0.03}
    sc, sim, tr = run(d, "normalized")
    t, cs = tr["t"].to_numpy(), tr["contact_state"].to_numpy()
    e = np.abs((tr["force_true_n"] - tr["force_d_n"]).to_numpy())
    assert 2 in set(cs) and cs[-1] == 1                  # searched (1.2-1.65 s), found again
    assert e[t >= 2.5].max() <= 0.5                       # measured 0.21 N (kδ kept: 20 N)
    # the believed plane at the surface's new height, 0.114 - 0.03 (measured 0.08435 m)
    assert sim.controller.reference.offset == pytest.approx(0.084, abs=1e-3)


def test_printed_eta_with_offset_estimation():
    """``eta = "printed"`` (the commanded rate (F_d − K̂p s)/K̂d, s = s_nom + δ̂ the penetration
    the contact state uses) with offset estimation, the surface 20 mm higher than believed:
    rls regulates the force (with s_nom − δ̂ in the rate: 20 N error)."""
    d = shipped("circle")
    d["duration"] = 3.0
    d["surface"]["point"] = [0.0, 0.0, 0.114]
    d["surface"]["point_estimate"] = [0.0, 0.0, 0.094]
    d["controller"]["estimate_surface_offset"] = True
    d["controller"]["eta"] = "printed"
    sc, sim, tr = run(d, "rls")
    t = tr["t"].to_numpy()
    e = np.abs((tr["force_true_n"] - tr["force_d_n"]).to_numpy())
    assert e[t >= 2.5].max() <= 1e-3                      # measured 3.1e-5 N
    assert sim.controller.offset_hat == pytest.approx(0.02, abs=2e-3)  # measured 20.9 mm


@pytest.mark.parametrize("law", ["chapter", "normalized", "rls"])
def test_a_nan_reading_skips_adaptation_with_every_law(law):
    d = shipped("circle")
    d["duration"] = 1.0
    d["faults"] = {"dropout_start": 0.3, "dropout_duration": 0.2}
    sc, sim, tr = run(d, law)
    t = tr["t"].to_numpy()
    window = (t >= 0.3) & (t < 0.5)
    np.testing.assert_array_equal(tr["adapt_skipped"].to_numpy(), window.astype(int))
    k0 = int(np.argmax(window))
    k1 = int(len(t) - np.argmax(window[::-1]) - 1)
    for c in ("kp_hat", "kd_hat", "a_hat_1", "a_hat_2", "a_hat_3", "a_hat_4"):
        v = tr[c].to_numpy()
        assert np.all(v[k0:k1 + 1] == v[k0 - 1]), c
        assert np.isfinite(v).all()
    assert set(tr["contact_state"][window]) == {1}  # no information: the state is kept
    assert tr["adapt_skipped"].to_numpy()[k1 + 1:].sum() == 0


@pytest.mark.parametrize("law", ["normalized", "rls"])
def test_other_laws_run_with_the_network(law):
    d = shipped("circle")
    d["duration"] = 2.0
    sc, sim, tr = run(d, law, solver="rnn")
    assert len(tr) == sc.steps and not tr.attrs["diverged"]
    ct = sc.controller
    assert tr["kd_hat"].min() >= ct.damping_range[0] and tr["kp_hat"].min() >= ct.stiffness_range[0]
    if law == "rls":
        assert abs(tr["force_true_n"].iloc[-1] - 20.0) < 0.05  # measured 1e-4 N at 20 s


def test_the_chapters_law_is_the_default_and_unchanged_in_forceqp_simulate():
    tr = forceqp.simulate("circle", duration=0.3)
    d = shipped("circle")
    d["duration"] = 0.3
    _, _, tr2 = run(d, "chapter")
    cols = [c for c in tr.columns if c not in ("solve_us", "step_us", "period_us")]
    assert tr[cols].equals(tr2[cols])
