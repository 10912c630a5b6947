"""The schema of issue 13: [controller] adaptation, forgetting_time, rls_p0,
estimate_surface_offset, contact_timeout, search_speed; [surface] point_estimate (the
controller's belief; a path lies on it). Every bad value is one ScenarioError naming the key."""

from __future__ import annotations

import copy
import tomllib
from importlib import resources

import numpy as np
import pytest

from forceqp.errors import ScenarioError
from forceqp.loop import Controller
from forceqp.scenario import scenario_from_dict

#: The defaults issue 13 lists, written out here.
DEFAULTS = {"adaptation": "chapter", "forgetting_time": 0.5, "rls_p0": [1.0e9, 1.0e4],
            "estimate_surface_offset": False, "contact_timeout": 0.2, "search_speed": 0.05}


def circle() -> dict:
    text = resources.files("forceqp.scenario.shipped").joinpath("circle.toml").read_text("utf-8")
    return copy.deepcopy(tomllib.loads(text))


def test_defaults():
    ct = scenario_from_dict(circle()).controller
    for k, v in DEFAULTS.items():
        np.testing.assert_array_equal(getattr(ct, k), v, err_msg=k)


def test_values_are_read():
    d = circle()
    d["controller"].update(adaptation="rls", forgetting_time=0.1, rls_p0=[1e6, 10.0],
                           estimate_surface_offset=True, contact_timeout=0.5, search_speed=0.1)
    ct = scenario_from_dict(d).controller
    assert (ct.adaptation, ct.forgetting_time, ct.estimate_surface_offset, ct.contact_timeout,
            ct.search_speed) == ("rls", 0.1, True, 0.5, 0.1)
    np.testing.assert_array_equal(ct.rls_p0, [1e6, 10.0])


@pytest.mark.parametrize("key, value, words", [
    ("adaptation", "lms", "must be one of 'chapter', 'normalized', 'rls'"),
    ("adaptation", 1, "must be a string"),
    ("forgetting_time", 0.0, "> 0"),
    ("forgetting_time", -1.0, "> 0"),
    ("rls_p0", [1e9], "2 entries"),
    ("rls_p0", [1e9, 0.0], "> 0"),
    ("rls_p0", [1e9, -5.0], "> 0"),
    ("estimate_surface_offset", 1, "true or false"),
    ("contact_timeout", 0.0, "> 0"),
    ("search_speed", -0.05, "> 0"),
    ("search_speed", "fast", "must be a number"),
])
def test_bad_controller_values(key, value, words):
    d = circle()
    d["controller"][key] = value
    with pytest.raises(ScenarioError) as ei:
        scenario_from_dict(d, source="x.toml")
    assert ei.value.key == f"controller.{key}" and ei.value.source == "x.toml"
    assert words in str(ei.value)


def test_point_estimate_is_the_believed_surface_and_the_path_lies_on_it():
    d = circle()
    d["surface"]["point"] = [0.0, 0.0, 0.074]            # the truth, 20 mm lower
    with pytest.raises(ScenarioError) as ei:              # the path (z = 0.094) is off it
        scenario_from_dict(d)
    assert ei.value.key == "path.center" and "off the surface" in str(ei.value)
    d["surface"]["point_estimate"] = [0.0, 0.0, 0.094]    # the belief: the path lies on it
    sc = scenario_from_dict(d)
    np.testing.assert_array_equal(sc.surface.point, [0.0, 0.0, 0.074])
    np.testing.assert_array_equal(sc.surface.believed_point, [0.0, 0.0, 0.094])
    # the controller plans on the belief, the plant uses the truth
    ctl = Controller.from_scenario(sc)
    assert ctl.reference.offset == pytest.approx(0.094)
    from forceqp.scenario.build import make_plant
    assert make_plant(sc).surface.offset == pytest.approx(0.074)
    for bad, words in (([0.0, 0.094], "3 entries"), ([0.0, 0.0, float("nan")], "finite")):
        d["surface"]["point_estimate"] = bad
        with pytest.raises(ScenarioError) as ei:
            scenario_from_dict(d)
        assert ei.value.key == "surface.point_estimate" and words in str(ei.value)


def test_default_belief_is_the_truth():
    sc = scenario_from_dict(circle())
    assert sc.surface.point_estimate is None
    np.testing.assert_array_equal(sc.surface.believed_point, sc.surface.point)


@pytest.mark.parametrize("law", ["chapter", "normalized", "rls"])
def test_offset_estimation_adds_the_third_entry(law):
    """Ŵ = [K̂p, K̂d, kδ] with prior kδ = 0, Γ₃ = Γ₁[0]·(0.05 m)², P₀₃ = p₀[0]·(0.05 m)², and
    |δ̂| = |kδ/K̂p| clipped to 0.1 m (controller module constants)."""
    d = circle()
    d["controller"].update(adaptation=law, estimate_surface_offset=True)
    ctl = Controller.from_scenario(scenario_from_dict(d))
    fl = ctl.force_law
    np.testing.assert_array_equal(fl.W, [4500.0, 15.0, 0.0])
    np.testing.assert_allclose(fl.gamma, [5000.0, 3000.0, 5000.0 * 0.0025])
    np.testing.assert_allclose(fl.p0, [1e9, 1e4, 1e9 * 0.0025])
    np.testing.assert_allclose([fl.lo[2], fl.hi[2]], [-1e5, 1e5])
    assert ctl.offset_hat == 0.0
    fl.W[2] = -4500.0 * 0.02
    assert ctl.offset_hat == pytest.approx(-0.02)
    fl.W[:] = [100.0, 15.0, 1e5]
    assert ctl.offset_hat == 0.1
    assert type(fl).name == law and ctl.param_law.a.shape == (ctl.robot.n_params,)
