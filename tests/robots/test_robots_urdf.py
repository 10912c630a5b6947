"""URDF robots (forceqp.robots.urdf): kinematics against Pinocchio's own full model and finite
differences, the regressor identity J_pos ω = Y p, the iiwa14 against the chapter's D-H arm,
locked fingers, continuous and prismatic joints, what the regressor can identify, and the
escape box with unbounded joints."""

from __future__ import annotations

import math
from importlib import metadata

import numpy as np
import pinocchio as pin
import pytest

from forceqp.control.bounds import escape_velocity_bounds
from forceqp.scenario.build import robot_model
from forceqp.robots import ROBOTS, IiwaKinematics, UrdfRobot, shipped
from forceqp.scenario import load_scenario

#: example-robot-data (a test extra) ships its URDFs under the cmeel prefix.
ERD = metadata.distribution("example-robot-data").locate_file(
    "cmeel.prefix/share/example-robot-data/robots")
ERD_PANDA = str(ERD / "panda_description/urdf/panda.urdf")
ERD_UR5 = str(ERD / "ur_description/urdf/ur5_robot.urdf")

TINY = """<?xml version="1.0"?>
<robot name="tiny">
  <link name="base"/><link name="l1"/><link name="l2"/><link name="l3"/><link name="tip"/>
  <link name="side"/>
  <joint name="spin" type="continuous">
    <parent link="base"/><child link="l1"/><origin xyz="0.05 0 0.3" rpy="0 0 0"/><axis xyz="0 0 1"/>
    {spin_limit}
  </joint>
  <joint name="slide" type="prismatic">
    <parent link="l1"/><child link="l2"/><origin xyz="0 0.1 0.2" rpy="0.3 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-0.2" upper="0.3" effort="10" velocity="0.5"/>
  </joint>
  <joint name="bend" type="revolute">
    <parent link="l2"/><child link="l3"/><origin xyz="0.25 0 0" rpy="0 0.4 0"/><axis xyz="0 0.6 0.8"/>
    <limit lower="-2" upper="2" effort="10" velocity="1.5"/>
  </joint>
  <joint name="tip_fixed" type="fixed">
    <parent link="l3"/><child link="tip"/><origin xyz="0.1 0 0.05" rpy="0 0 0.2"/>
  </joint>
  <joint name="aside" type="revolute">
    <parent link="l1"/><child link="side"/><origin xyz="0 0 0.1"/><axis xyz="1 0 0"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/>
  </joint>
</robot>
"""
SPIN_LIMIT = '<limit effort="10" velocity="2.0"/>'


@pytest.fixture(scope="module")
def tiny_path(tmp_path_factory):
    p = tmp_path_factory.mktemp("tiny") / "tiny.urdf"
    p.write_text(TINY.format(spin_limit=SPIN_LIMIT))
    return p


def _cases(tiny):
    out = [(r.name, r.path, r.end_effector, (0.01, -0.02, 0.03)) for r in shipped() if r.file]
    out += [("erd-panda", ERD_PANDA, "panda_hand_tcp", (0.0, 0.0, 0.02)),
            ("erd-ur5", ERD_UR5, "tool0", (0.0, 0.0, 0.05)),
            ("tiny", tiny, "tip", (0.02, 0.01, 0.0))]
    return out


