"""Step-QP objectives (forceqp.control.objectives): the registry, each objective's P and q
against its stated f(ω) (½ωᵀPω + qᵀω = f(ω) − f(0) at random ω), the kinetic P against
Pinocchio's own CRBA, the manipulability gradient against finite differences (revolute,
continuous and prismatic joints, 3- and 6-row tasks), the relaxed problem's slack block, the
per-step writes in place and the controller's wiring."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pinocchio as pin
import pytest

from forceqp.control import objectives
from forceqp.control.problem import RELAXED_RHO
from forceqp.errors import UnknownNameError
from forceqp.robots import IiwaKinematics, UrdfRobot
from forceqp.scenario import load_scenario
from forceqp.scenario.build import build, controller, robot_model

#: a chain with a continuous, a prismatic and two revolute joints, inertias on every link
CHAIN = """<?xml version="1.0"?>
<robot name="chain">
  <link name="base"/>
  <link name="l1"><inertial><origin xyz="0 0 0.1"/><mass value="2"/><inertia ixx="0.02" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.01"/></inertial></link>
  <link name="l2"><inertial><origin xyz="0.1 0 0"/><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <link name="l3"><inertial><origin xyz="0.1 0 0"/><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <link name="l4"><inertial><origin xyz="0.05 0 0"/><mass value="0.5"/><inertia ixx="0.005" ixy="0" ixz="0" iyy="0.005" iyz="0" izz="0.005"/></inertial></link>
  <link name="tip"/>
  <joint name="spin" type="continuous">
    <parent link="base"/><child link="l1"/><origin xyz="0.05 0 0.3"/><axis xyz="0 0 1"/>
    <limit effort="10" velocity="2.0"/>
  </joint>
  <joint name="slide" type="prismatic">
    <parent link="l1"/><child link="l2"/><origin xyz="0 0.1 0.2" rpy="0.3 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-0.2" upper="0.3" effort="10" velocity="0.5"/>
  </joint>
  <joint name="bend" type="revolute">
    <parent link="l2"/><child link="l3"/><origin xyz="0.25 0 0" rpy="0 0.4 0"/><axis xyz="0 0.6 0.8"/>
    <limit lower="-2" upper="2" effort="10" velocity="1.5"/>
  </joint>
  <joint name="wrist" type="revolute">
    <parent link="l3"/><child link="l4"/><origin xyz="0.2 0 0.05"/><axis xyz="1 0 0"/>
    <limit lower="-2" upper="2" effort="10" velocity="1.5"/>
  </joint>
  <joint name="tip_fixed" type="fixed">
    <parent link="l4"/><child link="tip"/><origin xyz="0.1 0.02 0.05" rpy="0 0 0.2"/>
  </joint>
</robot>
"""


@pytest.fixture(scope="module")
def chain_robot(tmp_path_factory):
    p = tmp_path_factory.mktemp("chain") / "chain.urdf"
    p.write_text(CHAIN)
    return UrdfRobot(p, "tip")


def _shipped(name: str):
    sc = load_scenario(name)
    return robot_model(sc), np.asarray(sc.robot.params, float), np.asarray(sc.robot.theta0, float)


def test_registry_lists_each_objective_with_its_math():
    items = objectives.available()
    assert list(items) == ["velocity", "kinetic", "repetitive", "manipulability", "weighted"]
    for name, line in items.items():
        assert "P =" in line and "\n" not in line
    with pytest.raises(UnknownNameError, match="available: velocity, kinetic"):
        objectives.get("kinematic")


def _quadratic(P, q, w):
    return 0.5 * w @ P @ w + q @ w


@pytest.mark.parametrize("name", ["velocity", "kinetic", "repetitive", "manipulability", "weighted"])
def test_p_and_q_are_the_stated_objective(name):
    """½ ωᵀPω + qᵀω = f(ω) − f(0) for the objective's own definition of f (module table)."""
    robot, p, theta0 = _shipped("panda-circle")
    rng = np.random.default_rng(3)
    weights = rng.uniform(0.5, 3.0, robot.n)
    kappa = 2.5
    obj = objectives.make(name, robot, p, gain=kappa, weights=weights, rows=3)
    P, q = 2.0 * np.eye(robot.n), np.zeros(robot.n)  # the step problem's defaults
    obj.start(theta0, P, q)
    theta = theta0 + rng.uniform(-0.3, 0.3, robot.n)
    robot.update(theta)
    obj.update(theta, p, P, q)
    model = robot.pinocchio_model(p)
    M = pin.crba(model, model.createData(), theta)
    J = robot.jacobian(theta, p, rows=3)
    h = 1e-6

    def w_of(th):
        Jt = robot.jacobian(th, p, rows=3)
        return math.sqrt(np.linalg.det(Jt @ Jt.T))

    grad = np.array([(w_of(theta + h * e) - w_of(theta - h * e)) / (2 * h) for e in np.eye(robot.n)])
    assert abs(w_of(theta) - math.sqrt(np.linalg.det(J @ J.T))) < 1e-15
    f = {
        "velocity": lambda w: w @ w,
        "kinetic": lambda w: 0.5 * w @ M @ w,
        "repetitive": lambda w: 0.5 * np.sum((w + kappa * (theta - theta0)) ** 2),
        "manipulability": lambda w: w @ w - kappa * grad @ w,
        "weighted": lambda w: np.sum(weights * w * w),
    }[name]
    for _ in range(5):
        w = rng.normal(size=robot.n)
        assert _quadratic(P, q, w) == pytest.approx(f(w) - f(np.zeros(robot.n)), rel=1e-7, abs=1e-9)


