"""The D-H geometry of the chapter's 7-DOF KUKA LBR iiwa (NOTES.md's convention).

Standard D-H, ``T_i = Rz(θ_i) · Tz(d_i) · Rx(α_i)``, all ``a_i = 0``,
``d = [D1, 0, D3, 0, D5, 0, D7]``, ``α = [−π/2, +π/2, −π/2, +π/2, −π/2, +π/2, 0]``, the world
pose of the first D-H frame ``Rz(−π/2)``. :func:`build_model` is the plain Pinocchio model of
it; the kinematics with learnable lengths are :mod:`forceqp.robots.iiwa_dh`, its inertias
:mod:`forceqp.robots.inertia`.
"""

from __future__ import annotations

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
