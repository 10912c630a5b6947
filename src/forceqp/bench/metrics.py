"""Summary metrics of one closed-loop run: the columns of ``summary.csv``.

Inputs are the trace (:mod:`forceqp.loop.recorder`, one row per control step), a few facts about the
scenario (:func:`scenario_info`) and, optionally, the per-step accuracy records of
:class:`forceqp.bench.accuracy.AccuracyObserver`.

Definitions (t_k = k dt; n = the surface's unit normal; P_t = I − n nᵀ):

* tangential (in-surface) position error  e_k = ‖P_t (x_k − x_d,k)‖₂  (m); on a sphere or
  cylinder n = n(x_k), the true surface's normal at the traced tool point
  (:class:`~forceqp.plants.contact.SurfaceGeometry`, from :func:`scenario_info`);
* segments: the path's target switches, ``Scenario.segment_starts()`` = s_0 = 0 < s_1 < …;
  the segment of t is the last s_i ≤ t;
* steady state: t ≥ s_i + settle_time for the segment s_i containing t (the scenario's
  ``settle_time``, 2 s in the shipped ones) — everything after settle_time from the start and
  from each target switch;
* settle_time_s: for each segment reached by the run, the time from its start after which e
  stays ≤ ``CRITERIA.settle_band_m`` to the end of the segment (0 if it never leaves the band); the maximum over
  segments; NaN when some segment never enters-and-stays (including a run that ends inside
  the band's excursion);
* pos_rmse_m, pos_err_max_m, ori_rmse_rad, force_rmse_n, force_err_max_n: RMSE / max of e,
  of ``ori_err_rad``, and of F_true − F_d (the true contact force, not the sensor reading)
  over the steady state (NaN when the run has no steady-state step);
* constraint metrics over every step: max_angle_violation_rad = max of ``angle_violation``
  (θ_k outside [θ⁻, θ⁺]), max_velocity_violation_rad_s = max of ``velocity_violation`` (the
  applied ω_k outside [θ̇⁻, θ̇⁺]), violation_steps = steps where either exceeds
  ``CRITERIA.bound_tol`` (:mod:`forceqp.bench.criteria`);
* infeasible_steps = steps whose backend status is ``infeasible``; failures = steps whose
  status is not ``optimal``; fallback_steps = steps where the loop applied its least-squares
  fallback;
* eq_residual_* = ‖A ω − b‖∞ of the backend's output (trace column); sol_err_*, obj_gap_*
  from the accuracy records (NaN without them);
* solve_us_* from the backend's own solve time; step_us_median over the whole control step
  (accuracy checks excluded); deadline_misses = steps with step_us > ``CRITERIA.deadline_us``;
* impact_peak_n = the largest true contact force F_true over the :data:`IMPACT_WINDOW_S` (0.5 s)
  after the first contact (the first step with F_true > 0; NaN without contact);
* normal_err_rmse_deg = the RMSE of the angle (degrees) between the controller's normal
  estimate n̂_k (trace columns ``n_hat_x/y/z``) and the true normal n(x_k) at the traced tool
  point, over the contact steps (``contact_state`` 1 contact or 3 landing); NaN without contact
  steps or without the columns;
* peak_qdot_norm = max_k ‖ω_k‖₂ on the kinematic plant (where θ̇ is the command); on a plant
  that measures θ̇ (``plant`` = ``mujoco``) max_k ‖θ̇_k‖₂ of the measured velocity (trace
  column ``qdot_norm``); max_velocity_violation_rad_s likewise reads the trace's
  ``velocity_violation``, which the loop computes on the measured θ̇ there;
* qdot_track_err_max = max_k max_i |θ̇_k,i − ω_k−1,i| (trace column ``qdot_track_err``: the
  measured velocity against the command held over the previous period) over t ≥
  :data:`TRACK_SKIP_S` (0.1 s); 0 on the kinematic plant; NaN for a trace without the column;
* accel_max_rad_s2 = max over steps k and joints i of |θ̇_k,i − θ̇_k−1,i| / dt with θ̇ the
  trace's ``dtheta_i`` (the applied command, the kinematic plant's velocity) and θ̇_−1 = 0 (the
  arm starts at rest); accel_violation_rad_s2 = max over k, i of |θ̈_k,i| − ā_i and 0 (0 without
  acceleration limits ā, ``[robot] acceleration_limits``);
* kinetic_energy_js = Σ_k ½ θ̇_kᵀ M(θ_k) θ̇_k dt (J·s), M the joint-space mass matrix of the
  plant's TRUE arm (:class:`~forceqp.robots.dynamics.MassMatrix` with the true parameters), θ̇_k
  the trace's ``dtheta_i`` (the velocity held over [t_k, t_k + dt) on the kinematic plant);
  NaN without :func:`dynamics_series` or for an arm without inertias;
* joint_drift_rad = ‖θ(t_s + T) − θ(t_s)‖₂ over one period T of a periodic path (a circle:
  2π/|ω|; a rhodonea with an integer k: 2π/|ω|) from the settle time t_s (the scenario's
  ``settle_time``), θ linearly interpolated between steps; NaN for another path or a run
  shorter than t_s + T;
* manipulability_min = min_k √det(J Jᵀ) of the true arm's task Jacobian (the task's m rows)
  at θ_k (NaN without :func:`dynamics_series`);
* kp_hat_final, kd_hat_final = the last step's estimates;
  lengths_err_final_m = ‖p̂_final − p_true‖∞ over the arm's learnable kinematic parameters
  (the chapter's four lengths on ``iiwa-dh``; the URDF placement components otherwise).

Any arm: the joint count n and the parameter count n_params are read from the trace's own
columns (``theta_1..theta_n``, ``a_hat_1..a_hat_n_params``, :func:`trace_dims`); ``robot`` is
the robot model's name (``iiwa-dh``, ``iiwa14``, ``panda``, ``ur5e``, or the URDF's robot name
for ``model = "urdf"``); ``plant`` the scenario's ``[plant] type`` (``kinematic``, ``mujoco``);
``adaptation`` the adaptation law that ran (``[controller] adaptation``: ``chapter``,
``normalized``, ``rls``); ``objective`` the step QP's objective (``[controller] objective``,
:mod:`forceqp.control.objectives`).

:func:`regressor_error` gives ‖Y â − ẋ‖² of Fig. 3.5g recomputed with the scenario's robot model.
"""

