"""Standard manoeuvres: each against its physics (the no-slip plant's exact relations, the
linear single-track model's understeer gradient, the cone track's hand-computed geometry),
mirror symmetry on the symmetric robot, the signs an asymmetry gives, and the command line
(files, one-line refusals, sweeps and populations)."""

from __future__ import annotations

import csv
import dataclasses
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import ASYMMETRIC, make_plant, the_sweep_dir
from typer.testing import CliRunner

from ackermann.cli.app import app
from ackermann.cli.batch_plan import SCENARIOS
from ackermann.cli.runner import OPEN_LOOP
from ackermann.conf.assembly import OPEN_LOOP as BUILT_OPEN_LOOP
from ackermann.conf.assembly import SCENARIO_KINDS
from ackermann.core.experiment import ClosedLoopExperiment, SimSettings
from ackermann.core.manoeuvres import (
    MANOEUVRES,
    ConstantRadius,
    DoubleLaneChange,
    Signals,
    SineWithDwell,
    StepSteer,
    asymmetry_index,
    metric_columns,
    run_closed,
    run_open,
)
from ackermann.core.params import AsymmetryParams, ParameterError, RobotParams
from ackermann.core.scenarios import ClosedLoop

runner = CliRunner()
ROBOT = RobotParams()


def _open(manoeuvre, duration, kind="kinematic", asymmetry=None, v_x=0.5):
    plant = make_plant(kind, asymmetry)
    return run_open(
        manoeuvre, plant, ROBOT, duration=duration, initial=plant.initial_state(1, v_x=v_x)
    )


def _closed(manoeuvre, duration, kind="kinematic", asymmetry=None, gains=None):
    experiments = []
    for side in (1, -1):
        reference = manoeuvre.reference(ROBOT, 0.01, duration, side)
        experiments.append(
            ClosedLoopExperiment.create(
                manoeuvre.course(manoeuvre.name, ROBOT, side),
                robot=ROBOT,
                asymmetry=asymmetry,
                plant_kind=kind,
                sim=SimSettings(duration=duration, v_x0=manoeuvre.entry_speed),
                gains=gains,
                scenario=ClosedLoop(stop_at_collision=False),
                planning=lambda *_, reference=reference: reference,
            )
        )
    return run_closed(manoeuvre, experiments)


SHORT = {  # each manoeuvre, shortened where its keys allow, and its duration [s]
    "step_steer": (StepSteer(settle_time=0.5, steady_window=0.5), 2.0),
    "sine_with_dwell": (SineWithDwell(settle_time=0.5), 4.5),
    "constant_radius": (ConstantRadius(settle_time=2.0, end_speed=0.7), 10.0),
    "double_lane_change": (DoubleLaneChange(approach=0.5), 13.5),
}


def _run(name, kind="kinematic", asymmetry=None):
    manoeuvre, duration = SHORT[name]
    go = _closed if manoeuvre.loop == "closed" else _open
    return go(manoeuvre, duration, kind, asymmetry)


@pytest.mark.parametrize("kind", ["kinematic", "dynamic"])
@pytest.mark.parametrize("name", sorted(MANOEUVRES))
def test_the_symmetric_robot_gives_mirror_images(name, kind):
    """Left and mirrored right runs agree, so every asymmetry index is zero (to rounding)."""
    result = _run(name, kind)
    left, right = result.signals[0], result.signals[1].mirrored()
    for field in ("x", "y", "psi", "delta", "yaw_rate"):
        np.testing.assert_allclose(getattr(right, field), getattr(left, field), atol=1e-9)
    table = result.table()
    assert list(table) == metric_columns(result.manoeuvre)
    for metric in result.manoeuvre.METRICS:
        assert abs(table[f"{metric}_asymmetry"]) < 1e-6, metric


@pytest.mark.parametrize("name", sorted(MANOEUVRES))
def test_the_asymmetric_robot_shows_in_every_manoeuvre(name):
    """The asymmetric preset (slower, weaker right steering, a misalignment to the left)
    makes at least one headline metric differ between the sides by 5% or more."""
    result = _run(name, "kinematic", ASYMMETRIC)
    table = result.table()
    worst = max(abs(table[f"{m}_asymmetry"]) for m in result.manoeuvre.METRICS)
    assert worst > 0.05, table


