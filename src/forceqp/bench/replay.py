"""A 3-D replay of a run as one self-contained HTML page (``forceqp replay RUN_DIR``).

The page animates, from a trace (one row per control step, :mod:`forceqp.loop.recorder`):

- the arm: one point per joint origin and one at the tool, from the robot's Pinocchio model by
  forward kinematics at θ_k (the true kinematic parameters p of the scenario's arm), drawn as
  spheres at the joints and cylinders from each joint to its parent (any serial or branched
  model: the links follow ``model.parents``);
- the contact surface: a square patch of the scenario's plane (point, normal) around the path;
- the desired tool path (x_d, y_d, z_d; a small sphere marks the current desired point) and
  the actual one (x, y, z; drawn up to the current time);
- the contact force ``force_true_n`` as the arrow of the force the tool applies to the
  surface: from the tool point into the surface (−normal, seen through the half-transparent
  patch), its length proportional to the force (the run's largest desired force ↦
  :data:`ARROW_LENGTH_M`);

with play/pause, a time slider and a speed choice (``page.html#t=2.5&paused`` opens the page
paused at t = 2.5 s). Rows are decimated to ``fps`` frames per second of simulated time (50 by
default; replay speed 1 = real time); a diverged run replays up to its last finite row.

Rendering: the page inlines MeshCat's viewer bundle (``meshcat`` on PyPI,
``meshcat/viewer/dist/main.min.js``: three.js, orbit controls, lights, grid — the viewer that
Pinocchio's ``MeshcatVisualizer`` drives) and builds the scene with the bundle's three.js
(``MeshCat.THREE``) from data embedded in the page (little-endian float32, base64). No
MeshCat server is started and nothing is fetched when the page is viewed. Why this bundle
rather than a separately inlined three.js: it comes from PyPI with three.js, orbit controls,
lights and grid already put together (no npm, no vendored copy in this repository), it is the
viewer Pinocchio users know, and building the scene in the page avoids meshcat's own route to
a static page (``Visualizer.static_html()``), which needs a running ZeroMQ/web server.
``meshcat`` is the optional extra ``forceqp[replay]`` (it brings IPython, pyngrok and pyzmq):
only its bundle file is read, and without it the page is a :class:`MissingExtraError` naming
the extra (:func:`viewer_bundle_path`).

Which Pinocchio model draws the arm (:func:`kinematic_model`): the RobotModel's
``pinocchio_model(params)`` if it has one; for the D-H iiwa (whose ``model`` is built with unit
lengths because the lengths are the learned parameters, eq. 3.3) the model built with the true
lengths; otherwise the RobotModel's ``model``. (A URDF arm's ``pinocchio_model(p)`` carries its
base pose, the parameters p and a frame at the controlled point.) The tool point is the model frame that lands on
the RobotModel's own tool position x(θ, p); :func:`arm_points` checks that it does on every
drawn row (1e-6 m) and refuses to draw an arm that disagrees with the robot model.
"""

from __future__ import annotations

import base64
import html
import json
import math
import shlex
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..errors import MissingExtraError, ReplayError
from ..scenario import shipped_scenarios
from ..robots.iiwa_dh import IiwaKinematics, build_model
from ..scenario.build import robot_model, true_params
from . import io as fio
from .io import atomic_write_text, ensure_dir
from ..scenario import load_scenario

#: Replay frames per simulated second.
DEFAULT_FPS = 50.0
#: Arrow length (m) for the run's largest desired force.
ARROW_LENGTH_M = 0.12
#: Largest distance (m) allowed between the model's tool frame and the RobotModel's x(θ, p).
TOOL_MATCH_TOL_M = 1e-6



# --------------------------------------------------------------------------------------
# the run


def scenario_of_run(run_dir: str | Path) -> str:
    """The scenario a ``forceqp run`` folder was run on.

    Read from ``cell.json`` (``scenario_info``: the scenario file when it exists, else the
    shipped scenario of that name), else from the command recorded in
    ``meta.json`` (``forceqp run SCENARIO ...``). Raises :class:`ReplayError`.
    """
    run = Path(run_dir)
    cell, meta = run / "cell.json", run / "meta.json"
    try:
        if cell.is_file():
            info = fio.read_json(cell).get("scenario_info", {})
            source, name = info.get("source"), info.get("name")
            if source and Path(source).is_file():
                return str(source)
            if name and name in shipped_scenarios():
                return str(name)
        if meta.is_file():
            words = shlex.split(str(fio.read_json(meta).get("command", "")))
            if "run" in words:
                i = words.index("run") + 1
                if i < len(words) and not words[i].startswith("-"):
                    return words[i]
    except (OSError, ValueError, AttributeError) as exc:
        raise ReplayError(f"{run}: cannot read the run's cell.json / meta.json: {exc}") from None
    raise ReplayError(f"{run}: no scenario named in cell.json or meta.json; pass --scenario")


