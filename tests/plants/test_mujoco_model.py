"""The MuJoCo model generated from a Pinocchio model (forceqp.plants.mujoco_model) against
Pinocchio itself (forward kinematics, CRBA) and, for the iiwa's inertias, against MuJoCo's own
compilation of the iiwa 14 numbers written as MJCF."""

from __future__ import annotations


import mujoco
import numpy as np
import pinocchio as pin
import pytest

from forceqp.plants import mujoco_model as mm
from forceqp.robots.inertia import IIWA14_CHAIN, check_axes, iiwa_dh_dynamic_model
from forceqp.robots.iiwa_dh import build_model
from support import continuous_ur5e_urdf, panda_arm

LENGTHS = np.array([0.36, 0.42, 0.40, 0.26])
THETA0 = np.array([0.0, np.pi / 3, 0.0, np.pi / 3, 0.0, np.pi / 3, 0.0])


def iiwa() -> tuple[pin.Model, int]:
    model = iiwa_dh_dynamic_model(LENGTHS)
    return model, model.getFrameId("tool")


def geometry(model: pin.Model, tool: int, theta0: np.ndarray) -> mm.PlantGeometry:
    kp, kv = mm.critically_damped_gains(model, theta0, 400.0)
    return mm.PlantGeometry(tool, np.array([0.3, 0.0, 0.1]), np.array([0.0, 0.0, 1.0]), 5000.0,
                            20.0, 0.3, 0.005, 0.05, 0.0005, True, theta0, kp, kv)


def shipped(name: str):
    """A shipped URDF robot's Pinocchio model as the physics plant builds it (base pose, true
    parameters, the controlled point as a frame)."""
    from forceqp.robots.registry import ROBOTS as SHIPPED_ROBOTS
    from forceqp.robots.urdf import TOOL_FRAME, UrdfRobot

    def make() -> tuple[pin.Model, int]:
        info = SHIPPED_ROBOTS[name]
        model = UrdfRobot(info.path, info.end_effector, base_rpy=(0.0, 0.0, 0.3)).pinocchio_model()
        return model, model.getFrameId(TOOL_FRAME)

    return make


def ur5e_continuous() -> tuple[pin.Model, int]:
    """The all-continuous UR5e: Pinocchio stores each joint as (cos θ, sin θ), MuJoCo as an
    unlimited hinge."""
    import tempfile

    from forceqp.robots.urdf import TOOL_FRAME, UrdfRobot

    model = UrdfRobot(*continuous_ur5e_urdf(tempfile.mkdtemp())).pinocchio_model()
    assert model.nq == 2 * model.nv  # every joint continuous
    return model, model.getFrameId(TOOL_FRAME)


ROBOTS = {"panda": panda_arm, "iiwa-dh": iiwa, "shipped-iiwa14": shipped("iiwa14"),
          "shipped-panda": shipped("panda"), "shipped-ur5e": shipped("ur5e"),
          "ur5e-continuous": ur5e_continuous}


def random_configs(model: pin.Model, count: int, seed: int = 1) -> np.ndarray:
    """Joint angles/positions θ (nv each, MuJoCo's qpos of the arm) within the model's limits
    (±2.5 where it has none; a continuous joint: ±π)."""
    rng = np.random.default_rng(seed)
    lo, hi = np.full(model.nv, -2.5), np.full(model.nv, 2.5)
    for j in range(1, model.njoints):
        jm = model.joints[j]
        if jm.nq == 2 and jm.nv == 1:
            lo[jm.idx_v], hi[jm.idx_v] = -np.pi, np.pi
        else:
            lo[jm.idx_v] = max(model.lowerPositionLimit[jm.idx_q], -2.5)
            hi[jm.idx_v] = min(model.upperPositionLimit[jm.idx_q], 2.5)
    return rng.uniform(lo, hi, size=(count, model.nv))


