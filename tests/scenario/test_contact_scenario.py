"""[surface] shape / center / radius / axis and their estimates, [controller] approach_speed,
force_ramp_time, normal_estimation, normal_filter_time (issue 21): parsed, defaulted, their
errors; the four contact scenarios load with what they say."""

from __future__ import annotations

import copy
import tomllib
from importlib import resources

import numpy as np
import pytest

from forceqp.errors import ScenarioError
from forceqp.scenario import load_scenario, scenario_from_dict
from forceqp.scenario.build import build


def doc(name: str) -> dict:
    return tomllib.loads(resources.files("forceqp.scenario.shipped").joinpath(f"{name}.toml").read_text())


def test_the_contact_scenarios_say_what_they_are():
    sp = load_scenario("sphere-polish")
    assert sp.surface.shape == "sphere" and sp.surface.radius == 0.25 and sp.plant.type == "kinematic"
    assert sp.robot.model == "iiwa14" and sp.controller.adaptation == "rls"
    cy = load_scenario("cylinder-circle-mujoco")
    assert cy.surface.shape == "cylinder" and cy.plant.type == "mujoco" and cy.robot.model == "panda"
    assert cy.plant.friction == 0.3 and cy.controller.normal_estimation == "force"
    np.testing.assert_array_equal(cy.surface.axis, [0.0, 1.0, 0.0])
    for name, base in (("circle-mujoco-guarded", "circle-mujoco"),
                       ("panda-circle-mujoco-guarded", "panda-circle-mujoco")):
        g, b = load_scenario(name), load_scenario(base)
        assert g.controller.approach_speed == 0.05 and g.controller.adaptation == "rls"
        assert b.controller.approach_speed is None and b.controller.normal_estimation == "model"
        np.testing.assert_array_equal(g.surface.point, b.surface.point)
        np.testing.assert_array_equal(g.robot.theta0, b.robot.theta0)


def test_defaults_are_the_truth_and_the_chapter():
    sc = load_scenario("sphere-polish")
    believed = sc.surface.geometry(believed=True)
    true = sc.surface.geometry()
    np.testing.assert_array_equal(believed.center, true.center)
    assert believed.radius == true.radius
    plane = load_scenario("circle")
    c = plane.controller
    assert c.approach_speed is None and c.normal_estimation == "model" and plane.surface.shape == "plane"


def test_estimates_and_keys_parse():
    d = doc("sphere-polish")
    d["surface"].update(center_estimate=[0.58, -0.07, 0.036], radius_estimate=0.26)
    d["controller"].update(normal_estimation="force", normal_filter_time=0.01, force_ramp_time=0.3)
    sc = scenario_from_dict(d)
    g = sc.surface.geometry(believed=True)
    np.testing.assert_array_equal(g.center, [0.58, -0.07, 0.036])
    assert g.radius == 0.26 and sc.surface.geometry().radius == 0.25
    c = sc.controller
    assert (c.normal_estimation, c.normal_filter_time, c.force_ramp_time) == ("force", 0.01, 0.3)
    ctl = build(sc).controller  # the controller believes the estimate, the path lies on it
    x = ctl.path.position(1.0)
    assert abs(g.penetration(x)) < 1e-15 and abs(sc.surface.geometry().penetration(x)) > 1e-3


@pytest.mark.parametrize("table, key, value, message", [
    ("surface", "shape", "cone", "must be one of"),
    ("surface", "point", [0.0, 0.0, 0.0], 'only with shape = "plane"'),
    ("surface", "point_estimate", [0.0, 0.0, 0.0], 'only with shape = "plane"'),
    ("surface", "axis", [0.0, 0.0, 1.0], 'only with shape = "cylinder"'),
    ("surface", "radius", -0.1, "must be > 0"),
    ("surface", "radius_estimate", 0.0, "must be > 0"),
    ("controller", "approach_speed", 0.0, "must be > 0"),
    ("controller", "force_ramp_time", -1.0, "must be > 0"),
    ("controller", "normal_estimation", "vision", "must be one of"),
    ("controller", "normal_filter_time", 0.0, "must be > 0"),
])
def test_bad_contact_keys_are_scenario_errors(table, key, value, message):
    d = copy.deepcopy(doc("sphere-polish"))
    d[table][key] = value
    with pytest.raises(ScenarioError, match=message) as err:
        scenario_from_dict(d)
    assert f"{table}.{key}" in str(err.value)


def test_curved_keys_on_a_plane_and_a_cylinder_without_axis():
    d = doc("circle")
    d["surface"]["radius"] = 0.2
    with pytest.raises(ScenarioError, match='only with shape = "sphere" or "cylinder"'):
        scenario_from_dict(d)
    c = doc("cylinder-circle-mujoco")
    del c["surface"]["axis"]
    with pytest.raises(ScenarioError, match="surface.axis.*missing required key"):
        scenario_from_dict(c)
    c = doc("cylinder-circle-mujoco")
    c["surface"]["axis"] = [0.0, 1.0, 0.1]
    with pytest.raises(ScenarioError, match="unit vector"):
        scenario_from_dict(c)
