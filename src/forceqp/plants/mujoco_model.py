"""A MuJoCo model generated from a Pinocchio model: the arm, a tool sphere with a force/torque
sensor, and a sprung surface (the physics plant's world, :mod:`forceqp.plants.mujoco`).

One source of truth: the controller's robot model is a Pinocchio model; :func:`build_mujoco_model`
turns it into an ``mujoco.MjSpec`` without going through URDF or meshes:

* one body per Pinocchio joint j, child of the body of ``model.parents[j]``, placed at
  ``model.jointPlacements[j]`` (position and rotation, so MuJoCo's body frame *is* Pinocchio's
  joint frame); its joint is a hinge (RX/RY/RZ, RevoluteUnaligned, unbounded revolute) or a slide
  (PX/PY/PZ, PrismaticUnaligned) about the model's axis, with the model's finite position limits,
  armature, damping and Coulomb friction; its inertial is ``model.inertias[j]`` (mass, centre of
  mass, full 3×3 inertia about the centre of mass, all in the joint frame). Fixed and locked
  joints are already merged by Pinocchio (``buildModelFromUrdf``, ``buildReducedModel``). The
  mass matrix of the generated model is then Pinocchio's CRBA M(θ) and its forward kinematics
  Pinocchio's (``tests/test_mujoco_model.py``).
* a massless tool body welded at the tool frame (its placement in its joint), carrying a site
  ``tool`` (the controlled point, with the tool frame's orientation), a 6-axis force/torque
  sensor on that site, and a sphere of radius r whose centre is r above the tool point along the
  surface normal at θ0 — its lowest point is the controlled point while the orientation is held.
  No other geometry: the arm links do not collide.
* the surface: a body of mass ``surface_mass`` whose top face is the scenario's plane
  n·p = n·p₀, on a slide joint along n with stiffness k_p (N/m) and damping k_d (N·s/m) about
  its rest position, so a tool pressing s metres into the undeformed plane at rest feels
  F = k_p s (plus the contact's own, much smaller compliance). Gravity is compensated on the
  arm bodies and on the surface body (MuJoCo's ``gravcomp``), so the plane rests where the
  scenario puts it.
* a sphere or a cylinder (``shape``) is the matching geom on the same sprung mount: the body
  sits at the shape's centre and slides along ``plane_normal`` (the mount direction); the
  sphere is a sphere geom of the shape's radius, the cylinder a capsule of that radius along
  ``axis`` with half-length :data:`SURFACE_HALF`'s lateral extent (its side is the cylinder;
  MuJoCo's sphere–capsule contact is analytic). The tool sphere's centre is then r above the
  tool point along the shape's normal at the tool point at θ0.
* the tool–surface contact is one explicit, frictionless contact pair (condim 1) with the
  stiffest normal contact MuJoCo allows at the timestep (time constant 2·timestep, damping
  ratio 1) and a constant impedance :data:`CONTACT_SOLIMP`; all other collisions are off. The
  sliding friction is not MuJoCo's: the plant applies Coulomb's law to the tool
  (:mod:`forceqp.plants.mujoco`). MuJoCo's soft friction cone couples the normal force
  to the slip velocity: sliding fast, the light sprung surface bounces off the tool
  (``benchmarks/mujoco_friction.py`` measures it).
* a position servo per arm joint (MuJoCo ``general`` actuator, affine bias):
  τ_i = k_p,i (u_i − θ_i) − k_v,i θ̇_i, with the plant writing u_i = q_cmd,i + (k_v,i/k_p,i) ω_i,
  i.e. τ_i = k_p,i (q_cmd,i − θ_i) + k_v,i (ω_i − θ̇_i).

The integrator is ``implicitfast`` (the servo's damping and the joint damping integrated
implicitly).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
import pinocchio as pin

from ..errors import PlantError
from .contact import SurfaceGeometry

#: Names inside the generated model.
TOOL_SITE = "tool"
TOOL_BODY = "tool_body"
TOOL_GEOM = "tool_sphere"
SURFACE_BODY = "surface"
SURFACE_JOINT = "surface_slide"
SURFACE_GEOM = "surface_top"
FT_FORCE = "ft_force"
FT_TORQUE = "ft_torque"
#: Half extents (m) of the surface box: lateral, thickness.
SURFACE_HALF = (1.0, 0.01)
#: Contact impedance (solimp): a constant d = 0.995 over the whole penetration range (MuJoCo's
#: default ramps 0.9 → 0.95 over 1 mm). The contact's static compliance scales with (1 − d)/d,
#: about twenty times less than with the default (README, "The physics plant").
CONTACT_SOLIMP = (0.995, 0.995, 0.001, 0.5, 2.0)
#: A position limit beyond this (rad or m) counts as no limit (Pinocchio's default is ±DBL_MAX).
NO_LIMIT = 1.0e10

_HINGE_AXES = {"JointModelRX": (1.0, 0.0, 0.0), "JointModelRY": (0.0, 1.0, 0.0),
               "JointModelRZ": (0.0, 0.0, 1.0)}
_SLIDE_AXES = {"JointModelPX": (1.0, 0.0, 0.0), "JointModelPY": (0.0, 1.0, 0.0),
               "JointModelPZ": (0.0, 0.0, 1.0)}


#: The Pinocchio model cannot be turned into a physics model (a joint type MuJoCo's hinge or
#: slide cannot represent, or a moving body without mass/inertia): the error tree's PlantError.
MujocoModelError = PlantError


@dataclass(frozen=True)
class PlantGeometry:
    """What the generated model needs besides the arm.

    Attributes:
        tool_frame: Pinocchio frame id of the controlled point.
        plane_point, plane_normal: the surface plane (unit normal out of the material).
        stiffness, damping: the surface spring k_p (N/m) and damper k_d (N·s/m).
        friction: tool–surface sliding friction μ (applied by the plant, not by MuJoCo).
        tool_radius: sphere radius r (m).
        surface_mass: mass of the sprung surface body (kg).
        timestep: physics step h (s).
        gravity: gravity on (−9.81 m/s² along world z) or off.
        theta0: the configuration at which the sphere's centre is put r above the tool point.
        kp, kv: servo gains per arm joint (N·m/rad, N·m·s/rad).
        shape, radius, axis: "plane" (default), or a "sphere" / "cylinder" of ``radius`` (m)
            centred at ``plane_point`` (the cylinder along the unit ``axis``).
    """

    tool_frame: int
    plane_point: np.ndarray
    plane_normal: np.ndarray
    stiffness: float
    damping: float
    friction: float
    tool_radius: float
    surface_mass: float
    timestep: float
    gravity: bool
    theta0: np.ndarray
    kp: np.ndarray
    kv: np.ndarray
    shape: str = "plane"
    radius: float = 0.0
    axis: np.ndarray | None = None

    def surface(self) -> SurfaceGeometry:
        """The surface's shape at rest (:class:`~forceqp.plants.contact.SurfaceGeometry`)."""
        return SurfaceGeometry(self.shape, self.plane_point, self.plane_normal,
                               center=self.plane_point, radius=self.radius, axis=self.axis)


