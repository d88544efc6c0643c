"""Regression against recorded outputs: the one compiled closed loop gives, bit for bit, what
the code before it gave (three loops: plain, compensated, hook) on the shipped configurations.

``data/closed_loop_golden.json`` was recorded at the commit it names, through the CLI's config
composition and builders. Where this machine's platform (CPU architecture, numpy, numba) is
the recording one, states, commands, corrections, steering demands and estimates must hash
alike and the metrics be equal; elsewhere a different libm may move the last bits, and the
metrics are compared to 1e-9 instead.
"""

from __future__ import annotations

import hashlib
import json
import math
import platform
from pathlib import Path

import numba
import numpy as np
import pytest

from ackermann.cli.build import build_simulation
from ackermann.cli.runner import compose

GOLDEN = json.loads((Path(__file__).parent / "data" / "closed_loop_golden.json").read_text())
RECORDED = GOLDEN["recorded_with"]
SAME_PLATFORM = (platform.machine(), np.__version__, numba.__version__) == (
    RECORDED["machine"], RECORDED["numpy"], RECORDED["numba"])  # fmt: skip


def _digest(a: np.ndarray | None) -> str | None:
    if a is None:
        return None
    return hashlib.sha256(np.ascontiguousarray(a, dtype=float).tobytes()).hexdigest()


@pytest.mark.parametrize("overrides", sorted(GOLDEN["runs"]))
def test_shipped_configuration_gives_the_recorded_run(overrides):
    want = GOLDEN["runs"][overrides]
    setup = build_simulation(compose("simulate", overrides.split()))
    assert setup.experiment is not None
    result = setup.experiment.run()
    got = {k: v for k, v in result.metrics.items() if k != "sim_time"}
    assert set(got) == set(want["metrics"])
    run = result.run
    if SAME_PLATFORM:
        assert {k: repr(v) if isinstance(v, float) else v for k, v in got.items()} == want[
            "metrics"]  # fmt: skip
        assert _digest(run.states) == want["states"]
        assert _digest(run.commands) == want["commands"]
        assert _digest(run.corrections) == want["corrections"]
        assert _digest(run.steer_demand) == want["demand"]
        assert _digest(run.estimates) == want["estimates"]
    else:
        for key, value in want["metrics"].items():
            if isinstance(value, str):
                assert math.isclose(got[key], float(value), rel_tol=1e-9, abs_tol=1e-12), key
            else:
                assert got[key] == value, key
