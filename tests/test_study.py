"""Study design and analysis (core): the draws stay in their ranges and keep their designs'
properties, Sobol' indices match those of functions whose variance splits analytically, and
the batching rule matches what a population shares."""

import importlib.util
import math

import numpy as np
import pytest

from ackermann.core.params import ParameterError
from ackermann.core.study import (
    METHODS,
    Dimension,
    batches,
    check_method,
    draw,
    points_drawn,
    quantiles,
    sensitivity_table,
    shards_of,
    sobol_indices,
)

needs_salib = pytest.mark.skipif(
    importlib.util.find_spec("SALib") is None, reason="the sensitivity extra (SALib)"
)


def test_the_keys_that_batch_and_those_that_split_groups():
    for key in (
        "friction",
        "seed",
        "robot.mass",
        "asymmetry.steer_dead_time",
        "surface.lateral_per_friction",
        "controller.kp",
        "scenario.initial_offset",
        "scenario.drive_voltage",
    ):
        assert batches(key), key
    for key in (
        "sim.dt",
        "sim.duration",
        "plant.kind",
        "planner.grid",
        "scenario.kind",
        "compensation.integral_gain",
        "obstacles.goal",
        "residual.path",
        "robot",
    ):
        assert not batches(key), key


def test_a_dimension_is_checked_where_it_is_made():
    with pytest.raises(ParameterError, match=r"friction needs an interval with low < high"):
        Dimension.interval("friction", 0.5, 0.5)
    with pytest.raises(ParameterError, match=r"robot.mass needs low > 0 for a log interval"):
        Dimension.interval("robot.mass", 0.0, 2.0, log=True)
    with pytest.raises(ParameterError, match=r"obstacles needs at least one option"):
        Dimension.choice("obstacles", ())
    with pytest.raises(ParameterError, match=r"method must be one of random, lhs, sobol"):
        check_method("halton", 16)
    with pytest.raises(ParameterError, match=r"samples must be >= 16 with method sobol"):
        check_method("sobol", 8)
    with pytest.raises(ParameterError, match=r"shard_size must be >= 1"):
        shards_of([1, 2], 0)


def test_values_stay_in_their_ranges_at_the_ends():
    top = np.nextafter(1.0, 0.0)
    dim = Dimension.interval("friction", 0.1, 0.3)  # a float range's ends hold after rounding
    assert dim.value(0.0) == 0.1 and dim.value(top) <= 0.3
    log = Dimension.interval("friction", 0.1, 1.5, log=True)
    assert log.value(0.0) == pytest.approx(0.1) and log.value(top) <= 1.5
    assert log.value(0.5) == pytest.approx(math.sqrt(0.1 * 1.5))  # the geometric mean
    whole = Dimension.interval("seed", 3, 5, integer=True)
    assert [whole.value(u) for u in (0.0, 0.34, 0.67, top)] == [3, 4, 5, 5]
    pick = Dimension.choice("obstacles", ("shapes", "dense"))
    assert [pick.value(u) for u in (0.0, 0.49, 0.5, top)] == ["shapes", "shapes", "dense", "dense"]


@needs_salib
@pytest.mark.parametrize("method", METHODS)
def test_a_draw_is_seeded_and_in_range(method):
    dims = [
        Dimension.interval("friction", 0.1, 0.9),
        Dimension.interval("seed", 0, 9, integer=True),
        Dimension.choice("obstacles", ("shapes", "dense")),
    ]
    rows = draw(dims, 16, method, seed=3)
    assert len(rows) == points_drawn(16, 3, method)
    assert rows == draw(dims, 16, method, seed=3) and rows != draw(dims, 16, method, seed=4)
    assert all(
        0.1 <= r[0] <= 0.9 and r[1] in range(10) and r[2] in ("shapes", "dense") for r in rows
    )


def test_a_latin_hypercube_puts_one_point_in_each_stratum():
    u = quantiles(50, 3, "lhs", seed=1, names=["a", "b", "c"])
    for j in range(3):  # each key's 50 strata of width 1/50 hold one point each
        assert sorted(np.floor(u[:, j] * 50).astype(int)) == list(range(50))


@needs_salib
def test_sobol_indices_of_an_additive_function_split_its_variance_analytically():
    """y = 2 x1 + x2 with x1, x2 uniform on [0, 1) and x3 unused: var = (4 + 1)/12, so
    S1 = ST = (0.8, 0.2, 0)."""
    names = ["x1", "x2", "x3"]
    u = quantiles(1024, 3, "sobol", seed=0, names=names)
    found = sobol_indices(names, 2.0 * u[:, 0] + u[:, 1], seed=0)
    np.testing.assert_allclose(found["S1"], [0.8, 0.2, 0.0], atol=0.03)
    np.testing.assert_allclose(found["ST"], [0.8, 0.2, 0.0], atol=0.03)
    assert np.all(found["S1_conf"][:2] > 0) and np.all(found["S1_conf"] < 0.1)  # x3: exactly 0


@needs_salib
def test_sobol_indices_see_an_interaction_only_in_the_total_index():
    """y = x1 x2 with x1, x2 uniform on [-1, 1): no first-order effect (each mean is 0), all
    the variance in the interaction: S1 = (0, 0), ST = (1, 1)."""
    names = ["x1", "x2"]
    u = quantiles(2048, 2, "sobol", seed=0, names=names)
    found = sobol_indices(names, (2 * u[:, 0] - 1) * (2 * u[:, 1] - 1), seed=0)
    np.testing.assert_allclose(found["S1"], [0.0, 0.0], atol=0.05)
    np.testing.assert_allclose(found["ST"], [1.0, 1.0], atol=0.05)


@needs_salib
def test_the_sensitivity_table_says_why_a_metric_has_no_indices():
    names = ["x1", "x2"]
    u = quantiles(16, 2, "sobol", seed=0, names=names)
    y = list(u[:, 0])
    table = sensitivity_table(
        names, {"ok": y, "flat": [1.0] * len(y), "failed": [None, *y[1:]]}, 16, seed=0
    )
    notes = dict(zip(table["metric"], table["note"], strict=True))
    assert notes["ok"] == "" and "no variance" in notes["flat"]
    assert "1 points failed" in notes["failed"]
    st = dict(zip(zip(table["metric"], table["parameter"], strict=True), table["ST"], strict=True))
    assert st[("ok", "x1")] > 0.5 and math.isnan(st[("flat", "x1")])
    few = sensitivity_table(names, {"ok": y}, 8, seed=0)
    assert "too few" in few["note"][0] and math.isnan(few["S1"][0])


def test_shards_cut_a_batch_in_order():
    assert shards_of(list(range(5)), 2) == [[0, 1], [2, 3], [4]]
    assert shards_of([], 3) == []
