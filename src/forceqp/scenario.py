"""Scenario files: the TOML schema, its validation, and the typed :class:`Scenario` value.

A scenario is loaded by shipped name (``load_scenario("circle")``) or by path. Validation is
strict: a missing required key, an unknown key, a wrong type or vector length, a non-finite
number, a normal that is not unit (1e-9), in-plane axes that are not orthonormal or not in the
plane (1e-9), dt ≤ 0, duration ≤ 0, a limit with min > max, θ0 outside its limits, or a path
off the believed surface (``[surface] point_estimate``, default ``point``; 1e-9) raises one :class:`~forceqp.errors.ScenarioError` naming the file, the
key and the problem. The schema is documented in README.md ("Scenario schema").
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from importlib import resources
import pathlib
from typing import Any, Mapping

import numpy as np

from .adaptation import available as adaptation_laws
from .errors import ScenarioError
from .trajectory import (CirclePath, ConstantForce, ForceProfile, Path, PointsPath, RhodoneaPath,
                         SineForce)

UNIT_TOL = 1e-9
TASKS = ("pose", "position")
PATH_TYPES = ("points", "circle", "rhodonea")
FORCE_TYPES = ("constant", "sine")
ETA_CHOICES = ("measured", "printed")


@dataclass(frozen=True)
class RobotSpec:
    theta0: np.ndarray
    theta_min: np.ndarray
    theta_max: np.ndarray
    dtheta_min: np.ndarray
    dtheta_max: np.ndarray
    lengths: np.ndarray
    lengths_estimate: np.ndarray


@dataclass(frozen=True)
class SurfaceSpec:
    point: np.ndarray
    normal: np.ndarray
    stiffness: float
    damping: float
    stiffness_estimate: float
    damping_estimate: float
    point_estimate: np.ndarray | None = None  # the controller's belief of ``point`` (None: point)

    @property
    def believed_point(self) -> np.ndarray:
        """The point the controller believes the surface passes through (``point_estimate``)."""
        return self.point if self.point_estimate is None else self.point_estimate


@dataclass(frozen=True)
class ControllerSpec:
    alpha: float = 8.0
    epsilon: float = 0.002
    gamma_w: np.ndarray = field(default_factory=lambda: np.array([5000.0, 3000.0]))
    gamma_a: np.ndarray = field(default_factory=lambda: np.full(4, 100.0))
    adapt: bool = True
    eta: str = "measured"
    tangential_gain: float = 10.0
    orientation_gain: float = 10.0
    stiffness_range: np.ndarray = field(default_factory=lambda: np.array([100.0, 1.0e6]))
    damping_range: np.ndarray = field(default_factory=lambda: np.array([0.5, 1.0e4]))
    length_range: np.ndarray = field(default_factory=lambda: np.array([0.05, 1.0]))
    adaptation: str = "chapter"
    forgetting_time: float = 0.5
    rls_p0: np.ndarray = field(default_factory=lambda: np.array([1.0e9, 1.0e4]))
    estimate_surface_offset: bool = False
    contact_timeout: float = 0.2
    search_speed: float = 0.05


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
    controller: ControllerSpec = field(default_factory=ControllerSpec)
    faults: FaultSpec = field(default_factory=FaultSpec)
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

    def boolean(self, k: str, default: bool) -> bool:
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


def _limits(r: _Reader, lo: str, hi: str) -> tuple[np.ndarray, np.ndarray]:
    a, b = r.vector(lo, 7), r.vector(hi, 7)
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
        for i, p in enumerate(pts):
            _on_plane(r, f"points[{i}]", p, surface.believed_point, surface.normal)
        path: Path = PointsPath(points=pts, times=times)
    else:
        center = r.vector("center", 3)
        _on_plane(r, "center", center, surface.believed_point, surface.normal)
        omega = r.number("omega")
        u, v = _in_plane_axes(r, surface.normal)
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


def _parse_controller(top: _Reader) -> ControllerSpec:
    r = _table(top, "controller", False)
    if r is None:
        return ControllerSpec()
    d = ControllerSpec()
    ga_raw = r.raw("gamma_a", False)
    r.used.discard("gamma_a")
    if isinstance(ga_raw, list):
        gamma_a = r.vector("gamma_a", 4, positive=True)
    elif ga_raw is None:
        gamma_a = d.gamma_a
    else:
        gamma_a = np.full(4, r.number("gamma_a", positive=True))
    r.used.add("gamma_a")
    c = ControllerSpec(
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
    )
    r.finish()
    return c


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

    rr = _table(top, "robot", True)
    assert rr is not None
    theta0 = rr.vector("theta0", 7)
    theta_min, theta_max = _limits(rr, "theta_min", "theta_max")
    dtheta_min, dtheta_max = _limits(rr, "dtheta_min", "dtheta_max")
    outside = np.nonzero((theta0 < theta_min) | (theta0 > theta_max))[0]
    if outside.size:
        i = int(outside[0])
        raise rr.err("theta0", f"joint {i + 1} at {theta0[i]} rad is outside its limits "
                               f"[{theta_min[i]}, {theta_max[i]}]")
    lengths = rr.vector("lengths", 4, positive=True)
    lengths_est = rr.vector("lengths_estimate", 4, list(lengths), positive=True)
    rr.finish()
    robot = RobotSpec(theta0, theta_min, theta_max, dtheta_min, dtheta_max, lengths, lengths_est)

    sr = _table(top, "surface", True)
    assert sr is not None
    point = sr.vector("point", 3)
    normal = sr.vector("normal", 3)
    if abs(np.linalg.norm(normal) - 1.0) > UNIT_TOL:
        raise sr.err("normal", f"must be a unit vector (norm {np.linalg.norm(normal):.12g}, off 1 by more than 1e-9)")
    kp = sr.number("stiffness", positive=True)
    kd = sr.number("damping", positive=True)
    has_estimate = sr.raw("point_estimate", False) is not None
    point_estimate = sr.vector("point_estimate", 3) if has_estimate else None
    surface = SurfaceSpec(point, normal, kp, kd,
                          sr.number("stiffness_estimate", kp, positive=True),
                          sr.number("damping_estimate", kd, positive=True), point_estimate)
    sr.finish()

    path = _parse_path(top, surface)
    force = _parse_force(top)
    controller = _parse_controller(top)
    faults = _parse_faults(top)
    top.finish()
    return Scenario(name=name, duration=duration, dt=dt, task=task, robot=robot, surface=surface,
                    path=path, force=force, controller=controller, faults=faults,
                    description=description, settle_time=settle_time, source=source)


# --------------------------------------------------------------------------------------
# loading


def shipped_scenarios() -> dict[str, str]:
    """Shipped scenario names → descriptions."""
    out = {}
    for entry in sorted(resources.files("forceqp.scenarios").iterdir(), key=lambda p: p.name):
        if entry.name.endswith(".toml"):
            sc = _load_text(entry.read_text(encoding="utf-8"), f"forceqp/scenarios/{entry.name}")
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
    res = resources.files("forceqp.scenarios").joinpath(f"{s}.toml")
    if not res.is_file():
        names = ", ".join(shipped_scenarios())
        raise ScenarioError("", "", f"unknown scenario '{s}'; shipped: {names} (or give a path to a .toml file)")
    return _load_text(res.read_text(encoding="utf-8"), f"forceqp/scenarios/{s}.toml")
