"""Pages of the documentation generated from forceqp's own registries and parser at build time
(``docs/conf.py`` calls :func:`generate`; the output folder ``docs/generated/`` is not committed).

- one page per backend (:func:`forceqp.solvers.names`, the qpsolvers bridge as one page), with
  its settings and their defaults per profile from the class (``SETTINGS``, ``PROFILE_SETTINGS``);
- one page per adaptation law (:data:`forceqp.adaptation.LAWS`), per shipped robot
  (:data:`forceqp.robots.registry.ROBOTS`) and per plant type (``[plant] type``,
  :data:`forceqp.scenario.parse.PLANT_TYPES`);
- objectives: :data:`OBJECTIVES_HOOK` (the QP-family work adds a registry; until it lands the
  page says so);
- the scenario file reference: every key the parser reads, found by parsing the shipped
  scenarios and a few variants with the parser's typed readers recorded (:func:`scenario_keys`):
  type, default, required or not, the checks the parser applies; the unit and meaning of each key
  from :data:`KEY_DOCS`. A key the parser reads that :data:`KEY_DOCS` does not describe stops
  the build (so the reference cannot fall behind the parser).
"""

from __future__ import annotations

import copy
import inspect
import re
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Callable

import numpy as np

import forceqp
from forceqp import adaptation, solvers
from forceqp.robots.registry import ROBOTS
from forceqp.scenario import parse as sparse

# --------------------------------------------------------------------------------------
# hooks


def _objectives_registry() -> dict[str, Any] | None:
    """OBJECTIVES HOOK: the objectives registry once it exists (the QP-family work adds
    ``forceqp.control.objectives`` with a registry of name → objective); None until then.
    When it lands, return that mapping here and :func:`_objective_pages` writes one page each."""
    try:
        from forceqp.control import objectives  # noqa: F401  (not in the tree yet)
    except ImportError:
        return None
    reg = getattr(objectives, "OBJECTIVES", None)
    return dict(reg) if isinstance(reg, dict) else None


OBJECTIVES_HOOK: Callable[[], dict[str, Any] | None] = _objectives_registry

#: ``[plant] type`` → the class that implements it (a new type must be added here).
PLANT_CLASSES = {"kinematic": "forceqp.plants.kinematic.KinematicPlant",
                 "mujoco": "forceqp.plants.mujoco.MujocoPlant"}

# --------------------------------------------------------------------------------------
# the scenario keys: unit and meaning (from README's "Scenario schema" and the parser)

