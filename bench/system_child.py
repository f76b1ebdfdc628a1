"""``python -m bench.system_child SPEC``: the bench side of ``run_system(..., processes=2)``.

A module of its own so the child interpreter runs only this (``bench.system`` imported once, not also
as ``__main__``); everything else is ``bench.system.bench_child_main``.
"""

from __future__ import annotations

import sys

from bench.system import bench_child_main

if __name__ == "__main__":
    sys.exit(bench_child_main(sys.argv[1]))
