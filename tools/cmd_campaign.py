"""``umarm campaign``: a matrix of HIL scenario points (scenario x parameter x seed) in virtual time.

    umarm campaign bench/campaigns/small.toml --workers 2 --json
    umarm campaign bench/campaigns/node_loss.toml --count 5 --out runs/node-loss   # 5 seeds, not 50
    umarm campaign FILE.toml --cluster tcp://10.0.0.5:8786                           # on a Dask cluster

The campaign file (``bench.campaign.spec``, docs/hil.md "Campaigns") names the base scenarios, the axes,
the pass criteria and the metrics. The out folder holds ``rows.jsonl`` (a row per point, written as each
finishes), ``results.csv`` / ``results.parquet``, ``summary.json`` (per grid cell: runs, pass rate with
its 95 % Wilson interval, mean/p50/p95/max of each metric), ``plots/*.png`` and ``points/<key>/`` (each
point's run folder). Run again with the same ``--out`` and it resumes: points already there are skipped.

Exit code: 0 every run passed, 1 some failed or raised, 2 bad input.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from tools.argtypes import positive_int


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("campaign", help="campaign TOML (bench/campaigns/*.toml)")
    p.add_argument("--workers", type=positive_int,
                   help="local worker processes (default: one per core); ignored with --cluster")
    p.add_argument("--cluster", metavar="ADDRESS",
                   help="a Dask scheduler (tcp://host:8786) to run the points on (extra 'cluster'); the "
                        "workers must see --out (a shared folder)")
    p.add_argument("--count", type=positive_int,
                   help="replace the count of every {count = N} axis (fewer seeds of the same campaign)")
    p.add_argument("--out", help="results folder (default runs/campaign-<UTC time>); an existing one resumes")
    p.add_argument("--json", action="store_true", help="print one JSON object (rows, pass rate, files, ...)")


def run(args: argparse.Namespace) -> int:
    from bench.campaign import executors, runner
    from bench.campaign.spec import load_campaign
    from tools.campaign_plots import write_plots
    from tools.progress import ProgressBar
    from umarm_errors import UmarmError

    campaign = load_campaign(args.campaign, count=args.count)
    stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime())
    out = Path(args.out) if args.out else Path("runs") / f"campaign-{stamp}"
    if not out.parent.is_dir():
        raise UmarmError(f"--out {str(out)!r}: the parent folder {str(out.parent)!r} does not exist; "
                         "expected a folder inside an existing one")
    if out.exists() and not out.is_dir():
        raise UmarmError(f"--out {str(out)!r}: expected a folder, found a file")
    executor = executors.make_executor(args.workers, args.cluster)
    print(f"umarm campaign: {campaign.name!r}: {len(campaign.points)} points on {executor.where}; {out}",
          file=sys.stderr)
    bar = ProgressBar(f"umarm campaign: {Path(args.campaign).stem}", unit="runs", eta=True)
    try:
        result = runner.run_campaign(campaign, out, executor, progress=bar)
    finally:
        bar.close()
        executor.close()
    report = result.report()
    report["plots"] = [str(p) for p in write_plots(campaign, result.rows, result.out / "plots")]
    if args.json:
        print(json.dumps(report))
    else:
        for key in ("campaign", "points", "ran", "resumed_from_earlier", "errors", "passed", "pass_rate",
                    "pass_ci95", "cells", "wall_s", "runs_per_min", "executor", "out"):
            print(f"{key:22} {report[key]}")
    everything_passed = report["passed"] == report["rows"] == report["points"]
    return 0 if everything_passed else 1
