"""Figures of a run or a bench folder (matplotlib, Agg backend, imported only here, lazily).

Per scenario and law (the facet: the adaptation law, and the objective when it is not the
chapter's), one PNG — ``figures/<scenario>.png`` for the scenario's own law,
``figures/<scenario>+<law>.png`` for the others — with the chapter's panels (Figs. 3.4, 3.5,
3.7, 3.9) and every backend of that facet overlaid, one colour per backend:

    (a) tangential position error ‖P_t(x − x_d)‖ (log)   (b) orientation error (log)
    (c) true contact force, with F_d (black dashed)      (d) joint angles, limits dashed
    (e) joint velocities, limits dashed                  (f) K̂p (solid) and K̂d (dashed, right axis)
    (g) â (true lengths dotted)                          (h) ‖Yâ − ẋ‖² (log)
    (i) ‖ω‖² (log), the objective of (3.10)

Any arm: panels (d), (e), (i) draw the trace's n joints (``theta_1..theta_n``) and (g) its
n_params learnable parameters (``a_hat_*``). On the chapter's ``iiwa-dh`` (g) shows â with the
true lengths dotted, as in the chapter; on a URDF arm, whose placement components differ by
orders of magnitude, it shows p̂ − p (0 dotted).

‖Yâ − ẋ‖² is recomputed from the trace with :mod:`forceqp.robots` (``derived.csv``, see
:func:`forceqp.bench.metrics.regressor_error`), not a finite difference.

A run that diverged is drawn up to its divergence and marked there; the axes are set by the
runs that did not diverge (the legend names what was clipped); legends stand outside the axes.

Plus ``figures/comparison.png`` for the matrix, grouped by backend with the laws as facets:
(a) the distribution of the per-step solve time of each backend over all its cells (log
scale), one box per law; (b) per law, accuracy against time: median sol_err = ‖ω − ω*‖∞
against median solve time per cell; (c) per law, sol_err over the simulated time on the
longest scenario.

Long series are drawn min/max-decimated to ≤ 2000 points per line (each bin keeps its smallest
and largest sample, so peaks and limit crossings stay visible); the data files keep every step.
"""

from __future__ import annotations

import io as _io
import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import pandas as pd

from . import io as fio
from . import runner
from .criteria import CRITERIA
from ..errors import ForceQPError
from .metrics import joint_columns, tangential_error

_FLOOR = 1e-16


def _mpl():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def find_cells(folder: str | Path) -> list[Path]:
    """Cell folders under ``folder``: itself if it holds a run (trace.csv + cell.json), else
    every ``<scenario>/<solver>/`` with both files."""
    d = Path(folder)
    if (d / "trace.csv").is_file() and (d / "cell.json").is_file():
        return [d]
    return sorted(p.parent for p in d.glob("*/*/cell.json") if (p.parent / "trace.csv").is_file())


def load_cell(cdir: Path, columns: Sequence[str] | None = None) -> dict[str, Any]:
    """A cell's trace (only ``columns`` of it if given), derived series and cell.json."""

    meta = fio.read_json(cdir / "cell.json")
    trace = pd.read_csv(cdir / "trace.csv", usecols=list(columns) if columns is not None else None)
    derived = pd.read_csv(cdir / "derived.csv") if (cdir / "derived.csv").is_file() else None
    return {"dir": cdir, "label": meta.get("label", cdir.name), "info": meta["scenario_info"],
            "meta": meta, "trace": trace, "derived": derived}


def _colors(labels: Sequence[str]) -> dict[str, Any]:
    plt = _mpl()
    cmap = plt.get_cmap("tab10")
    return {lab: cmap(i % 10) for i, lab in enumerate(labels)}


def _save(fig: Any, path: Path) -> None:
    buf = _io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    fio.atomic_write_bytes(path, buf.getvalue())


