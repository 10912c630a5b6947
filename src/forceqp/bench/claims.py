"""The chapter's claims (§3.4) as data, and their verdicts computed from a bench's numbers.

Each :class:`Claim` holds what the chapter says, where, how we measure it and its thresholds;
its ``judge`` turns the bench's evidence (summary rows and the cells' records,
:class:`Evidence`) into a :class:`Finding`: one verdict of :data:`VERDICTS` and our numbers.
:mod:`forceqp.bench.report` renders them; nothing here is fixed prose about a result.

Verdict rules (thresholds are each claim's ``threshold``):

* "≈ x" holds within the claim's [low, high] (a factor 2 around x);
* "keeps every bound": no joint angle or velocity beyond its limit by more than
  ``CRITERIA.bound_tol`` in any cell; a QP backend whose excess stays within the loop's check
  tolerance of its profile (``CHECK_TOL``) makes it only partly supported;
* a claim over several backends is "supported" when it holds for all, "partly supported"
  when for some, "not supported" when for none, and "not run" when the matrix lacks its cells.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

from .criteria import CRITERIA
from ..solvers.base import CHECK_TOL

SUPPORTED = "supported"
PARTLY = "partly supported"
NOT_SUPPORTED = "not supported"
NOT_RUN = "not run"
VERDICTS: tuple[str, ...] = (SUPPORTED, PARTLY, NOT_SUPPORTED, NOT_RUN)


@dataclass(frozen=True)
class Finding:
    """A claim's verdict (one of :data:`VERDICTS`) and the numbers it rests on."""

    verdict: str
    numbers: str

    def __post_init__(self) -> None:
        if self.verdict not in VERDICTS:
            raise ValueError(f"unknown verdict {self.verdict!r}")


@dataclass
class Evidence:
    """A bench's numbers: summary rows and (scenario, label) → the cell's record (cell.json)."""

    rows: Sequence[Mapping[str, Any]]
    cells: Mapping[tuple[str, str], Mapping[str, Any]]
    labels: list[str] = field(init=False)

    def __post_init__(self) -> None:
        self.labels = list(dict.fromkeys(lab for _, lab in self.cells))

    def row(self, scenario: str, label: str) -> Mapping[str, Any] | None:
        for r in self.rows:
            lab = r["solver"] if r["profile"] == "default" else f"{r['solver']}@{r['profile']}"
            if r["scenario"] == scenario and lab == label:
                return r
        return None

    def cell(self, scenario: str, label: str) -> Mapping[str, Any] | None:
        return self.cells.get((scenario, label))

    def present(self, scenario: str) -> list[tuple[str, Mapping[str, Any]]]:
        """(label, record) of every cell run on ``scenario``, in matrix order."""
        return [(lab, self.cells[(scenario, lab)]) for lab in self.labels if (scenario, lab) in self.cells]


@dataclass(frozen=True)
class Claim:
    """One claim of the chapter: what it says, where, how it is measured, its thresholds."""

    says: str
    where: str
    measured: str                       # how, with ``{name}`` for each threshold
    threshold: Mapping[str, float]
    judge: Callable[["Claim", Evidence], Finding]

    def how(self) -> str:
        """The measurement, thresholds filled in."""
        return self.measured.format(**self.threshold)

    def evaluate(self, evidence: Evidence) -> Finding:
        return self.judge(self, evidence)


def _f(v: Any) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def _g(v: Any, digits: int = 3) -> str:
    return f"{_f(v):.{digits}g}"


def _share(oks: Sequence[bool]) -> str:
    return SUPPORTED if all(oks) else (PARTLY if any(oks) else NOT_SUPPORTED)


# --------------------------------------------------------------------------------------
# the judges


def _both_converge(c: Claim, ev: Evidence) -> Finding:
    sc = "fixed-point-pjmi"
    rr, rp = ev.row(sc, "rnn"), ev.row(sc, "pjmi")
    if rr is None or rp is None:
        return Finding(NOT_RUN, f"needs `rnn` and `pjmi` on `{sc}`")
    st_r, st_p = _f(rr["settle_time_s"]), _f(rp["settle_time_s"])
    both = math.isfinite(st_r) and math.isfinite(st_p)
    faster = both and st_p < st_r
    verdict = SUPPORTED if faster else (PARTLY if both else NOT_SUPPORTED)
    text = (f"settle time RNN {_g(st_r)} s, PJMI {_g(st_p)} s (PJMI {'faster' if faster else 'not faster'}); "
            f"steady tangential RMSE RNN {_g(rr['pos_rmse_m'], 2)} m, PJMI {_g(rp['pos_rmse_m'], 2)} m")
    neg = ev.row("fixed-point-pjmi-neg", "rnn")
    if neg is not None:
        text += f"; RNN on `fixed-point-pjmi-neg`: {_g(neg['settle_time_s'])} s"
    return Finding(verdict, text)


