"""The lean core: meshcat (the replay page) and distributed (--scheduler) are extras, not core
dependencies; the commands that need them say which extra to install in one line (exit 2),
before anything runs; the core commands never import them."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from forceqp.bench import replay
from forceqp.cli import main
from forceqp.errors import MissingExtraError

ROOT = Path(__file__).resolve().parents[2]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))


def _names(reqs) -> set[str]:
    return {r.split(";")[0].split("[")[0].split(">")[0].split("=")[0].split("<")[0].strip().lower() for r in reqs}


def test_replay_and_dask_are_extras_and_all_extras_are_in_test():
    core = _names(PYPROJECT["project"]["dependencies"])
    extras = PYPROJECT["project"]["optional-dependencies"]
    assert not core & {"meshcat", "distributed", "dask", "ipython", "pyngrok", "pyzmq", "sphinx"}
    assert _names(extras["replay"]) == {"meshcat"}
    assert _names(extras["dask"]) == {"distributed"}
    assert _names(extras["docs"]) == {"sphinx", "furo", "myst-parser"}
    assert "forceqp[replay,dask,docs]" in extras["test"]


@pytest.fixture
def no_meshcat(monkeypatch):
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "meshcat" else real(name, *a))


def test_replay_without_meshcat_names_the_extra(no_meshcat, tmp_path, capsys):
    with pytest.raises(MissingExtraError, match=r"pip install 'forceqp\[replay\]'"):
        replay.viewer_bundle_path()
    out = tmp_path / "run"
    assert main(["run", "circle", "--solver", "reference", "--duration", "0.01", "--no-figures", "--replay",
                 "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err == ("forceqp: error: the replay page needs the meshcat package, which is not installed: "
                   "pip install 'forceqp[replay]' (or pip install meshcat)\n")
    assert not out.exists()  # checked before the run
    assert main(["replay", str(tmp_path), "--out", str(tmp_path / "p.html")]) == 2
    assert "forceqp[replay]" in capsys.readouterr().err


def test_scheduler_without_distributed_names_the_extra(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed -> ImportError
    for argv in (["bench", "--scenarios", "circle", "--solvers", "reference", "--duration", "0.01",
                  "--scheduler", "tcp://127.0.0.1:1", "--out", str(tmp_path / "b"), "--no-figures"],
                 ["sweep", "circle", "--samples", "1", "--solvers", "reference", "--duration", "0.01",
                  "--scheduler", "tcp://127.0.0.1:1", "--out", str(tmp_path / "s")]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err == ("forceqp: error: --scheduler (a Dask cluster) needs the distributed package, which is "
                       "not installed: pip install 'forceqp[dask]' (or pip install distributed)\n"), err
    assert not (tmp_path / "b" / "summary.csv").exists() and not (tmp_path / "s" / "sweep.csv").exists()


def test_the_error_survives_pickling():
    import pickle

    e = pickle.loads(pickle.dumps(MissingExtraError("x", "meshcat", "replay")))
    assert isinstance(e, MissingExtraError) and e.extra == "replay" and "forceqp[replay]" in str(e)


def test_core_commands_import_neither_meshcat_nor_distributed(tmp_path):
    code = ("import sys; from forceqp.cli import main; "
            f"rc = main(['bench', '--scenarios', 'circle', '--solvers', 'reference', '--duration', '0.01', "
            f"'--out', {str(tmp_path / 'b')!r}, '--no-figures', '--quiet']); "
            "bad = [m for m in ('meshcat', 'distributed', 'dask', 'IPython', 'pyngrok', 'zmq') if m in sys.modules]; "
            "print(rc, bad)")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip().splitlines()[-1] == "0 []"