def load_trace(source: Any) -> tuple[Any, str | None, dict[str, Any]]:
    """(trace DataFrame, scenario name or None, run facts) from a run folder, a trace.csv or a DataFrame."""

    if isinstance(source, pd.DataFrame):
        attrs = dict(source.attrs)
        return source, attrs.get("scenario"), {"solver": attrs.get("solver", "")}
    path = Path(source)
    facts: dict[str, Any] = {}
    scenario = None
    if path.is_dir():
        csv = path / "trace.csv"
        if not csv.is_file():
            raise ReplayError(f"{path}: no trace.csv (a `forceqp run ... --out DIR` folder holds one)")
        scenario = scenario_of_run(path)
        try:
            facts["solver"] = fio.read_json(path / "cell.json").get("label", "")
        except (OSError, ValueError):
            facts["solver"] = ""
    elif path.is_file():
        csv = path
        if (path.parent / "cell.json").is_file() or (path.parent / "meta.json").is_file():
            scenario = scenario_of_run(path.parent)
    else:
        raise ReplayError(f"{path}: no such run folder or trace file")
    try:
        trace = pd.read_csv(csv)
    except (OSError, ValueError) as exc:
        raise ReplayError(f"{csv}: cannot read the trace: {exc}") from None
    return trace, scenario, facts


def frame_rows(t: np.ndarray, fps: float) -> np.ndarray:
    """Row indices of the replay: every ``round(1 / (fps dt))``-th row, and the last one."""
    n = len(t)
    if n == 0:
        raise ReplayError("the trace has no rows")
    if not (math.isfinite(fps) and fps > 0):
        raise ReplayError(f"fps must be a finite number > 0, got {fps}")
    dt = float(np.median(np.diff(t))) if n > 1 else 1.0
    stride = max(1, int(round(1.0 / (fps * dt)))) if dt > 0 else 1
    rows = np.arange(0, n, stride)
    if rows[-1] != n - 1:
        rows = np.append(rows, n - 1)
    return rows


# --------------------------------------------------------------------------------------
# the arm


def kinematic_model(robot: Any, params: np.ndarray):
    """The Pinocchio model that draws ``robot`` with parameters p (module docstring)."""
    import pinocchio as pin

    maker = getattr(robot, "pinocchio_model", None)
    if callable(maker):
        try:
            return maker(np.asarray(params, float))
        except ValueError as exc:  # e.g. a URDF prismatic scale other than 1
            raise ReplayError(f"cannot draw robot {getattr(robot, 'name', '')!r}: {exc}") from None

    if isinstance(robot, IiwaKinematics):
        return build_model(np.asarray(params, float))
    model = getattr(robot, "model", None)
    if isinstance(model, pin.Model):
        return model
    raise ReplayError(f"robot model {getattr(robot, 'name', type(robot).__name__)!r} has no Pinocchio "
                      "model (a `model` attribute or a `pinocchio_model(params)` method)")


def configuration(robot: Any, model: Any, theta: np.ndarray) -> np.ndarray:
    """Pinocchio's configuration q for joint angles θ.

    ``robot.configuration(θ)`` if the robot model has one; else the model must have one
    velocity per joint of θ (nv = n): 1-dof joints take θ_j, unbounded revolute joints
    (nq = 2) take (cos θ_j, sin θ_j).
    """
    conv = getattr(robot, "configuration", None)
    if callable(conv):
        return np.asarray(conv(theta), float)
    if model.nv != len(theta):
        raise ReplayError(f"the Pinocchio model has {model.nv} velocities for {len(theta)} joint angles; "
                          "give the robot model a `configuration(theta)` method")
    q = np.zeros(model.nq)
    for j in range(1, model.njoints):
        jm = model.joints[j]
        iq, iv = jm.idx_q, jm.idx_v
        if jm.nq == 1 and jm.nv == 1:
            q[iq] = theta[iv]
        elif jm.nq == 2 and jm.nv == 1:
            q[iq], q[iq + 1] = math.cos(theta[iv]), math.sin(theta[iv])
        else:
            raise ReplayError(f"joint {model.names[j]!r} ({jm.shortname()}) is not a 1-dof joint; "
                              "give the robot model a `configuration(theta)` method")
    return q


