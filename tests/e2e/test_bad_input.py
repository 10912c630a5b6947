"""Bad input never crashes (robustness issue): every schema error of the core issue, malformed
TOML, NaN/inf in every numeric field, bad overrides, unknown solver/profile and unwritable
output folders.

Library: one typed :mod:`forceqp.errors` exception whose message names the file, the key and
the problem. CLI (``forceqp run`` / ``forceqp sweep``): one line on stderr, exit status 2,
nothing written.
"""

from __future__ import annotations

import copy
import math
import subprocess
import sys
import tomllib
from importlib import resources
from pathlib import Path

import pytest

import forceqp
from forceqp import cli, solvers
from forceqp.bench import sweep
from forceqp.errors import (ForceQPError, OutputError, ScenarioError, SettingError,
                            UnknownSolverError)
from forceqp.scenario import load_scenario, scenario_from_dict


def shipped(name: str) -> dict:
    text = resources.files("forceqp.scenario.shipped").joinpath(f"{name}.toml").read_text("utf-8")
    return copy.deepcopy(tomllib.loads(text))


def circle() -> dict:
    return shipped("circle")


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    raise TypeError(v)


def dump_toml(d: dict) -> str:
    """A minimal TOML writer for scenario documents (top-level keys, one level of tables)."""
    lines = [f"{k} = {_value(v)}" for k, v in d.items() if not isinstance(v, dict)]
    for k, v in d.items():
        if isinstance(v, dict):
            lines.append(f"\n[{k}]")
            lines += [f"{kk} = {_value(vv)}" for kk, vv in v.items()]
    return "\n".join(lines) + "\n"


def write(tmp_path: Path, d: dict | str, name: str = "bad.toml") -> Path:
    p = tmp_path / name
    p.write_text(d if isinstance(d, str) else dump_toml(d), encoding="utf-8")
    return p


def test_dump_toml_round_trips():
    d = circle()
    assert tomllib.loads(dump_toml(d)) == d


def expect(tmp_path: Path, d: dict | str, key: str, *words: str) -> ScenarioError:
    """Loading the document from a file raises one ScenarioError naming file, key, problem."""
    p = write(tmp_path, d)
    with pytest.raises(ScenarioError) as ei:
        load_scenario(p)
    err = ei.value
    msg = str(err)
    assert "\n" not in msg
    assert err.source == str(p) and str(p) in msg
    assert err.key == key, msg
    if key:
        assert f"'{key}'" in msg
    for w in words:
        assert w in msg, msg
    return err


# --------------------------------------------------------------------------------------
# the schema errors of the core issue, one by one


def test_malformed_toml(tmp_path):
    expect(tmp_path, 'name = "x"\nduration = = 3\n', "", "malformed TOML")


def test_truncated_toml(tmp_path):
    text = dump_toml(circle())
    cut = text[: text.index("[surface]") + 12]  # mid-table, mid-line
    expect(tmp_path, cut, "", "malformed TOML")
    cut2 = text[: text.index("theta0 = [") + 16]  # an unclosed array
    expect(tmp_path, cut2, "", "malformed TOML")


def test_empty_file_misses_required_keys(tmp_path):
    expect(tmp_path, "", "name", "missing required key")


@pytest.mark.parametrize("table,key", [
    (None, "name"), (None, "duration"), (None, "dt"), (None, "task"),
    ("robot", "theta0"), ("robot", "theta_min"), ("robot", "theta_max"), ("robot", "dtheta_min"),
    ("robot", "dtheta_max"), ("robot", "lengths"),
    ("surface", "point"), ("surface", "normal"), ("surface", "stiffness"), ("surface", "damping"),
    ("path", "type"), ("path", "center"), ("path", "radius"), ("path", "omega"), ("path", "u"),
    ("path", "v"), ("force", "type"), ("force", "value"),
    (None, "robot"), (None, "surface"), (None, "path"), (None, "force"),
])
def test_missing_required_key(tmp_path, table, key):
    d = circle()
    (d if table is None else d[table]).pop(key)
    expect(tmp_path, d, key if table is None else f"{table}.{key}", "missing required key")


