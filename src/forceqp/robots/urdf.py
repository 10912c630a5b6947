"""Any serial arm from a URDF file (Pinocchio), with learnable translation parameters.

Chain. :class:`UrdfRobot` loads the file with ``pinocchio.buildModelFromUrdf`` (fixed base),
takes the chain of joints from the root to a named end-effector frame (a link or a fixed
frame), and locks every other joint at 0 (``buildReducedModel``): a gripper's fingers do not
move the tool. Joints in the chain are revolute, prismatic or continuous (a continuous joint
has no position limit: θ_min/θ_max = ∓inf, and its escape box uses the velocity limits alone);
any other joint type in the chain (floating, planar, spherical, …) is an error.

Kinematics. With the reduced model's joints 1..n, joint j placed at M_j = (E_j, t_j) in the
frame of joint j−1 and moving by X_j(θ_j), Pinocchio's pass gives the world frames
oM_j = oM_{j−1} M_j X_j(θ_j) with rotations R_j (R_0 = I). The controlled point is
c = t_f + E_f·tool_offset in the frame of joint n ((E_f, t_f) the end-effector frame's placement),
and with the base pose (R_b, b) in the world

    x(θ) = b + R_b [ Σ_j R_{j−1}(θ) t_j + Σ_{j prismatic} z_j θ_j + R_n(θ) c ],

z_j = R_j a_j the axis of joint j (a_j in its own frame). Each non-zero component t_{j,c}
(and c_c of the tool point) is one learnable parameter p_k with the unit direction
u_k(θ) = R_b R_{f_k}(θ) e_c, f_k the frame it is expressed in; a prismatic joint in the chain
adds one dimensionless parameter ``<joint>.scale`` (true value 1) with u_k = R_b z_j θ_j. Then

    x(θ, p) = b + Σ_k p_k u_k(θ),   J_pos(θ, p) = Σ_k p_k J_k(θ),   J_pos ω = Y(θ, ω) p exactly,

the generalisation of the chapter's eq. (3.3) with Y = [J_1 ω, …, J_np ω]. A revolute joint i
turns every vector attached to the frames after it: J_k[:, i] = (R_b z_i) × u_k for revolute
i ≤ f_k (0 otherwise); the prismatic term adds J_k[:, j] = R_b z_j. The base position and zero
components do not enter J; they are not parameters.

Identifiability from velocities. The law (3.11d) sees p only through ẋ = Y p: what it can
learn is the row space of Y(θ, ω) stacked over the motion. Two structural rules account for
the unidentified directions of the shipped arms:

- a component that no revolute joint before it turns away from its direction has u_k constant,
  J_k = 0, and is never identified: the root's placement, and a component along joint 1's axis
  expressed in joint 1's frame — the chapter's D1 (the iiwa14's ``iiwa_joint_1.z`` and
  ``iiwa_joint_2.z``, the panda's ``panda_joint1.z``, the UR5e's ``shoulder_lift_joint.z``);
- components along one line that the same joints turn enter only through their sum: a
  placement split around a joint that rotates about that line (the iiwa's 0.2045 m + 0.2155 m
  around joint 3, 0.1845 + 0.2155 around joint 5, 0.081 + 0.045 + tool around joint 7), or
  offsets along parallel joint axes (the shoulder offsets of a UR arm).

So on the iiwa14 the stacked regressors have rank 3 (the sums D3, D5, D7, never D1), as on the
chapter's arm; on the panda all but ``panda_joint1.z``, on the UR5e all but
``shoulder_lift_joint.z``. ``tests/test_robots_urdf.py`` checks these ranks. An initial error
that alternates in sign along such a sum (the scenario key ``kinematic_error``) cancels in it:
the estimated Jacobian is then exact in that direction.

Per step. :meth:`UrdfRobot.update` runs one Pinocchio ``forwardKinematics`` at θ and one
compiled kernel that reads the joint rotations through a zero-copy view of Pinocchio's data
and fills u_k, J_k, the axes and the tool rotation into preallocated arrays; the ``*_at``
methods combine them with any p (the true arm or the estimate). No model is rebuilt for a new
p̂, and nothing is allocated per call.
"""

from __future__ import annotations

import functools
import math
import pathlib
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numba import njit

