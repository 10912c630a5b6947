"""Shipped scenarios load and carry the numbers of §3.4 (NOTES.md); user files work."""

import numpy as np
import pytest

import forceqp
from forceqp.errors import ScenarioError
from forceqp.scenario import load_scenario, shipped_scenarios

SHIPPED = {"fixed-point-pjmi": 5.0, "fixed-point-pjmi-neg": 5.0, "fixed-points": 10.0,
           "circle": 20.0, "rhodonea": 30.0, "circle-mujoco": 20.0}


ROBOT_SCENARIOS = {"iiwa14-circle", "panda-circle", "ur5e-circle", "panda-circle-mujoco",
                   "panda-circle-kinetic", "panda-circle-repetitive", "iiwa14-circle-accel"}
CONTACT_SCENARIOS = {"sphere-polish", "cylinder-circle-mujoco", "circle-mujoco-guarded",
                     "panda-circle-mujoco-guarded"}


def test_every_shipped_scenario_loads():
    assert set(shipped_scenarios()) == set(SHIPPED) | ROBOT_SCENARIOS | CONTACT_SCENARIOS
    for name, duration in SHIPPED.items():
        sc = load_scenario(name)
        assert sc.robot.model == "iiwa-dh"
        assert sc.name == name and sc.duration == duration and sc.dt == 0.001
        assert sc.settle_time == 2.0
        np.testing.assert_allclose(sc.robot.theta0, [0, np.pi / 3, 0, np.pi / 3, 0, np.pi / 3, 0])
        np.testing.assert_allclose(sc.robot.lengths, [0.36, 0.42, 0.40, 0.26])
        assert (sc.surface.stiffness, sc.surface.damping) == (5000.0, 20.0)
        np.testing.assert_allclose(sc.surface.point[2], 0.094)
        c = sc.controller
        assert (c.alpha, c.epsilon, c.eta) == (8.0, 0.002, "measured")
        np.testing.assert_allclose(c.gamma_w, [5000, 3000])
        np.testing.assert_allclose(c.gamma_a, 100.0)


def test_pjmi_scenarios_are_known_parameter_position_tasks():
    for name, y in (("fixed-point-pjmi", 0.6), ("fixed-point-pjmi-neg", -0.6)):
        sc = load_scenario(name)
        assert sc.task == "position" and sc.rows == 3 and not sc.controller.adapt
        np.testing.assert_allclose(sc.path.points, [[0.2, y, 0.094]])
        np.testing.assert_allclose(sc.robot.lengths_estimate, sc.robot.lengths)


def test_adaptive_scenarios_start_from_the_chapters_estimates():
    for name in ("fixed-points", "circle", "rhodonea"):
        sc = load_scenario(name)
        assert sc.task == "pose" and sc.controller.adapt
        np.testing.assert_allclose(sc.robot.lengths_estimate, [0.36, 0.40, 0.42, 0.25])
        assert (sc.surface.stiffness_estimate, sc.surface.damping_estimate) == (4500.0, 15.0)
    fp = load_scenario("fixed-points")
    np.testing.assert_allclose(fp.segment_starts(), [0.0, 5.0])


def test_load_by_path_and_overrides(tmp_path):
    from importlib import resources

    text = resources.files("forceqp.scenario.shipped").joinpath("circle.toml").read_text()
    p = tmp_path / "mine.toml"
    p.write_text(text.replace('name = "circle"', 'name = "mine"'))
    sc = load_scenario(str(p))
    assert sc.name == "mine" and sc.source == str(p)
    short = sc.with_overrides(duration=0.5, dt=0.002)
    assert short.steps == 250
    with pytest.raises(ScenarioError, match="duration"):
        sc.with_overrides(duration=-1.0)


def test_unknown_name_lists_shipped():
    with pytest.raises(ScenarioError, match="circle") as err:
        forceqp.load_scenario("no-such-scenario")
    assert "shipped" in str(err.value)
