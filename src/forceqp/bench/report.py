"""``README.md`` of a bench folder, generated from its CSV/JSON files (never hand-edited).

Sections: how it was made (command, wall time, machine), the summary table, the figures,
"The chapter's claims": a table with each claim of :data:`forceqp.bench.claims.CLAIMS`, its verdict on
the chapter's kinematic plant and "under physics" (recomputed on the MuJoCo runs,
:func:`forceqp.bench.claims.evaluate_physics`), then our numbers and how each is measured (with its
thresholds); and "Beyond the chapter: adaptation laws" (:func:`law_lines`): every scenario of
the folder × law × {reference, rnn} with the force RMSE after settle, the time after first
contact until |F − F_d| stays below 1 N, and the final K̂p error, all computed from the rows
and the cells' records; "Beyond the chapter: objectives and acceleration bounds"
(:func:`objective_lines`): per scenario run with another objective than the chapter's or with
acceleration bounds, per objective and backend, the kinetic energy, the joint drift over one
lap, the largest |θ̈| and its excess over ā, tracking, force, solve time and the agreement with
``reference``, with sentences computed from those rows.

"Contact" (:func:`contact_lines`, issue 21): the impact peaks of the physics circles without and
with the guarded approach, and the force, tangential and normal errors on the curved surfaces
per backend and law, from this folder's rows and those of ``DIR/contact/summary.csv``
(:data:`CONTACT_COMMAND`).

Files ``DIR/sections/*.md`` (e.g. the robustness sweep's reading) are appended verbatim.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Iterable, Mapping

from . import io as fio
from . import runner
from .claims import NOT_RUN, evaluate, evaluate_physics
from ..errors import ForceQPError
from ..scenario import load_scenario
from .metrics import read_summary
from .ranking import ranking_lines

#: Regenerating results/ (written into results/README.md).
REGENERATE_COMMAND = "forceqp bench --jobs 2 --rerun"

TABLE_COLUMNS = ("scenario", "robot", "plant", "solver", "profile", "adaptation", "pos_rmse_m", "ori_rmse_rad", "force_rmse_n",
                 "settle_time_s", "max_angle_violation_rad", "max_velocity_violation_rad_s",
                 "violation_steps", "failures", "fallback_steps", "sol_err_median", "solve_us_median",
                 "solve_us_p99", "step_us_median", "deadline_misses", "peak_qdot_norm")
#: The laws and backends of the "Beyond the chapter" section (issue #13).
LAW_SECTION_LAWS = ("chapter", "normalized", "rls")
LAW_SECTION_SOLVERS = ("reference", "rnn")
#: The command that fills that section for every shipped scenario.
LAW_SECTION_COMMAND = ("forceqp bench --laws chapter normalized rls --solvers reference rnn "
                       "--jobs 2 --out DIR")


#: The contact section (issue 21): (chapter's approach, guarded approach) scenario pairs, the
#: curved-surface scenarios, and the command that writes their rows to ``results/contact``.
CONTACT_PAIRS = (("circle-mujoco", "circle-mujoco-guarded"),
                 ("panda-circle-mujoco", "panda-circle-mujoco-guarded"))
CURVED_SCENARIOS = ("sphere-polish", "cylinder-circle-mujoco")
CONTACT_COMMAND = ("forceqp bench --scenarios sphere-polish cylinder-circle-mujoco "
                   "circle-mujoco-guarded panda-circle-mujoco-guarded --solvers reference rnn "
                   "--laws rls chapter --jobs 2 --no-figures --out results/contact")


def _g(v: Any, digits: int = 3) -> str:
    if isinstance(v, str):
        return v
    try:
        f = float(v)
    except (TypeError, ValueError):
        return str(v)
    if math.isnan(f):
        return "nan"
    if isinstance(v, (int,)) or (float(f).is_integer() and abs(f) < 1e6 and not isinstance(v, float)):
        return str(int(f))
    return f"{f:.{digits}g}"


def _table(rows: Iterable[Mapping[str, Any]], cols: Iterable[str]) -> str:
    cols = list(cols)
    out = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        out.append("| " + " | ".join(_g(r[c]) for c in cols) + " |")
    return "\n".join(out)


def claim_lines(rows: list[dict[str, Any]], cells: Mapping[tuple[str, str], Mapping[str, Any]]) -> list[str]:
    """Markdown, one item per claim of :data:`forceqp.bench.claims.CLAIMS`, with its computed verdict
    and, where the folder has MuJoCo runs, the verdict under physics."""

    out = []
    for (c, f), (_, fp) in zip(evaluate(rows, cells), evaluate_physics(rows, cells)):
        text = f"**{c.says} ({c.where})** — {f.verdict}: {f.numbers}."
        if fp.verdict != NOT_RUN:
            text += f" Under physics (MuJoCo): {fp.verdict}: {fp.numbers}."
        out.append(text + f" Measured: {c.how()}.")
    return out


def claim_table(rows: list[dict[str, Any]], cells: Mapping[tuple[str, str], Mapping[str, Any]]) -> str:
    """The claims as a Markdown table: claim, where, verdict (kinematic plant), under physics."""

    out = ["| claim | where | verdict | under physics |", "|---|---|---|---|"]
    for (c, f), (_, fp) in zip(evaluate(rows, cells), evaluate_physics(rows, cells)):
        out.append(f"| {c.says} | {c.where} | {f.verdict} | {fp.verdict} |")
    return "\n".join(out)


def _label(r: Mapping[str, Any]) -> str:
    return r["solver"] if r["profile"] == "default" else f"{r['solver']}@{r['profile']}"


def law_lines(rows: list[dict[str, Any]], cells: Mapping[tuple[str, str], Mapping[str, Any]]) -> list[str]:
    """The "Beyond the chapter: adaptation laws" table (module docstring), from the rows with
    the default profile and a backend of :data:`LAW_SECTION_SOLVERS`, ordered scenario, law,
    backend; the cell's record gives the contact time (``force_within_1N_after_contact_s``) and
    the true stiffness. Lists the (scenario, law, backend) combinations the folder lacks."""
    by_cell = {}
    for (s, lab), m in cells.items():
        by_cell[(s, m.get("solver", lab), str(m.get("profile", "default")),
                 str(m.get("scenario_info", {}).get("adaptation", "chapter")))] = m
    scen = list(dict.fromkeys(str(r["scenario"]) for r in rows))
    have = {}
    for r in rows:
        if r["profile"] != "default" or r["solver"] not in LAW_SECTION_SOLVERS:
            continue
        have[(str(r["scenario"]), str(r.get("adaptation", "chapter")), str(r["solver"]))] = r
    lines = ["| scenario | law | backend | force RMSE after settle (N) | \\|F − F_d\\| < 1 N from (s after first contact) "
             "| final K̂p error (N/m) | final K̂p error (rel.) |", "|---|---|---|---|---|---|---|"]
    missing = []
    for s in scen:
        for law in LAW_SECTION_LAWS:
            for solver in LAW_SECTION_SOLVERS:
                r = have.get((s, law, solver))
                if r is None:
                    missing.append(f"{s}/{law}/{solver}")
                    continue
                m = by_cell.get((s, solver, "default", law), {})
                k = m.get("scenario_info", {}).get("stiffness", math.nan)
                t1 = m.get("stats", {}).get("force_within_1N_after_contact_s", math.nan)
                try:
                    err = float(r["kp_hat_final"]) - float(k)
                except (TypeError, ValueError):
                    err = math.nan
                rel = abs(err) / float(k) if isinstance(k, (int, float)) and k else math.nan
                lines.append(f"| {s} | {law} | {solver} | {_g(r['force_rmse_n'])} | {_g(t1)} | {_g(err)} | {_g(rel)} |")
    if len(lines) == 2:
        lines = ["(no run of reference or rnn with the default profile in this folder)"]
    out = ["Every scenario of this folder × law × backend, from `summary.csv` and the cells' `cell.json` "
           "(force RMSE after the settle time; time from the first step with a true contact force until "
           "|F − F_d| stays below 1 N to the end of the run, nan if it never does; K̂p at the end minus the "
           "true stiffness).", "", *lines]
    if missing:
        groups: dict[tuple[str, str], list[str]] = {}
        for x in missing:
            sc, law, solver = x.rsplit("/", 2)
            groups.setdefault((law, solver), []).append(sc)
        parts = [f"`{law}` × `{solver}` on " + ("every scenario" if len(v) == len(scen) else ", ".join(f"`{x}`" for x in v))
                 for (law, solver), v in groups.items()]
        out += ["", f"Not run in this folder ({len(missing)} of {len(scen) * len(LAW_SECTION_LAWS) * len(LAW_SECTION_SOLVERS)} combinations): " + "; ".join(parts)
                + f". `{LAW_SECTION_COMMAND}` runs every shipped scenario with each law."]
    return out


#: The command that fills the objectives section (issue #20).
OBJECTIVE_SECTION_COMMAND = ("forceqp bench --scenarios panda-circle-kinetic panda-circle-repetitive "
                             "iiwa14-circle-accel --objectives velocity kinetic repetitive manipulability "
                             "--solvers reference qpsolvers:daqp clarabel proxqp osqp rnn --jobs 2 --out DIR")
OBJECTIVE_COLUMNS = ("kinetic_energy_js", "joint_drift_rad", "accel_max_rad_s2", "accel_violation_rad_s2",
                     "pos_rmse_m", "force_rmse_n", "solve_us_median", "sol_err_median", "failures",
                     "fallback_steps")


def _f(v: Any) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def objective_lines(rows: list[dict[str, Any]], cells: Mapping[tuple[str, str], Mapping[str, Any]]) -> list[str]:
    """The "Beyond the chapter: objectives and acceleration bounds" section (module docstring):
    the scenarios with a row whose objective is not the chapter's ``velocity`` or whose
    acceleration bounds are on (the cells' ``scenario_info``), one table row per (scenario,
    objective, backend), then sentences computed from those rows: the kinetic energy of each
    objective against ``velocity`` on the same scenario and backend, the drift of each against
    ``velocity``, the largest excess of |θ̈| over ā with bounds on, and the range of the
    backends' median disagreement with ``reference`` (sol_err_median) per objective."""
    bounds = {str(m.get("scenario_info", {}).get("name", s)): str(m.get("scenario_info", {}).get(
        "acceleration_bounds", "none")) for (s, _), m in cells.items()}
    scen = [s for s in dict.fromkeys(str(r["scenario"]) for r in rows)
            if any(str(r.get("objective", "velocity")) != "velocity" for r in rows if str(r["scenario"]) == s)
            or bounds.get(s, "none") != "none"]
    if not scen:
        return ["(no run with another objective than `velocity` or with acceleration bounds in this folder; "
                f"`{OBJECTIVE_SECTION_COMMAND}` makes them)"]
    sel = [r for r in rows if str(r["scenario"]) in scen]
    sel.sort(key=lambda r: (scen.index(str(r["scenario"])), str(r.get("objective", "velocity")), _label(r)))
    head = ("| scenario | bounds | objective | backend | ∫T dt (J·s) | drift per lap (rad) | max \\|θ̈\\| (rad/s²) "
            "| \\|θ̈\\| − ā (rad/s²) | pos RMSE (m) | force RMSE (N) | solve median (µs) | sol_err median | failures "
            "| fallback steps |")
    lines = ["Per scenario × objective × backend, from `summary.csv` (definitions in `forceqp.bench.metrics`: "
             "∫T dt is the true arm's kinetic energy integrated over the run, drift ‖θ(t_s + T) − θ(t_s)‖ over one "
             "period of the path from the settle time, |θ̈| from consecutive commands, sol_err against `reference` "
             "on the same problems).", "", head, "|" + "---|" * 14]
    for r in sel:
        lines.append(f"| {r['scenario']} | {bounds.get(str(r['scenario']), 'none')} | {r.get('objective', 'velocity')} "
                     f"| {_label(r)} | " + " | ".join(_g(r[c]) for c in OBJECTIVE_COLUMNS) + " |")
    by = {(str(r["scenario"]), str(r.get("objective", "velocity")), _label(r)): r for r in sel}
    said: list[str] = []
    for (s, obj, lab), r in by.items():
        v = by.get((s, "velocity", lab))
        if obj == "velocity" or v is None:
            continue
        e, ev = _f(r["kinetic_energy_js"]), _f(v["kinetic_energy_js"])
        d, dv = _f(r["joint_drift_rad"]), _f(v["joint_drift_rad"])
        parts = []
        if math.isfinite(e) and math.isfinite(ev) and ev > 0:
            parts.append(f"∫T dt {_g(e)} J·s, {e / ev:.2f}× the `velocity` objective's {_g(ev)} J·s")
        if math.isfinite(d) and math.isfinite(dv):
            parts.append(f"joint drift per lap {_g(d)} rad against {_g(dv)} rad")
        if parts:
            said.append(f"- `{s}`, `{lab}`, objective `{obj}`: " + "; ".join(parts) + ".")
    for s in scen:
        if bounds.get(s, "none") == "none":
            continue
        rs = [r for r in sel if str(r["scenario"]) == s]
        worst = max(rs, key=lambda r: _f(r["accel_violation_rad_s2"]))
        said.append(f"- `{s}` (acceleration bounds `{bounds[s]}`): the largest |θ̈| − ā over its {len(rs)} runs is "
                    f"{_g(worst['accel_violation_rad_s2'])} rad/s² (`{_label(worst)}`, objective "
                    f"`{worst.get('objective', 'velocity')}`); the largest |θ̈| is "
                    f"{_g(max(_f(r['accel_max_rad_s2']) for r in rs))} rad/s².")
    for obj in dict.fromkeys(str(r.get("objective", "velocity")) for r in sel):
        rs = [r for r in sel if str(r.get("objective", "velocity")) == obj and r["solver"] != "reference"
              and math.isfinite(_f(r["sol_err_median"]))]
        if rs:
            worst = max(rs, key=lambda r: _f(r["sol_err_median"]))
            best = min(rs, key=lambda r: _f(r["sol_err_median"]))
            said.append(f"- Objective `{obj}`: the backends' median ‖ω − ω_ref‖∞ against `reference` ranges from "
                        f"{_g(best['sol_err_median'])} (`{_label(best)}` on `{best['scenario']}`) to "
                        f"{_g(worst['sol_err_median'])} (`{_label(worst)}` on `{worst['scenario']}`).")
    return lines + ([""] + said if said else []) + [
        "", f"`{OBJECTIVE_SECTION_COMMAND}` runs every objective on these scenarios."]