def _pjmi_peak(c: Claim, ev: Evidence) -> Finding:
    sc = "fixed-point-pjmi"
    r, m = ev.row(sc, "pjmi"), ev.cell(sc, "pjmi")
    if r is None or m is None:
        return Finding(NOT_RUN, f"needs `pjmi` on `{sc}`")
    p = _f(r["peak_qdot_norm"])
    ok = c.threshold["low"] <= p <= c.threshold["high"]
    text = (f"peak {_g(p)} rad/s at t = {_f(m['stats'].get('peak_qdot_t')):.3f} s on `{sc}`, "
            f"{int(r['violation_steps'])} steps break a bound")
    neg = ev.row("fixed-point-pjmi-neg", "pjmi")
    if neg is not None:
        text += f"; {_g(neg['peak_qdot_norm'])} rad/s on `fixed-point-pjmi-neg`"
    return Finding(SUPPORTED if ok else NOT_SUPPORTED, text)


def _excursions(exc: Sequence[Mapping[str, Any]]) -> str:
    if not exc:
        return "no joint leaves its limits"
    return "; ".join(f"θ{e['joint']} beyond its {e['side']} bound by up to {_g(e['max_excess'])} rad "
                     f"during {_f(e['first_t']):.2f}–{_f(e['last_t']):.2f} s" for e in exc)


def _joint_over_bound(c: Claim, ev: Evidence) -> Finding:
    sc = "fixed-point-pjmi"
    m = ev.cell(sc, "pjmi")
    if m is None:
        return Finding(NOT_RUN, f"needs `pjmi` on `{sc}`")
    exc = m["stats"].get("angle_excursions", [])
    j, t0, t1 = int(c.threshold["joint"]), c.threshold["t_from"], c.threshold["t_to"]
    hit = [e for e in exc if e["joint"] == j and e["side"] == "upper" and e["first_t"] <= t1 and e["last_t"] >= t0]
    verdict = SUPPORTED if hit else (PARTLY if exc else NOT_SUPPORTED)
    return Finding(verdict, _excursions(exc))


def _bounds_kept(c: Claim, ev: Evidence) -> Finding:

    def bounded(m: Mapping[str, Any]) -> bool:
        return bool(m.get("is_qp_solver")) or str(m.get("solver", "")).startswith("rnn")

    labels = [lab for lab in ev.labels if any(bounded(m) for (s, l2), m in ev.cells.items() if l2 == lab)]
    if not labels:
        return Finding(NOT_RUN, "needs an RNN or QP backend")
    tol = c.threshold["tol"]
    beyond, within = [], []
    for (s, lab), m in sorted(ev.cells.items()):
        r = ev.row(s, lab)
        if lab not in labels or r is None:
            continue
        va, vv = _f(r["max_angle_violation_rad"]), _f(r["max_velocity_violation_rad_s"])
        if va <= tol and vv <= tol:
            continue
        item = (f"`{lab}` on `{s}`: angle {_g(va, 2)} rad, velocity {_g(vv, 2)} rad/s over "
                f"{int(r['violation_steps'])} steps")
        if m.get("is_qp_solver") and max(va, vv) <= CHECK_TOL.get(str(r["profile"]), -math.inf):
            within.append(item + f" (within the loop's check tolerance {CHECK_TOL[str(r['profile'])]:g})")
        else:
            beyond.append(item)
    names = ", ".join(f"`{lab}`" for lab in labels)
    if not beyond and not within:
        verb = "keeps" if len(labels) == 1 else "keep"
        return Finding(SUPPORTED, f"{names} {verb} every bound in every scenario run")
    return Finding(NOT_SUPPORTED if beyond else PARTLY, f"{names}; " + "; ".join(beyond + within))


def _settling(c: Claim, ev: Evidence) -> Finding:
    present = ev.present("fixed-points")
    if not present:
        return Finding(NOT_RUN, "needs `fixed-points`")
    lo, hi = c.threshold["low_s"], c.threshold["high_s"]
    parts, oks = [], []
    for lab, m in present:
        seg = [_f(v) for v in m["stats"].get("segment_settle_s", [])]
        oks.append(bool(seg) and all(lo <= v <= hi for v in seg))
        parts.append(f"`{lab}` " + " / ".join(_g(v) for v in seg) + " s")
    return Finding(_share(oks), "per segment: " + "; ".join(parts))


