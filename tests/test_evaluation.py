"""The one compiled evaluation of a closed-loop run against its plain numpy twin
(``reference_evaluation.py``): every metric and signal, on runs that complete, collide with an
obstacle or a wall (the run cut there or driven on), start against the walls, and end before
the lateral acceleration's moving average has a window."""

from __future__ import annotations

import math

import numpy as np
import pytest
import reference_evaluation as reference

from ackermann.cli.runner import compose
from ackermann.conf.assembly import build_simulation
from ackermann.core.evaluation import METRICS

RUNS = {
    "default course": ["obstacles=shapes", "sim.duration=40"],
    "dense, slip plant, asymmetric": [
        "obstacles=dense",
        "plant=dynamic",
        "asymmetry=asymmetric",
        "sim.duration=40",
    ],
    "into an obstacle, cut there": [
        "asymmetry.steer_misalignment_deg=10",
        "controller.max_acceleration=0.3",
        "sim.duration=40",
    ],
    "into an obstacle, driven on": [
        "asymmetry.steer_misalignment_deg=10",
        "controller.max_acceleration=0.3",
        "sim.duration=40",
        "scenario.stop_at_collision=false",
    ],
    "against the walls": [
        "scenario.initial_offset=2.0",
        "seed=3",
        "sim.duration=30",
        "scenario.stop_at_collision=false",
    ],
    "shorter than the moving average": ["sim.duration=0.3"],
}


@pytest.mark.parametrize("name", sorted(RUNS))
def test_the_compiled_evaluation_is_the_numpy_one(name):
    e = build_simulation(compose("simulate", RUNS[name])).experiment
    assert e is not None
    result = e.run()
    # the twin reads the whole run (the result's own is cut at a contact that ends it)
    from ackermann.core.closed_loop import run_closed_loop

    whole = run_closed_loop(
        e.plant,
        e.law,
        e.initial_state(),
        e.references(),
        compensation=e.compensation,
        network=e.network,
        sensors=e.sensors,
        seed=e.seed,
        predictor=e.predictor,
        estimator=e.estimator,
    )
    want, signals = reference.evaluate(whole, e.reference, e.obstacle_map, e.robot, e.scenario)
    for metric in METRICS:
        got, expected = result.metrics[metric], want[metric]
        if isinstance(expected, float) and math.isnan(expected):
            assert math.isnan(got), metric
        elif isinstance(expected, (bool, int)) or not math.isfinite(expected):
            assert got == expected, metric
        else:  # the sums run in another order
            assert got == pytest.approx(expected, rel=1e-12, abs=1e-15), metric
    for key, values in signals.items():
        np.testing.assert_allclose(getattr(result, key), values, rtol=1e-12, atol=1e-15)
    if "cut" in name:
        assert result.metrics["outcome"] == "collided" and result.metrics["collisions"] == 1
    if "walls" in name or "driven on" in name:
        assert result.metrics["collisions"] >= 1  # the case is there to see


def test_the_numpy_twin_counts_contacts_as_events():
    assert reference.count_contacts(np.array([0.2, 0.1, -0.01, -0.02, 0.05, -0.01, 0.1])) == 2
    assert reference.count_contacts(np.array([-0.1, 0.2])) == 1
    assert reference.count_contacts(np.array([0.3, 0.2])) == 0