@pytest.mark.parametrize("table,key", [
    (None, "durration"), (None, "dt_s"), ("robot", "theta_0"), ("surface", "stifness"),
    ("path", "raduis"), ("force", "valeu"), ("controller", "gama_a"), ("faults", "noise"),
])
def test_unknown_key_is_an_error(tmp_path, table, key):
    d = circle()
    d.setdefault("faults", {})
    (d if table is None else d[table])[key] = 1.0
    err = expect(tmp_path, d, key if table is None else f"{table}.{key}", "unknown key")
    assert "valid keys" in str(err)


def test_unknown_table_is_an_error(tmp_path):
    d = circle()
    d["fault"] = {"force_bias": 1.0}  # misspelt [faults]
    expect(tmp_path, d, "fault", "unknown key")


@pytest.mark.parametrize("table,key,value,n", [
    ("robot", "theta0", [0.0] * 6, 7), ("robot", "theta_max", [2.0] * 8, 7),
    ("robot", "dtheta_min", [-2.0] * 3, 7), ("robot", "lengths", [0.3] * 3, 4),
    ("robot", "lengths_estimate", [0.3] * 5, 4), ("surface", "point", [0.0, 0.0], 3),
    ("surface", "normal", [0.0, 0.0, 1.0, 0.0], 3), ("path", "center", [-0.1, -0.6], 3),
    ("path", "u", [1.0], 3), ("controller", "gamma_w", [1.0, 2.0, 3.0], 2),
    ("controller", "gamma_a", [1.0, 2.0], 4), ("controller", "stiffness_range", [1.0], 2),
])
def test_wrong_vector_length(tmp_path, table, key, value, n):
    d = circle()
    d[table][key] = value
    expect(tmp_path, d, f"{table}.{key}", f"must have {n} entries, got {len(value)}")


def test_points_times_length_must_match(tmp_path):
    d = circle()
    d["path"] = {"type": "points", "points": [[-0.1, -0.6, 0.094], [0.0, -0.6, 0.094]], "times": [0.0]}
    expect(tmp_path, d, "path.times", "must have 2 entries")


@pytest.mark.parametrize("table,key,value,word", [
    (None, "name", 3, "must be a string"), (None, "duration", "10", "must be a number"),
    (None, "dt", True, "must be a number"), (None, "task", "torque", "must be one of"),
    ("robot", "theta0", "zeros", "must be a list"), ("robot", "lengths", [0.3, "a", 0.3, 0.3], "entry 1"),
    ("surface", "stiffness", [5000.0], "must be a number"), ("path", "type", "spiral", "must be one of"),
    ("force", "type", "ramp", "must be one of"), ("controller", "adapt", 1, "true or false"),
    ("controller", "eta", "guessed", "must be one of"), ("faults", "seed", 1.5, "must be an integer"),
    (None, "robot", 3, "must be a table"),
])
def test_wrong_type(tmp_path, table, key, value, word):
    d = circle()
    d.setdefault("faults", {})
    (d if table is None else d[table])[key] = value
    expect(tmp_path, d, key if table is None else f"{table}.{key}", word)


def _numeric_leaves(d: dict, prefix: str = ""):
    """(table, key, index or None) of every number in the document (vectors entry by entry)."""
    for k, v in d.items():
        if isinstance(v, dict):
            for t, kk, i in _numeric_leaves(v, f"{k}."):
                yield (k, kk, i)
        elif isinstance(v, bool):
            continue
        elif isinstance(v, (int, float)):
            yield (None, k, None)
        elif isinstance(v, list):
            for i, e in enumerate(v):
                if isinstance(e, (int, float)) and not isinstance(e, bool):
                    yield (None, k, i)


def _every_numeric_field(d: dict):
    d["faults"] = {"force_noise_std": 0.1, "force_bias": 0.5, "seed": 1, "dropout_start": 1.0,
                   "dropout_duration": 0.1, "contact_loss_time": 2.0, "contact_loss_distance": 0.05,
                   "stiffness_jump_time": 3.0, "stiffness_jump_factor": 4.0}
    d["controller"]["stiffness_range"] = [100.0, 1e6]
    d["controller"]["damping_range"] = [0.5, 1e4]
    d["controller"]["length_range"] = [0.05, 1.0]
    out = []
    for table, key, i in _numeric_leaves(d):
        if key == "seed":
            continue  # an integer key: TOML nan/inf are floats, a type error (tested above)
        out.append((table, key, i))
    return d, out


# circle (circle path, constant force) and rhodonea (rhodonea path, sine force), each with a
# full [faults] table and the optional controller ranges: every numeric key of the schema
# except the "points" path (tested separately).
_DOCS = [_every_numeric_field(circle()), _every_numeric_field(shipped("rhodonea"))]


