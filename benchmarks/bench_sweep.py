"""Sweep speed: the six-job friction study (Table 5) with the basic launcher and with joblib
on all cores, and the sweep's own overhead.

Run: ``python benchmarks/bench_sweep.py [--repeats N]``. Each run is the command a user types,
``ackermann sweep friction=0.1,0.2,0.4,0.6,0.8,0.9 plant=dynamic surface=table5``, in a fresh
process; the median of N runs (default 3) is reported.

Overhead = the command's wall time (process start to exit) minus the time the six jobs' tasks
took (each job records it: ``job_seconds`` in ``summary.csv``), with the basic launcher, which
runs the jobs one after another in the sweep's own process. It is everything the sweep adds:
starting Python, the pre-flight of every point, Hydra composing each job's config and writing
its ``.hydra/`` files, and the summary and figures. The parts are timed in-process as well.
For scale, the same jobs run as a bare Hydra multirun (no pre-flight, no summary, no figures)
are timed the same way: that is Hydra's own cost of running them.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

STUDY = ["friction=0.1,0.2,0.4,0.6,0.8,0.9", "plant=dynamic", "surface=table5"]


def timed_sweep(root: Path, *extra: str) -> tuple[float, float]:
    """(wall time of the command, sum of its jobs' task times) in seconds."""
    env = dict(os.environ, ACKERMANN_RESULTS=str(root))
    t0 = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "ackermann.cli.app", "sweep", *STUDY, *extra],
        check=True,
        capture_output=True,
        env=env,
    )
    wall = time.perf_counter() - t0
    (sweep_dir,) = (root / "sweeps").iterdir()
    with (sweep_dir / "summary.csv").open() as fh:
        jobs = sum(float(row["job_seconds"] or 0) for row in csv.DictReader(fh))
    return wall, jobs


# ends as the console script does (exit handlers, then no interpreter teardown), so that the
# two differ only in the sweep's own steps
BARE = """import atexit, os, sys
status = [1]
atexit.register(lambda: sys.stdout.flush() or os._exit(status[0]))  # first, so it runs last
from ackermann.cli.runner import run_hydra
from ackermann.cli.tasks import sweep_job_task
status[0] = run_hydra(sweep_job_task, "simulate", sys.argv[1:])
"""


def timed_bare_multirun(root: Path) -> tuple[float, float]:
    """The same six jobs as a bare Hydra multirun (Hydra's defaults: its sweeper composes
    every point before launching; no pre-flight, no summary, no figures)."""
    t0 = time.perf_counter()
    subprocess.run(
        [sys.executable, "-c", BARE, *STUDY, f"hydra.sweep.dir={root}", "hydra.mode=MULTIRUN"],
        check=True,
        capture_output=True,
    )
    wall = time.perf_counter() - t0
    return wall, sum(float(p.read_text()) for p in root.glob("*/job_time.txt"))


# the overhead's parts, timed in a process of their own (cold: first call, with its imports)
PARTS = r"""import json, sys, time
from pathlib import Path
from ackermann.cli.commands import task
from ackermann.cli.sweep import aggregate, preflight
study, sweep_dir = json.loads(sys.argv[1]), Path(sys.argv[2])
out = {}
check = task("simulate").check
for label in ("cold", "warm"):
    t0 = time.perf_counter()
    preflight("simulate", check, study)
    out[f"preflight_{label}"] = time.perf_counter() - t0
t0 = time.perf_counter()
preflight("simulate", check, ["seed=range(0,200)"])
out["preflight_per_point"] = (time.perf_counter() - t0) / 200
for label in ("cold", "warm"):
    t0 = time.perf_counter()
    aggregate(sweep_dir)
    out[f"aggregate_{label}"] = time.perf_counter() - t0
print(json.dumps(out))
"""


def parts(tmp: Path) -> dict[str, float]:
    """The overhead's parts (pre-flight and summary), timed by the command's own functions in
    a fresh process (this script drives the tool only through processes)."""
    (sweep_dir,) = (tmp / "basic0" / "sweeps").iterdir()
    done = subprocess.run(
        [sys.executable, "-c", PARTS, json.dumps(STUDY), str(sweep_dir)],
        check=True,
        capture_output=True,
        text=True,
    )
    return {k: float(v) for k, v in json.loads(done.stdout.strip().splitlines()[-1]).items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    n = ap.parse_args().repeats
    basic, joblib, overhead, bare = [], [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(n):  # interleaved, so that machine load affects all alike
            wall, jobs = timed_sweep(Path(tmp) / f"basic{i}")
            basic.append(wall)
            overhead.append(wall - jobs)
            joblib.append(timed_sweep(Path(tmp) / f"joblib{i}", "hydra/launcher=joblib")[0])
            wall, jobs = timed_bare_multirun(Path(tmp) / f"bare{i}")
            bare.append(wall - jobs)
        p = parts(Path(tmp))
    med = statistics.median
    print(
        f"friction study, 6 closed-loop jobs (plant=dynamic, surface=table5), "
        f"{os.cpu_count()} cores, median of {n}:"
    )
    print(
        f"  basic launcher: {med(basic):.1f} s; joblib: {med(joblib):.1f} s "
        f"(basic / joblib = {med(basic) / med(joblib):.2f}; per run "
        f"{', '.join(f'{b / j:.2f}' for b, j in zip(basic, joblib, strict=True))})"
    )
    print(
        f"  sweep overhead (wall time - jobs' task time, basic launcher): {med(overhead):.2f} s "
        f"(runs: {', '.join(f'{o:.2f}' for o in overhead)})"
    )
    print(
        f"  the same jobs as a bare Hydra multirun (no pre-flight, summary or figures): "
        f"overhead {med(bare):.2f} s (runs: {', '.join(f'{o:.2f}' for o in bare)})"
    )
    print(
        f"  parts, in-process: pre-flight of all 6 points {p['preflight_cold']:.2f} s cold "
        f"({p['preflight_warm']:.2f} s warm); summary + Fig. 12 {p['aggregate_cold']:.2f} s "
        f"cold ({p['aggregate_warm']:.2f} s warm); a 200-point pre-flight "
        f"{p['preflight_per_point'] * 1000:.0f} ms per point"
    )


if __name__ == "__main__":
    main()
