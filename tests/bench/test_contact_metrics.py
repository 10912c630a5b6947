"""normal_err_rmse_deg and the curved tangential error (issue 21) on synthetic traces against
numpy oracles (arccos of the dot product, the radial direction of a sphere)."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from forceqp.bench import metrics
from forceqp.scenario import load_scenario


def _trace(x, n_hat, state, x_d=None):
    steps = len(x)
    x_d = x if x_d is None else x_d
    cols = {"t": np.arange(steps) * 1e-3, "x": x[:, 0], "y": x[:, 1], "z": x[:, 2],
            "x_d": x_d[:, 0], "y_d": x_d[:, 1], "z_d": x_d[:, 2],
            "n_hat_x": n_hat[:, 0], "n_hat_y": n_hat[:, 1], "n_hat_z": n_hat[:, 2],
            "contact_state": np.asarray(state)}
    return pd.DataFrame(cols)


def test_normal_error_against_arccos_on_a_sphere():
    sc = load_scenario("sphere-polish")
    info = metrics.scenario_info(sc)
    c = np.asarray(sc.surface.point)
    rng = np.random.default_rng(3)
    dirs = rng.normal(size=(50, 3)) + [0, 0, 4.0]
    dirs /= np.linalg.norm(dirs, axis=1)[:, None]
    x = c + 0.246 * dirs  # 4 mm inside
    tilt = rng.normal(scale=0.02, size=(50, 3))
    n_hat = dirs + tilt
    n_hat /= np.linalg.norm(n_hat, axis=1)[:, None]
    state = np.r_[np.zeros(10, int), np.full(30, 1), np.full(10, 3)]
    tr = _trace(x, n_hat, state)
    geo = metrics.surface_geometry(info)
    oracle = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", n_hat, dirs), -1, 1)))
    np.testing.assert_allclose(metrics.normal_error_deg(tr, geo), oracle, atol=1e-6)
    assert metrics._normal_rmse(tr, geo) == pytest.approx(math.sqrt(np.mean(oracle[10:] ** 2)), rel=1e-9)
    # no contact steps: NaN; no columns: NaN
    assert math.isnan(metrics._normal_rmse(_trace(x, n_hat, np.zeros(50, int)), geo))
    assert math.isnan(metrics._normal_rmse(tr.drop(columns=["n_hat_x"]), geo))


def test_tangential_error_on_a_sphere_uses_the_local_normal():
    sc = load_scenario("sphere-polish")
    geo = metrics.surface_geometry(metrics.scenario_info(sc))
    c = np.asarray(sc.surface.point)
    d = np.array([[0.0, 0.3, 1.0], [0.3, 0.0, 1.0]])
    d /= np.linalg.norm(d, axis=1)[:, None]
    x_d = c + 0.25 * d
    x = c + 0.246 * d  # straight below x_d: no tangential error, 4 mm of normal error
    tr = _trace(x, d, [1, 1], x_d)
    e = metrics.tangential_error(tr, [0, 0, 1.0], metrics.true_normals(tr, geo))
    np.testing.assert_allclose(e, 0.0, atol=1e-15)
    assert np.all(metrics.tangential_error(tr, [0, 0, 1.0]) > 1e-3)  # the plane's formula would not


def test_the_column_follows_impact_peak():
    cols = metrics.SUMMARY_COLUMNS
    assert cols[cols.index("impact_peak_n") + 1] == "normal_err_rmse_deg"
    assert metrics.SUMMARY_DTYPES["normal_err_rmse_deg"] == "float64"