#: full key → (unit, meaning). "" unit: dimensionless or text.
KEY_DOCS: dict[str, tuple[str, str]] = {
    "name": ("", "the scenario's name (file names, tables)"),
    "description": ("", "one line shown by `forceqp scenarios`"),
    "duration": ("s", "simulated time"),
    "dt": ("s", "control period"),
    "task": ("", '"pose" (6 task rows: position and orientation) or "position" (3 rows)'),
    "settle_time": ("s", "time after the start and after each target switch left out of the steady-state metrics"),
    "robot": ("table", "the arm"),
    "robot.model": ("", '"iiwa-dh" (the chapter\'s D-H iiwa), a shipped robot (`forceqp robots`) or "urdf"'),
    "robot.theta0": ("rad", "initial joint angles, one per joint of the chain"),
    "robot.theta_min": ("rad", "lower joint limits (URDF models: default from the URDF)"),
    "robot.theta_max": ("rad", "upper joint limits (URDF models: default from the URDF)"),
    "robot.dtheta_min": ("rad/s", "lower joint velocity limits (URDF models: default from the URDF)"),
    "robot.dtheta_max": ("rad/s", "upper joint velocity limits (URDF models: default from the URDF)"),
    "robot.lengths": ("m", "iiwa-dh only: true D1, D3, D5, D7"),
    "robot.lengths_estimate": ("m", "iiwa-dh only: initial estimate of the lengths (default: `lengths`)"),
    "robot.urdf": ("", 'model = "urdf" only: the URDF file, relative to the scenario file or absolute'),
    "robot.end_effector": ("", "URDF models: the link or fixed frame the chain ends at"),
    "robot.tool_offset": ("m", "URDF models: the tool point in the end-effector frame"),
    "robot.base_position": ("m", "URDF models: the base position in the world"),
    "robot.base_rpy": ("rad", "URDF models: the base orientation (roll, pitch, yaw)"),
    "robot.kinematic_error": ("m", "URDF models: each learnable length of the initial estimate off by ± this"),
    "robot.acceleration_limits": ("rad/s²", "per joint; default: the shipped arm's published values, none otherwise"),
    "surface": ("table", "the contact plane"),
    "surface.point": ("m", "a point of the true plane"),
    "surface.normal": ("", "unit normal, pointing out of the surface (towards the tool)"),
    "surface.stiffness": ("N/m", "true stiffness k_p"),
    "surface.damping": ("N s/m", "true damping k_d"),
    "surface.stiffness_estimate": ("N/m", "initial estimate of k_p (default: the true value)"),
    "surface.damping_estimate": ("N s/m", "initial estimate of k_d (default: the true value)"),
    "surface.point_estimate": ("m", "the controller's belief of a point of the plane (default: `point`)"),
    "surface.shape": ("", "plane (default), sphere or cylinder"),
    "surface.center": ("m", "sphere: its centre; cylinder: a point of its axis"),
    "surface.radius": ("m", "sphere or cylinder radius"),
    "surface.axis": ("", "cylinder: unit axis direction"),
    "surface.center_estimate": ("m", "the controller's belief of `center` (default: the truth)"),
    "surface.radius_estimate": ("m", "the controller's belief of `radius` (default: the truth)"),
    "path": ("table", "the desired tool path on the believed surface"),
    "path.type": ("", '"points", "circle" or "rhodonea"'),
    "path.points": ("m", "points: the targets, each on the believed surface"),
    "path.times": ("s", "points: switch times, from 0.0, strictly increasing"),
    "path.center": ("m", "circle, rhodonea: the centre, on the believed surface"),
    "path.radius": ("m", "circle: x_d = center + radius (cos(ωt) u + sin(ωt) v)"),
    "path.omega": ("rad/s", "circle, rhodonea: angular rate ω"),
    "path.u": ("", "circle, rhodonea: first in-plane axis (orthonormal with v, in the plane)"),
    "path.v": ("", "circle, rhodonea: second in-plane axis"),
    "path.amplitude_u": ("m", "rhodonea: x_d = center + sin(kωt)(amplitude_u cos(ωt) u + amplitude_v sin(ωt) v)"),
    "path.amplitude_v": ("m", "rhodonea: amplitude along v"),
    "path.petals_k": ("", "rhodonea: k (any positive number)"),
    "force": ("table", "the desired force F_d"),
    "force.type": ("", '"constant" (value) or "sine" (offset + amplitude sin(ωt))'),
    "force.value": ("N", "constant: F_d"),
    "force.offset": ("N", "sine: mean force"),
    "force.amplitude": ("N", "sine: amplitude"),
    "force.omega": ("rad/s", "sine: angular rate"),
    "controller": ("table", "gains, adaptation law and contact recovery"),
    "controller.alpha": ("1/s", "escape-velocity gain α of the box"),
    "controller.epsilon": ("s", "the RNN's time constant ε (3.11a-b)"),
    "controller.gamma_w": ("", "Γ₁: adaptation gains of K̂p, K̂d"),
    "controller.gamma_a": ("", "Γ₂: a number (γI) or one entry per learnable parameter"),
    "controller.adapt": ("", "false keeps the estimates at their *_estimate values"),
    "controller.eta": ("", '"measured" η = [s, ṡ] or "printed" η = [s, ṡ_r]'),
    "controller.tangential_gain": ("1/s", "K_t of the tangential tracking term"),
    "controller.orientation_gain": ("1/s", "K_o of the orientation term"),
    "controller.stiffness_range": ("N/m", "projection bounds of K̂p"),
    "controller.damping_range": ("N s/m", "projection bounds of K̂d"),
    "controller.length_range": ("m", "projection bounds of the learned lengths (magnitudes)"),
    "controller.adaptation": ("", "the adaptation law (`forceqp laws`)"),
    "controller.forgetting_time": ("s", "rls: memory time (λ = exp(−dt/T)); normalized: T in 1 + T ηᵀΓη"),
    "controller.rls_p0": ("", "rls: initial (and maximal) covariance of [k, c]"),
    "controller.estimate_surface_offset": ("", "estimate δ in F = k(s_nom + δ) + c ṡ"),
    "controller.contact_timeout": ("s", "below the contact threshold this long before searching"),
    "controller.search_speed": ("m/s", "speed along −n while searching for a lost contact"),
    "controller.contact_recovery": ("", "default: on for every law but chapter"),
    "controller.approach_speed": ("m/s", "guarded approach: the normal rate limit out of contact and while landing (unset: the chapter's (3.9))"),
    "controller.force_ramp_time": ("s", "landing: the force reference ramps from the first reading to F_d over this time"),
    "controller.normal_estimation": ("", "model (the believed surface's normal, default) or force (the measured force vector, friction removed)"),
    "controller.normal_filter_time": ("s", "time constant of the force-based normal estimate"),
    "controller.objective": ("", "the step QP's objective (`forceqp objectives`): velocity (the chapter's, default), kinetic, repetitive, manipulability, weighted"),
    "controller.objective_gain": ("1/s", "κ of the repetitive and manipulability objectives"),
    "controller.joint_weights": ("", "the weighted objective's diag(w), one positive entry per joint"),
    "controller.acceleration_bounds": ("", "none (default), box (ω_prev ± ā dt) or viable (box and the stop-before-the-limit bound)"),
    "faults": ("table", "injected faults, all off by default"),
    "faults.force_noise_std": ("N", "Gaussian noise σ on the force reading"),
    "faults.force_bias": ("N", "constant bias on the force reading"),
    "faults.seed": ("", "seed of the sensor noise"),
    "faults.dropout_start": ("s", "the sensor reads NaN from this time (−1: never)"),
    "faults.dropout_duration": ("s", "for this long"),
    "faults.contact_loss_time": ("s", "the surface moves away along its normal at this time (−1: never)"),
    "faults.contact_loss_distance": ("m", "by this distance"),
    "faults.stiffness_jump_time": ("s", "the true k_p is multiplied from this time on (−1: never)"),
    "faults.stiffness_jump_factor": ("", "by this factor"),
    "plant": ("table", "the plant (default: the chapter's kinematic plant)"),
    "plant.type": ("", '"kinematic" or "mujoco" (the physics plant)'),
    "plant.timestep": ("s", "mujoco: physics time step (divides dt)"),
    "plant.friction": ("", "mujoco: Coulomb friction coefficient μ of the tool on the surface"),
    "plant.tool_radius": ("m", "mujoco: radius of the tool sphere"),
    "plant.surface_mass": ("kg", "mujoco: mass of the sprung surface body"),
    "plant.servo_bandwidth": ("rad/s", "mujoco: joint servo bandwidth (gains critically damped from M(θ0))"),
    "plant.servo_kp": ("N m/rad", "mujoco: per-joint servo stiffness (with servo_kv, instead of the bandwidth)"),
    "plant.servo_kv": ("N m s/rad", "mujoco: per-joint servo damping"),
    "plant.gravity": ("", "mujoco: gravity on (with gravity compensation by the servos)"),
}


