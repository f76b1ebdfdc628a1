"""Fault campaigns: a matrix of HIL scenario points (scenario x parameter x seed) run in virtual time.

Why here: a point is a ``bench.hil_case`` run of a base scenario with some of its fields replaced, so
the campaign needs the bench and nothing above it. The parts:

- ``spec``: the campaign TOML (base scenarios, grid and random axes, pass criteria, metrics, plots),
  validated at load into the full list of points (every point's scenario parsed before anything runs);
- ``point``: one point run in a worker: the HIL case, its figures flattened into one row, a crash caught
  as a row with its error;
- ``executors``: one interface, two engines: local worker processes or a Dask cluster;
- ``results``: rows appended as each point finishes (the record a resumed campaign reads), CSV/Parquet;
- ``stats``: per grid cell the pass rate with its Wilson interval and mean/p50/p95/max of each metric;
- ``runner``: ties them together (``run_campaign``).
"""