def _quat(R: np.ndarray) -> np.ndarray:
    """MuJoCo quaternion (w, x, y, z) of a rotation matrix."""
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=float).reshape(9))
    return q


def _frame_with_z(normal: np.ndarray) -> np.ndarray:
    """A rotation whose third column is the unit ``normal``."""
    n = np.asarray(normal, float)
    helper = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = helper - (helper @ n) * n
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(n, x), n])


def _joint_kind(jm) -> tuple[mujoco.mjtJoint, np.ndarray, bool]:
    """(MuJoCo joint type, axis in the joint frame, bounded) for one Pinocchio joint model."""
    name = jm.shortname()
    if name in _HINGE_AXES:
        return mujoco.mjtJoint.mjJNT_HINGE, np.array(_HINGE_AXES[name]), True
    if name in _SLIDE_AXES:
        return mujoco.mjtJoint.mjJNT_SLIDE, np.array(_SLIDE_AXES[name]), True
    if name == "JointModelRevoluteUnaligned":
        return mujoco.mjtJoint.mjJNT_HINGE, np.array(jm.extract().axis, float), True
    if name == "JointModelPrismaticUnaligned":
        return mujoco.mjtJoint.mjJNT_SLIDE, np.array(jm.extract().axis, float), True
    if name in ("JointModelRUBX", "JointModelRUBY", "JointModelRUBZ"):
        axis = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}[name[-1]]
        return mujoco.mjtJoint.mjJNT_HINGE, np.array(axis), False
    raise MujocoModelError(f"joint type {name} has no MuJoCo hinge/slide equivalent")