@dataclass
class KeyInfo:
    """What the parser does with one key, merged over every document parsed."""

    key: str
    kinds: set[str] = field(default_factory=set)
    defaults: list[str] = field(default_factory=list)
    required: set[bool] = field(default_factory=set)
    checks: set[str] = field(default_factory=set)


def _fmt_default(v: Any) -> str:
    if isinstance(v, np.ndarray):
        v = v.tolist()
    if isinstance(v, float):
        return f"{v:g}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_fmt_default(x) for x in v) + "]"
    return repr(v) if isinstance(v, str) else str(v).lower() if isinstance(v, bool) else str(v)


def _variants() -> list[tuple[str, dict]]:
    """The documents parsed: every shipped scenario and variants that reach the other branches."""
    docs = []
    shipped = resources.files("forceqp.scenario.shipped")
    for entry in sorted(shipped.iterdir(), key=lambda p: p.name):
        if entry.name.endswith(".toml"):
            docs.append((entry.name, tomllib.loads(entry.read_text(encoding="utf-8"))))
    base = next(d for n, d in docs if n == "circle.toml")

    def variant(name: str, edit: Callable[[dict], None]) -> None:
        d = copy.deepcopy(base)
        edit(d)
        docs.append((name, d))

    variant("sine force, faults, point estimate", lambda d: (
        d.update(force={"type": "sine", "offset": 20.0, "amplitude": 2.0, "omega": 1.0}, faults={}),
        d["surface"].update(point_estimate=d["surface"]["point"]),
        d.setdefault("controller", {}).update(gamma_a=[100.0] * 4)))
    variant("kinematic plant table", lambda d: d.update(plant={"type": "kinematic"}))
    variant("weighted objective", lambda d: d.setdefault("controller", {}).update(
        objective="weighted", joint_weights=[1.0] * 7))
    sphere = copy.deepcopy(next(d for n, d in docs if n == "sphere-polish.toml"))
    sphere["surface"].update(center_estimate=sphere["surface"]["center"],
                             radius_estimate=sphere["surface"]["radius"])
    docs.append(("sphere with believed centre and radius", sphere))
    mujoco = next(d for n, d in docs if n == "circle-mujoco.toml")
    m = copy.deepcopy(mujoco)
    m["plant"] = {k: v for k, v in m["plant"].items() if k != "servo_bandwidth"}
    m["plant"].update(servo_kp=[100.0] * 7, servo_kv=[10.0] * 7)
    docs.append(("mujoco servo gains", m))
    urdf = next(d for n, d in docs if d.get("robot", {}).get("model") == "iiwa14")
    u = copy.deepcopy(urdf)
    u["robot"].update(model="urdf", urdf=str(ROBOTS["iiwa14"].path), end_effector=ROBOTS["iiwa14"].end_effector)
    docs.append(("urdf model", u))
    return docs


