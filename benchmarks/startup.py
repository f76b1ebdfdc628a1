"""Start-up time of the CLI: ``umarm --help`` and ``umarm host --help`` (issue 16's goal: under 0.5 s each).

Why a benchmark and not a test: wall-clock figures on a shared machine are noisy, so this prints the
median and the slowest of ``--repeat`` fresh interpreter starts and asserts nothing.

    python3 -m benchmarks.startup [--repeat 7]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time

COMMANDS = (["--help"], ["host", "--help"], ["hil", "--help"], ["demo", "--help"])


def measure(args: list[str], repeat: int) -> list[float]:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "tools.cli", *args], check=True, stdout=subprocess.DEVNULL)
        times.append(time.perf_counter() - t0)
    return times


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeat", type=int, default=7, help="interpreter starts per command (default 7)")
    a = p.parse_args()
    for args in COMMANDS:
        t = measure(args, a.repeat)
        print(f"umarm {' '.join(args):14s} median {statistics.median(t):.3f} s, max {max(t):.3f} s "
              f"({a.repeat} starts)")


if __name__ == "__main__":
    main()
