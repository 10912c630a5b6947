"""From a scenario to the parts of the loop: the robot model, the plant, the controller."""

from __future__ import annotations

import numpy as np

from ..contact import ForceSensor, Surface
from ..robots import IiwaKinematics, JointLimits, RobotModel
from ..robots.urdf import UrdfRobot, param_ranges
from ..scenario import Scenario
from .kinematic import KinematicPlant
from .plant import Plant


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


def make_plant(scenario: Scenario) -> Plant:
    """The scenario's plant: the true arm (its own model instance), surface and sensor
    (``[plant] type = "mujoco"``: the physics plant, :mod:`forceqp.loop.mujoco_plant`)."""
    if scenario.plant.type == "mujoco":
        from .mujoco_plant import mujoco_plant_from_scenario

        return mujoco_plant_from_scenario(scenario)
    sf, f = scenario.surface, scenario.faults
    surface = Surface(sf.point, sf.normal, sf.stiffness, sf.damping,
                      contact_loss_time=f.contact_loss_time,
                      contact_loss_distance=f.contact_loss_distance,
                      stiffness_jump_time=f.stiffness_jump_time,
                      stiffness_jump_factor=f.stiffness_jump_factor)
    sensor = ForceSensor(noise_std=f.force_noise_std, bias=f.force_bias,
                         dropout_start=f.dropout_start, dropout_duration=f.dropout_duration,
                         seed=f.seed)
    return KinematicPlant(robot_model(scenario), true_params(scenario), surface, sensor)
