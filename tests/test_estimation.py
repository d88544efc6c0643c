"""The state estimator: its steady gain against independent solutions (a scalar random walk by
hand, scipy's Riccati solver on the linearised nominal model), its prediction against the
plant where the nominal model is exact, its estimate against the true state under noise, the
same robot alone, in a population and through the hook path, and its config's refusals."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from typer.testing import CliRunner

from ackermann.cli.app import app
from ackermann.cli.runner import UsageError, compose
from ackermann.conf.assembly import build_simulation
from ackermann.core import dynamics as dyn
from ackermann.core.closed_loop import run_closed_loop
from ackermann.core.compensation import Compensation
from ackermann.core.estimation import (
    GAIN_SPEEDS,
    EstimatorSettings,
    estimate_state,
    gain_table,
    linearised,
    measurement_noise,
    pack,
    steady_gain,
    top_speed,
)
from ackermann.core.experiment import ClosedLoopExperiment
from ackermann.core.measurement import SensorNoise, measured_states
from ackermann.core.params import ParameterError
from ackermann.core.population import run_population
from ackermann.core.residual import nominal_model

TYPICAL = SensorNoise(
    position_std=0.01, heading_std=0.005, speed_std=0.01, steer_std=0.003, steer_rate_std=0.4
)
KALMAN = EstimatorSettings(kind="kalman")
runner = CliRunner()


def _experiment(*overrides: str, duration: float = 20.0) -> ClosedLoopExperiment:
    setup = build_simulation(compose("simulate", [f"sim.duration={duration}", *overrides]))
    assert setup.experiment is not None
    return setup.experiment


def _run(e: ClosedLoopExperiment, **kwargs):
    return run_closed_loop(
        e.plant,
        e.law,
        e.initial_state(),
        e.references(),
        compensation=e.compensation,
        seed=e.seed,
        **kwargs,
    )


def _scalar_gain(q: float, r: float) -> float:
    """The steady Kalman gain of a random walk x' = x + w, z = x + v: the prior variance
    solves P = P r / (P + r) + q, so P = (q + sqrt(q^2 + 4 q r)) / 2 and K = P / (P + r)."""
    p = 0.5 * (q + math.sqrt(q * q + 4 * q * r))
    return p / (p + r)


@pytest.mark.parametrize("q, r", [(1e-6, 1e-4), (1.0, 1.0), (2.5e-7, 1e-4), (1e-3, 0.0)])
def test_the_steady_gain_of_a_random_walk_is_the_hand_computed_one(q, r):
    got = steady_gain(np.eye(1), np.array([[q]]), np.array([[r]]))
    assert got[0, 0] == pytest.approx(_scalar_gain(q, r), rel=1e-9)


def test_at_rest_the_lateral_position_and_the_heading_are_random_walks():
    """At v = 0 nothing moves y or psi and they move nothing: their gains are the scalar
    random walk's, with the settings' process noise and the sensors' noise."""
    e = _experiment(duration=2.0)
    dt = e.plant.dt
    table = gain_table(KALMAN, TYPICAL, e.law.nominal, e.law.nominal_substeps, dt)
    assert table.shape == (GAIN_SPEEDS, 6, 6)
    for i, q, r in (
        (dyn.Y, KALMAN.position_process_std, TYPICAL.position_std),
        (dyn.PSI, KALMAN.heading_process_std, TYPICAL.heading_std),
    ):
        assert table[0, i, i] == pytest.approx(_scalar_gain((q * dt) ** 2, r**2), rel=1e-6)
        others = np.delete(np.arange(6), i)
        assert np.abs(table[0, i, others]).max() < 1e-9
        assert np.abs(table[0, others, i]).max() < 1e-9


