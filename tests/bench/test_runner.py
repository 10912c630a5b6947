"""forceqp.bench.runner: the store's resume rule, fingerprints, and the executor's error paths."""

from __future__ import annotations

import io
import json

import numpy as np

from forceqp.bench import runner


def _task(key: str, fp: str, artifacts: tuple[str, ...] = ()) -> runner.Task:
    return runner.Task(key=key, record=f"rec/{key}.json", fingerprint=fp, spec=key, weight=3,
                       artifacts=artifacts)


def test_store_resumes_only_matching_complete_records(tmp_path):
    store = runner.Store(tmp_path)
    a, b = _task("a", "f1"), _task("b", "f1", artifacts=("b.csv",))
    assert store.pending([a, b]) == [a, b]
    store.save(a, {"row": {"x": float("nan"), "n": np.int64(3), "v": np.arange(2.0)}})
    store.save(b, {"row": {}})
    assert store.pending([a, b]) == [b]                      # b's artifact is missing
    (tmp_path / "b.csv").write_text("x\n")
    assert store.pending([a, b]) == [] and store.pending([a, b], rerun=True) == [a, b]
    doc = store.load(a)
    assert np.isnan(doc["row"]["x"]) and doc["row"]["n"] == 3 and doc["row"]["v"] == [0.0, 1.0]
    assert store.pending([_task("a", "f2")]) != []           # another fingerprint: not done
    store.path(a).write_text("{truncated")
    assert store.pending([a]) == [a]                          # unreadable: not done
    assert not list(tmp_path.rglob("*.tmp"))


def test_fingerprint_follows_every_value():
    base = {"k": 1.0, "v": np.array([1.0, 2.0])}
    assert runner.fingerprint(base) == runner.fingerprint({"v": np.array([1.0, 2.0]), "k": 1.0})
    assert runner.fingerprint(base) != runner.fingerprint({"k": 1.0, "v": np.array([1.0, 2.0 + 1e-12])})
    assert runner.fingerprint(base) != runner.fingerprint({"k": 1.0, "v": np.array([1.0, 2.0])}, "x")


def _square(x: int) -> int:
    if x == 3:
        raise ValueError("three is bad")
    return x * x


def test_execute_in_process_reports_results_errors_and_progress():
    tasks = [runner.Task(key=str(i), record=f"{i}.json", fingerprint="f", spec=i, label=f"t{i}")
             for i in range(5)]
    got, errors = {}, {}
    stream = io.StringIO()
    progress = runner.Progress(tasks, stream=stream)
    runner.execute(tasks, _square, jobs=1, progress=progress,
                   on_result=lambda t, r: got.__setitem__(t.spec, r),
                   on_error=lambda t, m: errors.__setitem__(t.spec, m))
    assert got == {0: 0, 1: 1, 2: 4, 4: 16}
    assert errors == {3: "ValueError: three is bad"}
    lines = stream.getvalue().splitlines()
    assert [ln.split()[0] for ln in lines] == [f"[{i}/5]" for i in range(1, 6)]
    assert "t3 FAILED" in lines[3] and "(100%" in lines[-1]


def test_execute_on_local_processes_gives_the_same_results():
    tasks = [runner.Task(key=str(i), record=f"{i}.json", fingerprint="f", spec=i) for i in range(6)]
    got, errors = {}, {}
    runner.execute(tasks, _square, jobs=2, on_result=lambda t, r: got.__setitem__(t.spec, r),
                   on_error=lambda t, m: errors.__setitem__(t.spec, m))
    assert got == {i: i * i for i in range(6) if i != 3} and list(errors) == [3]
    assert json.dumps(errors[3]) == json.dumps("ValueError: three is bad")
