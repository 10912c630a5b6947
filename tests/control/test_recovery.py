"""Recovery from a lost contact (issue 13): the contact state machine on synthetic readings,
and in the closed loop: the surface moves 3 or 5 cm away, the controller searches along −n at
the search speed, finds the surface, moves its believed plane there and regulates again."""

from __future__ import annotations

import copy
import math
import tomllib
from importlib import resources

import numpy as np
import pytest

from forceqp.loop import Simulation
from forceqp.control.recovery import APPROACH, CONTACT, SEARCH, ContactRecovery
from forceqp.scenario import scenario_from_dict

DT = 1e-3


def test_state_codes_are_the_issues():
    assert (APPROACH, CONTACT, SEARCH) == (0, 1, 2)


def test_state_machine_on_synthetic_readings():
    rec = ContactRecovery(timeout_s=0.2, search_speed=0.05)
    fd = 20.0
    assert rec.threshold(fd) == 5.0 and rec.threshold(0.0) == 0.5
    # above the believed surface with no force: approaching for as long as it takes
    for _ in range(1000):
        assert rec.update(0.0, fd, -0.01, DT) is False
    assert rec.state == APPROACH and rec.search_rate == 0.0
    # approach → contact is a first contact, not a return after a search: update says False
    assert rec.update(20.0, fd, 0.004, DT) is False
    assert rec.state == CONTACT and rec.search_rate == 0.0
    # below the threshold for 0.2 s: still contact; one step longer: search
    for _ in range(200):
        assert rec.update(1.0, fd, 0.004, DT) is False
    assert rec.state == CONTACT
    assert rec.update(1.0, fd, 0.004, DT) is False
    assert rec.state == SEARCH and rec.search_rate == 0.05
    # NaN readings change nothing
    for _ in range(500):
        assert rec.update(math.nan, fd, 0.004, DT) is False
    assert rec.state == SEARCH
    # the contact returns: reported once
    assert rec.update(6.0, fd, 0.05, DT) is True
    assert rec.state == CONTACT and rec.update(6.0, fd, 0.05, DT) is False


def test_a_short_dip_or_a_dropout_does_not_start_a_search():
    rec = ContactRecovery(timeout_s=0.2, search_speed=0.05)
    rec.update(20.0, 20.0, 0.004, DT)
    for k in range(1000):  # 150 ms dips, separated by good readings
        rec.update(0.0 if k % 200 < 150 else 20.0, 20.0, 0.004, DT)
        assert rec.state == CONTACT
    for _ in range(1000):  # a 1 s dropout
        rec.update(math.nan, 20.0, 0.004, DT)
    assert rec.state == CONTACT


def test_penetrating_the_believed_surface_without_force_starts_a_search():
    """The surface is lower than believed: the tool settles under the believed plane with no
    force; after the timeout the controller searches."""
    rec = ContactRecovery(timeout_s=0.2, search_speed=0.05)
    for _ in range(2):  # a fresh machine and a reset one start with no time spent low
        for _ in range(200):
            assert rec.update(0.0, 20.0, 0.004, DT) is False
        assert rec.state == APPROACH and rec.low_s == pytest.approx(0.2)
        assert rec.update(0.0, 20.0, 0.004, DT) is False
        assert rec.state == SEARCH and rec.low_s == 0.0
        rec.reset()
        assert (rec.state, rec.low_s) == (APPROACH, 0.0)


def test_the_threshold_and_the_surface_are_strict():
    """A reading *above* F_c is a contact (F_c itself is not); the tool *below* the believed
    plane (s > 0; s = 0 is not) runs the timer; infinite readings carry no information."""
    rec = ContactRecovery(timeout_s=0.2, search_speed=0.05)
    for _ in range(1000):
        assert rec.update(5.0, 20.0, 0.0, DT) is False  # F = F_c on the believed plane
    assert (rec.state, rec.low_s) == (APPROACH, 0.0)
    for bad in (math.inf, -math.inf):
        for _ in range(300):
            rec.update(bad, 20.0, 0.004, DT)
        assert (rec.state, rec.low_s) == (APPROACH, 0.0)
    rec.update(20.0, 20.0, 0.004, DT)
    for _ in range(300):
        rec.update(math.inf, 20.0, 0.004, DT)
        rec.update(-math.inf, 20.0, 0.004, DT)
    assert (rec.state, rec.low_s) == (CONTACT, 0.0)


def test_coming_back_above_the_believed_surface_restarts_the_timer():
    """Approaching, the tool dips 150 ms under the believed plane without force, comes back
    above it, dips again for 150 ms: no search (each dip is shorter than the timeout)."""
    rec = ContactRecovery(timeout_s=0.2, search_speed=0.05)
    for _ in range(3):
        for _ in range(150):
            rec.update(0.0, 20.0, 0.004, DT)
        assert rec.state == APPROACH and rec.low_s == pytest.approx(0.15)
        assert rec.update(0.0, 20.0, -0.001, DT) is False
        assert (rec.state, rec.low_s) == (APPROACH, 0.0)


def circle(duration: float, **faults) -> dict:
    text = resources.files("forceqp.scenario.shipped").joinpath("circle.toml").read_text("utf-8")
    d = copy.deepcopy(tomllib.loads(text))
    d["duration"] = duration
    d["faults"] = faults
    return d


