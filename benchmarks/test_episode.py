"""Episode benchmark: a whole ``rhodonea`` run (30 s at 1 kHz; 0.3 s in smoke mode) per backend.

pytest-benchmark times ``forceqp.simulate`` — the library call that returns the trace
DataFrame (issue 5, target 4: ≤ 3 s wall for ``reference``). ``extra_info`` also holds the
step-time distribution of the trace (``step_us``: the loop's own timing of a step) and the
deadline misses (steps with ``step_us`` > 1000 µs, target 5).
"""

from __future__ import annotations

import numpy as np

from forceqp.loop import simulate

SCENARIO = "rhodonea"
DEADLINE_US = 1000.0


def test_episode(benchmark, solver_name, bench_cfg, record_result):
    traces = []

    def run():
        traces.append(simulate(SCENARIO, solver_name, duration=bench_cfg.episode_duration))

    benchmark.pedantic(run, rounds=bench_cfg.episode_rounds, iterations=1, warmup_rounds=0)
    tr = traces[-1]
    step = tr["step_us"].to_numpy()
    wall = None
    if benchmark.stats is not None and not benchmark.disabled:
        wall = float(benchmark.stats.stats.median)
    stats = dict(
        duration=bench_cfg.episode_duration, wall_s=wall, steps=len(tr),
        step_med=float(np.median(step)), step_p99=float(np.percentile(step, 99)), step_max=float(step.max()),
        misses=int((step > DEADLINE_US).sum()), fallbacks=int(tr["fallback"].sum()),
        diverged=bool(tr.attrs["diverged"]),
    )
    benchmark.extra_info.update(stats)
    record_result("episode", solver=solver_name, **stats)
    assert len(tr) >= 1 and np.isfinite(tr[[f"theta_{i}" for i in range(1, 8)]].to_numpy()).all()
