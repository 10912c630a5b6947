"""The joint-space mass matrix M(θ) of an arm, built once and evaluated in place.

    T(θ, θ̇) = ½ θ̇ᵀ M(θ) θ̇          (the arm's kinetic energy, J)

M(θ) is computed by Pinocchio's composite rigid body algorithm (``pinocchio.crba``) on
:meth:`~forceqp.robots.base.RobotModel.pinocchio_model` with a fixed parameter vector p (the
true arm for the plant's energy, the controller's initial estimate p̂(0) for the ``kinetic``
objective); the D-H iiwa carries the iiwa 14's link inertias (:mod:`forceqp.robots.inertia`),
a URDF arm its file's. The model and its data are built once (:class:`MassMatrix`); each
:meth:`MassMatrix.compute` maps θ to Pinocchio's configuration (a continuous joint as cos θ,
sin θ), runs CRBA, which fills the upper triangle of ``data.M`` (a live view of Pinocchio's
workspace), and copies it into the caller's matrix mirrored to both triangles, so the result
is exactly symmetric. (Pinocchio's binding also returns a symmetric copy of M, which is
dropped: the only allocation of the call, made by the binding.)
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from numba import njit

from .base import RobotModel


@njit(cache=True)
def symmetrize_upper(src, out):
    """out[i, j] = out[j, i] = src[i, j] for i ≤ j (src's upper triangle mirrored)."""
    n = out.shape[0]
    for i in range(n):
        for j in range(i, n):
            v = src[i, j]
            out[i, j] = v
            out[j, i] = v


@njit(cache=True)
def quadratic_form(M, v):
    """vᵀ M v."""
    n = v.shape[0]
    acc = 0.0
    for i in range(n):
        row = 0.0
        for j in range(n):
            row += M[i, j] * v[j]
        acc += v[i] * row
    return acc


class MassMatrix:
    """M(θ) of ``robot`` with parameters ``params`` (default: the robot's true ones).

    Raises ValueError when the robot has no Pinocchio model for p, and when that model has no
    inertia (a zero diagonal of M at θ = 0: a kinematics-only URDF).
    """

    def __init__(self, robot: RobotModel, params: np.ndarray | None = None) -> None:
        try:
            model = robot.pinocchio_model(params)
        except NotImplementedError as exc:
            raise ValueError(str(exc)) from None
        if model.nv != robot.n:
            raise ValueError(f"the Pinocchio model has {model.nv} velocity variables, the arm {robot.n}")
        self.robot, self.n = robot, robot.n
        self.model = model
        self.data = model.createData()
        self._q = pin.neutral(model)
        self._Mview = self.data.M  # live view of Pinocchio's workspace (upper triangle by CRBA)
        self.M = np.zeros((self.n, self.n))
        self.compute(np.zeros(self.n), self.M)
        if not np.all(np.diag(self.M) > 0.0):
            raise ValueError("the robot model has no inertial parameters (a zero diagonal of M): "
                             "its URDF needs masses and inertias")

    def compute(self, theta: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """M(θ) (n×n, exactly symmetric) into ``out`` (default: :attr:`M`), returned."""
        out = self.M if out is None else out
        self.robot.pin_configuration(theta, self._q)
        pin.crba(self.model, self.data, self._q)
        symmetrize_upper(self._Mview, out)
        return out

    def kinetic_energy(self, theta: np.ndarray, dtheta: np.ndarray) -> float:
        """½ θ̇ᵀ M(θ) θ̇ (J)."""
        return 0.5 * float(quadratic_form(self.compute(theta), np.asarray(dtheta, float)))