def _oracle(path, ee, tool, base_pos, base_rpy, names, theta, params=None, chain=None):
    """Tool point, rotation and 6×n world-aligned Jacobian from Pinocchio's FULL model (other
    joints at 0), with the placements' learnable components replaced by ``params``."""
    full = pin.buildModelFromUrdf(str(path))
    if params is not None:  # rebuild-style oracle: write p into the full model's placements
        _write_params(full, ee, chain, params)
    data = full.createData()
    fid = full.getFrameId(ee)
    q = pin.neutral(full)
    ids = [full.getJointId(nm) for nm in names]
    scale = {}
    if params is not None:  # a prismatic joint's scale multiplies its displacement
        scale = {nm[:-6]: params[k] for k, nm in enumerate(chain.param_names) if nm.endswith(".scale")}
    for nm, th, j in zip(names, theta, ids):
        th = th * scale.get(nm, 1.0)
        jm = full.joints[j]
        if jm.nq == 2:
            q[jm.idx_q], q[jm.idx_q + 1] = math.cos(th), math.sin(th)
        else:
            q[jm.idx_q] = th
    pin.computeJointJacobians(full, data, q)
    pin.updateFramePlacements(full, data)
    M = data.oMf[fid]
    tool_w = M.rotation @ np.asarray(tool, float)
    if params is not None and chain is not None:
        tool_w = np.zeros(3)  # the tool point's components are in the frame placement already
    J = pin.getFrameJacobian(full, data, fid, pin.LOCAL_WORLD_ALIGNED)
    Jl = J[:3] - np.cross(tool_w, J[3:].T).T
    Rb = pin.rpy.rpyToMatrix(*base_rpy)
    cols = [full.joints[j].idx_v for j in ids]
    x = np.asarray(base_pos) + Rb @ (M.translation + tool_w)
    return x, Rb @ M.rotation, np.vstack([Rb @ Jl, Rb @ J[3:]])[:, cols]


def _write_params(full, ee, chain, params):
    """Put p into the full model: joint placement components, and the end-effector frame's
    translation set to the tool point (its rotation kept)."""
    for k, name in enumerate(chain.param_names):
        owner, comp = name.rsplit(".", 1)
        if owner == "tool" or comp == "scale":
            continue
        j = full.getJointId(owner)
        M = full.jointPlacements[j]
        t = M.translation.copy()
        t["xyz".index(comp)] = params[k]
        full.jointPlacements[j] = pin.SE3(M.rotation, t)
    fid = full.getFrameId(ee)
    f = full.frames[fid]
    t = np.zeros(3)
    for k, name in enumerate(chain.param_names):
        if name.startswith("tool."):
            t["xyz".index(name[-1])] = params[k]
    # the frame's placement is relative to its parent joint in the full model too
    f.placement = pin.SE3(f.placement.rotation, t)
    full.frames[fid] = f


@pytest.mark.parametrize("idx", range(6))
def test_pose_and_jacobian_equal_pinocchio_full_model(idx, tiny_path):
    name, path, ee, tool = _cases(tiny_path)[idx]
    base_pos, base_rpy = (0.1, -0.2, 0.3), (0.2, -0.1, 0.7)
    rob = UrdfRobot(path, ee, tool, base_pos, base_rpy)
    rng = np.random.default_rng(idx)
    for _ in range(20):
        th = rng.uniform(-1.5, 1.5, rob.n)
        x, R, J = _oracle(path, ee, tool, base_pos, base_rpy, rob.joint_names, th)
        rob.update(th)
        np.testing.assert_allclose(rob.position_at(rob.true_params), x, atol=1e-12, rtol=0)
        np.testing.assert_allclose(rob.rotation(), R, atol=1e-12, rtol=0)
        np.testing.assert_allclose(rob.jacobian_at(rob.true_params), J, atol=1e-12, rtol=0)


@pytest.mark.parametrize("idx", range(6))
def test_any_params_without_rebuild_equal_a_rebuilt_model(idx, tiny_path):
    """x(θ, p̂) and J(θ, p̂) for p̂ ≠ p equal Pinocchio on a model whose placements hold p̂."""
    name, path, ee, tool = _cases(tiny_path)[idx]
    rob = UrdfRobot(path, ee, tool)
    rng = np.random.default_rng(10 + idx)
    for _ in range(5):
        p = rob.true_params + np.where(np.array(rob.chain.param_kind) == "length",
                                       rng.uniform(-0.03, 0.03, rob.n_params), 0.0)
        th = rng.uniform(-1.5, 1.5, rob.n)
        x, R, J = _oracle(path, ee, tool, (0, 0, 0), (0, 0, 0), rob.joint_names, th, p, rob.chain)
        rob.update(th)
        np.testing.assert_allclose(rob.position_at(p), x, atol=1e-12, rtol=0)
        np.testing.assert_allclose(rob.jacobian_at(p), J, atol=1e-12, rtol=0)


