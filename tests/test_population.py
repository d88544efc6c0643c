"""Populations: a robot in a compiled batch gives the metrics it gives run alone (relative
difference <= 1e-9), whatever else is in the batch and however many threads run it; a robot
that diverges is marked and stops alone."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ackermann.cli.runner import compose
from ackermann.conf.assembly import build_simulation
from ackermann.core.evaluation import BOOLEAN_METRICS, INTEGER_METRICS, METRICS
from ackermann.core.experiment import ClosedLoopExperiment
from ackermann.core.population import run_population


def _experiment(*overrides: str) -> ClosedLoopExperiment:
    setup = build_simulation(compose("simulate", ["sim.duration=40", *overrides]))
    assert setup.experiment is not None
    return setup.experiment


def _assert_same(population_metrics: dict, b: int, alone: dict) -> None:
    assert population_metrics["outcome"][b] == alone["outcome"]
    for name in METRICS:
        got, want = population_metrics[name][b], alone[name]
        if name in INTEGER_METRICS or name in BOOLEAN_METRICS:
            assert got == want, name
        elif np.isnan(want):
            assert np.isnan(got), name
        elif want == 0 or not np.isfinite(want):
            assert got == want, name
        else:
            assert abs(got - want) <= 1e-9 * abs(want), (name, got, want)


GROUPS = {
    "kinematic": ["obstacles=dense"],
    "dynamic, table5 surface": ["obstacles=dense", "plant=dynamic", "surface=table5"],
    "dynamic, observer and integral": [
        "obstacles=shapes",
        "plant=dynamic",
        "compensation=observer_integral",
    ],
    "kinematic, oracle, asymmetric": [
        "obstacles=shapes",
        "compensation=oracle",
        "asymmetry=asymmetric",
    ],
}
POINTS = [
    [],
    ["friction=0.3", "seed=4"],
    ["robot.mass=1.6", "controller.kp=2.0"],
    ["scenario.initial_offset=0.2", "scenario.initial_heading_offset=0.2", "seed=2"],
    ["asymmetry.steer_misalignment_deg=1.0", "asymmetry.rear_stiffness_right=0.7"],
    # a 10-degree offset and a law held to 0.3 m/s^2: it hits an obstacle
    ["asymmetry.steer_misalignment_deg=10", "controller.max_acceleration=0.3"],
    [
        "asymmetry.steer_misalignment_deg=10",
        "controller.max_acceleration=0.3",
        "scenario.stop_at_collision=false",
    ],
]


@pytest.mark.parametrize("group", sorted(GROUPS))
def test_a_robot_in_a_population_gives_its_metrics_run_alone(group):
    experiments = [_experiment(*GROUPS[group], *point) for point in POINTS]
    # robots that share a course share one reference
    assert len({id(e.reference) for e in experiments}) == 1
    population = run_population(experiments)
    assert not population.diverged.any()
    for b, e in enumerate(experiments):
        result = e.run()
        _assert_same(population.metrics, b, result.metrics)
        assert np.array_equal(population.final_states[b], result.run.states[-1, 0])


def test_threads_change_nothing():
    experiments = [
        _experiment("obstacles=dense", "plant=dynamic", f"seed={s}", f"friction={mu}")
        for s, mu in ((0, 0.2), (1, 0.5), (2, 0.8), (3, 0.9))
    ]
    one = run_population(experiments, threads=1)
    two = run_population(experiments, threads=2)
    assert np.array_equal(one.final_states, two.final_states)
    for name in METRICS:
        assert np.array_equal(one.metrics[name], two.metrics[name], equal_nan=True), name


def test_a_diverging_robot_is_marked_and_stops_alone():
    experiments = [_experiment("obstacles=dense", f"seed={s}") for s in range(3)]
    broken = experiments[1].plant.params.copy()
    broken[0, 5] = np.nan  # its mass (dyn.P_MASS): the state turns NaN at the first step
    broken.flags.writeable = False
    plant = dataclasses.replace(experiments[1].plant, params=broken)
    experiments[1] = dataclasses.replace(experiments[1], plant=plant)
    population = run_population(experiments)
    assert list(population.diverged) == [False, True, False]
    assert population.diverged_at[1] == pytest.approx(0.01)
    assert np.isnan(population.metrics["rms_error"][1])
    assert population.metrics["collisions"][1] == -1
    _assert_same(population.metrics, 2, experiments[2].run().metrics)


def test_a_population_shares_its_structure():
    a = _experiment("obstacles=dense")
    with pytest.raises(ValueError, match="shares its plant kind"):
        run_population([a, _experiment("obstacles=dense", "plant=dynamic")])
    with pytest.raises(ValueError, match="shares its obstacle map"):
        run_population([a, _experiment("obstacles=shapes")])
    with pytest.raises(ValueError, match="steering dead time"):
        run_population([a, _experiment("obstacles=dense", "asymmetry=asymmetric")])


def test_the_residual_network_in_a_population():
    from ackermann.core.compensation import Compensation
    from ackermann.core.residual import FEATURE_SETS, Network

    names = FEATURE_SETS["extended"]
    rng = np.random.default_rng(5)
    layers = [
        (rng.normal(0, 0.3, (8, len(names))), rng.normal(0, 0.1, 8)),
        (rng.normal(0, 1, (4, 8)), rng.normal(0, 1, 4)),
    ]
    net = Network(
        names,
        layers,
        False,
        np.zeros(len(names)),
        np.full(len(names), 2.0),
        np.zeros(4),
        np.array([1e-4, 1e-4, 2e-4, 1e-4]),
    )
    comp = Compensation(source="network", integral_gain=0.3)
    bases = [
        _experiment(
            "obstacles=shapes", "asymmetry=asymmetric", f"seed={s}", "scenario.initial_offset=0.1"
        )
        for s in range(3)
    ]
    experiments = [dataclasses.replace(e, compensation=comp, network=net) for e in bases]
    population = run_population(experiments)
    for b, e in enumerate(experiments):
        result = e.run()
        assert np.abs(result.run.corrections).max() > 1e-3  # the network acted
        _assert_same(population.metrics, b, result.metrics)


def _course(obstacles: list, bounds: list | None = None) -> ClosedLoopExperiment:
    from ackermann.core.experiment import MapSpec, SimSettings

    spec = MapSpec(start=[0.0, 0.0], goal=[6.0, 0.0], obstacles=obstacles, bounds=bounds)
    return ClosedLoopExperiment.create(spec, sim=SimSettings(duration=30.0))


def test_robots_on_other_maps_are_refused():
    circle = {"type": "circle", "center": [3.0, 0.0], "radius": 0.4}
    moved = dict(circle, center=[3.0, 1.5])
    with pytest.raises(ValueError, match="shares its obstacle map"):
        run_population([_course([circle]), _course([moved])])  # same name, count, start, goal
    with pytest.raises(ValueError, match="shares its obstacle map"):
        run_population([_course([circle]), _course([circle], bounds=[-2.0, -4.0, 12.0, 4.0])])
    a = _course([circle])
    with pytest.raises(ValueError, match="one robot per experiment"):
        run_population([dataclasses.replace(a, plant=a.plant.stack([a.plant]))])


def test_walls_and_short_runs_give_the_single_run_metrics():
    """Robots started up to 2 m off the start, some against the arena walls (collisions there
    counted), and a run shorter than the 0.5-s moving average of a_lat_oscillation."""
    walls = [
        _experiment(
            "obstacles=shapes", "sim.duration=30", "scenario.initial_offset=2.0", f"seed={s}"
        )
        for s in range(6)
    ]
    population = run_population(walls)
    hits = []
    for b, e in enumerate(walls):
        alone = e.run().metrics
        _assert_same(population.metrics, b, alone)
        hits.append(alone["collisions"])
    assert sum(hits) > 0  # some did touch
    short = [_experiment("obstacles=shapes", "sim.duration=0.3", f"seed={s}") for s in range(2)]
    population = run_population(short)
    for b, e in enumerate(short):
        _assert_same(population.metrics, b, e.run().metrics)


@pytest.mark.parametrize("kind", ["kinematic", "dynamic"])
def test_a_turn_test_in_a_population_gives_its_radii_run_alone(kind):
    from ackermann.core.params import AsymmetryParams, GroundParams, RobotParams
    from ackermann.core.plant import Plant
    from ackermann.core.population import run_turn_tests
    from ackermann.core.scenarios import TurnTest, run_turn_test

    rng = np.random.default_rng(5)
    plants, tests = [], []
    for _ in range(12):
        asym = AsymmetryParams(
            rear_stiffness_right=rng.uniform(0.6, 1.0),
            steer_dead_time=0.05,
            steer_misalignment_deg=rng.uniform(-2, 2),
        )
        plants.append(
            Plant.create(
                RobotParams(mass=rng.uniform(1.2, 2.0)),
                asym,
                GroundParams(rng.uniform(0.2, 0.9)),
                kind=kind,
                dt=0.01,
            )
        )
        tests.append(
            TurnTest(
                drive_voltage=rng.uniform(3, 5),
                steer_duration=rng.uniform(0.2, 0.4),
                fit_start=rng.uniform(3, 5),
            )
        )
    x0 = plants[0].initial_state(1, v_x=0.5)
    turns = run_turn_tests(plants, tests, duration=8.0, initial=x0, threads=2)
    assert not turns.diverged.any()
    for b, (plant, test) in enumerate(zip(plants, tests, strict=True)):
        alone = run_turn_test(plant, test, duration=8.0, initial=x0)
        for got, want in (
            (turns.radius_left[b], alone.radius_left),
            (turns.radius_right[b], alone.radius_right),
        ):
            assert abs(got - want) <= 1e-9 * want
        assert abs(turns.radius_asymmetry[b] - alone.radius_asymmetry) <= 1e-9
    one = run_turn_tests(plants, tests, duration=8.0, initial=x0, threads=1)
    np.testing.assert_array_equal(one.radius_left, turns.radius_left)  # threads change nothing
    with pytest.raises(ValueError, match="shares its plant kind"):
        other = "dynamic" if kind == "kinematic" else "kinematic"
        run_turn_tests(
            [plants[0], Plant.create(RobotParams(), AsymmetryParams(), GroundParams(), kind=other)],
            tests[:2],
            duration=8.0,
            initial=x0,
        )


def test_home_counts_only_after_the_goal():
    """returned_home needs goal_reached: with a goal tolerance the course never
    meets, the robot still ends at the start, yet has not returned from the goal. Run alone
    and in a population alike."""
    tight = _experiment("obstacles=shapes", "sim.duration=60", "scenario.goal_tolerance=0.0001")
    usual = _experiment("obstacles=shapes", "sim.duration=60")
    alone = tight.run().metrics
    assert not alone["goal_reached"] and not alone["returned_home"]
    assert alone["final_error"] < 0.3  # it did end at the start
    assert usual.run().metrics["returned_home"]
    population = run_population([tight, usual])
    assert list(population.metrics["returned_home"]) == [False, True]
    assert list(population.metrics["goal_reached"]) == [False, True]
