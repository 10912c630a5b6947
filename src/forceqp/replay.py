"""A 3-D replay of a run as one self-contained HTML page (``forceqp replay RUN_DIR``).

The page animates, from a trace (one row per control step, :mod:`forceqp.trace`):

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

Which Pinocchio model draws the arm (:func:`kinematic_model`): the RobotModel's
``pinocchio_model(params)`` if it has one; for the D-H iiwa (whose ``model`` is built with unit
lengths because the lengths are the learned parameters, eq. 3.3) the model built with the true
lengths; otherwise the RobotModel's ``model``. (A URDF arm's ``pinocchio_model(p)`` carries its
base pose, the parameters p and a frame at the controlled point.) The tool point is the model frame that lands on
the RobotModel's own tool position x(θ, p); :func:`arm_points` checks that it does on every
drawn row (1e-6 m) and refuses to draw an arm that disagrees with the robot model.
"""

from __future__ import annotations

import argparse
import base64
import json
import math
import shlex
import sys
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ForceQPError
from .scenario import shipped_scenarios

#: Replay frames per simulated second.
DEFAULT_FPS = 50.0
#: Arrow length (m) for the run's largest desired force.
ARROW_LENGTH_M = 0.12
#: Largest distance (m) allowed between the model's tool frame and the RobotModel's x(θ, p).
TOOL_MATCH_TOL_M = 1e-6


class ReplayError(ForceQPError, ValueError):
    """A run that cannot be replayed (missing trace, unknown scenario, robot without a model)."""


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
            info = json.loads(cell.read_text(encoding="utf-8")).get("scenario_info", {})
            source, name = info.get("source"), info.get("name")
            if source and Path(source).is_file():
                return str(source)
            if name and name in shipped_scenarios():
                return str(name)
        if meta.is_file():
            words = shlex.split(str(json.loads(meta.read_text(encoding="utf-8")).get("command", "")))
            if "run" in words:
                i = words.index("run") + 1
                if i < len(words) and not words[i].startswith("-"):
                    return words[i]
    except (OSError, ValueError, AttributeError) as exc:
        raise ReplayError(f"{run}: cannot read the run's cell.json / meta.json: {exc}") from None
    raise ReplayError(f"{run}: no scenario named in cell.json or meta.json; pass --scenario")


def load_trace(source: Any) -> tuple[Any, str | None, dict[str, Any]]:
    """(trace DataFrame, scenario name or None, run facts) from a run folder, a trace.csv or a DataFrame."""
    import pandas as pd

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
            facts["solver"] = json.loads((path / "cell.json").read_text(encoding="utf-8")).get("label", "")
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
    from .robots.iiwa_dh import IiwaKinematics, build_model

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
    from .loop.assemble import robot_model, true_params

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


def _viewer_bundle() -> str:
    """MeshCat's viewer bundle (three.js inside) as text; a clear error without meshcat.

    The file is located without importing ``meshcat`` (whose import starts ZeroMQ machinery).
    """
    import importlib.util

    spec = importlib.util.find_spec("meshcat")
    if spec is None or not spec.submodule_search_locations:
        raise ReplayError("the replay page needs the meshcat package (pip install meshcat)")
    bundle = Path(list(spec.submodule_search_locations)[0]) / "viewer" / "dist" / "main.min.js"
    try:
        text = bundle.read_text(encoding="utf-8")
    except OSError as exc:
        raise ReplayError(f"cannot read meshcat's viewer bundle {bundle}: {exc}") from None
    if "</script" in text:
        raise ReplayError("meshcat's viewer bundle contains '</script' and cannot be inlined")
    return text


