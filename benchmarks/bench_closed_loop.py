"""Closed-loop speed: one 100-s run of obstacles=dense (10,000 steps at T = 0.01 s).

Reports (1) the simulation itself, the compiled closed loop, first call in a process (loading
the cached kernels) and warm; (2) the whole ``ackermann simulate obstacles=dense`` command
(interpreter start, config, planning, simulation, sensors, CSV and figures), best and median
of 5. Run: ``python benchmarks/bench_closed_loop.py``.
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from presets import experiment

from ackermann.core.closed_loop import run_closed_loop


def main() -> None:
    exp = experiment(["obstacles=dense"])
    refs, x0 = exp.references(), exp.initial_state()
    times = []
    for _ in range(6):
        t0 = time.perf_counter()
        run_closed_loop(exp.plant, exp.law, x0, refs)
        times.append(time.perf_counter() - t0)
    steps = refs.shape[1] - 1
    print(
        f"closed loop, obstacles=dense, {steps} steps ({steps * exp.sim.dt:g} s simulated), "
        f"plant={exp.plant.kind}:"
    )
    print(
        f"  simulation: first call {times[0]:.3f} s, warm {min(times[1:]) * 1e3:.1f} ms "
        f"({steps / min(times[1:]) / 1e3:.0f} k steps/s)"
    )
    walls = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(5):
            cmd = [
                sys.executable,
                "-m",
                "ackermann.cli.app",
                "simulate",
                "obstacles=dense",
                f"hydra.run.dir={Path(tmp) / str(i)}",
            ]
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True, capture_output=True)
            walls.append(time.perf_counter() - t0)
    print(
        f"  whole command `ackermann simulate obstacles=dense`: best {min(walls):.2f} s, "
        f"median {statistics.median(walls):.2f} s"
    )


if __name__ == "__main__":
    main()