def test_every_numeric_field_is_covered():
    keys = {(t, k) for _, fields in _DOCS for t, k, _ in fields}
    assert len(keys) == 45
    for k in [("faults", "force_noise_std"), ("controller", "length_range"), ("path", "petals_k"),
              ("force", "amplitude"), ("force", "value"), ("path", "radius"), (None, "settle_time")]:
        assert k in keys


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf], ids=["nan", "inf", "-inf"])
def test_non_finite_number_in_any_field(tmp_path, bad):
    """TOML's nan / inf / -inf literals in every numeric field of a full document."""
    for doc, table, key, i in [(doc, *f) for doc, fields in _DOCS for f in fields]:
        d = copy.deepcopy(doc)
        tgt = d if table is None else d[table]
        if i is None:
            tgt[key] = bad
        else:
            tgt[key][i] = bad
        name = key if table is None else f"{table}.{key}"
        err = expect(tmp_path, d, name)
        assert "finite" in str(err), str(err)
        if i is not None:
            assert f"entry {i}" in str(err)


def test_non_finite_in_a_points_path(tmp_path):
    d = circle()
    d["path"] = {"type": "points", "points": [[-0.1, -0.6, 0.094], [math.nan, -0.6, 0.094]],
                 "times": [0.0, 1.0]}
    expect(tmp_path, d, "path.points", "finite")


def test_non_finite_from_a_dict():
    d = circle()
    d["surface"]["damping"] = float("nan")
    with pytest.raises(ScenarioError, match=r"<dict>: key 'surface.damping': must be finite"):
        scenario_from_dict(d)


@pytest.mark.parametrize("value", [0.0, -0.001])
@pytest.mark.parametrize("key", ["dt", "duration"])
def test_dt_and_duration_must_be_positive(tmp_path, key, value):
    d = circle()
    d[key] = value
    expect(tmp_path, d, key, "must be > 0")


@pytest.mark.parametrize("value", [0.0, -1.0, math.nan, math.inf])
@pytest.mark.parametrize("key", ["dt", "duration"])
def test_overrides_must_be_positive_finite(key, value):
    sc = load_scenario("circle")
    with pytest.raises(ScenarioError, match=f"key '{key}'"):
        sc.with_overrides(**{key: value})
    with pytest.raises(ScenarioError, match=f"key '{key}'"):
        forceqp.simulate("circle", **{key: value})


@pytest.mark.parametrize("lo,hi", [("theta_min", "theta_max"), ("dtheta_min", "dtheta_max")])
def test_limit_min_above_max(tmp_path, lo, hi):
    d = circle()
    d["robot"][lo][3] = 1.0
    d["robot"][hi][3] = 0.5
    expect(tmp_path, d, f"robot.{lo}", "min > max at joint 4", hi)


@pytest.mark.parametrize("key", ["stiffness_range", "damping_range", "length_range"])
def test_estimate_range_min_above_max(tmp_path, key):
    d = circle()
    d["controller"][key] = [2.0, 1.0]
    expect(tmp_path, d, f"controller.{key}", "min 2.0 > max 1.0")


@pytest.mark.parametrize("j,value", [(0, 2.5), (5, -2.01)])
def test_theta0_outside_limits(tmp_path, j, value):
    d = circle()
    d["robot"]["theta0"][j] = value
    expect(tmp_path, d, "robot.theta0", f"joint {j + 1}", "outside its limits")


def test_normal_not_unit(tmp_path):
    d = circle()
    d["surface"]["normal"] = [0.0, 0.0, 1.0 + 1e-8]
    expect(tmp_path, d, "surface.normal", "unit vector")
    d["surface"]["normal"] = [0.0, 0.0, 1.0 + 1e-10]  # within 1e-9: accepted
    load_scenario(write(tmp_path, d, "ok.toml"))


def test_in_plane_axes(tmp_path):
    d = circle()
    d["path"]["u"] = [1.0, 1e-4, 0.0]  # norm off 1 by 5e-9
    expect(tmp_path, d, "path.u", "unit vector")
    d = circle()
    d["path"]["v"] = [0.0, -math.sqrt(0.5), math.sqrt(0.5)]
    expect(tmp_path, d, "path.v", "must lie in the surface plane")
    d = circle()
    d["path"]["v"] = [1.0, 0.0, 0.0]
    expect(tmp_path, d, "path.v", "orthogonal")