def test_the_gain_table_is_scipys_riccati_solution_on_the_linearised_model():
    from scipy.linalg import solve_discrete_are  # noqa: PLC0415

    e = _experiment(duration=2.0)
    dt, nominal, substeps = e.plant.dt, e.law.nominal, e.law.nominal_substeps
    table = gain_table(KALMAN, TYPICAL, nominal, substeps, dt)
    q, r = KALMAN.process_noise(dt), measurement_noise(TYPICAL)
    speeds = np.linspace(0.0, top_speed(nominal), GAIN_SPEEDS)
    for i in (2, GAIN_SPEEDS - 1):
        a = linearised(nominal, float(speeds[i]), dt, substeps)
        # the linearised model: heading from the wheel angle at v dt / l; the position moved
        # by the speed as it decays over the period (trapezoidal rule)
        l = nominal[dyn.P_WHEELBASE]
        assert a[dyn.PSI, dyn.DELTA] == pytest.approx(speeds[i] * dt / l, rel=0.05)
        assert 0 < a[dyn.VX, dyn.VX] < 1
        assert a[dyn.X, dyn.VX] == pytest.approx(0.5 * dt * (1 + a[dyn.VX, dyn.VX]), rel=0.02)
        p = solve_discrete_are(a.T, np.eye(6), q, r)  # the filter's (dual) Riccati equation
        want = p @ np.linalg.inv(p + r)
        assert np.allclose(table[i], want, rtol=1e-6, atol=1e-9)


def test_fed_the_exact_states_of_a_symmetric_run_the_filter_stays_on_them():
    """On the symmetric no-slip robot the nominal model is the plant: with gains designed for
    typical noise, the estimate of noise-free measurements is the state (innovation ~ 0)."""
    e = _experiment("obstacles=none", duration=10.0)
    run = _run(e)
    row = pack(KALMAN, TYPICAL, e.law.nominal, e.law.nominal_substeps, e.plant.dt)
    model = nominal_model(e.law.nominal, e.law.nominal_substeps, e.plant.dt)
    last, observed, adaptive = np.zeros(6), np.zeros(4), np.zeros((3, 4))
    worst = 0.0
    for k in range(run.commands.shape[0]):
        state = run.states[k, 0].copy()
        command = run.commands[k - 1, 0] if k > 0 else np.zeros(2)
        estimate_state(
            k,
            row,
            state,
            last,
            command,
            observed,
            False,
            0.0,
            adaptive,
            False,
            model,
            np.empty((3, 6)),
        )
        worst = max(worst, float(np.abs(state - run.states[k, 0]).max()))
    assert worst < 1e-8
    assert np.abs(run.states[:, 0, dyn.VX]).max() > 0.3  # it did drive and turn
    assert np.ptp(run.states[:, 0, dyn.PSI]) > 0.3


def test_a_state_gone_non_finite_gives_a_non_finite_estimate_not_a_stray_read():
    """A diverging run is reported as diverged: the gain lookup at a NaN speed stays inside
    its table and the NaN goes on into the estimate."""
    e = _experiment("obstacles=none", duration=1.0)
    row = pack(KALMAN, TYPICAL, e.law.nominal, e.law.nominal_substeps, e.plant.dt)
    model = nominal_model(e.law.nominal, e.law.nominal_substeps, e.plant.dt)
    for bad in (math.nan, math.inf):
        last = np.array([0.0, 0.0, 0.0, bad, 0.0, 0.0])
        state = np.array([0.0, 0.0, 0.0, 0.5, 0.0, 0.0])
        estimate_state(
            1,
            row,
            state,
            last,
            np.array([0.0, 1.0]),
            np.zeros(4),
            False,
            0.0,
            np.zeros((3, 4)),
            False,
            model,
            np.empty((3, 6)),
        )
        assert not np.isfinite(state).all()


@pytest.mark.parametrize(
    "overrides",
    [("asymmetry=symmetric",), ("asymmetry=asymmetric", "compensation=observer_integral")],
)
def test_with_exact_sensors_the_estimator_leaves_the_run_unchanged(overrides):
    """With no noise R = 0: the gain is the identity and the estimate the measurement (to
    rounding), so the observer's residual between estimates is its residual between
    measurements."""
    e = _experiment(*overrides, duration=10.0)
    plain = _run(e, sensors=SensorNoise())
    filtered = _run(e, sensors=SensorNoise(), estimator=KALMAN)
    assert np.allclose(filtered.states, plain.states, rtol=0, atol=1e-9)
    assert filtered.state_estimates is not None and plain.state_estimates is None
    assert np.allclose(filtered.state_estimates[:, 0], plain.states[:-1, 0, :6], atol=1e-9)


