"""The physics plant (forceqp.plants.mujoco): the sprung surface, the servo, the sensor, the
friction and the faults, each against an independent reading of the MuJoCo state, then the
closed loop on circle-mujoco."""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from forceqp.plants.contact import ForceSensor
from forceqp.plants import mujoco_model as mm
from forceqp.robots.inertia import iiwa_dh_dynamic_model
from forceqp.plants.mujoco import MujocoPlant
from forceqp.scenario.build import mujoco_plant as mujoco_plant_from_scenario
from forceqp.loop.simulator import Simulation
from forceqp.scenario import load_scenario
from support import DT, continuous_ur5e_urdf, PLANE_Z, D, Hold, K, make_plant, press, slide

LENGTHS = np.array([0.36, 0.42, 0.40, 0.26])
THETA0 = np.array([0.0, np.pi / 3, 0.0, np.pi / 3, 0.0, np.pi / 3, 0.0])


def test_surface_force_is_stiffness_times_deflection_at_rest():
    """At rest the spring holds the contact: F_contact = k · (rest − position of the surface body),
    and the tool is at the surface within the contact's own compliance."""
    plant = make_plant()
    s = press(plant, 0.004)
    defl = plant.surface_deflection()
    f = plant.contact_normal_force()
    assert defl > 0.003
    assert f == pytest.approx(K * defl, rel=0.01)
    assert s.force_true == pytest.approx(f, rel=1e-12)
    # the tool point sits on the deflected top face (contact compliance ≪ 1/k)
    assert abs(s.x[2] - (PLANE_Z - defl)) < 0.01 * defl


def test_sensor_reads_the_contact_force_along_the_normal():
    plant = make_plant()
    s = press(plant, 0.004)
    assert s.force > 15.0  # positive when pressed: the sign convention of the F/T reading
    assert s.force == pytest.approx(plant.contact_normal_force(), rel=0.01)
    # the world-frame sensor force is −F n on the tool's parent side (child-to-parent)
    f_world = plant.sensor_force_world()
    assert f_world[2] == pytest.approx(-s.force, rel=1e-9)


def test_servo_tracks_a_constant_joint_velocity():
    """Free space (surface far below): ω constant; after 0.1 s |θ̇ − ω| ≤ 2e-5 rad/s and the angle
    follows θ0 + ω t within 5e-5 rad (velocity feed-forward: no steady ramp lag; what remains is
    the coupling between joints the diagonal gains do not see)."""
    plant = make_plant(plane_z=-1.0)
    omega = 0.3 * np.array([1.0, -1.0, 1.0, -1.0, 1.0, -1.0, 1.0])
    plant.reset(THETA0)
    worst_v = worst_q = 0.0
    for k in range(400):
        s = plant.sense()
        if s.t >= 0.1:
            worst_v = max(worst_v, np.abs(s.dtheta - omega).max())
            worst_q = max(worst_q, np.abs(s.theta - (THETA0 + omega * s.t)).max())
        assert plant.step(omega, DT)
    assert worst_v <= 2e-5  # measured 5e-6 rad/s
    assert worst_q <= 5e-5  # measured 1.6e-5 rad
    # the set-point is the integrated command
    np.testing.assert_allclose(plant.q_cmd, THETA0 + omega * 400 * DT, atol=1e-12)


def test_xdot_is_the_true_jacobian_times_measured_theta_dot():
    plant = make_plant(plane_z=-1.0)
    hold = Hold()
    plant.reset(THETA0)
    omega = np.array([0.2, -0.1, 0.3, 0.1, -0.2, 0.1, 0.4])
    for _ in range(50):
        plant.step(omega, DT)
    s = plant.sense()
    J = pin.computeFrameJacobian(hold.model, hold.data, s.theta, hold.tool, pin.LOCAL_WORLD_ALIGNED)
    np.testing.assert_allclose(s.xdot, J[:3] @ s.dtheta, atol=1e-12)
    assert np.abs(s.dtheta - omega).max() > 1e-9  # measured, not the command
    pin.framesForwardKinematics(hold.model, hold.data, s.theta)
    np.testing.assert_allclose(s.x, hold.data.oMf[hold.tool].translation, atol=1e-12)


