"""The documentation's generated parts (docs/_ext/forceqp_docs.py): the scenario reference holds
every key the parser reads with the parser's own defaults, the registry pages cover every
registry entry, and Unicode-math docstrings are kept as written. (CI builds the site itself
with ``sphinx-build -W``.)"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

from forceqp import adaptation, solvers
from forceqp.control.config import ControllerConfig
from forceqp.control.objectives import OBJECTIVES
from forceqp.robots.registry import ROBOTS
from forceqp.scenario.schema import FaultSpec, PlantSpec

EXT = Path(__file__).resolve().parents[2] / "docs" / "_ext" / "forceqp_docs.py"
_spec = importlib.util.spec_from_file_location("forceqp_docs", EXT)
docs = importlib.util.module_from_spec(_spec)
sys.modules.setdefault("forceqp_docs", docs)  # dataclasses look their module up
_spec.loader.exec_module(docs)


@pytest.fixture(scope="module")
def keys():
    return docs.scenario_keys()


def test_every_key_the_parser_reads_is_described(keys):
    assert set(keys) == set(docs.KEY_DOCS)
    # a sample across tables and branches, from README's "Scenario schema"
    for k in ("name", "dt", "robot.urdf", "robot.kinematic_error", "surface.point_estimate", "path.petals_k",
              "path.times", "force.amplitude", "controller.rls_p0", "controller.contact_recovery",
              "faults.stiffness_jump_factor", "plant.servo_kp", "plant.gravity"):
        assert k in keys, k


def test_defaults_are_the_parsers(keys):
    c, f, p = ControllerConfig(), FaultSpec(), PlantSpec()
    assert keys["controller.alpha"].defaults == [f"{c.alpha:g}"]
    assert keys["controller.adaptation"].defaults == [repr(c.adaptation)]
    assert keys["faults.contact_loss_distance"].defaults == [f"{f.contact_loss_distance:g}"]
    assert keys["plant.friction"].defaults == [f"{p.friction:g}"]
    assert keys["settle_time"].defaults == ["2"]
    assert keys["duration"].required == {True} and "> 0" in keys["duration"].checks
    assert "one of 'points', 'circle', 'rhodonea'" in keys["path.type"].checks


def test_a_key_without_a_description_stops_the_build(monkeypatch):
    monkeypatch.delitem(docs.KEY_DOCS, "controller.alpha")
    with pytest.raises(RuntimeError, match="controller.alpha have no unit and meaning"):
        docs._scenario_reference()


def test_registry_pages_cover_every_entry(tmp_path):
    docs.generate(tmp_path)
    names = {p.stem for p in (tmp_path / "backends").glob("*.md")}
    assert names == {n for n in solvers.names() if ":" not in n} | {"qpsolvers-name"}
    assert {p.stem for p in (tmp_path / "laws").glob("*.md")} == set(adaptation.LAWS)
    assert {p.stem for p in (tmp_path / "robots").glob("*.md")} == set(ROBOTS)
    assert {p.stem for p in (tmp_path / "plants").glob("*.md")} == {"kinematic", "mujoco"}
    osqp = (tmp_path / "backends" / "osqp.md").read_text(encoding="utf-8")
    assert "| `eps_abs` | `0.001` | `0.001` | `1e-09` |" in osqp
    assert {p.stem for p in (tmp_path / "objectives").glob("*.md")} == set(OBJECTIVES)
    api = "".join(p.read_text(encoding="utf-8") for p in (tmp_path / "api").glob("*.md"))
    assert ".. automodule:: forceqp.bench.diff\n" in api and ".. automodule:: forceqp.solvers.reference.step\n" in api


def test_bars_of_absolute_values_are_escaped_outside_literals():
    lines = ["the error |F − F_d| and ``|x|`` stay", "", "| a line block", "", "shown::", "",
             "    |x| in a literal block", "", "after |y|"]
    docs.escape_math_bars(None, "module", "m", None, None, lines)
    assert lines == ["the error \\|F − F_d\\| and ``|x|`` stay", "", "| a line block", "", "shown::", "",
                     "    |x| in a literal block", "", "after \\|y\\|"]


def test_a_docstring_that_is_not_rst_is_shown_as_written():
    raw = ["Plain text::", "", "    fine", "", "Then a display", "    θ_{k+1} = θ_k + dt ω_k", "broken"]
    lines = list(raw)
    docs.escape_math_bars(None, "module", "m2", None, None, lines)
    docs.render_as_written(None, "module", "m2", None, None, lines)
    assert lines[:2] == ["::", ""] and lines[2:-1] == [("    " + x) if x else "" for x in raw]
    good = ["Fine text with :class:`forceqp.Controller` and ‖Aω − b‖∞."]
    lines = list(good)
    docs.escape_math_bars(None, "module", "m3", None, None, lines)
    docs.render_as_written(None, "module", "m3", None, None, lines)
    assert lines == good
