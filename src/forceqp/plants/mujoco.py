"""The physics plant: the controller's joint-velocity command on a simulated arm (MuJoCo).

The world is generated from the robot's Pinocchio model (:mod:`forceqp.plants.mujoco_model`): the
arm's rigid-body dynamics, a position servo per joint, a tool sphere in frictional contact with
a sprung surface, and a 6-axis force/torque sensor at the tool.

Friction (Coulomb's law, applied by the plant on the tool at each physics step that starts in
contact): with F_n the contact's normal force of the previous step and v_t the tool point's
velocity in the surface plane (the surface moves along n only),

    F_t = −μ F_n v_t / max(|v_t|, v_reg),     v_reg = max(V_SLIP, μ F_n h / (2 m_t)),

i.e. |F_t| = μ F_n while sliding faster than v_reg and a viscous law below it; m_t is the
smallest effective mass of the arm at the tool in the surface plane (at θ0), so the explicit
viscous part stays inside the stability bound of the time step (h c / m_t ≤ 1/2 for the slope
c = μ F_n / v_reg). The force goes to the tool body as an external force at the tool point, so
the F/T sensor reads it. MuJoCo's own friction cone is not used (see
:mod:`forceqp.plants.mujoco_model`).

Command (a real arm's position interface fed with a velocity): over the control period
[t_k, t_k + dt) split into N = dt/h physics steps of length h, the servo set-point is ramped,

    q_cmd ← q_cmd + h ω_k                      (per physics step; q_cmd(0) = θ0),
    u = q_cmd + (k_v / k_p) ω_k                 (velocity feed-forward),
    τ = k_p (u − θ) − k_v θ̇ = k_p (q_cmd − θ) + k_v (ω_k − θ̇),

with gravity compensated by MuJoCo (``gravcomp``). The arm therefore follows ω with a servo lag;
θ and θ̇ are whatever the dynamics make of it.

Sensing at t_k: θ, θ̇ from the joint encoders; the tool position x and rotation R from the tool
site; ẋ = J(θ) θ̇ with the site Jacobian of the true model (eq. 3.3's J, not the command). The
forces are those that acted over the last physics step [t_k − h, t_k): MuJoCo computes the
constraint forces and the acceleration-stage sensors at the start of each step, with that step's
set-point, and keeps them constant over it. They are latched right after the period's last
``mj_step2``; recomputing them at t_k would pair the new state with the old set-point (a force
that never acts). The force reading is the sensor's force along the surface normal n: MuJoCo's
force sensor on the tool site gives the interaction force between the tool body and its parent
link in the site frame, f_s, which for a massless tool pressed by the surface with force F n
(and rubbed by the tangential friction F_t) is f_s = −R_siteᵀ (F n + F_t)
(``tests/test_mujoco_plant.py`` checks the sign), so

    F_meas = −n · (R_site f_s)        (the tool is massless and F_t ⊥ n: the contact's F),
then the sensor faults (:class:`~forceqp.plants.contact.ForceSensor`: noise, bias, dropout).
``force_true`` is the normal component of the tool–surface contact force (``mj_contactForce``)
over the same step.

On a sphere or cylinder (:mod:`forceqp.plants.mujoco_model`) the normal n above is the shape's
at the tool sphere's centre (the contact normal of a sphere on a sphere or capsule), evaluated
with the mount's current position (:func:`~forceqp.plants.contact.surface_frame`) at each
physics step before the friction and at the latch. The reading's vector ``force_vec`` is the
force the surface exerts on the tool, −R_site f_s (normal force and friction), with the sensor's
noise and bias added along n (NaN in a dropout).

World faults act physically at the first sensing time ≥ their time: loss of contact moves the
surface body and its spring's anchor away along −n by the fault's distance (the spring keeps
its deflection and the surface springs to its new rest); a stiffness jump multiplies the slide
joint's stiffness.

What it does not model: actuator torque limits, motor dynamics and rotor inertia (unless the
robot model carries armature), joint friction (unless the model has it), encoder quantisation,
sensor filtering and communication delay; hard joint stops where the robot model has no
position limits (the chapter's D-H arm); collisions between links; a surface with lateral or
rotational compliance (the surface is one sprung plate moving along n); the tool's mass;
stiction (below v_reg the friction is viscous). The contact is MuJoCo's soft contact (a much
stiffer spring-damper in series with the surface's).
"""