@pytest.mark.parametrize("mu, speed", [(0.3, 0.05), (0.6, 0.05), (0.3, 0.2), (0.3, 0.5)])
def test_sliding_friction_is_mu_times_normal_force(mu, speed):
    """Pressed ~20 N and sliding along x: the F/T sensor (MuJoCo's interaction force between the
    tool and its link) reads |F_t| = μ F_n with F_n MuJoCo's contact force, F_t against the
    motion, and the normal force stays steady (no chatter; MuJoCo's own friction cone loses
    the contact on a share of these samples from 0.1 m/s on)."""
    plant = make_plant(friction=mu)
    ratios, normal = [], []
    for _ in slide(plant, speed):
        fn = plant.contact_normal_force()
        on_tool = -plant.sensor_force_world()  # the sensor reads −F on the tool
        assert on_tool[0] < 0.0
        ratios.append(math.hypot(on_tool[0], on_tool[1]) / fn)
        normal.append(fn)
    assert np.abs(np.array(ratios) / mu - 1.0).max() <= 0.02
    normal = np.array(normal)
    assert normal.min() > 15.0 and normal.std() <= 0.01 * normal.mean()


def test_force_is_that_of_the_last_physics_step():
    """While sliding, the surface body is at rest on its spring: the contact force and the sensor
    reading equal k·deflection + d·(its velocity) (its own equation of motion: measured 6e-5
    relative; a force recomputed at the reading time with the previous set-point: 2.4e-3)."""
    plant = make_plant(friction=0.3)
    for s in slide(plant, 0.2):
        spring = K * plant.surface_deflection() - D * plant.d.qvel[plant._s_vadr]
        assert s.force_true == pytest.approx(spring, rel=5e-4)
        assert s.force == pytest.approx(spring, rel=5e-4)


def test_no_friction_when_mu_is_zero():
    plant = make_plant(friction=0.0)
    hold = Hold()
    s = press(plant, 0.004, seconds=0.5, hold=hold)
    target = s.x.copy()
    v = np.array([0.05, 0.0, 0.0])
    for k in range(150):
        s = plant.sense()
        plant.step(hold.omega(s.theta, target + v * (k * DT), v), DT)
    assert plant.contact_friction_force() <= 1e-6 * plant.contact_normal_force()


def test_contact_loss_moves_the_surface_away():
    """At the first reading at t ≥ 0.6 s the top face drops by 5 cm and the contact is gone."""
    plant = make_plant(contact_loss_time=0.6, contact_loss_distance=0.05)
    hold = Hold()
    plant.reset(THETA0)
    target = plant.sense().x.copy()
    target[2] = PLANE_Z - 0.004
    before = after = None
    for _ in range(700):
        s = plant.sense()
        if s.t < 0.6:
            before = (plant.surface_offset(), s.force_true)
        elif after is None:
            after = (plant.surface_offset(), s.force_true, s.force)
        plant.step(hold.omega(s.theta, target), DT)
    assert before[1] > 15.0
    assert after[0] == pytest.approx(before[0] - 0.05, abs=1e-3)
    assert after[1] == 0.0 and after[2] == pytest.approx(0.0, abs=1e-9)
    assert plant.sense().force_true == 0.0
    plant.reset(THETA0)  # re-armed, surface back at its place
    assert plant.surface_offset() == pytest.approx(PLANE_Z, abs=1e-12)


def test_stiffness_jump_multiplies_the_spring():
    plant = make_plant(stiffness_jump_time=0.3, stiffness_jump_factor=4.0)
    press(plant, 0.004, seconds=1.0)
    defl, f = plant.surface_deflection(), plant.contact_normal_force()
    assert f == pytest.approx(4.0 * K * defl, rel=0.01)
    plant.reset(THETA0)
    assert plant.m.jnt_stiffness[plant._sj] == K