def _circle(c: Claim, ev: Evidence) -> Finding:
    present = ev.present("circle")
    if not present:
        return Finding(NOT_RUN, "needs `circle`")
    lim = c.threshold["within_s"]
    parts, oks = [], []
    for lab, m in present:
        r = ev.row("circle", lab)
        st = _f(r["settle_time_s"]) if r is not None else math.nan
        so = _f(m["stats"].get("ori_settle_0.01rad_s"))
        oks.append(st <= lim and so <= lim)
        parts.append(f"`{lab}` position {_g(st)} s (1 mm: {_g(m['stats'].get('pos_settle_1mm_s'))} s), "
                     f"orientation {_g(so)} s, steady RMSE {_g(r['pos_rmse_m'] if r else math.nan, 2)} m")
    return Finding(_share(oks), "; ".join(parts))


def _estimates(c: Claim, ev: Evidence) -> Finding:
    def moved(m: Mapping[str, Any]) -> bool:
        kp = m["stats"].get("estimates", {}).get("kp_hat", {})
        return abs(_f(kp.get("final", 0.0)) - _f(kp.get("initial", 0.0))) > 0

    adaptive = [(s, lab, m) for (s, lab), m in sorted(ev.cells.items()) if moved(m)]
    if not adaptive:
        return Finding(NOT_RUN, "needs a run whose K̂p adapts")
    th = c.threshold
    parts, oks = [], []
    for s, lab, m in adaptive:
        est, info = m["stats"]["estimates"], m["scenario_info"]
        kp, kd = est["kp_hat"], est["kd_hat"]
        a_rng = max((_f(v["tail_range"]) for k, v in est.items() if k.startswith("a_hat_")), default=math.nan)
        diverged = bool(m.get("diverged") or m["stats"].get("diverged"))
        ok = (not diverged  # a run that stopped early has no settled tail to judge
              and _f(kp["tail_range"]) <= th["k_rel"] * abs(_f(kp["final"]))
              and _f(kd["tail_range"]) <= th["k_rel"] * abs(_f(kd["final"])) and a_rng <= th["a_m"])
        oks.append(ok)
        r = ev.row(s, lab)
        parts.append(f"`{lab}` on `{s}`: K̂p {_g(kp['initial'], 4)} → {_g(kp['final'], 4)} (true "
                     f"{_g(info['stiffness'], 4)}, range {_g(kp['tail_range'], 2)}), K̂d {_g(kd['initial'])} → "
                     f"{_g(kd['final'])} (true {_g(info['damping'])}, range {_g(kd['tail_range'], 2)}), "
                     f"â range {_g(a_rng, 2)} m, ‖â − a‖∞ {_g(r['lengths_err_final_m'] if r else math.nan, 2)} m"
                     f" — {'converged' if ok else 'diverged' if diverged else 'still moving'}")
    return Finding(_share(oks), f"{sum(oks)} of {len(oks)} adaptive runs settle: " + "; ".join(parts))


#: The chapter's claims, in the order the report lists them.
CLAIMS: tuple[Claim, ...] = (
    Claim("Both RNN and PJMI converge on fixed-point-pjmi, PJMI faster", "§3.4.2",
          "settle_time_s (enter and stay within the {band_mm:g} mm band) finite for both; PJMI's smaller",
          {"band_mm": CRITERIA.settle_band_m * 1e3}, _both_converge),
    Claim("PJMI's peak joint speed ‖θ̇‖ is ≈ 20 rad/s", "§3.4.2, Fig. 3.4",
          "peak_qdot_norm of `pjmi` on `fixed-point-pjmi` within [{low:g}, {high:g}] rad/s",
          {"low": 10.0, "high": 40.0}, _pjmi_peak),
    Claim("θ6 exceeds its upper bound during 0.2–1 s with PJMI", "§3.4.2, Fig. 3.4",
          "θ{joint:g} beyond its upper limit by more than the bound tolerance at some time in "
          "[{t_from:g}, {t_to:g}] s (another joint only: partly)",
          {"joint": 6, "t_from": 0.2, "t_to": 1.0}, _joint_over_bound),
    Claim("The RNN and the QP backends keep every bound", "§3.4.2, §3.4.3",
          "max_angle_violation_rad and max_velocity_violation_rad_s ≤ {tol:g} in every cell of an RNN or "
          "QP backend", {"tol": CRITERIA.bound_tol}, _bounds_kept),
    Claim("Settling takes ≈ 0.5 s in fixed-points", "§3.4.3 (1)",
          "each segment's time to enter and stay within the {band_mm:g} mm band in [{low_s:g}, {high_s:g}] s",
          {"low_s": 0.25, "high_s": 1.0, "band_mm": CRITERIA.settle_band_m * 1e3}, _settling),
    Claim("On the circle, position and orientation errors converge within 1 s", "§3.4.3 (2)",
          "settle_time_s ≤ {within_s:g} s and the orientation error within 0.01 rad by {within_s:g} s",
          {"within_s": 1.0}, _circle),
    Claim("The estimates K̂p, K̂d, â converge", "§3.4.3",
          "range over the last 20 % of the run ≤ {k_rel:g} of the final value (K̂p, K̂d) and ≤ {a_m:g} m (â)",
          {"k_rel": 0.01, "a_m": 1e-3}, _estimates),
)