@pytest.mark.parametrize("idx", range(6))
def test_jacobian_finite_differences_and_regressor_identity(idx, tiny_path):
    name, path, ee, tool = _cases(tiny_path)[idx]
    rob = UrdfRobot(path, ee, tool, (0.3, 0.1, 0.0), (0.0, 0.2, -0.4))
    rng = np.random.default_rng(20 + idx)
    h = 1e-6
    for _ in range(10):
        th = rng.uniform(-1.5, 1.5, rob.n)
        p = rob.true_params * (1 + rng.uniform(-0.1, 0.1, rob.n_params))
        J = rob.jacobian(th, p)
        R0 = rob.pose(th, p).rotation
        fd = np.empty_like(J)
        for j in range(rob.n):
            e = np.zeros(rob.n)
            e[j] = h
            Pp, Pm = rob.pose(th + e, p), rob.pose(th - e, p)
            fd[:3, j] = (Pp.position - Pm.position) / (2 * h)
            fd[3:, j] = R0 @ (pin.log3(R0.T @ Pp.rotation) - pin.log3(R0.T @ Pm.rotation)) / (2 * h)
        np.testing.assert_allclose(J, fd, atol=1e-7, rtol=0)
        for _ in range(5):
            w = rng.normal(size=rob.n)
            rob.update(th)
            Y = rob.regressor(w)
            assert Y.shape == (3, rob.n_params)
            np.testing.assert_allclose(Y @ p, rob.jacobian_at(p, 3) @ w, atol=1e-12, rtol=0)


def test_iiwa14_reproduces_the_chapter_dh_arm():
    """iiwa14 + the chapter's base yaw (−π/2) and tool length (D7 = 0.126 + 0.134 m) is the D-H
    arm under the joint sign map θ_urdf = S θ_dh, S = diag(1, 1, 1, −1, 1, 1, 1)."""
    S = np.array([1, 1, 1, -1, 1, 1, 1.0])
    urdf = UrdfRobot(ROBOTS["iiwa14"].path, "iiwa_link_ee", (0, 0, 0.134), (0, 0, 0), (0, 0, -np.pi / 2))
    dh = IiwaKinematics()
    a = np.array([0.36, 0.42, 0.40, 0.26])
    rng = np.random.default_rng(5)
    for _ in range(100):
        th = rng.uniform(-2, 2, 7)
        P1, P2 = dh.pose(th, a), urdf.pose(S * th, urdf.true_params)
        np.testing.assert_allclose(P2.position, P1.position, atol=1e-12, rtol=0)
        np.testing.assert_allclose(P2.rotation, P1.rotation, atol=1e-12, rtol=0)
        np.testing.assert_allclose(urdf.jacobian(S * th, urdf.true_params) * S, dh.jacobian(th, a),
                                   atol=1e-12, rtol=0)


def test_iiwa14_scenario_with_chapter_limits_matches_circle_start(tmp_path):
    """Through the schema: model "iiwa14", the chapter's θ0 (sign-mapped), tool and yaw give
    the chapter circle's start pose."""
    ch = load_scenario("circle")
    S = np.array([1, 1, 1, -1, 1, 1, 1.0])
    toml = tmp_path / "iiwa14-chapter.toml"
    th0 = ", ".join(repr(float(v)) for v in S * ch.robot.theta0)
    toml.write_text(_chapter_like_text(th0))
    sc = load_scenario(str(toml))
    rob = robot_model(sc)
    dh = robot_model(ch)
    P1 = dh.pose(ch.robot.theta0, ch.robot.lengths)
    P2 = rob.pose(sc.robot.theta0, sc.robot.lengths)
    np.testing.assert_allclose(P2.position, P1.position, atol=1e-12, rtol=0)
    np.testing.assert_allclose(P2.rotation, P1.rotation, atol=1e-12, rtol=0)
    np.testing.assert_array_equal(rob.limits.theta_max, np.full(7, 2.0))
    np.testing.assert_array_equal(rob.limits.dtheta_min, np.full(7, -2.0))


