"""The ``[robot]`` table for URDF models: defaults, the user's own URDF by path, and one
ScenarioError naming file, key and problem for every bad input (never a Pinocchio traceback)."""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest

import forceqp
from forceqp.errors import ScenarioError
from forceqp.scenario.build import params_estimate, params_range, robot_model, true_params
from forceqp.robots import ROBOTS, UrdfRobot
from forceqp.scenario import load_scenario, scenario_from_dict
from support import ERD_UR5, UR5_THETA0, scenario_doc, ur5_doc


def _write(tmp_path, text, name="my.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def _error(tmp_path, text) -> ScenarioError:
    p = _write(tmp_path, text)
    with pytest.raises(ScenarioError) as ei:
        load_scenario(str(p))
    err = ei.value
    assert err.source == str(p)
    assert "Traceback" not in str(err) and "pinocchio" not in str(err).lower()
    return err


# -- the user's URDF by path ------------------------------------------------------------

def test_user_urdf_by_absolute_and_relative_path(tmp_path):
    sc = load_scenario(str(_write(tmp_path, ur5_doc("kinematic_error = 0.01"))))
    rb = sc.robot
    assert rb.model == "urdf" and rb.end_effector == "tool0" and rb.n == 6
    assert rb.joint_names == ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint",
                              "wrist_1_joint", "wrist_2_joint", "wrist_3_joint")
    # limits default to the URDF's (ur5_robot.urdf: ±2π except the elbow ±π; 3.15 / 3.2 rad/s)
    np.testing.assert_allclose(rb.theta_max, [6.28318530718] * 2 + [3.14159265359] + [6.28318530718] * 3)
    np.testing.assert_allclose(rb.dtheta_max, [3.15, 3.15, 3.15, 3.2, 3.2, 3.2])
    np.testing.assert_allclose(rb.dtheta_min, -rb.dtheta_max)
    # true p are the URDF's components; the estimate alternates +e, −e root to tip
    np.testing.assert_allclose(true_params(sc), [0.089159, 0.13585, -0.1197, 0.425, 0.39225,
                                                 0.093, 0.09465, 0.0823])
    np.testing.assert_allclose(params_estimate(sc) - true_params(sc),
                               0.01 * np.array([1, -1, 1, -1, 1, -1, 1, -1]), atol=1e-15)
    lo, hi = params_range(sc)
    np.testing.assert_allclose(lo, [0.05, 0.05, -1.0, 0.05, 0.05, 0.05, 0.05, 0.05])
    np.testing.assert_allclose(hi, [1.0, 1.0, -0.05, 1.0, 1.0, 1.0, 1.0, 1.0])
    assert sc.controller.gamma_a.shape == (8,)
    # a relative path is resolved against the scenario file's folder
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "arm.urdf").write_text(open(ERD_UR5).read())
    rel = load_scenario(str(_write(tmp_path / "sub", ur5_doc(urdf="arm.urdf"))))
    assert rel.robot.urdf == str((tmp_path / "sub" / "arm.urdf").resolve())


def test_user_urdf_runs_in_the_closed_loop(tmp_path):
    """example-robot-data's UR5 (nobody here wrote it) through the user's path: a scenario
    file naming the URDF by absolute path, simulated with the reference."""
    sc = load_scenario(str(_write(tmp_path, ur5_doc("kinematic_error = 0.01"))))
    tr = forceqp.simulate(sc, solver="reference", duration=6.0)
    assert not tr.attrs["diverged"] and len(tr) == 6000
    assert "theta_6" in tr.columns and "theta_7" not in tr.columns and "a_hat_8" in tr.columns
    st = tr[tr.t >= sc.settle_time]
    e = st[["x", "y", "z"]].to_numpy() - st[["x_d", "y_d", "z_d"]].to_numpy()
    e_t = np.linalg.norm(e[:, :2], axis=1)  # normal is z
    assert e_t.max() < 1e-3
    assert abs(st.force_true_n.mean() - 20.0) < 0.01  # measured 1.3e-3 N
    assert tr.angle_violation.max() <= 1e-6 and tr.velocity_violation.max() <= 1e-6