def test_asymmetry_index():
    assert asymmetry_index(1.0, 1.0) == 0.0
    assert asymmetry_index(0.0, 0.0) == 0.0
    assert asymmetry_index(3.0, 1.0) == pytest.approx(1.0)  # (3 - 1) / 2
    assert asymmetry_index(1.0, 0.0) == pytest.approx(2.0)
    assert math.isnan(asymmetry_index(math.nan, 1.0))


# --- step steer -------------------------------------------------------------------------


def test_step_steer_on_the_no_slip_plant_turns_at_v_tan_delta_over_l():
    result = _open(StepSteer(), 6.0)
    s = result.signals[0]
    expected = s.v_x[-1] * math.tan(s.delta[-1]) / ROBOT.wheelbase
    assert result.metrics[0]["yaw_rate_steady"] == pytest.approx(expected, rel=2e-3)
    # the nominal servo meets the commanded ramp: delta reaches the step
    assert s.delta[-1] == pytest.approx(math.radians(10.0), rel=1e-3)
    # the yaw rate from the heading's differences is the model's own v tan(delta_w) / l
    # (away from the 44-ms ramp and the servo's lag after it, whose kinks central
    # differences smooth over)
    model = s.v_x * np.tan(s.delta) / ROBOT.wheelbase
    smooth = ((s.t < 1.95) | (s.t > 2.2)) & (s.t > s.t[0]) & (s.t < s.t[-1])
    np.testing.assert_allclose(s.yaw_rate[smooth], model[smooth], atol=1e-6)


def test_a_steering_dead_time_delays_the_response_by_itself():
    plain = _open(StepSteer(), 6.0)
    late = _open(StepSteer(), 6.0, asymmetry=AsymmetryParams(steer_dead_time=0.05))
    for side in (0, 1):
        shift = late.metrics[side]["response_time"] - plain.metrics[side]["response_time"]
        assert shift == pytest.approx(0.05, abs=2e-3)
        assert late.metrics[side]["rise_time"] == pytest.approx(
            plain.metrics[side]["rise_time"], abs=2e-3
        )


def test_a_slower_weaker_right_servo_responds_later_and_turns_less():
    asymmetry = AsymmetryParams(
        steer_time_constant_left=0.01,
        steer_time_constant_right=0.05,
        steer_gain_left=1.0,
        steer_gain_right=0.85,
    )
    result = _open(StepSteer(), 6.0, asymmetry=asymmetry)
    left, right = result.metrics
    assert right["response_time"] > left["response_time"]
    # the open-loop steering angle ends at the gain times the commanded step (to the
    # servo's smooth blend of its branches as the rate returns to zero: 0.1%)
    final = result.signals[1].mirrored().delta[-1] / result.signals[0].delta[-1]
    assert final == pytest.approx(0.85, rel=2e-3)
    assert right["yaw_rate_steady"] < left["yaw_rate_steady"]


def test_step_steer_refuses_what_the_robot_cannot_do():
    with pytest.raises(ParameterError, match="steer_rate_command"):
        StepSteer(steer_rate_command=6.0).check(ROBOT, 6.0, 0.01)
    with pytest.raises(ParameterError, match="duration"):
        StepSteer().check(ROBOT, 2.5, 0.01)
    with pytest.raises(ParameterError, match="steer_angle_deg"):
        StepSteer(steer_angle_deg=0.0)


# --- sine with dwell --------------------------------------------------------------------


def test_sine_with_dwell_profile_and_its_no_slip_yaw_rate():
    m = SineWithDwell()
    t = np.array([2.0, 2.0 + 0.25 / 0.7, 2.0 + 0.75 / 0.7 + 0.25, m.completion, 7.0])
    a = math.radians(15.0)
    np.testing.assert_allclose(m.angle(t), [0.0, a, -a, 0.0, 0.0], atol=1e-12)
    result = _open(m, 7.0)
    metrics = result.metrics[0]
    # the no-slip robot's yaw follows its steering: straight again after the completion
    assert abs(metrics["yaw_rate_ratio_early"]) < 1e-3
    assert abs(metrics["yaw_rate_ratio_late"]) < 1e-3
    assert metrics["lateral_displacement"] > 0.0  # toward the first steer
    assert metrics["yaw_rate_peak"] > 0.0


def test_a_misaligned_robot_comes_out_of_the_reversal_turning_left():
    """Wheels misaligned to the left: after either run the robot still turns left, so the
    left-first run's dwell (to the right) yaws less and the right-first one's more."""
    result = _open(SineWithDwell(), 7.0, asymmetry=AsymmetryParams(steer_misalignment_deg=1.5))
    left, right = result.metrics
    assert left["yaw_rate_peak"] < right["yaw_rate_peak"]
    raw_left, raw_right = result.signals[0].yaw_rate[-1], result.signals[1].yaw_rate[-1]
    assert raw_left > 0.0 and raw_right > 0.0  # both turn left at the end (unmirrored)