CHAPTER_ROBOT = "iiwa-dh"
CHAPTER_LAW = "chapter"
KINEMATIC = "kinematic"
#: The physics plant whose runs give the "under physics" verdicts.
PHYSICS = "mujoco"
#: A physics scenario counts as the chapter scenario of its name without this suffix
#: (``circle-mujoco`` → ``circle``).
PHYSICS_SUFFIX = "-mujoco"


def _info_of(m: Mapping[str, Any]) -> Mapping[str, Any]:
    return m.get("scenario_info", {}) or {}


def _select(rows: Sequence[Mapping[str, Any]], cells: Mapping[tuple[str, str], Mapping[str, Any]],
            plant: str) -> tuple[list[Mapping[str, Any]], dict[tuple[str, str], Mapping[str, Any]]]:
    """Rows and cells of the chapter's arm and law on ``plant`` (a field missing from an older
    record counts as the chapter's: it predates other arms, laws and plants)."""
    def ok(robot: Any, law: Any, pl: Any) -> bool:
        return str(robot) == CHAPTER_ROBOT and str(law) == CHAPTER_LAW and str(pl) == plant

    keep_rows = [r for r in rows if ok(r.get("robot", CHAPTER_ROBOT), r.get("adaptation", CHAPTER_LAW),
                                       r.get("plant", KINEMATIC))]
    keep_cells = {k: m for k, m in cells.items()
                  if ok(_info_of(m).get("robot", CHAPTER_ROBOT), _info_of(m).get("adaptation", CHAPTER_LAW),
                        _info_of(m).get("plant", KINEMATIC))}
    return keep_rows, keep_cells


def chapter_evidence(rows: Sequence[Mapping[str, Any]],
                     cells: Mapping[tuple[str, str], Mapping[str, Any]]) -> Evidence:
    """The evidence the chapter's claims are about: its arm (``robot`` = iiwa-dh), its law
    (``adaptation`` = chapter) and its idealised plant (``plant`` = kinematic). The robot
    scenarios, other laws and the physics plant beside them are not the chapter's claims."""
    return Evidence(*_select(rows, cells, KINEMATIC))


def physics_evidence(rows: Sequence[Mapping[str, Any]],
                     cells: Mapping[tuple[str, str], Mapping[str, Any]]) -> Evidence:
    """The same selection on the MuJoCo plant, each scenario renamed to its chapter scenario
    (:data:`PHYSICS_SUFFIX` dropped: ``circle-mujoco`` is judged as ``circle``), so every claim's
    judge runs unchanged on the physics runs."""
    def base(name: str) -> str:
        return name[: -len(PHYSICS_SUFFIX)] if name.endswith(PHYSICS_SUFFIX) else name

    keep_rows, keep_cells = _select(rows, cells, PHYSICS)
    return Evidence([dict(r, scenario=base(str(r["scenario"]))) for r in keep_rows],
                    {(base(s), lab): m for (s, lab), m in keep_cells.items()})


def evaluate(rows: Sequence[Mapping[str, Any]], cells: Mapping[tuple[str, str], Mapping[str, Any]],
             claims: Sequence[Claim] = CLAIMS) -> list[tuple[Claim, Finding]]:
    """Every claim with its finding on this evidence (the chapter's arm, law and plant only,
    :func:`chapter_evidence`)."""
    ev = chapter_evidence(rows, cells)
    return [(c, c.evaluate(ev)) for c in claims]


def evaluate_physics(rows: Sequence[Mapping[str, Any]], cells: Mapping[tuple[str, str], Mapping[str, Any]],
                     claims: Sequence[Claim] = CLAIMS) -> list[tuple[Claim, Finding]]:
    """Every claim recomputed on the MuJoCo runs of the chapter's arm and law
    (:func:`physics_evidence`); "not run" where no physics run has the claim's cells."""
    ev = physics_evidence(rows, cells)
    return [(c, c.evaluate(ev)) for c in claims]
