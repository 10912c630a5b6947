"""The scenario schema: the typed, validated value a scenario file becomes.

Dataclasses only: :mod:`forceqp.scenario.parse` is the one place that knows the TOML key names
and their errors, :mod:`forceqp.scenario.build` turns a :class:`Scenario` into the loop's parts.
The ``[controller]`` table is the control core's own typed config,
:class:`~forceqp.control.config.ControllerConfig` (it knows nothing of TOML).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from .. import adaptation
from ..control.config import ControllerConfig
from ..control.objectives import OBJECTIVES
from ..control.trajectory import ForceProfile, Path
from ..errors import ScenarioError
from ..plants.contact import SurfaceGeometry

@dataclass(frozen=True)
class RobotSpec:
    """The ``[robot]`` table, resolved.

    ``lengths``/``lengths_estimate`` hold the true and initial learnable kinematic parameters p
    of any model (``params``/``params_estimate`` name them so): [D1, D3, D5, D7] for
    ``iiwa-dh``; for a URDF model the non-zero translation components of the chain's joint
    placements and of the tool point (:mod:`forceqp.robots.urdf`), ``param_names`` in order.
    ``urdf`` is the resolved absolute path (None for ``iiwa-dh``).
    """

    theta0: np.ndarray
    theta_min: np.ndarray
    theta_max: np.ndarray
    dtheta_min: np.ndarray
    dtheta_max: np.ndarray
    lengths: np.ndarray
    lengths_estimate: np.ndarray
    model: str = "iiwa-dh"
    urdf: str | None = None
    end_effector: str | None = None
    tool_offset: np.ndarray = field(default_factory=lambda: np.zeros(3))
    base_position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    base_rpy: np.ndarray = field(default_factory=lambda: np.zeros(3))
    kinematic_error: float = 0.0
    joint_names: tuple[str, ...] = tuple(f"joint{i}" for i in range(1, 8))
    param_names: tuple[str, ...] = ("D1", "D3", "D5", "D7")
    param_kinds: tuple[str, ...] = ("length",) * 4
    #: joint acceleration limits ā (rad/s², one per joint), None where the arm has none
    acceleration_limits: np.ndarray | None = None

    @property
    def params(self) -> np.ndarray:
        """The true learnable parameters p (``lengths``)."""
        return self.lengths

    @property
    def params_estimate(self) -> np.ndarray:
        """The controller's initial estimate p̂(0) (``lengths_estimate``)."""
        return self.lengths_estimate

    @property
    def n(self) -> int:
        """Joint count of the chain."""
        return len(self.theta0)


@dataclass(frozen=True)
class SurfaceSpec:
    """The ``[surface]`` table: the true surface and the controller's belief of it.

    shape: "plane" (``point``, unit ``normal``), "sphere" (``center``, ``radius``) or
    "cylinder" (``center`` on the axis, unit ``axis``, ``radius``); on a curved shape ``point``
    is the centre and ``normal`` the direction of the physics plant's sprung mount (and the
    normal on the centre or axis). The belief: ``point_estimate`` (planes), ``center_estimate``,
    ``radius_estimate`` (None: the truth).
    """

    point: np.ndarray
    normal: np.ndarray
    stiffness: float
    damping: float
    stiffness_estimate: float
    damping_estimate: float
    point_estimate: np.ndarray | None = None  # the controller's belief of ``point`` (None: point)
    shape: str = "plane"
    radius: float = 0.0
    axis: np.ndarray | None = None
    center_estimate: np.ndarray | None = None
    radius_estimate: float | None = None

    @property
    def believed_point(self) -> np.ndarray:
        """The point the controller believes the surface passes through (``point_estimate``;
        the believed centre of a curved shape)."""
        if self.shape != "plane":
            return self.point if self.center_estimate is None else self.center_estimate
        return self.point if self.point_estimate is None else self.point_estimate

    def geometry(self, believed: bool = False) -> SurfaceGeometry:
        """The true (or, ``believed``, the controller's) shape as a
        :class:`~forceqp.plants.contact.SurfaceGeometry`."""
        if self.shape == "plane":
            return SurfaceGeometry("plane", self.believed_point if believed else self.point,
                                   self.normal)
        radius = self.radius
        if believed and self.radius_estimate is not None:
            radius = self.radius_estimate
        return SurfaceGeometry(self.shape, normal=self.normal,
                               center=self.believed_point if believed else self.point,
                               radius=radius, axis=self.axis)


