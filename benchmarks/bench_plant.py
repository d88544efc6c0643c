"""Plant throughput: robot-steps per second at B = 1 and B = 1024, against a peer.

The peer is CommonRoad's vehicle models (``commonroad-vehicle-models``, the bench extra):
its kinematic single-track model (KS) against ``plant=kinematic`` and its single-track
slip model (ST) against ``plant=dynamic``, each stepped per robot with classical RK4 at
T = 0.01 s in Python, which is how that package is meant to be used, with the same RK4
sub-steps per T as ours (1 kinematic, 4 slip: ST at 0.5 m/s is as stiff as our slip model
and diverges without them). The manoeuvre is the
turn test: steer in at 1 rad/s for 0.3 s, then hold, at constant drive.

Run: ``make bench`` (or ``python benchmarks/bench_plant.py``). Prints a table and writes
``results/benchmarks/plant.csv``. Timings are wall-clock best-of-N on this machine.
"""

from __future__ import annotations

import argparse
import csv
import os
import platform
import time
from pathlib import Path

import numpy as np

from ackermann.core.params import AsymmetryParams, GroundParams, RobotParams
from ackermann.core.plant import Plant
from ackermann.core.scenarios import TurnTest

DT = 0.01


def best_of(fn, repeats: int) -> float:
    """Best wall time [s] of ``repeats`` calls (first call warms caches/JIT)."""
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def ours(kind: str, batch: int, steps: int, repeats: int) -> dict[str, float]:
    plant = Plant.create(RobotParams(), AsymmetryParams(), GroundParams(0.8), kind=kind, dt=DT)
    x0 = plant.initial_state(batch, v_x=0.5)
    cmds = np.repeat(TurnTest().commands(steps, DT)[:, :1, :], batch, axis=1)

    def step_loop():
        s = x0
        for k in range(steps):
            s = plant.step(s, cmds[k])
        return s

    def kernel():
        return plant.rollout(x0, cmds)

    return {
        "step_loop": batch * steps / best_of(step_loop, repeats),
        "rollout": batch * steps / best_of(kernel, repeats),
    }


def _rk4(f, x, u, p, h):
    k1 = f(x, u, p)
    k2 = f([xi + 0.5 * h * ki for xi, ki in zip(x, k1, strict=True)], u, p)
    k3 = f([xi + 0.5 * h * ki for xi, ki in zip(x, k2, strict=True)], u, p)
    k4 = f([xi + h * ki for xi, ki in zip(x, k3, strict=True)], u, p)
    return [
        xi + h / 6.0 * (a + 2 * b + 2 * c + d)
        for xi, a, b, c, d in zip(x, k1, k2, k3, k4, strict=True)
    ]


def peer(kind: str, batch: int, steps: int, repeats: int, substeps: int) -> float:
    from vehiclemodels.init_ks import init_ks
    from vehiclemodels.init_st import init_st
    from vehiclemodels.parameters_vehicle2 import parameters_vehicle2
    from vehiclemodels.vehicle_dynamics_ks import vehicle_dynamics_ks
    from vehiclemodels.vehicle_dynamics_st import vehicle_dynamics_st

    p = parameters_vehicle2()
    if kind == "kinematic":
        f, x0 = vehicle_dynamics_ks, init_ks([0.0, 0.0, 0.0, 0.5, 0.0, 0.0])
    else:
        f, x0 = vehicle_dynamics_st, init_st([0.0, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0])
    t = DT * np.arange(steps)
    steer = np.where(t < 0.3, 1.0, 0.0).tolist()
    h = DT / substeps

    def run():
        for _ in range(batch):
            x = list(x0)
            for k in range(steps):
                u = [steer[k], 0.0]
                for _ in range(substeps):
                    x = _rk4(f, x, u, p, h)
        return x

    return batch * steps / best_of(run, repeats)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer steps and repeats")
    args = ap.parse_args()
    scale = 0.2 if args.quick else 1.0
    rows = []
    for kind in ("kinematic", "dynamic"):
        n1 = int(2000 * scale)
        nb = int(200 * scale)
        ours1 = ours(kind, 1, n1, 5)
        oursb = ours(kind, 1024, nb, 3)
        # ST is as stiff at 0.5 m/s as our slip model: give it our sub-steps (ours: 4)
        sub = Plant.create(RobotParams(), AsymmetryParams(), GroundParams(), kind=kind).substeps
        peer1 = peer(kind, 1, n1, 3, sub)
        peerb = peer(kind, 1024, max(2, int(10 * scale)), 1, sub)  # 1024 robots in Python
        rows.append(
            {
                "plant": kind,
                "peer_model": "CommonRoad KS" if kind == "kinematic" else "CommonRoad ST",
                "rk4_substeps": sub,
                "ours_B1_step_loop": ours1["step_loop"],
                "ours_B1_rollout": ours1["rollout"],
                "ours_B1024_step_loop": oursb["step_loop"],
                "ours_B1024_rollout": oursb["rollout"],
                "peer_B1": peer1,
                "peer_B1024": peerb,
                "ratio_B1_step_loop": ours1["step_loop"] / peer1,
                "ratio_B1024_step_loop": oursb["step_loop"] / peerb,
            }
        )
    print(
        f"# plant robot-steps/s ({platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} cores, T = {DT} s, RK4)"
    )
    print(
        "| plant | peer | ours B=1 (step loop / rollout) | peer B=1 | ratio B=1 "
        "| ours B=1024 (step loop / rollout) | peer B=1024 | ratio B=1024 |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['plant']} | {r['peer_model']} | {r['ours_B1_step_loop']:,.0f} / "
            f"{r['ours_B1_rollout']:,.0f} | {r['peer_B1']:,.0f} | "
            f"{r['ratio_B1_step_loop']:.1f}x | {r['ours_B1024_step_loop']:,.0f} / "
            f"{r['ours_B1024_rollout']:,.0f} | {r['peer_B1024']:,.0f} | "
            f"{r['ratio_B1024_step_loop']:.0f}x |"
        )
    out = Path(os.environ.get("ACKERMANN_RESULTS", "results")) / "benchmarks" / "plant.csv"
    out.parent.mkdir(parents=True, exist_ok=True)
    with out.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    print(f"written: {out}")


if __name__ == "__main__":
    main()
