"""Schema → the loop's parts: the robot models, the plant, the backend, the controller.

The one reader of model and type names (``[robot] model``, ``[plant] type``): nothing below it
branches on them. Each part is built once per run and handed to whoever needs it
(:func:`build`); a URDF is parsed once per process (:func:`forceqp.robots.urdf.load_chain`
caches the chain by file, frame and tool offset).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np
import pinocchio as pin

from .. import solvers
from ..adaptation import get as get_law
from ..control import objectives
from ..control.controller import Controller
from ..control.problem import RELAXED_RHO
from ..errors import PlantError, ScenarioError, UnknownNameError
from ..plants import mujoco_model as mm
from ..plants.base import Plant
from ..plants.contact import ForceSensor, Surface
from ..plants.kinematic import KinematicPlant
from ..plants.mujoco import MujocoPlant
from ..robots import IiwaKinematics, JointLimits, RobotModel
from ..robots.urdf import UrdfRobot, param_ranges
from ..solvers.base import Backend
from .schema import Scenario

#: Loop facts a backend may declare among its settings; the builder fills them in.
LOOP_SETTINGS = ("dt", "epsilon")


def robot_model(scenario: Scenario) -> RobotModel:
    """A new kinematic model of the scenario's arm with the scenario's joint limits.

    ``iiwa-dh``: the chapter's D-H arm; any other model: the URDF chain to the scenario's end
    effector, with its tool offset and base pose (:class:`~forceqp.robots.urdf.UrdfRobot`).
    """
    rb = scenario.robot
    limits = JointLimits(rb.theta_min, rb.theta_max, rb.dtheta_min, rb.dtheta_max)
    if rb.model == "iiwa-dh":
        return IiwaKinematics(limits)
    return UrdfRobot(rb.urdf, rb.end_effector, rb.tool_offset, rb.base_position, rb.base_rpy,
                     limits=limits)


def true_params(scenario: Scenario) -> np.ndarray:
    """The true kinematic parameters p of the scenario's arm."""
    return scenario.robot.params


def params_estimate(scenario: Scenario) -> np.ndarray:
    """The controller's initial estimate p̂(0): ``lengths_estimate`` (iiwa-dh) or the URDF's
    values with ``kinematic_error`` added, sign alternating root to tip."""
    return scenario.robot.params_estimate


def params_range(scenario: Scenario) -> np.ndarray:
    """The projection box of p̂ in (3.11d) as a (2, n_params) array [lo; hi]: the scenario's
    ``length_range`` on every length (iiwa-dh), or on its magnitude with the URDF's sign."""
    rb, ct = scenario.robot, scenario.controller
    if rb.model == "iiwa-dh":
        lo = np.full(len(rb.lengths), ct.length_range[0])
        hi = np.full(len(rb.lengths), ct.length_range[1])
    else:
        lo, hi = param_ranges(rb.param_kinds, rb.lengths, ct.length_range)
    return np.vstack([lo, hi])


def force_sensor(scenario: Scenario) -> ForceSensor:
    """The scenario's force sensor with its faults (noise, bias, dropout)."""
    f = scenario.faults
    return ForceSensor(noise_std=f.force_noise_std, bias=f.force_bias,
                       dropout_start=f.dropout_start, dropout_duration=f.dropout_duration,
                       seed=f.seed)


def dynamic_model(scenario: Scenario, robot: RobotModel | None = None) -> tuple[pin.Model, int]:
    """The true arm of a scenario as a Pinocchio model with inertias, and its tool frame id
    (:meth:`~forceqp.robots.base.RobotModel.pinocchio_model` with the true parameters)."""
    robot = robot_model(scenario) if robot is None else robot
    try:
        model = robot.pinocchio_model(true_params(scenario))
    except ValueError as exc:
        raise ScenarioError(scenario.source, "robot", str(exc)) from None
    return model, model.getFrameId(robot.tool_frame)