def arm_points(robot: Any, params: np.ndarray, thetas: np.ndarray) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """Joint origins and tool point of the arm at each θ row, and the links between them.

    Returns ``points`` (K × (njoints + 1) × 3): point 0 is the model's base (Pinocchio's
    universe frame), point j (1 ≤ j < njoints) the origin of joint j, the last one the tool;
    ``links``: (parent point, child point) pairs, joint j hanging from ``model.parents[j]``
    and the tool from its frame's parent joint. Raises :class:`ReplayError` when the tool
    frame does not land on the RobotModel's x(θ, p) (within :data:`TOOL_MATCH_TOL_M`).
    """
    import pinocchio as pin

    params = np.asarray(params, float)
    model = kinematic_model(robot, params)
    data = model.createData()
    thetas = np.asarray(thetas, float)
    K = thetas.shape[0]
    nj = model.njoints
    pts = np.zeros((K, nj + 1, 3))
    x_robot = np.empty((K, 3))
    # the tool frame: the model frame nearest to the robot model's tool position at row 0
    robot.update(thetas[0])
    x0 = robot.position_at(params).copy()
    pin.framesForwardKinematics(model, data, configuration(robot, model, thetas[0]))
    dists = [float(np.linalg.norm(data.oMf[f].translation - x0)) for f in range(len(model.frames))]
    tool = int(np.argmin(dists))
    for k in range(K):
        pin.framesForwardKinematics(model, data, configuration(robot, model, thetas[k]))
        for j in range(nj):
            pts[k, j] = data.oMi[j].translation
        pts[k, nj] = data.oMf[tool].translation
        robot.update(thetas[k])
        robot.position_at(params, x_robot[k])
    err = float(np.abs(pts[:, nj] - x_robot).max())
    if not err <= TOOL_MATCH_TOL_M:
        raise ReplayError(f"no frame of the robot's Pinocchio model follows its tool position x(theta, p) "
                          f"(nearest frame {model.frames[tool].name!r} is off by {err:.3g} m); give the robot "
                          "model a `pinocchio_model(params)` method")
    links = [(int(model.parents[j]), j) for j in range(1, nj)]
    links.append((int(model.frames[tool].parentJoint), nj))
    return pts, links


# --------------------------------------------------------------------------------------
# the scene