def _desired_force(name: str) -> float:
    """F_d at t = 0 of a shipped scenario (NaN if it cannot be loaded)."""
    try:
        return float(load_scenario(name).force(0.0))
    except ForceQPError:
        return math.nan


def contact_lines(rows: list[dict[str, Any]], extra: list[dict[str, Any]]) -> list[str]:
    """The "Contact" section (module docstring) from ``rows`` and ``extra`` (the contact folder's)."""
    by = {}
    for r in [*rows, *extra]:
        if r["profile"] == "default":
            by[(str(r["scenario"]), str(r["solver"]), str(r.get("adaptation", "chapter")))] = r
    out = [f"Rows of this folder and of `contact/` (`{CONTACT_COMMAND}`). Impact peak: the largest true "
           "contact force over the 0.5 s after the first contact (`impact_peak_n`); the guarded approach "
           "limits the normal rate to `approach_speed` until the contact and lands with the force "
           "reference ramped from the first reading to F_d over `force_ramp_time`.", ""]
    table = ["| scenarios | backend | law | chapter's approach (N) | guarded (N) | guarded / F_d |",
             "|---|---|---|---|---|---|"]
    ratios, plain = [], []
    for a, b in CONTACT_PAIRS:
        fd = _desired_force(b)
        for (sc, solver, law), rg in sorted(by.items()):
            if sc != b or (a, solver, law) not in by:
                continue
            ru = by[(a, solver, law)]
            pu, pg = float(ru["impact_peak_n"]), float(rg["impact_peak_n"])
            ratios.append(pg / fd)
            plain.append(pu / fd)
            table.append(f"| {a} → {b} | {solver} | {law} | {_g(pu)} | {_g(pg)} | {_g(pg / fd)} |")
    if ratios:
        out += [f"With the guarded approach the impact peak is {_g(min(ratios))}–{_g(max(ratios))} × F_d "
                f"over the {len(ratios)} (backend, law) pairs run both ways; with the chapter's approach "
                f"{_g(min(plain))}–{_g(max(plain))} × F_d.", "", *table, ""]
    else:
        out += ["(no scenario pair run both with and without the guarded approach in these rows)", ""]
    curved = [(k, r) for k, r in sorted(by.items()) if k[0] in CURVED_SCENARIOS]
    if curved:
        worst = max(curved, key=lambda kr: float(kr[1]["normal_err_rmse_deg"])
                    if math.isfinite(float(kr[1]["normal_err_rmse_deg"])) else -1.0)
        out += ["Curved surfaces (true geometry believed): force RMSE and tangential RMSE after the settle "
                "time (tangential error with the true surface's normal at the tool), normal error RMSE "
                "(angle between the controller's n̂ and the true normal at the traced tool point, over "
                f"the contact steps). The largest normal error is {_g(worst[1]['normal_err_rmse_deg'])}° "
                f"({worst[0][0]}, {worst[0][1]}, {worst[0][2]}).", "",
                "| scenario | plant | normal estimation | backend | law | force RMSE (N) | tangential RMSE (m) | normal error RMSE (°) |",
                "|---|---|---|---|---|---|---|---|"]
        for (sc, solver, law), r in curved:
            try:
                how = load_scenario(sc).controller.normal_estimation
            except ForceQPError:
                how = "?"
            out.append(f"| {sc} | {r['plant']} | {how} | {solver} | {law} | {_g(r['force_rmse_n'])} | "
                       f"{_g(r['pos_rmse_m'])} | {_g(r['normal_err_rmse_deg'])} |")
    else:
        out.append("(no curved-surface scenario in these rows)")
    return out