from ..errors import RobotModelError
from .base import JointLimits, RobotModel

#: Components smaller than this (m) count as zero (rounding of composed fixed placements).
ZERO_TOL = 1e-12
#: Projection range of a prismatic joint's dimensionless scale parameter.
SCALE_RANGE = (0.5, 2.0)

_REVOLUTE = {"JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned"}
_CONTINUOUS = {"JointModelRUBX", "JointModelRUBY", "JointModelRUBZ",
               "JointModelRevoluteUnboundedUnaligned"}
_PRISMATIC = {"JointModelPX", "JointModelPY", "JointModelPZ", "JointModelPrismaticUnaligned"}
KIND_REVOLUTE, KIND_PRISMATIC = 0, 1


#: The URDF loader's error (kept as a name of this module; the type lives in the error tree).
RobotDescriptionError = RobotModelError


#: The frame :meth:`UrdfRobot.pinocchio_model` adds at the controlled point.
TOOL_FRAME = "forceqp_tool"


def rpy_matrix(rpy) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll) (the URDF convention)."""
    return np.asarray(pin.rpy.rpyToMatrix(*[float(v) for v in rpy]), float)


@dataclass(frozen=True)
class Chain:
    """What a URDF gives for one end effector: the reduced model and its parameters.

    ``params`` are the true values (m; 1 for a prismatic scale), ``param_frame[k]`` the joint
    frame index (0 = root) a component is expressed in, ``param_comp[k]`` its axis (0, 1, 2;
    −1 for a prismatic scale of joint ``param_frame[k]``), ``param_kind`` "length" or "scale".
    """

    robot_name: str
    model: pin.Model
    joint_names: tuple[str, ...]
    kinds: np.ndarray
    axes: np.ndarray
    unbounded: np.ndarray
    q_index: np.ndarray
    limits: JointLimits
    velocity_missing: tuple[str, ...]
    tool_rotation: np.ndarray
    param_names: tuple[str, ...]
    params: np.ndarray
    param_frame: np.ndarray
    param_comp: np.ndarray
    param_kind: tuple[str, ...]


def load_chain(path: str | pathlib.Path, end_effector: str,
               tool_offset=(0.0, 0.0, 0.0)) -> Chain:
    """Parse ``path`` and reduce it to the chain root → ``end_effector`` (module docstring).

    A file is parsed once per process: the chain is cached by (file, its size and modification
    time, end effector, tool offset); a chain is read-only (its users copy what they change).
    Raises :class:`RobotDescriptionError` (key ``urdf`` or ``end_effector``) for a missing or
    malformed file, an unknown frame, or a chain joint of an unsupported type.
    """
    p = pathlib.Path(path)
    if not p.is_file():
        raise RobotDescriptionError("urdf", f"no such URDF file: {p}")
    st = p.stat()
    return _cached_chain(str(p.resolve()), st.st_size, st.st_mtime_ns, str(end_effector),
                         tuple(float(v) for v in np.asarray(tool_offset, float).ravel()))


@functools.lru_cache(maxsize=32)
def _cached_chain(path: str, size: int, mtime_ns: int, end_effector: str,
                  tool_offset: tuple[float, ...]) -> Chain:
    return _parse_chain(pathlib.Path(path), end_effector, tool_offset)


def _parse_chain(p: pathlib.Path, end_effector: str, tool_offset) -> Chain:
    """:func:`load_chain` without the cache."""
    try:
        full = pin.buildModelFromUrdf(str(p))
    except Exception as exc:  # Pinocchio raises ValueError/RuntimeError with C++ text
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise RobotDescriptionError("urdf", f"malformed URDF {p}: {first}") from None
    if not full.existFrame(end_effector):
        links = [f.name for f in full.frames if f.type == pin.FrameType.BODY]
        raise RobotDescriptionError("end_effector", f"no frame '{end_effector}' in {p.name}; "
                                    f"its links: {', '.join(links)}")
    frame = full.frames[full.getFrameId(end_effector)]
    support = [j for j in full.supports[frame.parentJoint] if j != 0]
    if not support:
        raise RobotDescriptionError("end_effector", f"frame '{end_effector}' is not moved by any joint")
    for j in support:
        short = full.joints[j].shortname()
        if short not in _REVOLUTE | _CONTINUOUS | _PRISMATIC:
            raise RobotDescriptionError("urdf", f"joint '{full.names[j]}' moving '{end_effector}' is of "
                                        f"type {short}; only revolute, prismatic and continuous are supported")
    chain_set = set(support)
    locked = [j for j in range(1, full.njoints) if j not in chain_set]
    q_ref = pin.neutral(full)
    model = pin.buildReducedModel(full, locked, q_ref) if locked else full
    n = model.njoints - 1
    names = tuple(model.names[j] for j in range(1, n + 1))
    for j in range(1, n + 1):
        if model.parents[j] != j - 1:  # a reduced chain is serial and in order
            raise RobotDescriptionError("urdf", f"chain to '{end_effector}' is not serial at '{model.names[j]}'")
    data = model.createData()
    pin.computeJointJacobians(model, data, pin.neutral(model))
    kinds = np.zeros(n, np.int64)
    axes = np.zeros((n, 3))
    unbounded = np.zeros(n, np.bool_)
    q_index = np.zeros(n, np.int64)
    th_min, th_max, dth = np.zeros(n), np.zeros(n), np.zeros(n)
    missing = []
    for i in range(n):
        j = i + 1
        jm = model.joints[j]
        short = jm.shortname()
        R = data.oMi[j].rotation
        col = data.J[:, jm.idx_v]
        if short in _PRISMATIC:
            kinds[i] = KIND_PRISMATIC
            axis = R.T @ col[:3]
        else:
            axis = R.T @ col[3:]
        axes[i] = axis / np.linalg.norm(axis)
        q_index[i] = jm.idx_q
        v = float(model.velocityLimit[jm.idx_v])
        if not (math.isfinite(v) and v > 0):
            missing.append(names[i])
            v = math.nan
        dth[i] = v
        if short in _CONTINUOUS:
            unbounded[i] = True
            th_min[i], th_max[i] = -math.inf, math.inf
        else:
            lo, hi = float(model.lowerPositionLimit[jm.idx_q]), float(model.upperPositionLimit[jm.idx_q])
            th_min[i] = lo if math.isfinite(lo) else -math.inf
            th_max[i] = hi if math.isfinite(hi) else math.inf
    limits = JointLimits(th_min, th_max, -dth, dth)
    # learnable parameters: non-zero placement components along the chain, prismatic scales,
    # the tool point's components
    pnames, pvals, pframe, pcomp, pkind = [], [], [], [], []
    for j in range(1, n + 1):
        t = model.jointPlacements[j].translation
        for c in range(3):
            if abs(t[c]) > ZERO_TOL:
                pnames.append(f"{names[j - 1]}.{'xyz'[c]}")
                pvals.append(float(t[c]))
                pframe.append(j - 1)
                pcomp.append(c)
                pkind.append("length")
        if kinds[j - 1] == KIND_PRISMATIC:
            pnames.append(f"{names[j - 1]}.scale")
            pvals.append(1.0)
            pframe.append(j)
            pcomp.append(-1)
            pkind.append("scale")
    rframe = model.frames[model.getFrameId(end_effector)]
    if rframe.parentJoint != n:
        raise RobotDescriptionError("end_effector", f"frame '{end_effector}' is not on the last chain joint")
    tool = rframe.placement.translation + rframe.placement.rotation @ np.asarray(tool_offset, float)
    for c in range(3):
        if abs(tool[c]) > ZERO_TOL:
            pnames.append(f"tool.{'xyz'[c]}")
            pvals.append(float(tool[c]))
            pframe.append(n)
            pcomp.append(c)
            pkind.append("length")
    return Chain(full.name, model, names, kinds, axes, unbounded, q_index, limits, tuple(missing),
                 np.array(rframe.placement.rotation), tuple(pnames), np.array(pvals),
                 np.array(pframe, np.int64), np.array(pcomp, np.int64), tuple(pkind))


@njit(cache=True)
def _theta_to_q(theta, q_index, unbounded, q):
    """Pinocchio's q from θ (a continuous joint is stored as cos θ, sin θ)."""
    for i in range(theta.shape[0]):
        k = q_index[i]
        if unbounded[i]:
            q[k] = math.cos(theta[i])
            q[k + 1] = math.sin(theta[i])
        else:
            q[k] = theta[i]