_PAGE = """<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>forceqp replay: __TITLE__</title>
<style>
  html, body { margin: 0; height: 100%; overflow: hidden; font: 13px sans-serif; }
  #meshcat-pane { width: 100vw; height: 100vh; overflow: hidden; }
  #hud { position: absolute; left: 10px; top: 8px; color: #fff; background: rgba(0,0,0,0.45);
         padding: 6px 9px; border-radius: 4px; line-height: 1.45; pointer-events: none; }
  #bar { position: absolute; left: 0; right: 0; bottom: 0; display: flex; gap: 8px;
         align-items: center; padding: 6px 10px; background: rgba(0,0,0,0.55); color: #fff; }
  #slider { flex: 1; }
  .key { display: inline-block; width: 18px; height: 3px; vertical-align: middle; margin-right: 4px; }
  #errors { display: none; }
</style>
</head>
<body>
<div id="meshcat-pane"></div>
<div id="hud">
  <b id="name"></b><br>
  t = <span id="time">0</span> s &nbsp; force <span id="force">0</span> N (desired <span id="forced">0</span> N)<br>
  <span class="key" style="background:#ffd24a"></span>desired path
  <span class="key" style="background:#ff5a36"></span>actual path
  <span class="key" style="background:#4ad7ff"></span>contact force
</div>
<div id="bar">
  <button id="play" type="button">pause</button>
  <input id="slider" type="range" min="0" max="0" step="1" value="0" aria-label="time">
  <select id="speed" aria-label="speed"><option value="0.25">0.25x</option><option value="1" selected>1x</option>
  <option value="4">4x</option></select>
</div>
<pre id="errors"></pre>
<div id="status" data-ready="0"></div>
<script>
  (function () {
    var box = document.getElementById("errors");
    function note(msg) { box.textContent += msg + "\\n"; box.setAttribute("data-count", box.textContent.split("\\n").length - 1); }
    window.addEventListener("error", function (e) { note("error: " + e.message); });
    var orig = console.error;
    console.error = function () { note("console.error: " + Array.prototype.join.call(arguments, " ")); orig.apply(console, arguments); };
  })();
</script>
<script>__BUNDLE__</script>
<script type="application/json" id="replay-data">__DATA__</script>
<script>
(function () {
  "use strict";
  var THREE = MeshCat.THREE;
  var D = JSON.parse(document.getElementById("replay-data").textContent);
  function f32(s) {
    var bin = atob(s), bytes = new Uint8Array(bin.length);
    for (var i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
    return new Float32Array(bytes.buffer);
  }
  var T = f32(D.t), ARM = f32(D.arm), X = f32(D.x), XD = f32(D.xd), F = f32(D.force), FD = f32(D.force_d);
  var K = D.frames, NP = D.points;

  var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
  var root = new THREE.Group();
  viewer.scene.add(root);

  // MeshCat's scene is rotated (-pi/2 about x) so that its z-up data show y-up in three.js;
  // the camera lives outside the scene, so its coordinates are three.js's: (x, z, -y).
  function view(p) { return new THREE.Vector3(p[0], p[2], -p[1]); }
  var cam = new THREE.PerspectiveCamera(45, 1, 0.01, 100);
  var c = D.surface.centre, s = D.reach;
  var hx = c[0], hy = c[1], hn = Math.hypot(hx, hy);
  if (hn < 1e-6) { hx = 1; hy = 0; hn = 1; }
  hx /= hn; hy /= hn;
  var tgt = [0.5 * c[0], 0.5 * c[1], 0.5 * c[2] + 0.2 * s];
  cam.position.copy(view([tgt[0] + s * (-1.6 * hy + 0.6 * hx), tgt[1] + s * (1.6 * hx + 0.6 * hy), tgt[2] + 0.9 * s]));
  viewer.set_camera(cam);
  viewer.controls.target.copy(view(tgt));
  viewer.controls.update();
  viewer.set_3d_pane_size();

  // surface patch
  var sf = D.surface, h = sf.half;
  var plane = new THREE.Mesh(new THREE.PlaneGeometry(2 * h, 2 * h),
    new THREE.MeshLambertMaterial({color: 0x8fa3b8, transparent: true, opacity: 0.5, side: THREE.DoubleSide,
                                   depthWrite: false}));
  var basis = new THREE.Matrix4().makeBasis(new THREE.Vector3().fromArray(sf.u), new THREE.Vector3().fromArray(sf.v),
                                            new THREE.Vector3().fromArray(sf.normal));
  plane.quaternion.setFromRotationMatrix(basis);
  plane.position.fromArray(sf.centre);
  root.add(plane);

  // paths
  function line(arr, color, width) {
    var g = new THREE.BufferGeometry();
    g.setAttribute("position", new THREE.BufferAttribute(arr, 3));
    var l = new THREE.Line(g, new THREE.LineBasicMaterial({color: color, linewidth: width}));
    root.add(l);
    return l;
  }
  line(XD, 0xffd24a, 2);
  var actual = line(X, 0xff5a36, 2);
  var target = new THREE.Mesh(new THREE.SphereGeometry(1, 16, 10), new THREE.MeshBasicMaterial({color: 0xffd24a}));
  root.add(target);

  // arm
  var r = Math.min(0.05, Math.max(0.01, 0.03 * s / 1.2));
  target.scale.set(0.4 * r, 0.4 * r, 0.4 * r);
  var linkMat = new THREE.MeshPhongMaterial({color: 0xf08a24, shininess: 40});
  var toolMat = new THREE.MeshPhongMaterial({color: 0x444444});
  var jointMat = new THREE.MeshPhongMaterial({color: 0xdddddd});
  var cyl = new THREE.CylinderGeometry(1, 1, 1, 20);
  var sph = new THREE.SphereGeometry(1, 20, 14);
  var links = D.links.map(function (pq, i) {
    var last = (i === D.links.length - 1);
    var m = new THREE.Mesh(cyl, last ? toolMat : linkMat);
    m.userData.radius = last ? 0.5 * r : r;
    root.add(m);
    return m;
  });
  var joints = [];
  for (var j = 1; j < NP; j++) {
    var m = new THREE.Mesh(sph, j === NP - 1 ? toolMat : jointMat);
    var rr = (j === NP - 1 ? 0.6 : 1.25) * r;
    m.scale.set(rr, rr, rr);
    root.add(m);
    joints.push(m);
  }
  // force arrow: a shaft and a cone along local +y, turned to point into the surface (-n)
  var arrowMat = new THREE.MeshPhongMaterial({color: 0x4ad7ff, emissive: 0x0a3a4a});
  var arrow = new THREE.Group(), shaft = new THREE.Mesh(cyl, arrowMat),
      head = new THREE.Mesh(new THREE.ConeGeometry(1, 1, 20), arrowMat);
  arrow.add(shaft); arrow.add(head);
  arrow.quaternion.setFromUnitVectors(new THREE.Vector3(0, 1, 0), new THREE.Vector3().fromArray(sf.normal).negate());
  root.add(arrow);

  var up = new THREE.Vector3(0, 1, 0), a = new THREE.Vector3(), b = new THREE.Vector3(), d = new THREE.Vector3();
  function pointAt(k, p, out) { var o = 3 * (k * NP + p); return out.set(ARM[o], ARM[o + 1], ARM[o + 2]); }
  var timeEl = document.getElementById("time"), forceEl = document.getElementById("force"),
      forcedEl = document.getElementById("forced"), slider = document.getElementById("slider");
  document.getElementById("name").textContent = D.scenario + (D.solver ? " / " + D.solver : "") +
      (D.robot ? " (" + D.robot + ")" : "");
  slider.max = String(K - 1);

  var frame = 0;
  function show(k) {
    frame = k;
    D.links.forEach(function (pq, i) {
      pointAt(k, pq[0], a); pointAt(k, pq[1], b);
      d.subVectors(b, a);
      var len = d.length(), m = links[i];
      m.visible = len > 1e-6;
      if (m.visible) {
        m.position.addVectors(a, b).multiplyScalar(0.5);
        m.quaternion.setFromUnitVectors(up, d.divideScalar(len));
        m.scale.set(m.userData.radius, len, m.userData.radius);
      }
    });
    for (var j = 1; j < NP; j++) pointAt(k, j, joints[j - 1].position);
    target.position.set(XD[3 * k], XD[3 * k + 1], XD[3 * k + 2]);
    var f = F[k], len = Math.abs(f) * D.arrow_m_per_n;
    arrow.visible = len > 1e-4;
    if (arrow.visible) {
      pointAt(k, NP - 1, arrow.position);
      var hl = Math.min(0.3 * len, 0.04), sl = len - hl;
      shaft.scale.set(0.45 * r, sl, 0.45 * r); shaft.position.set(0, 0.5 * sl, 0);
      head.scale.set(1.2 * r, hl, 1.2 * r); head.position.set(0, sl + 0.5 * hl, 0);
    }
    actual.geometry.setDrawRange(0, k + 1);
    timeEl.textContent = T[k].toFixed(2);
    forceEl.textContent = f.toFixed(1);
    forcedEl.textContent = FD[k].toFixed(1);
    slider.value = String(k);
    viewer.set_dirty();
  }

  var playing = true, speed = 1, clock = 0, last = null;
  var btn = document.getElementById("play");
  btn.addEventListener("click", function () { playing = !playing; btn.textContent = playing ? "pause" : "play"; last = null; });
  slider.addEventListener("input", function () { clock = T[+slider.value] - T[0]; show(+slider.value); });
  document.getElementById("speed").addEventListener("change", function (e) { speed = +e.target.value; });
  function tick(now) {
    if (playing && K > 1) {
      if (last !== null) clock += speed * (now - last) / 1000;
      if (clock > T[K - 1] - T[0]) clock = 0;
      var k = frame;
      while (k + 1 < K && T[k + 1] - T[0] <= clock) k++;
      if (T[k] - T[0] > clock) { k = 0; while (k + 1 < K && T[k + 1] - T[0] <= clock) k++; }
      if (k !== frame) show(k);
    }
    last = now;
    requestAnimationFrame(tick);
  }
  // the address may pick the start: page.html#t=1.5 (seconds) and/or #paused
  var hash = window.location.hash.replace(/^#/, "").split("&"), start = 0;
  hash.forEach(function (kv) {
    var p = kv.split("=");
    if (p[0] === "t" && isFinite(+p[1])) {
      while (start + 1 < K && T[start + 1] - T[0] <= +p[1]) start++;
    } else if (p[0] === "paused") { playing = false; btn.textContent = "play"; }
  });
  clock = T[start] - T[0];
  show(start);
  requestAnimationFrame(tick);
  window.forceqpReplay = {show: show, frames: K, viewer: viewer};
  var st = document.getElementById("status");
  st.setAttribute("data-ready", "1");
  st.setAttribute("data-frames", String(K));
})();
</script>
</body>
</html>
"""