def mujoco_plant(scenario: Scenario, robot: RobotModel | None = None,
                 model: pin.Model | None = None, tool_frame: int | None = None) -> MujocoPlant:
    """The physics plant of a scenario whose ``[plant]`` has type = "mujoco".

    ``model``/``tool_frame``: the true arm (default: :func:`dynamic_model`). A dt that is not a
    whole multiple of the physics timestep, or a model without inertial parameters, is a
    :class:`~forceqp.errors.ScenarioError`.
    """
    ps, sf, f = scenario.plant, scenario.surface, scenario.faults
    ratio = scenario.dt / ps.timestep
    if ps.timestep > scenario.dt or abs(ratio - round(ratio)) > 1e-9 * ratio:
        raise ScenarioError(scenario.source, "plant.timestep",
                            f"must divide dt = {scenario.dt} s into a whole number of steps")
    if model is None:
        model, tool_frame = dynamic_model(scenario, robot)
    if tool_frame is None:
        raise ValueError("mujoco_plant: a model given without its tool_frame")
    theta0 = np.asarray(scenario.robot.theta0, float)
    if model.nv != theta0.shape[0]:
        raise ScenarioError(scenario.source, "robot.theta0",
                            f"has {theta0.shape[0]} entries; the physics model has {model.nv} joints")
    if ps.servo_kp is not None:
        kp, kv = np.asarray(ps.servo_kp, float), np.asarray(ps.servo_kv, float)
    else:
        kp, kv = mm.critically_damped_gains(model, theta0, ps.servo_bandwidth)
        if not np.all(kp > 0):
            raise ScenarioError(scenario.source, "plant.type",
                                "the robot model has no inertial parameters (zero mass matrix "
                                "diagonal): the physics plant needs masses and inertias")
    geo = mm.PlantGeometry(tool_frame=tool_frame, plane_point=np.asarray(sf.point, float),
                           plane_normal=np.asarray(sf.normal, float), stiffness=sf.stiffness,
                           damping=sf.damping, friction=ps.friction, tool_radius=ps.tool_radius,
                           surface_mass=ps.surface_mass, timestep=ps.timestep, gravity=ps.gravity,
                           theta0=theta0, kp=kp, kv=kv, shape=sf.shape, radius=sf.radius,
                           axis=None if sf.axis is None else np.asarray(sf.axis, float))
    try:
        return MujocoPlant(model, geo, force_sensor(scenario),
                           contact_loss_time=f.contact_loss_time,
                           contact_loss_distance=f.contact_loss_distance,
                           stiffness_jump_time=f.stiffness_jump_time,
                           stiffness_jump_factor=f.stiffness_jump_factor)
    except PlantError as exc:
        raise ScenarioError(scenario.source, "plant.type", str(exc)) from None


def make_plant(scenario: Scenario, robot: RobotModel | None = None) -> Plant:
    """The scenario's plant: the true arm (``robot``, default a new model instance), surface
    and sensor (``[plant] type = "mujoco"``: the physics plant)."""
    if scenario.plant.type == "mujoco":
        return mujoco_plant(scenario, robot)
    sf, f = scenario.surface, scenario.faults
    surface = Surface(sf.point, sf.normal, sf.stiffness, sf.damping,
                      contact_loss_time=f.contact_loss_time,
                      contact_loss_distance=f.contact_loss_distance,
                      stiffness_jump_time=f.stiffness_jump_time,
                      stiffness_jump_factor=f.stiffness_jump_factor,
                      geometry=sf.geometry() if sf.shape != "plane" else None)
    robot = robot_model(scenario) if robot is None else robot
    return KinematicPlant(robot, true_params(scenario), surface, force_sensor(scenario))


def build_backend(solver: str | Backend, profile: str, settings: Mapping[str, Any] | None,
                  dt: float, epsilon: float) -> Backend:
    """A backend by name (loop facts ``dt``, ``epsilon`` passed when it declares them) or as given."""
    if isinstance(solver, Backend):
        return solver
    settings = dict(settings or {})
    declared = solvers.backend_class(solver).SETTINGS
    for key, value in zip(LOOP_SETTINGS, (dt, epsilon)):
        if key in declared:
            settings.setdefault(key, value)
    return solvers.make(solver, profile=profile, **settings)


def controller(scenario: Scenario, solver: str | Backend = "reference", profile: str = "default",
               settings: Mapping[str, Any] | None = None, relaxed: bool = False,
               rho: float = RELAXED_RHO, fallback: str | Any = "reference",
               robot: RobotModel | None = None, cls: type[Controller] = Controller) -> Controller:
    """The scenario's controller (its believed surface, initial estimates and gains) on its own
    model of the arm (``robot``, default a new instance)."""
    sc = scenario
    ct, sf = sc.controller, sc.surface
    try:
        law = get_law(ct.adaptation)
    except UnknownNameError as exc:
        raise ScenarioError(sc.source, "controller.adaptation", str(exc)) from None
    backend = build_backend(solver, profile, settings, sc.dt, ct.epsilon)
    robot = robot_model(sc) if robot is None else robot
    try:  # an objective the arm cannot have (kinetic without inertias) is the scenario's fault
        objective = objectives.make(ct.objective, robot, params_estimate(sc), ct.objective_gain,
                                    ct.joint_weights, rows=sc.rows)
    except ValueError as exc:
        raise ScenarioError(sc.source, "controller.objective", str(exc)) from None
    return cls(robot, params_estimate(sc), sf.believed_point, sf.normal, sf.stiffness_estimate,
               sf.damping_estimate, sc.path, sc.force, ct, sc.rows, sc.dt, backend, law=law,
               fallback=fallback, relaxed=relaxed, rho=rho, params_range=params_range(sc),
               acceleration_limits=sc.robot.acceleration_limits, objective=objective,
               surface=sf.geometry(believed=True) if sf.shape != "plane" else None)


@dataclass
class Parts:
    """What a run of a scenario is made of, each built once."""

    scenario: Scenario
    controller: Controller
    plant: Plant


def build(scenario: Scenario, solver: str | Backend = "reference", profile: str = "default",
          settings: Mapping[str, Any] | None = None, relaxed: bool = False,
          rho: float = RELAXED_RHO, fallback: str | Any = "reference",
          plant: Plant | None = None, cls: type[Controller] = Controller) -> Parts:
    """The controller (its own arm model) and the plant (the true arm's, or ``plant``)."""
    ctl = controller(scenario, solver, profile, settings, relaxed, rho, fallback, cls=cls)
    return Parts(scenario, ctl, plant if plant is not None else make_plant(scenario))