@dataclass(frozen=True)
class FaultSpec:
    """Faults injected into the loop (all off by default). See README, ``[faults]``.

    force_noise_std (N), force_bias (N), seed: Gaussian noise and a constant bias on the
    force reading. dropout_start, dropout_duration (s): the sensor reads NaN in that window.
    contact_loss_time (s), contact_loss_distance (m, 0.05): the surface moves away along its
    normal by that distance at that time. stiffness_jump_time (s), stiffness_jump_factor (4):
    the true k_p is multiplied by the factor from that time on. A time of -1 means never.
    """

    force_noise_std: float = 0.0
    force_bias: float = 0.0
    seed: int = 0
    dropout_start: float = -1.0
    dropout_duration: float = 0.0
    contact_loss_time: float = -1.0
    contact_loss_distance: float = 0.05
    stiffness_jump_time: float = -1.0
    stiffness_jump_factor: float = 4.0

    @property
    def active(self) -> bool:
        return self != FaultSpec()


@dataclass(frozen=True)
class PlantSpec:
    """The ``[plant]`` table: which world the controller acts on. See README, ``[plant]``.

    type: "kinematic" (the chapter's idealisation, §3.4) or "mujoco" (the physics plant,
    :mod:`forceqp.plants.mujoco`). The other keys are the physics plant's: timestep (s, the
    physics step h; dt must be a whole multiple of it), friction (tool–surface sliding friction
    μ), tool_radius (m), surface_mass (kg, the sprung surface body), servo_bandwidth (rad/s,
    critically damped position servos from the diagonal of M(θ0)) or servo_kp / servo_kv (per
    joint gains, given together), gravity (on/off; compensated on the arm).
    """

    type: str = "kinematic"
    timestep: float = 0.0005
    friction: float = 0.3
    tool_radius: float = 0.005
    surface_mass: float = 0.05
    servo_bandwidth: float = 400.0
    servo_kp: np.ndarray | None = None
    servo_kv: np.ndarray | None = None
    gravity: bool = True


@dataclass(frozen=True)
class Scenario:
    """A validated scenario. ``source`` is the file it came from (or ``<dict>``)."""

    name: str
    duration: float
    dt: float
    task: str
    robot: RobotSpec
    surface: SurfaceSpec
    path: Path
    force: ForceProfile
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    faults: FaultSpec = field(default_factory=FaultSpec)
    plant: PlantSpec = field(default_factory=PlantSpec)
    description: str = ""
    settle_time: float = 2.0
    source: str = "<dict>"

    @property
    def rows(self) -> int:
        """Task rows m of the equality: 6 for "pose", 3 for "position"."""
        return 6 if self.task == "pose" else 3

    @property
    def steps(self) -> int:
        """Number of control steps, round(duration / dt)."""
        return int(round(self.duration / self.dt))

    def segment_starts(self) -> np.ndarray:
        """Start times of the path's segments (target switches for "points", else [0])."""
        return self.path.segment_starts()

    def with_law(self, name: str | None) -> "Scenario":
        """The same scenario with ``[controller] adaptation = name`` (unchanged for None; an
        unknown law is a :class:`~forceqp.errors.ScenarioError` listing the registered ones)."""
        if name is None:
            return self
        if name not in adaptation.LAWS:
            raise ScenarioError(self.source, "controller.adaptation",
                                f"unknown adaptation law {name!r}; available: {', '.join(adaptation.LAWS)}")
        return dataclasses.replace(self, controller=dataclasses.replace(self.controller,
                                                                        adaptation=name))

    def with_objective(self, name: str | None) -> "Scenario":
        """The same scenario with ``[controller] objective = name`` (unchanged for None; an
        unknown objective is a :class:`~forceqp.errors.ScenarioError` listing the registered
        ones, as is "weighted" on a scenario without ``joint_weights``)."""
        if name is None:
            return self
        if name not in OBJECTIVES:
            raise ScenarioError(self.source, "controller.objective",
                                f"unknown objective {name!r}; available: {', '.join(OBJECTIVES)}")
        if name == "weighted" and self.controller.joint_weights is None:
            raise ScenarioError(self.source, "controller.objective",
                                "'weighted' needs joint_weights, which this scenario does not give")
        return dataclasses.replace(self, controller=dataclasses.replace(self.controller,
                                                                        objective=name))

    def with_overrides(self, duration: float | None = None, dt: float | None = None) -> "Scenario":
        """The same scenario with another duration and/or dt (validated)."""
        out = self
        if duration is not None:
            if not (math.isfinite(duration) and duration > 0):
                raise ScenarioError(self.source, "duration", f"must be a finite number > 0, got {duration}")
            out = dataclasses.replace(out, duration=float(duration))
        if dt is not None:
            if not (math.isfinite(dt) and dt > 0):
                raise ScenarioError(self.source, "dt", f"must be a finite number > 0, got {dt}")
            out = dataclasses.replace(out, dt=float(dt))
        return out