def test_path_centre_off_the_surface(tmp_path):
    d = circle()
    d["path"]["center"] = [-0.1, -0.6, 0.0945]
    expect(tmp_path, d, "path.center", "off the surface")
    d = circle()
    d["path"] = {"type": "points", "points": [[-0.1, -0.6, 0.094], [0.0, -0.6, 0.1]], "times": [0.0, 1.0]}
    expect(tmp_path, d, "path.points[1]", "off the surface")


def test_missing_or_unreadable_file(tmp_path):
    with pytest.raises(ScenarioError, match="no such scenario file"):
        load_scenario(tmp_path / "nope.toml")
    p = tmp_path / "latin1.toml"
    p.write_bytes(b'name = "\xe9"\n')
    with pytest.raises(ScenarioError, match="cannot read file"):
        load_scenario(p)


# --------------------------------------------------------------------------------------
# solvers, profiles, output folders (library)


def test_unknown_solver_lists_the_valid_ones():
    with pytest.raises(UnknownSolverError) as ei:
        solvers.make("gurobi-magic")
    assert "gurobi-magic" in str(ei.value) and "reference" in str(ei.value)
    with pytest.raises(UnknownSolverError):
        solvers.make("qpsolvers:nonexistent")
    with pytest.raises(UnknownSolverError):
        forceqp.simulate("circle", solver="nope", duration=0.01)


def test_unknown_profile_and_setting():
    with pytest.raises(SettingError, match="profile"):
        solvers.make("osqp", profile="ultra")
    with pytest.raises(SettingError, match="valid"):
        solvers.make("reference", no_such_setting=1)
    with pytest.raises(SettingError):
        solvers.make("osqp", max_iter="many")


def test_sweep_rejects_bad_arguments_and_writes_nothing(tmp_path):
    out = tmp_path / "out"
    bad = [
        dict(samples=0), dict(samples=2, solvers=["nope"]), dict(samples=2, profile="ultra"),
        dict(samples=2, solvers=[]), dict(samples=2, solvers=["reference", "reference"]),
        dict(samples=2, duration=0.0), dict(samples=2, duration=math.nan), dict(samples=2, jobs=0),
        dict(samples=2, seed=-1),
    ]
    for kw in bad:
        args = dict(scenario="circle", samples=1, solvers=["reference"], out=out)
        args.update(kw)
        with pytest.raises(ForceQPError):
            sweep.run_sweep(args.pop("scenario"), args.pop("samples"), args.pop("solvers"),
                            args.pop("out"), **args)
        assert not out.exists(), kw
    with pytest.raises(ScenarioError):
        sweep.run_sweep(write(tmp_path, "x = ["), 1, ["reference"], out)
    assert not out.exists()


def test_sweep_unwritable_output_folder(tmp_path):
    blocker = tmp_path / "file.txt"
    blocker.write_text("not a folder")
    with pytest.raises(OutputError, match="file.txt"):
        sweep.run_sweep("circle", 1, ["reference"], blocker / "out", duration=0.01)
    with pytest.raises(OutputError):
        sweep.run_sweep("circle", 1, ["reference"], blocker, duration=0.01)
    assert blocker.read_text() == "not a folder"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file.txt"]


# --------------------------------------------------------------------------------------
# CLI: one line on stderr, exit 2, nothing written


def cli_error(argv: list[str], capsys) -> str:
    code = cli.main(argv)
    cap = capsys.readouterr()
    assert code == 2, (argv, cap.err)
    lines = cap.err.strip().splitlines()
    assert len(lines) == 1, cap.err
    assert lines[0].startswith("forceqp")
    return lines[0]


