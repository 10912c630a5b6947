"""``README.md`` of a bench folder, generated from its CSV/JSON files (never hand-edited).

Sections: how it was made (command, wall time, machine), the summary table, the figures, and
"The chapter's claims": for each claim of §3.4 a verdict computed from the data, with our
numbers and — where a claim does not hold — the reason the data points to.

Verdict thresholds (stated in the README too): "≈ 20 rad/s" holds within a factor 2
(10–40 rad/s); "≈ 0.5 s" within a factor 2 (0.25–1 s); "keeps every bound" means no joint
angle or velocity beyond its limit by more than 1e-6; "converges within 1 s" means the
tangential error enters and stays within 5 mm and the orientation error within 0.01 rad by
1 s; an estimate has "converged" when its range over the last 20 % of the run is below 1 %
of its value (K̂p, K̂d) or 1 mm (â).

Files ``DIR/sections/*.md`` (e.g. the robustness sweep's reading) are appended verbatim.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Iterable, Mapping

from . import io as fio

TABLE_COLUMNS = ("scenario", "solver", "profile", "pos_rmse_m", "ori_rmse_rad", "force_rmse_n",
                 "settle_time_s", "max_angle_violation_rad", "max_velocity_violation_rad_s",
                 "violation_steps", "failures", "fallback_steps", "sol_err_median", "solve_us_median",
                 "solve_us_p99", "step_us_median", "deadline_misses", "peak_qdot_norm")
BOUND_TOL = 1e-6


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


def _load_cells(folder: Path) -> dict[tuple[str, str], dict[str, Any]]:
    cells = {}
    for p in sorted(folder.glob("*/*/cell.json")):
        if not (p.parent / "summary.csv").is_file():
            continue
        try:
            meta = fio.read_json(p)
        except (OSError, ValueError):
            continue
        cells[(meta["scenario_info"]["name"], meta.get("label", p.parent.name))] = meta
    return cells


# --------------------------------------------------------------------------------------
# the claims


def _row(rows: list[dict[str, Any]], scenario: str, label: str) -> dict[str, Any] | None:
    for r in rows:
        lab = r["solver"] if r["profile"] == "default" else f"{r['solver']}@{r['profile']}"
        if r["scenario"] == scenario and lab == label:
            return r
    return None


def _excursion_text(exc: list[dict[str, Any]]) -> str:
    if not exc:
        return "no joint leaves its limits"
    return "; ".join(f"θ{e['joint']} beyond its {e['side']} bound by up to {e['max_excess']:.3g} rad "
                     f"during {e['first_t']:.2f}–{e['last_t']:.2f} s" for e in exc)


def claims(rows: list[dict[str, Any]], cells: Mapping[tuple[str, str], Mapping[str, Any]]) -> list[str]:
    """Markdown paragraphs, one per claim of §3.4, each with its data-derived verdict."""
    out: list[str] = []
    labels = list(dict.fromkeys(lab for _, lab in cells))

    # 1-2. PJMI on fixed-point-pjmi
    sc = "fixed-point-pjmi"
    r = _row(rows, sc, "pjmi")
    c = cells.get((sc, "pjmi"))
    if r is None or c is None:
        out.append("**PJMI peak ‖θ̇‖ ≈ 20 rad/s; θ6 over its bound during 0.2–1 s (§3.4.2)** — not run "
                   "(needs `pjmi` on `fixed-point-pjmi`).")
    else:
        p = float(r["peak_qdot_norm"])
        ok = 10.0 <= p <= 40.0
        tpk = c["stats"].get("peak_qdot_t", math.nan)
        txt = (f"**PJMI peak ‖θ̇‖ ≈ 20 rad/s (§3.4.2)** — {'supported' if ok else 'not supported'}: "
               f"our peak is {p:.3g} rad/s at t = {tpk:.3f} s on `{sc}` "
               f"(velocity limit ±2 rad/s; {int(r['violation_steps'])} steps break a bound).")
        if not ok:
            txt += (" The peak depends on the first steps' reference velocity (3.9) and the Jacobian at θ0; "
                    "PJMI applies J⁺ẋ̂_r without any bound, so its size follows the outer-loop gains, "
                    "not a limit.")
        neg = _row(rows, "fixed-point-pjmi-neg", "pjmi")
        if neg is not None:
            txt += f" With P1 y = −0.6 (`fixed-point-pjmi-neg`) the peak is {float(neg['peak_qdot_norm']):.3g} rad/s."
        out.append(txt)
        exc = c["stats"].get("angle_excursions", [])
        six = [e for e in exc if e["joint"] == 6 and e["side"] == "upper"]
        in_window = [e for e in six if e["first_t"] <= 1.0 and e["last_t"] >= 0.2]
        if in_window:
            verdict = "supported"
            why = ""
        elif exc:
            verdict = "partly supported"
            why = (" PJMI does break joint limits, but not θ6 in that window. Which joint runs out first "
                   "depends on the kinematic model; the chapter's D-H table (Fig. 3.3) is missing and "
                   "NOTES.md's reconstruction is what we use, so the joint that hits differs.")
        else:
            verdict = "not supported"
            why = " In our run PJMI stays inside the angle limits."
        out.append(f"**θ6 exceeds its upper bound during 0.2–1 s with PJMI (§3.4.2)** — {verdict}: "
                   f"{_excursion_text(exc)}.{why}")

    # 3. RNN and QP backends keep every bound
    from .solvers.base import CHECK_TOL

    bounded = [lab for lab in labels
               if any(m.get("is_qp_solver") or m.get("solver", "").startswith("rnn")
                      for (s, l2), m in cells.items() if l2 == lab)]
    if not bounded:
        out.append("**RNN and QP backends keep every bound** — not run (no RNN or QP backend in the matrix).")
    else:
        bad = []
        within_tol = []
        for (s, lab), m in sorted(cells.items()):
            if lab not in bounded:
                continue
            r = _row(rows, s, lab)
            if r is None:
                continue
            va, vv = float(r["max_angle_violation_rad"]), float(r["max_velocity_violation_rad_s"])
            if not (va <= BOUND_TOL and vv <= BOUND_TOL):
                item = (f"`{lab}` on `{s}`: angle {va:.2g} rad, velocity {vv:.2g} rad/s over "
                        f"{int(r['violation_steps'])} steps")
                tol = CHECK_TOL.get(r["profile"], math.inf)
                if m.get("is_qp_solver") and max(va, vv) <= tol:
                    within_tol.append(item)
                else:
                    bad.append(item)
        names = ", ".join(f"`{b}`" for b in bounded)
        if not bad and not within_tol:
            out.append(f"**RNN and QP backends keep every bound (§3.4.2, §3.4.3)** — supported: {names} "
                       f"keep every joint angle and velocity within its limits (to {BOUND_TOL:g}) in every scenario run.")
        else:
            verdict = "not supported" if bad else "supported up to solver tolerance"
            txt = f"**RNN and QP backends keep every bound (§3.4.2, §3.4.3)** — {verdict} for {names}."
            if within_tol:
                txt += (" Within the loop's check tolerance of the profile (1e-4 in `default`: the loop accepts "
                        "a QP solver's output that far outside the box): " + "; ".join(within_tol) + ".")
            if bad:
                txt += (" Beyond any solver tolerance: " + "; ".join(bad) + ". For the RNN this means its state "
                        "after the sub-steps of one control period is not yet inside the box (its projection "
                        "acts on u, not on the applied ω, or it lags the command); for a QP backend, a bug.")
            out.append(txt)

    # 4. settling ≈ 0.5 s in fixed-points
    sc = "fixed-points"
    present = [(lab, cells[(sc, lab)]) for lab in labels if (sc, lab) in cells]
    if not present:
        out.append("**Settling ≈ 0.5 s in fixed-points (§3.4.3 (1))** — not run.")
    else:
        parts, oks = [], []
        for lab, m in present:
            seg = m["stats"].get("segment_settle_s", [])
            ok = bool(seg) and all(0.25 <= float(v) <= 1.0 for v in seg)
            oks.append(ok)
            parts.append(f"`{lab}` " + " / ".join(_g(v) for v in seg) + " s")
        verdict = "supported" if all(oks) else ("supported for " + ", ".join(f"`{lab}`" for (lab, _), ok in zip(present, oks) if ok)
                                                if any(oks) else "not supported")
        txt = (f"**Settling ≈ 0.5 s in fixed-points (§3.4.3 (1))** — {verdict} (5 mm band on the tangential "
               f"error, after t = 0 / after the switch at 5 s): " + "; ".join(parts) + ".")
        if not all(oks):
            txt += (" Where it does not hold: a backend that settles much faster or slower than the exact QP "
                    "(the outer-loop gain, 10 s⁻¹, sets ≈ 0.4–0.5 s for an exact solve); the RNN lags the "
                    "command by its slow network mode (NOTES.md), PJMI ignores the box and can be faster.")
        out.append(txt)

    # 5. circle errors converge within 1 s
    sc = "circle"
    present = [(lab, cells[(sc, lab)]) for lab in labels if (sc, lab) in cells]
    if not present:
        out.append("**Circle: position and orientation errors converge within 1 s (§3.4.3 (2))** — not run.")
    else:
        parts, oks = [], []
        for lab, m in present:
            r = _row(rows, sc, lab)
            st = float(r["settle_time_s"]) if r is not None else math.nan
            so = float(m["stats"].get("ori_settle_0.01rad_s", math.nan))
            s1 = float(m["stats"].get("pos_settle_1mm_s", math.nan))
            ok = st <= 1.0 and so <= 1.0
            oks.append(ok)
            rm = float(r["pos_rmse_m"]) if r is not None else math.nan
            parts.append(f"`{lab}` {st:.3g} s (1 mm: {s1:.3g} s; orientation {so:.3g} s; steady RMSE {rm:.2g} m)")
        verdict = "supported" if all(oks) else ("supported for " + ", ".join(f"`{lab}`" for (lab, _), ok in zip(present, oks) if ok)
                                                if any(oks) else "not supported")
        txt = ("**Circle: position and orientation errors converge within 1 s (§3.4.3 (2))** — "
               f"{verdict}: time to enter and stay within 5 mm: " + "; ".join(parts) + ".")
        if not all(oks):
            txt += " A nan means the error never stayed inside the band until the end of the run."
        out.append(txt)

    # 6. the estimates converge
    adaptive = [(s, lab, m) for (s, lab), m in sorted(cells.items())
                if abs(m["stats"]["estimates"].get("kp_hat", {}).get("final", 0.0)
                       - m["stats"]["estimates"].get("kp_hat", {}).get("initial", 0.0)) > 0]
    if not adaptive:
        out.append("**The estimates K̂p, K̂d, â converge (§3.4.3)** — not run (no adaptive scenario in the matrix).")
    else:
        parts, oks = [], []
        for s, lab, m in adaptive:
            est = m["stats"]["estimates"]
            info = m["scenario_info"]
            kp, kd = est["kp_hat"], est["kd_hat"]
            a_rng = max(est[f"a_hat_{i}"]["tail_range"] for i in range(1, 5))
            ok = (kp["tail_range"] <= 0.01 * abs(kp["final"]) and kd["tail_range"] <= 0.01 * abs(kd["final"])
                  and a_rng <= 1e-3)
            oks.append(ok)
            r = _row(rows, s, lab)
            aerr = float(r["lengths_err_final_m"]) if r is not None else math.nan
            parts.append(f"`{lab}` on `{s}`: K̂p {kp['initial']:.4g} → {kp['final']:.4g} (true {info['stiffness']:g}, "
                         f"last-20 % range {kp['tail_range']:.2g}), K̂d {kd['initial']:.3g} → {kd['final']:.3g} "
                         f"(true {info['damping']:g}, range {kd['tail_range']:.2g}), â range {a_rng:.2g} m, "
                         f"‖â − a‖∞ = {aerr:.2g} m — {'converged' if ok else 'still moving'}")
        n_ok = sum(oks)
        verdict = "supported" if all(oks) else ("partly supported" if n_ok else "not supported")
        txt = (f"**The estimates K̂p, K̂d, â converge (§3.4.3)** — {verdict} ({n_ok} of {len(oks)} adaptive runs "
               "settle to constants). " + "; ".join(parts) + ".")
        txt += (" The chapter claims convergence to constants, not to the true values: â converges to *a* set of "
                "lengths that reproduces ẋ (‖Yâ − ẋ‖² → 0), which need not be the true one without persistent "
                "excitation; K̂p is slow (its gain Γ1 acts on a small penetration), which is why the force "
                "error needs several seconds (NOTES.md).")
        out.append(txt)

    # 0. §3.4.2 "both controllers converge"
    sc = "fixed-point-pjmi"
    rr, rp = _row(rows, sc, "rnn"), _row(rows, sc, "pjmi")
    if rr is not None and rp is not None:
        st_r, st_p = float(rr["settle_time_s"]), float(rp["settle_time_s"])
        ok = math.isfinite(st_r) and math.isfinite(st_p)
        txt = (f"**Both RNN and PJMI converge on `fixed-point-pjmi`, PJMI faster (§3.4.2)** — "
               f"{'supported' if ok else 'not supported'}: time to enter and stay within 5 mm: RNN {st_r:.3g} s, "
               f"PJMI {st_p:.3g} s ({'PJMI faster, as the chapter says' if st_p < st_r else 'PJMI not faster'}); "
               f"tangential RMSE after 2 s: RNN {float(rr['pos_rmse_m']):.2g} m, PJMI {float(rp['pos_rmse_m']):.2g} m.")
        neg = _row(rows, "fixed-point-pjmi-neg", "rnn")
        if neg is not None and (not ok or st_r > 1.0):
            txt += (f" The printed target P1 = [0.2, 0.6, 0.094] lies on the far side of the base from P0 "
                    f"(y ≈ −0.71, NOTES.md): the bounded methods need a long self-motion through the ±2 rad/s box "
                    f"to get there. With y = −0.6 (`fixed-point-pjmi-neg`, the likely intended target) the RNN "
                    f"settles in {float(neg['settle_time_s']):.3g} s.")
        out.insert(0, txt)
    return out


# --------------------------------------------------------------------------------------


def write_readme(folder: str | Path, wall_s: float | None = None, ran: int | None = None,
                 skipped: int | None = None, jobs: int | None = None,
                 failed: list[tuple[str, str]] | None = None) -> Path:
    """Generate ``folder/README.md`` from summary.csv, meta.json and the cells' cell.json."""
    from .metrics import read_summary

    d = Path(folder)
    rows = read_summary(d / "summary.csv").to_dict("records") if (d / "summary.csv").is_file() else []
    meta = fio.read_json(d / "meta.json") if (d / "meta.json").is_file() else {}
    cells = _load_cells(d)
    total_cell_s = sum(float(m.get("wall_s", 0.0)) for m in cells.values())
    lines = ["# forceqp bench results", "",
             "Generated by `forceqp bench` from the files in this folder (summary.csv, meta.json, "
             "`<scenario>/<solver>/cell.json`); do not edit by hand.", ""]
    lines += ["## How this was made", ""]
    lines.append(f"- Command: `{meta.get('command', 'forceqp bench')}` (started {meta.get('started', '?')}).")
    if wall_s is not None:
        extra = f", {ran} cells run, {skipped} reused from an earlier run" if ran is not None else ""
        lines.append(f"- Wall time of that invocation: {wall_s:.1f} s with --jobs {jobs}{extra}; "
                     f"the cells' own run times sum to {total_cell_s:.1f} s (simulation with the accuracy check "
                     "against `reference` on every step, trace and files).")
    lines.append("- Regenerate from scratch: `forceqp bench --jobs 2 --rerun` (default matrix, writes `results/`); "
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
              "All columns are in `summary.csv` (definitions in `forceqp.metrics`); a selection:", "",
              _table(rows, TABLE_COLUMNS) if rows else "(no finished cells)", ""]
    lines += ["Units: m, rad, N, µs. Control metrics over the steady state (after `settle_time` = 2 s from the "
              "start and from each target switch; nan when the run is shorter); constraint and timing metrics over "
              "every step; sol_err = ‖ω − ω*‖∞ against `reference` on the very problem each backend saw.", ""]
    figs = sorted((d / "figures").glob("*.png")) if (d / "figures").is_dir() else []
    if figs:
        lines += ["## Figures", ""]
        for f in figs:
            lines += [f"### {f.stem}", "", f"![{f.stem}](figures/{f.name})", ""]
    lines += ["## The chapter's claims", "",
              "Verdicts are computed from the numbers above (thresholds: '≈' within a factor 2; bounds to 1e-6; "
              "convergence = enter and stay within 5 mm / 0.01 rad; an estimate converged when its last-20 % range "
              "is under 1 % (K̂p, K̂d) or 1 mm (â)).", ""]
    for c in claims(rows, cells):
        lines += [f"- {c}", ""]
    sec = sorted((d / "sections").glob("*.md")) if (d / "sections").is_dir() else []
    for s in sec:
        lines += [s.read_text(encoding="utf-8").rstrip(), ""]
    path = d / "README.md"
    fio.atomic_write_text(path, "\n".join(lines).rstrip() + "\n")
    return path