from __future__ import annotations

import math
import re
from typing import Any, Mapping, Sequence

import numpy as np
import pandas as pd

from .criteria import CRITERIA
from ..plants.contact import SurfaceGeometry
from ..scenario.build import robot_model
from ..robots import IiwaKinematics
from ..robots.dynamics import MassMatrix

SUMMARY_COLUMNS: tuple[str, ...] = (
    "scenario", "robot", "plant", "solver", "profile", "adaptation", "objective", "task", "dt", "duration", "steps",
    "pos_rmse_m", "pos_err_max_m", "ori_rmse_rad", "force_rmse_n", "force_err_max_n", "impact_peak_n",
    "normal_err_rmse_deg", "settle_time_s", "max_angle_violation_rad", "max_velocity_violation_rad_s",
    "violation_steps", "infeasible_steps", "fallback_steps", "failures",
    "eq_residual_median", "eq_residual_max", "sol_err_median", "sol_err_max", "obj_gap_median",
    "solve_us_median", "solve_us_p99", "solve_us_max", "setup_us", "step_us_median", "period_us_median",
    "deadline_misses", "peak_qdot_norm", "qdot_track_err_max", "accel_max_rad_s2", "accel_violation_rad_s2",
    "kinetic_energy_js", "joint_drift_rad", "manipulability_min", "kp_hat_final", "kd_hat_final", "lengths_err_final_m",
)
#: s after the first contact over which impact_peak_n is taken.
IMPACT_WINDOW_S = 0.5
#: s from the start skipped by qdot_track_err_max (the servos' start-up).
TRACK_SKIP_S = 0.1
STRING_COLUMNS = ("scenario", "robot", "plant", "solver", "profile", "adaptation", "objective",
                  "task")
INT_COLUMNS = ("steps", "violation_steps", "infeasible_steps", "fallback_steps", "failures",
               "deadline_misses")
#: dtype of every summary column ("str", "int64" or "float64").
SUMMARY_DTYPES: dict[str, str] = {
    c: ("str" if c in STRING_COLUMNS else "int64" if c in INT_COLUMNS else "float64")
    for c in SUMMARY_COLUMNS
}



