"""``Plant.rollout`` on threads: one parallel region for the whole run (each thread takes its
robots through every step) against a region per step (``Plant.step`` called step by step,
the way ``rollout`` ran before) and against one thread (the serial kernel), at B = 1024 on
the no-slip plant under the turn test's commands, measured in one run, each the best of
``--repeats``; with ``--load`` a busy process holds one core meanwhile.

Run: ``python benchmarks/bench_rollout_threads.py [--steps 2000] [--repeats 5] [--load]``.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from collections.abc import Callable

import numpy as np

from ackermann.core.params import AsymmetryParams, GroundParams, RobotParams
from ackermann.core.plant import Plant, _rollout_kernel
from ackermann.core.scenarios import TurnTest


def best(run: Callable[[], None], robot_steps: int, repeats: int) -> float:
    run()  # compiled and warm
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        run()
        times.append(time.perf_counter() - t0)
    return robot_steps / min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--batch", type=int, default=1024)
    parser.add_argument("--load", action="store_true", help="hold one core busy meanwhile")
    args = parser.parse_args()
    plant = Plant.create(RobotParams(), AsymmetryParams(), GroundParams(), kind="kinematic")
    x0 = plant.initial_state(args.batch, v_x=0.5)
    commands = np.repeat(TurnTest().commands(args.steps, plant.dt)[:, :1], args.batch, axis=1)
    commands = np.ascontiguousarray(commands)

    def region_per_step() -> None:
        s = x0
        for k in range(args.steps):
            s = plant.step(s, commands[k])

    def serial() -> None:
        _rollout_kernel(x0, commands, plant.params, False, plant.delay_steps, plant.dt, 1)

    busy = subprocess.Popen([sys.executable, "-c", "while True: pass"]) if args.load else None
    try:
        n = args.batch * args.steps
        rates = {
            "rollout (one region)": best(lambda: plant.rollout(x0, commands), n, args.repeats),
            "a region per step": best(region_per_step, n, args.repeats),
            "one thread": best(serial, n, args.repeats),
        }
    finally:
        if busy is not None:
            busy.kill()
    print(f"B = {args.batch}, {args.steps} steps{', one core held' if busy else ''}\n")
    print("| how | robot-steps/s | vs one thread |")
    print("|---|---|---|")
    for name, rate in rates.items():
        print(f"| {name} | {rate:,.0f} | {rate / rates['one thread']:.2f} |")


if __name__ == "__main__":
    main()
