"""How far the golden closed loops move between CPUs: the spread that sizes the tolerance of
``tests/test_golden.py`` off the recording CPU.

Numba compiles the kernels for the CPU it runs on (``NUMBA_CPU_NAME``, default the host's), and
a different instruction set contracts other multiply-adds into FMAs or orders other reductions,
so the last bits of a step differ and the closed loop carries them on. This script runs every
golden case once per compile target in its own process (and numba cache), then reports, per
metric, the largest relative difference between any two targets and the recorded file (itself
made on another CPU), and the largest difference of the final state.

Run: python benchmarks/golden_spread.py [--targets host,generic,x86-64-v2,x86-64-v3]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = ROOT / "tests" / "data" / "closed_loop_golden.json"

WORKER = r"""
import json, sys
sys.path.insert(0, sys.argv[2])
from presets import experiment
out = {}
for overrides in json.loads(sys.argv[1]):
    result = experiment(overrides.split()).run()
    out[overrides] = {"metrics": {k: float(v) for k, v in result.metrics.items()
                                  if isinstance(v, float) and k != "sim_time"},
                      "final_state": [float(v) for v in result.run.states[-1, 0]]}
print(json.dumps(out))
"""


def run_target(target: str, cases: list[str]) -> dict:
    env = dict(os.environ)
    with tempfile.TemporaryDirectory() as cache:
        env["NUMBA_CACHE_DIR"] = cache
        if target != "host":
            env["NUMBA_CPU_NAME"] = target
            env["NUMBA_CPU_FEATURES"] = ""
        done = subprocess.run(
            [sys.executable, "-c", WORKER, json.dumps(cases), str(ROOT / "benchmarks")],
            env=env,
            capture_output=True,
            text=True,
            check=True,
        )
    return json.loads(done.stdout)


def rel(a: float, b: float) -> float:
    if math.isnan(a) and math.isnan(b):
        return 0.0
    return abs(a - b) / max(abs(a), abs(b), 1e-300)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--targets", default="host,generic,x86-64-v2,x86-64-v3")
    args = parser.parse_args()
    golden = json.loads(GOLDEN.read_text())
    cases = sorted(golden["runs"])
    samples = {
        "recorded": {
            c: {
                "metrics": {
                    k: float(v)
                    for k, v in r["metrics"].items()
                    if isinstance(v, str) and k != "outcome"
                },
                "final_state": [float(v) for v in r["final_state"]]
                if "final_state" in r
                else [float(v) for v in r["fingerprints"]["states"]["last"]],
            }
            for c, r in golden["runs"].items()
        }
    }
    for target in args.targets.split(","):
        print(f"running {len(cases)} cases compiled for {target} ...", file=sys.stderr)
        samples[target] = run_target(target, cases)
    names = list(samples)
    worst: dict[str, tuple[float, str, str]] = {}
    by_pair: dict[str, tuple[float, str]] = {}
    for case in cases:
        for i, a in enumerate(names):
            for b in names[i + 1 :]:
                ma, mb = samples[a][case]["metrics"], samples[b][case]["metrics"]
                for key in ma:
                    d = rel(ma[key], mb[key])
                    if d > worst.get(key, (-1.0, "", ""))[0]:
                        worst[key] = (d, case, f"{a} vs {b}")
                    if d > by_pair.get(f"{a} vs {b}", (-1.0, ""))[0]:
                        by_pair[f"{a} vs {b}"] = (d, key)
                fa, fb = samples[a][case]["final_state"], samples[b][case]["final_state"]
                d = max(abs(x - y) for x, y in zip(fa, fb, strict=True))
                if d > worst.get("final_state (abs)", (-1.0, "", ""))[0]:
                    worst["final_state (abs)"] = (d, case, f"{a} vs {b}")
    print("| quantity | largest relative difference | case | between |\n|---|---|---|---|")
    for key, (d, case, pair) in sorted(worst.items(), key=lambda kv: -kv[1][0]):
        print(f"| {key} | {d:.2e} | {case} | {pair} |")
    print("\n| between | largest relative difference of a metric | metric |\n|---|---|---|")
    for pair, (d, key) in sorted(by_pair.items(), key=lambda kv: -kv[1][0]):
        print(f"| {pair} | {d:.2e} | {key} |")


if __name__ == "__main__":
    main()
