"""Issue 20 end to end: the chapter's problem is untouched (shipped scenarios' traces bit for
bit those of commit 042ee2e, before objectives and acceleration bounds existed), the CLI lists
the objectives and runs the --objectives axis, and a short kinetic run costs less kinetic
energy than the velocity objective on the same task."""

from __future__ import annotations

import hashlib

import numpy as np
import pandas as pd
import pytest

import forceqp
from forceqp.cli import main
from forceqp.scenario import load_scenario

#: sha256 (first 16 hex digits) of every trace column but the timings, 0.3 s, at commit 042ee2e
#: (the tree before issue 20's control side), computed on this machine's libraries
BEFORE = {
    ("circle", "reference"): "f7f43683dd884303",
    ("circle", "osqp"): "9b616393ef18abf9",
    ("circle", "rnn"): "944a0bc3b5ed5f1d",
    ("circle", "pjmi"): "cf0dbf0804d082e0",
    ("panda-circle", "reference"): "9ba34b6ca7f59583",
    ("panda-circle", "clarabel"): "ad49dc2b9180ef3f",
    ("ur5e-circle", "qpsolvers:daqp"): "2faca050dbf95da6",
    ("fixed-points", "rnn"): "468ebbe001a84880",
}


def _digest(tr: pd.DataFrame) -> str:
    # the columns of the trace at 042ee2e (period_us: timing, added later; n_hat_*: issue 21)
    cols = [c for c in tr.columns if c not in ("solve_us", "step_us", "period_us", "status")
            and not c.startswith("n_hat_")]
    h = hashlib.sha256(np.ascontiguousarray(tr[cols].to_numpy(float)).tobytes())
    h.update("".join(tr.status).encode())
    return h.hexdigest()[:16]


@pytest.mark.parametrize("scenario, solver", sorted(BEFORE))
def test_shipped_scenarios_unchanged_bit_for_bit(scenario, solver):
    tr = forceqp.simulate(load_scenario(scenario), solver=solver, duration=0.3)
    assert _digest(tr) == BEFORE[(scenario, solver)]


def test_cli_lists_the_objectives(capsys):
    assert main(["objectives"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert [line.split()[0] for line in out] == ["velocity", "kinetic", "repetitive", "manipulability",
                                                 "weighted"]
    assert all("P =" in line for line in out)


def test_cli_bench_objectives_axis(tmp_path, capsys):
    out = tmp_path / "res"
    rc = main(["bench", "--scenarios", "panda-circle-kinetic", "--solvers", "qpsolvers:daqp",
               "--objectives", "velocity", "kinetic", "--duration", "0.5", "--out", str(out),
               "--quiet", "--no-figures"])
    assert rc == 0
    df = pd.read_csv(out / "summary.csv")
    assert sorted(df["objective"]) == ["kinetic", "velocity"]
    e = dict(zip(df["objective"], df["kinetic_energy_js"]))
    assert e["kinetic"] < e["velocity"]  # the kinetic objective spends less kinetic energy
    readme = (out / "README.md").read_text()
    assert "## Beyond the chapter: objectives and acceleration bounds" in readme
    ratio = e["kinetic"] / e["velocity"]
    assert f"{ratio:.2f}× the `velocity` objective's" in readme  # a sentence computed from the rows
    assert main(["bench", "--scenarios", "circle", "--objectives", "energy", "--out", str(tmp_path / "x")]) == 2
    assert "unknown objective 'energy'" in capsys.readouterr().err