def test_kinetic_p_is_pinocchio_crba_exactly_symmetric_in_place():
    for name in ("panda-circle", "iiwa14-circle", "circle", "ur5e-circle"):
        robot, p, theta0 = _shipped(name)
        obj = objectives.make("kinetic", robot, p)
        P = np.zeros((robot.n + 3, robot.n + 3))
        block = P[: robot.n, : robot.n]
        theta = theta0 + 0.2
        obj.update(theta, p, block, np.zeros(robot.n))
        model = robot.pinocchio_model(p)
        q = pin.neutral(model)
        robot.pin_configuration(theta, q)
        M = pin.crba(model, model.createData(), q)
        M = np.triu(M) + np.triu(M, 1).T
        assert np.array_equal(block, M)
        assert np.array_equal(block, block.T)
        assert not P[robot.n:].any() and not P[:, robot.n:].any()  # only the joint block written


def test_kinetic_on_a_continuous_joint_uses_pinocchios_configuration(chain_robot):
    r = chain_robot
    obj = objectives.make("kinetic", r, r.true_params)
    theta = np.array([2.5, 0.1, -0.4, 0.7])
    P = np.zeros((4, 4))
    obj.update(theta, r.true_params, P, np.zeros(4))
    model = r.pinocchio_model()
    q = np.array([math.cos(2.5), math.sin(2.5), 0.1, -0.4, 0.7])
    assert model.nq == 5
    M = pin.crba(model, model.createData(), q)
    assert np.allclose(P, np.triu(M) + np.triu(M, 1).T, rtol=0, atol=1e-15)


def _fd_gradient(robot, theta, p, rows, h=1e-6):
    def w_of(th):
        J = robot.jacobian(th, p, rows=rows)
        return math.sqrt(max(np.linalg.det(J @ J.T), 0.0))
    return w_of(theta), np.array([(w_of(theta + h * e) - w_of(theta - h * e)) / (2 * h)
                                  for e in np.eye(robot.n)])


@pytest.mark.parametrize("arm, rows", [(a, r) for a in ("circle", "panda-circle", "iiwa14-circle",
                                                         "ur5e-circle") for r in (3, 6)]
                         + [("chain", 3)])  # 4 joints cannot span a 6-row task
def test_manipulability_gradient_against_finite_differences(arm, rows, chain_robot):
    if arm == "chain":
        robot, p, theta0 = chain_robot, chain_robot.true_params, np.array([0.4, 0.1, 0.3, -0.5])
    else:
        robot, p, theta0 = _shipped(arm)
    rng = np.random.default_rng(11)
    obj = objectives.Manipulability(robot, p, gain=1.0, rows=rows)
    for _ in range(4):
        theta = theta0 + rng.uniform(-0.4, 0.4, robot.n)
        robot.update(theta)
        w = obj.evaluate(p)
        w_fd, g_fd = _fd_gradient(robot, theta, p, rows)
        assert w == pytest.approx(w_fd, rel=1e-12)
        assert np.allclose(obj.grad, g_fd, rtol=1e-6, atol=1e-8 * max(1.0, np.abs(g_fd).max()))
        q = np.zeros(robot.n)
        obj.update(theta, p, np.eye(robot.n), q)
        assert np.array_equal(q, -obj.grad)


def test_manipulability_at_a_singularity_is_zero_with_a_zero_gradient():
    robot = IiwaKinematics()
    p = np.array([0.36, 0.42, 0.40, 0.26])
    robot.update(np.zeros(7))  # straight up: rank-deficient position Jacobian
    obj = objectives.Manipulability(robot, p, rows=6)
    assert obj.evaluate(p) == 0.0
    assert not obj.grad.any()


def test_repetitive_and_weighted_write_their_p_once_and_q_per_step():
    robot, p, theta0 = _shipped("panda-circle")
    rep = objectives.make("repetitive", robot, p, gain=4.0)
    P, q = 2.0 * np.eye(7), np.ones(7)
    rep.start(theta0, P, q)
    assert np.array_equal(P, np.eye(7)) and not q.any()
    theta = theta0 + np.arange(7) * 0.01
    rep.update(theta, p, P, q)
    assert np.allclose(q, 4.0 * (theta - theta0), rtol=1e-15, atol=0)
    w = np.arange(1.0, 8.0)
    wt = objectives.make("weighted", robot, p, weights=w)
    assert wt.constant
    wt.start(theta0, P, q)
    assert np.array_equal(P, np.diag(2.0 * w)) and not q.any()
    with pytest.raises(ValueError, match="joint_weights"):
        objectives.make("weighted", robot, p)
    with pytest.raises(ValueError, match="7 finite numbers > 0"):
        objectives.make("weighted", robot, p, weights=-w)


