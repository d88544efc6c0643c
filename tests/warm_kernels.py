"""Compile the kernel families into numba's on-disk cache before the test workers start.

Run by ``conftest.py`` on the controller of a parallel run (``pytest -n N``): on a machine
whose cache is cold each worker would otherwise compile every family it meets, the same
machine code once per worker. Two processes compile disjoint families side by side (``loop``:
the single closed loop and the turn test; ``population``: the compiled batches), then the
workers load them. Each command is a small real run of the tool in a temporary directory.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile

SHORT = ["sim.duration=1", "output.figures=false", "output.timeseries=false"]
FAMILIES = {
    "loop": [
        ["simulate", "obstacles=none", *SHORT],
        ["simulate", "scenario=turn_test", *SHORT],
    ],
    "population": [
        [
            "sweep",
            "--batch",
            "--samples",
            "2",
            "friction=interval(0.3,0.9)",
            "obstacles=none",
            *SHORT,
        ],
        [
            "sweep",
            "--batch",
            "--samples",
            "2",
            "friction=interval(0.3,0.9)",
            "scenario=turn_test",
            *SHORT,
        ],
    ],
}


def main(family: str) -> None:
    with tempfile.TemporaryDirectory() as root:
        env = {**os.environ, "ACKERMANN_RESULTS": root}
        for args in FAMILIES[family]:
            subprocess.run(
                [sys.executable, "-m", "ackermann.cli.app", *args],
                env=env,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
                check=False,
                timeout=600,
            )


if __name__ == "__main__":
    main(sys.argv[1])