# --- constant radius --------------------------------------------------------------------


def test_constant_radius_on_the_no_slip_plant_has_no_understeer():
    m = ConstantRadius(settle_time=3.0, end_speed=0.9)
    result = _closed(m, 20.0, asymmetry=AsymmetryParams(steer_misalignment_deg=1.5))
    geometric = math.degrees(math.atan(ROBOT.wheelbase / math.sqrt(1.0 - ROBOT.rear_distance**2)))
    left, right = result.metrics
    for side in (left, right):
        assert abs(side["understeer_gradient"]) < 1e-3
    # the servo's angle is the wheels' less the misalignment (mirrored: plus, to the right)
    assert left["steer_offset"] == pytest.approx(-1.5, abs=2e-3)
    assert right["steer_offset"] == pytest.approx(1.5, abs=2e-3)
    assert left["steer_at_zero"] == pytest.approx(geometric - 1.5, abs=0.05)


def test_the_slip_plants_understeer_gradient_is_the_single_track_models():
    """K(R) = K_lin + c / R^2 (the finite steering angles' share): Richardson's
    extrapolation of R = 2 m and 3 m meets m / l (l_r / C_f - l_f / C_r)."""
    found = {}
    for radius, duration in ((2.0, 40.0), (3.0, 50.0)):
        m = ConstantRadius(
            radius=radius, end_speed=1.35, settle_time=5.0, fit_lateral_acceleration=0.6
        )
        found[radius] = _closed(m, duration, kind="dynamic").metrics[0]["understeer_gradient"]
    extrapolated = (9 * found[3.0] - 4 * found[2.0]) / 5
    lr, lf = ROBOT.rear_distance, ROBOT.front_distance
    linear = math.degrees(
        ROBOT.mass
        / ROBOT.wheelbase
        * (lr / ROBOT.front_cornering_stiffness - lf / (2 * ROBOT.rear_cornering_stiffness))
    )
    assert found[2.0] > found[3.0] > linear  # the correction falls with the radius
    assert extrapolated == pytest.approx(linear, rel=0.01)


def test_constant_radius_refuses_a_circle_too_tight():
    with pytest.raises(ParameterError, match="radius"):
        ConstantRadius(radius=0.3).check(ROBOT, 40.0, 0.01)


# --- double lane change -----------------------------------------------------------------


def test_the_cone_track_is_iso_3888_1_at_scale():
    m = DoubleLaneChange()
    lanes = m.lanes(ROBOT)
    w = ROBOT.track
    assert lanes[1][1] - lanes[1][0] == pytest.approx(1.1 * w + 0.025)
    assert lanes[3][1] - lanes[3][0] == pytest.approx(w + 0.1)
    assert lanes[5][1] - lanes[5][0] == pytest.approx(1.3 * w + 0.025)
    assert lanes[3][0] - lanes[1][0] == pytest.approx(0.35)  # the 3.5-m offset, scaled
    assert lanes[5][0] == lanes[1][0]
    assert m.length == pytest.approx(12.5)
    cones = m.cones(ROBOT, 1)
    assert cones[:, 0].min() == 0.0 and cones[:, 0].max() == pytest.approx(12.5)
    np.testing.assert_allclose(m.cones(ROBOT, -1), cones * [1, -1])


def _along(m: DoubleLaneChange, y_of) -> Signals:
    """A robot driven along a given lateral path y(x) at 1 m/s (no run: signals alone)."""
    t = np.arange(0.0, 16.0, 0.01)
    x = t - m.approach
    y = y_of(x)
    psi = np.arctan(np.gradient(y, x))
    zero = np.zeros_like(t)
    return Signals(t, x + m.approach, y, psi, zero + 1.0, zero, zero, zero, zero, zero, zero,
                   zero, zero, zero)  # fmt: skip