def test_kinetic_needs_inertias(tmp_path):
    bare = CHAIN.replace("<inertial>", "<!--").replace("</inertial>", "-->")
    path = tmp_path / "bare.urdf"
    path.write_text(bare)
    robot = UrdfRobot(path, "tip")
    with pytest.raises(ValueError, match="no inertial parameters"):
        objectives.make("kinetic", robot, robot.true_params)


def _kinetic_scenario(**controller):
    sc = load_scenario("panda-circle-kinetic").with_overrides(duration=0.05)
    return dataclasses.replace(sc, controller=dataclasses.replace(sc.controller, **controller))


@pytest.mark.parametrize("relaxed", [False, True])
def test_controller_writes_the_objective_into_the_joint_block(relaxed):
    sc = _kinetic_scenario()
    parts = build(sc, "qpsolvers:daqp", relaxed=relaxed)
    ctl, plant = parts.controller, parts.plant
    theta0 = sc.robot.theta0
    plant.reset(theta0)
    ctl.reset(theta0)
    P = ctl.problem.P
    P_id = id(P)
    for _ in range(5):
        s = plant.sense()
        omega = ctl.step(s)
        assert ctl.problem.P is P and id(ctl.problem.P) == P_id  # rewritten in place
        M = objectives.Kinetic(ctl.robot, ctl.params0).mass.compute(s.theta).copy()
        assert np.array_equal(P[:7, :7], M)
        plant.step(omega, sc.dt)
    if relaxed:
        assert np.array_equal(P[7:, 7:], 2.0 * RELAXED_RHO * np.eye(3))
        assert not P[:7, 7:].any() and not P[7:, :7].any()
    else:
        assert P.shape == (7, 7)


def test_velocity_objective_leaves_p_2i_and_q_0():
    sc = load_scenario("circle").with_overrides(duration=0.05)
    parts = build(sc, "reference")
    ctl = parts.controller
    parts.plant.reset(sc.robot.theta0)
    ctl.reset(sc.robot.theta0)
    for _ in range(20):
        s = parts.plant.sense()
        parts.plant.step(ctl.step(s), sc.dt)
        assert np.array_equal(ctl.problem.P, 2.0 * np.eye(7)) and not ctl.problem.q.any()


def test_weighted_with_unit_weights_is_velocity_bit_for_bit():
    """Σ ω_i² with P = 2 diag(1) is the chapter's problem: the same closed loop, bit for bit."""
    import forceqp

    base = load_scenario("panda-circle").with_overrides(duration=0.3)
    ones = dataclasses.replace(base, controller=dataclasses.replace(
        base.controller, objective="weighted", joint_weights=np.ones(7)))
    a = forceqp.simulate(base, solver="reference")
    b = forceqp.simulate(ones, solver="reference")
    cols = [c for c in a.columns if c not in ("solve_us", "step_us", "period_us")]
    assert a[cols].equals(b[cols])


def test_step_with_an_objective_allocates_nothing_beyond_the_backend():
    """tracemalloc over 200 steps of the kinetic and manipulability controllers: the net
    allocation does not grow with the number of steps (the backend's answers are freed)."""
    import tracemalloc

    for name in ("kinetic", "manipulability", "repetitive"):
        sc = _kinetic_scenario(objective=name)
        parts = build(sc, "reference")
        ctl, plant = parts.controller, parts.plant
        plant.reset(sc.robot.theta0)
        ctl.reset(sc.robot.theta0)
        for _ in range(50):  # compile and warm
            plant.step(ctl.step(plant.sense()), sc.dt)
        tracemalloc.start()
        snap0 = tracemalloc.take_snapshot()
        for _ in range(200):
            plant.step(ctl.step(plant.sense()), sc.dt)
        snap1 = tracemalloc.take_snapshot()
        tracemalloc.stop()
        ours = ("control/objectives.py", "robots/dynamics.py", "control/bounds.py")
        grown = [(str(st.traceback), st.size_diff) for st in snap1.compare_to(snap0, "lineno")
                 if st.traceback[0].filename.endswith(ours) and st.size_diff > 0]
        assert not grown, (name, grown)


def test_unknown_objective_and_weighted_without_weights_are_scenario_errors():
    from forceqp.errors import ScenarioError

    sc = load_scenario("panda-circle")
    with pytest.raises(ScenarioError, match="unknown objective 'energy'"):
        sc.with_objective("energy")
    with pytest.raises(ScenarioError, match="joint_weights"):
        sc.with_objective("weighted")
    assert sc.with_objective("kinetic").controller.objective == "kinetic"
    ctl = controller(sc.with_objective("kinetic"), "qpsolvers:daqp")
    assert isinstance(ctl.objective, objectives.Kinetic)
