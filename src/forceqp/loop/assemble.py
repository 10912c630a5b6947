"""From a scenario to the parts of the loop: the robot model, the plant, the controller."""

from __future__ import annotations

from ..contact import ForceSensor, Surface
from ..robots import IiwaKinematics, JointLimits, RobotModel
from ..scenario import Scenario
from .kinematic import KinematicPlant
from .plant import Plant


def robot_model(scenario: Scenario) -> RobotModel:
    """A new kinematic model of the scenario's arm with the scenario's joint limits."""
    rb = scenario.robot
    return IiwaKinematics(JointLimits(rb.theta_min, rb.theta_max, rb.dtheta_min, rb.dtheta_max))


def true_params(scenario: Scenario):
    """The true kinematic parameters p of the scenario's arm."""
    return scenario.robot.lengths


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