def test_sensor_faults_act_on_the_reading():
    plant = make_plant(sensor=ForceSensor(bias=1.5, dropout_start=0.3, dropout_duration=0.1))
    hold = Hold()
    plant.reset(THETA0)
    target = plant.sense().x.copy()
    target[2] = PLANE_Z - 0.004
    seen_nan = seen_bias = 0
    for _ in range(600):
        s = plant.sense()
        if 0.3 <= s.t < 0.4:
            assert math.isnan(s.force)
            seen_nan += 1
        else:
            assert s.force - s.force_true == pytest.approx(1.5, abs=1e-9 + 1e-9 * abs(s.force_true))
            seen_bias += 1
        plant.step(hold.omega(s.theta, target), DT)
    assert seen_nan == 100 and seen_bias == 500
    noisy = make_plant(sensor=ForceSensor(noise_std=0.5, seed=3))
    noisy.reset(THETA0)
    e = []
    for _ in range(2000):
        s = noisy.sense()
        e.append(s.force - s.force_true)
        noisy.step(np.zeros(7), DT)
    assert np.std(e) == pytest.approx(0.5, rel=0.1)


def test_bad_command_leaves_the_state():
    plant = make_plant()
    plant.reset(THETA0)
    plant.step(np.full(7, 0.1), DT)
    q = plant.d.qpos.copy()
    bad = np.full(7, 0.1)
    bad[3] = np.nan
    assert plant.step(bad, DT) is False
    np.testing.assert_array_equal(plant.d.qpos, q)
    with pytest.raises(ValueError, match="whole multiple"):
        plant.step(np.zeros(7), 0.00075)


def test_gravity_off_and_on_hold_the_same_pose():
    """gravcomp: the servo holding θ0 sags by the same (zero) amount with gravity on or off."""
    for g in (True, False):
        plant = make_plant(plane_z=-1.0, gravity=g)
        plant.reset(THETA0)
        for _ in range(300):
            plant.step(np.zeros(7), DT)
        assert np.abs(plant.sense().theta - THETA0).max() < 1e-9


def test_scenario_builds_the_physics_plant():
    sc = load_scenario("circle-mujoco")
    assert sc.plant.type == "mujoco"
    plant = mujoco_plant_from_scenario(sc)
    assert isinstance(plant, MujocoPlant) and plant.h == 0.0005
    assert plant.m.opt.timestep == 0.0005
    assert plant.friction == 0.3 and plant.m.pair_dim[0] == 1  # Coulomb friction by the plant
    assert plant.m.body_mass[mujoco.mj_name2id(plant.m, mujoco.mjtObj.mjOBJ_BODY, mm.SURFACE_BODY)] == 0.05
    from forceqp.errors import ScenarioError
    from forceqp.robots.iiwa_dh import build_model

    bare = build_model(LENGTHS)  # no inertias
    with pytest.raises(ScenarioError, match="inertial"):
        mujoco_plant_from_scenario(sc, model=bare, tool_frame=bare.getFrameId("tool"))
    with pytest.raises(ScenarioError, match="timestep"):
        mujoco_plant_from_scenario(sc.with_overrides(dt=0.00075))
    kin = dataclasses.replace(sc, plant=dataclasses.replace(sc.plant, type="kinematic"))
    from forceqp.scenario.build import make_plant as assemble_plant
    from forceqp.plants.kinematic import KinematicPlant

    assert isinstance(assemble_plant(kin), KinematicPlant)
    assert isinstance(assemble_plant(sc), MujocoPlant)


def _closed_loop(solver="reference", duration=3.0):
    sim = Simulation("circle-mujoco", solver, duration=duration)
    plant = sim.plant
    dq, cmd = [], []

    def observer(k, problem, solution, omega, fallback):
        dq.append(plant._sensed.dtheta.copy())
        cmd.append(np.array(omega))

    df = sim.run(observer=observer)
    return sim, df, np.array(dq), np.array(cmd)


