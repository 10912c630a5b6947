"""The tools around the loop: runs, benches and sweeps, their store, metrics and reports.

- :mod:`.runner` — one cell (scenario × backend × settings) run and stored, resumable;
- :mod:`.matrix` — ``forceqp bench``: the scenario × backend matrix;
- :mod:`.sweep` — ``forceqp sweep``: Monte Carlo over the unknowns (local or Dask);
- :mod:`.export` — the recorded per-step problems for qpsolvers / qpbenchmark users;
- :mod:`.metrics`, :mod:`.accuracy`, :mod:`.criteria`, :mod:`.claims` — what a trace says;
- :mod:`.report`, :mod:`.robustness_report`, :mod:`.terminal`, :mod:`.figures`,
  :mod:`.replay` — what a reader sees;
- :mod:`.fuzz`, :mod:`.problems` — seeded step problems and an independent oracle;
- :mod:`.io`, :mod:`.provenance` — files, JSON, and where a number came from.
"""