def _column_names(trace: Any) -> list[str]:
    cols = getattr(trace, "columns", None)
    return [str(c) for c in (cols if cols is not None else trace.keys())]


def _numbered(trace: Any, prefix: str) -> list[str]:
    """``prefix1 … prefixN`` present in the trace, N the largest run of consecutive numbers."""
    have = set(_column_names(trace))
    pat = re.compile(re.escape(prefix) + r"(\d+)$")
    nums = {int(m.group(1)) for c in have if (m := pat.match(c))}
    k = 0
    while k + 1 in nums:
        k += 1
    return [f"{prefix}{i}" for i in range(1, k + 1)]


def trace_dims(trace: Any) -> tuple[int, int]:
    """(n, n_params) of a trace: its ``theta_i`` and ``a_hat_i`` column counts.

    Raises ValueError when the ``dtheta_i`` count differs from the ``theta_i`` count.
    """
    n = len(_numbered(trace, "theta_"))
    if len(_numbered(trace, "dtheta_")) != n:
        raise ValueError(f"the trace has {n} theta_i columns but {len(_numbered(trace, 'dtheta_'))} dtheta_i")
    return n, len(_numbered(trace, "a_hat_"))


def joint_columns(trace: Any, prefix: str = "theta_") -> list[str]:
    """The trace's ``theta_1..theta_n`` (or ``dtheta_…``, ``a_hat_…``) column names."""
    return _numbered(trace, prefix)


def robot_name(scenario: Any) -> str:
    """The summary's ``robot``: the model name (``iiwa-dh``, a shipped robot), or for
    ``model = "urdf"`` the URDF's robot name."""
    rb = scenario.robot
    if rb.model != "urdf":
        return str(rb.model)

    return str(robot_model(scenario).name)


def scenario_info(scenario: Any) -> dict[str, Any]:
    """The facts about a :class:`~forceqp.scenario.Scenario` the metrics and figures need
    (plain lists, JSON-serialisable, stored with each run so figures redraw without it)."""
    rb, sf = scenario.robot, scenario.surface
    return {
        "name": scenario.name,
        "robot": robot_name(scenario),
        "plant": str(getattr(getattr(scenario, "plant", None), "type", "kinematic")),
        "adaptation": str(getattr(scenario.controller, "adaptation", "chapter")),
        "objective": str(getattr(scenario.controller, "objective", "velocity")),
        "acceleration_bounds": str(getattr(scenario.controller, "acceleration_bounds", "none")),
        "acceleration_limits": (None if getattr(rb, "acceleration_limits", None) is None
                                else [float(v) for v in rb.acceleration_limits]),
        "path_period": path_period(scenario.path),
        "n": int(rb.n),
        "n_params": int(len(rb.lengths)),
        "param_names": [str(v) for v in rb.param_names],
        "source": scenario.source,
        "description": scenario.description,
        "task": scenario.task,
        "duration": float(scenario.duration),
        "dt": float(scenario.dt),
        "settle_time": float(scenario.settle_time),
        "segment_starts": [float(s) for s in scenario.segment_starts()],
        "normal": [float(v) for v in sf.normal],
        "theta_min": [float(v) for v in rb.theta_min],
        "theta_max": [float(v) for v in rb.theta_max],
        "dtheta_min": [float(v) for v in rb.dtheta_min],
        "dtheta_max": [float(v) for v in rb.dtheta_max],
        "lengths": [float(v) for v in rb.lengths],
        "lengths_estimate": [float(v) for v in rb.lengths_estimate],
        "stiffness": float(sf.stiffness),
        "damping": float(sf.damping),
        **_surface_info(sf),
    }


def path_period(path: Any) -> float | None:
    """The period T (s) of a periodic path: 2π/|ω| for a circle and for a rhodonea with an
    integer k; None otherwise (points, a non-integer k, ω = 0)."""
    kind = getattr(path, "type", "")
    omega = float(getattr(path, "omega", 0.0) or 0.0)
    if omega == 0.0 or kind not in ("circle", "rhodonea"):
        return None
    if kind == "rhodonea" and float(path.petals_k) != round(float(path.petals_k)):
        return None
    return 2.0 * math.pi / abs(omega)