def test_the_lane_centres_pass_and_a_straight_line_departs():
    m = DoubleLaneChange()
    on_centre = m.metrics(_along(m, lambda x: m.lateral(ROBOT, x)[0]), ROBOT)
    assert on_centre["cones_hit"] == 0 and on_centre["lane_departures"] == 0
    assert on_centre["passed"] == 1.0
    # straight ahead, the least clearance is the entry lane's: (1.1 W + 0.025 - W) / 2 less
    # the cone's radius; on the lane centres a little less (the footprint turns out of it)
    margin = (0.1 * ROBOT.track + 0.025) / 2 - m.cone_radius
    assert margin - 1e-3 < on_centre["min_cone_clearance"] < margin
    straight = m.metrics(_along(m, np.zeros_like), ROBOT)
    assert straight["min_cone_clearance"] == pytest.approx(margin, abs=1e-12)
    assert straight["cones_hit"] == 0 and straight["lane_departures"] == 1  # skips the side lane
    assert straight["passed"] == 0.0
    offset = m.metrics(_along(m, lambda x: m.lateral(ROBOT, x)[0] + 0.02), ROBOT)
    assert offset["cones_hit"] > 0 and offset["passed"] == 0.0


@pytest.mark.parametrize("kind", ["kinematic", "dynamic"])
def test_the_default_tracker_passes_the_lane_change_at_1_m_s(kind):
    result = _closed(DoubleLaneChange(), 16.0, kind)
    for side in result.metrics:
        assert side["passed"] == 1.0
        assert side["min_cone_clearance"] > 0.01


def test_the_lane_change_runs_with_any_tracker():
    from ackermann.core.controller import ControllerGains

    gains = dataclasses.replace(ControllerGains(), tracker="pure_pursuit")
    result = _closed(DoubleLaneChange(), 16.0, gains=gains)
    assert result.tracker == "pure_pursuit"
    assert all(np.isfinite(side["max_error"]) for side in result.metrics)


# --- the command line -------------------------------------------------------------------


def test_the_light_lists_match_the_assembly():
    assert set(OPEN_LOOP) == set(BUILT_OPEN_LOOP)
    assert set(SCENARIOS) == set(SCENARIO_KINDS)


@pytest.mark.parametrize("name", sorted(MANOEUVRES))
def test_simulate_writes_a_complete_manoeuvre_run(tmp_path, name):
    run_dir = tmp_path / name
    short = ["sim.duration=12"] if name == "constant_radius" else []  # (40 s by default)
    out = runner.invoke(
        app,
        [
            "simulate",
            f"scenario={name}",
            "asymmetry=asymmetric",
            *short,
            f"hydra.run.dir={run_dir}",
        ],
    )
    assert out.exit_code == 0, out.output
    for file in ("timeseries.csv", "metrics.csv", f"{name}.png", f"{name}.svg", "run.json"):
        assert (run_dir / file).is_file(), file
    metrics = pd.read_csv(run_dir / "metrics.csv")
    columns = metric_columns(MANOEUVRES[name])
    assert list(metrics.columns[: len(columns)]) == columns
    assert metrics.scenario[0] == name
    ts = pd.read_csv(run_dir / "timeseries.csv")
    assert set(ts.direction) == {"left", "right"}
    assert {"yaw_rate", "a_lat", "x_ref", "y_ref", "error"} <= set(ts.columns)


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (["scenario=step_steer", "scenario.steer_rate_command=50"], "scenario.steer_rate_command"),
        (["scenario=step_steer", "sim.duration=2"], "sim.duration"),
        (["scenario=sine_with_dwell", "scenario.frequency=20"], "scenario.frequency"),
        (["scenario=sine_with_dwell", "sensors=typical"], "sensors"),
        (["scenario=step_steer", "compensation=observer"], "compensation"),
        (["scenario=double_lane_change", "scenario.entry_speed=5"], "scenario.entry_speed"),
        (["scenario=double_lane_change", "sim.duration=5"], "sim.duration"),
        (["scenario=constant_radius", "scenario.radius=0.2"], "scenario.radius"),
        (["scenario=constant_radius", "+scenario.speed=1"], "scenario.speed"),
        (["scenario=constant_radius", "scenario.end_speed=0.3"], "scenario.end_speed"),
        (["scenario=double_lane_change", "sim.y0=0.05"], "sim.y0"),
        (["scenario=double_lane_change", "scenario.cone_radius=0.05"], "scenario.cone_radius"),
        (["scenario=constant_radius", "scenario.radius=1000"], "scenario.radius"),
    ],
)
def test_bad_manoeuvre_settings_exit_2_with_one_line(tmp_path, overrides, message):
    run_dir = tmp_path / "run"
    out = runner.invoke(app, ["simulate", *overrides, f"hydra.run.dir={run_dir}"])
    assert out.exit_code == 2, out.output
    lines = [line for line in out.output.splitlines() if line.strip()]
    assert len(lines) == 1 and message in lines[0], out.output
    assert "Traceback" not in out.output
    assert not (run_dir / "metrics.csv").exists()