@pytest.mark.parametrize("asymmetry", ["symmetric", "asymmetric"])
def test_under_noise_the_estimate_is_far_closer_to_the_true_state_than_the_measurement(asymmetry):
    e = _experiment(f"asymmetry={asymmetry}", "compensation=observer", duration=25.0)
    run = _run(e, sensors=TYPICAL, estimator=KALMAN)
    true = run.states[:-1, 0, :6]
    raw = measured_states(run.states, TYPICAL.rows(e.seed, 1))[:-1, 0, :6]
    est = run.state_estimates[:, 0]
    raw_rms = np.sqrt(((raw - true) ** 2).mean(axis=0))
    est_rms = np.sqrt(((est - true) ** 2).mean(axis=0))
    # position and speed: less than half the measurement's error; the heading, whose
    # process noise allows for the yaw rate a wheel offset adds, less than 0.8 of it
    for i in (dyn.X, dyn.Y, dyn.VX):
        assert est_rms[i] < 0.5 * raw_rms[i], (i, est_rms, raw_rms)
    assert est_rms[dyn.PSI] < 0.8 * raw_rms[dyn.PSI], (est_rms, raw_rms)
    # the servo, whose model the filter trusts little (the asymmetric robot's is slower to
    # the right, weaker and late, which the nominal model does not know): no worse
    for i in (dyn.DELTA, dyn.OMEGA):
        assert est_rms[i] < raw_rms[i], (i, est_rms, raw_rms)


def test_the_filter_lowers_the_tracking_error_noise_adds_on_the_symmetric_robot():
    # without the observer: the shipped observer (0.44 s) low-passes the same noise on its
    # own, and with it the filter takes 16% off what noise adds (35% here)
    e = _experiment(duration=40.0)
    exact = _run(e).states
    noisy = _run(e, sensors=TYPICAL).states
    filtered = _run(e, sensors=TYPICAL, estimator=KALMAN).states

    def rms(states):
        refs = e.references()[0]
        err = np.hypot(states[:, 0, 0] - refs[:, 0], states[:, 0, 1] - refs[:, 1])
        return float(np.sqrt((err[500:] ** 2).mean()))

    added_raw, added_filtered = rms(noisy) - rms(exact), rms(filtered) - rms(exact)
    assert added_raw > 0
    assert added_filtered < 0.7 * added_raw, (rms(exact), rms(noisy), rms(filtered))


def test_a_filtered_robot_gives_the_same_run_alone_in_a_population_and_through_the_hook():
    experiments = [
        dataclasses.replace(
            _experiment(
                "asymmetry=asymmetric",
                f"seed={s}",
                "compensation=observer",
                "sensors=typical",
                "estimator=kalman",
                duration=15.0,
            )
        )
        for s in (0, 1)
    ]
    experiments = [dataclasses.replace(e, reference=experiments[0].reference) for e in experiments]
    population = run_population(experiments, threads=2)
    for b, e in enumerate(experiments):
        alone = e.run().metrics
        for name in ("rms_error", "rms_error_steady", "max_error"):
            assert population.metrics[name][b] == pytest.approx(alone[name], rel=1e-9), name
    e = experiments[0]
    compiled = _run(e, sensors=e.sensors, estimator=e.estimator)
    hooked = _run(
        e, sensors=e.sensors, estimator=e.estimator, correction=lambda k, s, r, c: np.zeros_like(c)
    )
    assert np.allclose(hooked.states, compiled.states, rtol=0, atol=1e-10)
    assert np.allclose(hooked.state_estimates, compiled.state_estimates, rtol=0, atol=1e-10)


def test_the_estimate_is_recorded_only_when_asked_and_only_with_an_estimator():
    e = _experiment("obstacles=none", duration=2.0)
    kept = _run(e, sensors=TYPICAL, estimator=KALMAN)
    assert kept.state_estimates.shape == (kept.commands.shape[0], 1, 6)
    assert _run(e, sensors=TYPICAL, estimator=KALMAN, record=()).state_estimates is None
    assert _run(e, sensors=TYPICAL).state_estimates is None
    assert _run(e, sensors=TYPICAL, estimator=EstimatorSettings()).state_estimates is None


