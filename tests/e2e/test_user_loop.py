"""The controller in a user's own loop (README, "The controller in your loop"): the README's
example, run as written, gives the trace of forceqp.simulate on the same scenario."""

import dataclasses
import re
from pathlib import Path

import numpy as np
import pytest

import forceqp

README = Path(__file__).resolve().parents[2] / "README.md"


def readme_example() -> str:
    text = README.read_text(encoding="utf-8")
    m = re.search(r"<!-- user-loop -->\s*```python\n(.*?)```", text, re.S)
    assert m, "README has no user-loop example"
    return m.group(1)


def test_readme_user_loop_matches_simulate():
    ns: dict = {}
    exec(compile(readme_example(), "README user-loop", "exec"), ns)  # noqa: S102 - our own README
    thetas, omegas = np.array(ns["thetas"]), np.array(ns["omegas"])
    sc = ns["scenario"]
    ref = forceqp.simulate(sc, solver="reference")
    th = [f"theta_{i}" for i in range(1, 8)]
    w = [f"dtheta_{i}" for i in range(1, 8)]
    assert thetas.shape == (sc.steps, 7)
    np.testing.assert_allclose(thetas, ref[th].to_numpy(), rtol=0, atol=1e-9)
    np.testing.assert_allclose(omegas, ref[w].to_numpy(), rtol=0, atol=1e-9)
    assert ref["force_true_n"].max() > 10.0  # the run made contact


def test_user_loop_input_is_checked():
    sc = forceqp.load_scenario("circle")
    ctl = forceqp.Controller.from_scenario(sc, solver="reference")
    ctl.reset(sc.robot.theta0)
    with pytest.raises(ValueError, match="7 entries"):
        ctl.step(np.zeros(6), np.zeros(7), 0.0)
    with pytest.raises(ValueError, match="finite"):
        ctl.step(np.full(7, np.nan), np.zeros(7), 0.0)
    # a NaN force reading is a recorded skip of the adaptation, not an error
    omega = ctl.step(sc.robot.theta0.astype(float), np.zeros(7), float("nan"))
    assert np.isfinite(omega).all() and ctl.record.adapt_skipped == 1


def test_given_pose_is_used():
    """x, xdot, rotation passed by the user replace the controller's own model of the arm."""
    sc = forceqp.load_scenario("circle")
    a = forceqp.Controller.from_scenario(sc, solver="reference")
    b = forceqp.Controller.from_scenario(sc, solver="reference")
    th = sc.robot.theta0.astype(float)
    a.reset(th)
    b.reset(th)
    wa = a.step(th, np.zeros(7), 0.0).copy()
    wb = b.step(th, np.zeros(7), 0.0, x=np.array([-0.1, -0.6, 0.2]), xdot=np.zeros(3),
                rotation=np.eye(3)).copy()
    assert np.abs(wa - wb).max() > 1e-3
    assert dataclasses.is_dataclass(sc)


@pytest.mark.parametrize("field", ["x", "xdot", "rotation"])
def test_each_given_measurement_is_used_on_its_own(field):
    """One of x, xdot, rotation passed alone: the controller acts as on a plant's reading
    (:class:`Sensed`) with that field replaced and the others from its own model
    (x(θ, p̂), Y(θ, θ̇) p̂, R(θ)), and differently from the call without it."""
    from forceqp.plants.base import Sensed

    sc = forceqp.load_scenario("circle")
    given = {"x": np.array([0.02, -0.61, 0.09]), "xdot": np.array([0.03, -0.02, 0.01]),
             "rotation": np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])}[field]
    th0 = sc.robot.theta0.astype(float)
    ctl = {k: forceqp.Controller.from_scenario(sc, solver="reference") for k in ("kw", "sensed", "own")}
    for c in ctl.values():
        c.reset(th0)
    model = forceqp.Controller.from_scenario(sc, solver="reference").robot
    rng = np.random.default_rng(3)
    for k in range(5):
        th = th0 + 0.01 * k
        dth = rng.uniform(-0.2, 0.2, 7)
        force = 15.0 + k
        w_kw = ctl["kw"].step(th, dth, force, **{field: given}).copy()
        s = Sensed(7)
        s.t, s.theta[:], s.dtheta[:], s.force = k * sc.dt, th, dth, force
        p = ctl["sensed"].params_hat.copy()
        model.update(th)
        s.x[:] = model.position_at(p)
        s.xdot[:] = model.regressor(dth) @ p
        s.R[:] = model.rotation()
        setattr(s, "R" if field == "rotation" else field, given.copy())
        w_s = ctl["sensed"].step(s).copy()
        w_own = ctl["own"].step(th, dth, force).copy()
        np.testing.assert_allclose(w_kw, w_s, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(ctl["kw"].params_hat, ctl["sensed"].params_hat)
    assert np.abs(w_kw - w_own).max() > 1e-4, field
