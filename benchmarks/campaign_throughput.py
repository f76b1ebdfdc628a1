"""Campaign throughput: runs per minute of ``bench/campaigns/small.toml`` with 1 and with 2 workers.

Run: ``python -m benchmarks.campaign_throughput [--campaign FILE] [--count N] [--workers 1,2]``. Each
worker count runs the whole campaign into a fresh folder (worker start-up included: it is part of a
campaign's cost) and prints one JSON line: workers, points, wall seconds, runs per minute, the speed-up
over the first worker count, whether the rows (less the wall-clock columns) equal the first run's, and
the load average before and after. Figures only, no assertions: the machine is shared and its load is
part of the figure.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
from pathlib import Path


def main() -> int:
    from bench.campaign.executors import LocalExecutor
    from bench.campaign.point import VOLATILE
    from bench.campaign.runner import run_campaign
    from bench.campaign.spec import load_campaign

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--campaign", default=str(Path(__file__).resolve().parents[1] / "bench" / "campaigns"
                                              / "small.toml"))
    ap.add_argument("--count", type=int, default=None,
                    help="replace the count of every {count = N} axis, as umarm campaign --count does "
                         "(more points amortise the campaign's start-up, which no worker count shortens)")
    ap.add_argument("--workers", default="1,2", help="worker counts to run (default 1,2)")
    args = ap.parse_args()
    campaign = load_campaign(args.campaign, count=args.count)
    first: tuple[float, dict[str, dict]] | None = None
    with tempfile.TemporaryDirectory(prefix="campaign-throughput-") as tmp:
        for n in (int(w) for w in args.workers.split(",")):
            load = os.getloadavg()[0]
            executor = LocalExecutor(n)
            try:
                res = run_campaign(campaign, Path(tmp) / f"w{n}", executor)
            finally:
                executor.close()
            rows = {r["point"]: {k: v for k, v in r.items() if k not in VOLATILE} for r in res.rows}
            rate = res.ran / res.wall_s * 60.0
            if first is None:
                first = (rate, rows)
            figures = {"workers": n, "points": res.ran, "errors": res.summary["overall"]["errors"],
                       "wall_s": round(res.wall_s, 2), "runs_per_min": round(rate, 2),
                       "speedup": round(rate / first[0], 3), "rows_equal_first": rows == first[1],
                       "loadavg_before": round(load, 2), "loadavg_after": round(os.getloadavg()[0], 2)}
            print(json.dumps(figures), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
