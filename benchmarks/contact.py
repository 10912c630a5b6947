"""The contact targets of issue 21, measured on closed-loop runs (one line per run).

    PYTHONPATH=src python benchmarks/contact.py [--solver reference] [--scenarios ...]
        [--set key=value ...] [--duration S]

Per run: the impact peak (max true force over the 0.5 s after the first positive true force,
and as a multiple of F_d), max_i |θ̇_i − ω_i| (``qdot_track_err``) from 0.3 s after the first
contact, the force RMSE |F_true − F_d| from 1 s after the first contact and after the
scenario's settle time, the tangential RMSE after settle (metrics' definition, the local
normal on a curved surface), and normal_err_rmse_deg (against the true normal at the traced tool
point); on the physics plant also the RMSE of the angle between n̂ and the plant's own contact
normal at the tool sphere (``normal_err_contact_deg``, the same contact steps).
"""

from __future__ import annotations

import argparse
import pathlib
import tomllib
from importlib import resources

import numpy as np

import forceqp
from forceqp.bench import metrics
from forceqp.scenario import load_scenario
from forceqp.scenario.parse import scenario_from_dict

DEFAULT = ("circle-mujoco-guarded", "panda-circle-mujoco-guarded", "sphere-polish",
           "cylinder-circle-mujoco")


def measure(trace, scenario, contact_normals=None) -> dict:
    info = metrics.scenario_info(scenario)
    row = metrics.summarize(trace, info, solver="-", profile="-")
    t = trace.t.to_numpy()
    f = trace.force_true_n.to_numpy()
    fd = trace.force_d_n.to_numpy()
    touch = np.nonzero(f > 0.0)[0]
    t_c = t[touch[0]] if touch.size else np.nan
    track = trace.qdot_track_err.to_numpy()
    after03 = t >= t_c + 0.3 - 1e-9
    after1 = t >= t_c + 1.0 - 1e-9
    extra = {}
    if contact_normals is not None:
        nh = trace[["n_hat_x", "n_hat_y", "n_hat_z"]].to_numpy()
        on = np.isin(trace.contact_state.to_numpy(), (1, 3))
        ang = np.degrees(np.arctan2(np.linalg.norm(np.cross(nh, contact_normals), axis=1),
                                    np.einsum("ij,ij->i", nh, contact_normals)))
        extra["normal_err_contact_deg"] = float(np.sqrt(np.mean(ang[on] ** 2)))
    return {
        "scenario": scenario.name, "first_contact_s": t_c,
        "impact_peak_n": row["impact_peak_n"], "impact_over_fd": row["impact_peak_n"] / fd[0],
        "track_err_after_0.3s": float(track[after03].max()) if after03.any() else np.nan,
        "force_rmse_after_1s": float(np.sqrt(np.mean((f - fd)[after1] ** 2))) if after1.any() else np.nan,
        "force_rmse_n": row["force_rmse_n"], "pos_rmse_m": row["pos_rmse_m"],
        "normal_err_rmse_deg": row["normal_err_rmse_deg"], **extra,
    }


def with_keys(name: str, overrides: list[str]):
    """The scenario with ``table.key=value`` overrides (value in TOML syntax)."""
    path = pathlib.Path(name)
    if not path.is_file():
        path = resources.files("forceqp.scenario.shipped").joinpath(f"{name}.toml")
    data = tomllib.loads(path.read_text(encoding="utf-8"))
    for item in overrides:
        key, value = item.split("=", 1)
        table, k = key.split(".", 1)
        data.setdefault(table, {})[k] = tomllib.loads(f"v = {value}")["v"]
    return scenario_from_dict(data, str(path))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", nargs="+", default=list(DEFAULT))
    ap.add_argument("--solver", default="reference")
    ap.add_argument("--duration", type=float, default=None)
    ap.add_argument("--set", nargs="*", default=[], dest="overrides")
    a = ap.parse_args()
    for name in a.scenarios:
        sc = with_keys(name, a.overrides) if a.overrides else load_scenario(name)
        sc = sc.with_overrides(duration=a.duration)
        sim = forceqp.Simulation(sc, a.solver)
        normals = None
        if sc.plant.type == "mujoco":
            normals = np.zeros((sc.steps, 3))

            def observe(k, problem, solution, omega, fb, plant=sim.plant, out=normals):
                out[k] = plant._n_loc  # the contact normal of the step just sensed

            trace = sim.run(observer=observe)
            normals = normals[: len(trace)]
        else:
            trace = sim.run()
        m = measure(trace, sc, normals)
        print(" ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in m.items()),
              flush=True)


if __name__ == "__main__":
    main()