@njit(cache=True)
def _basis(Rj, theta, kinds, axes, Rb, Rf, pframe, pcomp, Z, U, JK, R_tool):
    """Fill the world axes Z (3×n), directions U (3×np), J_k (np×3×n) and R_tool in place.

    ``Rj[j]`` is the model-frame rotation of joint j (0 = root). Module docstring for the math.
    """
    n = theta.shape[0]
    for i in range(n):
        mx = Rj[i + 1, 0, 0] * axes[i, 0] + Rj[i + 1, 0, 1] * axes[i, 1] + Rj[i + 1, 0, 2] * axes[i, 2]
        my = Rj[i + 1, 1, 0] * axes[i, 0] + Rj[i + 1, 1, 1] * axes[i, 1] + Rj[i + 1, 1, 2] * axes[i, 2]
        mz = Rj[i + 1, 2, 0] * axes[i, 0] + Rj[i + 1, 2, 1] * axes[i, 1] + Rj[i + 1, 2, 2] * axes[i, 2]
        for r in range(3):
            Z[r, i] = Rb[r, 0] * mx + Rb[r, 1] * my + Rb[r, 2] * mz
    for k in range(pframe.shape[0]):
        f, c = pframe[k], pcomp[k]
        if c >= 0:
            mx, my, mz = Rj[f, 0, c], Rj[f, 1, c], Rj[f, 2, c]
            ux = Rb[0, 0] * mx + Rb[0, 1] * my + Rb[0, 2] * mz
            uy = Rb[1, 0] * mx + Rb[1, 1] * my + Rb[1, 2] * mz
            uz = Rb[2, 0] * mx + Rb[2, 1] * my + Rb[2, 2] * mz
            last = f  # joints 0..f-1 (0-based) turn frame f
        else:  # prismatic scale of joint f (1-based): u = z θ
            j = f - 1
            ux, uy, uz = Z[0, j] * theta[j], Z[1, j] * theta[j], Z[2, j] * theta[j]
            last = j
        U[0, k], U[1, k], U[2, k] = ux, uy, uz
        for i in range(n):
            if i < last and kinds[i] == 0:
                zx, zy, zz = Z[0, i], Z[1, i], Z[2, i]
                JK[k, 0, i] = zy * uz - zz * uy
                JK[k, 1, i] = zz * ux - zx * uz
                JK[k, 2, i] = zx * uy - zy * ux
            else:
                JK[k, 0, i] = 0.0
                JK[k, 1, i] = 0.0
                JK[k, 2, i] = 0.0
        if c < 0:
            j = f - 1
            JK[k, 0, j] = Z[0, j]
            JK[k, 1, j] = Z[1, j]
            JK[k, 2, j] = Z[2, j]
    for r in range(3):
        for s in range(3):
            acc = 0.0
            for a in range(3):
                for b in range(3):
                    acc += Rb[r, a] * Rj[n, a, b] * Rf[b, s]
            R_tool[r, s] = acc