def dynamics_series(trace: Any, scenario: Any) -> dict[str, np.ndarray]:
    """Per step, with the scenario's TRUE arm: ``kinetic_energy_j`` = ½ θ̇_kᵀ M(θ_k) θ̇_k (J;
    NaN for an arm without inertias) and ``manipulability`` = √det(J_t J_tᵀ) of the task rows
    J_t of J(θ_k, p) (θ̇_k the trace's ``dtheta_i``). Rows after a non-finite θ are NaN."""
    robot = robot_model(scenario)
    p = np.asarray(scenario.robot.params, float)
    rows = int(scenario.rows)
    try:
        mass: MassMatrix | None = MassMatrix(robot, p)
    except ValueError:
        mass = None
    theta = np.column_stack([np.asarray(trace[c], float) for c in joint_columns(trace, "theta_")])
    dtheta = np.column_stack([np.asarray(trace[c], float) for c in joint_columns(trace, "dtheta_")])
    steps = theta.shape[0]
    energy = np.full(steps, np.nan)
    manip = np.full(steps, np.nan)
    J = np.zeros((rows, robot.n))
    for k in range(steps):
        if not (np.isfinite(theta[k]).all() and np.isfinite(dtheta[k]).all()):
            break
        robot.update(theta[k])
        robot.jacobian_at(p, rows, out=J)
        manip[k] = math.sqrt(max(float(np.linalg.det(J @ J.T)), 0.0))
        if mass is not None:
            energy[k] = mass.kinetic_energy(theta[k], dtheta[k])
    return {"kinetic_energy_j": energy, "manipulability": manip}


def acceleration_stats(omega: np.ndarray, dt: float, limits: Sequence[float] | None) -> tuple[float, float]:
    """(max_k,i |ω_k,i − ω_k−1,i|/dt with ω_−1 = 0, max(max_k,i |θ̈_k,i| − ā_i, 0) or 0 without
    limits); NaN, NaN for an empty trace."""
    if omega.shape[0] == 0:
        return math.nan, math.nan
    acc = np.abs(np.diff(omega, axis=0, prepend=np.zeros((1, omega.shape[1])))) / dt
    peak = float(np.max(acc))
    if limits is None:
        return peak, 0.0
    excess = acc - np.asarray(limits, float)[None, :]
    return peak, max(float(np.max(excess)), 0.0)


def joint_drift(t: np.ndarray, theta: np.ndarray, t_s: float, period: float | None) -> float:
    """‖θ(t_s + T) − θ(t_s)‖₂ with θ interpolated linearly in t (NaN without a period or when
    the trace ends before t_s + T)."""
    if period is None or t.size == 0 or t_s + period > t[-1] + 1e-9 or t_s < t[0]:
        return math.nan
    a = np.array([np.interp(t_s, t, theta[:, i]) for i in range(theta.shape[1])])
    b = np.array([np.interp(t_s + period, t, theta[:, i]) for i in range(theta.shape[1])])
    return float(np.linalg.norm(b - a))


def _surface_info(sf: Any) -> dict[str, Any]:
    """The true surface's shape for :func:`surface_geometry`."""
    shape = str(getattr(sf, "shape", "plane"))
    axis = getattr(sf, "axis", None)
    return {"surface_shape": shape, "surface_point": [float(v) for v in sf.point],
            "surface_radius": float(getattr(sf, "radius", 0.0)),
            "surface_axis": None if axis is None else [float(v) for v in axis]}


def surface_geometry(info: Mapping[str, Any]) -> SurfaceGeometry:
    """The true surface of a run from its :func:`scenario_info` (a plane through the origin
    with ``normal`` for records without the surface keys: only its normal is used)."""
    shape = str(info.get("surface_shape", "plane"))
    point = info.get("surface_point", [0.0, 0.0, 0.0])
    return SurfaceGeometry(shape, point, info["normal"], center=point,
                           radius=float(info.get("surface_radius", 0.0)),
                           axis=info.get("surface_axis"))


def true_normals(trace: Any, geometry: SurfaceGeometry) -> np.ndarray:
    """n(x_k) of the true surface at the traced tool points, (steps, 3)."""
    x = np.column_stack([np.asarray(trace[c], float) for c in ("x", "y", "z")])
    out, n, p = np.empty_like(x), np.zeros(3), np.zeros(3)
    for k in range(x.shape[0]):
        geometry.frame(x[k], n, p)
        out[k] = n
    return out