def render_page(data: dict[str, Any]) -> str:
    """The HTML page for :func:`scene_data`'s content."""
    import html

    payload = json.dumps(data, separators=(",", ":")).replace("</", "<\\/")
    title = html.escape(f"{data['scenario']} {data.get('solver', '')}".strip())
    return (_PAGE.replace("__TITLE__", title).replace("__DATA__", payload)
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
    from .io import atomic_write_text, ensure_dir
    from .scenario import load_scenario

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


def add_arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The arguments of ``forceqp replay`` on a parser (for ``cli.py`` or the stand-alone entry)."""
    p.add_argument("run_dir", metavar="RUN_DIR", help="a `forceqp run ... --out DIR` folder (or its trace.csv)")
    p.add_argument("--out", default=None, metavar="FILE.html", help="output page (default: RUN_DIR/replay.html)")
    p.add_argument("--scenario", default=None, metavar="SCENARIO",
                   help="the run's scenario (default: the one its cell.json / meta.json names)")
    p.add_argument("--fps", type=float, default=DEFAULT_FPS, metavar="N",
                   help=f"replay frames per simulated second (default {DEFAULT_FPS:g})")
    return p


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``forceqp replay`` on an ``argparse`` subparsers object."""
    p = subparsers.add_parser("replay", help="write a self-contained 3-D replay page (HTML) of a run",
                              description="Write one self-contained HTML page that animates a run: the arm, "
                                          "the surface, the desired and actual tool paths and the contact "
                                          "force, with play/pause and a time slider.")
    add_arguments(p)
    p.set_defaults(func=main_replay)
    return p


def default_out(run_dir: str | Path) -> Path:
    """``RUN_DIR/replay.html`` (or next to a trace.csv)."""
    p = Path(run_dir)
    return (p if p.is_dir() else p.parent) / "replay.html"


def main_replay(args: argparse.Namespace) -> int:
    """Run ``forceqp replay``; 0 on success, 2 (one line on stderr) on a user error."""
    out = args.out if args.out else default_out(args.run_dir)
    try:
        path = write_replay(args.run_dir, out, scenario=args.scenario, fps=args.fps)
    except ForceQPError as exc:
        print(f"forceqp replay: error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {path} ({path.stat().st_size / 1e6:.2f} MB)")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry (``python -m forceqp.replay RUN_DIR [--out FILE.html]``)."""
    parser = argparse.ArgumentParser(prog="forceqp replay")
    add_arguments(parser)
    return main_replay(parser.parse_args(argv))


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