@njit(cache=True)
def _position(U, base, params, out):
    """x = b + Σ_k p_k u_k."""
    for r in range(3):
        acc = base[r]
        for k in range(params.shape[0]):
            acc += U[r, k] * params[k]
        out[r] = acc


@njit(cache=True)
def _jacobian(JK, Z, kinds, params, out):
    """J_pos = Σ_k p_k J_k (rows 0–2); angular rows (3–5 if present): revolute axes, 0 for prismatic."""
    n = Z.shape[1]
    for r in range(3):
        for j in range(n):
            acc = 0.0
            for k in range(params.shape[0]):
                acc += params[k] * JK[k, r, j]
            out[r, j] = acc
    if out.shape[0] == 6:
        for r in range(3):
            for j in range(n):
                out[3 + r, j] = Z[r, j] if kinds[j] == 0 else 0.0


@njit(cache=True)
def _regressor(JK, omega, out):
    """Y[:, k] = J_k ω."""
    for k in range(JK.shape[0]):
        for r in range(3):
            acc = 0.0
            for j in range(omega.shape[0]):
                acc += JK[k, r, j] * omega[j]
            out[r, k] = acc


def _rotation_view(data: pin.Data, count: int) -> np.ndarray | None:
    """A zero-copy (count, 3, 3) view of ``data.oMi[0..count-1].rotation`` (None if the layout
    is not one evenly strided block)."""
    views = [data.oMi[j].rotation for j in range(count)]
    addr = [v.__array_interface__["data"][0] for v in views]
    step = addr[1] - addr[0] if count > 1 else 0
    if any(addr[j + 1] - addr[j] != step for j in range(count - 1)) or views[0].strides != (8, 24):
        return None
    return np.lib.stride_tricks.as_strided(views[0], shape=(count, 3, 3), strides=(step, 8, 24),
                                           writeable=False)