from __future__ import annotations

import logging
import math

import mujoco
import numpy as np
import pinocchio as pin
from numba import njit

from .contact import ForceSensor, surface_frame
from . import mujoco_model as mm
from .base import Plant, Sensed

#: A joint angle beyond this (rad) counts as a runaway state (as the kinematic plant).
RUNAWAY_RAD = 1.0e3
#: Slip speed (m/s) below which the Coulomb friction turns viscous (the smallest v_reg).
V_SLIP = 1.0e-3

#: MuJoCo's warnings (e.g. "Nan, Inf or huge value in QACC") go to this logger at INFO instead
#: of MuJoCo's own print to stderr; the plant reports the failed step itself.
log = logging.getLogger(__name__)


def _log_mujoco_warning(message: str) -> None:
    log.info("MuJoCo: %s", message.strip())


def _route_mujoco_warnings() -> None:
    """Install :func:`_log_mujoco_warning` as MuJoCo's (process-wide) warning handler unless
    the process has one of its own."""
    if mujoco.get_mju_user_warning() is None:
        mujoco.set_mju_user_warning(_log_mujoco_warning)


@njit(cache=True)
def _coulomb(jacp, qvel, n, mu, fn, v_floor, h_over_2m, point, com, xfrc):
    """Write the Coulomb friction on the tool into ``xfrc`` (force, torque about ``com``; module
    docstring) from the tool point's Jacobian ``jacp`` (3 × nv) and ``qvel``; return |F_t|."""
    v = np.zeros(3)
    for r in range(3):
        acc = 0.0
        for i in range(qvel.shape[0]):
            acc += jacp[r, i] * qvel[i]
        v[r] = acc
    vn = n[0] * v[0] + n[1] * v[1] + n[2] * v[2]
    for r in range(3):
        v[r] -= vn * n[r]
    speed = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    limit = mu * fn
    v_reg = max(v_floor, limit * h_over_2m)
    g = -limit / max(speed, v_reg)
    f0, f1, f2 = g * v[0], g * v[1], g * v[2]
    r0, r1, r2 = point[0] - com[0], point[1] - com[1], point[2] - com[2]
    xfrc[0], xfrc[1], xfrc[2] = f0, f1, f2
    xfrc[3] = r1 * f2 - r2 * f1
    xfrc[4] = r2 * f0 - r0 * f2
    xfrc[5] = r0 * f1 - r1 * f0
    return abs(g) * speed


@njit(cache=True)
def _sensor_reading(R, f, n, world):
    """world = R f (the sensor's force in the world frame); return −n · world."""
    out = 0.0
    for r in range(3):
        world[r] = R[r, 0] * f[0] + R[r, 1] * f[1] + R[r, 2] * f[2]
        out += n[r] * world[r]
    return -out


@njit(cache=True)
def _force_vector(world, n, extra, out):
    """out = −world + extra n (the force on the tool, with the sensor's error along n)."""
    for r in range(3):
        out[r] = -world[r] + extra * n[r]


@njit(cache=True)
def _gather(qpos, qvel, xpos, xmat, jacp, theta, dtheta, x, R, xdot):
    """Copy the encoders and the tool pose into the reading, ẋ = J θ̇ (the site Jacobian's first
    n columns)."""
    n = theta.shape[0]
    for i in range(n):
        theta[i] = qpos[i]
        dtheta[i] = qvel[i]
    for r in range(3):
        x[r] = xpos[r]
        acc = 0.0
        for i in range(n):
            acc += jacp[r, i] * qvel[i]
        xdot[r] = acc
        for c in range(3):
            R[r, c] = xmat[r, c]


@njit(cache=True)
def _ramp_start(omega, ratio, h, ff, inc):
    """ff = (k_v/k_p) ω and inc = h ω in place; False (nothing written) if ω is not finite."""
    for i in range(omega.shape[0]):
        if not np.isfinite(omega[i]):
            return False
    for i in range(omega.shape[0]):
        ff[i] = ratio[i] * omega[i]
        inc[i] = h * omega[i]
    return True