def _chapter_like_text(theta0: str, robot_extra: str = "", model: str = "iiwa14") -> str:
    return f"""
name = "t"
duration = 0.05
dt = 0.001
task = "pose"
[robot]
model = "{model}"
tool_offset = [0.0, 0.0, 0.134]
base_rpy = [0.0, 0.0, {-np.pi / 2!r}]
theta0 = [{theta0}]
theta_min = [-2.0, -2.0, -2.0, -2.0, -2.0, -2.0, -2.0]
theta_max = [2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0]
dtheta_min = [-2.0, -2.0, -2.0, -2.0, -2.0, -2.0, -2.0]
dtheta_max = [2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0]
{robot_extra}
[surface]
point = [0.0, 0.0, 0.094]
normal = [0.0, 0.0, 1.0]
stiffness = 5000.0
damping = 20.0
[path]
type = "circle"
center = [-0.1, -0.6, 0.094]
radius = 0.1
omega = 0.5
u = [1.0, 0.0, 0.0]
v = [0.0, -1.0, 0.0]
[force]
type = "constant"
value = 20.0
"""


def test_locked_fingers_and_the_shipped_panda_agree_with_example_robot_data():
    erd = UrdfRobot(ERD_PANDA, "panda_hand_tcp")
    ours = UrdfRobot(ROBOTS["panda"].path, "panda_hand_tcp")
    assert erd.joint_names == tuple(f"panda_joint{i}" for i in range(1, 8))  # fingers locked
    assert erd.n == 7 and ours.n == 7
    full = pin.buildModelFromUrdf(ERD_PANDA)
    assert full.nq == 9  # the file has the two finger joints
    np.testing.assert_array_equal(erd.limits.theta_min, ours.limits.theta_min)
    np.testing.assert_array_equal(erd.limits.dtheta_max, ours.limits.dtheta_max)
    rng = np.random.default_rng(6)
    for _ in range(50):
        th = rng.uniform(-1.7, 1.7, 7)
        P1, P2 = erd.pose(th, erd.true_params), ours.pose(th, ours.true_params)
        np.testing.assert_allclose(P1.position, P2.position, atol=1e-9, rtol=0)
        np.testing.assert_allclose(P1.rotation, P2.rotation, atol=1e-9, rtol=0)


def test_shipped_registry_literal():
    assert [(r.name, r.dof, r.end_effector) for r in shipped()] == [
        ("iiwa-dh", 7, "tool"), ("iiwa14", 7, "iiwa_link_ee"), ("panda", 7, "panda_hand_tcp"),
        ("ur5e", 6, "tool0")]
    for r in shipped():
        if r.file:
            assert r.path.is_file()
            assert UrdfRobot(r.path, r.end_effector).n == r.dof


def test_ur5e_against_the_published_dh_product():
    """The shipped UR5e equals the standard D-H product of UR's published table."""
    d = [0.1625, 0, 0, 0.1333, 0.0997, 0.0996]
    a = [0, -0.425, -0.3922, 0, 0, 0]
    al = [np.pi / 2, 0, 0, np.pi / 2, -np.pi / 2, 0]
    rob = UrdfRobot(ROBOTS["ur5e"].path, "tool0")
    rng = np.random.default_rng(8)
    for _ in range(30):
        th = rng.uniform(-3, 3, 6)
        T = np.eye(4)
        for i in range(6):
            c, s, ca, sa = np.cos(th[i]), np.sin(th[i]), np.cos(al[i]), np.sin(al[i])
            T = T @ np.array([[c, -s * ca, s * sa, a[i] * c], [s, c * ca, -c * sa, a[i] * s],
                              [0, sa, ca, d[i]], [0, 0, 0, 1]])
        P = rob.pose(th, rob.true_params)
        np.testing.assert_allclose(P.position, T[:3, 3], atol=1e-12, rtol=0)
        np.testing.assert_allclose(P.rotation, T[:3, :3], atol=1e-12, rtol=0)


