"""Figures of a bench folder (forceqp.bench.figures): one figure per scenario and law, the
scenario's own law under its plain name, the others under <scenario>+<law>."""

from __future__ import annotations

import struct

from forceqp.bench import figures
from forceqp.bench.matrix import run_bench


def _png_size(path) -> tuple[int, int]:
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", head[16:24])


def test_one_figure_per_scenario_and_law(tmp_path):
    out = tmp_path / "b"
    res = run_bench(scenarios=["circle"], solver_names=["reference", "pjmi"], duration=0.05, out=out,
                    quiet=True, figures=False, laws=["chapter", "rls"])
    assert not res.failed
    paths = figures.plot_dir(out)
    names = sorted(p.name for p in paths)
    assert names == ["circle+rls.png", "circle.png", "comparison.png"]
    for p in paths:
        w, h = _png_size(p)
        assert w > 1000 and h > 500