@pytest.mark.parametrize("robot", sorted(ROBOTS))
def test_forward_kinematics_equals_pinocchio(robot):
    model, tool = ROBOTS[robot]()
    q0 = random_configs(model, 1)[0]
    m = mm.build_mujoco_model(model, geometry(model, tool, q0))
    d = mujoco.MjData(m)
    data = model.createData()
    site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, mm.TOOL_SITE)
    worst = 0.0
    for theta in random_configs(model, 10):
        d.qpos[: model.nv] = theta
        mujoco.mj_kinematics(m, d)
        pin.framesForwardKinematics(model, data, mm.configuration(model, theta))
        for j in range(1, model.njoints):
            b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"link_{model.names[j]}")
            worst = max(worst, np.abs(d.xpos[b] - data.oMi[j].translation).max(),
                        np.abs(d.xmat[b].reshape(3, 3) - data.oMi[j].rotation).max())
        worst = max(worst, np.abs(d.site_xpos[site] - data.oMf[tool].translation).max(),
                    np.abs(d.site_xmat[site].reshape(3, 3) - data.oMf[tool].rotation).max())
    assert worst <= 1e-9


@pytest.mark.parametrize("robot", sorted(ROBOTS))
def test_mass_matrix_equals_crba(robot):
    model, tool = ROBOTS[robot]()
    m = mm.build_mujoco_model(model, geometry(model, tool, np.zeros(model.nv)))
    d = mujoco.MjData(m)
    data = model.createData()
    M = np.zeros((m.nv, m.nv))
    for theta in random_configs(model, 10, seed=2):
        d.qpos[: model.nv] = theta
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, M)
        Mp = pin.crba(model, data, mm.configuration(model, theta))
        Mp = np.triu(Mp) + np.triu(Mp, 1).T
        rel = np.abs(M[: model.nv, : model.nv] - Mp).max() / np.abs(Mp).max()
        assert rel <= 1e-6, rel
        # the arm and the sprung surface are separate trees
        assert np.all(M[: model.nv, model.nv:] == 0.0)


def test_joint_ranges_are_the_models_limits_in_radians():
    model, tool = panda_arm()
    m = mm.build_mujoco_model(model, geometry(model, tool, np.array(
        [0.0, -0.785398, 0.0, -2.356194, 0.0, 1.570796, 0.785398])))
    assert np.all(m.jnt_limited[:7] == 1)
    np.testing.assert_allclose(m.jnt_range[:7, 0], model.lowerPositionLimit, rtol=1e-12)
    np.testing.assert_allclose(m.jnt_range[:7, 1], model.upperPositionLimit, rtol=1e-12)
    # the D-H model has no limits (Pinocchio's ±DBL_MAX): unlimited hinges
    model, tool = iiwa()
    m = mm.build_mujoco_model(model, geometry(model, tool, THETA0))
    assert np.all(m.jnt_limited[:7] == 0)


def test_gravity_compensated_and_servo_gains():
    """gravcomp = 1 on every arm body: with gravity on, a servo holding θ at u = θ applies no torque
    and the arm's bias force is the Coriolis part only (zero at rest)."""
    model, tool = iiwa()
    m = mm.build_mujoco_model(model, geometry(model, tool, THETA0))
    d = mujoco.MjData(m)
    d.qpos[:7] = THETA0
    d.ctrl[:] = THETA0
    mujoco.mj_forward(m, d)
    assert np.abs(d.qacc[:7]).max() < 1e-9
    moving = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"link_{model.names[j]}")
              for j in range(1, model.njoints)]
    assert np.all(m.body_gravcomp[moving] == 1.0)
    # gains: k_p = M_ii(θ0) ω², k_v = 2 M_ii(θ0) ω, read back from the compiled actuators
    Mp = pin.crba(model, model.createData(), THETA0)
    np.testing.assert_allclose(m.actuator_gainprm[:, 0], np.diag(Mp) * 400.0**2, rtol=1e-12)
    np.testing.assert_allclose(-m.actuator_biasprm[:, 2], 2 * np.diag(Mp) * 400.0, rtol=1e-12)