def _stacked_rank(rob, seed=0, samples=100):
    rng = np.random.default_rng(seed)
    Ys = []
    for _ in range(samples):
        rob.update(rng.uniform(-2, 2, rob.n))
        Ys.append(rob.regressor(rng.normal(size=rob.n)).copy())
    Y = np.vstack(Ys)
    s = np.linalg.svd(Y, compute_uv=False)
    never = [rob.param_names[k] for k in range(rob.n_params) if np.abs(Y[:, k]).max() < 1e-14]
    return int((s > 1e-9 * s[0]).sum()), never


def test_identifiable_parameter_counts():
    """iiwa14: only D3, D5, D7 (rank 3), D1 never; panda and UR5e: all but the d1 offset."""
    cases = {"iiwa14": (3, ["iiwa_joint_1.z", "iiwa_joint_2.z"]),
             "panda": (6, ["panda_joint1.z"]),
             "ur5e": (5, ["shoulder_lift_joint.z"])}
    for name, (rank, never) in cases.items():
        rob = UrdfRobot(ROBOTS[name].path, ROBOTS[name].end_effector)
        assert _stacked_rank(rob) == (rank, never), name
    # the iiwa14's identifiable combinations are the D-H sums: a change along j3.y − j4.z is invisible
    rob = UrdfRobot(ROBOTS["iiwa14"].path, "iiwa_link_ee")
    dp = np.zeros(rob.n_params)
    dp[rob.param_names.index("iiwa_joint_3.y")] = 0.01
    dp[rob.param_names.index("iiwa_joint_4.z")] = -0.01
    rng = np.random.default_rng(1)
    for _ in range(20):
        rob.update(rng.uniform(-2, 2, 7))
        assert np.abs(rob.regressor(rng.normal(size=7)) @ dp).max() < 1e-15


def test_continuous_and_prismatic_joints(tiny_path):
    rob = UrdfRobot(tiny_path, "tip")
    assert rob.joint_names == ("spin", "slide", "bend")  # "aside" does not move the tip: locked
    assert rob.limits.theta_min[0] == -math.inf and rob.limits.theta_max[0] == math.inf
    np.testing.assert_array_equal(rob.limits.dtheta_max, [2.0, 0.5, 1.5])
    np.testing.assert_array_equal(rob.limits.theta_min[1:], [-0.2, -2.0])
    assert "slide.scale" in rob.param_names
    assert rob.true_params[rob.param_names.index("slide.scale")] == 1.0
    # the continuous joint is periodic, not clipped: θ and θ + 2π give the same pose
    th = np.array([0.4, 0.1, 0.3])
    P1 = rob.pose(th, rob.true_params)
    P2 = rob.pose(th + [2 * np.pi, 0, 0], rob.true_params)
    np.testing.assert_allclose(P1.position, P2.position, atol=1e-12)
    # the box of an unbounded joint is the velocity box alone, wherever θ is
    lb, ub = escape_velocity_bounds(np.array([1e6, 0.0, 0.0]), rob.limits.theta_min,
                                    rob.limits.theta_max, rob.limits.dtheta_min,
                                    rob.limits.dtheta_max, 8.0)
    assert (lb[0], ub[0]) == (-2.0, 2.0)
    assert np.all(np.isfinite(lb)) and np.all(np.isfinite(ub))