def normal_error_deg(trace: Any, geometry: SurfaceGeometry) -> np.ndarray:
    """∠(n̂_k, n(x_k)) per step (degrees; atan2(‖n̂ × n‖, n̂·n), exact 0 for equal vectors)."""
    nh = np.column_stack([np.asarray(trace[c], float) for c in ("n_hat_x", "n_hat_y", "n_hat_z")])
    nt = true_normals(trace, geometry)
    cross = np.linalg.norm(np.cross(nh, nt), axis=1)
    return np.degrees(np.arctan2(cross, np.einsum("ij,ij->i", nh, nt)))


def tangential_error(trace: Any, normal: Sequence[float],
                     normals: np.ndarray | None = None) -> np.ndarray:
    """e_k = ‖(I − n nᵀ)(x_k − x_d,k)‖₂ per step (m), n normalised here (or, ``normals``, a unit
    normal per step)."""
    e = np.column_stack([np.asarray(trace[c], float) - np.asarray(trace[c + "_d"], float)
                         for c in ("x", "y", "z")])
    if normals is not None:
        et = e - normals * np.einsum("ij,ij->i", e, normals)[:, None]
        return np.sqrt(np.einsum("ij,ij->i", et, et))
    n = np.asarray(normal, float)
    n = n / np.linalg.norm(n)
    et = e - np.outer(e @ n, n)
    return np.sqrt(np.einsum("ij,ij->i", et, et))


def segment_index(t: np.ndarray, segment_starts: Sequence[float]) -> np.ndarray:
    """Index of the segment containing each t (the last start ≤ t; 0 before the first)."""
    starts = np.asarray(segment_starts, float)
    idx = np.searchsorted(starts, np.asarray(t, float) + 1e-12, side="right") - 1
    return np.clip(idx, 0, len(starts) - 1)


def steady_state_mask(t: np.ndarray, segment_starts: Sequence[float], settle_time: float) -> np.ndarray:
    """True where t ≥ (start of t's segment) + settle_time (tolerance 1e-9 s on the edge)."""
    t = np.asarray(t, float)
    starts = np.asarray(segment_starts, float)
    seg = segment_index(t, starts)
    return t >= starts[seg] + settle_time - 1e-9


def settle_time(t: np.ndarray, err: np.ndarray, segment_starts: Sequence[float],
                band: float | None = None) -> float:
    """Longest time any segment needs to enter and stay within ``band`` (see module doc).

    Segments that start after the last sample are ignored. For a segment whose samples are
    t_a … t_b: 0 if every err ≤ band; else, with j the last sample above the band, t_{j+1} −
    start if j < b, NaN if j = b (never settled). The result is the max over segments,
    NaN if any is NaN (or if there are no samples).
    """
    band = CRITERIA.settle_band_m if band is None else band
    t = np.asarray(t, float)
    err = np.asarray(err, float)
    if t.size == 0:
        return math.nan
    starts = np.asarray(segment_starts, float)
    seg = segment_index(t, starts)
    worst = 0.0
    for i, s in enumerate(starts):
        idx = np.nonzero(seg == i)[0]
        if idx.size == 0:
            continue
        bad = np.nonzero(~(err[idx] <= band))[0]  # NaN counts as outside
        if bad.size == 0:
            continue
        j = bad[-1]
        if j == idx.size - 1:
            return math.nan
        worst = max(worst, float(t[idx[j + 1]] - s))
    return worst


def _rms(v: np.ndarray) -> float:
    return float(np.sqrt(np.mean(v * v))) if v.size else math.nan


def _max(v: np.ndarray) -> float:
    return float(np.max(v)) if v.size else math.nan


def _median(v: np.ndarray) -> float:
    v = np.asarray(v, float)
    v = v[~np.isnan(v)]
    return float(np.median(v)) if v.size else math.nan


def _normal_rmse(trace: Any, geometry: SurfaceGeometry) -> float:
    """normal_err_rmse_deg (module docstring)."""
    names = set(_column_names(trace))
    if not {"n_hat_x", "n_hat_y", "n_hat_z", "contact_state"} <= names:
        return math.nan
    state = np.asarray(trace["contact_state"])
    on = (state == 1) | (state == 3)
    if not on.any():
        return math.nan
    return _rms(normal_error_deg(trace, geometry)[on])