def _iiwa14_mjcf() -> str:
    """The iiwa 14 chain (Drake's URDF numbers as in MuJoCo Menagerie's iiwa14.xml), written as
    MJCF by hand with its base yawed by −π/2 — MuJoCo's own compiler is the oracle here."""
    body = ""
    close = ""
    for i, (pos, quat, mass, com, diag) in enumerate(IIWA14_CHAIN, start=1):
        body += (f'<body name="l{i}" pos="{" ".join(map(str, pos))}" quat="{" ".join(map(str, quat))}">'
                 f'<inertial mass="{mass}" pos="{" ".join(map(str, com))}" '
                 f'diaginertia="{" ".join(map(str, diag))}"/><joint name="j{i}" axis="0 0 1"/>')
        close += "</body>"
    return (f'<mujoco><compiler angle="radian"/><worldbody><body name="base" euler="0 0 {-np.pi / 2!r}">'
            f"{body}{close}</body></worldbody></mujoco>")


def test_iiwa_inertias_match_the_iiwa14_model():
    """The D-H arm's mass matrix equals MuJoCo's compilation of the iiwa 14 MJCF, with joint 4's
    sign flipped (its axis points the other way in the D-H convention): M_DH(q) = S M(S q) S."""
    ref = mujoco.MjModel.from_xml_string(_iiwa14_mjcf())
    rd = mujoco.MjData(ref)
    model, tool = iiwa()
    m = mm.build_mujoco_model(model, geometry(model, tool, THETA0))
    d = mujoco.MjData(m)
    S = np.diag([1.0, 1.0, 1.0, -1.0, 1.0, 1.0, 1.0])
    M, Mr = np.zeros((m.nv, m.nv)), np.zeros((7, 7))
    for q in random_configs(model, 5, seed=3):
        d.qpos[:7] = q
        rd.qpos[:] = S @ q
        mujoco.mj_forward(m, d)
        mujoco.mj_forward(ref, rd)
        mujoco.mj_fullM(m, d, M)
        mujoco.mj_fullM(ref, rd, Mr)
        np.testing.assert_allclose(M[:7, :7], S @ Mr @ S, atol=1e-9 * np.abs(Mr).max())
    # total mass: the iiwa 14's seven moving links, a literal sum
    assert sum(model.inertias[j].mass for j in range(1, 8)) == pytest.approx(
        5.76 + 6.35 + 3.5 + 3.5 + 3.5 + 1.8 + 1.2, abs=1e-12)
    assert check_axes(build_model(LENGTHS)) <= 1e-9


def test_tool_sphere_lowest_point_is_the_tool_point():
    model, tool = iiwa()
    geo = geometry(model, tool, THETA0)
    m = mm.build_mujoco_model(model, geo)
    d = mujoco.MjData(m)
    d.qpos[:7] = THETA0
    mujoco.mj_kinematics(m, d)
    g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, mm.TOOL_GEOM)
    site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, mm.TOOL_SITE)
    lowest = d.geom_xpos[g] - geo.tool_radius * geo.plane_normal
    np.testing.assert_allclose(lowest, d.site_xpos[site], atol=1e-12)
    top = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, mm.SURFACE_GEOM)
    # the surface box's top face is the plane n·p = n·p0
    top_face = d.geom_xpos[top] + m.geom_size[top][2] * d.geom_xmat[top].reshape(3, 3)[:, 2]
    assert float(geo.plane_normal @ top_face) == pytest.approx(float(geo.plane_normal @ geo.plane_point), abs=1e-12)


def test_model_without_inertias_is_refused():
    model = build_model(LENGTHS)  # kinematics only
    with pytest.raises(mm.MujocoModelError, match="no inertial parameters"):
        mm.build_mujoco_model(model, geometry(iiwa()[0], model.getFrameId("tool"), THETA0))


def test_unsupported_joint_is_refused():
    model = pin.Model()
    j = model.addJoint(0, pin.JointModelSpherical(), pin.SE3.Identity(), "ball")
    model.appendBodyToJoint(j, pin.Inertia.FromSphere(1.0, 0.1), pin.SE3.Identity())
    model.addFrame(pin.Frame("tool", j, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
    geo = mm.PlantGeometry(model.getFrameId("tool"), np.zeros(3), np.array([0.0, 0.0, 1.0]), 1.0,
                           1.0, 0.0, 0.005, 0.05, 0.0005, True, pin.neutral(model), np.ones(3),
                           np.ones(3))
    with pytest.raises(mm.MujocoModelError, match="dofs"):
        mm.build_mujoco_model(model, geo)