def _plane_axes(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors spanning the plane of ``normal``."""
    n = normal / np.linalg.norm(normal)
    helper = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(n, helper)
    u /= np.linalg.norm(u)
    return u, np.cross(n, u)


def _b64(a: np.ndarray) -> str:
    return base64.b64encode(np.ascontiguousarray(a, dtype="<f4").tobytes()).decode("ascii")


def scene_data(trace: Any, scenario: Any, fps: float = DEFAULT_FPS, solver: str = "") -> dict[str, Any]:
    """The JSON-able content of the page: frames, points, links, paths, force, surface."""

    robot = robot_model(scenario)
    n = robot.n
    cols = [f"theta_{i}" for i in range(1, n + 1)]
    needed = ["t", *cols, "x", "y", "z", "x_d", "y_d", "z_d", "force_true_n", "force_d_n"]
    missing = [c for c in needed if c not in trace.columns]
    if missing:
        raise ReplayError(f"the trace lacks columns {missing} (is it a trace of scenario {scenario.name!r}, "
                          f"{n} joints?)")
    t = trace["t"].to_numpy(float)
    rows = frame_rows(t, fps)
    # a diverged run ends in non-finite rows: the replay stops at the last finite one
    state = trace[[*cols, "x", "y", "z", "x_d", "y_d", "z_d"]].to_numpy(float)[rows]
    keep = np.isfinite(state).all(axis=1)
    rows, state = rows[keep], state[keep]
    if len(rows) == 0:
        raise ReplayError("no trace row has finite joint angles and positions")
    thetas, x, xd = state[:, :n], state[:, n:n + 3], state[:, n + 3:]
    pts, links = arm_points(robot, true_params(scenario), thetas)
    force = trace["force_true_n"].to_numpy(float)[rows]
    force_d = trace["force_d_n"].to_numpy(float)[rows]
    normal = np.asarray(scenario.surface.normal, float)
    normal = normal / np.linalg.norm(normal)
    point = np.asarray(scenario.surface.point, float)
    centre = xd.mean(axis=0)
    centre = centre - float(np.dot(centre - point, normal)) * normal
    reach = float(np.linalg.norm(pts - pts[:, :1], axis=2).max()) or 1.0
    radius = float(max(np.linalg.norm(xd - centre, axis=1).max(), np.linalg.norm(x - centre, axis=1).max()))
    half = max(radius + 0.1, 0.25 * reach)
    u, v = _plane_axes(normal)
    fmax = float(np.nanmax(np.abs(force_d))) if np.isfinite(force_d).any() else 0.0
    m_per_n = ARROW_LENGTH_M / fmax if fmax > 0 else ARROW_LENGTH_M / 20.0
    return {
        "scenario": scenario.name, "solver": solver, "robot": getattr(robot, "name", ""),
        "frames": int(len(rows)), "points": int(pts.shape[1]), "links": links,
        "t": _b64(t[rows]), "arm": _b64(pts), "x": _b64(x), "xd": _b64(xd),
        "force": _b64(np.nan_to_num(force)), "force_d": _b64(np.nan_to_num(force_d)),
        "surface": {"centre": centre.tolist(), "normal": normal.tolist(), "u": u.tolist(),
                    "v": v.tolist(), "half": half},
        "arrow_m_per_n": m_per_n, "reach": reach, "fps": float(fps),
        "duration": float(t[rows][-1] - t[rows][0]),
    }


def viewer_bundle_path() -> Path:
    """Where MeshCat's viewer bundle is (``meshcat/viewer/dist/main.min.js``), found without
    importing ``meshcat`` (whose import starts ZeroMQ machinery).

    Raises:
        MissingExtraError: meshcat (the extra ``forceqp[replay]``) is not installed.
    """
    import importlib.util

    spec = importlib.util.find_spec("meshcat")
    if spec is None or not spec.submodule_search_locations:
        raise MissingExtraError("the replay page", "meshcat", "replay")
    return Path(list(spec.submodule_search_locations)[0]) / "viewer" / "dist" / "main.min.js"


def _viewer_bundle() -> str:
    """MeshCat's viewer bundle (three.js inside) as text; a clear error without meshcat."""
    bundle = viewer_bundle_path()
    try:
        text = bundle.read_text(encoding="utf-8")
    except OSError as exc:
        raise ReplayError(f"cannot read meshcat's viewer bundle {bundle}: {exc}") from None
    if "</script" in text:
        raise ReplayError("meshcat's viewer bundle contains '</script' and cannot be inlined")
    return text


#: The page template (package data): __TITLE__, __DATA__ and __BUNDLE__ are filled in.
PAGE_TEMPLATE = "data/replay.html"


def page_template() -> str:
    """The replay page's HTML/JS template, a data file of the package."""
    return resources.files(__package__).joinpath(PAGE_TEMPLATE).read_text(encoding="utf-8")


def render_page(data: dict[str, Any]) -> str:
    """The HTML page for :func:`scene_data`'s content."""
    payload = json.dumps(data, separators=(",", ":")).replace("</", "<\\/")
    title = html.escape(f"{data['scenario']} {data.get('solver', '')}".strip())
    return (page_template().replace("__TITLE__", title).replace("__DATA__", payload)
            .replace("__BUNDLE__", _viewer_bundle()))


def write_replay(run_dir_or_trace: Any, out_html: str | Path, scenario: Any = None,
                 fps: float = DEFAULT_FPS, solver: str | None = None) -> Path:
    """Write the replay page of a run (module docstring) to ``out_html``; returns its path.

    Args:
        run_dir_or_trace: a ``forceqp run`` folder, a ``trace.csv`` path or a trace DataFrame
            (``forceqp.simulate``'s, whose ``attrs`` name the scenario).
        out_html: the page to write (atomically).
        scenario: the run's scenario (name, TOML path or Scenario); default: the one the run
            folder or the DataFrame names.
        fps: replay frames per simulated second.
        solver: the label shown on the page (default: the run's backend).

    Raises :class:`ReplayError` (bad run, scenario or robot) or :class:`~forceqp.errors.OutputError`.
    """

    trace, named, facts = load_trace(run_dir_or_trace)
    ref = scenario if scenario is not None else named
    if ref is None:
        raise ReplayError("the trace does not name its scenario; pass scenario=")
    sc = load_scenario(ref)
    data = scene_data(trace, sc, fps=fps, solver=solver if solver is not None else str(facts.get("solver", "")))
    page = render_page(data)
    out = Path(out_html)
    ensure_dir(out.parent if str(out.parent) else Path("."))
    atomic_write_text(out, page)
    return out


# --------------------------------------------------------------------------------------
# CLI


def default_out(run_dir: str | Path) -> Path:
    """``RUN_DIR/replay.html`` (or next to a trace.csv)."""
    p = Path(run_dir)
    return (p if p.is_dir() else p.parent) / "replay.html"
