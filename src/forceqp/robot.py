"""Kinematics of the 7-DOF KUKA LBR iiwa with learnable link lengths (Pinocchio).

Convention (NOTES.md): standard D-H, ``T_i = Rz(θ_i) · Tz(d_i) · Rx(α_i)``, all ``a_i = 0``,
``d = [D1, 0, D3, 0, D5, 0, D7]``, ``α = [−π/2, +π/2, −π/2, +π/2, −π/2, +π/2, 0]``, and the
world pose of the first D-H frame is ``Rz(−π/2)``:

    world_T_tool(θ, a) = Rz(−π/2) · T_1(θ_1) ⋯ T_7(θ_7),     a = [D1, D3, D5, D7].

The rotation does not depend on a, and the position is linear in it (d_2 = d_4 = d_6 = 0):

    p(θ, a) = Σ_k a_k u_k(θ),      u_k = z-axis of the frame before segment k,

so ``J_pos(θ, a) = Σ_k a_k J_k(θ)`` with ``J_k = ∂u_k/∂θ``, and the kinematic regressor of
eq. (3.3) is ``Y(θ, ω) = [J_1 ω, …, J_4 ω]`` (3×4): ``J_pos(θ, a) ω = Y(θ, ω) a`` exactly.

:class:`IiwaKinematics` builds one Pinocchio model once, the *unit basis* model with
a = [1, 1, 1, 1] and a frame at the tip of each length segment; the tip of segment k sits at
Σ_{i≤k} u_i, so u_k and J_k are differences of consecutive tip frames. Evaluating the true
or the estimated arm is then a weighted sum with the length vector — never a model rebuild.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

N_JOINTS = 7
N_LENGTHS = 4
DH_ALPHA = np.array([-np.pi / 2, np.pi / 2, -np.pi / 2, np.pi / 2, -np.pi / 2, np.pi / 2, 0.0])
#: Index (0-based) of the joint whose D-H d parameter is length k: D1, D3, D5, D7.
LENGTH_JOINTS = (0, 2, 4, 6)
BASE_YAW = -np.pi / 2


def _rz(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rx(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def dh_d(lengths: np.ndarray) -> np.ndarray:
    """The seven D-H offsets d = [D1, 0, D3, 0, D5, 0, D7] from a = [D1, D3, D5, D7]."""
    d = np.zeros(N_JOINTS)
    d[list(LENGTH_JOINTS)] = np.asarray(lengths, dtype=float)
    return d


def build_model(lengths: np.ndarray) -> pin.Model:
    """A plain Pinocchio model of the arm for given lengths a (joints ``joint1..7``, frame ``tool``).

    Joint i rotates about the z-axis of D-H frame i−1; its placement in the parent joint frame
    is the fixed part ``Tz(d_{i−1}) Rx(α_{i−1})`` of the previous D-H transform (the base yaw
    for joint 1). The tool frame is ``Tz(d_7)`` in joint 7. Kinematics only: no inertias.
    """
    d = dh_d(lengths)
    model = pin.Model()
    model.name = "lbr_iiwa"
    parent = 0
    placement = pin.SE3(_rz(BASE_YAW), np.zeros(3))
    for i in range(N_JOINTS):
        parent = model.addJoint(parent, pin.JointModelRZ(), placement, f"joint{i + 1}")
        placement = pin.SE3(_rx(DH_ALPHA[i]), np.array([0.0, 0.0, d[i]]))
    model.addFrame(pin.Frame("tool", parent, placement, pin.FrameType.OP_FRAME))
    return model


@dataclass(frozen=True)
class Pose:
    """End-effector pose in the world frame: position (m) and rotation matrix."""

    position: np.ndarray
    rotation: np.ndarray


class IiwaKinematics:
    """Pose, 6×7 world-aligned Jacobian and regressor of the iiwa for any length vector a.

    Model and data are built once (Pinocchio's model/data split). :meth:`update` runs the one
    Pinocchio pass at θ and caches the unit-basis quantities; the ``*_at`` methods then
    combine them with a length vector at the cost of a few small matrix products, so the
    true arm (sensing) and the estimated arm (control) share one kinematics pass per step.
    """

    def __init__(self) -> None:
        model = build_model(np.ones(N_LENGTHS))
        # Frames at the tip of each length segment: joint (2k−1) placed Tz(1) in its frame.
        self._tip_ids = []
        for k, j in enumerate(LENGTH_JOINTS):
            frame = pin.Frame(
                f"tip{k + 1}", j + 1, pin.SE3(np.eye(3), np.array([0.0, 0.0, 1.0])),
                pin.FrameType.OP_FRAME,
            )
            self._tip_ids.append(model.addFrame(frame))
        self._tool_id = model.getFrameId("tool")
        self.model = model
        self.data = model.createData()
        self._theta = np.full(N_JOINTS, np.nan)
        # Caches filled by update(): U[:, k] = u_k (3×4), JK[k] = J_k (3×7), rotation, Jω (3×7).
        self._U = np.zeros((3, N_LENGTHS))
        self._JK = np.zeros((N_LENGTHS, 3, N_JOINTS))
        self._JK_flat = self._JK.reshape(N_LENGTHS, 3 * N_JOINTS)
        self._R = np.eye(3)
        self._J_ang = np.zeros((3, N_JOINTS))

    # -- one Pinocchio pass per configuration -------------------------------------------
    def update(self, theta: np.ndarray) -> None:
        """Run forward kinematics and joint Jacobians at θ (cached: a repeat θ is free)."""
        theta = np.asarray(theta, dtype=float)
        if np.array_equal(theta, self._theta):
            return
        model, data = self.model, self.data
        pin.computeJointJacobians(model, data, theta)
        pin.updateFramePlacements(model, data)
        prev_p = np.zeros(3)
        prev_j = np.zeros((3, N_JOINTS))
        for k, fid in enumerate(self._tip_ids):
            p = data.oMf[fid].translation
            jac = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)[:3]
            self._U[:, k] = p - prev_p
            self._JK[k] = jac - prev_j
            prev_p, prev_j = p, jac
        self._R = data.oMf[self._tool_id].rotation.copy()
        self._J_ang = pin.getFrameJacobian(model, data, self._tool_id, pin.LOCAL_WORLD_ALIGNED)[3:]
        self._theta = theta.copy()

    # -- combinations with a length vector ----------------------------------------------
    def position_at(self, lengths: np.ndarray) -> np.ndarray:
        """p(θ, a) = Σ_k a_k u_k(θ) (m) at the θ of the last :meth:`update`."""
        return self._U @ lengths

    def rotation(self) -> np.ndarray:
        """World rotation of the tool frame (independent of a)."""
        return self._R

    def jacobian_at(self, lengths: np.ndarray, rows: int = 6, out: np.ndarray | None = None) -> np.ndarray:
        """World-aligned Jacobian J(θ, a): rows 0–2 linear velocity, 3–5 angular velocity.

        ``rows=3`` returns the position rows only. ``out`` (rows×7) is written in place.
        """
        if out is None:
            out = np.empty((rows, N_JOINTS))
        out[:3] = (lengths @ self._JK_flat).reshape(3, N_JOINTS)
        if rows == 6:
            out[3:] = self._J_ang
        return out

    def regressor(self, omega: np.ndarray) -> np.ndarray:
        """Y(θ, ω) = [J_1 ω, …, J_4 ω] (3×4), eq. (3.3): J_pos(θ, a) ω = Y(θ, ω) a."""
        return (self._JK @ omega).T

    # -- convenience (allocating) API ---------------------------------------------------
    def pose(self, theta: np.ndarray, lengths: np.ndarray) -> Pose:
        """End-effector pose world_T_tool(θ, a)."""
        self.update(theta)
        return Pose(self.position_at(np.asarray(lengths, float)).copy(), self._R.copy())

    def jacobian(self, theta: np.ndarray, lengths: np.ndarray, rows: int = 6) -> np.ndarray:
        """J(θ, a), 6×7 (or 3×7 with ``rows=3``), world-aligned."""
        self.update(theta)
        return self.jacobian_at(np.asarray(lengths, float), rows)

    def regressor_at(self, theta: np.ndarray, omega: np.ndarray) -> np.ndarray:
        """Y(θ, ω), 3×4."""
        self.update(theta)
        return self.regressor(np.asarray(omega, float))