def _arm_spec(spec: mujoco.MjSpec, model: pin.Model) -> list:
    """Add one body, joint and inertial per Pinocchio joint; return the bodies (index = joint)."""
    bodies: list = [spec.worldbody]
    for j in range(1, model.njoints):
        jm = model.joints[j]
        if jm.nv != 1:
            raise MujocoModelError(f"joint '{model.names[j]}' has {jm.nv} dofs; only 1-dof joints")
        M = model.jointPlacements[j]
        body = bodies[model.parents[j]].add_body(name=f"link_{model.names[j]}",
                                                 pos=np.array(M.translation), quat=_quat(M.rotation))
        kind, axis, bounded = _joint_kind(jm)
        iv = jm.idx_v
        iq = jm.idx_q
        joint = body.add_joint(name=model.names[j], type=kind, axis=axis)
        lo, hi = float(model.lowerPositionLimit[iq]), float(model.upperPositionLimit[iq])
        if bounded and abs(lo) < NO_LIMIT and abs(hi) < NO_LIMIT and lo < hi:
            joint.limited = mujoco.mjtLimited.mjLIMITED_TRUE
            joint.range = [lo, hi]
        else:
            joint.limited = mujoco.mjtLimited.mjLIMITED_FALSE
        joint.armature = float(model.armature[iv])
        joint.damping = [float(model.damping[iv]), 0.0, 0.0]
        joint.frictionloss = float(model.friction[iv])
        inertia = model.inertias[j]
        I = np.array(inertia.inertia)
        eig = np.linalg.eigvalsh(I) if inertia.mass > 0 else np.zeros(3)
        if inertia.mass <= 0 or eig[0] <= 0:
            raise MujocoModelError(
                f"body of joint '{model.names[j]}' has no inertial parameters (mass "
                f"{inertia.mass:g} kg, smallest principal inertia {eig[0]:g}); the physics plant "
                "needs a robot model with masses and inertias")
        body.explicitinertial = True
        body.mass = float(inertia.mass)
        body.ipos = np.array(inertia.lever)
        body.fullinertia = [I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]]
        body.gravcomp = 1.0
        bodies.append(body)
    return bodies