def scenario_keys() -> dict[str, KeyInfo]:
    """Every key the parser reads, with its type, defaults, required flag and checks, recorded
    from the parser's typed readers while it parses :func:`_variants`."""
    info: dict[str, KeyInfo] = {}
    Reader = sparse._Reader
    depth = [0]

    def rec(r, k, kind, default=None, required=False, checks=()):
        ki = info.setdefault(r.key(k), KeyInfo(r.key(k)))
        ki.kinds.add(kind)
        ki.required.add(required)
        if default is not None:
            d = _fmt_default(default)
            if d not in ki.defaults:
                ki.defaults.append(d)
        ki.checks.update(checks)

    def wrap(name, describe):
        orig = getattr(Reader, name)

        def method(self, k, *a, **kw):
            if depth[0] == 0:
                describe(self, k, *a, **kw)
            depth[0] += 1
            try:
                return orig(self, k, *a, **kw)
            finally:
                depth[0] -= 1
        return orig, method

    def d_number(r, k, default=None, *, positive=False, nonneg=False):
        rec(r, k, "number", default, default is None,
            ["finite"] + (["> 0"] if positive else []) + ([">= 0"] if nonneg else []))

    def d_integer(r, k, default):
        rec(r, k, "integer", default, False)

    def d_string(r, k, default=None, choices=None):
        rec(r, k, "string", default, default is None,
            [f"one of {', '.join(repr(c) for c in dict.fromkeys(choices))}"] if choices else [])

    def d_boolean(r, k, default):
        rec(r, k, "boolean", default if default is not None else "by law", False)

    def d_vector(r, k, length, default=None, *, positive=False):
        rec(r, k, "list of numbers", default, default is None,
            [f"{length} entries" if length else "any length", "finite"] + (["entries > 0"] if positive else []))

    def d_matrix(r, k, cols):
        rec(r, k, f"list of {cols}-vectors", None, True, ["non-empty", "finite"])

    def d_range(r, k, default):
        rec(r, k, "[min, max]", default, False, ["2 entries", "entries > 0", "min <= max"])

    def d_raw(r, k, required):
        v = r.table.get(k)
        rec(r, k, "table" if isinstance(v, dict) else "value", None, required)

    patches = {n: wrap(n, f) for n, f in (("number", d_number), ("integer", d_integer), ("string", d_string),
                                         ("boolean", d_boolean), ("vector", d_vector), ("matrix", d_matrix),
                                         ("range_pair", d_range), ("raw", d_raw))}
    try:
        for n, (_, m) in patches.items():
            setattr(Reader, n, m)
        for name, doc in _variants():
            try:
                sparse.scenario_from_dict(doc, source=f"docs:{name}")
            except forceqp.ScenarioError as exc:
                raise RuntimeError(f"docs: the variant '{name}' does not parse: {exc}") from None
    finally:
        for n, (orig, _) in patches.items():
            setattr(Reader, n, orig)
    # a key read both raw and typed: the typed reading is the one to show
    for ki in info.values():
        if len(ki.kinds) > 1:
            ki.kinds.discard("value")
    return info


