"""The loop's parts on their own: the kinematic plant, the controller's own check, the trace."""

import numpy as np

import forceqp
from forceqp.loop import Controller, Simulation
from forceqp.scenario.build import make_plant
from forceqp.robots import IiwaKinematics
from forceqp.scenario import load_scenario
from forceqp.solvers.base import Backend, StepSolution, Status

#: The trace columns as the core issue lists them (7 joints, 4 lengths), written out here.
SPEC_COLUMNS = (
    ["t"] + [f"theta_{i}" for i in range(1, 8)] + [f"dtheta_{i}" for i in range(1, 8)]
    + ["x", "y", "z", "x_d", "y_d", "z_d", "ori_err_rad", "force_n", "force_true_n", "force_d_n",
       "kp_hat", "kd_hat", "a_hat_1", "a_hat_2", "a_hat_3", "a_hat_4", "eq_residual",
       "box_violation", "angle_violation", "velocity_violation",
       "qdot_norm", "qdot_track_err",  # issue 12: measured joint speed and its distance to ω
       "status", "fallback",
       "adapt_skipped", "contact_state", "solve_us", "step_us", "period_us",
       "n_hat_x", "n_hat_y", "n_hat_z"]  # issue 21: the normal estimate n̂
)


class LyingBackend(Backend):
    """Claims ``optimal`` for an ω that is 10 % off the reference's answer."""

    name = "liar"
    is_qp_solver = True

    def __init__(self, profile="default"):
        super().__init__(profile)
        self._ref = forceqp.solvers.make("reference")

    def solve(self, problem):
        x = self._ref.solve(problem).x * 1.1 + 1e-3
        return StepSolution(x, Status.OPTIMAL)

    def reset(self):
        self._ref.reset()


def test_trace_has_the_spec_columns():
    tr = forceqp.simulate("circle", solver="reference", duration=0.05)
    assert list(tr.columns) == SPEC_COLUMNS
    assert set(tr["status"]) <= {"optimal", "infeasible"} and tr["fallback"].dtype == np.int64


def test_the_controller_checks_a_backend_that_claims_optimal():
    """A wrong ω with status optimal is caught by the controller's residual check and replaced
    by the fallback on every step; the run then equals the reference's."""
    liar = forceqp.simulate("circle", solver=LyingBackend(), duration=0.5)
    ref = forceqp.simulate("circle", solver="reference", duration=0.5)
    assert (liar["status"] == "optimal").all()
    assert (liar["fallback"] == 1).all()
    assert liar["eq_residual"].min() > 1e-4  # the backend's own output was wrong
    th = [f"theta_{i}" for i in range(1, 8)]
    np.testing.assert_allclose(liar[th].to_numpy(), ref[th].to_numpy(), atol=1e-9)


def test_kinematic_plant_integrates_and_senses_on_the_true_arm():
    sc = load_scenario("circle")
    plant = make_plant(sc)
    theta0 = sc.robot.theta0
    plant.reset(theta0)
    rng = np.random.default_rng(3)
    omegas = rng.uniform(-0.5, 0.5, (5, 7))
    kin = IiwaKinematics()
    theta = theta0.astype(float).copy()
    for k, w in enumerate(omegas):
        assert plant.step(w, sc.dt)
        theta = theta + sc.dt * w
        s = plant.sense()
        assert np.isclose(s.t, (k + 1) * sc.dt, rtol=0, atol=1e-15)
        np.testing.assert_allclose(s.theta, theta, atol=1e-15)
        np.testing.assert_array_equal(s.dtheta, w)
        J = kin.jacobian(theta, sc.robot.lengths, rows=3)  # an independent model instance
        np.testing.assert_allclose(s.xdot, J @ w, atol=1e-13)
        np.testing.assert_allclose(s.x, kin.pose(theta, sc.robot.lengths).position, atol=1e-14)
    assert not plant.step(np.full(7, np.nan), sc.dt)  # a non-finite command is refused
    np.testing.assert_allclose(plant.sense().theta, theta, atol=1e-15)


def test_controller_in_a_users_loop_matches_simulate():
    """The controller driven by hand over the scenario's plant gives the simulator's trace."""
    sc = load_scenario("circle").with_overrides(duration=0.3)
    sim = Simulation(sc, "reference")
    ref = sim.run()
    ctl = Controller.from_scenario(sc, "reference")
    plant = make_plant(sc)
    plant.reset(sc.robot.theta0)
    ctl.reset(sc.robot.theta0)
    thetas = []
    for _ in range(sc.steps):
        s = plant.sense()
        thetas.append(s.theta.copy())
        plant.step(ctl.step(s), sc.dt)
    th = [f"theta_{i}" for i in range(1, 8)]
    np.testing.assert_array_equal(np.array(thetas), ref[th].to_numpy())


def test_measured_velocity_columns():
    """Kinematic plant: θ̇_k = ω_{k−1}, so qdot_norm_k = ‖ω_{k−1}‖ and qdot_track_err = 0.
    MuJoCo plant: the servo lags the command (qdot_track_err > 0) and velocity_violation is
    computed on the measured θ̇."""
    tr = forceqp.simulate("circle", solver="reference", duration=0.2)
    w = tr[[f"dtheta_{i}" for i in range(1, 8)]].to_numpy()
    expected = np.r_[0.0, np.linalg.norm(w[:-1], axis=1)]
    np.testing.assert_allclose(tr["qdot_norm"].to_numpy(), expected, rtol=1e-12, atol=1e-15)
    assert (tr["qdot_track_err"] == 0.0).all()
    mj = forceqp.simulate("circle-mujoco", solver="reference", duration=0.2)
    assert mj["qdot_track_err"].max() > 1e-6
    wm = mj[[f"dtheta_{i}" for i in range(1, 8)]].to_numpy()
    assert not np.allclose(mj["qdot_norm"].to_numpy()[1:], np.linalg.norm(wm[:-1], axis=1))


def test_period_adds_the_plants_step(monkeypatch):
    """period_us = step_us + the plant's step: a plant whose step sleeps 2 ms shows it in the
    period and not in the step."""
    import time

    sim = Simulation(load_scenario("circle").with_overrides(duration=0.02), "reference")
    step = sim.plant.step

    def slow_step(omega, dt):
        time.sleep(0.002)
        return step(omega, dt)

    monkeypatch.setattr(sim.plant, "step", slow_step)
    tr = sim.run()
    extra = (tr["period_us"] - tr["step_us"]).to_numpy()
    assert (extra >= 2000.0).all()
