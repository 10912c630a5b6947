"""The objectives' scenario keys: [controller] objective, objective_gain, joint_weights,
acceleration_bounds and [robot] acceleration_limits (defaults, the shipped robots' published
limits, errors), and the three shipped scenarios of issue 20."""

from __future__ import annotations

import tomllib
from importlib import resources

import numpy as np
import pytest

from forceqp.errors import ScenarioError
from forceqp.robots import ROBOTS
from forceqp.scenario import load_scenario, scenario_from_dict
from forceqp.scenario.build import controller


def _doc(name: str) -> dict:
    return tomllib.loads(resources.files("forceqp.scenario.shipped").joinpath(f"{name}.toml").read_text())


def test_defaults_are_the_chapters_problem():
    for name in ("circle", "panda-circle", "ur5e-circle", "iiwa14-circle"):
        c = load_scenario(name).controller
        assert (c.objective, c.acceleration_bounds, c.objective_gain, c.joint_weights) == (
            "velocity", "none", 1.0, None)


def test_published_acceleration_limits():
    assert load_scenario("circle").robot.acceleration_limits is None            # iiwa-dh: none
    assert load_scenario("iiwa14-circle").robot.acceleration_limits is None     # KUKA: none
    assert load_scenario("ur5e-circle").robot.acceleration_limits is None       # UR: none
    np.testing.assert_array_equal(load_scenario("panda-circle").robot.acceleration_limits,
                                  [15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0])    # Franka datasheet
    assert "ddq_max" in ROBOTS["panda"].acceleration_source
    assert ROBOTS["iiwa14"].acceleration_limits is None and ROBOTS["ur5e"].acceleration_limits is None


def test_the_three_shipped_scenarios():
    k, r, a = (load_scenario(n) for n in ("panda-circle-kinetic", "panda-circle-repetitive",
                                           "iiwa14-circle-accel"))
    for sc in (k, r):
        assert sc.task == "position" and sc.rows == 3 and sc.robot.model == "panda"
        assert sc.path.radius == 0.08 and sc.path.omega == 0.6 and sc.force.value == 15.0
        assert sc.duration >= sc.settle_time + 2 * (2 * np.pi / 0.6)  # two laps after settling
        assert sc.surface.stiffness_estimate == sc.surface.stiffness  # known surface
    assert k.controller.objective == "kinetic"
    assert (r.controller.objective, r.controller.objective_gain) == ("repetitive", 4.0)
    assert a.controller.acceleration_bounds == "viable"
    np.testing.assert_array_equal(a.robot.acceleration_limits, np.full(7, 10.0))


@pytest.mark.parametrize("table, key, value, needle", [
    ("controller", "objective", "energy", "controller.objective.*must be one of 'velocity'"),
    ("controller", "objective", "weighted", "controller.objective.*needs joint_weights"),
    ("controller", "joint_weights", [1.0] * 6, "controller.joint_weights.*7 entries"),
    ("controller", "joint_weights", [1.0] * 6 + [0.0], "controller.joint_weights.*> 0"),
    ("controller", "objective_gain", -1.0, "controller.objective_gain.*>= 0"),
    ("controller", "acceleration_bounds", "soft", "controller.acceleration_bounds.*must be one of"),
])
def test_bad_keys_are_one_clear_error(table, key, value, needle):
    doc = _doc("panda-circle")
    doc[table][key] = value
    with pytest.raises(ScenarioError, match=needle):
        scenario_from_dict(doc)


def test_weighted_with_weights_and_kinetic_without_inertias(tmp_path):
    doc = _doc("panda-circle")
    doc["controller"]["objective"] = "weighted"
    doc["controller"]["joint_weights"] = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]
    sc = scenario_from_dict(doc)
    np.testing.assert_array_equal(sc.controller.joint_weights, np.arange(1.0, 8.0))
    ctl = controller(sc, "qpsolvers:daqp")
    np.testing.assert_array_equal(np.diag(ctl.problem.P), 2 * np.arange(1.0, 8.0))
    # a URDF without inertias cannot give M(θ): a scenario error at controller.objective
    urdf = tmp_path / "bare.urdf"
    urdf.write_text("""<?xml version="1.0"?>
<robot name="bare"><link name="a"/><link name="b"/><link name="c"/>
<joint name="j1" type="revolute"><parent link="a"/><child link="b"/><origin xyz="0 0 0.3"/>
<axis xyz="0 0 1"/><limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
<joint name="j2" type="revolute"><parent link="b"/><child link="c"/><origin xyz="0.3 0 0"/>
<axis xyz="0 1 0"/><limit lower="-2" upper="2" effort="1" velocity="1"/></joint></robot>""")
    d = {"name": "bare", "duration": 0.01, "dt": 0.001, "task": "position",
         "robot": {"model": "urdf", "urdf": str(urdf), "end_effector": "c", "theta0": [0.0, 0.5]},
         "surface": {"point": [0.0, 0.0, 0.0], "normal": [0.0, 0.0, 1.0], "stiffness": 5000.0,
                     "damping": 20.0},
         "path": {"type": "points", "points": [[0.2, 0.0, 0.0]], "times": [0.0]},
         "force": {"type": "constant", "value": 5.0},
         "controller": {"objective": "kinetic", "length_range": [0.01, 1.0]}}
    sc = scenario_from_dict(d)
    with pytest.raises(ScenarioError, match="controller.objective.*no inertial parameters"):
        controller(sc, "qpsolvers:daqp")