def _scenario_reference() -> str:
    keys = scenario_keys()
    missing = sorted(set(keys) - set(KEY_DOCS))
    if missing:
        raise RuntimeError(f"docs: scenario key(s) {', '.join(missing)} have no unit and meaning in "
                           "docs/_ext/forceqp_docs.py KEY_DOCS; add them there")
    stale = sorted(set(KEY_DOCS) - set(keys))
    if stale:
        raise RuntimeError(f"docs: KEY_DOCS describes key(s) {', '.join(stale)} the parser does not read")
    tables: dict[str, list[KeyInfo]] = {"": []}
    for k, ki in keys.items():
        if "table" in ki.kinds:
            tables.setdefault(k, [])
            continue
        tables.setdefault(k.rpartition(".")[0], []).append(ki)
    out = ["# Scenario file reference", "",
           "Every key the scenario parser (`forceqp.scenario.parse`) reads, generated at build time by "
           "parsing the shipped scenarios and variants with the parser's readers recorded: the type, the "
           "default (— for a required key), the checks the parser applies and the unit. Every failed "
           "check, a missing required key and an unknown key (a misspelling included) raise one "
           "`forceqp.ScenarioError` naming the file, the key and what is wrong, e.g. "
           "`circle.toml: surface.normal: must be a unit vector (norm 1.1, off 1 by more than 1e-9)`.", "",
           "Checks beyond one key: the normal is unit (1e-9); u, v orthonormal and in the plane (1e-9); "
           "the path on the believed surface (1e-9); a limit with min > max; θ0 within its limits; a "
           "URDF arm's true and initial parameters within their projection ranges; a physics-only "
           "`[plant]` key with `type = \"kinematic\"`; a `timestep` that does not divide `dt`.", ""]
    for t, items in tables.items():
        out += [f"## `[{t}]`" if t else "## Top level", ""]
        if t:
            out += [KEY_DOCS[t][1] + ".", ""]
        out += ["| key | type | default | unit | meaning | checks |", "| --- | --- | --- | --- | --- | --- |"]
        for ki in items:
            unit, meaning = KEY_DOCS[ki.key]
            req = True in ki.required and False not in ki.required
            default = "—" if req else (" or ".join(ki.defaults) if len(ki.defaults) <= 2 else
                                       "depends on the model") if ki.defaults else "(optional)"
            lengths = sorted(c for c in ki.checks if c.endswith(" entries") and c[0].isdigit())
            if len(lengths) > 1:
                ki.checks -= set(lengths)
                ki.checks.add("one entry per joint")
            if True in ki.required and False in ki.required:
                default += " (required in some cases)"
            cell = lambda s: s.replace("|", "\\|")  # noqa: E731
            out.append(f"| `{ki.key.rpartition('.')[2]}` | {' / '.join(sorted(ki.kinds))} | {cell(default)} | "
                       f"{unit} | {cell(meaning)} | {cell(', '.join(sorted(ki.checks)))} |")
        out.append("")
    return "\n".join(out)


