"""The robot-model seam: what the loop needs of an arm's kinematics, and nothing more.

A :class:`RobotModel` describes an n-joint serial arm whose tool position is linear in a
vector of learnable kinematic parameters p (the chapter's link lengths, eq. 3.3):

    x(θ, p) = Σ_k p_k u_k(θ),     J_pos(θ, p) = Σ_k p_k J_k(θ),     J_pos(θ, p) ω = Y(θ, ω) p,

with the regressor Y(θ, ω) = [J_1 ω, …, J_np ω] (3 × n_params). The tool rotation R(θ) and the
angular Jacobian rows do not depend on p. Like Pinocchio's model/data split, a model is built
once; :meth:`RobotModel.update` runs one kinematics pass at θ and the ``*_at`` methods combine
it with any p (the true arm or the estimate) without rebuilding anything.

The loop (controller and plants) uses only this interface: nothing outside a robot module
assumes a joint count or a parameter count.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np
import pinocchio as pin


@dataclass(frozen=True)
class JointLimits:
    """Joint angle limits (rad) and joint velocity limits (rad/s), one entry per joint.

    A continuous joint has θ_min = −inf and θ_max = +inf: its escape-velocity box then uses
    the velocity limits alone.
    """

    theta_min: np.ndarray
    theta_max: np.ndarray
    dtheta_min: np.ndarray
    dtheta_max: np.ndarray


@dataclass(frozen=True)
class Pose:
    """Tool pose in the world frame: position (m) and rotation matrix."""

    position: np.ndarray
    rotation: np.ndarray


class RobotModel(ABC):
    """Kinematics of one arm with learnable parameters p (module docstring).

    Attributes:
        name: a short name (``"iiwa-dh"``, a URDF's robot name, …).
        n: number of joints (the size of θ and ω).
        n_params: number of learnable parameters p.
        param_names: one name per parameter (trace columns and reports).
        limits: the joint limits.
        tool_frame: the frame of :meth:`pinocchio_model` at the controlled point.
    """

    name: str
    tool_frame: str
    n: int
    n_params: int
    param_names: tuple[str, ...]
    limits: JointLimits

    @abstractmethod
    def update(self, theta: np.ndarray) -> None:
        """One kinematics pass at θ; the ``*_at`` methods then evaluate at this θ."""

    @abstractmethod
    def position_at(self, params: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Tool position x(θ, p) (m) in the world frame."""

    @abstractmethod
    def rotation(self) -> np.ndarray:
        """Tool rotation R(θ) in the world frame (3×3; independent of p)."""

    @abstractmethod
    def jacobian_at(self, params: np.ndarray, rows: int = 6, out: np.ndarray | None = None) -> np.ndarray:
        """World-aligned J(θ, p): rows 0–2 linear, 3–5 angular (``rows=3``: linear only)."""

    @abstractmethod
    def regressor(self, omega: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Y(θ, ω) (3 × n_params) with J_pos(θ, p) ω = Y(θ, ω) p exactly."""

    @property
    def revolute(self) -> np.ndarray:
        """One flag per joint: True for a revolute (or continuous) joint, False for a prismatic
        one (the manipulability gradient's Jacobian derivative depends on it)."""
        return np.ones(self.n, dtype=bool)

    def pin_configuration(self, theta: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Write the configuration vector of :meth:`pinocchio_model` at θ into ``q`` (size the
        model's nq) and return it: q = θ for an arm without continuous joints."""
        q[:] = theta
        return q

    def pinocchio_model(self, params: np.ndarray | None = None) -> "pin.Model":
        """A Pinocchio model of the arm with parameters p (default: the true ones) and its
        inertias, the frame :attr:`tool_frame` at the controlled point (the physics plant and
        the replay are generated from it). Raises ValueError when p has no such model."""
        raise NotImplementedError(f"{type(self).__name__} has no Pinocchio model")

    # -- allocating conveniences (tests, analysis; not for the per-step loop) ---------------
    def pose(self, theta: np.ndarray, params: np.ndarray) -> Pose:
        """Pose(x(θ, p), R(θ)) as new arrays."""
        self.update(np.asarray(theta, float))
        return Pose(self.position_at(np.asarray(params, float)).copy(), self.rotation().copy())

    def jacobian(self, theta: np.ndarray, params: np.ndarray, rows: int = 6) -> np.ndarray:
        """J(θ, p) as a new array."""
        self.update(np.asarray(theta, float))
        return self.jacobian_at(np.asarray(params, float), rows)

    def regressor_at(self, theta: np.ndarray, omega: np.ndarray) -> np.ndarray:
        """Y(θ, ω) as a new array."""
        self.update(np.asarray(theta, float))
        return self.regressor(np.asarray(omega, float))