def _rows(path: Path) -> list[dict]:
    with path.open() as fh:
        return list(csv.DictReader(fh))


def test_a_manoeuvre_population_gives_each_robot_its_run_alone(results):
    case = ["scenario=step_steer", "asymmetry.steer_gain_right=0.8,1.0"]
    out = runner.invoke(app, ["sweep", "--batch", *case])
    assert out.exit_code == 0, out.output
    rows = _rows(the_sweep_dir(results) / "summary.csv")
    assert [r["status"] for r in rows] == ["ok", "ok"]
    assert float(rows[0]["yaw_rate_steady_asymmetry"]) > 0.05  # weaker right steering
    assert abs(float(rows[1]["yaw_rate_steady_asymmetry"])) < 1e-9
    alone = results / "alone"
    out = runner.invoke(
        app,
        ["simulate", "scenario=step_steer", "asymmetry.steer_gain_right=0.8",
         "output.figures=false", f"hydra.run.dir={alone}"],
    )  # fmt: skip
    assert out.exit_code == 0, out.output
    single = _rows(alone / "metrics.csv")[0]
    for column in metric_columns(StepSteer):
        assert float(rows[0][column]) == pytest.approx(float(single[column]), rel=1e-12)


def test_a_manoeuvre_sweep_is_a_hydra_multirun(results):
    lean = ["output.figures=false", "output.timeseries=false"]
    out = runner.invoke(
        app, ["sweep", "scenario=double_lane_change", "controller=pure_pursuit,lqr", *lean]
    )
    assert out.exit_code == 0, out.output
    summary = pd.read_csv(the_sweep_dir(results) / "summary.csv")
    assert len(summary) == 2
    assert {"passed_left", "passed_right", "max_error_asymmetry"} <= set(summary.columns)
    assert np.isfinite(summary.max_error_left).all()


@pytest.mark.parametrize("name", sorted(MANOEUVRES))
def test_every_metric_has_words_and_a_unit(name):
    manoeuvre = MANOEUVRES[name]
    assert set(manoeuvre.LABELS) == set(manoeuvre.METRICS)
    assert set(manoeuvre.HEADLINE) <= set(manoeuvre.METRICS)
    assert all(words and unit for words, unit in manoeuvre.LABELS.values())


def test_degenerate_runs_give_nan_metrics_not_errors():
    """A robot that stands still, or whose state turns NaN, gives NaN metrics (and a lane
    change it never reached is not passed), never an exception."""
    n = 1200
    t = 0.01 * np.arange(n)
    zero = np.zeros(n)
    still = Signals(t, zero, zero, zero, zero, zero, zero, zero, zero, zero, zero, zero, zero,
                    zero)  # fmt: skip
    broken = dataclasses.replace(still, x=np.full(n, np.nan), a_lat=np.full(n, np.nan))
    for signals in (still, broken):
        for manoeuvre in (StepSteer(), SineWithDwell(), ConstantRadius(), DoubleLaneChange()):
            metrics = manoeuvre.metrics(signals, ROBOT)
            assert set(metrics) == set(manoeuvre.METRICS)
        assert math.isnan(ConstantRadius().metrics(signals, ROBOT)["understeer_gradient"])
    assert DoubleLaneChange().metrics(broken, ROBOT)["passed"] == 0.0


def test_the_sine_with_dwells_peak_is_the_one_before_the_completion():
    """A robot that spins on after the completion of steer does not make its peak larger (and
    its ratios smaller): the peak is taken between the reversal and COS."""
    m = SineWithDwell()
    t = 0.01 * np.arange(701)
    zero = np.zeros_like(t)
    dwell = np.where((t > 2.8) & (t < m.completion), -0.5, 0.0)  # the dwell's yaw (to the right)
    spin = np.where(t > m.completion + 0.5, -2.0, 0.0)  # then a spin the same way
    s = Signals(t, zero, zero, zero, zero, zero, zero, dwell + spin, zero, zero, zero, zero,
                zero, zero)  # fmt: skip
    metrics = m.metrics(s, ROBOT)
    assert metrics["yaw_rate_peak"] == pytest.approx(0.5)
    assert metrics["yaw_rate_ratio_early"] == pytest.approx(4.0)  # 2.0 / 0.5: spinning