# --------------------------------------------------------------------------------------
# registry pages


def _slug(name: str) -> str:
    return name.replace(":", "-").replace("<", "").replace(">", "")


def _class_path(cls: type) -> str:
    return f"{cls.__module__}.{cls.__qualname__}"


def _backend_pages() -> dict[str, str]:
    pages = {}
    names = [n for n in solvers.names() if not n.startswith(solvers.QPSOLVERS_PREFIX)]
    entries = [(n, solvers.backend_class(n)) for n in names]
    from forceqp.solvers.qpsolvers_ import QPSolversBackend
    entries.append(("qpsolvers:<name>", QPSolversBackend))
    for name, cls in entries:
        settings = dict(cls.SETTINGS)
        rows = ["| setting | default | " + " | ".join(f"`{p}` profile" for p in solvers.PROFILES) + " |",
                "| --- | --- | " + " | ".join("---" for _ in solvers.PROFILES) + " |"]
        for k, v in settings.items():
            per = [cls.PROFILE_SETTINGS.get(p, {}).get(k, v) for p in solvers.PROFILES]
            rows.append(f"| `{k}` | `{_fmt_default(v)}` | " + " | ".join(f"`{_fmt_default(x)}`" for x in per) + " |")
        kind = "an exact QP solver" if cls.is_qp_solver else "a chapter method (applied as it is, no fallback)"
        sub = ("Any solver qpsolvers reports installed; installed here: "
               + ", ".join(f"`{n}`" for n in solvers.available() if n.startswith(solvers.QPSOLVERS_PREFIX))
               + "." if name.startswith("qpsolvers") else "")
        pages[_slug(name)] = "\n".join([
            f"# `{name}`", "", f"`forceqp.solvers.make(\"{name}\", profile=..., **settings)` — {kind}. {sub}", "",
            "## Settings", "",
            *(rows if settings else ["No settings."]), "",
            "## The class", "", "```{eval-rst}", f".. autoclass:: {_class_path(cls)}", "   :no-index:",
            "   :members: solve, reset", "```", ""])
    return pages


def _law_pages() -> dict[str, str]:
    pages = {}
    for name, law in adaptation.LAWS.items():
        flags = (f"printed admittance (3.9) as printed: {law.printed_admittance}; contact recovery by "
                 f"default: {law.recovers_contact}")
        pages[name] = "\n".join([
            f"# `{name}`", "", f"{law.description}.", "", f"Select it with `[controller] adaptation = \"{name}\"` "
            f"or `forceqp bench --laws {name}`. {flags}.", "",
            "## K̂p, K̂d (force law)", "", "```{eval-rst}", f".. autoclass:: {_class_path(law.force)}",
            "   :no-index:", "```", "", "## p̂ (kinematic parameters)", "", "```{eval-rst}",
            f".. autoclass:: {_class_path(law.params)}", "   :no-index:", "```", ""])
    return pages


def _robot_pages() -> dict[str, str]:
    pages = {}
    for name, r in ROBOTS.items():
        model = f"`[robot] model = \"{name}\"`"
        file = f"URDF `src/forceqp/robots/data/{r.file}`" if r.file else "D-H parameters (no URDF)"
        pages[name] = "\n".join([f"# `{name}`", "", f"{r.source}.", "",
                                 f"- {r.dof} joints, end effector `{r.end_effector}`;",
                                 f"- {file};", f"- in a scenario: {model}.", ""])
    return pages


def _plant_pages() -> dict[str, str]:
    if set(PLANT_CLASSES) != set(sparse.PLANT_TYPES):
        raise RuntimeError(f"docs: PLANT_CLASSES {sorted(PLANT_CLASSES)} != the parser's plant types "
                           f"{sorted(sparse.PLANT_TYPES)}; update docs/_ext/forceqp_docs.py")
    pages = {}
    for name, path in PLANT_CLASSES.items():
        mod = path.rpartition(".")[0]
        pages[name] = "\n".join([f"# `{name}`", "", f"`[plant] type = \"{name}\"`.", "", "```{eval-rst}",
                                 f".. automodule:: {mod}", "   :no-index:", "   :no-members:", "",
                                 f".. autoclass:: {path}", "   :no-index:", "```", ""])
    return pages


