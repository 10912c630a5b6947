"""The [plant] table of the scenario schema (issue 12's keys, literal)."""

from __future__ import annotations

import tomllib
from importlib import resources

import numpy as np
import pytest

from forceqp.errors import ScenarioError
from forceqp.scenario import PlantSpec, load_scenario, scenario_from_dict


def circle(plant=None):
    data = tomllib.loads(resources.files("forceqp.scenario.shipped").joinpath("circle.toml").read_text())
    if plant is not None:
        data["plant"] = plant
    return data


def test_default_is_the_kinematic_plant():
    assert scenario_from_dict(circle()).plant == PlantSpec()
    assert PlantSpec().type == "kinematic"
    assert scenario_from_dict(circle({"type": "kinematic"})).plant.type == "kinematic"
    for name in ("circle", "fixed-points", "rhodonea"):
        assert load_scenario(name).plant.type == "kinematic"


def test_shipped_circle_mujoco_keys():
    p = load_scenario("circle-mujoco").plant
    assert (p.type, p.timestep, p.friction, p.tool_radius, p.surface_mass, p.servo_bandwidth,
            p.gravity) == ("mujoco", 0.0005, 0.3, 0.005, 0.05, 400.0, True)
    assert p.servo_kp is None and p.servo_kv is None


def test_every_key_is_read():
    p = scenario_from_dict(circle({"type": "mujoco", "timestep": 0.00025, "friction": 0.5,
                                   "tool_radius": 0.01, "surface_mass": 0.2, "gravity": False,
                                   "servo_kp": [1.0, 2, 3, 4, 5, 6, 7],
                                   "servo_kv": [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7]})).plant
    assert (p.timestep, p.friction, p.tool_radius, p.surface_mass, p.gravity) == (
        0.00025, 0.5, 0.01, 0.2, False)
    np.testing.assert_array_equal(p.servo_kp, [1, 2, 3, 4, 5, 6, 7])
    np.testing.assert_array_equal(p.servo_kv, [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7])
    assert scenario_from_dict(circle({"type": "mujoco", "servo_bandwidth": 300.0})).plant.servo_bandwidth == 300.0


@pytest.mark.parametrize("plant, key, message", [
    ({"type": "kinematic", "friction": 0.3}, "plant.friction", "physics plant only"),
    ({"type": "kinematic", "timestep": 0.0005}, "plant.timestep", "physics plant only"),
    ({"type": "kinematic", "gravity": False}, "plant.gravity", "physics plant only"),
    ({"type": "mujoco", "timestep": 0.0003}, "plant.timestep", "whole number"),
    ({"type": "mujoco", "timestep": 0.002}, "plant.timestep", "whole number"),
    ({"type": "mujoco", "timestep": 0.0}, "plant.timestep", "> 0"),
    ({"type": "mujoco", "friction": -0.1}, "plant.friction", ">= 0"),
    ({"type": "mujoco", "tool_radius": 0.0}, "plant.tool_radius", "> 0"),
    ({"type": "mujoco", "surface_mass": -1.0}, "plant.surface_mass", "> 0"),
    ({"type": "mujoco", "servo_kp": [1.0] * 7}, "plant.servo_kv", "together"),
    ({"type": "mujoco", "servo_kv": [1.0] * 7}, "plant.servo_kp", "together"),
    ({"type": "mujoco", "servo_kp": [1.0] * 6, "servo_kv": [1.0] * 6}, "plant.servo_kp", "7 entries"),
    ({"type": "mujoco", "servo_kp": [1.0] * 7, "servo_kv": [1.0] * 7, "servo_bandwidth": 400.0},
     "plant.servo_bandwidth", "either"),
    ({"type": "mujoco", "gravity": 1}, "plant.gravity", "true or false"),
    ({"type": "physics"}, "plant.type", "one of"),
    ({"type": "mujoco", "frction": 0.3}, "plant.frction", "unknown key"),
])
def test_bad_plant_tables(plant, key, message):
    with pytest.raises(ScenarioError) as exc:
        scenario_from_dict(circle(plant), "x.toml")
    assert exc.value.key == key if hasattr(exc.value, "key") else key in str(exc.value)
    assert message in str(exc.value) and key in str(exc.value)