@njit(cache=True)
def _ramp(qcmd, ff, inc, ctrl):
    """One physics step of the servo set-point: ctrl = q_cmd + ff, then q_cmd ← q_cmd + inc."""
    for i in range(qcmd.shape[0]):
        ctrl[i] = qcmd[i] + ff[i]
        qcmd[i] += inc[i]


@njit(cache=True)
def _finite_and_bounded(v, limit):
    for i in range(v.shape[0]):
        if not (abs(v[i]) <= limit):  # NaN fails too
            return False
    return True


class MujocoPlant(Plant):
    """The arm, the surface and the sensors in MuJoCo (module docstring).

    Args:
        model: the arm's Pinocchio model with inertias (its joints are the plant's joints).
        geometry: tool frame, surface, contact, timestep, gains (:class:`PlantGeometry`).
        sensor: the force sensor's faults (noise, bias, dropout).
        contact_loss_time, contact_loss_distance, stiffness_jump_time, stiffness_jump_factor:
            the world-side faults (a time of −1 means never), as in :class:`~forceqp.plants.contact.Surface`.
    """

    measures_velocity = True

    def __init__(self, model: pin.Model, geometry: mm.PlantGeometry, sensor: ForceSensor,
                 contact_loss_time: float = -1.0, contact_loss_distance: float = 0.05,
                 stiffness_jump_time: float = -1.0, stiffness_jump_factor: float = 4.0) -> None:
        self.n = model.nv
        self.geometry = geometry
        self.sensor = sensor
        _route_mujoco_warnings()
        self.m = mm.build_mujoco_model(model, geometry)
        self.d = mujoco.MjData(self.m)
        m, n = self.m, self.n
        self.h = float(m.opt.timestep)
        self._site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, mm.TOOL_SITE)
        tool = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, mm.TOOL_BODY)
        self._xfrc = self.d.xfrc_applied[tool]
        self._tool_com = self.d.xipos[tool]
        self.friction = float(geometry.friction)  # μ of the Coulomb friction
        sens = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, mm.FT_FORCE)
        self._f_adr = int(m.sensor_adr[sens])
        sj = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, mm.SURFACE_JOINT)
        self._sj, self._s_qadr, self._s_vadr = sj, int(m.jnt_qposadr[sj]), int(m.jnt_dofadr[sj])
        self._s_stiffness = float(m.jnt_stiffness[sj])
        self._loss = (float(contact_loss_time), float(contact_loss_distance))
        self._jump = (float(stiffness_jump_time), float(stiffness_jump_factor))
        self.normal = np.array(geometry.plane_normal, float)
        # the contact normal: the plane's own array, or the curved shape's at the tool sphere
        self._shape = geometry.surface()
        self._n_loc = self.normal if not self._shape.curved else self.normal.copy()
        self._p_loc = np.zeros(3)
        self._tool_geom_pos = self.d.geom_xpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM,
                                                                 mm.TOOL_GEOM)]
        self._surf_pos = self.d.xpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY,
                                                       mm.SURFACE_BODY)]
        self.kp = np.array(geometry.kp, float)
        self.kv = np.array(geometry.kv, float)
        self._ratio = self.kv / self.kp
        # preallocated per-step arrays
        self._qcmd = np.zeros(n)
        self._ff = np.zeros(n)
        self._inc = np.zeros(n)
        self._jacp = np.zeros((3, m.nv))
        self._cf = np.zeros(6)
        # forces of the latest physics step (after its mj_step2, see the module docstring):
        # the contact's normal force (also the next step's friction F_n), the friction applied,
        # the sensor's normal reading and its world-frame force
        self._f_normal = self._f_tangential = self._f_sensor_n = 0.0
        self._f_sensor_world = np.zeros(3)
        self._jac_current = False  # _jacp is the site Jacobian at the current state (sense)
        self._h_over_2m = 0.0  # h / (2 m_t), set at reset
        self._qpos = self.d.qpos[:n]
        self._qvel = self.d.qvel[:n]
        self._ctrl = self.d.ctrl
        self._sdata = self.d.sensordata[self._f_adr:self._f_adr + 3]
        self._xpos = self.d.site_xpos[self._site]
        self._xmat = self.d.site_xmat[self._site].reshape(3, 3)
        self._sensed = Sensed(n)
        self._k, self._dt, self._t0 = 0, 0.0, 0.0
        self._nsub = 1
        self._loss_done = self._jump_done = False
        self._badqacc = self.d.warning[mujoco.mjtWarning.mjWARN_BADQACC]  # a live view

    # -- seam ---------------------------------------------------------------------------
    def reset(self, theta0: np.ndarray, dtheta0: np.ndarray | None = None) -> None:
        m, d = self.m, self.d
        mujoco.mj_resetData(m, d)
        m.qpos_spring[self._s_qadr] = 0.0
        m.jnt_stiffness[self._sj] = self._s_stiffness
        self._qpos[:] = theta0
        self._qvel[:] = 0.0 if dtheta0 is None else dtheta0
        self._qcmd[:] = theta0
        self._ctrl[:] = theta0
        self._k, self._dt, self._t0 = 0, 0.0, 0.0
        self._loss_done = self._loss[0] < 0.0  # a time of −1: never
        self._jump_done = self._jump[0] < 0.0
        self.sensor.reset()
        mujoco.mj_forward(m, d)  # all stages at the initial state (step() expects mj_step1's)
        self._local_normal()
        self._h_over_2m = 0.5 * self.h / self._tangential_mass()
        self._f_normal = self._contact_force()
        self._latch_sensor()

    def _tangential_mass(self) -> float:
        """m_t: the smallest effective mass of the arm at the tool point in the surface plane,
        1 / λ_max(P J M⁻¹ Jᵀ P) with P = I − n nᵀ, at the current state (kg)."""
        m, d = self.m, self.d
        mujoco.mj_jacSite(m, d, self._jacp, None, self._site)
        self._jac_current = True
        minv_jt = np.zeros((3, m.nv))
        mujoco.mj_solveM(m, d, minv_jt, self._jacp)
        P = np.eye(3) - np.outer(self._n_loc, self._n_loc)
        lam = np.linalg.eigvalsh(P @ self._jacp @ minv_jt.T @ P)[-1]
        return 1.0 / lam if lam > 0.0 else math.inf

    def _time(self) -> float:
        return self._t0 + self._k * self._dt if self._dt else 0.0

    def step(self, omega: np.ndarray, dt: float) -> bool:
        if dt != self._dt:
            nsub = dt / self.h
            if abs(nsub - round(nsub)) > 1e-9 * max(1.0, nsub) or round(nsub) < 1:
                raise ValueError(f"dt = {dt} is not a whole multiple of the physics timestep {self.h}")
            self._t0, self._k, self._dt, self._nsub = self._time(), 0, dt, int(round(nsub))
        m, d = self.m, self.d
        qcmd, ff, inc, ctrl = self._qcmd, self._ff, self._inc, self._ctrl
        if not _ramp_start(omega, self._ratio, self.h, ff, inc):
            return False
        step1, step2 = mujoco.mj_step1, mujoco.mj_step2
        last = self._nsub - 1
        xfrc, mu = self._xfrc, self.friction
        curved = self._shape.curved
        for j in range(self._nsub):
            # the data holds the position and velocity stages at the current state (mj_step1):
            # mj_step2 adds the actuation/acceleration stages with this ctrl and integrates,
            # mj_step1 prepares the next state (same result as mj_step, without recomputing)
            _ramp(qcmd, ff, inc, ctrl)
            if mu > 0.0 and self._f_normal > 0.0 and d.ncon:  # in contact now, pressed last step
                if not self._jac_current:  # sense() left the Jacobian of this very state
                    mujoco.mj_jacSite(m, d, self._jacp, None, self._site)
                if curved:
                    self._local_normal()
                self._f_tangential = _coulomb(self._jacp, d.qvel, self._n_loc, mu,
                                              self._f_normal, V_SLIP, self._h_over_2m,
                                              self._xpos, self._tool_com, xfrc)
            elif self._f_tangential:
                xfrc[:] = 0.0
                self._f_tangential = 0.0
            step2(m, d)
            self._f_normal = self._contact_force()  # before mj_step1 replaces the constraints
            if j == last:
                if curved:
                    self._local_normal()
                self._latch_sensor()
            step1(m, d)
            self._jac_current = False
        self._k += 1
        if self._badqacc.number > 0:  # MuJoCo reset the state after a non-finite acceleration
            return False
        return _finite_and_bounded(self._qpos, RUNAWAY_RAD)

    def _apply_faults(self, t: float) -> bool:
        """Apply the world faults due at t; True if one was applied now."""
        applied = False
        lt, ld = self._loss
        if not self._loss_done and 0.0 <= lt <= t:
            self.m.qpos_spring[self._s_qadr] -= ld
            self.d.qpos[self._s_qadr] -= ld
            self._loss_done = applied = True
        jt, jf = self._jump
        if not self._jump_done and 0.0 <= jt <= t:
            self.m.jnt_stiffness[self._sj] = self._s_stiffness * jf
            self._jump_done = applied = True
        return applied

    def sense(self) -> Sensed:
        s, m, d = self._sensed, self.m, self.d
        t = self._time()
        s.t = t
        if not (self._loss_done and self._jump_done) and self._apply_faults(t):
            mujoco.mj_forward(m, d)  # the state or a spring changed: all stages again
            self._f_normal = self._contact_force()  # the forces of the moved world
            self._local_normal()
            self._latch_sensor()
        # positions and velocities are current (mj_step1): kinematics, Jacobian, encoders
        mujoco.mj_jacSite(m, d, self._jacp, None, self._site)
        self._jac_current = True
        _gather(self._qpos, self._qvel, self._xpos, self._xmat, self._jacp,
                s.theta, s.dtheta, s.x, s.R, s.xdot)
        s.force_true = self._f_normal
        s.force = self.sensor.measure(self._f_sensor_n, t)
        _force_vector(self._f_sensor_world, self._n_loc, s.force - self._f_sensor_n, s.force_vec)
        return s

    def _local_normal(self) -> None:
        """The contact normal of a curved shape at the tool sphere's centre now (module docstring)."""
        g = self._shape
        if g.curved:
            surface_frame(g.code, g.offset, g.normal, self._surf_pos, g.axis, g.radius,
                          self._tool_geom_pos, self._n_loc, self._p_loc)

    def _contact_force(self) -> float:
        """The contact normal force of the acceleration stage just computed (N)."""
        fn = 0.0
        for i in range(self.d.ncon):
            mujoco.mj_contactForce(self.m, self.d, i, self._cf)
            fn += self._cf[0]
        return fn

    def _latch_sensor(self) -> None:
        """Store the F/T sensor's reading of the acceleration stage just computed."""
        self._f_sensor_n = _sensor_reading(self._xmat, self._sdata, self._n_loc,
                                           self._f_sensor_world)

    # -- readings (also for tests): the forces of the last physics step ----------------
    def contact_normal_force(self) -> float:
        """Sum of the normal forces of the active contacts (N; the tool–surface pair only)."""
        return self._f_normal

    def contact_friction_force(self) -> float:
        """|F_t| of the Coulomb friction applied on the tool in the last physics step (N)."""
        return self._f_tangential

    def sensor_force_world(self) -> np.ndarray:
        """The F/T sensor's force in the world frame, R_site f_s (N; a new array)."""
        return self._f_sensor_world.copy()

    def surface_deflection(self) -> float:
        """How far the surface body sits below its spring's rest position (m, > 0 pressed)."""
        return float(self.m.qpos_spring[self._s_qadr] - self.d.qpos[self._s_qadr])

    def surface_offset(self) -> float:
        """n·p of the surface's top face now (m)."""
        return float(self.normal @ self.geometry.plane_point + self.d.qpos[self._s_qadr])

    @property
    def q_cmd(self) -> np.ndarray:
        """The servo's integrated set-point q_cmd (a view)."""
        return self._qcmd