def _objective_pages() -> dict[str, str]:
    reg = OBJECTIVES_HOOK()
    if not reg:
        return {}
    pages = {}
    for name, obj in reg.items():
        target = obj if inspect.isclass(obj) else type(obj)
        pages[_slug(name)] = "\n".join([f"# `{name}`", "", "```{eval-rst}", f".. autoclass:: {_class_path(target)}",
                                        "   :no-index:", "```", ""])
    return pages


#: the API reference's parts, in the order of the layers (README, "Layout")
API_PARTS = (("forceqp", "the package: `simulate`, `load_scenario`, `Controller`, the errors"),
             ("control", "the controller's parts"), ("plants", "plant seam, kinematic and MuJoCo plants"),
             ("robots", "robot models"), ("solvers", "backends and the solver boundary"),
             ("adaptation", "adaptation laws"), ("scenario", "TOML → typed scenario → models"),
             ("loop", "the closed loop"), ("bench", "the tools: bench, sweep, export, metrics, reports, diff"),
             ("cli", "the command line"))


def _api_pages() -> dict[str, str]:
    """One page per part; every public module of the package (no ``_private`` module)."""
    import pkgutil

    mods = sorted(m.name for m in pkgutil.walk_packages(forceqp.__path__, "forceqp.")
                  if not any(p.startswith("_") for p in m.name.split(".")))
    pages = {}
    for part, what in API_PARTS:
        if part == "forceqp":
            members = ["forceqp", "forceqp.errors", "forceqp.version"]
        else:
            members = [m for m in mods if m == f"forceqp.{part}" or m.startswith(f"forceqp.{part}.")]
        lines = [f"# `{members[0]}`" if part != "forceqp" else "# `forceqp`", "", what + ".", ""]
        for m in members:
            lines += [f"## `{m}`", "", "```{eval-rst}", f".. automodule:: {m}", "   :ignore-module-all:", "```", ""]
        pages[part] = "\n".join(lines)
    covered = {m for text in pages.values() for m in mods if f".. automodule:: {m}\n" in text}
    left = sorted(set(mods) - covered)
    if left:
        raise RuntimeError(f"docs: module(s) {', '.join(left)} are in no API page; add their part to API_PARTS")
    return pages


def _index(title: str, intro: str, folder: str, names: list[str]) -> str:
    return "\n".join([f"# {title}", "", intro, "", "```{toctree}", ":maxdepth: 1", "",
                      *[f"{folder}/{n}" for n in names], "```", ""])


def _write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    if not path.is_file() or path.read_text(encoding="utf-8") != text:  # keep mtimes: incremental builds
        path.write_text(text, encoding="utf-8")


def generate(out: Path) -> None:
    """Write every generated page under ``out`` (see the module docstring)."""
    out = Path(out)
    _write(out / "scenario-reference.md", _scenario_reference())
    groups = [
        ("backends", "Backends", "One page per backend of `forceqp.solvers` (`forceqp solvers` lists what is "
         "installed); the settings and their values per profile come from each class.", _backend_pages()),
        ("laws", "Adaptation laws", "One page per law of `forceqp.adaptation.LAWS` (`forceqp laws`).", _law_pages()),
        ("robots", "Robots", "One page per shipped robot of `forceqp.robots.registry.ROBOTS` (`forceqp robots`); "
         "any other URDF arm needs no code (`[robot] model = \"urdf\"`).", _robot_pages()),
        ("plants", "Plants", "One page per `[plant] type`.", _plant_pages()),
    ]
    groups.append(("api", "API reference", "Every public module, from its docstrings (autodoc), by layer.",
                   _api_pages()))
    objectives = _objective_pages()
    groups.append(("objectives", "Objectives",
                   "One page per objective of the objectives registry." if objectives else
                   "The step problem's objective is today P = 2I, q = 0 (min ωᵀω, eq. 3.10) for every "
                   "scenario. The QP-family work adds a registry of objectives; its pages are generated here "
                   "(hook: `OBJECTIVES_HOOK` in `docs/_ext/forceqp_docs.py`) once it exists.", objectives))
    for folder, title, intro, pages in groups:
        for name, text in pages.items():
            _write(out / folder / f"{name}.md", text)
        _write(out / f"{folder}.md", _index(title, intro, folder, list(pages)))


