"""What a default ``ackermann simulate`` costs with and without its optional files.

Run: ``python benchmarks/bench_simulate_outputs.py [--repeats N]``. Each run is the command a
user types, in a fresh process through the console script, warm (numba's kernels cached: one
run first): ``ackermann simulate`` (every file), ``output.figures=false`` (no PNG/SVG) and
``output.figures=false output.timeseries=false`` (metrics.csv, run.json and the config only).
The three are interleaved, N rounds (default 5), so a load that comes and goes touches each;
the median wall time of each and the ratios, measured in this one run, are printed.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

VARIANTS = {
    "every file": [],
    "output.figures=false": ["output.figures=false"],
    "figures and timeseries off": ["output.figures=false", "output.timeseries=false"],
}


def command() -> list[str]:
    exe = shutil.which("ackermann") or str(Path(sys.executable).parent / "ackermann")
    return [exe, "simulate"]


def timed(root: Path, extra: list[str]) -> float:
    env = dict(os.environ, ACKERMANN_RESULTS=str(root))
    t0 = time.perf_counter()
    subprocess.run([*command(), *extra], check=True, capture_output=True, env=env)
    return time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        timed(root, [])  # warm: kernels compiled and cached, files in the page cache
        times: dict[str, list[float]] = {name: [] for name in VARIANTS}
        for _ in range(args.repeats):
            for name, extra in VARIANTS.items():
                times[name].append(timed(root, extra))
    base = statistics.median(times["every file"])
    print(
        f"ackermann simulate, warm, median of {args.repeats} (load average "
        f"{os.getloadavg()[0]:.2f} at the end, {os.cpu_count()} cores):"
    )
    for name, values in times.items():
        median = statistics.median(values)
        print(f"  {name:28s} {median:6.2f} s  ({median / base:.2f} of every file)")


if __name__ == "__main__":
    main()