def build_spec(model: pin.Model, geo: PlantGeometry) -> mujoco.MjSpec:
    """The MjSpec of arm + tool + sensor + surface + servos (module docstring)."""
    spec = mujoco.MjSpec()
    spec.modelname = f"forceqp_{model.name or 'arm'}"
    spec.compiler.fusestatic = False
    spec.compiler.autolimits = False
    spec.compiler.degree = False  # MjSpec's default unit for joint ranges is degrees
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    opt = spec.option
    opt.timestep = float(geo.timestep)
    opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    opt.gravity = [0.0, 0.0, -9.81] if geo.gravity else [0.0, 0.0, 0.0]

    bodies = _arm_spec(spec, model)
    frame = model.frames[geo.tool_frame]
    parent = frame.parentJoint
    if parent < 1:
        raise MujocoModelError(f"tool frame '{frame.name}' is not on a moving joint")
    # tool body: massless, welded at the tool frame; site = controlled point and sensor frame
    tool = bodies[parent].add_body(name=TOOL_BODY, pos=np.array(frame.placement.translation),
                                   quat=_quat(frame.placement.rotation))
    tool.explicitinertial = True
    tool.mass = 0.0
    tool.inertia = [0.0, 0.0, 0.0]
    tool.add_site(name=TOOL_SITE, pos=[0.0, 0.0, 0.0], size=[0.002, 0.0, 0.0])
    n = np.asarray(geo.plane_normal, float)
    data = model.createData()
    pin.framesForwardKinematics(model, data, configuration(model, geo.theta0))
    R_tool0 = data.oMf[geo.tool_frame].rotation
    r = float(geo.tool_radius)
    if geo.shape != "plane":  # r above the tool point along the shape's normal there
        n = geo.surface().normal_at(data.oMf[geo.tool_frame].translation)
    tool.add_geom(name=TOOL_GEOM, type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[r, 0.0, 0.0],
                  pos=R_tool0.T @ (r * n), contype=0, conaffinity=0, mass=0.0,
                  rgba=[0.9, 0.2, 0.2, 1.0])
    spec.add_sensor(name=FT_FORCE, type=mujoco.mjtSensor.mjSENS_FORCE,
                    objtype=mujoco.mjtObj.mjOBJ_SITE, objname=TOOL_SITE)
    spec.add_sensor(name=FT_TORQUE, type=mujoco.mjtSensor.mjSENS_TORQUE,
                    objtype=mujoco.mjtObj.mjOBJ_SITE, objname=TOOL_SITE)

    # the sprung surface: body frame at p0 with z = n; top face at the body origin
    surf = spec.worldbody.add_body(name=SURFACE_BODY, pos=np.asarray(geo.plane_point, float),
                                   quat=_quat(_frame_with_z(np.asarray(geo.plane_normal, float))))
    lat, thick = SURFACE_HALF
    m_s = float(geo.surface_mass)
    surf.explicitinertial = True
    surf.mass = m_s
    surf.inertia = [m_s * (lat**2 + thick**2) / 3.0] * 2 + [m_s * 2 * lat**2 / 3.0]
    surf.gravcomp = 1.0
    surf.add_joint(name=SURFACE_JOINT, type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0.0, 0.0, 1.0],
                   stiffness=[float(geo.stiffness), 0.0, 0.0],
                   damping=[float(geo.damping), 0.0, 0.0], springref=0.0,
                   limited=mujoco.mjtLimited.mjLIMITED_FALSE)
    if geo.shape == "sphere":
        surf.add_geom(name=SURFACE_GEOM, type=mujoco.mjtGeom.mjGEOM_SPHERE,
                      size=[float(geo.radius), 0.0, 0.0], contype=0, conaffinity=0, mass=0.0,
                      rgba=[0.6, 0.6, 0.7, 1.0])
    elif geo.shape == "cylinder":
        R_geom = _frame_with_z(np.asarray(geo.plane_normal, float)).T @ _frame_with_z(np.asarray(geo.axis, float))
        surf.add_geom(name=SURFACE_GEOM, type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                      size=[float(geo.radius), lat, 0.0], quat=_quat(R_geom), contype=0,
                      conaffinity=0, mass=0.0, rgba=[0.6, 0.6, 0.7, 1.0])
    else:
        surf.add_geom(name=SURFACE_GEOM, type=mujoco.mjtGeom.mjGEOM_BOX, size=[lat, lat, thick],
                      pos=[0.0, 0.0, -thick], contype=0, conaffinity=0, mass=0.0,
                      rgba=[0.6, 0.6, 0.7, 1.0])
    spec.add_pair(name="tool_surface", geomname1=TOOL_GEOM, geomname2=SURFACE_GEOM, condim=1,
                  solref=[2.0 * geo.timestep, 1.0], solimp=list(CONTACT_SOLIMP),
                  margin=0.0, gap=0.0)

    # position servos with affine bias: tau = kp*ctrl - kp*q - kv*qdot
    for j in range(1, model.njoints):
        i = model.joints[j].idx_v
        kp, kv = float(geo.kp[i]), float(geo.kv[i])
        act = spec.add_actuator(name=f"servo_{model.names[j]}", target=model.names[j],
                                trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.gaintype = mujoco.mjtGain.mjGAIN_FIXED
        act.biastype = mujoco.mjtBias.mjBIAS_AFFINE
        gp = np.zeros(10)
        gp[0] = kp
        bp = np.zeros(10)
        bp[1], bp[2] = -kp, -kv
        act.gainprm = gp
        act.biasprm = bp
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_FALSE
    return spec


def build_mujoco_model(model: pin.Model, geo: PlantGeometry) -> mujoco.MjModel:
    """Compile :func:`build_spec`; a compile failure is a :class:`MujocoModelError`."""
    spec = build_spec(model, geo)
    try:
        return spec.compile()
    except ValueError as exc:
        raise MujocoModelError(f"MuJoCo could not compile the generated model: {exc}") from None


def configuration(model: pin.Model, theta: np.ndarray) -> np.ndarray:
    """Pinocchio's q (size nq) for joint angles/positions θ (size nv, MuJoCo's qpos of the arm):
    a continuous joint's q is (cos θ, sin θ), every other joint's q is θ."""
    theta = np.asarray(theta, float)
    q = np.zeros(model.nq)
    for j in range(1, model.njoints):
        jm = model.joints[j]
        iq, iv = jm.idx_q, jm.idx_v
        if jm.nq == 2 and jm.nv == 1:  # RUBX/RUBY/RUBZ: unbounded revolute
            q[iq], q[iq + 1] = np.cos(theta[iv]), np.sin(theta[iv])
        else:
            q[iq:iq + jm.nq] = theta[iv:iv + jm.nv]
    return q


def critically_damped_gains(model: pin.Model, theta0: np.ndarray, bandwidth: float
                            ) -> tuple[np.ndarray, np.ndarray]:
    """Servo gains k_p,i = M_ii(θ0) ω_n², k_v,i = 2 M_ii(θ0) ω_n (each joint alone a critically
    damped second-order system of natural frequency ω_n = ``bandwidth``); θ0 has nv entries."""
    data = model.createData()
    M = pin.crba(model, data, configuration(model, theta0))
    m = np.diag(M).copy()
    return m * bandwidth**2, 2.0 * m * bandwidth