def _bad_files(tmp_path: Path) -> dict[str, tuple[Path, str]]:
    out = {}
    d = circle(); d["dt"] = 0.0
    out["dt"] = (write(tmp_path, d, "dt.toml"), "'dt'")
    d = circle(); d["duration"] = -1.0
    out["duration"] = (write(tmp_path, d, "duration.toml"), "'duration'")
    d = circle(); d["surface"]["stiffness"] = math.inf
    out["inf"] = (write(tmp_path, d, "inf.toml"), "'surface.stiffness'")
    d = circle(); d["robot"]["theta0"][2] = math.nan
    out["nan"] = (write(tmp_path, d, "nan.toml"), "'robot.theta0'")
    d = circle(); d["robot"]["theta0"][2] = 2.5
    out["theta0"] = (write(tmp_path, d, "theta0.toml"), "outside its limits")
    d = circle(); d["robot"]["theta_min"][0] = 3.0
    out["minmax"] = (write(tmp_path, d, "minmax.toml"), "min > max")
    d = circle(); d["robot"]["lengths"] = [0.3]
    out["length"] = (write(tmp_path, d, "length.toml"), "'robot.lengths'")
    d = circle(); d["surface"]["dampign"] = 3.0
    out["unknown"] = (write(tmp_path, d, "unknown.toml"), "'surface.dampign'")
    out["malformed"] = (write(tmp_path, "name = \n", "malformed.toml"), "malformed TOML")
    return out


@pytest.mark.parametrize("command", ["run", "sweep"])
def test_cli_bad_scenario_files(tmp_path, capsys, command):
    files = _bad_files(tmp_path)
    before = sorted(p.name for p in tmp_path.iterdir())
    for name, (path, word) in files.items():
        out = tmp_path / f"out-{name}"
        if command == "run":
            argv = ["run", str(path), "--solver", "reference", "--no-figures", "--out", str(out)]
        else:
            argv = ["sweep", str(path), "--samples", "2", "--solvers", "reference", "--out", str(out),
                    "--quiet"]
        line = cli_error(argv, capsys)
        assert str(path) in line and word in line, line
        assert not out.exists(), name
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def test_cli_bad_options(tmp_path, capsys):
    out = tmp_path / "out"
    cases = [
        (["run", "circle", "--solver", "nope", "--out", str(out)], "nope"),
        (["run", "circle", "--solver", "reference", "--profile", "ultra", "--out", str(out)], "ultra"),
        (["run", "circle", "--solver", "reference", "--duration", "0", "--out", str(out)], "duration"),
        (["run", "circle", "--solver", "reference", "--dt", "-1", "--out", str(out)], "dt"),
        (["run", "nope-scenario", "--solver", "reference", "--out", str(out)], "unknown scenario"),
        (["sweep", "circle", "--samples", "2", "--solvers", "reference", "nope", "--out", str(out)], "nope"),
        (["sweep", "circle", "--samples", "2", "--solvers", "reference", "--profile", "ultra",
          "--out", str(out)], "ultra"),
        (["sweep", "circle", "--samples", "0", "--solvers", "reference", "--out", str(out)], "samples"),
        (["sweep", "circle", "--samples", "2", "--solvers", "reference", "--duration", "-1",
          "--out", str(out)], "duration"),
        (["sweep", "circle", "--samples", "x", "--solvers", "reference", "--out", str(out)], "samples"),
        (["sweep", "circle", "--samples", "2", "--solvers", "reference", "--jobs", "2",
          "--scheduler", "tcp://127.0.0.1:1", "--out", str(out)], "scheduler"),
    ]
    for argv, word in cases:
        line = cli_error(argv, capsys)
        assert word in line, line
        assert not out.exists(), argv


def test_cli_unwritable_output_folder(tmp_path, capsys):
    blocker = tmp_path / "file.txt"
    blocker.write_text("x")
    for argv in (["run", "circle", "--solver", "reference", "--duration", "0.01", "--no-figures",
                  "--out", str(blocker / "out")],
                 ["sweep", "circle", "--samples", "1", "--solvers", "reference", "--duration", "0.01",
                  "--out", str(blocker / "out")]):
        line = cli_error(argv, capsys)
        assert "file.txt" in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file.txt"]


def test_module_entry_point_exits_2(tmp_path):
    """``python -m forceqp`` as a user runs it: status 2, one stderr line, nothing on disk."""
    d = circle()
    d["dt"] = -0.001
    p = write(tmp_path, d)
    out = tmp_path / "out"
    for cmd in (["run", str(p), "--solver", "reference", "--out", str(out)],
                ["sweep", str(p), "--samples", "1", "--solvers", "reference", "--out", str(out)]):
        r = subprocess.run([sys.executable, "-m", "forceqp", *cmd], capture_output=True, text=True,
                           timeout=120)
        assert r.returncode == 2, r.stderr
        assert len(r.stderr.strip().splitlines()) == 1, r.stderr
        assert "'dt'" in r.stderr and str(p) in r.stderr
        assert r.stdout == ""
        assert not out.exists()