def test_closed_loop_on_circle_mujoco():
    """The chapter's controller on the physics arm, 3 s, reference backend (the measured values:
    ``benchmarks/mujoco_plant.py --duration 3 --solvers reference``; thresholds within 3×)."""
    sim, df, dq, cmd = _closed_loop()
    assert not df.attrs["diverged"]
    t = df["t"].to_numpy()
    late = t >= 2.0
    e = df[["x", "y"]].to_numpy() - df[["x_d", "y_d"]].to_numpy()  # the plane is z = const
    assert np.sqrt(np.mean(np.sum(e[late] ** 2, axis=1))) <= 0.02e-3
    # the force error is the adaptive law's, as on the kinematic plant (same estimates)
    f_err = df["force_true_n"].to_numpy() - df["force_d_n"].to_numpy()
    kin = Simulation("circle", "reference", duration=3.0).run()
    kin_err = kin["force_true_n"].to_numpy() - kin["force_d_n"].to_numpy()
    rms, kin_rms = np.sqrt(np.mean(f_err[late] ** 2)), np.sqrt(np.mean(kin_err[late] ** 2))
    assert abs(rms - kin_rms) <= 0.15 * kin_rms
    assert df["angle_violation"].max() == 0.0
    lim = sim.controller.robot.limits
    excess = np.maximum(0.0, np.maximum(dq - lim.dtheta_max, lim.dtheta_min - dq)).max(axis=1)
    # within the limits after 0.1 s (the target), up to the servo ripple on a saturated command
    assert excess[t >= 0.1].max() <= 1e-4      # measured 3.3e-5 rad/s at 0.1 s, on a 2 rad/s limit
    # the contact holds from 50 ms on (the impact at 10 ms bounces for a few ms)
    assert (df["force_true_n"].to_numpy()[t >= 0.05] > 0.0).all()
    track = np.abs(dq[1:] - cmd[:-1]).max(axis=1)
    assert track[t[1:] >= 0.5].max() <= 1e-3
    # the contact happens, the force reading is the sensor's (no faults: equal to the truth)
    assert df["force_true_n"].to_numpy()[late].min() > 15.0
    np.testing.assert_allclose(df["force_n"], df["force_true_n"], atol=1e-9)


def test_force_error_with_exact_estimates_is_small():
    """Estimates equal to the truth (k_p, k_d, lengths): the force error after 2 s is the
    physics' alone (measured 0.04 N; the kinematic plant: 2e-6 N)."""
    import tomllib
    from importlib import resources

    from forceqp.scenario import scenario_from_dict

    data = tomllib.loads(resources.files("forceqp.scenario.shipped").joinpath("circle-mujoco.toml").read_text())
    data["surface"]["stiffness_estimate"] = data["surface"]["stiffness"]
    data["surface"]["damping_estimate"] = data["surface"]["damping"]
    data["robot"]["lengths_estimate"] = data["robot"]["lengths"]
    data["controller"]["adapt"] = False  # the estimates stay the truth
    data["duration"] = 3.0
    df = Simulation(scenario_from_dict(data), "reference").run()
    late = df["t"].to_numpy() >= 2.0
    err = (df["force_true_n"] - df["force_d_n"]).to_numpy()[late]
    assert np.sqrt(np.mean(err**2)) <= 0.05  # the target


def test_unstable_physics_is_a_failed_step():
    """Servo gains far beyond what the timestep integrates: MuJoCo meets a non-finite
    acceleration and resets its state (θ = 0, finite!); the plant reports the step as failed."""
    model = iiwa_dh_dynamic_model(LENGTHS)
    geo = mm.PlantGeometry(model.getFrameId("tool"), np.array([0.0, 0.0, -1.0]),
                           np.array([0.0, 0.0, 1.0]), K, D, 0.3, 0.005, 0.05, 0.0005, True, THETA0,
                           np.full(7, 1e9), np.full(7, 1e-3))
    plant = MujocoPlant(model, geo, ForceSensor())
    plant.reset(THETA0)
    results = [plant.step(np.full(7, 0.5), DT) for _ in range(20)]
    assert False in results
    plant.reset(THETA0)  # a reset clears MuJoCo's warning
    assert plant._badqacc.number == 0