@pytest.fixture(scope="module", params=[("rls", 0.05), ("rls", 0.03), ("chapter", 0.05)],
                ids=lambda p: f"{p[0]}-{int(p[1] * 100)}cm")
def lost(request):
    law, dist = request.param
    d = circle(5.0, contact_loss_time=1.0, contact_loss_distance=dist)
    d["controller"]["adaptation"] = law
    if law == "chapter":
        d["controller"]["contact_recovery"] = True  # on by default for the other laws only
    sc = scenario_from_dict(d, source="<test>")
    sim = Simulation(sc, "reference")
    return law, dist, sc, sim, sim.run()


def test_the_contact_returns_and_the_force_settles(lost):
    law, dist, sc, sim, tr = lost
    t = tr["t"].to_numpy()
    f = tr["force_true_n"].to_numpy()
    e = np.abs(f - tr["force_d_n"].to_numpy())
    k_ret = np.nonzero((t >= 1.0) & (f > 0))[0][0]
    t_ret = t[k_ret]
    # issue: contact returns within 2 s (measured 1.12 s at 5 cm, 0.72 s at 3 cm: the 0.2 s
    # timeout plus the distance less the 4 mm penetration at the search speed)
    expected = 0.2 + (dist - 0.004) / 0.05
    assert t_ret - 1.0 == pytest.approx(expected, abs=0.05)
    assert t_ret - 1.0 <= 2.0
    # issue: |F − F_d| < 1 N within 1 s after the return (measured 20 ms)
    bad = np.nonzero((e >= 1.0) & (t >= t_ret))[0]
    assert len(bad) == 0 or t[bad[-1]] - t_ret <= 0.05
    # the believed plane moved to the new surface (to within the force-implied penetration)
    assert sim.controller.reference.offset == pytest.approx(0.094 - dist, abs=5e-4)


def test_contact_state_column_and_the_search_motion(lost):
    law, dist, sc, sim, tr = lost
    cs = tr["contact_state"].to_numpy()
    assert tr["contact_state"].dtype == np.int64
    t = tr["t"].to_numpy()
    search = cs == SEARCH
    # approach → contact → search (after the timeout) → contact, in this order
    changes = [int(cs[0])] + [int(c) for i, c in enumerate(cs[1:], 1) if c != cs[i - 1]]
    assert changes == [APPROACH, CONTACT, SEARCH, CONTACT]
    assert t[search][0] == pytest.approx(1.0 + 0.2, abs=2e-3)
    # while searching the tool moves along −n (down, n = +z) at the search speed
    z = tr["z"].to_numpy()
    vz = np.diff(z) / DT
    idx = np.nonzero(search[:-1] & search[1:])[0][20:]  # after the turn-around
    np.testing.assert_allclose(vz[idx], -0.05, atol=1e-3)
    # no adaptation of Ŵ from the loss until the contact returns (no force information)
    lost_k = np.nonzero(t >= 1.0)[0][0]
    back = np.nonzero(search)[0][-1]
    for c in ("kp_hat", "kd_hat"):
        v = tr[c].to_numpy()[lost_k:back + 1]
        assert np.all(v == v[0]), c


def test_without_recovery_the_moved_surface_is_never_found():
    """contact_timeout longer than the run switches recovery off: the chapter's behaviour."""
    d = circle(3.0, contact_loss_time=1.0, contact_loss_distance=0.05)
    d["controller"]["contact_timeout"] = 100.0
    sim = Simulation(scenario_from_dict(d, source="<test>"), "reference")
    tr = sim.run()
    t, f = tr["t"].to_numpy(), tr["force_true_n"].to_numpy()
    assert np.all(f[t >= 1.0] == 0.0) and SEARCH not in set(tr["contact_state"])


def test_contact_timeout_is_used_by_a_law_that_recovers():
    """rls (recovery on) with ``contact_timeout = 0.5``: the search starts 0.5 s after the
    loss at t = 1 s, not after the default 0.2 s."""
    d = circle(1.6, contact_loss_time=1.0, contact_loss_distance=0.03)
    d["controller"]["adaptation"] = "rls"
    d["controller"]["contact_timeout"] = 0.5
    sim = Simulation(scenario_from_dict(d, source="<test>"), "reference")
    assert sim.controller.recovery.timeout_s == 0.5
    tr = sim.run()
    t, cs = tr["t"].to_numpy(), tr["contact_state"].to_numpy()
    assert np.all(cs[(t >= 1.0) & (t < 1.5 - 2e-3)] == CONTACT)
    assert t[cs == SEARCH][0] == pytest.approx(1.5, abs=2e-3)  # measured 1.500 s


def test_recovery_defaults_by_law():
    """Off for the chapter's law unless asked for (its loop has none), on for the others."""
    base = circle(1.0)
    for law, given, expected in (("chapter", None, False), ("rls", None, True),
                                 ("normalized", None, True), ("chapter", True, True),
                                 ("rls", False, False)):
        d = copy.deepcopy(base)
        d["controller"]["adaptation"] = law
        if given is not None:
            d["controller"]["contact_recovery"] = given
        sc = scenario_from_dict(d, source="<test>")
        ctl = Simulation(sc, "reference").controller
        assert ctl.recovers_contact is expected, (law, given)
        assert (ctl.recovery.timeout_s == 0.2) is expected
