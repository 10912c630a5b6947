"""Kinematics of the 7-DOF KUKA LBR iiwa with learnable link lengths (Pinocchio).

Convention (NOTES.md): standard D-H, ``T_i = Rz(θ_i) · Tz(d_i) · Rx(α_i)``, all ``a_i = 0``,
``d = [D1, 0, D3, 0, D5, 0, D7]``, ``α = [−π/2, +π/2, −π/2, +π/2, −π/2, +π/2, 0]``, and the
world pose of the first D-H frame is ``Rz(−π/2)``:

    world_T_tool(θ, a) = Rz(−π/2) · T_1(θ_1) ⋯ T_7(θ_7),     a = [D1, D3, D5, D7].

The rotation does not depend on a, and the position is linear in it (d_2 = d_4 = d_6 = 0):

    p(θ, a) = Σ_k a_k u_k(θ),      u_k = z-axis of the frame before segment k,

so ``J_pos(θ, a) = Σ_k a_k J_k(θ)`` with ``J_k = ∂u_k/∂θ``, and the kinematic regressor of
eq. (3.3) is ``Y(θ, ω) = [J_1 ω, …, J_4 ω]`` (3×4): ``J_pos(θ, a) ω = Y(θ, ω) a`` exactly.

:class:`IiwaKinematics` builds one Pinocchio model once and evaluates u_k(θ) and J_k(θ) from
Pinocchio's joint axes at each θ. Evaluating the true or the estimated arm is then a weighted
sum with the length vector — never a model rebuild.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from numba import njit

from .base import JointLimits, RobotModel
from .dh import BASE_YAW, DH_ALPHA, LENGTH_JOINTS, N_JOINTS, N_LENGTHS, build_model, dh_d
from .inertia import iiwa_dh_dynamic_model

__all__ = ["IiwaKinematics", "BASE_YAW", "DH_ALPHA", "LENGTH_JOINTS", "N_JOINTS", "N_LENGTHS",
           "build_model", "dh_d"]

@njit(cache=True)
def _length_basis(J_world: np.ndarray, U: np.ndarray, JK: np.ndarray, J_ang: np.ndarray) -> None:
    """u_k = z_(2k−1) and J_k[:, j] = z_j × u_k for j < 2k−1 (zero otherwise), in place.

    ``J_world`` is Pinocchio's world-frame joint Jacobian; its angular rows are the axes z_j.
    """
    axes = J_world[3:]
    J_ang[:, :] = axes
    for k in range(N_LENGTHS):
        jk = 2 * k
        ux, uy, uz = axes[0, jk], axes[1, jk], axes[2, jk]
        U[0, k], U[1, k], U[2, k] = ux, uy, uz
        for j in range(N_JOINTS):
            if j < jk:
                zx, zy, zz = axes[0, j], axes[1, j], axes[2, j]
                JK[k, 0, j] = zy * uz - zz * uy
                JK[k, 1, j] = zz * ux - zx * uz
                JK[k, 2, j] = zx * uy - zy * ux
            else:
                JK[k, 0, j] = 0.0
                JK[k, 1, j] = 0.0
                JK[k, 2, j] = 0.0


@njit(cache=True)
def _position(U, lengths, out):
    """p = Σ_k a_k u_k."""
    for r in range(3):
        acc = 0.0
        for k in range(N_LENGTHS):
            acc += U[r, k] * lengths[k]
        out[r] = acc


@njit(cache=True)
def _jacobian(JK, J_ang, lengths, out):
    """J_pos = Σ_k a_k J_k (rows 0–2); the angular rows (3–5, if out has them) are the axes."""
    for r in range(3):
        for j in range(N_JOINTS):
            acc = 0.0
            for k in range(N_LENGTHS):
                acc += lengths[k] * JK[k, r, j]
            out[r, j] = acc
    if out.shape[0] == 6:
        for r in range(3):
            for j in range(N_JOINTS):
                out[3 + r, j] = J_ang[r, j]


@njit(cache=True)
def _regressor(JK, omega, out):
    """Y[:, k] = J_k ω."""
    for k in range(N_LENGTHS):
        for r in range(3):
            acc = 0.0
            for j in range(N_JOINTS):
                acc += JK[k, r, j] * omega[j]
            out[r, k] = acc


class IiwaKinematics(RobotModel):
    """Pose, 6×7 world-aligned Jacobian and regressor of the iiwa for any length vector a.

    Model and data are built once (Pinocchio's model/data split). :meth:`update` runs one
    Pinocchio pass at θ (``computeJointJacobians``: forward kinematics and the world-frame
    joint Jacobian, whose angular rows are the joint axes z_j) and derives the unit-basis
    quantities from the axes: the length directions are joint axes,

        u_1 = z_1, u_2 = z_3, u_3 = z_5, u_4 = z_7      (α_7 = 0: the tool axis is z_7),

    and a joint j before segment k turns u_k about z_j, so ``J_k[:, j] = z_j × u_k`` for
    j < 2k−1 and 0 otherwise. The ``*_at`` methods then combine these with a length vector at
    the cost of a few small products, so the true arm (sensing) and the estimated arm
    (control) share one kinematics pass per step. ``tests/test_robot.py`` checks all of this
    against Pinocchio's own frame Jacobian of :func:`build_model` (a), an independent D-H
    product, and finite differences.
    """

    name = "iiwa-dh"
    tool_frame = "tool"
    n = N_JOINTS
    n_params = N_LENGTHS
    param_names = ("D1", "D3", "D5", "D7")

    def __init__(self, limits: JointLimits | None = None) -> None:
        """``limits``: the arm's joint limits (the scenario's; ±2 rad, ±2 rad/s if None)."""
        if limits is None:
            two = np.full(N_JOINTS, 2.0)
            limits = JointLimits(-two, two, -two, two)
        self.limits = limits
        model = build_model(np.ones(N_LENGTHS))
        self.model = model
        self.data = model.createData()
        self._last_joint = model.njoints - 1
        # Caches filled by update(): U[:, k] = u_k (3×4), JK[k] = J_k (3×7), rotation, J_ang.
        self._U = np.zeros((3, N_LENGTHS))
        self._JK = np.zeros((N_LENGTHS, 3, N_JOINTS))
        self._R = np.eye(3)
        self._J_ang = np.zeros((3, N_JOINTS))
        # data.J is a live view of Pinocchio's workspace (rewritten in place by each pass)
        self._J_world = self.data.J

    # -- one Pinocchio pass per configuration -------------------------------------------
    def update(self, theta: np.ndarray) -> None:
        """Run forward kinematics and joint Jacobians at θ; the ``*_at`` methods then use θ."""
        pin.computeJointJacobians(self.model, self.data, theta)
        _length_basis(self._J_world, self._U, self._JK, self._J_ang)
        self._R[:] = self.data.oMi[self._last_joint].rotation

    # -- combinations with a length vector ----------------------------------------------
    def position_at(self, lengths: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """p(θ, a) = Σ_k a_k u_k(θ) (m) at the θ of the last :meth:`update`."""
        if out is None:
            out = np.empty(3)
        _position(self._U, lengths, out)
        return out

    def rotation(self) -> np.ndarray:
        """World rotation of the tool frame (independent of a)."""
        return self._R

    def jacobian_at(self, lengths: np.ndarray, rows: int = 6, out: np.ndarray | None = None) -> np.ndarray:
        """World-aligned Jacobian J(θ, a): rows 0–2 linear velocity, 3–5 angular velocity.

        ``rows=3`` returns the position rows only. ``out`` (rows×7) is written in place.
        """
        if out is None:
            out = np.empty((rows, N_JOINTS))
        _jacobian(self._JK, self._J_ang, lengths, out)
        return out

    def regressor(self, omega: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Y(θ, ω) = [J_1 ω, …, J_4 ω] (3×4), eq. (3.3): J_pos(θ, a) ω = Y(θ, ω) a."""
        if out is None:
            out = np.empty((3, N_LENGTHS))
        _regressor(self._JK, omega, out)
        return out

    def pinocchio_model(self, params: np.ndarray | None = None) -> pin.Model:
        """The arm for lengths a (default [0.36, 0.42, 0.40, 0.26], the chapter's) as a
        Pinocchio model with the iiwa 14's link inertias (:mod:`forceqp.robots.inertia`) and
        the frame :attr:`tool_frame` at the tool point."""
        a = np.array([0.36, 0.42, 0.40, 0.26]) if params is None else np.asarray(params, float)
        if a.shape != (N_LENGTHS,):
            raise ValueError(f"{N_LENGTHS} lengths expected, got shape {a.shape}")
        return iiwa_dh_dynamic_model(a)
