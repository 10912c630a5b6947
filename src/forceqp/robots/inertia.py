"""Inertial parameters for the chapter's D-H iiwa (:mod:`forceqp.robots.dh`), taken from
the KUKA LBR iiwa 14 R820.

Source: the link masses, centres of mass and principal inertias of Drake's
``manipulation/models/iiwa_description/urdf/iiwa14_spheres_dense_collision.urdf`` (v1.27.0), as
carried (unchanged) in MuJoCo Menagerie's ``kuka_iiwa_14/iiwa14.xml`` (BSD-3-Clause). Each
link's values are given in that model's link frame; the link frames are placed by the
``pos``/``quat`` chain of the same file (:data:`IIWA14_CHAIN`).

Mapping onto the D-H model: D1 = 0.36, D3 = 0.42, D5 = 0.40 m are the iiwa 14's joint spacings,
so at θ = 0 both chains stand straight up with the same joint-axis lines once the iiwa 14's base
is yawed like the D-H base (−π/2 about z; joint 4's axis then points the other way, a sign
convention that does not move the link). The transform X_i from D-H joint frame i to the
iiwa 14's link frame i is read off at θ = 0,

    X_i = (⁰M_i^DH)⁻¹ · ⁰M_i^iiwa14,

and link i's inertia is moved by it into the D-H joint frame. :func:`check_axes` verifies that
both joint-i axes are the same line at θ = 0, which makes X_i a constant of the link. The
chapter's D7 = 0.26 m is the flange plus a tool; the tool is taken massless, so the arm's
inertia beyond link 7 is the iiwa 14's link 7 alone. No base inertia (the base is fixed).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .dh import BASE_YAW, build_model

#: Per link 1..7: (pos of the link frame in its parent (m), quat (w, x, y, z) in its parent,
#: mass (kg), centre of mass in the link frame (m), principal inertia about it (kg·m²), the
#: principal axes being the link frame's).
IIWA14_CHAIN = (
    ((0.0, 0.0, 0.1575), (1.0, 0.0, 0.0, 0.0), 5.76, (0.0, -0.03, 0.12), (0.0333, 0.033, 0.0123)),
    ((0.0, 0.0, 0.2025), (0.0, 0.0, 1.0, 1.0), 6.35, (0.0003, 0.059, 0.042), (0.0305, 0.0304, 0.011)),
    ((0.0, 0.2045, 0.0), (0.0, 0.0, 1.0, 1.0), 3.5, (0.0, 0.03, 0.13), (0.025, 0.0238, 0.0076)),
    ((0.0, 0.0, 0.2155), (1.0, 1.0, 0.0, 0.0), 3.5, (0.0, 0.067, 0.034), (0.017, 0.0164, 0.006)),
    ((0.0, 0.1845, 0.0), (0.0, 0.0, 1.0, 1.0), 3.5, (0.0001, 0.021, 0.076), (0.01, 0.0087, 0.00449)),
    ((0.0, 0.0, 0.2155), (1.0, 1.0, 0.0, 0.0), 1.8, (0.0, 0.0006, 0.0004), (0.0049, 0.0047, 0.0036)),
    ((0.0, 0.081, 0.0), (0.0, 0.0, 1.0, 1.0), 1.2, (0.0, 0.0, 0.02), (0.001, 0.001, 0.001)),
)


def _rot(quat) -> np.ndarray:
    w, x, y, z = np.asarray(quat, float) / np.linalg.norm(quat)
    return pin.Quaternion(w, x, y, z).toRotationMatrix()


def iiwa14_link_frames() -> list[pin.SE3]:
    """World poses of the iiwa 14's link frames 1..7 at θ = 0 (each joint about its link z), its
    base yawed by the D-H model's base yaw −π/2 (a rotation about gravity: no dynamic effect)."""
    out, M = [], pin.SE3(pin.utils.rpyToMatrix(0.0, 0.0, BASE_YAW), np.zeros(3))
    for pos, quat, *_ in IIWA14_CHAIN:
        M = M * pin.SE3(_rot(quat), np.array(pos, float))
        out.append(M)
    return out


def check_axes(model: pin.Model, tol: float = 1e-9) -> float:
    """Largest distance (m, or sine of angle) between joint i's axis line in the D-H model and in
    the iiwa 14 chain at θ = 0; raises ValueError above ``tol``."""
    data = model.createData()
    pin.forwardKinematics(model, data, pin.neutral(model))
    worst = 0.0
    for i, Mi in enumerate(iiwa14_link_frames(), start=1):
        a_dh, o_dh = data.oMi[i].rotation[:, 2], data.oMi[i].translation
        a_k, o_k = Mi.rotation[:, 2], Mi.translation
        worst = max(worst, float(np.linalg.norm(np.cross(a_dh, a_k))),
                    float(np.linalg.norm(np.cross(o_k - o_dh, a_dh))))
    if worst > tol:
        raise ValueError(f"D-H and iiwa 14 joint axes differ by {worst:.3g} at θ = 0")
    return worst


def iiwa_dh_dynamic_model(lengths: np.ndarray) -> pin.Model:
    """:func:`~forceqp.robots.iiwa_dh.build_model` with the iiwa 14's link inertias attached
    (module docstring); joint 7 carries link 7 only (massless tool)."""
    model = build_model(np.asarray(lengths, float))
    check_axes(model, tol=1e-6)
    data = model.createData()
    pin.forwardKinematics(model, data, pin.neutral(model))
    for i, (Mi, (_, _, mass, com, principal)) in enumerate(
            zip(iiwa14_link_frames(), IIWA14_CHAIN), start=1):
        X = data.oMi[i].inverse() * Mi
        link = pin.Inertia(mass, np.array(com, float), np.diag(np.array(principal, float)))
        model.inertias[i] = X.act(link)
    return model
