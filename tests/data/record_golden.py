"""Re-record closed_loop_golden.json (only after a change meant to alter the numbers; say
which in the commit). Run: python tests/data/record_golden.py > /dev/null"""

from __future__ import annotations

import hashlib
import itertools
import json
import platform
import subprocess
import sys
from pathlib import Path

import numba
import numpy as np

from ackermann.cli.build import build_simulation
from ackermann.cli.runner import compose


def digest(a: np.ndarray | None) -> str | None:
    return (
        None if a is None else hashlib.sha256(np.ascontiguousarray(a, float).tobytes()).hexdigest()
    )


def configurations() -> list[list[str]]:
    maps, plants = ["shapes", "dense"], ["kinematic", "dynamic"]
    asymmetries = ["symmetric", "asymmetric", "paper"]
    kinds = ["none", "integral", "observer", "observer_integral", "oracle"]
    combos = [[f"obstacles={m}", f"plant={p}", f"asymmetry={a}", f"compensation={c}"]
              for m, p, a, c in itertools.product(maps, plants, asymmetries, kinds)]  # fmt: skip
    return combos + [
        ["obstacles=shapes", "plant=dynamic", "surface=table5", "friction=0.3", "seed=3",
         "asymmetry=asymmetric"],
        ["obstacles=dense", "robot=paper_literal", "asymmetry=asymmetric"],
        ["obstacles=shapes", "scenario.initial_offset=0.2", "scenario.initial_heading_offset=0.1",
         "seed=5", "compensation=observer_integral", "compensation.integral_gain=0.3"],
    ]  # fmt: skip


def main() -> None:
    runs = {}
    for overrides in configurations():
        result = build_simulation(compose("simulate", overrides)).experiment.run()  # type: ignore[union-attr]
        run = result.run
        runs[" ".join(overrides)] = {
            "metrics": {k: repr(v) if isinstance(v, float) else v
                        for k, v in result.metrics.items() if k != "sim_time"},
            "states": digest(run.states), "commands": digest(run.commands),
            "corrections": digest(run.corrections), "demand": digest(run.steer_demand),
            "estimates": digest(run.estimates),
            "final_state": [repr(float(v)) for v in run.states[-1, 0]],
        }  # fmt: skip
    commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True).stdout
    golden = {"recorded_with": {"commit": commit.strip(), "machine": platform.machine(),
                                "numpy": np.__version__, "numba": numba.__version__,
                                "python": platform.python_version()},
              "note": "closed-loop outputs of shipped configurations: metrics (repr, sim_time "
                      "left out) and sha256 digests of the float64 arrays",
              "runs": runs}  # fmt: skip
    path = Path(__file__).with_name("closed_loop_golden.json")
    sys.path.insert(0, str(Path(__file__).parents[1]))
    import test_golden  # noqa: PLC0415 (the extra cases are defined beside their tests)

    golden["extra"] = {"network": test_golden.extra_run("network"),
                       "hook": test_golden.extra_run("hook"),
                       "training_data": test_golden.extra_training_data()}  # fmt: skip
    path.write_text(json.dumps(golden, indent=1) + "\n")


if __name__ == "__main__":
    main()
