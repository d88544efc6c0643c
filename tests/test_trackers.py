"""The tracker slot: pure pursuit, Stanley, LQR and MPPI against their textbook behaviour (pure
pursuit's rear axle on a circle, Stanley's exponential approach, LQR's linear closed loop,
MPPI's CG on the path it optimises for),
mirror symmetry on the symmetric robot, both shipped maps without collision, the same numbers
in a population as alone, and their keys checked where they are made."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from conftest import make_plant, mirror
from scipy.linalg import expm

from ackermann.cli.runner import compose
from ackermann.conf.assembly import build_simulation
from ackermann.core.closed_loop import run_closed_loop
from ackermann.core.controller import ControllerGains, TrackingLaw
from ackermann.core.params import ParameterError, RobotParams
from ackermann.core.population import run_population
from ackermann.core.trackers import SETTINGS, TRACKERS, lqr
from ackermann.core.trackers.gains import G_TRACKER, G_TRACKER_PARAMS

PATH_TRACKERS = ("pure_pursuit", "stanley", "lqr", "mppi")
ROBOT = RobotParams()
LR = ROBOT.wheelbase * ROBOT.distance_ratio  # [m] CG to rear axle
LF = ROBOT.wheelbase - LR


def law(tracker: str, **keys) -> TrackingLaw:
    params = keys.pop("params", {})
    gains = ControllerGains(tracker=tracker, params=params, **keys)
    return TrackingLaw.design(ROBOT, gains, dt=0.01)


def straight(t: np.ndarray, v: float = 0.6) -> np.ndarray:
    return np.column_stack([v * t, 0 * t, v + 0 * t, 0 * t, 0 * t, 0 * t])


def circle(t: np.ndarray, radius: float = 2.0, v: float = 0.6) -> np.ndarray:
    w = v / radius
    return np.column_stack(
        [
            radius * np.sin(w * t),
            radius * (1 - np.cos(w * t)),
            v * np.cos(w * t),
            v * np.sin(w * t),
            -v * w * np.sin(w * t),
            v * w * np.cos(w * t),
        ]
    )


def run(tracker_law: TrackingLaw, refs: np.ndarray, kind: str = "kinematic", **initial):
    plant = make_plant(kind)
    x0 = plant.initial_state(1, **initial)
    return plant, run_closed_loop(plant, tracker_law, x0, refs[None])


def test_pure_pursuit_puts_the_rear_axle_on_a_circle_and_the_cg_outside_it():
    radius = 2.0
    t = 0.01 * np.arange(4001)
    _, r = run(law("pure_pursuit"), circle(t, radius), v_x=0.6)
    x, y, psi = r.state("x")[:, 0], r.state("y")[:, 0], r.state("psi")[:, 0]
    late = slice(2000, 3500)  # 20 to 35 s: settled, the path's end still beyond the look-ahead
    rear = np.hypot(x - LR * np.cos(psi), y - LR * np.sin(psi) - radius)
    cg = np.hypot(x, y - radius)
    # the arc through two points of a circle, tangent at one of them, is that circle
    assert np.abs(rear[late] - radius).max() < 1e-6
    offset = math.sqrt(radius**2 + LR**2) - radius  # 4.9 mm: the steady offset of the CG
    assert np.abs(cg[late] - radius - offset).max() < 1e-6


def test_stanley_approaches_a_straight_line_at_its_gain():
    gain, soft, v = 1.0, 0.3, 0.6
    t = 0.01 * np.arange(801)
    tracker = law("stanley", k_steer=60.0, params={"gain": gain, "softening": soft})
    _, r = run(tracker, straight(t, v), y=0.02, v_x=v)
    psi = r.state("psi")[:, 0]
    front = r.state("y")[:, 0] + LF * np.sin(psi)
    # e' = -V sin(atan(k e / (k_soft + V))) ~ -k V / (k_soft + V) e: between 1/2 and 1/20 of
    # the start the logarithm falls at that rate (the angle loop's and the servo's lags are
    # a few hundredths of a second)
    rate = gain * v / (soft + v)
    start = np.argmax(front < 0.01)
    stop = np.argmax(front < 0.001)
    fitted = np.polyfit(t[start:stop], np.log(front[start:stop]), 1)[0]
    assert fitted == pytest.approx(-rate, rel=0.02)
    assert front.min() > -0.02 * 0.05  # no overshoot beyond 5% of the offset


def test_lqr_follows_its_linear_closed_loop_on_a_straight_line():
    tracker = law("lqr")
    block = tracker.packed_gains[G_TRACKER_PARAMS:]
    speeds = block[lqr.LQ_SPEEDS : lqr.LQ_GAINS]
    v = float(speeds[8])  # a designed speed (no interpolation between gains)
    k = block[lqr.LQ_GAINS + 4 * 8 : lqr.LQ_GAINS + 4 * 9]
    t = 0.01 * np.arange(301)
    _, r = run(tracker, straight(t, v), y=0.01, v_x=v)
    # the discrete closed loop x+ = (Ad - Bd K) x of the linear model (module doc)
    a, b = lqr.linear_model(tracker.nominal, v)
    m = np.zeros((5, 5))
    m[:4, :4], m[:4, 4] = a * 0.01, b * 0.01
    phi = expm(m)
    closed = phi[:4, :4] - np.outer(phi[:4, 4], k)
    x = np.array([0.01, 0.0, 0.0, 0.0])
    linear = [x[0]]
    for _ in range(300):
        x = closed @ x
        linear.append(x[0])
    assert np.abs(r.state("y")[:, 0] - np.array(linear)).max() < 1e-4 * 0.01
    assert abs(r.state("y")[-1, 0]) < 1e-4


def test_mppi_brings_the_cg_onto_a_line_and_a_circle():
    t = 0.01 * np.arange(1001)
    _, r = run(law("mppi"), straight(t), y=0.02, v_x=0.6)
    y = r.state("y")[:, 0]
    assert np.abs(y[500:]).max() < 5e-4  # after 5 s
    assert y.min() > -0.2 * 0.02  # overshoot under a fifth of the offset
    # on a circle its model is the robot's but for the speed it holds over the horizon: the CG
    # itself settles on the path (pure pursuit's rear axle does, and its CG runs 4.9 mm out)
    t = 0.01 * np.arange(3001)
    _, r = run(law("mppi"), circle(t, 2.0), v_x=0.6)
    cg = np.hypot(r.state("x")[:, 0], r.state("y")[:, 0] - 2.0)
    assert np.abs(cg[2000:2800] - 2.0).max() < 1e-3


def test_mppi_with_the_predictor_steers_through_a_dead_time():
    """A 50-ms steering dead time, unknown to MPPI's own model, unsettles it on a circle; the
    dead-time predictor (the state at the command's arrival) gives back its dead-time-free
    accuracy: its sequence is optimised from the predicted state and carries on from there."""
    from ackermann.core.params import AsymmetryParams
    from ackermann.core.predictor import PredictorSettings

    t = 0.01 * np.arange(3001)
    refs = circle(t, 2.0)[None]
    errors = {}
    for name, dead_time, predictor in (
        ("none", 0.0, "none"),
        ("late", 0.05, "none"),
        ("predicted", 0.05, "known"),
    ):
        plant = make_plant("kinematic", AsymmetryParams(steer_dead_time=dead_time))
        r = run_closed_loop(
            plant,
            law("mppi"),
            plant.initial_state(1, v_x=0.6),
            refs,
            predictor=PredictorSettings(kind=predictor),
        )
        cg = np.hypot(r.state("x")[:, 0], r.state("y")[:, 0] - 2.0)
        errors[name] = np.abs(cg[2000:2800] - 2.0).max()
    assert errors["late"] > 20 * errors["none"]  # (16.7 mm against 0.16 mm)
    assert errors["predicted"] < 1.1 * errors["none"] + 1e-5


def test_mppi_is_reproducible_and_its_seed_draws_other_samples():
    t = 0.01 * np.arange(501)
    runs = [run(law("mppi", params={"seed": s}), circle(t), y=0.05, v_x=0.6)[1] for s in (0, 0, 1)]
    assert np.array_equal(runs[0].commands, runs[1].commands)
    assert not np.array_equal(runs[0].commands, runs[2].commands)
    # other samples, the same tracker: the paths agree to millimetres (the servo rates do not)
    assert np.abs(runs[0].states[..., :2] - runs[2].states[..., :2]).max() < 5e-3


def test_mppis_calls_within_a_step_do_not_compound():
    # the loop may ask a tracker again within a step (a predicted or corrected state): MPPI
    # starts each call of a step from the same base, so the same inputs give the same command
    from ackermann.core.trackers import command

    tracker = law("mppi")
    t = 0.01 * np.arange(301)
    refs = circle(t)
    state = np.array([0.0, 0.05, 0.0, 0.6, 0.0, 0.0])
    memory = np.zeros(128)
    args = (state, refs[10], refs, tracker.nominal, tracker.packed_gains, memory, np.nan)
    first = [command(*args, 10) for _ in range(3)]
    assert first[0] == first[1] == first[2]
    assert command(*args, 11) != first[0]  # the next step starts from this one's result


def test_a_known_model_designs_on_the_servo_its_commands_meet():
    # with controller.model=known the commands are inverted into a unit-gain servo with the
    # faster branch's lag: LQR designs on that servo, not on the branches' mean
    from ackermann.core.params import AsymmetryParams, GroundParams
    from ackermann.core.plant import pack_parameters

    asym = AsymmetryParams(steer_gain_right=0.5, steer_time_constant_right=0.05)
    p = pack_parameters(ROBOT, asym, GroundParams())
    _, b_known = lqr.linear_model(p, 1.0, known=True)
    _, b_mean = lqr.linear_model(p, 1.0)
    assert b_known[3] == pytest.approx(1.0 / ROBOT.steer_time_constant)
    assert b_mean[3] == pytest.approx(0.75 / (0.5 * (ROBOT.steer_time_constant + 0.05)))


@pytest.mark.parametrize("tracker", PATH_TRACKERS)
@pytest.mark.parametrize("kind", ["kinematic", "dynamic"])
def test_a_mirrored_path_gives_the_mirrored_run(tracker, kind):
    t = 0.01 * np.arange(1501)
    left = circle(t, 1.5)
    right = left * np.array([1, -1, 1, -1, 1, -1])
    plant, a = run(law(tracker), left, kind, y=-0.1, psi=0.2, v_x=0.3)
    _, b = run(law(tracker), right, kind, y=0.1, psi=-0.2, v_x=0.3)
    assert np.abs(a.states - mirror(plant, b.states)).max() < 1e-9
    assert np.abs(a.commands[..., 0] + b.commands[..., 0]).max() < 1e-9
    assert np.abs(a.commands[..., 1] - b.commands[..., 1]).max() < 1e-9


@pytest.mark.parametrize("tracker", PATH_TRACKERS)
@pytest.mark.parametrize("obstacles", ["shapes", "dense"])
def test_each_tracker_completes_the_shipped_maps(tracker, obstacles):
    setup = build_simulation(
        compose("simulate", [f"controller={tracker}", f"obstacles={obstacles}"])
    )
    assert setup.experiment is not None
    metrics = setup.experiment.run().metrics
    assert metrics["collisions"] == 0
    assert metrics["returned_home"]
    assert metrics["rms_error_steady"] < 0.03  # within 3 cm of the CG's reference


def test_a_tracker_in_a_population_gives_its_numbers_alone():
    overrides = ["sim.duration=40", "obstacles=shapes", "asymmetry=asymmetric"]
    experiments = [
        build_simulation(
            compose("simulate", [*overrides, f"controller={c}", f"seed={s}"])
        ).experiment
        for c, s in (
            ("pure_pursuit", 0),
            ("lqr", 1),
            ("stanley", 2),
            ("feedback_linearization", 3),
            ("mppi", 4),
        )
    ]
    population = run_population(experiments)
    for b, e in enumerate(experiments):
        alone = e.run().metrics
        for name in ("rms_error", "rms_error_steady", "max_error", "min_clearance"):
            assert population.metrics[name][b] == pytest.approx(alone[name], rel=1e-9)


def test_the_tracker_and_its_keys_are_checked_where_made():
    with pytest.raises(ParameterError, match="tracker must be one of flatness, pure_pursuit"):
        ControllerGains(tracker="mpc")
    with pytest.raises(
        ParameterError, match=r"params\.lookahead: unknown key|params\.lookahead unknown key"
    ):
        ControllerGains(tracker="pure_pursuit", params={"lookahead": 1.0})
    with pytest.raises(ParameterError, match=r"params\.gain must be in \(0, inf\)"):
        ControllerGains(tracker="stanley", params={"gain": -1.0})
    with pytest.raises(ParameterError, match=r"params\.samples must be even"):
        ControllerGains(tracker="mppi", params={"samples": 7})
    with pytest.raises(ParameterError, match=r"params\.horizon must be a whole number"):
        ControllerGains(tracker="mppi", params={"horizon": 2.5})
    with pytest.raises(ParameterError, match=r"params\.horizon must be in \[1, 63\]"):
        ControllerGains(tracker="mppi", params={"horizon": 1000})
    with pytest.raises(ParameterError, match=r"params\.search_time must be in \(0, 600\]"):
        ControllerGains(tracker="stanley", params={"search_time": 1e20})
    with pytest.raises(ParameterError, match=r"params\.q_lateral must be in"):
        ControllerGains(tracker="lqr", params={"q_lateral": 1e300})
    with pytest.raises(ParameterError, match="the flatness tracker has no params"):
        ControllerGains(params={"gain": 1.0})
    assert TRACKERS[0] == "flatness" and ControllerGains().tracker == "flatness"


def test_the_default_tracker_block_is_empty_and_a_path_trackers_is_not():
    flat = law("flatness").packed_gains
    assert not flat[G_TRACKER_PARAMS:].any()
    pursuit = law("pure_pursuit").packed_gains
    assert pursuit[G_TRACKER_PARAMS:].any()
    assert pursuit[G_TRACKER] == TRACKERS.index("pure_pursuit")
    assert np.array_equal(pursuit[:G_TRACKER], flat[:G_TRACKER])


@pytest.mark.parametrize("tracker", PATH_TRACKERS)
def test_a_trackers_preset_is_its_settings_defaults(tracker):
    # a library user's ControllerGains(tracker=...) gets the numbers the preset ships
    values = compose("simulate", [f"controller={tracker}"])
    params = dict(values.controller.params)
    assert params == dataclasses.asdict(SETTINGS[tracker]())