# --------------------------------------------------------------------------------------


def write_readme(folder: str | Path, wall_s: float | None = None, ran: int | None = None,
                 skipped: int | None = None, jobs: int | None = None,
                 failed: list[tuple[str, str]] | None = None, scheduler: str | None = None) -> Path:
    """Generate ``folder/README.md`` from summary.csv, meta.json and the cells' cell.json."""

    d = Path(folder)
    rows = read_summary(d / "summary.csv").to_dict("records") if (d / "summary.csv").is_file() else []
    meta = fio.read_json(d / "meta.json") if (d / "meta.json").is_file() else {}
    cells = runner.load_cells(d)
    total_cell_s = sum(float(m.get("wall_s", 0.0)) for m in cells.values())
    lines = ["# forceqp bench results", "",
             "Generated by `forceqp bench` from the files in this folder (summary.csv, meta.json, "
             "`<scenario>/<solver>/cell.json`); do not edit by hand.", ""]
    lines += ["## Ranking", "",
              "Which backend for which kind of problem (`forceqp.bench.ranking`: per family of scenarios, "
              "cells within the success criteria, then accuracy against `reference`, then solve time; "
              "each reason is computed from the numbers).", "", *ranking_lines(rows)]
    lines += ["## How this was made", ""]
    lines.append(f"- Command: `{meta.get('command', 'forceqp bench')}` (started {meta.get('started', '?')}).")
    if wall_s is not None:
        extra = f", {ran} cells run, {skipped} reused from an earlier run" if ran is not None else ""
        where = f"on the Dask scheduler {scheduler}" if scheduler else f"with --jobs {jobs}"
        lines.append(f"- Wall time of that invocation: {wall_s:.1f} s {where}{extra}; "
                     f"the cells' own run times sum to {total_cell_s:.1f} s (simulation with the accuracy check "
                     "against `reference` on every step, trace and files).")
    lines.append(f"- Regenerate from scratch: `{REGENERATE_COMMAND}` (default matrix, writes `results/`); "
                 "redraw the figures only: `forceqp plot results/`.")
    gi = d / ".gitignore"
    if gi.is_file() and "trace.csv" in gi.read_text(encoding="utf-8"):
        lines.append("- The per-step files (`<scenario>/<solver>/trace.csv`, `derived.csv`) are git-ignored here "
                     "for size; the bench regenerates them, and `forceqp plot` needs them. Each cell's "
                     "`summary.csv` and `cell.json` are kept.")
    pk = meta.get("packages", {})
    lines.append(f"- Machine: {meta.get('cpu', '?')}, {meta.get('cores', '?')} cores; Python {meta.get('python', '?')}; "
                 f"forceqp {meta.get('forceqp', '?')} (git {str(meta.get('git_commit'))[:12]}); "
                 + ", ".join(f"{k} {v}" for k, v in pk.items()) + ".")
    if failed:
        lines.append("- Cells that failed (no row): " + "; ".join(f"{a}: {b}" for a, b in failed) + ".")
    lines += ["", "## Summary", "",
              "All columns are in `summary.csv` (definitions in `forceqp.bench.metrics`); a selection:", "",
              _table(rows, TABLE_COLUMNS) if rows else "(no finished cells)", ""]
    lines += ["Units: m, rad, N, µs. Control metrics over the steady state (after the scenario's `settle_time` from "
              "the start and from each target switch; nan when the run is shorter); constraint and timing metrics over "
              "every step; sol_err = ‖ω − ω*‖∞ against `reference` on the very problem each backend saw.", ""]
    figs = sorted((d / "figures").glob("*.png")) if (d / "figures").is_dir() else []
    if figs:
        lines += ["## Figures", ""]
        for f in figs:
            lines += [f"### {f.stem}", "", f"![{f.stem}](figures/{f.name})", ""]
    lines += ["## The chapter's claims", "",
              "Verdicts are computed from the numbers above (`forceqp.bench.claims`) on the chapter's arm and law "
              "(`robot` iiwa-dh, `adaptation` chapter): on the kinematic plant, and under physics on the MuJoCo "
              "runs (`plant` mujoco; `circle-mujoco` is judged as `circle`; \"not run\" without such runs). "
              "Each item below says how.", "", claim_table(rows, cells), ""]
    for c in claim_lines(rows, cells):
        lines += [f"- {c}", ""]
    lines += ["## Beyond the chapter: adaptation laws", "", *law_lines(rows, cells), ""]
    lines += ["## Beyond the chapter: objectives and acceleration bounds", "",
              *objective_lines(rows, cells), ""]
    sub = d / "contact" / "summary.csv"
    extra = read_summary(sub).to_dict("records") if sub.is_file() else []
    lines += ["## Contact", "", *contact_lines(rows, extra), ""]
    sec = sorted((d / "sections").glob("*.md")) if (d / "sections").is_dir() else []
    for s in sec:
        lines += [s.read_text(encoding="utf-8").rstrip(), ""]
    path = d / "README.md"
    fio.atomic_write_text(path, "\n".join(lines).rstrip() + "\n")
    return path