def test_a_settings_value_out_of_range_names_the_key():
    with pytest.raises(ParameterError, match=r"^kind must be one of none, kalman"):
        EstimatorSettings(kind="ekf")
    for key in (
        "position_process_std",
        "heading_process_std",
        "speed_process_std",
        "steer_process_std",
        "steer_rate_process_std",
    ):
        for bad in (0.0, -1.0, math.nan, 1e9):
            with pytest.raises(ParameterError, match=rf"^{key} must "):
                EstimatorSettings(kind="kalman", **{key: bad})


@pytest.mark.parametrize(
    "override, message",
    [
        ("estimator.kind=ekf", "estimator.kind must be one of none, kalman (got 'ekf')"),
        (
            "estimator.speed_process_std=0",
            "estimator.speed_process_std must be in (0, 100] (got 0)",
        ),
        (
            "estimator.heading_process_std=-1",
            "estimator.heading_process_std must be in (0, 10] (got -1)",
        ),
        ("+estimator.gain=1", "estimator.gain: unknown key 'gain'; keys in estimator: kind, "),
    ],
)
def test_a_bad_estimator_value_is_one_line_exit_2(override, message, tmp_path, monkeypatch):
    monkeypatch.setenv("ACKERMANN_RESULTS", str(tmp_path))
    out = runner.invoke(app, ["simulate", "obstacles=none", "sim.duration=1", override])
    assert out.exit_code == 2, out.output
    assert len(out.output.strip().splitlines()) == 1 and message in out.output, out.output
    assert not (tmp_path / "simulate").exists()


def test_the_turn_test_refuses_an_estimator():
    with pytest.raises(UsageError, match=r"^estimator: the state estimator feeds the tracking"):
        build_simulation(
            compose("simulate", ["scenario=turn_test", "estimator=kalman"]), plan=False
        )


@pytest.mark.parametrize("estimator", ["none", "kalman"])
def test_timeseries_holds_the_estimate_beside_the_true_state(estimator, tmp_path, monkeypatch):
    import pandas as pd  # noqa: PLC0415

    monkeypatch.setenv("ACKERMANN_RESULTS", str(tmp_path))
    out = runner.invoke(
        app,
        [
            "simulate",
            "obstacles=none",
            "sim.duration=2",
            "sensors=typical",
            f"estimator={estimator}",
            "compensation=observer",
            "output.figures=false",
        ],
    )
    assert out.exit_code == 0, out.output
    (run_dir,) = list((tmp_path / "simulate").glob("*/"))
    assert (run_dir / "metrics.csv").is_file()
    ts = pd.read_csv(run_dir / "timeseries.csv")
    names = ["x", "y", "psi", "v_x", "delta", "omega_delta"]
    if estimator == "none":
        assert not any(c.endswith("_estimated") for c in ts.columns)
        return
    assert list(ts.columns[-6:]) == [f"{n}_estimated" for n in names]  # added at the end
    assert ts[f"{names[0]}_estimated"].isna().tolist() == [False] * (len(ts) - 1) + [True]
    speed_error = (ts["v_x_estimated"] - ts["v_x"]).iloc[:-1]
    assert np.sqrt((speed_error**2).mean()) < 0.5 * TYPICAL.speed_std


def test_a_compensation_object_needs_no_estimator_and_the_plain_loop_is_unchanged():
    e = _experiment("obstacles=none", duration=2.0)
    comp = Compensation(source="observer")
    a = run_closed_loop(
        e.plant,
        e.law,
        e.initial_state(),
        e.references(),
        compensation=comp,
        sensors=TYPICAL,
        seed=1,
    )
    b = run_closed_loop(
        e.plant,
        e.law,
        e.initial_state(),
        e.references(),
        compensation=comp,
        sensors=TYPICAL,
        seed=1,
        estimator=EstimatorSettings(),
    )
    assert np.array_equal(a.states, b.states)