def test_shipped_robot_defaults_and_overrides(tmp_path):
    th0 = "[0.0, -0.7853981633974483, 0.0, -2.356194490192345, 0.0, 1.5707963267948966, 0.7853981633974483]"
    sc = scenario_from_dict(tomllib.loads(scenario_doc(f'model = "panda"\ntheta0 = {th0}')))
    rb = sc.robot
    assert rb.end_effector == "panda_hand_tcp" and rb.urdf == str(ROBOTS["panda"].path)
    np.testing.assert_array_equal(rb.theta_min, [-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])
    np.testing.assert_array_equal(rb.dtheta_max, [2.175] * 4 + [2.61] * 3)
    np.testing.assert_array_equal(params_estimate(sc), true_params(sc))  # kinematic_error 0
    over = scenario_from_dict(tomllib.loads(scenario_doc(
        f'model = "panda"\ntheta0 = {th0}\ndtheta_min = [-1.0, -1, -1, -1, -1, -1, -1]\n'
        'dtheta_max = [1.0, 1, 1, 1, 1, 1, 1]\ntool_offset = [0.0, 0.0, 0.05]\n'
        'base_position = [0.1, 0.0, 0.0]\nbase_rpy = [0.0, 0.0, 1.5707963267948966]')))
    np.testing.assert_array_equal(over.robot.dtheta_max, np.ones(7))
    rob = robot_model(over)
    assert isinstance(rob, UrdfRobot) and rob.limits.dtheta_min[0] == -1.0
    base = robot_model(sc)
    p0 = base.pose(sc.robot.theta0, base.true_params).position
    p1 = rob.pose(over.robot.theta0, rob.true_params).position
    # yaw +90°: (x, y) → (−y, x), then +0.1 in x; the tool 5 cm further down
    np.testing.assert_allclose(p1, [0.1 - p0[1], p0[0], p0[2] - 0.05], atol=1e-12)


def test_chapter_scenarios_keep_the_dh_arm():
    for name in ("circle", "rhodonea", "fixed-points", "fixed-point-pjmi", "fixed-point-pjmi-neg"):
        sc = load_scenario(name)
        assert sc.robot.model == "iiwa-dh" and sc.robot.urdf is None
        assert sc.robot.param_names == ("D1", "D3", "D5", "D7")
        np.testing.assert_array_equal(params_estimate(sc), sc.robot.lengths_estimate)
        np.testing.assert_array_equal(params_range(sc), [[0.05] * 4, [1.0] * 4])


def test_shipped_robot_scenarios_start_16mm_above_the_plane_tool_down():
    for name, robot in (("iiwa14-circle", "iiwa14"), ("panda-circle", "panda"), ("ur5e-circle", "ur5e")):
        sc = load_scenario(name)
        assert sc.robot.model == robot and sc.robot.n == ROBOTS[robot].dof
        rob = robot_model(sc)
        P = rob.pose(sc.robot.theta0, true_params(sc))
        np.testing.assert_allclose(P.rotation[:, 2], [0, 0, -1], atol=1e-9)
        np.testing.assert_allclose(P.position[2] - sc.surface.point[2], 0.016, atol=1e-12)
        xd = np.zeros(3)
        sc.path.evaluate(0.0, xd, np.zeros(3))
        np.testing.assert_allclose(xd[:2], P.position[:2], atol=1e-12)
        assert sc.robot.kinematic_error == 0.01
        assert np.abs(params_estimate(sc) - true_params(sc)).max() == pytest.approx(0.01)
        assert sc.surface.stiffness_estimate != sc.surface.stiffness


# -- errors -----------------------------------------------------------------------------

def test_missing_urdf_file(tmp_path):
    err = _error(tmp_path, ur5_doc(urdf=str(tmp_path / "nope.urdf")))
    assert err.key == "robot.urdf" and "no such URDF file" in err.problem


def test_malformed_urdf(tmp_path):
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='a'></robot")
    err = _error(tmp_path, ur5_doc(urdf=str(bad)))
    assert err.key == "robot.urdf" and "malformed URDF" in err.problem


def test_unknown_end_effector(tmp_path):
    err = _error(tmp_path, scenario_doc(f'model = "urdf"\nurdf = "{ERD_UR5}"\nend_effector = "flange9"\n'
                                f"theta0 = {UR5_THETA0!r}"))
    assert err.key == "robot.end_effector" and "no frame 'flange9'" in err.problem
    assert "wrist_3_link" in err.problem  # lists the links