def summarize(trace: Any, info: Mapping[str, Any], *, solver: str, profile: str,
              accuracy: Mapping[str, np.ndarray] | None = None,
              setup_us: float | None = None,
              dynamics: Mapping[str, np.ndarray] | None = None) -> dict[str, Any]:
    """One summary.csv row (a dict with exactly :data:`SUMMARY_COLUMNS`) for a run.

    Args:
        trace: the trace DataFrame (or a mapping of its columns).
        info: :func:`scenario_info` of the scenario run.
        solver, profile: the backend's name and settings profile.
        accuracy: ``{"sol_err": array, "obj_gap": array}`` per step (None → NaN columns).
        setup_us: backend setup time; default ``trace.attrs["setup_us"]`` or NaN.
        dynamics: :func:`dynamics_series` of the run (None → NaN kinetic_energy_js and
            manipulability_min).
    """
    t = np.asarray(trace["t"], float)
    steps = int(t.size)
    geometry = surface_geometry(info)
    if geometry.curved:
        e_t = tangential_error(trace, info["normal"], true_normals(trace, geometry))
    else:
        e_t = tangential_error(trace, info["normal"])
    ss = steady_state_mask(t, info["segment_starts"], info["settle_time"])
    ori = np.asarray(trace["ori_err_rad"], float)
    ferr = np.abs(np.asarray(trace["force_true_n"], float) - np.asarray(trace["force_d_n"], float))
    status = np.asarray(trace["status"]).astype(str)
    angle_v = np.asarray(trace["angle_violation"], float)
    vel_v = np.asarray(trace["velocity_violation"], float)
    n, _ = trace_dims(trace)
    dth = joint_columns(trace, "dtheta_")
    ahat = joint_columns(trace, "a_hat_")
    omega = np.column_stack([np.asarray(trace[c], float) for c in dth]) if steps else np.zeros((0, n))
    solve_us = np.asarray(trace["solve_us"], float)
    step_us = np.asarray(trace["step_us"], float)
    eq = np.asarray(trace["eq_residual"], float)
    f_true = np.asarray(trace["force_true_n"], float)
    touch = np.nonzero(f_true > 0.0)[0]
    if touch.size:
        t_c = t[touch[0]]
        impact = _max(f_true[(t >= t_c - 1e-12) & (t <= t_c + IMPACT_WINDOW_S + 1e-9)])
    else:
        impact = math.nan
    measured = str(info.get("plant", "kinematic")) != "kinematic"
    if measured and "qdot_norm" in _column_names(trace):
        qdot_peak = _max(np.asarray(trace["qdot_norm"], float)) if steps else math.nan
    else:
        qdot_peak = float(np.max(np.linalg.norm(omega, axis=1))) if steps else math.nan
    if "qdot_track_err" in _column_names(trace):
        track = _max(np.asarray(trace["qdot_track_err"], float)[t >= TRACK_SKIP_S - 1e-9])
    else:
        track = math.nan
    dt = float(info["dt"])
    accel_max, accel_violation = acceleration_stats(omega, dt, info.get("acceleration_limits"))
    if dynamics is not None:
        ke = np.asarray(dynamics["kinetic_energy_j"], float)[:steps]
        kinetic = float(np.sum(ke) * dt) if steps else math.nan
        manip = np.asarray(dynamics["manipulability"], float)[:steps]
        manip_min = float(np.min(manip)) if steps else math.nan
    else:
        kinetic = manip_min = math.nan
    th = joint_columns(trace, "theta_")
    theta = np.column_stack([np.asarray(trace[c], float) for c in th]) if steps else np.zeros((0, n))
    drift = joint_drift(t, theta, float(info["settle_time"]), info.get("path_period"))
    if setup_us is None:
        attrs = getattr(trace, "attrs", {}) or {}
        setup_us = float(attrs.get("setup_us", math.nan))
    if accuracy is not None:
        sol_err = np.asarray(accuracy["sol_err"], float)[:steps]
        obj_gap = np.asarray(accuracy["obj_gap"], float)[:steps]
    else:
        sol_err = obj_gap = np.full(steps, np.nan)
    if steps:
        last = {c: float(np.asarray(trace[c], float)[-1]) for c in ("kp_hat", "kd_hat", *ahat)}
        a_hat = np.array([last[c] for c in ahat])
        a_true = np.asarray(info["lengths"], float)
        if a_hat.shape != a_true.shape:
            raise ValueError(f"the trace has {a_hat.size} a_hat columns but the scenario's arm has "
                             f"{a_true.size} learnable parameters")
        lengths_err = float(np.max(np.abs(a_hat - a_true))) if a_true.size else math.nan
    else:
        last = {"kp_hat": math.nan, "kd_hat": math.nan}
        lengths_err = math.nan
    row: dict[str, Any] = {
        "scenario": str(info["name"]),
        "robot": str(info.get("robot", "iiwa-dh")),
        "plant": str(info.get("plant", "kinematic")),
        "solver": str(solver),
        "profile": str(profile),
        "adaptation": str(info.get("adaptation", "chapter")),
        "objective": str(info.get("objective", "velocity")),
        "task": str(info["task"]),
        "dt": float(info["dt"]),
        "duration": float(info["duration"]),
        "steps": steps,
        "pos_rmse_m": _rms(e_t[ss]),
        "pos_err_max_m": _max(e_t[ss]),
        "ori_rmse_rad": _rms(ori[ss]),
        "force_rmse_n": _rms(ferr[ss]),
        "force_err_max_n": _max(ferr[ss]),
        "impact_peak_n": impact,
        "normal_err_rmse_deg": _normal_rmse(trace, geometry),
        "settle_time_s": settle_time(t, e_t, info["segment_starts"]),
        "max_angle_violation_rad": _max(angle_v),
        "max_velocity_violation_rad_s": _max(vel_v),
        "violation_steps": int(np.count_nonzero((angle_v > CRITERIA.bound_tol) | (vel_v > CRITERIA.bound_tol))),
        "infeasible_steps": int(np.count_nonzero(status == "infeasible")),
        "fallback_steps": int(np.count_nonzero(np.asarray(trace["fallback"]) != 0)),
        "failures": int(np.count_nonzero(status != "optimal")),
        "eq_residual_median": _median(eq),
        "eq_residual_max": _max(eq),
        "sol_err_median": _median(sol_err),
        "sol_err_max": _max(sol_err[~np.isnan(sol_err)]),
        "obj_gap_median": _median(obj_gap),
        "solve_us_median": _median(solve_us),
        "solve_us_p99": float(np.percentile(solve_us, 99)) if steps else math.nan,
        "solve_us_max": _max(solve_us),
        "setup_us": float(setup_us),
        "step_us_median": _median(step_us),
        "period_us_median": _median(np.asarray(trace["period_us"], float)),
        "deadline_misses": int(np.count_nonzero(step_us > CRITERIA.deadline_us)),
        "peak_qdot_norm": qdot_peak,
        "qdot_track_err_max": track,
        "accel_max_rad_s2": accel_max,
        "accel_violation_rad_s2": accel_violation,
        "kinetic_energy_js": kinetic,
        "joint_drift_rad": drift,
        "manipulability_min": manip_min,
        "kp_hat_final": last["kp_hat"],
        "kd_hat_final": last["kd_hat"],
        "lengths_err_final_m": lengths_err,
    }
    assert tuple(row) == SUMMARY_COLUMNS
    return row