def _decimate(t: np.ndarray, y: np.ndarray, max_points: int = 2000) -> tuple[np.ndarray, np.ndarray]:
    """Min/max decimation for drawing: per bin keep the samples with the smallest and the
    largest value (so peaks survive); the identity for short series."""
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    n = y.size
    if n <= max_points:
        return t, y
    size = int(math.ceil(n / (max_points // 2)))
    nb = n // size
    head = y[: nb * size].reshape(nb, size)
    filled = np.where(np.isnan(head), 0.0, head)
    base = np.arange(nb) * size
    idx = np.concatenate([base + np.argmin(filled, axis=1), base + np.argmax(filled, axis=1),
                          np.arange(nb * size, n)])
    idx = np.unique(idx)
    return t[idx], y[idx]


def _line(ax: Any, t: Any, y: Any, log: bool = False, **kw: Any) -> None:
    tt, yy = _decimate(np.asarray(t, float), np.asarray(y, float))
    (ax.semilogy if log else ax.plot)(tt, yy, **kw)


def _pos(v: np.ndarray) -> np.ndarray:
    v = np.asarray(v, float)
    return np.where(np.isfinite(v), np.maximum(np.abs(v), _FLOOR), np.nan)


def facet(cell: dict[str, Any]) -> str:
    """The law (and objective, when not the chapter's) a cell ran: the facet it is drawn in."""
    meta, info = cell["meta"], cell["info"]
    law = meta.get("law") or info.get("adaptation", "chapter")
    objective = meta.get("objective") or info.get("objective", "velocity")
    return law if objective == "velocity" else f"{law}, {objective}"


def _finite_range(values: list[np.ndarray], log: bool) -> tuple[float, float] | None:
    """(lo, hi) of the finite (positive, on a log axis) samples, or None."""
    lo, hi = math.inf, -math.inf
    for v in values:
        v = np.asarray(v, float)
        v = v[np.isfinite(v) & ((v > 0) if log else True)]
        if v.size:
            lo, hi = min(lo, float(v.min())), max(hi, float(v.max()))
    return None if lo > hi else (lo, hi)


def _set_limits(a: Any, rng: tuple[float, float] | None, log: bool) -> None:
    if rng is None:
        return
    lo, hi = rng
    if log:
        a.set_ylim(lo / 3.0, hi * 3.0)
    else:
        pad = 0.05 * (hi - lo) if hi > lo else max(abs(hi), 1.0) * 0.05
        a.set_ylim(lo - pad, hi + pad)


def plot_scenario(cells: Sequence[dict[str, Any]], path: Path) -> Path:
    """The per-scenario figure (see module docstring) for cells of one scenario and one facet.

    A run that diverged is drawn up to its divergence, marked there (×, dotted line) and named
    "diverged at t s" in the legend; every panel's y-range is set by the runs that did not
    diverge, so a diverged run's values outside it are clipped (its legend entry says so).
    The legend stands outside the axes, on the right.
    """
    plt = _mpl()
    info = cells[0]["info"]
    labels = [c["label"] for c in cells]
    col = _colors(labels)
    fig, axs = plt.subplots(3, 3, figsize=(17, 12), sharex=True)
    ax = axs.ravel()

    th_min, th_max = np.asarray(info["theta_min"]), np.asarray(info["theta_max"])
    dth_min, dth_max = np.asarray(info["dtheta_min"]), np.asarray(info["dtheta_max"])
    ax_kd = ax[5].twinx()
    chapter_arm = info.get("robot", "iiwa-dh") == "iiwa-dh"
    p_true = np.asarray(info["lengths"], float)
    log_panels = {0, 1, 7, 8}
    kept: dict[int, list[np.ndarray]] = {i: [] for i in range(10)}  # 9: the K̂d axis
    handles, legend = [], []
    diverged_any = all(bool(c["meta"].get("diverged")) for c in cells)
    for c in cells:
        tr, dv, lab, cc = c["trace"], c["derived"], c["label"], col[c["label"]]
        diverged = bool(c["meta"].get("diverged"))
        t = tr["t"].to_numpy()
        e_t = dv["pos_err_t_m"].to_numpy() if dv is not None else tangential_error(tr, info["normal"])
        th_cols, dth_cols = joint_columns(tr, "theta_"), joint_columns(tr, "dtheta_")
        series: dict[int, list[np.ndarray]] = {
            0: [_pos(e_t)], 1: [_pos(tr["ori_err_rad"].to_numpy())], 2: [tr["force_true_n"].to_numpy()],
            3: [tr[ct].to_numpy() for ct in th_cols], 4: [tr[cd].to_numpy() for cd in dth_cols],
            5: [tr["kp_hat"].to_numpy()], 9: [tr["kd_hat"].to_numpy()],
        }
        a_hat = []
        for i, ca in enumerate(joint_columns(tr, "a_hat_")):
            v = tr[ca].to_numpy(float)
            a_hat.append(v - p_true[i] if not chapter_arm and i < p_true.size else v)
        series[6] = a_hat
        if dv is not None:
            series[7] = [_pos(dv["ya_err2"].to_numpy())]
            series[8] = [_pos(dv["omega_sq"].to_numpy())]
        else:
            w = tr[dth_cols].to_numpy()
            series[8] = [_pos(np.einsum("ij,ij->i", w, w))]
        for i, ys in series.items():
            target = ax_kd if i == 9 else ax[i]
            for y in ys:
                _line(target, t, y, i in log_panels, color=cc, lw=0.7 if i in (3, 4) else 1,
                      ls="--" if i == 9 else "-")
            if not diverged or diverged_any:
                kept[i].extend(ys)
        if diverged and t.size:
            for a in ax:
                a.axvline(t[-1], color=cc, ls=":", lw=1)
            ax[2].plot([t[-1]], [np.clip(tr["force_true_n"].to_numpy()[-1], -1e300, 1e300)], "x",
                       color=cc, ms=9, mew=2)
            name = f"{lab} (diverged at {t[-1]:.3g} s; clipped)"
        else:
            name = lab
        handles.append(plt.Line2D([], [], color=cc, lw=2, marker="x" if diverged else None))
        legend.append(name)
    t0 = cells[0]["trace"]["t"].to_numpy()
    _line(ax[2], t0, cells[0]["trace"]["force_d_n"], color="k", ls="--", lw=1.2)
    kept[2].append(cells[0]["trace"]["force_d_n"].to_numpy())
    for lo, hi, a, i in ((th_min, th_max, ax[3], 3), (dth_min, dth_max, ax[4], 4)):
        for v in np.unique(np.concatenate([lo, hi])):
            if np.isfinite(v):
                a.axhline(v, color="k", ls="--", lw=1)
        kept[i].append(np.concatenate([lo, hi]))
    ax[5].axhline(info["stiffness"], color="k", ls=":", lw=1)
    ax_kd.axhline(info["damping"], color="gray", ls=":", lw=1)
    kept[5].append(np.array([info["stiffness"]]))
    kept[9].append(np.array([info["damping"]]))
    for v in (p_true if chapter_arm else [0.0]):
        ax[6].axhline(v, color="k", ls=":", lw=0.8)
    ax[0].axhline(CRITERIA.settle_band_m, color="gray", ls=":", lw=0.8)
    for i in range(9):
        _set_limits(ax[i], _finite_range(kept[i], i in log_panels), i in log_panels)
    _set_limits(ax_kd, _finite_range(kept[9], False), False)
    if chapter_arm:
        g_title = "(g) â = [D̂1, D̂3, D̂5, D̂7] (m), true dotted"
    else:
        g_title = f"(g) p̂ − p, {p_true.size} joint-placement components (m)"
    titles = ["(a) tangential position error ‖P_t(x − x_d)‖ (m)", "(b) orientation error (rad)",
              "(c) contact force F (N), F_d dashed", "(d) joint angles θ (rad), limits dashed",
              "(e) joint velocities ω (rad/s), limits dashed", "(f) K̂p (solid, N/m), K̂d (dashed, right, N·s/m)",
              g_title, "(h) ‖Yâ − ẋ‖² (m²/s²)", "(i) ‖ω‖² (rad²/s²)"]
    for a, title in zip(ax, titles):
        a.set_title(title, fontsize=10)
        a.grid(True, alpha=0.3)
    for a in axs[-1]:
        a.set_xlabel("t (s)")
    handles.append(plt.Line2D([], [], color="k", ls="--", lw=1.2))
    legend.append("F_d, limits")
    robot = info.get("robot", "iiwa-dh")
    fig.suptitle(f"{info['name']} ({robot}, {len(joint_columns(cells[0]['trace'], 'theta_'))} joints, "
                 f"law {facet(cells[0])}): {info.get('description', '')}", fontsize=11)
    fig.tight_layout(rect=(0, 0, 0.80, 0.97))
    fig.legend(handles, legend, loc="center left", bbox_to_anchor=(0.805, 0.5), fontsize=9,
               frameon=False)
    _save(fig, path)
    plt.close(fig)
    return path


def plot_comparison(cells: Sequence[dict[str, Any]], path: Path) -> Path:
    """The matrix comparison figure (see module docstring), grouped by backend with the laws
    (and objectives) as facets: (a) per backend one box per facet; (b) one accuracy-against-
    time panel per facet; (c) the accuracy over time on the longest scenario, one panel per
    facet. Legends stand outside the axes."""
    plt = _mpl()
    backends = sorted(dict.fromkeys(c["meta"].get("solver", c["label"]) for c in cells))
    facets = list(dict.fromkeys(facet(c) for c in cells))
    bcol = _colors(backends)
    fcol = {f: plt.get_cmap("Set2")(i % 8) for i, f in enumerate(facets)}
    nf = len(facets)
    fig = plt.figure(figsize=(max(14, 5 * nf + 4), 13))
    grid = fig.add_gridspec(3, nf)
    ax_a = fig.add_subplot(grid[0, :])
    width = 0.8 / nf
    for j, f in enumerate(facets):
        data, pos = [], []
        for i, be in enumerate(backends):
            v = [c["trace"]["solve_us"].to_numpy() for c in cells
                 if c["meta"].get("solver", c["label"]) == be and facet(c) == f]
            if not v:
                continue
            v = np.concatenate(v)
            v = v[np.isfinite(v) & (v > 0)]
            data.append(v if v.size else np.array([np.nan]))
            pos.append(i + (j - (nf - 1) / 2) * width)
        if data:
            bp = ax_a.boxplot(data, positions=pos, widths=width * 0.9, whis=(1, 99), showfliers=False,
                              patch_artist=True, manage_ticks=False)
            for patch in bp["boxes"]:
                patch.set_facecolor(fcol[f])
        ax_a.plot([], [], "s", color=fcol[f], ms=10, label=f"law {f}")
    ax_a.set_xticks(range(len(backends)), backends)
    ax_a.set_yscale("log")
    ax_a.set_ylabel("solve time per step (µs)")
    ax_a.set_title("(a) solve time per backend and law, all scenarios (box: quartiles, whiskers: p1–p99)",
                   fontsize=10)
    ax_a.legend(fontsize=9, loc="center left", bbox_to_anchor=(1.01, 0.5), frameon=False)
    ax_a.grid(True, alpha=0.3, which="both")
    markers = "osD^v<>ph*P"
    scen = list(dict.fromkeys(c["info"]["name"] for c in cells))
    longest = max(cells, key=lambda c: len(c["trace"]))["info"]["name"]
    from matplotlib.ticker import NullFormatter

    for j, f in enumerate(facets):
        ax_b = fig.add_subplot(grid[1, j])
        ax_c = fig.add_subplot(grid[2, j])
        for c in cells:
            dv = c["derived"]
            if facet(c) != f or dv is None:
                continue
            be = c["meta"].get("solver", c["label"])
            se = dv["sol_err"].to_numpy()
            se = se[np.isfinite(se)]
            st = c["trace"]["solve_us"].to_numpy()
            if se.size:
                ax_b.scatter(max(np.median(st), 1e-3), max(np.median(se), _FLOOR), color=bcol[be],
                             marker=markers[scen.index(c["info"]["name"]) % len(markers)], s=36)
            if c["info"]["name"] == longest:
                _line(ax_c, dv["t"], _pos(dv["sol_err"].to_numpy()), True, color=bcol[be], lw=0.8)
        ax_b.set_xscale("log")
        ax_b.set_yscale("log")
        ax_b.xaxis.set_minor_formatter(NullFormatter())
        ax_b.set_xlabel("median solve time (µs)")
        ax_b.set_title(f"(b) accuracy against solve time, law {f}", fontsize=10)
        ax_c.set_xlabel("t (s)")
        ax_c.set_title(f"(c) ‖ω − ω*‖∞ over time on {longest}, law {f}", fontsize=10)
        if j == 0:
            ax_b.set_ylabel("median ‖ω − ω*‖∞ (rad/s)")
            ax_c.set_ylabel("‖ω − ω*‖∞ (rad/s)")
        for a in (ax_b, ax_c):
            a.grid(True, alpha=0.3, which="both")
    handles = [plt.Line2D([], [], color=bcol[be], lw=3) for be in backends]
    handles += [plt.Line2D([], [], color="gray", marker=markers[i % len(markers)], ls="")
                for i in range(len(scen))]
    fig.tight_layout(rect=(0, 0, 0.86, 1))
    fig.legend(handles, backends + scen, loc="center left", bbox_to_anchor=(0.865, 0.33), fontsize=9,
               frameon=False, title="backend · scenario (b)")
    _save(fig, path)
    plt.close(fig)
    return path


#: The trace columns the comparison figure reads (the rest is not loaded for it).
COMPARISON_COLUMNS = ("t", "solve_us")


def _plot_one_scenario(dirs: Sequence[str], path: str) -> str:
    cells = [load_cell(Path(d)) for d in dirs]
    return str(plot_scenario(cells, Path(path)))


def _plot_comparison(dirs: Sequence[str], path: str) -> str:
    cells = [load_cell(Path(d), COMPARISON_COLUMNS) for d in dirs]
    return str(plot_comparison(cells, Path(path)))


def plot_dir(folder: str | Path, jobs: int = 1) -> list[Path]:
    """(Re)draw every figure of a run or bench folder from its saved files; return the PNGs.

    Raises :class:`ForceQPError` when the folder holds no run.
    """
    d = Path(folder)
    if not d.is_dir():
        raise ForceQPError(f"'{folder}' is not a folder")
    cdirs = find_cells(d)
    if not cdirs:
        raise ForceQPError(f"no runs found in '{folder}' (expected trace.csv and cell.json, "
                           "or <scenario>/<solver>/ folders holding them)")
    fig_dir = fio.ensure_dir(d / "figures")
    groups: dict[tuple[str, str], list[Path]] = {}
    own: dict[str, str] = {}  # scenario -> the facet of its own law (cells without a law override)
    for c in cdirs:
        meta = fio.read_json(c / "cell.json")
        name, f = meta["scenario_info"]["name"], facet({"meta": meta, "info": meta["scenario_info"]})
        groups.setdefault((name, f), []).append(c)
        if meta.get("law") is None:
            own.setdefault(name, f)

    def file_name(name: str, f: str) -> str:
        # the scenario's own law keeps <scenario>.png; other facets get <scenario>+<facet>.png
        if f == own.get(name):
            return f"{name}.png"
        return f"{name}+{runner.safe_name(f.replace(', ', '+'))}.png"

    tasks = [(_plot_one_scenario, [str(p) for p in dirs], str(fig_dir / file_name(name, f)))
             for (name, f), dirs in groups.items()]
    # the comparison first: it reads every cell, so it is the longest task
    tasks.insert(0, (_plot_comparison, [str(c) for c in cdirs], str(fig_dir / "comparison.png")))
    if jobs > 1:
        import concurrent.futures as cf
        import multiprocessing as mp

        with cf.ProcessPoolExecutor(max_workers=min(jobs, len(tasks)), mp_context=mp.get_context("spawn")) as pool:
            futs = [pool.submit(fn, dirs, path) for fn, dirs, path in tasks]
            done = [Path(f.result()) for f in futs]
    else:
        done = [Path(fn(dirs, path)) for fn, dirs, path in tasks]
    return done[1:] + done[:1]  # per-scenario figures, then the comparison
