"""Throughput of ``ackermann/Track-v0``'s vector env: robot-steps per second at several
``num_envs``, stepping with the tracker's own commands (``infos["tracker_action"]``) on the
shapes course, no-slip plant, compiled code warm, on all the cores this process may use and
on one thread; against the closed loop itself (``run_closed_loop``, the same robots and steps
in one compiled call, no observation) and against the plant alone (``Plant.rollout`` of the
same number of robots and steps under held commands), measured in the same run. Each rate is
the best of ``--repeats`` (the host's other load only ever slows a repeat).

With ``--load``, a busy process holds one core throughout (the shared machine's usual state):
the env's chunks then go to whichever thread is free.

Run: ``python benchmarks/bench_env.py [--steps 2000] [--repeats 5] [--load] [--chunk 64]``
(about a minute once compiled).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from collections.abc import Callable

import numpy as np

from ackermann.core.chunks import available_cores
from ackermann.core.closed_loop import run_closed_loop
from ackermann.env import TrackVectorEnv


def best(rate: Callable[[], float], repeats: int) -> float:
    return max(rate() for _ in range(repeats))


def env_rate(n: int, steps: int, repeats: int, threads: int, chunk: int) -> float:
    env = TrackVectorEnv(n, ["obstacles=shapes"], threads=threads, chunk=chunk)
    _, infos = env.reset(seed=0)
    env.step(infos["tracker_action"])  # warm

    def once() -> float:
        nonlocal infos
        t0 = time.perf_counter()
        for _ in range(steps):
            _, _, _, _, infos = env.step(infos["tracker_action"])
        return n * steps / (time.perf_counter() - t0)

    rate = best(once, repeats)
    env.close()
    return rate


def loop_rate(n: int, steps: int, repeats: int) -> float:
    env = TrackVectorEnv(1, ["obstacles=shapes"])
    e = env.experiment
    refs = np.repeat(e.references()[:, : steps + 1], n, axis=0)
    x0 = np.repeat(e.initial_state(), n, axis=0)
    run_closed_loop(e.plant, e.law, x0[:1], refs[:1, :11], record=())  # warm

    def once() -> float:
        t0 = time.perf_counter()
        run_closed_loop(e.plant, e.law, x0, refs, record=())
        return n * steps / (time.perf_counter() - t0)

    return best(once, repeats)


def rollout_rate(n: int, steps: int, repeats: int) -> float:
    env = TrackVectorEnv(1, ["obstacles=shapes"])
    plant = env.experiment.plant
    x0 = np.repeat(env.experiment.initial_state(), n, axis=0)
    commands = np.zeros((steps, n, 2))
    commands[..., 1] = 3.0  # [V]
    plant.rollout(x0[:1], commands[:10, :1])  # warm
    plant.rollout(x0, commands[:10])

    def once() -> float:
        t0 = time.perf_counter()
        plant.rollout(x0, commands)
        return n * steps / (time.perf_counter() - t0)

    return best(once, repeats)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--load", action="store_true", help="hold one core busy meanwhile")
    parser.add_argument("--chunk", type=int, default=64, help="robots per chunk (the env's)")
    args = parser.parse_args()
    cores = available_cores()
    busy = subprocess.Popen([sys.executable, "-c", "while True: pass"]) if args.load else None
    try:
        print(f"{cores} cores{', one held by a busy process' if busy else ''}\n")
        print(
            f"| num_envs | env, {cores} threads | env, 1 thread | closed loop | Plant.rollout "
            "| env / rollout |"
        )
        print("|---|---|---|---|---|---|")
        for n in (1, 16, 256, 1024):
            steps = max(300, args.steps // max(1, n // 16))
            env = env_rate(n, steps, args.repeats, cores, args.chunk)
            one = env_rate(n, steps, args.repeats, 1, args.chunk)
            loop = loop_rate(n, steps, args.repeats)
            plant = rollout_rate(n, steps, args.repeats)
            print(
                f"| {n} | {env:,.0f} | {one:,.0f} | {loop:,.0f} | {plant:,.0f} | "
                f"{env / plant:.2f} |",
                flush=True,
            )
    finally:
        if busy is not None:
            busy.kill()


if __name__ == "__main__":
    main()
