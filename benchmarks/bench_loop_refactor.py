"""The one closed loop against the three it replaced: warm run time of the plain, the
observer-compensated and the correction-hook loop on ``obstacles=dense`` (10,000 steps), this
checkout against an earlier revision (default c7cb010, the last with the former loops),
alternating the two in fresh processes so both see the same load.

Run: ``python benchmarks/bench_loop_refactor.py [--against REV] [--rounds 3]``; prints each
round and the median ratio new / old per loop. Needs git and the installed dependencies.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TIMER = """
import time, numpy as np
def best(f, n=10):
    f(); ts = []
    for _ in range(n):
        t0 = time.perf_counter(); f(); ts.append(time.perf_counter() - t0)
    return min(ts)
zero = lambda k, s, r, u: np.zeros_like(u)
"""
OLD = (
    TIMER
    + """
from ackermann.cli.runner import compose
from ackermann.cli.tasks import build_simulation
from ackermann.core.closed_loop import run_closed_loop
from ackermann.core.compensation import Compensation, run_compensated
s = build_simulation(compose("simulate", ["obstacles=dense"])); c = s.course
v = c.reference.values; refs = np.concatenate([v, v[-1:]])[None]
x0 = s.plant.initial_state(1, v_x=0.5); g = c.gains.pack(0.01)
obs = Compensation(source="observer")
print(best(lambda: run_closed_loop(s.plant, c.nominal, g, x0, refs)),
      best(lambda: run_compensated(s.plant, c.nominal, g, x0, refs, obs)),
      best(lambda: run_closed_loop(s.plant, c.nominal, g, x0, refs, correction=zero), 3))
"""
)
NEW = (
    TIMER
    + """
from ackermann.cli.build import build_simulation
from ackermann.cli.runner import compose
from ackermann.core.closed_loop import run_closed_loop
from ackermann.core.compensation import Compensation
e = build_simulation(compose("simulate", ["obstacles=dense"])).experiment
refs = e.references(); x0 = e.plant.initial_state(1, v_x=0.5)
obs = Compensation(source="observer")
print(best(lambda: run_closed_loop(e.plant, e.law, x0, refs)),
      best(lambda: run_closed_loop(e.plant, e.law, x0, refs, compensation=obs)),
      best(lambda: run_closed_loop(e.plant, e.law, x0, refs, correction=zero), 3))
"""
)


def old_tree(rev: str, where: Path) -> Path:
    """The ``ackermann`` package of revision ``rev`` under ``where`` (importable from there)."""
    archive = where / "old.tar"
    subprocess.run(["git", "-C", str(ROOT), "archive", "-o", str(archive), rev], check=True)
    with tarfile.open(archive) as tar:
        tar.extractall(where / "src", filter="data")
    pkg = where / "pkg" / "ackermann"
    pkg.mkdir(parents=True)
    for name in ("cli", "core", "conf"):
        (pkg / name).symlink_to(where / "src" / name)
    return where / "pkg"


def timed(code: str, path: Path | None) -> list[float]:
    env = dict(os.environ)
    if path is not None:
        env["PYTHONPATH"] = str(path)
    cwd = path or ROOT  # outside the checkout, the old tree shadows the installed package
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                         cwd=cwd, check=True).stdout  # fmt: skip
    return [float(x) for x in out.split()]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--against", default="c7cb010")
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    names = ("plain", "observer", "hook")
    ratios: dict[str, list[float]] = {n: [] for n in names}
    with tempfile.TemporaryDirectory() as tmp:
        old_path = old_tree(args.against, Path(tmp))
        for r in range(args.rounds):
            old, new = timed(OLD, old_path), timed(NEW, None)
            for n, o, w in zip(names, old, new, strict=True):
                ratios[n].append(w / o)
            print(f"round {r + 1}: " + ", ".join(
                f"{n} {1e3 * w:.2f} ms (was {1e3 * o:.2f})"
                for n, o, w in zip(names, old, new, strict=True)), flush=True)  # fmt: skip
    print(f"median ratio this checkout / {args.against} (<1: faster): " + ", ".join(
        f"{n} {statistics.median(v):.2f}" for n, v in ratios.items()))  # fmt: skip


if __name__ == "__main__":
    main()