def test_escape_box_with_infinite_limits_matches_velocity_limits():
    inf = math.inf
    theta = np.array([0.0, -50.0, 50.0, 1.9])
    lb, ub = escape_velocity_bounds(theta, [-inf, -inf, -1.0, 0.5], [inf, inf, inf, 2.0],
                                    [-1.0, -2.0, -3.0, -4.0], [1.0, 2.0, 3.0, 4.0], 8.0)
    np.testing.assert_array_equal(lb, [-1.0, -2.0, -3.0, -4.0])
    np.testing.assert_allclose(ub, [1.0, 2.0, 3.0, 8.0 * (2.0 - 1.9)], rtol=0, atol=1e-15)


def test_update_is_deterministic_and_views_stay_consistent():
    """Interleaved updates of two models of one file do not share state."""
    r = ROBOTS["panda"]
    a, b = UrdfRobot(r.path, r.end_effector), UrdfRobot(r.path, r.end_effector)
    t1, t2 = np.full(7, 0.3), np.full(7, -0.4)
    a.update(t1)
    b.update(t2)
    x1 = a.position_at(a.true_params).copy()
    a.update(t1)
    np.testing.assert_array_equal(a.position_at(a.true_params), x1)
    x_ref, _, _ = _oracle(r.path, r.end_effector, (0, 0, 0), (0, 0, 0), (0, 0, 0), a.joint_names, t1)
    np.testing.assert_allclose(x1, x_ref, atol=1e-12)


def test_copying_path_equals_the_zero_copy_view():
    """The per-update copy used when Pinocchio's rotations are not one strided block gives the
    same numbers as the zero-copy view."""
    r = ROBOTS["ur5e"]
    a, b = UrdfRobot(r.path, r.end_effector), UrdfRobot(r.path, r.end_effector)
    assert a._Rj_view is not None
    b._Rj_view = None
    b._Rj = np.zeros((b.n + 1, 3, 3))
    rng = np.random.default_rng(3)
    for _ in range(10):
        th = rng.uniform(-3, 3, 6)
        np.testing.assert_array_equal(a.jacobian(th, a.true_params), b.jacobian(th, b.true_params))


def test_parameter_law_for_any_count_is_the_exact_flow():
    """(3.11d) with 9 parameters and per-parameter bounds (some negative) equals the exact
    solution of the linear ODE dâ/dt = −ΓYᵀ(Yâ − ẋ) (scipy's expm), and projects per entry."""
    from scipy.linalg import expm

    from forceqp.adaptation import LengthAdaptation

    rng = np.random.default_rng(4)
    m = 9
    a0 = rng.uniform(-0.5, 0.5, m)
    gamma = rng.uniform(50, 150, m)
    Y = rng.normal(size=(3, m)) * 0.3
    xdot = rng.normal(size=3) * 0.05
    dt = 0.01
    law = LengthAdaptation(a0, gamma, np.vstack([np.full(m, -10.0), np.full(m, 10.0)]))
    law.update(Y, xdot, dt)
    G = np.diag(gamma)
    A = np.zeros((m + 1, m + 1))
    A[:m, :m] = -G @ Y.T @ Y
    A[:m, m] = G @ Y.T @ xdot
    exact = (expm(A * dt) @ np.append(a0, 1.0))[:m]
    np.testing.assert_allclose(law.a, exact, atol=1e-12, rtol=0)
    # per-entry projection: entry 0 held in [-0.2, -0.1], entry 1 in [0.1, 0.2]
    lo, hi = np.full(m, -10.0), np.full(m, 10.0)
    lo[0], hi[0], lo[1], hi[1] = -0.2, -0.1, 0.1, 0.2
    law = LengthAdaptation(np.zeros(m), gamma, np.vstack([lo, hi]))
    assert law.a[0] == -0.1 and law.a[1] == 0.1
    for _ in range(20):  # steps that push the estimate around stay inside each entry's own box
        law.update(rng.normal(size=(3, m)), rng.normal(size=3), dt)
        assert np.all(law.a >= lo) and np.all(law.a <= hi)
    assert 0.1 <= law.a[1] <= 0.2 and -0.2 <= law.a[0] <= -0.1
    with pytest.raises(ValueError):
        LengthAdaptation(np.zeros(m), np.ones(4), [0.05, 1.0])
