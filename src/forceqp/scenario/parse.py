"""TOML → :class:`~forceqp.scenario.schema.Scenario`: the one place that knows the key names
and their errors.

A scenario is loaded by shipped name (``load_scenario("circle")``) or by path. Validation is
strict: a missing required key, an unknown key, a wrong type or vector length, a non-finite
number, a normal that is not unit (1e-9), in-plane axes that are not orthonormal or not in the
plane (1e-9), dt ≤ 0, duration ≤ 0, a limit with min > max, θ0 outside its limits, or a path
off the believed surface (``[surface] point_estimate``, default ``point``; 1e-9) raises one
:class:`~forceqp.errors.ScenarioError` naming the file, the key and the problem. The schema is
documented in README.md ("Scenario schema").

``[surface] shape`` is "plane" (``point``, ``normal``, ``point_estimate``), "sphere" (``center``,
``radius``) or "cylinder" (``center``, unit ``axis``, ``radius``), with ``center_estimate`` and
``radius_estimate`` (default: the truth) and ``normal`` the physics mount's direction (default
[0, 0, 1]); a key of another shape is an error, and a path on a curved surface is not checked
against it (the controller projects it; its u, v must be orthonormal). ``[controller]``
``approach_speed``, ``force_ramp_time``, ``normal_filter_time`` (> 0) and
``normal_estimation`` ("model", "force") are README's "Contact".

``[robot]`` selects the arm with ``model``: the chapter's D-H iiwa (``"iiwa-dh"``, default:
``theta0``, the four limit vectors and ``lengths`` required), a shipped URDF robot
(:data:`forceqp.robots.registry.ROBOTS`) or the user's own (``"urdf"`` with ``urdf``, a path
relative to the scenario file or absolute, and ``end_effector``). URDF models take
``tool_offset``, ``base_position``, ``base_rpy``, ``kinematic_error`` and optional limit
overrides (default: the URDF's); ``theta0`` has one entry per joint of the chain. A missing or
malformed URDF, an unknown frame, an unsupported joint type, a joint without a usable velocity
limit, a θ0 of the wrong length (the message names the chain's joints) or outside the limits,
``lengths`` with a URDF model, and an initial estimate outside the parameters' projection box
are ScenarioErrors.

``[robot] acceleration_limits`` (rad/s², one positive entry per joint; default: the shipped
robot's published values, :data:`forceqp.robots.registry.ROBOTS`, none for ``iiwa-dh`` and
``urdf``) and ``[controller] objective`` (:mod:`forceqp.control.objectives`), ``objective_gain``,
``joint_weights`` (one positive entry per joint; required by "weighted") and
``acceleration_bounds`` ("none", "box", "viable"). Acceleration bounds on a robot without
acceleration limits, or "weighted" without weights, are ScenarioErrors.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from importlib import resources
import pathlib
from typing import Any, Mapping

import numpy as np

from ..adaptation import available as adaptation_laws
from ..control.bounds import ACCELERATION_BOUNDS
from ..control.config import ControllerConfig
from ..control.objectives import OBJECTIVES
from ..control.trajectory import (CirclePath, ConstantForce, ForceProfile, Path, PointsPath,
                                 RhodoneaPath, SineForce)
from ..control.surface import NORMAL_ESTIMATION
from ..errors import RobotModelError, ScenarioError
from ..plants.contact import SHAPES
from ..robots.registry import ROBOTS
from ..robots.urdf import load_chain, param_ranges
from .schema import FaultSpec, PlantSpec, RobotSpec, Scenario, SurfaceSpec

UNIT_TOL = 1e-9
TASKS = ("pose", "position")
PATH_TYPES = ("points", "circle", "rhodonea")
FORCE_TYPES = ("constant", "sine")
ETA_CHOICES = ("measured", "printed")
PLANT_TYPES = ("kinematic", "mujoco")


# --------------------------------------------------------------------------------------
# schema


class _Reader:
    """Typed access to one table of a parsed TOML document, with error context."""

    def __init__(self, source: str, table: Mapping[str, Any], prefix: str) -> None:
        self.source, self.table, self.prefix = source, table, prefix
        self.used: set[str] = set()

    def key(self, k: str) -> str:
        return f"{self.prefix}{k}"

    def err(self, k: str, msg: str) -> ScenarioError:
        return ScenarioError(self.source, self.key(k), msg)

    def has(self, k: str) -> bool:
        return k in self.table

    def raw(self, k: str, required: bool) -> Any:
        self.used.add(k)
        if k not in self.table:
            if required:
                raise self.err(k, "missing required key")
            return None
        return self.table[k]

    def number(self, k: str, default: float | None = None, *, positive: bool = False,
               nonneg: bool = False) -> float:
        v = self.raw(k, default is None)
        if v is None:
            return float(default)  # type: ignore[arg-type]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.err(k, f"must be a number, got {type(v).__name__} {v!r}")
        v = float(v)
        if not math.isfinite(v):
            raise self.err(k, f"must be finite, got {v}")
        if positive and v <= 0:
            raise self.err(k, f"must be > 0, got {v}")
        if nonneg and v < 0:
            raise self.err(k, f"must be >= 0, got {v}")
        return v

    def integer(self, k: str, default: int) -> int:
        v = self.raw(k, False)
        if v is None:
            return default
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.err(k, f"must be an integer, got {v!r}")
        return int(v)

    def string(self, k: str, default: str | None = None, choices: tuple[str, ...] | None = None) -> str:
        v = self.raw(k, default is None)
        if v is None:
            return default  # type: ignore[return-value]
        if not isinstance(v, str):
            raise self.err(k, f"must be a string, got {type(v).__name__} {v!r}")
        if choices is not None and v not in choices:
            raise self.err(k, f"must be one of {', '.join(repr(c) for c in choices)}, got {v!r}")
        return v

    def boolean(self, k: str, default: bool | None) -> bool | None:
        v = self.raw(k, False)
        if v is None:
            return default
        if not isinstance(v, bool):
            raise self.err(k, f"must be true or false, got {v!r}")
        return v

    def vector(self, k: str, length: int | None, default: Any = None, *, positive: bool = False) -> np.ndarray:
        v = self.raw(k, default is None)
        if v is None:
            return np.array(default, dtype=float)
        if not isinstance(v, list):
            raise self.err(k, f"must be a list of numbers, got {type(v).__name__} {v!r}")
        if length is not None and len(v) != length:
            raise self.err(k, f"must have {length} entries, got {len(v)}")
        for i, e in enumerate(v):
            if isinstance(e, bool) or not isinstance(e, (int, float)):
                raise self.err(k, f"entry {i} must be a number, got {e!r}")
            if not math.isfinite(float(e)):
                raise self.err(k, f"entry {i} must be finite, got {e}")
            if positive and float(e) <= 0:
                raise self.err(k, f"entry {i} must be > 0, got {e}")
        return np.array(v, dtype=float)

    def matrix(self, k: str, cols: int) -> np.ndarray:
        v = self.raw(k, True)
        if not isinstance(v, list) or not v:
            raise self.err(k, f"must be a non-empty list of {cols}-vectors")
        rows = []
        for i, row in enumerate(v):
            if not isinstance(row, list) or len(row) != cols:
                raise self.err(k, f"entry {i} must be a list of {cols} numbers, got {row!r}")
            for e in row:
                if isinstance(e, bool) or not isinstance(e, (int, float)) or not math.isfinite(float(e)):
                    raise self.err(k, f"entry {i} must hold finite numbers, got {row!r}")
            rows.append(row)
        return np.array(rows, dtype=float)

    def range_pair(self, k: str, default: tuple[float, float]) -> np.ndarray:
        r = self.vector(k, 2, list(default), positive=True)
        if r[0] > r[1]:
            raise self.err(k, f"min {r[0]} > max {r[1]}")
        return r

    def finish(self) -> None:
        unknown = sorted(set(self.table) - self.used)
        if unknown:
            raise self.err(unknown[0], "unknown key (misspelt?); valid keys here: "
                           + ", ".join(sorted(self.used)))


def _table(parent: _Reader, k: str, required: bool) -> _Reader | None:
    v = parent.raw(k, required)
    if v is None:
        return None
    if not isinstance(v, dict):
        raise parent.err(k, f"must be a table [{k}], got {type(v).__name__}")
    return _Reader(parent.source, v, f"{k}.")


def _limits(r: _Reader, lo: str, hi: str, n: int = 7, default_lo: Any = None,
            default_hi: Any = None) -> tuple[np.ndarray, np.ndarray]:
    a, b = r.vector(lo, n, default_lo), r.vector(hi, n, default_hi)
    bad = np.nonzero(a > b)[0]
    if bad.size:
        i = int(bad[0])
        raise r.err(lo, f"min > max at joint {i + 1}: {a[i]} > {b[i]} (see '{r.key(hi)}')")
    return a, b


def _on_plane(r: _Reader, k: str, p: np.ndarray, point: np.ndarray, normal: np.ndarray) -> None:
    off = float(np.dot(p - point, normal))
    if abs(off) > UNIT_TOL:
        raise r.err(k, f"is {off:.3g} m off the surface (the believed one: [surface] "
                       "point_estimate, default point; must lie on it to 1e-9)")


def _in_plane_axes(r: _Reader, normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    u = r.vector("u", 3)
    v = r.vector("v", 3)
    for name, w in (("u", u), ("v", v)):
        if abs(np.linalg.norm(w) - 1.0) > UNIT_TOL:
            raise r.err(name, f"must be a unit vector (norm {np.linalg.norm(w):.12g})")
        if abs(np.dot(w, normal)) > UNIT_TOL:
            raise r.err(name, f"must lie in the surface plane (dot with normal {np.dot(w, normal):.3g})")
    if abs(np.dot(u, v)) > UNIT_TOL:
        raise r.err("v", f"u and v must be orthogonal (u·v = {np.dot(u, v):.3g})")
    return u, v


#: ``[robot] model``: the chapter's D-H arm, the shipped URDF robots, or a URDF of your own.
ROBOT_MODELS = ("iiwa-dh", *ROBOTS, "urdf")
_URDF_ONLY_KEYS = ("urdf", "end_effector", "tool_offset", "base_position", "base_rpy",
                   "kinematic_error")


def _scenario_dir(source: str) -> pathlib.Path:
    """The folder a relative ``robot.urdf`` is resolved against (the scenario file's)."""
    p = pathlib.Path(source)
    return p.parent.resolve() if p.is_file() else pathlib.Path.cwd()


def _check_theta0(r: _Reader, theta0: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                  names: tuple[str, ...] | None = None) -> None:
    outside = np.nonzero((theta0 < lo) | (theta0 > hi))[0]
    if outside.size:
        i = int(outside[0])
        who = f"joint {i + 1}" + (f" ({names[i]})" if names else "")
        raise r.err("theta0", f"{who} at {theta0[i]} rad is outside its limits [{lo[i]}, {hi[i]}]")


def _parse_robot(top: _Reader) -> RobotSpec:
    """``[robot]``: the chapter's D-H arm (default) or a URDF chain (README, "Your robot")."""
    rr = _table(top, "robot", True)
    assert rr is not None
    model = rr.string("model", "iiwa-dh", ROBOT_MODELS)
    if model == "iiwa-dh":
        for k in _URDF_ONLY_KEYS:
            if rr.has(k):
                raise rr.err(k, "not valid with model = 'iiwa-dh' (only for URDF models)")
        theta0 = rr.vector("theta0", 7)
        theta_min, theta_max = _limits(rr, "theta_min", "theta_max")
        dtheta_min, dtheta_max = _limits(rr, "dtheta_min", "dtheta_max")
        _check_theta0(rr, theta0, theta_min, theta_max)
        lengths = rr.vector("lengths", 4, positive=True)
        lengths_est = rr.vector("lengths_estimate", 4, list(lengths), positive=True)
        accel = _acceleration_limits(rr, 7, None)
        rr.finish()
        return RobotSpec(theta0, theta_min, theta_max, dtheta_min, dtheta_max, lengths, lengths_est,
                         acceleration_limits=accel)
    for k in ("lengths", "lengths_estimate"):
        if rr.has(k):
            raise rr.err(k, f"only with model = 'iiwa-dh' (model '{model}' learns its joint "
                            "placements: see kinematic_error)")
    if model == "urdf":
        raw = rr.string("urdf")
        path = pathlib.Path(raw)
        if not path.is_absolute():
            path = _scenario_dir(rr.source) / path
        end_effector = rr.string("end_effector")
    else:
        if rr.has("urdf"):
            raise rr.err("urdf", f"only with model = 'urdf' (model '{model}' is a shipped robot)")
        shipped = ROBOTS[model]
        path = shipped.path
        end_effector = rr.string("end_effector", shipped.end_effector)
    tool_offset = rr.vector("tool_offset", 3, [0.0, 0.0, 0.0])
    base_position = rr.vector("base_position", 3, [0.0, 0.0, 0.0])
    base_rpy = rr.vector("base_rpy", 3, [0.0, 0.0, 0.0])
    kinematic_error = rr.number("kinematic_error", 0.0)
    try:
        chain = load_chain(path, end_effector, tool_offset)
    except RobotModelError as exc:
        raise rr.err(exc.key, exc.problem) from None
    names, n = chain.joint_names, len(chain.joint_names)
    raw0 = rr.raw("theta0", True)
    if isinstance(raw0, list) and len(raw0) != n:
        raise rr.err("theta0", f"must have {n} entries, one per joint of the chain to "
                               f"'{end_effector}' ({', '.join(names)}), got {len(raw0)}")
    theta0 = rr.vector("theta0", n)
    lim = chain.limits
    theta_min, theta_max = _limits(rr, "theta_min", "theta_max", n, lim.theta_min, lim.theta_max)
    dtheta_min, dtheta_max = _limits(rr, "dtheta_min", "dtheta_max", n, lim.dtheta_min,
                                     lim.dtheta_max)
    bad = [names[i] for i in range(n) if not (np.isfinite(dtheta_min[i]) and np.isfinite(dtheta_max[i]))]
    if bad:
        raise rr.err("dtheta_max", f"joint(s) without a usable velocity limit (0 or missing) in "
                                   f"{path.name}: {', '.join(bad)}; give dtheta_min and dtheta_max")
    _check_theta0(rr, theta0, theta_min, theta_max, names)
    accel = _acceleration_limits(rr, n, None if model == "urdf" else ROBOTS[model].acceleration_limits)
    rr.finish()
    params = chain.params.copy()
    estimate = params.copy()
    sign = 1.0
    for k, kind in enumerate(chain.param_kind):
        if kind == "length":
            estimate[k] += sign * kinematic_error
            sign = -sign
    return RobotSpec(theta0, theta_min, theta_max, dtheta_min, dtheta_max, params, estimate,
                     model=model, urdf=str(path), end_effector=end_effector,
                     tool_offset=tool_offset, base_position=base_position, base_rpy=base_rpy,
                     kinematic_error=kinematic_error, joint_names=names,
                     param_names=chain.param_names, param_kinds=chain.param_kind,
                     acceleration_limits=accel)


def _acceleration_limits(rr: _Reader, n: int, default) -> np.ndarray | None:
    """``[robot] acceleration_limits``: n positive numbers (rad/s²), or the shipped default."""
    if rr.has("acceleration_limits"):
        return rr.vector("acceleration_limits", n, positive=True)
    return None if default is None else np.array(default, dtype=float)


def _check_param_ranges(top: _Reader, robot: RobotSpec, controller: "ControllerConfig") -> None:
    """A URDF model's true and initial parameters must lie in their projection boxes (3.11d)."""
    if robot.model == "iiwa-dh":
        return
    lo, hi = param_ranges(robot.param_kinds, robot.lengths, controller.length_range)
    for what, key, vec in (("true value", "controller.length_range", robot.lengths),
                           ("initial estimate", "robot.kinematic_error", robot.lengths_estimate)):
        bad = np.nonzero((vec < lo) | (vec > hi))[0]
        if bad.size:
            k = int(bad[0])
            raise ScenarioError(top.source, key,
                                f"the {what} {vec[k]:.6g} of parameter '{robot.param_names[k]}' lies "
                                f"outside its projection range [{lo[k]:.6g}, {hi[k]:.6g}] (a length keeps "
                                "its URDF sign and its magnitude in controller.length_range)")



def _check_acceleration(top: _Reader, robot: RobotSpec, controller: ControllerConfig) -> None:
    """Acceleration-level bounds need the robot's acceleration limits."""
    if controller.acceleration_bounds != "none" and robot.acceleration_limits is None:
        raise ScenarioError(top.source, "controller.acceleration_bounds",
                            f"{controller.acceleration_bounds!r} needs the robot's joint acceleration "
                            f"limits, and model '{robot.model}' has none (its maker publishes none): "
                            "give [robot] acceleration_limits (rad/s², one per joint)")


def _unit(r: _Reader, k: str, default: Any = None) -> np.ndarray:
    v = r.vector(k, 3, default)
    if abs(np.linalg.norm(v) - 1.0) > UNIT_TOL:
        raise r.err(k, f"must be a unit vector (norm {np.linalg.norm(v):.12g}, off 1 by more than 1e-9)")
    return v


#: Keys of ``[surface]`` by shape (besides stiffness, damping and their estimates).
PLANE_KEYS = ("point", "point_estimate")
CURVED_KEYS = ("center", "radius", "axis", "center_estimate", "radius_estimate")


def _parse_surface(top: _Reader) -> SurfaceSpec:
    """``[surface]``: shape = "plane" (default: point, normal, point_estimate), "sphere"
    (center, radius) or "cylinder" (center, axis, radius), with center_estimate and
    radius_estimate (default: the truth) and normal (default [0, 0, 1]: the physics plant's
    mount direction). A key of another shape is an error."""
    sr = _table(top, "surface", True)
    assert sr is not None
    shape = sr.string("shape", "plane", SHAPES)
    kp = sr.number("stiffness", positive=True)
    kd = sr.number("damping", positive=True)
    kp_hat = sr.number("stiffness_estimate", kp, positive=True)
    kd_hat = sr.number("damping_estimate", kd, positive=True)
    if shape == "plane":
        for k in CURVED_KEYS:
            if sr.has(k):
                raise sr.err(k, 'only with shape = "sphere" or "cylinder"')
        point = sr.vector("point", 3)
        normal = _unit(sr, "normal")
        has_estimate = sr.raw("point_estimate", False) is not None
        point_estimate = sr.vector("point_estimate", 3) if has_estimate else None
        sr.finish()
        return SurfaceSpec(point, normal, kp, kd, kp_hat, kd_hat, point_estimate)
    for k in PLANE_KEYS:
        if sr.has(k):
            raise sr.err(k, f'only with shape = "plane" (a {shape} has center and radius)')
    if shape == "sphere" and sr.has("axis"):
        raise sr.err("axis", 'only with shape = "cylinder"')
    center = sr.vector("center", 3)
    radius = sr.number("radius", positive=True)
    axis = _unit(sr, "axis") if shape == "cylinder" else None
    normal = _unit(sr, "normal", [0.0, 0.0, 1.0])
    center_est = sr.vector("center_estimate", 3) if sr.has("center_estimate") else None
    radius_est = sr.number("radius_estimate", positive=True) if sr.has("radius_estimate") else None
    sr.finish()
    return SurfaceSpec(center, normal, kp, kd, kp_hat, kd_hat, shape=shape, radius=radius,
                       axis=axis, center_estimate=center_est, radius_estimate=radius_est)


def _orthonormal_axes(r: _Reader) -> tuple[np.ndarray, np.ndarray]:
    """u, v unit and orthogonal (a path on a curved surface: its plane is free, the path is
    projected onto the surface)."""
    u, v = _unit(r, "u"), _unit(r, "v")
    if abs(np.dot(u, v)) > UNIT_TOL:
        raise r.err("v", f"u and v must be orthogonal (u·v = {np.dot(u, v):.3g})")
    return u, v


def _parse_path(top: _Reader, surface: SurfaceSpec) -> Path:
    r = _table(top, "path", True)
    assert r is not None
    kind = r.string("type", choices=PATH_TYPES)
    if kind == "points":
        pts = r.matrix("points", 3)
        times = r.vector("times", len(pts))
        if np.any(np.diff(times) <= 0):
            raise r.err("times", "must be strictly increasing")
        if times[0] != 0.0:
            raise r.err("times", f"must start at 0.0, got {times[0]}")
        if surface.shape == "plane":
            for i, p in enumerate(pts):
                _on_plane(r, f"points[{i}]", p, surface.believed_point, surface.normal)
        path: Path = PointsPath(points=pts, times=times)
    else:
        center = r.vector("center", 3)
        if surface.shape == "plane":
            _on_plane(r, "center", center, surface.believed_point, surface.normal)
        omega = r.number("omega")
        if surface.shape == "plane":
            u, v = _in_plane_axes(r, surface.normal)
        else:
            u, v = _orthonormal_axes(r)
        if kind == "circle":
            path = CirclePath(center=center, radius=r.number("radius", positive=True), omega=omega,
                              u=u, v=v)
        else:
            path = RhodoneaPath(center=center, amplitude_u=r.number("amplitude_u"),
                                amplitude_v=r.number("amplitude_v"), omega=omega,
                                petals_k=r.number("petals_k", positive=True), u=u, v=v)
    r.finish()
    return path


def _parse_force(top: _Reader) -> ForceProfile:
    r = _table(top, "force", True)
    assert r is not None
    kind = r.string("type", choices=FORCE_TYPES)
    if kind == "constant":
        force: ForceProfile = ConstantForce(value=r.number("value", nonneg=True))
    else:
        force = SineForce(offset=r.number("offset"), amplitude=r.number("amplitude"),
                          omega=r.number("omega"))
    r.finish()
    return force


def _parse_controller(top: _Reader, n_params: int = 4, n_joints: int = 7) -> ControllerConfig:
    """``[controller]``; ``gamma_a`` has one entry per learnable kinematic parameter,
    ``joint_weights`` one per joint."""
    r = _table(top, "controller", False)
    d = ControllerConfig()
    if r is None:
        return d if n_params == 4 else dataclasses.replace(d, gamma_a=np.full(n_params, d.gamma_a[0]))
    ga_raw = r.raw("gamma_a", False)
    r.used.discard("gamma_a")
    if isinstance(ga_raw, list):
        gamma_a = r.vector("gamma_a", n_params, positive=True)
    elif ga_raw is None:
        gamma_a = np.full(n_params, d.gamma_a[0])
    else:
        gamma_a = np.full(n_params, r.number("gamma_a", positive=True))
    r.used.add("gamma_a")
    c = ControllerConfig(
        alpha=r.number("alpha", d.alpha, positive=True),
        epsilon=r.number("epsilon", d.epsilon, positive=True),
        gamma_w=r.vector("gamma_w", 2, list(d.gamma_w), positive=True),
        gamma_a=gamma_a,
        adapt=r.boolean("adapt", d.adapt),
        eta=r.string("eta", d.eta, ETA_CHOICES),
        tangential_gain=r.number("tangential_gain", d.tangential_gain, nonneg=True),
        orientation_gain=r.number("orientation_gain", d.orientation_gain, nonneg=True),
        stiffness_range=r.range_pair("stiffness_range", (100.0, 1.0e6)),
        damping_range=r.range_pair("damping_range", (0.5, 1.0e4)),
        length_range=r.range_pair("length_range", (0.05, 1.0)),
        adaptation=r.string("adaptation", d.adaptation, tuple(adaptation_laws())),
        forgetting_time=r.number("forgetting_time", d.forgetting_time, positive=True),
        rls_p0=r.vector("rls_p0", 2, list(d.rls_p0), positive=True),
        estimate_surface_offset=r.boolean("estimate_surface_offset", d.estimate_surface_offset),
        contact_timeout=r.number("contact_timeout", d.contact_timeout, positive=True),
        search_speed=r.number("search_speed", d.search_speed, positive=True),
        contact_recovery=r.boolean("contact_recovery", None),  # None: by law (recovers_contact)
        objective=r.string("objective", d.objective, tuple(OBJECTIVES)),
        objective_gain=r.number("objective_gain", d.objective_gain, nonneg=True),
        joint_weights=(r.vector("joint_weights", n_joints, positive=True)
                       if r.has("joint_weights") else None),
        acceleration_bounds=r.string("acceleration_bounds", d.acceleration_bounds,
                                     ACCELERATION_BOUNDS),
        **_contact_keys(r, d),
    )
    if c.objective == "weighted" and c.joint_weights is None:
        raise r.err("objective", f"'weighted' needs joint_weights ({n_joints} positive numbers, "
                                 "one per joint)")
    r.finish()
    return c


def _contact_keys(r: _Reader, d: ControllerConfig) -> dict[str, Any]:
    """The guarded approach and normal estimation keys of ``[controller]``."""
    speed = r.number("approach_speed", positive=True) if r.has("approach_speed") else None
    return dict(
        approach_speed=speed,
        force_ramp_time=r.number("force_ramp_time", d.force_ramp_time, positive=True),
        normal_estimation=r.string("normal_estimation", d.normal_estimation, NORMAL_ESTIMATION),
        normal_filter_time=r.number("normal_filter_time", d.normal_filter_time, positive=True),
    )


def _parse_faults(top: _Reader) -> FaultSpec:
    r = _table(top, "faults", False)
    if r is None:
        return FaultSpec()
    d = FaultSpec()
    f = FaultSpec(
        force_noise_std=r.number("force_noise_std", d.force_noise_std, nonneg=True),
        force_bias=r.number("force_bias", d.force_bias),
        seed=r.integer("seed", d.seed),
        dropout_start=r.number("dropout_start", d.dropout_start),
        dropout_duration=r.number("dropout_duration", d.dropout_duration, nonneg=True),
        contact_loss_time=r.number("contact_loss_time", d.contact_loss_time),
        contact_loss_distance=r.number("contact_loss_distance", d.contact_loss_distance),
        stiffness_jump_time=r.number("stiffness_jump_time", d.stiffness_jump_time),
        stiffness_jump_factor=r.number("stiffness_jump_factor", d.stiffness_jump_factor, positive=True),
    )
    r.finish()
    return f


#: Keys of ``[plant]`` that only the physics plant reads.
MUJOCO_PLANT_KEYS = ("timestep", "friction", "tool_radius", "surface_mass", "servo_bandwidth",
                     "servo_kp", "servo_kv", "gravity")


def _parse_plant(top: _Reader, dt: float, n_joints: int) -> PlantSpec:
    """The ``[plant]`` table (defaults: the kinematic plant). A physics-only key with
    type = "kinematic", a timestep that does not divide dt, servo_bandwidth given with
    servo_kp/servo_kv, or only one of servo_kp/servo_kv is an error."""
    r = _table(top, "plant", False)
    if r is None:
        return PlantSpec()
    d = PlantSpec()
    kind = r.string("type", d.type, PLANT_TYPES)
    if kind == "kinematic":
        extra = [k for k in MUJOCO_PLANT_KEYS if r.has(k)]
        if extra:
            raise r.err(extra[0], 'applies to the physics plant only (type = "mujoco"), '
                                  'not to type = "kinematic"')
        r.finish()
        return PlantSpec()
    h = r.number("timestep", d.timestep, positive=True)
    ratio = dt / h
    if h > dt or abs(ratio - round(ratio)) > 1e-9 * ratio:
        raise r.err("timestep", f"must divide dt = {dt} s into a whole number of steps "
                                f"(dt / timestep = {ratio:.6g})")
    if r.has("servo_kp") != r.has("servo_kv"):
        missing = "servo_kv" if r.has("servo_kp") else "servo_kp"
        raise r.err(missing, "servo_kp and servo_kv must be given together")
    kp = kv = None
    if r.has("servo_kp"):
        if r.has("servo_bandwidth"):
            raise r.err("servo_bandwidth", "give either servo_bandwidth or servo_kp/servo_kv")
        kp = r.vector("servo_kp", n_joints, positive=True)
        kv = r.vector("servo_kv", n_joints, positive=True)
    p = PlantSpec(
        type=kind, timestep=h,
        friction=r.number("friction", d.friction, nonneg=True),
        tool_radius=r.number("tool_radius", d.tool_radius, positive=True),
        surface_mass=r.number("surface_mass", d.surface_mass, positive=True),
        servo_bandwidth=r.number("servo_bandwidth", d.servo_bandwidth, positive=True),
        servo_kp=kp, servo_kv=kv,
        gravity=r.boolean("gravity", d.gravity),
    )
    r.finish()
    return p


def scenario_from_dict(data: Mapping[str, Any], source: str = "<dict>") -> Scenario:
    """Validate a parsed scenario document (the TOML's dict) and return a :class:`Scenario`."""
    if not isinstance(data, Mapping):
        raise ScenarioError(source, "", "a scenario must be a TOML table")
    top = _Reader(source, data, "")
    name = top.string("name")
    description = top.string("description", "")
    duration = top.number("duration", positive=True)
    dt = top.number("dt", positive=True)
    task = top.string("task", choices=TASKS)
    settle_time = top.number("settle_time", 2.0, nonneg=True)

    robot = _parse_robot(top)

    surface = _parse_surface(top)

    path = _parse_path(top, surface)
    force = _parse_force(top)
    controller = _parse_controller(top, len(robot.lengths), len(robot.theta0))
    _check_param_ranges(top, robot, controller)
    _check_acceleration(top, robot, controller)
    faults = _parse_faults(top)
    plant = _parse_plant(top, dt, len(robot.theta0))
    top.finish()
    return Scenario(name=name, duration=duration, dt=dt, task=task, robot=robot, surface=surface,
                    path=path, force=force, controller=controller, faults=faults,
                    plant=plant, description=description, settle_time=settle_time, source=source)


# --------------------------------------------------------------------------------------
# loading


def shipped_scenarios() -> dict[str, str]:
    """Shipped scenario names → descriptions."""
    out = {}
    for entry in sorted(resources.files("forceqp.scenario.shipped").iterdir(), key=lambda p: p.name):
        if entry.name.endswith(".toml"):
            sc = _load_text(entry.read_text(encoding="utf-8"), f"forceqp/scenario/shipped/{entry.name}")
            out[entry.name[:-5]] = sc.description
    return out


def _load_text(text: str, source: str) -> Scenario:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(source, "", f"malformed TOML: {exc}") from None
    return scenario_from_dict(data, source)


def load_scenario(name_or_path: str | pathlib.Path | Scenario) -> Scenario:
    """Load a shipped scenario by name (``"circle"``) or a TOML file by path.

    A string that names an existing file, or ends in ``.toml``, is a path; anything else is
    looked up among the shipped scenarios (an unknown name lists them).
    """
    if isinstance(name_or_path, Scenario):
        return name_or_path
    s = str(name_or_path)
    p = pathlib.Path(s)
    if p.is_file() or s.endswith(".toml") or "/" in s:
        if not p.is_file():
            raise ScenarioError(s, "", "no such scenario file")
        try:
            text = p.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise ScenarioError(s, "", f"cannot read file: {exc}") from None
        return _load_text(text, s)
    res = resources.files("forceqp.scenario.shipped").joinpath(f"{s}.toml")
    if not res.is_file():
        names = ", ".join(shipped_scenarios())
        raise ScenarioError("", "", f"unknown scenario '{s}'; shipped: {names} (or give a path to a .toml file)")
    return _load_text(res.read_text(encoding="utf-8"), f"forceqp/scenario/shipped/{s}.toml")