class UrdfRobot(RobotModel):
    """Pose, world-aligned Jacobian and regressor of a URDF chain for any parameter vector p.

    Args:
        path: the URDF file.
        end_effector: a frame (link or fixed frame) of the file; the chain ends there.
        tool_offset: the controlled point in the end-effector frame (m).
        base_position, base_rpy: the base pose in the world (m; roll, pitch, yaw in rad).
        limits: joint limits replacing the URDF's (None: the URDF's; a joint without a usable
            velocity limit then raises :class:`RobotDescriptionError`).
        chain: an already loaded :class:`Chain` (skips parsing).
    """

    tool_frame = TOOL_FRAME

    def __init__(self, path: str | pathlib.Path, end_effector: str, tool_offset=(0.0, 0.0, 0.0),
                 base_position=(0.0, 0.0, 0.0), base_rpy=(0.0, 0.0, 0.0),
                 limits: JointLimits | None = None, chain: Chain | None = None) -> None:
        ch = chain if chain is not None else load_chain(path, end_effector, tool_offset)
        if limits is None:
            if ch.velocity_missing:
                raise RobotDescriptionError("dtheta_max", "joint(s) without a usable velocity limit "
                                            f"(0 or missing) in the URDF: {', '.join(ch.velocity_missing)}")
            limits = ch.limits
        self.chain = ch
        self.name = ch.robot_name
        self.n = len(ch.joint_names)
        self.joint_names = ch.joint_names
        self.n_params = len(ch.params)
        self.param_names = ch.param_names
        self.true_params = ch.params.copy()
        self.limits = limits
        self.model = ch.model
        self.data = ch.model.createData()
        self._q = pin.neutral(self.model)
        self._Rb = rpy_matrix(base_rpy)
        self._b = np.asarray(base_position, float).copy()
        self._Rf = np.ascontiguousarray(ch.tool_rotation)
        self._kinds, self._axes = ch.kinds, np.ascontiguousarray(ch.axes)
        self._unb, self._qi = ch.unbounded, ch.q_index
        self._pframe, self._pcomp = ch.param_frame, ch.param_comp
        self._Z = np.zeros((3, self.n))
        self._U = np.zeros((3, self.n_params))
        self._JK = np.zeros((self.n_params, 3, self.n))
        self._R = np.eye(3)
        self._Rj_view = _rotation_view(self.data, self.n + 1)
        self._Rj = self._Rj_view if self._Rj_view is not None else np.zeros((self.n + 1, 3, 3))
        self._theta = np.zeros(self.n)
        self._check_view()

    def _check_view(self) -> None:
        """The zero-copy view must read what Pinocchio wrote (else copy per update)."""
        if self._Rj_view is None:
            return
        rng = np.random.default_rng(0)
        theta = rng.uniform(-1.0, 1.0, self.n)
        _theta_to_q(theta, self._qi, self._unb, self._q)
        pin.forwardKinematics(self.model, self.data, self._q)
        for j in range(self.n + 1):
            if not np.array_equal(self._Rj_view[j], self.data.oMi[j].rotation):
                self._Rj_view = None
                self._Rj = np.zeros((self.n + 1, 3, 3))
                return

    # -- one Pinocchio pass per configuration -------------------------------------------
    def update(self, theta: np.ndarray) -> None:
        """Forward kinematics at θ; the ``*_at`` methods then use θ."""
        self._theta[:] = theta
        _theta_to_q(self._theta, self._qi, self._unb, self._q)
        pin.forwardKinematics(self.model, self.data, self._q)
        if self._Rj_view is None:
            for j in range(self.n + 1):
                self._Rj[j] = self.data.oMi[j].rotation
        _basis(self._Rj, self._theta, self._kinds, self._axes, self._Rb, self._Rf, self._pframe,
               self._pcomp, self._Z, self._U, self._JK, self._R)

    def position_at(self, params: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """x(θ, p) = b + Σ_k p_k u_k(θ) (m)."""
        if out is None:
            out = np.empty(3)
        _position(self._U, self._b, params, out)
        return out

    def rotation(self) -> np.ndarray:
        """World rotation of the end-effector frame (independent of p)."""
        return self._R

    def jacobian_at(self, params: np.ndarray, rows: int = 6, out: np.ndarray | None = None) -> np.ndarray:
        """World-aligned J(θ, p) (rows×n): rows 0–2 linear, 3–5 angular."""
        if out is None:
            out = np.empty((rows, self.n))
        _jacobian(self._JK, self._Z, self._kinds, params, out)
        return out

    def regressor(self, omega: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Y(θ, ω) = [J_1 ω, …, J_np ω] (3×n_params): J_pos(θ, p) ω = Y(θ, ω) p."""
        if out is None:
            out = np.empty((3, self.n_params))
        _regressor(self._JK, omega, out)
        return out

    @property
    def revolute(self) -> np.ndarray:
        """True per revolute or continuous joint of the chain, False per prismatic one."""
        return self._kinds == KIND_REVOLUTE

    def pin_configuration(self, theta: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Pinocchio's q of θ (a continuous joint is stored as cos θ, sin θ; size the model's nq)."""
        _theta_to_q(np.asarray(theta, float), self._qi, self._unb, q)
        return q

    def pinocchio_model(self, params: np.ndarray | None = None) -> pin.Model:
        """A Pinocchio model of this chain that puts the tool where x(θ, p) does.

        A copy of the reduced URDF model with the base pose applied to the first joint's
        placement, every learnable translation component set from p (default: the URDF's
        values), and a frame :data:`TOOL_FRAME` on the last joint at the controlled point with
        the end-effector frame's rotation. Inertias are the URDF's: the physics plant and the
        replay are generated from it. A prismatic scale other than 1 has no such model
        (ValueError).
        """
        p = self.true_params if params is None else np.asarray(params, float)
        if p.shape != (self.n_params,):
            raise ValueError(f"{self.n_params} parameters expected, got shape {p.shape}")
        ch = self.chain
        model = pin.Model(ch.model)
        tool = np.zeros(3)
        for k, (kind, frame, comp) in enumerate(zip(ch.param_kind, ch.param_frame.tolist(),
                                                    ch.param_comp.tolist())):
            if kind == "scale":
                if abs(p[k] - 1.0) > 1e-12:
                    raise ValueError(f"parameter {ch.param_names[k]} = {p[k]}: a prismatic scale "
                                     "other than 1 has no Pinocchio model")
                continue
            if frame == self.n:
                tool[comp] = p[k]
            else:
                M = model.jointPlacements[frame + 1]
                t = np.array(M.translation)
                t[comp] = p[k]
                model.jointPlacements[frame + 1] = pin.SE3(M.rotation, t)
        model.jointPlacements[1] = pin.SE3(self._Rb, self._b) * model.jointPlacements[1]
        model.addFrame(pin.Frame(TOOL_FRAME, self.n, pin.SE3(self._Rf, tool), pin.FrameType.OP_FRAME))
        return model

    def param_ranges(self, length_range) -> tuple[np.ndarray, np.ndarray]:
        """Projection box of each parameter for (3.11d) (:func:`param_ranges`)."""
        return param_ranges(self.chain.param_kind, self.true_params, length_range)


def param_ranges(kinds, params, length_range) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) per parameter: a length p with the URDF's sign s keeps s·p in ``length_range``
    (m); a prismatic scale stays in :data:`SCALE_RANGE`."""
    n = len(kinds)
    lo, hi = np.empty(n), np.empty(n)
    a, b = float(length_range[0]), float(length_range[1])
    for k, (kind, v) in enumerate(zip(kinds, params)):
        if kind == "scale":
            lo[k], hi[k] = SCALE_RANGE
        elif v > 0:
            lo[k], hi[k] = a, b
        else:
            lo[k], hi[k] = -b, -a
    return lo, hi
