"""Identification from a log: the log's checks, the multiple-shooting model against the plant,
the fit's recovery of a known robot, its intervals and identifiability report, the excitation
manoeuvre, and the ``identify`` command."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from ackermann.cli.app import app
from ackermann.core.identification import (
    IdentifySettings,
    Log,
    LogError,
    identify,
    read_log,
    start_values,
)
from ackermann.core.identification.excitation import Excitation, run_excitation
from ackermann.core.identification.intervals import cluster_covariance
from ackermann.core.identification.model import dead_time_rows
from ackermann.core.identification.problem import Problem
from ackermann.core.measurement import SensorNoise
from ackermann.core.params import AsymmetryParams, GroundParams, ParameterError, RobotParams
from ackermann.core.plant import Plant

runner = CliRunner()
ROBOT = RobotParams()
GROUND = GroundParams(0.8)
TRUTH = AsymmetryParams(
    steer_time_constant_left=0.012,
    steer_time_constant_right=0.04,
    steer_gain_left=1.0,
    steer_gain_right=0.88,
    steer_dead_time=0.035,  # a fraction of a sample: 3.5 periods
    steer_misalignment_deg=1.2,
    drive_torque_left=1.0,
    drive_torque_right=0.9,
    rear_stiffness_left=1.0,
    rear_stiffness_right=0.8,
)
SHORT = Excitation(drive_voltages=(5.0, 9.0), step_angles_deg=(8.0,), chirp_time=3.0)
TYPICAL = SensorNoise(0.01, 0.005, 0.01, 0.003, 0.4, 0.002)


def _record(kind="kinematic", asymmetry=TRUTH, noise=None, excitation=SHORT, seed=0):
    plant = Plant.create(ROBOT, asymmetry, GROUND, kind=kind, dt=0.01)
    row = (noise or SensorNoise()).pack(seed, 0, gyro=kind == "dynamic")
    duration = excitation.cycle_time
    return run_excitation(
        excitation,
        plant,
        ROBOT,
        duration=duration,
        initial=plant.initial_state(1, v_x=0.5),
        noise=row,
    )


def _log(result, exact=False, drop=("v_y",)) -> Log:
    run = result.run
    source = run.states if exact else result.measured
    measured = {n: source[:, 0, i] for i, n in enumerate(run.state_names) if n not in drop}
    commands = np.vstack([run.commands[:, 0], np.full((1, 2), np.nan)])
    return Log("test", run.t, commands, measured, ((0, len(run.t)),), 0.01)


def _rolled_log(name: str, plant: Plant, states: np.ndarray, commands: np.ndarray) -> Log:
    """The exact log of a rollout of ``plant`` (every state measured, 100 Hz)."""
    n = commands.shape[0]
    measured = {s: states[:, 0, i] for i, s in enumerate(plant.state_names)}
    held = np.vstack([commands[:, 0], [[np.nan, np.nan]]])
    return Log(name, 0.01 * np.arange(n + 1), held, measured, ((0, n + 1),), 0.01)


def _csv(path: Path, rows: dict) -> Path:
    pd.DataFrame(rows).to_csv(path, index=False)
    return path


def _good(n=400):
    t = 0.01 * np.arange(n)
    return {
        "t": t,
        "u1": np.sin(t),
        "u2": np.full(n, 4.0),
        "psi": 0.1 * t,
        "delta": 0.3 * np.sin(t),
    }


# --- the log ------------------------------------------------------------------------------


def test_a_good_log_is_read_with_its_channels_and_period(tmp_path):
    log = read_log(_csv(tmp_path / "log.csv", _good()))
    assert log.columns() == ["psi", "delta"]
    assert log.dt == pytest.approx(0.01)
    assert log.records == ((0, 400),)
    assert math.isnan(log.commands[-1, 0])  # nothing is held after the last sample


def test_measured_columns_come_before_the_true_ones(tmp_path):
    rows = _good()
    rows["delta_measured"] = rows["delta"] + 1.0
    log = read_log(_csv(tmp_path / "log.csv", rows))
    np.testing.assert_allclose(log.measured["delta"], rows["delta"] + 1.0)


def test_a_direction_column_starts_a_record_where_it_changes(tmp_path):
    one = _good(200)
    both = {k: np.concatenate([v, v]) for k, v in one.items()}  # t restarts at 0
    both["direction"] = ["left"] * 200 + ["right"] * 200
    log = read_log(_csv(tmp_path / "log.csv", both))
    assert log.records == ((0, 200), (200, 400))


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda r: r.pop("u2"), "no column u2"),
        (lambda r: (r.pop("psi"), r.pop("delta")), "no measured channel"),
        (lambda r: r["t"].__setitem__(100, r["t"][99]), "row 102: t does not increase"),
        (lambda r: r["t"].__setitem__(slice(100, None), r["t"][100:] + 0.005), "irregular t"),
        (lambda r: r.update({k: v[:30] for k, v in r.items()}), "too short"),
        (lambda r: r.update(u1=np.zeros(400)), "no excitation"),
        (lambda r: r["u1"].__setitem__(5, np.nan), "row 7: u1 is empty"),
    ],
)
def test_a_bad_log_gets_one_line_naming_what_is_wrong(tmp_path, change, message):
    rows = {k: np.array(v, dtype=float) for k, v in _good().items()}
    change(rows)
    with pytest.raises(LogError, match=message):
        read_log(_csv(tmp_path / "log.csv", rows))


def test_non_numbers_nan_text_ragged_rows_and_binary_files_are_refused(tmp_path):
    text = "t,u1,u2,psi\n0,0,1,0\n0.01,abc,1,0\n"
    (tmp_path / "a.csv").write_text(text)
    with pytest.raises(LogError, match="row 3: u1 is 'abc'"):
        read_log(tmp_path / "a.csv")
    (tmp_path / "b.csv").write_text("t,u1,u2,psi\n0,0,1,nan\n")
    with pytest.raises(LogError, match="psi is nan"):
        read_log(tmp_path / "b.csv")
    (tmp_path / "c.csv").write_text("t,u1,u2,psi\n0,0,1\n")
    with pytest.raises(LogError, match="3 cells for 4 columns"):
        read_log(tmp_path / "c.csv")
    (tmp_path / "d.csv").write_bytes(b"\xff\xfe\x00\x01" * 100)
    with pytest.raises(LogError, match="not a text"):
        read_log(tmp_path / "d.csv")
    with pytest.raises(LogError, match="no such log file"):
        read_log(tmp_path / "missing.csv")


def test_excel_exports_are_read_and_doubtful_columns_refused(tmp_path):
    rows = pd.DataFrame(_good())
    (tmp_path / "bom.csv").write_bytes(b"\xef\xbb\xbf" + rows.to_csv(index=False).encode())
    assert read_log(tmp_path / "bom.csv").columns() == ["psi", "delta"]
    (tmp_path / "dup.csv").write_text("t,u1,u2,psi,psi\n0,0,1,0,0\n")
    with pytest.raises(LogError, match="column psi appears 2 times"):
        read_log(tmp_path / "dup.csv")
    (tmp_path / "us.csv").write_text("t,u1,u2,psi\n0,1_0,1,0\n")
    with pytest.raises(LogError, match="not a number"):
        read_log(tmp_path / "us.csv")


@pytest.mark.parametrize(
    ("scale", "message"), [(100.0, "period is 1 s"), (1e-4, "period is 1e-06")]
)
def test_a_period_out_of_reason_is_refused(tmp_path, scale, message):
    rows = _good()
    rows["t"] = rows["t"] * scale
    with pytest.raises(LogError, match=message):
        read_log(_csv(tmp_path / "log.csv", rows))


def test_a_huge_log_is_refused_before_it_is_read(tmp_path, monkeypatch):
    from ackermann.core.identification import log as log_module

    monkeypatch.setattr(log_module, "MAX_LOG_BYTES", 100)
    with pytest.raises(LogError, match="at most"):
        read_log(_csv(tmp_path / "log.csv", _good()))


# --- the model ----------------------------------------------------------------------------


@pytest.mark.parametrize("dead", [0.0, 0.01, 0.035, 0.05, 0.0999])
def test_dead_time_rows_split_into_whole_samples_and_a_fraction_in_0_1(dead):
    shift, fraction = dead_time_rows(np.array([dead]), 0.01)
    assert 0 < fraction[0] <= 1
    assert (shift[0] + fraction[0]) * 0.01 == pytest.approx(max(dead, 1e-11), abs=1e-12)


def _wild_log(plant: Plant) -> tuple[Log, np.ndarray]:
    """A log that starts in motion (the servo turning), with steering commands beyond the
    robot's limit and a changing drive voltage, exactly measured."""
    rng = np.random.default_rng(1)
    n = 1200
    u1 = np.repeat(rng.uniform(-9.0, 9.0, n // 20), 20)  # |u1| up to 9 > 5 rad/s
    u1 -= np.cumsum(u1) * 0.002  # keep the angle from the stops
    u2 = np.repeat(rng.uniform(3.0, 9.0, n // 200), 200)
    commands = np.column_stack([u1, u2])[:, None, :]
    start = plant.initial_state(1, v_x=0.6, delta=0.1, omega_delta=1.0)
    states = plant.rollout(start, commands)
    measured = {name: states[:, 0, i] for i, name in enumerate(plant.state_names)}
    held = np.vstack([commands[:, 0], [[np.nan, np.nan]]])
    return Log("wild", 0.01 * np.arange(n + 1), held, measured, ((0, n + 1),), 0.01), states


@pytest.mark.parametrize("kind", ["kinematic", "dynamic"])
def test_the_model_runs_each_segment_as_the_plant_does(kind):
    """With the true parameters and the true starts, the model's multiple-shooting simulation
    of a log is the plant's own run of it: a fractional dead time, commands beyond the
    robot's limit, a start in motion and states carried from segment to segment included
    (to round-off, at the same RK4 sub-steps)."""
    settings = IdentifySettings(segment=3.0)
    names = settings.fitted(kind)
    probe = Plant.create(ROBOT, TRUTH, GROUND, kind=kind, dt=0.01)
    log, _ = _wild_log(probe)
    substeps = Problem(log, ROBOT, AsymmetryParams(), GROUND, kind, settings, names).substeps
    plant = Plant.create(ROBOT, TRUTH, GROUND, kind=kind, dt=0.01, substeps=substeps)
    log, states = _wild_log(plant)
    problem = Problem(log, ROBOT, AsymmetryParams(), GROUND, kind, settings, names)
    assert problem.segments >= 3
    truth = start_values(ROBOT, TRUTH, GROUND)
    theta = np.array([truth[n] for n in names] + list(problem.starts_guess))
    sim = problem.simulate(theta[None])[0]
    np.testing.assert_allclose(sim, states[problem.scored, 0, : problem.n_phys], atol=1e-9)
    # the no-slip plant's yaw rate, scored where a gyro is logged, follows from its states
    if kind == "kinematic":
        gyro = dataclasses.replace(log, measured={**log.measured, "yaw_rate": log.measured["v_x"]})
        with_gyro = Problem(gyro, ROBOT, AsymmetryParams(), GROUND, kind, settings, names)
        rate = with_gyro.simulate(theta[None])[0][:, with_gyro.index["yaw_rate"]]
        s = states[with_gyro.scored, 0]
        misalign = math.radians(TRUTH.steer_misalignment_deg)
        np.testing.assert_allclose(rate, s[:, 3] * np.tan(s[:, 4] + misalign) / ROBOT.wheelbase)


def test_a_log_too_short_for_two_segments_is_refused():
    log = _log(_record(), exact=True)
    with pytest.raises(ParameterError, match="segment"):
        Problem(
            log,
            ROBOT,
            AsymmetryParams(),
            GROUND,
            "kinematic",
            IdentifySettings(segment=60.0),
            ("steer_dead_time",),
        )


# --- the fit ------------------------------------------------------------------------------


def test_a_noise_free_log_gives_the_robot_back():
    fit = identify(_log(_record(), exact=True), ROBOT, AsymmetryParams(), GROUND, "kinematic")
    truth = start_values(ROBOT, TRUTH, GROUND)
    for e in fit.estimates:
        assert e.value == pytest.approx(truth[e.name], rel=1e-3, abs=1e-4), e.name
        assert e.identifiable, e.name
    assert max(rms for rms, _, _ in fit.fit.values()) < 1e-3


def test_the_slip_plant_gives_all_ten_parameters_back_from_the_symmetric_start():
    """Every parameter of the slip plant (the rear stiffness per side included) from a
    noise-free log, starting from the symmetric robot."""
    fit = identify(
        _log(_record("dynamic"), exact=True), ROBOT, AsymmetryParams(), GROUND, "dynamic"
    )
    truth = start_values(ROBOT, TRUTH, GROUND)
    assert len(fit.estimates) == 10
    for e in fit.estimates:
        assert e.value == pytest.approx(truth[e.name], rel=1e-3, abs=1e-4), e.name
        assert e.identifiable, e.name


def test_under_typical_noise_the_steering_parameters_land_within_their_intervals():
    result = _record(noise=TYPICAL, excitation=Excitation(), seed=3)
    fit = identify(_log(result), ROBOT, AsymmetryParams(), GROUND, "kinematic")
    truth = start_values(ROBOT, TRUTH, GROUND)
    for name in (
        "steer_misalignment_deg",
        "steer_dead_time",
        "steer_gain_right",
        "steer_time_constant_right",
    ):
        e = fit.estimate(name)
        assert e.identifiable
        assert abs(e.value - truth[name]) <= 5 * e.std_error, (name, e)
    assert fit.estimate("steer_misalignment_deg").std_error < 0.02  # [deg]
    # the no-slip plant shows the drive's total (the dither's speed steps) but hardly which
    # wheel is the stronger: neither side is pinned, each interval holds the truth, and the
    # robot takes the mean on both sides
    for name in ("drive_torque_left", "drive_torque_right"):
        e = fit.estimate(name)
        assert not e.identifiable
        assert "swapped" in e.reason or "the split is not pinned (the mean is)" in e.reason
        assert e.ci_low <= truth[name] <= e.ci_high
    mean = 0.5 * (truth["drive_torque_left"] + truth["drive_torque_right"])
    assert fit.asymmetry.drive_torque_left == fit.asymmetry.drive_torque_right
    assert fit.asymmetry.drive_torque_left == pytest.approx(mean, rel=0.02)
    # the residuals are the sensors' noise: the model explains the rest
    assert fit.fit["delta"][0] == pytest.approx(0.003, rel=0.1)
    assert fit.fit["psi"][0] == pytest.approx(0.005, rel=0.1)


def test_a_pair_whose_sides_swapped_fit_as_well_pins_neither_and_takes_the_mean():
    """Straight ahead (no steering, no misalignment) the no-slip plant's two drive torques act
    on the speed alike: the log pins the two values, never which side has which. The mirror is
    found, neither side is pinned, each interval spans both, the robot takes their mean."""
    truth = dataclasses.replace(TRUTH, steer_misalignment_deg=0.0)
    plant = Plant.create(ROBOT, truth, GROUND, dt=0.01)
    n = 1200
    u2 = np.where((np.arange(n) // 150) % 2 == 0, 3.0, 9.0)  # steps to the adhesion limit
    u2 = u2 + np.where((np.arange(n) // 10) % 2 == 0, 0.3, -0.3)  # and a dither under it
    commands = np.column_stack([np.zeros(n), u2])[:, None, :]
    states = plant.rollout(plant.initial_state(1, v_x=0.3), commands)
    log = _rolled_log("straight", plant, states, commands)
    settings = IdentifySettings(fit=("drive_torque_left", "drive_torque_right"))
    # (from a start that is not symmetric itself: from equal sides the fit keeps them equal)
    start = AsymmetryParams(drive_torque_left=1.02, drive_torque_right=0.98)
    fit = identify(log, ROBOT, start, GROUND, "kinematic", settings)
    left, right = fit.estimate("drive_torque_left"), fit.estimate("drive_torque_right")
    assert sorted([left.value, right.value]) == pytest.approx([0.9, 1.0], abs=1e-3)
    for e in (left, right):
        assert not e.identifiable and "swapped" in e.reason
        assert e.ci_low <= min(left.value, right.value) <= max(left.value, right.value) <= e.ci_high
    assert fit.asymmetry.drive_torque_left == fit.asymmetry.drive_torque_right
    assert fit.asymmetry.drive_torque_left == pytest.approx(0.95, abs=1e-4)


def test_a_log_that_never_steers_left_cannot_pin_the_left_branch():
    plant = Plant.create(ROBOT, TRUTH, GROUND, dt=0.01)
    n = 2000
    u1 = np.zeros(n)
    for k0 in range(100, n, 400):  # steer right a little, then let the servo coast
        u1[k0 : k0 + 5] = -1.0
    commands = np.column_stack([u1, np.full(n, 6.0)])[:, None, :]
    states = plant.rollout(plant.initial_state(1, v_x=0.7), commands)
    assert np.abs(states[:, 0, 4]).max() < 0.9 * ROBOT.max_steer  # off the stop
    log = _rolled_log("right only", plant, states, commands)
    fit = identify(log, ROBOT, AsymmetryParams(), GROUND, "kinematic")
    left = fit.estimate("steer_gain_left")
    assert not left.identifiable and "never steers left" in left.reason
    assert math.isnan(left.ci_low) and left.value == 1.0  # kept at its start
    assert fit.estimate("steer_gain_right").identifiable


def test_the_slip_plants_parameters_are_refused_on_the_no_slip_plant():
    with pytest.raises(ParameterError, match="slip plant only"):
        IdentifySettings(fit=("rear_stiffness_left",)).fitted("kinematic")
    with pytest.raises(ParameterError, match="choose from"):
        IdentifySettings(fit=("mass",))


def test_cluster_intervals_cover_a_linear_models_truth_about_95_percent():
    """Least squares on a line with errors shared within clusters and of unequal size: the
    cluster jackknife's 95% intervals (t with G - 1 degrees of freedom) cover the true slope
    in about 95% of draws (the plain least-squares ones: under a quarter)."""
    from scipy.stats import t as student

    rng = np.random.default_rng(0)
    groups, per, covered, plain, draws = 30, 40, 0, 0, 400
    owner = np.repeat(np.arange(groups), per)
    x = rng.normal(size=groups * per) + np.repeat(rng.normal(size=groups), per)
    jac = np.column_stack([x, np.ones_like(x)])
    q = student.ppf(0.975, groups - 1)
    for _ in range(draws):
        noise = rng.normal(size=x.size) + 2.0 * np.repeat(rng.normal(size=groups), per) * x
        y = 0.5 * x + noise
        beta, *_ = np.linalg.lstsq(jac, y, rcond=None)
        r = y - jac @ beta
        cov = cluster_covariance(jac, -r, owner, groups)
        covered += abs(beta[0] - 0.5) <= q * math.sqrt(cov[0, 0])
        naive = (r @ r) / (r.size - 2) * np.linalg.inv(jac.T @ jac)
        plain += abs(beta[0] - 0.5) <= 1.96 * math.sqrt(naive[0, 0])
    assert 0.91 <= covered / draws <= 0.985
    assert plain / draws < 0.3


# --- the excitation -----------------------------------------------------------------------


def test_the_excitation_steers_both_ways_within_the_limits_at_each_speed():
    result = _record(noise=TYPICAL, excitation=Excitation())
    u1 = result.run.commands[:, 0, 0]
    delta = result.run.state("delta")[:, 0]
    assert np.abs(u1).max() <= ROBOT.max_steer_rate_command + 1e-12
    assert np.abs(delta).max() < ROBOT.max_steer  # the angle loop keeps it off the stops
    assert (u1 > 1).any() and (u1 < -1).any()
    speeds = result.run.state("v_x")[:, 0]
    assert speeds.max() > 1.0 and speeds.min() < 0.4
    # the angle loop follows its reference despite the robot's weaker right branch (it lags
    # the ramps by the dead time and the servo's lag: 4 rad/s x 0.047 s)
    assert np.median(np.abs(delta - result.reference)) < math.radians(0.5)
    assert np.abs(delta - result.reference).max() < 1.2 * 4.0 * (0.035 + 0.012)


def test_the_drive_dither_alternates_about_each_parts_voltage():
    excitation = Excitation(drive_dither_volts=0.3, drive_dither_hold=0.1)
    n = int(round(excitation.cycle_time / 0.01))
    _, _, volts = excitation.reference(n, 0.01)
    part = np.minimum((0.01 * np.arange(n) // excitation.part_time).astype(int), 2)
    offset = volts - np.array(excitation.drive_voltages)[part]
    assert set(np.round(offset, 12)) == {0.3, -0.3}
    # each level held exactly ten periods from the start (a hold of whole periods switches on
    # the period, never one early or late from rounding): +, -, +, ...
    assert (offset[:10] > 0).all() and (offset[10:20] < 0).all()
    switches = np.flatnonzero(np.diff(np.sign(offset))) + 1
    assert (np.diff(switches) == 10).all() and switches[0] == 10
    _, _, plain = Excitation(drive_dither_volts=0.0).reference(n, 0.01)
    assert set(plain) == set(excitation.drive_voltages)


def test_the_excitation_refuses_what_the_robot_cannot_do():
    with pytest.raises(ParameterError, match="steer_rate"):
        Excitation(steer_rate=10.0).check(ROBOT, 60.0, 0.01)
    with pytest.raises(ParameterError, match="duration"):
        Excitation().check(ROBOT, 10.0, 0.01)
    with pytest.raises(ParameterError, match="chirp_end_hz"):
        Excitation(chirp_end_hz=20.0).check(ROBOT, 60.0, 0.01)
    with pytest.raises(ParameterError, match="drive_voltages"):
        Excitation(drive_voltages=())
    # the dither on top of the fastest part stays within the drive's voltage
    Excitation(drive_voltages=(11.7,)).check(ROBOT, 60.0, 0.01)
    with pytest.raises(ParameterError, match="drive_voltages plus drive_dither_volts"):
        Excitation(drive_voltages=(11.8,)).check(ROBOT, 60.0, 0.01)
    # ... and below the slowest part: the drive keeps forward
    with pytest.raises(ParameterError, match="drive_dither_volts.*slowest"):
        Excitation(drive_voltages=(0.3, 6.0)).check(ROBOT, 60.0, 0.01)
    with pytest.raises(ParameterError, match="drive_dither_hold"):
        Excitation(drive_dither_hold=0.015).check(ROBOT, 60.0, 0.01)
    with pytest.raises(ParameterError, match="drive_dither_volts"):
        Excitation(drive_dither_volts=-1.0)
    # the angle loop's gain against the steering's delay: 5 /s takes 0.19 s, 20 /s does not
    Excitation().check(ROBOT, 60.0, 0.01, delay=0.18)
    with pytest.raises(ParameterError, match="angle_gain"):
        Excitation(angle_gain=20.0).check(ROBOT, 60.0, 0.01, delay=0.18)


# --- the command line ---------------------------------------------------------------------


SHORT_SCENARIO = [
    "scenario=identification",
    "scenario.drive_voltages=[5,9]",
    "scenario.step_angles_deg=[8]",
    "scenario.chirp_time=3",
    "sim.duration=24",
]


def test_simulate_records_a_log_that_identify_reads_and_simulate_then_uses(tmp_path):
    log_dir, fit_dir = tmp_path / "log", tmp_path / "fit"
    out = runner.invoke(
        app,
        [
            "simulate",
            *SHORT_SCENARIO,
            "sensors=typical",
            "asymmetry=asymmetric",
            f"hydra.run.dir={log_dir}",
        ],
    )
    assert out.exit_code == 0, out.output
    ts = pd.read_csv(log_dir / "timeseries.csv")
    assert {"delta_measured", "psi_measured", "delta_reference"} <= set(ts.columns)
    assert (ts.delta_measured - ts.delta).std() == pytest.approx(0.003, rel=0.1)
    out = runner.invoke(
        app,
        [
            "identify",
            str(log_dir / "timeseries.csv"),
            "identify.max_dead_time=0.06",  # (a smaller start grid: a shorter test)
            "identify.starts=2",
            f"hydra.run.dir={fit_dir}",
        ],
    )
    assert out.exit_code == 0, out.output
    for name in (
        "identify.csv",
        "fit.csv",
        "identify.png",
        "identify.svg",
        "metrics.csv",
        "asymmetry/identified.yaml",
    ):
        assert (fit_dir / name).is_file(), name
    table = pd.read_csv(fit_dir / "identify.csv")
    assert list(table.columns[:5]) == ["parameter", "value", "ci_low", "ci_high", "identifiable"]
    row = table.set_index("parameter").loc["asymmetry.steer_misalignment_deg"]
    assert row.ci_low <= 1.5 <= row.ci_high or abs(row.value - 1.5) < 0.05
    assert set(pd.read_csv(fit_dir / "fit.csv").channel) >= {"x", "y", "psi", "v_x", "delta"}
    # the identified robot, at once: simulate picks its asymmetry file from the run directory
    sim_dir = tmp_path / "sim"
    out = runner.invoke(
        app,
        [
            "simulate",
            "scenario=turn_test",
            f"hydra.searchpath=[file://{fit_dir}]",
            "asymmetry=identified",
            f"hydra.run.dir={sim_dir}",
        ],
    )
    assert out.exit_code == 0, out.output
    config = (sim_dir / ".hydra" / "config.yaml").read_text()
    assert f"steer_misalignment_deg: {row.value:.10g}"[:30] in config


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["missing.csv"], "no such log file"),
        (["LOG", "identify.fit=[rear_stiffness_left]"], "slip plant only"),
        (["LOG", "identify.fit=[mass]"], "choose from"),
        (["LOG", "identify.name=../x"], "identify.name"),
        (["LOG", "identify.segment=-1"], "identify.segment"),
        (["LOG", "identify.log=other.csv"], "give the log as LOG"),
        (["LOG", "identify.nope=1"], "identify.nope"),
        (["LOG", "identify.segment=0.05"], "at least 10 samples"),
        (["LOG", "identify.max_scored=100", "identify.segment=0.2"], "identify.max_scored"),
        (["LOG", "robot.max_steer_deg=10"], "robot.max_steer_deg"),  # the log steers to 17 deg
        (["plant=dynamic", "LOG"], "the log comes first"),
    ],
)
def test_bad_identify_input_exits_2_with_one_line_and_no_run(tmp_path, args, message):
    path = _csv(tmp_path / "log.csv", _good(1000))
    args = [
        str(path) if a == "LOG" else str(tmp_path / a) if a.endswith(".csv") and "=" not in a else a
        for a in args
    ]
    run_dir = tmp_path / "run"
    out = runner.invoke(app, ["identify", *args, f"hydra.run.dir={run_dir}"])
    assert out.exit_code == 2, out.output
    lines = [line for line in out.output.splitlines() if line.strip()]
    assert len(lines) == 1 and message in lines[0], out.output
    assert not run_dir.exists()


def test_a_batch_sweep_refuses_the_excitation(tmp_path, results):
    out = runner.invoke(app, ["sweep", "--batch", "scenario=identification", "seed=0,1"])
    assert out.exit_code == 2, out.output
    assert "without --batch" in out.output


def test_a_run_reads_its_log_once_and_a_changed_log_again(tmp_path, monkeypatch):
    """The pre-flight and the run's task share one read of an unchanged log."""
    from ackermann.cli.runner import compose
    from ackermann.conf import identify_setup

    path = _csv(tmp_path / "log.csv", _good(1000))
    reads = []
    real = identify_setup.read_log
    monkeypatch.setattr(
        identify_setup, "read_log", lambda *a, **k: reads.append(1) or real(*a, **k)
    )
    cfg = compose("identify", [f"identify.log={path}"])
    first = identify_setup.build_identification(cfg)
    assert identify_setup.build_identification(cfg).log is first.log
    assert len(reads) == 1
    rows = _good(1000)
    rows["u2"] = rows["u2"] + 1.0
    _csv(path, rows)
    import os

    os.utime(path, ns=(1, 10**18))  # a new modification time, whatever the clock's resolution
    assert identify_setup.build_identification(cfg).log.commands[0, 1] == 5.0
    assert len(reads) == 2
