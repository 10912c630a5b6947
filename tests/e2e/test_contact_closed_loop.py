"""Contact in the closed loop (issue 21): on the sphere the traced true force is the sphere's
spring-damper law recomputed from the traced tool point; the guarded approach lands near F_d on
the physics plant where the chapter's approach hits at many times it; a plane with model
normals records n̂ = n and a zero normal error."""

from __future__ import annotations

import numpy as np
import pytest

import forceqp
from forceqp.bench import metrics
from forceqp.scenario import load_scenario
from forceqp.scenario.build import robot_model


def test_sphere_true_force_is_the_spring_damper_of_the_traced_tool_point():
    sc = load_scenario("sphere-polish").with_overrides(duration=1.5)
    tr = forceqp.simulate(sc, solver="reference")
    robot = robot_model(sc)
    c, R = np.asarray(sc.surface.point), sc.surface.radius
    k, d = sc.surface.stiffness, sc.surface.damping
    theta = tr[[f"theta_{i}" for i in range(1, 8)]].to_numpy()
    omega = tr[[f"dtheta_{i}" for i in range(1, 8)]].to_numpy()  # the command applied at step k
    x = tr[["x", "y", "z"]].to_numpy()
    prev = np.zeros(7)
    force = np.empty(len(tr))
    for i in range(len(tr)):
        robot.update(theta[i])
        xdot = robot.jacobian(theta[i], sc.robot.params, rows=3) @ prev  # ẋ_k = J(θ_k) ω_{k−1}
        r = x[i] - c
        n = r / np.linalg.norm(r)
        s = R - np.linalg.norm(r)
        force[i] = max(0.0, k * s - d * (n @ xdot)) if s > 0 else 0.0
        prev = omega[i]
    np.testing.assert_allclose(tr.force_true_n.to_numpy(), force, rtol=1e-9, atol=1e-9)
    assert (tr.force_true_n > 0).sum() > 1000  # in contact most of the run
    assert set(np.unique(tr.contact_state)) == {0, 1, 3}  # approach, landing, contact
    # on the path after the landing: the tangential error (true normal at the tool) stays at µm
    geo = metrics.surface_geometry(metrics.scenario_info(sc))
    e_t = metrics.tangential_error(tr, sc.surface.normal, metrics.true_normals(tr, geo))
    assert e_t[tr.t.to_numpy() >= 1.0].max() < 1e-5


def test_guarded_approach_lands_near_the_desired_force_on_the_physics_plant():
    guarded = load_scenario("circle-mujoco-guarded").with_overrides(duration=1.0)
    plain = load_scenario("circle-mujoco").with_overrides(duration=1.0)
    rows = {}
    for sc in (guarded, plain):
        tr = forceqp.simulate(sc, solver="reference")
        rows[sc.name] = metrics.summarize(tr, metrics.scenario_info(sc), solver="reference",
                                          profile="default")
        if sc is guarded:
            state = tr.contact_state.to_numpy()
            first = np.argmax(state == 3)
            assert first > 0 and np.all(state[:first] == 0)  # approach, then landing
            # while approaching, the tool comes down at no more than 5 cm/s (with the servo lag)
            zdot = np.diff(tr.z.to_numpy()[:first]) / sc.dt
            assert zdot.min() > -0.05 * 1.05
    assert rows["circle-mujoco-guarded"]["impact_peak_n"] <= 1.5 * 20.0
    assert rows["circle-mujoco"]["impact_peak_n"] > 5 * 20.0


def test_plane_with_model_normals_records_the_plane_normal():
    tr = forceqp.simulate("circle", solver="reference", duration=0.3)
    np.testing.assert_array_equal(tr[["n_hat_x", "n_hat_y", "n_hat_z"]].to_numpy(),
                                  np.tile([0.0, 0.0, 1.0], (len(tr), 1)))
    info = metrics.scenario_info(load_scenario("circle"))
    row = metrics.summarize(tr, info, solver="reference", profile="default")
    assert row["normal_err_rmse_deg"] == pytest.approx(0.0, abs=0.0)