def summary_frame(rows: Sequence[Mapping[str, Any]]):
    """A DataFrame of summary rows with exactly :data:`SUMMARY_COLUMNS` and their dtypes."""

    df = pd.DataFrame(list(rows), columns=list(SUMMARY_COLUMNS))
    return coerce_summary(df)


#: What a column a summary file written before it existed lacks reads as (columns added
#: later: the objective — every older run solved the chapter's — and the numbers, NaN).
LATER_COLUMN_DEFAULTS: dict[str, Any] = {"objective": "velocity"}


def coerce_summary(df):
    """Cast a summary DataFrame's columns to :data:`SUMMARY_DTYPES` (strings as object); a column
    a file written before it existed lacks is filled in its place: a float with NaN, a string
    from :data:`LATER_COLUMN_DEFAULTS` (any other missing column is an error)."""
    missing = [c for c in SUMMARY_COLUMNS if c not in df.columns
               and (SUMMARY_DTYPES[c] == "float64" or c in LATER_COLUMN_DEFAULTS)]
    if missing:
        for c in missing:
            df[c] = LATER_COLUMN_DEFAULTS.get(c, math.nan)
        df = df[[*SUMMARY_COLUMNS, *(c for c in df.columns if c not in SUMMARY_COLUMNS)]]
    for c, d in SUMMARY_DTYPES.items():
        if d == "str":
            df[c] = df[c].astype(str)
        else:
            df[c] = df[c].astype(d)
    return df


