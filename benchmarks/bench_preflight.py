"""The batch sweep's pre-flight per point: every point of a drawn study built and checked as
``ackermann simulate`` would (``cli.plan.plan_points``, what ``sweep --batch`` runs before any
shard), for the README's Slurm study at ``--samples`` points, in one process after a warm-up
(Hydra's composition of each course group included), and the size of its ``batch.json``.

Run: ``python benchmarks/bench_preflight.py [--samples 2000]`` (under a minute).
"""

from __future__ import annotations

import argparse
import json
import time

from ackermann.cli.batch_plan import Options
from ackermann.cli.plan import plan_points

STUDY = [
    "obstacles=dense",
    "plant=dynamic",
    "surface=table5",
    "friction=interval(0.1,0.9)",
    "asymmetry.steer_misalignment_deg=interval(-2,2)",
    "asymmetry.rear_stiffness_right=interval(0.6,1)",
]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=2000)
    args = parser.parse_args()
    plan_points("simulate", STUDY, Options(samples=16, method="lhs"))  # warm (imports, caches)
    t0 = time.perf_counter()
    plan = plan_points("simulate", STUDY, Options(samples=args.samples, method="lhs"))
    elapsed = time.perf_counter() - t0
    size = len(json.dumps(plan.to_json()))
    print(
        f"pre-flight of {len(plan.points)} points: {elapsed:.2f} s, "
        f"{1e3 * elapsed / len(plan.points):.2f} ms a point; batch.json {size / 1e6:.2f} MB "
        f"({size / len(plan.points):.0f} bytes a point)"
    )


if __name__ == "__main__":
    main()