# --------------------------------------------------------------------------------------
# docstrings: Unicode math as written

_ROLE = re.compile(r":[a-z:]+:`([^`]*)`")


def _escape_bars(text: str) -> str:
    """``|x|`` (an absolute value) is a substitution reference in reStructuredText; escape each
    ``|`` outside inline literals (````...````)."""
    parts = text.split("``")
    return "``".join(p.replace("|", "\\|") if i % 2 == 0 else p for i, p in enumerate(parts))


def _is_table_line(stripped: str) -> bool:
    return stripped.startswith(("| ", "+-", "+=")) or (len(stripped) > 1 and stripped[0] == stripped[-1] == "|"
                                                        and stripped.count("|") > 2)


def escape_math_bars(app: Any, what: str, name: str, obj: Any, options: Any, lines: list[str]) -> None:
    """autodoc-process-docstring, before napoleon: keep the docstring as written (for
    :func:`render_as_written`) and escape the bars of absolute values (‖Aω − b‖∞ is fine,
    |F − F_d| is a substitution reference in reStructuredText) so they render as written.
    Literal blocks (after ``::``), inline literals and table or line-block lines are left alone."""
    _RAW[name] = list(lines)
    literal_indent: int | None = None
    for i, line in enumerate(lines):
        stripped = line.lstrip()
        indent = len(line) - len(stripped)
        if literal_indent is not None:
            if not stripped or indent > literal_indent:
                continue
            literal_indent = None
        if stripped.endswith("::"):
            literal_indent = indent
        if "|" in line and not _is_table_line(stripped):
            lines[i] = line[:indent] + _escape_bars(stripped)


_RAW: dict[str, list[str]] = {}


def _rst_problems(text: str) -> list[str]:
    """docutils' warnings and errors on ``text`` (Sphinx roles replaced by literals first)."""
    import io

    from docutils.core import publish_doctree
    from docutils.utils import SystemMessage

    stream = io.StringIO()
    try:
        publish_doctree(_ROLE.sub(r"``\1``", text), settings_overrides={
            "report_level": 2, "halt_level": 5, "warning_stream": stream, "file_insertion_enabled": False})
    except SystemMessage as exc:  # pragma: no cover - halt_level 5 never halts
        return [str(exc)]
    return [ln for ln in stream.getvalue().splitlines() if "(WARNING/" in ln or "(ERROR/" in ln or "(SEVERE/" in ln]


def render_as_written(app: Any, what: str, name: str, obj: Any, options: Any, lines: list[str]) -> None:
    """autodoc-process-docstring, after napoleon: a docstring that is not valid
    reStructuredText (plain-text displays of equations, aligned tables of a free layout) is
    shown as written, as a literal block, rather than mangled or failing the build."""
    raw = _RAW.pop(name, None)
    if not lines or raw is None:
        return
    directive_names = ("ivar", "vartype", "param", "type", "raises", "returns", "rtype")
    text = "\n".join(ln for ln in lines if not ln.lstrip().startswith(tuple(f":{d}" for d in directive_names))
                     and not ln.lstrip().startswith(".. "))
    if _rst_problems(text):
        lines[:] = ["::", ""] + [("    " + ln) if ln.strip() else "" for ln in raw] + [""]


def setup(app: Any) -> dict[str, Any]:
    app.connect("autodoc-process-docstring", escape_math_bars, priority=100)
    app.connect("autodoc-process-docstring", render_as_written, priority=900)
    return {"parallel_read_safe": True}