def test_pjmi_runaway_on_the_physics_plant_is_recorded(capfd, caplog):
    """pjmi's command is unbounded; on the physics arm it grows until MuJoCo's acceleration is
    non-finite: the run stops there, flagged diverged, instead of continuing from MuJoCo's reset.
    MuJoCo's warning goes to the plant's logger, not to stderr."""
    with caplog.at_level("INFO", logger="forceqp.plants.mujoco"):
        df = Simulation("circle-mujoco", "pjmi", duration=0.3).run()
    assert "QACC" not in capfd.readouterr().err
    assert any("QACC" in r.getMessage() for r in caplog.records)
    assert df.attrs["diverged"] is True
    assert 10 < len(df) < 300
    assert np.isfinite(df[["theta_1", "theta_7", "x", "z"]].to_numpy()).all()


def test_no_friction_once_the_contact_is_gone():
    """The surface drops away (contact-loss fault) while the tool slides: from the first physics
    step without a contact on, the plant applies no friction (the last step's F_n > 0 does not
    carry a friction force across the separation). One physics step per period, so the step
    right after the separation is the one the readings see."""
    plant = make_plant(friction=0.3, timestep=DT, contact_loss_time=0.7, contact_loss_distance=0.05)
    fault_at, checked = None, 0
    for s in slide(plant, 0.05, steps=300, skip=0):
        if fault_at is None and s.t >= 0.7 - 1e-9:
            fault_at = s.t  # the fault acts at this reading
            assert plant.contact_friction_force() > 5.0  # sliding until now
        elif fault_at is not None and s.t > fault_at + 0.5 * DT:
            assert plant.d.ncon == 0
            assert plant.contact_friction_force() == 0.0
            assert np.all(plant.d.xfrc_applied == 0.0)
            checked += 1
    assert checked > 50


def test_continuous_joints_on_the_physics_plant(tmp_path):
    """A URDF whose joints are all continuous (Pinocchio: cos θ, sin θ; MuJoCo: unlimited hinges)
    runs the shipped ur5e-circle on the physics plant: the contact is made and held, the tool
    tracks the circle, and the measured θ matches the Pinocchio model's tool position."""
    import tomllib
    from importlib import resources


    from forceqp.scenario import scenario_from_dict

    urdf, end_effector = continuous_ur5e_urdf(tmp_path)
    data = tomllib.loads(resources.files("forceqp.scenario.shipped").joinpath("ur5e-circle.toml").read_text())
    data["robot"].update(model="urdf", urdf=urdf, end_effector=end_effector)
    data.update(name="ur5e-continuous-mujoco", duration=1.5)
    data["plant"] = {"type": "mujoco"}
    sim = Simulation(scenario_from_dict(data), "reference")
    assert sim.controller.n == 6 and sim.plant.n == 6
    df = sim.run()
    assert not df.attrs["diverged"]
    t = df["t"].to_numpy()
    f = df["force_true_n"].to_numpy()
    assert (f[t >= 0.1] > 0.0).all()
    late = t >= 1.0
    e = df[["x", "y"]].to_numpy() - df[["x_d", "y_d"]].to_numpy()
    assert np.sqrt(np.mean(np.sum(e[late] ** 2, axis=1))) <= 0.5e-3
    # the plant's tool point (MuJoCo's site) is the Pinocchio model's at the measured θ
    from forceqp.scenario.build import dynamic_model
    from forceqp.robots.urdf import TOOL_FRAME

    pm, tool = dynamic_model(sim.scenario)
    pd_ = pm.createData()
    theta = df[[f"theta_{i}" for i in range(1, 7)]].to_numpy()[-1]
    pin.framesForwardKinematics(pm, pd_, mm.configuration(pm, theta))
    assert tool == pm.getFrameId(TOOL_FRAME)
    np.testing.assert_allclose(df[["x", "y", "z"]].to_numpy()[-1], pd_.oMf[tool].translation, atol=1e-9)
