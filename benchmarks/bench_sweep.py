"""Sweep speed: the six-job friction study (Table 5) with the basic launcher and with joblib
on all cores, and the sweep's own overhead (validating every point before launch, and the
summary and figures after).

Run: ``python benchmarks/bench_sweep.py``. Each configuration runs once, as a user would, via
``ackermann sweep friction=0.1,0.2,0.4,0.6,0.8,0.9 plant=dynamic surface=table5``.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from ackermann.cli import tasks
from ackermann.cli.sweep import aggregate, preflight

STUDY = ["friction=0.1,0.2,0.4,0.6,0.8,0.9", "plant=dynamic", "surface=table5"]


def timed_sweep(root: Path, *extra: str) -> float:
    env = dict(os.environ, ACKERMANN_RESULTS=str(root))
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "ackermann.cli.app", "sweep", *STUDY, *extra],
                   check=True, capture_output=True, env=env)  # fmt: skip
    return time.perf_counter() - t0


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        basic = timed_sweep(Path(tmp) / "basic")
        joblib = timed_sweep(Path(tmp) / "joblib", "hydra/launcher=joblib")
        t0 = time.perf_counter()
        preflight("simulate", tasks.build_simulation, STUDY)
        t_pre_cold = time.perf_counter() - t0  # with the imports and the one planning
        t0 = time.perf_counter()
        preflight("simulate", tasks.build_simulation, STUDY)
        t_pre = time.perf_counter() - t0
        sweep_dir = next((Path(tmp) / "basic" / "sweeps").iterdir())
        t0 = time.perf_counter()
        aggregate(sweep_dir)
        t_agg_cold = time.perf_counter() - t0  # with the pandas and matplotlib imports
        t0 = time.perf_counter()
        aggregate(sweep_dir)
        t_agg = time.perf_counter() - t0
    print(
        f"friction study, 6 closed-loop jobs (plant=dynamic, surface=table5), "
        f"{os.cpu_count()} cores:"
    )
    print(
        f"  basic launcher: {basic:.1f} s; joblib: {joblib:.1f} s "
        f"(basic / joblib = {basic / joblib:.2f})"
    )
    print(
        f"  sweep overhead: pre-flight of all 6 points {t_pre_cold:.2f} s cold "
        f"({t_pre:.2f} s warm), summary + figures {t_agg_cold:.2f} s cold ({t_agg:.2f} s warm)"
    )


if __name__ == "__main__":
    main()
