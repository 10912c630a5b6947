"""Figures of a run or a bench folder (matplotlib, Agg backend, imported only here, lazily).

Per scenario, one PNG ``figures/<scenario>.png`` with the chapter's panels (Figs. 3.4, 3.5,
3.7, 3.9) and every backend overlaid, one colour per backend:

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

Plus ``figures/comparison.png`` for the matrix: (a) the distribution of the per-step solve
time of each backend over all its cells (log scale), (b) accuracy against time: median
sol_err = ‖ω − ω*‖∞ against median solve time per cell, and (c) sol_err over the simulated
time on the longest scenario.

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


def plot_scenario(cells: Sequence[dict[str, Any]], path: Path) -> Path:
    """The per-scenario figure (see module docstring) for cells of one scenario."""
    plt = _mpl()
    info = cells[0]["info"]
    labels = [c["label"] for c in cells]
    col = _colors(labels)
    fig, axs = plt.subplots(3, 3, figsize=(16, 12), sharex=True)
    ax = axs.ravel()

    th_min, th_max = np.asarray(info["theta_min"]), np.asarray(info["theta_max"])
    dth_min, dth_max = np.asarray(info["dtheta_min"]), np.asarray(info["dtheta_max"])
    ax_kd = ax[5].twinx()
    chapter_arm = info.get("robot", "iiwa-dh") == "iiwa-dh"
    p_true = np.asarray(info["lengths"], float)
    for c in cells:
        tr, dv, lab, cc = c["trace"], c["derived"], c["label"], col[c["label"]]
        t = tr["t"].to_numpy()
        e_t = dv["pos_err_t_m"].to_numpy() if dv is not None else tangential_error(tr, info["normal"])
        _line(ax[0], t, _pos(e_t), True, color=cc, lw=1, label=lab)
        _line(ax[1], t, _pos(tr["ori_err_rad"].to_numpy()), True, color=cc, lw=1, label=lab)
        _line(ax[2], t, tr["force_true_n"], color=cc, lw=1, label=lab)
        th_cols, dth_cols = joint_columns(tr, "theta_"), joint_columns(tr, "dtheta_")
        for i, (ct, cd) in enumerate(zip(th_cols, dth_cols)):
            _line(ax[3], t, tr[ct], color=cc, lw=0.7, label=lab if i == 0 else None)
            _line(ax[4], t, tr[cd], color=cc, lw=0.7, label=lab if i == 0 else None)
        _line(ax[5], t, tr["kp_hat"], color=cc, lw=1, label=lab)
        _line(ax_kd, t, tr["kd_hat"], color=cc, lw=1, ls="--")
        for i, ca in enumerate(joint_columns(tr, "a_hat_")):
            v = tr[ca].to_numpy(float)
            if not chapter_arm and i < p_true.size:
                v = v - p_true[i]
            _line(ax[6], t, v, color=cc, lw=1, label=lab if i == 0 else None)
        if dv is not None:
            _line(ax[7], t, _pos(dv["ya_err2"].to_numpy()), True, color=cc, lw=1, label=lab)
            _line(ax[8], t, _pos(dv["omega_sq"].to_numpy()), True, color=cc, lw=1, label=lab)
        else:
            w = tr[dth_cols].to_numpy()
            _line(ax[8], t, _pos(np.einsum("ij,ij->i", w, w)), True, color=cc, lw=1, label=lab)
    t0 = cells[0]["trace"]["t"].to_numpy()
    _line(ax[2], t0, cells[0]["trace"]["force_d_n"], color="k", ls="--", lw=1.2, label="F_d")
    for lo, hi, a in ((th_min, th_max, ax[3]), (dth_min, dth_max, ax[4])):
        for v in np.unique(np.concatenate([lo, hi])):
            a.axhline(v, color="k", ls="--", lw=1)
    ax[5].axhline(info["stiffness"], color="k", ls=":", lw=1)
    ax_kd.axhline(info["damping"], color="gray", ls=":", lw=1)
    for v in (p_true if chapter_arm else [0.0]):
        ax[6].axhline(v, color="k", ls=":", lw=0.8)
    if chapter_arm:
        g_title = "(g) â = [D̂1, D̂3, D̂5, D̂7] (m), true dotted"
    else:
        g_title = f"(g) p̂ − p, {p_true.size} joint-placement components (m)"
    ax[0].axhline(CRITERIA.settle_band_m, color="gray", ls=":", lw=0.8)
    titles = ["(a) tangential position error ‖P_t(x − x_d)‖ (m)", "(b) orientation error (rad)",
              "(c) contact force F (N), F_d dashed", "(d) joint angles θ (rad), limits dashed",
              "(e) joint velocities ω (rad/s), limits dashed", "(f) K̂p (solid, N/m), K̂d (dashed, right, N·s/m)",
              g_title, "(h) ‖Yâ − ẋ‖² (m²/s²)", "(i) ‖ω‖² (rad²/s²)"]
    for a, title in zip(ax, titles):
        a.set_title(title, fontsize=10)
        a.grid(True, alpha=0.3)
    for a in axs[-1]:
        a.set_xlabel("t (s)")
    ax[0].legend(fontsize=8, loc="best")
    robot = info.get("robot", "iiwa-dh")
    fig.suptitle(f"{info['name']} ({robot}, {len(joint_columns(cells[0]['trace'], 'theta_'))} joints): "
                 f"{info.get('description', '')}", fontsize=11)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)
    return path


def plot_comparison(cells: Sequence[dict[str, Any]], path: Path) -> Path:
    """The matrix comparison figure (see module docstring)."""
    plt = _mpl()
    labels = list(dict.fromkeys(c["label"] for c in cells))
    col = _colors(labels)
    fig, axs = plt.subplots(1, 3, figsize=(18, 5.5))
    data = []
    for lab in labels:
        v = np.concatenate([c["trace"]["solve_us"].to_numpy() for c in cells if c["label"] == lab])
        v = v[np.isfinite(v) & (v > 0)]
        data.append(v if v.size else np.array([np.nan]))
    bp = axs[0].boxplot(data, whis=(1, 99), showfliers=False, patch_artist=True)
    for patch, lab in zip(bp["boxes"], labels):
        patch.set_facecolor(col[lab])
        patch.set_alpha(0.6)
    axs[0].set_xticks(range(1, len(labels) + 1), labels, rotation=30)
    axs[0].set_yscale("log")
    axs[0].set_ylabel("solve time per step (µs)")
    axs[0].set_title("(a) solve time per backend, all scenarios (box: quartiles, whiskers: p1–p99)", fontsize=10)
    markers = "osD^v<>ph*"
    scen = list(dict.fromkeys(c["info"]["name"] for c in cells))
    for c in cells:
        dv = c["derived"]
        if dv is None:
            continue
        se = dv["sol_err"].to_numpy()
        se = se[np.isfinite(se)]
        st = c["trace"]["solve_us"].to_numpy()
        if not se.size:
            continue
        axs[1].scatter(max(np.median(st), 1e-3), max(np.median(se), _FLOOR), color=col[c["label"]],
                       marker=markers[scen.index(c["info"]["name"]) % len(markers)], s=40)
    for lab in labels:
        axs[1].scatter([], [], color=col[lab], label=lab)
    for i, s in enumerate(scen):
        axs[1].scatter([], [], color="gray", marker=markers[i % len(markers)], label=s)
    from matplotlib.ticker import NullFormatter

    axs[1].set_xscale("log")
    axs[1].set_yscale("log")
    axs[1].xaxis.set_minor_formatter(NullFormatter())
    axs[1].set_xlabel("median solve time (µs)")
    axs[1].set_ylabel("median ‖ω − ω*‖∞ (rad/s)")
    axs[1].set_title("(b) accuracy against solve time, one point per cell", fontsize=10)
    axs[1].legend(fontsize=7, ncol=2)
    longest = max(cells, key=lambda c: len(c["trace"]))["info"]["name"]
    for c in cells:
        if c["info"]["name"] != longest or c["derived"] is None:
            continue
        _line(axs[2], c["derived"]["t"], _pos(c["derived"]["sol_err"].to_numpy()), True, color=col[c["label"]],
              lw=0.8, label=c["label"])
    axs[2].set_xlabel("t (s)")
    axs[2].set_ylabel("‖ω − ω*‖∞ (rad/s)")
    axs[2].set_title(f"(c) accuracy against the reference over time, {longest}", fontsize=10)
    axs[2].legend(fontsize=8)
    for a in axs:
        a.grid(True, alpha=0.3, which="both")
    fig.tight_layout()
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
    groups: dict[str, list[Path]] = {}
    for c in cdirs:
        name = fio.read_json(c / "cell.json")["scenario_info"]["name"]
        groups.setdefault(name, []).append(c)
    tasks = [(_plot_one_scenario, [str(p) for p in dirs], str(fig_dir / f"{name}.png"))
             for name, dirs in groups.items()]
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
