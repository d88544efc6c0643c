"""Measurement noise: the controller reads the measured state, the plant integrates the true
one; the noise is white, seeded, and the same in a single run, a stacked batch and a
compiled population; the observer and the adaptive features difference the measurements."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ackermann.cli.runner import compose
from ackermann.conf.assembly import build_simulation
from ackermann.core.closed_loop import run_closed_loop
from ackermann.core.compensation import Compensation
from ackermann.core.controller import track
from ackermann.core.experiment import ClosedLoopExperiment
from ackermann.core.measurement import N_NOISE, SensorNoise, gaussian, measured_states
from ackermann.core.population import run_population
from ackermann.core.residual import (
    ADAPTIVE_FEATURES,
    FEATURE_IDS,
    FEATURES,
    Network,
    dataset_arrays,
)

TYPICAL = SensorNoise(
    position_std=0.01, heading_std=0.005, speed_std=0.01, steer_std=0.003, steer_rate_std=0.4
)


def _experiment(*overrides: str) -> ClosedLoopExperiment:
    setup = build_simulation(compose("simulate", ["sim.duration=30", *overrides]))
    assert setup.experiment is not None
    return setup.experiment


def test_the_noise_is_standard_normal_and_white():
    n = 100_000
    seed = np.uint64(11)
    x = np.array([gaussian(seed, 0, k, 0) for k in range(n)])
    other_channel = np.array([gaussian(seed, 0, k, 1) for k in range(n)])
    other_robot = np.array([gaussian(seed, 1, k, 0) for k in range(n)])
    other_seed = np.array([gaussian(np.uint64(12), 0, k, 0) for k in range(n)])
    se = 1 / np.sqrt(n)  # standard error of a mean / a correlation of independent samples
    assert abs(x.mean()) < 5 * se
    assert abs(x.std() - 1) < 5 * se
    assert abs(np.mean(x**4) - 3) < 0.1  # Gaussian tails (kurtosis 3, sd of the estimate ~0.03)
    assert abs(np.mean(x > 1.959964) - 0.025) < 5 * np.sqrt(0.025 * 0.975 / n)
    for y in (x[1:], other_channel, other_robot, other_seed):
        assert abs(np.corrcoef(x[: len(y)], y)[0, 1]) < 5 * se


def test_noise_free_sensors_measure_the_true_state():
    states = np.random.default_rng(0).normal(size=(20, 3, 8))
    rows = SensorNoise().rows(5, 3)
    assert np.array_equal(measured_states(states, rows), states)
    noisy = measured_states(states, TYPICAL.rows(5, 3)) - states
    # x, y, psi, v_x, delta, omega_delta carry noise of their own size; v_y and yaw rate none
    stds = noisy.reshape(-1, 8).std(axis=0)
    want = [0.01, 0.01, 0.005, 0.01, 0.003, 0.4]
    assert stds[:6] == pytest.approx(want, rel=0.35)
    assert (stds[6:] == 0).all()


def test_the_law_reads_the_measured_state_and_the_plant_integrates_the_true_one():
    e = _experiment("asymmetry=asymmetric")
    refs = e.references()
    run = run_closed_loop(e.plant, e.law, e.initial_state(), refs, sensors=TYPICAL, seed=7)
    seen = measured_states(run.states, TYPICAL.pack(7)[None])
    for k in range(0, run.commands.shape[0], 97):  # the law's memory: its intended angle
        intended = run.steer_demand[k - 1, 0] if k > 0 else np.nan
        u1, u2, _ = track(seen[k, 0], refs[0, k], e.law.nominal, e.law.packed_gains, intended)
        assert run.commands[k, 0].tolist() == [u1, u2]
    # the recorded commands replayed open loop on the plant give the recorded true states
    replay = e.plant.rollout(run.states[0], run.commands)
    assert np.array_equal(replay, run.states)
    exact = run_closed_loop(e.plant, e.law, e.initial_state(), refs)
    assert not np.allclose(exact.states, run.states)


def test_a_run_with_noise_is_reproducible_and_its_seed_matters():
    e = _experiment()
    args = (e.plant, e.law, e.initial_state(), e.references())
    a = run_closed_loop(*args, sensors=TYPICAL, seed=3)
    b = run_closed_loop(*args, sensors=TYPICAL, seed=3)
    c = run_closed_loop(*args, sensors=TYPICAL, seed=4)
    assert np.array_equal(a.states, b.states)
    assert not np.array_equal(a.states, c.states)
    zero = run_closed_loop(*args, sensors=SensorNoise(), seed=3)
    assert np.array_equal(zero.states, run_closed_loop(*args).states)


def test_a_noisy_robot_in_a_population_gives_its_metrics_run_alone():
    experiments = [
        dataclasses.replace(
            _experiment("asymmetry=asymmetric", f"seed={s}", "compensation=observer"),
            sensors=TYPICAL,
        )
        for s in (0, 1, 2)
    ]
    experiments = [dataclasses.replace(e, reference=experiments[0].reference) for e in experiments]
    population = run_population(experiments, threads=2)
    for b, e in enumerate(experiments):
        alone = e.run().metrics
        for name in ("rms_error", "rms_error_steady", "max_error", "min_clearance"):
            got = population.metrics[name][b]
            assert abs(got - alone[name]) <= 1e-9 * abs(alone[name]), name
    # their seeds draw different noise
    assert len(set(population.metrics["rms_error"].tolist())) == 3


def test_the_observer_and_the_adaptive_features_low_pass_the_measured_residual():
    """The compiled observer (time constant 3 s) and the offline adaptive feature d_psi_lp3s
    of the same measured run are two computations of one quantity."""
    e = _experiment("asymmetry=asymmetric")
    refs = e.references()
    comp = Compensation(source="observer", observer_time_constant=3.0)
    run = run_closed_loop(
        e.plant, e.law, e.initial_state(), refs, compensation=comp, sensors=TYPICAL, seed=2
    )
    seen = measured_states(run.states, TYPICAL.pack(2)[None])
    law_commands = run.commands - run.corrections
    ids = np.array([FEATURE_IDS[f] for f in FEATURES], dtype=np.int64)
    feats, targets = dataset_arrays(
        seen,
        refs,
        run.commands,
        law_commands,
        e.law.nominal,
        e.law.packed_gains,
        ids,
        False,
        e.law.nominal_substeps,
    )
    for j, target in enumerate(("d_long", "d_lat", "d_psi", "d_vx")):
        offline = feats[:, 0, FEATURES.index(f"{target}_lp3s")]
        assert np.allclose(run.estimates[:, 0, j], offline, rtol=1e-9, atol=1e-15), target
    # the filter of the last step's measured residual: one period later it holds it
    lp = feats[:, 0, FEATURES.index("d_psi_lp300ms")]
    alpha = 0.01 / 0.31
    assert lp[5] == pytest.approx(lp[4] + alpha * (targets[4, 0, 2] - lp[4]), rel=1e-12)


def test_a_network_on_adaptive_features_sees_in_the_loop_what_it_is_trained_on():
    e = _experiment("asymmetry=asymmetric")
    refs = e.references()
    names = ("v_x", "delta", *ADAPTIVE_FEATURES)
    rng = np.random.default_rng(1)
    layers = [
        (rng.normal(size=(6, len(names))) * 0.3, rng.normal(size=6) * 0.1),
        (rng.normal(size=(4, 6)) * 0.3, np.zeros(4)),
    ]
    stats = np.ones(len(names))
    net = Network(
        names, layers, False, np.zeros(len(names)), stats * 1e-3, np.zeros(4), np.full(4, 1e-4)
    )
    comp = Compensation(source="network", filter_time_constant=0.0)  # no low-pass: r = output
    run = run_closed_loop(
        e.plant,
        e.law,
        e.initial_state(),
        refs,
        compensation=comp,
        network=net,
        sensors=TYPICAL,
        seed=9,
    )
    assert np.abs(run.corrections).max() > 0
    seen = measured_states(run.states, TYPICAL.pack(9)[None])
    feats, _ = dataset_arrays(
        seen,
        refs,
        run.commands,
        run.commands - run.corrections,
        e.law.nominal,
        e.law.packed_gains,
        net.feature_ids,
        False,
        e.law.nominal_substeps,
    )
    assert np.allclose(run.estimates[:, 0], net.predict(feats[:, 0]), rtol=1e-9, atol=1e-12)


def test_any_seed_draws_its_own_noise_and_rows_must_fit_the_batch():
    e = _experiment()
    args = (e.plant, e.law, e.initial_state(), e.references())
    big = [
        run_closed_loop(*args, sensors=TYPICAL, seed=s).states[-1, 0, 0]
        for s in (3, 2**40 + 3, 2**64 + 3)
    ]
    assert big[0] != big[1] and big[2] == big[0]  # seeds are taken modulo 2^64
    states = np.zeros((5, 2, 6))
    with pytest.raises(ValueError, match=rf"rows must be \(2, {N_NOISE}\)"):
        measured_states(states, TYPICAL.pack(1)[None])
    two = measured_states(states, TYPICAL.rows(1, 2))
    assert not np.array_equal(two[:, 0], two[:, 1])  # two robots, two streams
    moved = measured_states(states, TYPICAL.rows(1, [7, 8]))
    assert np.array_equal(moved[:, 0], measured_states(states[:, :1], TYPICAL.rows(1, [7]))[:, 0])


def test_a_correction_hook_reads_the_measured_states():
    e = _experiment("asymmetry=asymmetric")
    seen = []

    def hook(k, states, references, commands):
        seen.append(states.copy())
        return np.zeros_like(commands)

    run = run_closed_loop(
        e.plant, e.law, e.initial_state(), e.references(), correction=hook, sensors=TYPICAL, seed=4
    )
    measured = measured_states(run.states, TYPICAL.rows(4, 1))
    assert np.array_equal(np.stack(seen), measured[:-1])
    compiled = run_closed_loop(
        e.plant, e.law, e.initial_state(), e.references(), sensors=TYPICAL, seed=4
    )
    assert np.allclose(compiled.states, run.states, rtol=0, atol=1e-10)


def test_metrics_csv_writes_a_large_seed_exactly(tmp_path, monkeypatch):
    from typer.testing import CliRunner  # noqa: PLC0415

    from ackermann.cli.app import app  # noqa: PLC0415

    monkeypatch.setenv("ACKERMANN_RESULTS", str(tmp_path))
    out = CliRunner().invoke(
        app, ["simulate", "sim.duration=2", "seed=12345678901", "sensors=typical"]
    )
    assert out.exit_code == 0, out.output
    (metrics,) = list((tmp_path / "simulate").glob("*/metrics.csv"))
    header, row = metrics.read_text().splitlines()
    assert dict(zip(header.split(","), row.split(","), strict=True))["seed"] == "12345678901"


def test_the_gyro_is_measured_on_the_slip_plant_only():
    # index 7 is the slip plant's yaw rate; on the no-slip plant it may be the dead-time line
    gyro = SensorNoise(yaw_rate_std=0.002)
    states = np.zeros((4000, 1, 8))
    slip = measured_states(states, gyro.rows(3, 1, gyro=True))[:, 0]
    assert np.std(slip[:, 7]) == pytest.approx(0.002, rel=0.05)
    assert np.all(slip[:, :7] == 0.0)  # the other channels are zero-std here
    no_slip = measured_states(states, gyro.rows(3, 1))[:, 0]
    assert np.all(no_slip == 0.0)
    with pytest.raises(ValueError, match="yaw_rate_std"):
        SensorNoise(yaw_rate_std=6.0)