def test_theta0_wrong_length_names_the_chain(tmp_path):
    err = _error(tmp_path, ur5_doc(theta0=UR5_THETA0 + [0.0]))
    assert err.key == "robot.theta0"
    assert "must have 6 entries" in err.problem and "shoulder_pan_joint" in err.problem
    assert "wrist_3_joint" in err.problem and "got 7" in err.problem


def test_theta0_outside_limits(tmp_path):
    err = _error(tmp_path, ur5_doc(theta0=[0.0, -1.9, 3.5, -1.57, -1.57, 0.0]))
    assert err.key == "robot.theta0" and "elbow_joint" in err.problem and "outside" in err.problem


def test_lengths_only_with_the_dh_arm(tmp_path):
    for k in ("lengths", "lengths_estimate"):
        err = _error(tmp_path, ur5_doc(f"{k} = [0.36, 0.42, 0.40, 0.26]"))
        assert err.key == f"robot.{k}" and "only with model = 'iiwa-dh'" in err.problem


def test_urdf_key_only_with_model_urdf_and_urdf_keys_not_with_dh(tmp_path):
    err = _error(tmp_path, scenario_doc(f'model = "ur5e"\nurdf = "{ERD_UR5}"\ntheta0 = {UR5_THETA0!r}'))
    assert err.key == "robot.urdf" and "only with model = 'urdf'" in err.problem
    chapter = open(_circle_path()).read()
    err = _error(tmp_path, chapter.replace("[robot]\n", "[robot]\nkinematic_error = 0.01\n"))
    assert err.key == "robot.kinematic_error" and "iiwa-dh" in err.problem
    err = _error(tmp_path, scenario_doc(f'model = "urdf"\nurdf = "{ERD_UR5}"\ntheta0 = {UR5_THETA0!r}'))
    assert err.key == "robot.end_effector" and "missing required key" in err.problem
    err = _error(tmp_path, scenario_doc('model = "kuka"\ntheta0 = [0.0]'))
    assert err.key == "robot.model" and "'iiwa14'" in err.problem


def _circle_path():
    from importlib import resources
    return str(resources.files("forceqp.scenario.shipped").joinpath("circle.toml"))


def test_unsupported_joint_type_in_the_chain(tmp_path):
    for kind in ("floating", "planar"):
        u = tmp_path / f"{kind}.urdf"
        u.write_text(f"""<robot name="r"><link name="a"/><link name="b"/><link name="c"/>
<joint name="j0" type="{kind}"><parent link="a"/><child link="b"/></joint>
<joint name="j1" type="revolute"><parent link="b"/><child link="c"/><axis xyz="0 0 1"/>
<limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>""")
        err = _error(tmp_path, scenario_doc(f'model = "urdf"\nurdf = "{u}"\nend_effector = "c"\ntheta0 = [0.0]'))
        assert err.key == "robot.urdf" and "'j0'" in err.problem and "only revolute" in err.problem


def test_joint_without_velocity_limit_needs_an_override(tmp_path):
    u = tmp_path / "c.urdf"
    u.write_text("""<robot name="r"><link name="a"/><link name="b"/><link name="c"/>
<joint name="wheel" type="continuous"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/></joint>
<joint name="arm" type="revolute"><parent link="b"/><child link="c"/><origin xyz="0.3 0 0"/>
<axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>""")
    body = f'model = "urdf"\nurdf = "{u}"\nend_effector = "c"\ntheta0 = [0.0, 0.0]\n'
    err = _error(tmp_path, scenario_doc(body))
    assert err.key == "robot.dtheta_max" and "wheel" in err.problem and "arm" not in err.problem
    sc = load_scenario(str(_write(tmp_path, scenario_doc(body + "dtheta_min = [-2.0, -1.0]\ndtheta_max = [2.0, 1.0]"),
                                  "ok.toml")))
    assert sc.robot.theta_min[0] == -math.inf and sc.robot.theta_max[0] == math.inf
    np.testing.assert_array_equal(sc.robot.dtheta_max, [2.0, 1.0])


def test_gamma_a_has_one_entry_per_parameter_and_ranges_hold(tmp_path):
    err = _error(tmp_path, ur5_doc() + "[controller]\ngamma_a = [100.0, 100.0, 100.0, 100.0]\n")
    assert err.key == "controller.gamma_a" and "must have 8 entries" in err.problem
    err = _error(tmp_path, ur5_doc("kinematic_error = 0.1"))
    assert err.key == "robot.kinematic_error" and "outside its projection range" in err.problem