def read_summary(path: Any):
    """Read a summary.csv with the right dtypes (strings kept as strings, 'nan' as NaN)."""

    df = pd.read_csv(path, dtype={c: str for c in STRING_COLUMNS}, keep_default_na=False,
                     na_values={c: ["nan", "NaN", ""] for c in SUMMARY_COLUMNS if c not in STRING_COLUMNS})
    return coerce_summary(df)


def regressor_error(trace: Any, lengths: Sequence[float], robot: Any = None) -> np.ndarray:
    """‖Y(θ_k, ω_{k−1}) â_k − ẋ_k‖² per step (m²/s²), the quantity of Fig. 3.5g / 3.9g.

    Recomputed with ``robot`` (a :class:`~forceqp.robots.RobotModel`, e.g.
    :func:`forceqp.scenario.build.robot_model` of the scenario; default: the chapter's D-H arm)
    from the trace's θ_k, ω_{k−1} (ω_{−1} = 0, the loop's convention: the velocity sensed at
    step k is the one held over the previous period) and p̂_k (its ``a_hat_*`` columns, the
    estimate after step k's update), ``lengths`` being the true parameters p: since
    ẋ_k = J(θ_k, p) ω_{k−1} = Y(θ_k, ω_{k−1}) p exactly (position linear in p, eq. 3.3),
    Y p̂_k − ẋ_k = Y(θ_k, ω_{k−1})(p̂_k − p). Not a finite difference of x.

    Raises ValueError when the trace's joint or parameter count differs from the robot's.
    """
    if robot is None:

        robot = IiwaKinematics()
    n, n_params = trace_dims(trace)
    a = np.asarray(lengths, float)
    if n != robot.n or n_params != robot.n_params or a.size != robot.n_params:
        raise ValueError(f"trace with {n} joints and {n_params} parameters, {a.size} true parameters, "
                         f"robot model {robot.name!r} with {robot.n} joints and {robot.n_params} parameters")
    theta = np.column_stack([np.asarray(trace[c], float) for c in joint_columns(trace, "theta_")])
    omega = np.column_stack([np.asarray(trace[c], float) for c in joint_columns(trace, "dtheta_")])
    a_hat = np.column_stack([np.asarray(trace[c], float) for c in joint_columns(trace, "a_hat_")])
    out = np.empty(theta.shape[0])
    prev = np.zeros(n)
    for k in range(theta.shape[0]):
        if not np.isfinite(theta[k]).all():
            out[k:] = np.nan
            break
        robot.update(theta[k])
        r = robot.regressor(prev) @ (a_hat[k] - a)
        out[k] = float(r @ r)
        prev = omega[k]
    return out


def limit_excursions(trace: Any, lower: Sequence[float], upper: Sequence[float],
                     prefix: str = "theta_", tol: float | None = None) -> list[dict[str, Any]]:
    """Per joint that leaves [lower, upper] by more than ``tol``: its number (1-based), the
    largest excess, and the first and last time it is outside (for the chapter's claims)."""
    tol = CRITERIA.bound_tol if tol is None else tol
    t = np.asarray(trace["t"], float)
    out = []
    for i in range(len(lower)):
        v = np.asarray(trace[f"{prefix}{i + 1}"], float)
        excess = np.maximum(lower[i] - v, v - upper[i])
        bad = np.nonzero(excess > tol)[0]
        if bad.size:
            out.append({"joint": i + 1, "max_excess": float(excess[bad].max()),
                        "first_t": float(t[bad[0]]), "last_t": float(t[bad[-1]]),
                        "side": "upper" if v[bad].mean() > 0.5 * (lower[i] + upper[i]) else "lower"})
    return out
