"""The tracking law's dead-time predictor: the prediction is the true plant's state at the
command's arrival (symmetric robot, no noise, no-slip plant), it helps where the dead time
dominates the error, the identified dead time converges to the true one, and the predictor
runs the same in the hook path, a population and the CLI."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import make_plant
from typer.testing import CliRunner

from ackermann.cli.app import app
from ackermann.core import dynamics as dyn
from ackermann.core.closed_loop import run_closed_loop
from ackermann.core.compensation import Compensation
from ackermann.core.controller import ControllerGains, TrackingLaw
from ackermann.core.experiment import ClosedLoopExperiment, MapSpec, SimSettings
from ackermann.core.measurement import SensorNoise, measured_states
from ackermann.core.params import AsymmetryParams, ParameterError, RobotParams
from ackermann.core.population import run_population
from ackermann.core.predictor import (
    PredictorSettings,
    identify_dead_time,
    predict,
    predict_state,
    predictor_arrays,
    predicts,
    split,
)

CONF = Path(__file__).resolve().parents[1] / "conf"
OPEN = MapSpec(start=[0.0, 0.0], goal=[4.0, 0.0], obstacles=[])
SHORT = SimSettings(duration=20.0)
runner = CliRunner()


@pytest.mark.parametrize("dead_time", [0.03, 0.025, 0.004])
def test_the_prediction_is_the_true_plants_state_at_the_arrival(dead_time):
    law = TrackingLaw.design(RobotParams(), ControllerGains(), 0.01)
    plant = make_plant(
        asymmetry=AsymmetryParams(steer_dead_time=dead_time), substeps=law.nominal_substeps
    )
    t = plant.dt * np.arange(200)
    cmds = np.zeros((200, 1, 2))
    cmds[:, 0, 0] = 0.8 * np.sin(2.1 * t) + (t > 0.9) * 0.6  # a step: the history matters
    cmds[:, 0, 1] = 5.0
    run = plant.rollout(plant.initial_state(1, v_x=0.4), cmds)[:, 0]
    n, f = split(dead_time, plant.dt)
    out = np.empty(plant.n_states)
    for k in (0, 3, 91, 150):
        predict_state(
            run[k], dead_time, cmds, k, 0, 5.0, law.nominal, plant.dt, law.nominal_substeps, out
        )
        if f == 0.0:  # the arrival is a sample: the plant's state there
            assert np.abs(out[:6] - run[k + n, :6]).max() < 1e-12
            continue
        # mid-period: carried on to the period's end under the command that arrives there,
        # it is the plant's next sample
        motion = (*out[:4], 0.0, 0.0, out[4], out[5])
        end = dyn.hold(
            motion,
            cmds[k, 0, 0],
            5.0,
            law.nominal,
            False,
            (f * plant.dt, plant.dt),
            plant.dt,
            law.nominal_substeps,
        )
        state = np.array(end)[[0, 1, 2, 3, 6, 7]]
        assert np.abs(state - run[k + n + 1, :6]).max() < 1e-12
    moved = np.abs(out[:6] - run[150, :6]).max()
    assert moved > 1e-4  # the prediction is not the state it started from


def test_the_prediction_holds_the_drive_the_law_asks_for_now():
    # the drive acts undelayed: over the horizon the prediction holds the voltage given (the
    # law's of now), and the last one sent when none is given
    law = TrackingLaw.design(RobotParams(), ControllerGains(), 0.01)
    pred = predictor_arrays(PredictorSettings(kind="known", dead_time=0.05).pack(0.01), 6)
    assert predicts(pred, 0)
    assert not predicts(predictor_arrays(PredictorSettings().pack(0.01), 6), 0)
    state = np.array([0.0, 0.0, 0.0, 0.5, 0.1, 0.0])
    cmds = np.zeros((10, 1, 2))
    cmds[:, 0, 0], cmds[:, 0, 1] = 0.2, 3.0
    refs = np.zeros((20, 6))
    expected = np.empty(6)
    for drive, held in ((6.0, 6.0), (math.nan, 3.0)):
        assert predict(
            state, refs, 5, cmds, 0, law.nominal, 0.01, law.nominal_substeps, pred, 0, False, drive
        )
        predict_state(
            state, 0.05, cmds, 5, 0, held, law.nominal, 0.01, law.nominal_substeps, expected
        )
        assert np.array_equal(pred[6][0, :6], expected)
    assert pred[6][0, dyn.VX] != predict_state_vx(state, cmds, law, 6.0)


def predict_state_vx(state: np.ndarray, cmds: np.ndarray, law: TrackingLaw, u2: float) -> float:
    out = np.empty(6)
    predict_state(state, 0.05, cmds, 5, 0, u2, law.nominal, 0.01, law.nominal_substeps, out)
    return float(out[dyn.VX])


def _asymmetric(dead_time: float) -> AsymmetryParams:
    values = yaml.safe_load((CONF / "asymmetry" / "asymmetric.yaml").read_text())
    return AsymmetryParams(**{**values, "steer_dead_time": dead_time})


def _rms(asymmetry: AsymmetryParams, kind: str, plant_kind: str = "kinematic") -> float:
    e = ClosedLoopExperiment.create(
        OPEN,
        asymmetry=asymmetry,
        sim=SHORT,
        plant_kind=plant_kind,
        predictor=PredictorSettings(kind=kind),
    )
    return float(e.run().metrics["rms_error_steady"])


@pytest.mark.parametrize("plant_kind", ["kinematic", "dynamic"])
def test_the_known_dead_time_predictor_removes_a_long_dead_times_error(plant_kind):
    """The asymmetric preset with a dead time long enough to dominate its error (0.12 s: the
    error is 4-6 times the preset's without prediction; the prediction removes at least three
    quarters of what the dead time adds (85-90% here): the rest is the nominal model's
    mismatch over the horizon)."""
    late = _asymmetric(0.12)
    plain, predicted = _rms(late, "none", plant_kind), _rms(late, "known", plant_kind)
    base = _rms(_asymmetric(0.0), "none", plant_kind)
    assert plain > 3 * base, (plain, base)
    assert predicted - base < 0.25 * (plain - base), (plain, predicted, base)


@pytest.mark.parametrize("plant_kind, within", [("kinematic", 1.1), ("dynamic", 1.4)])
def test_on_its_own_model_with_the_predictor_the_asymmetric_preset_tracks_as_the_symmetric_robot(
    plant_kind, within
):
    # every knob of the preset known (controller.model=known) and its 0.05 s dead time
    # predicted: on the no-slip plant the model is exact and the cost of the asymmetry is gone
    # (1.005x here); the slip plant's tires are inverted in quasi-steady state only (1.23x).
    # The nominal law with the observer, the best it has without the model, is 8.7x / 2.3x.
    def rms(asymmetry, **kw):
        e = ClosedLoopExperiment.create(
            OPEN, asymmetry=asymmetry, sim=SHORT, plant_kind=plant_kind, **kw
        )
        return float(e.run().metrics["rms_error_steady"])

    preset = _asymmetric(0.05)
    symmetric = rms(AsymmetryParams())
    known = rms(
        preset, gains=ControllerGains(model="known"), predictor=PredictorSettings(kind="known")
    )
    observer = rms(preset, compensation=Compensation(source="observer"))
    assert known < within * symmetric, (known, symmetric)
    assert known < 0.6 * observer, (known, observer)


@pytest.mark.parametrize("dead_time", [0.03, 0.025])
def test_the_identified_dead_time_converges_to_the_true_one_without_noise(dead_time):
    settings = PredictorSettings(kind="identified")
    e = ClosedLoopExperiment.create(
        OPEN,
        asymmetry=AsymmetryParams(steer_dead_time=dead_time),
        sim=SimSettings(duration=10.0),
        predictor=settings,
    )
    run = run_closed_loop(e.plant, e.law, e.initial_state(), e.references(), predictor=settings)
    found = identify_dead_time(
        settings, e.law.nominal, e.plant.dt, run.states[:, 0, dyn.DELTA], run.commands[:, 0]
    )
    assert found[-1] == pytest.approx(dead_time, abs=1e-12)
    assert np.abs(found[len(found) // 4 :] - dead_time).max() < 1e-12  # and stays there
    # the loop predicted over what it found: it is the known predictor's run from then on
    known = run_closed_loop(
        e.plant, e.law, e.initial_state(), e.references(), predictor=PredictorSettings(kind="known")
    )
    assert not np.array_equal(run.commands, known.commands)  # it started from 0
    assert np.abs(run.states[-1, 0, :2] - known.states[-1, 0, :2]).max() < 1e-3


def test_on_the_robots_own_model_the_bank_identifies_through_both_branches():
    # the slow, weak right branch known to the law: each hypothesis runs the branch its
    # command drives, so the true dead time is found exactly (a one-branch bank would read
    # the right branch's extra lag as dead time)
    settings = PredictorSettings(kind="identified")
    asymmetry = AsymmetryParams(
        steer_time_constant_right=0.05, steer_gain_right=0.85, steer_dead_time=0.03
    )
    e = ClosedLoopExperiment.create(
        OPEN,
        asymmetry=asymmetry,
        sim=SimSettings(duration=10.0),
        gains=ControllerGains(model="known"),
        predictor=settings,
    )
    run = run_closed_loop(e.plant, e.law, e.initial_state(), e.references(), predictor=settings)
    steering = run.commands[:, 0, 0]
    assert steering.max() > 0.05 and steering.min() < -0.05  # both branches driven
    found = identify_dead_time(
        settings, e.law.nominal, e.plant.dt, run.states[:, 0, dyn.DELTA], run.commands[:, 0]
    )
    assert np.abs(found[len(found) // 4 :] - 0.03).max() < 1e-12


def test_the_identification_works_through_the_measurement_noise_path():
    """With noisy sensors the bank reads the noisy angle (the loop's measurement, replayed):
    the loop stays finite and the estimate within the bank."""
    settings = PredictorSettings(kind="identified")
    noise = SensorNoise(steer_std=0.003)
    e = ClosedLoopExperiment.create(
        OPEN,
        asymmetry=AsymmetryParams(steer_dead_time=0.03),
        sim=SimSettings(duration=10.0),
        predictor=settings,
        sensors=noise,
    )
    run = run_closed_loop(
        e.plant,
        e.law,
        e.initial_state(),
        e.references(),
        predictor=settings,
        sensors=noise,
        seed=e.seed,
    )
    assert np.isfinite(run.states).all()
    seen = measured_states(run.states, noise.rows(e.seed, 1))[:, 0, dyn.DELTA]
    assert np.abs(seen - run.states[:, 0, dyn.DELTA]).max() > 1e-3  # the noise is there
    found = identify_dead_time(settings, e.law.nominal, e.plant.dt, seen, run.commands[:, 0])
    assert np.isfinite(found).all()
    assert 0.0 <= found.min() and found.max() <= settings.max_dead_time


@pytest.mark.parametrize("kind", ["known", "identified"])
def test_the_hook_path_and_a_population_run_the_same_predictor(kind):
    settings = PredictorSettings(kind=kind)
    e = ClosedLoopExperiment.create(
        OPEN, asymmetry=_asymmetric(0.035), sim=SimSettings(duration=8.0), predictor=settings
    )
    compiled = run_closed_loop(
        e.plant, e.law, e.initial_state(), e.references(), predictor=settings
    )
    hooked = run_closed_loop(
        e.plant,
        e.law,
        e.initial_state(),
        e.references(),
        predictor=settings,
        correction=lambda k, s, r, c: np.zeros_like(c),
    )
    assert np.array_equal(compiled.states, hooked.states)
    plain = run_closed_loop(e.plant, e.law, e.initial_state(), e.references())
    assert not np.array_equal(compiled.commands, plain.commands)
    other = ClosedLoopExperiment.create(
        OPEN, asymmetry=_asymmetric(0.031), sim=SimSettings(duration=8.0), predictor=settings
    )
    pop = run_population([e, other])
    for b, one in enumerate((e, other)):
        alone = one.run().metrics
        for name in ("rms_error_steady", "max_error"):
            assert math.isclose(pop.metrics[name][b], alone[name], rel_tol=1e-9), name


@pytest.mark.parametrize(
    "values, message",
    [
        ({"kind": "guess"}, "kind must be one of none, known, identified"),
        ({"dead_time": -0.01}, "dead_time must be in [0, 1]"),
        ({"resolution": 0.0}, "resolution must be in (0, 1]"),
        ({"max_dead_time": 1.0, "resolution": 1e-4}, "at most 1000"),
    ],
)
def test_predictor_settings_refuse_what_they_cannot_do(values, message):
    with pytest.raises(ParameterError) as info:
        PredictorSettings(**values)
    assert message in str(info.value)


@pytest.mark.parametrize(
    "override, message",
    [
        ("predictor.kind=guess", "predictor.kind must be one of none, known, identified"),
        ("predictor.dead_time=2", "predictor.dead_time must be in [0, 1]"),
        ("predictor.window=0", "predictor.window must be in (0, 10]"),
    ],
)
def test_bad_predictor_keys_are_one_line_errors(override, message, tmp_path, monkeypatch):
    monkeypatch.setenv("ACKERMANN_RESULTS", str(tmp_path / "r"))
    out = runner.invoke(app, ["simulate", "predictor=known", override])
    assert out.exit_code == 2, out.output
    assert message in out.output and len(out.output.strip().splitlines()) == 1
    assert "Traceback" not in out.output and not (tmp_path / "r").exists()


def test_the_turn_test_refuses_a_predictor(tmp_path, monkeypatch):
    monkeypatch.setenv("ACKERMANN_RESULTS", str(tmp_path / "r"))
    out = runner.invoke(app, ["simulate", "scenario=turn_test", "predictor=identified"])
    assert out.exit_code == 2 and "use it with scenario=closed_loop" in out.output, out.output


def test_simulate_with_a_predictor_and_a_fractional_dead_time(tmp_path, monkeypatch):
    monkeypatch.setenv("ACKERMANN_RESULTS", str(tmp_path))
    lean = ["obstacles=none", "sim.duration=5", "output.figures=false", "output.timeseries=false"]
    out = runner.invoke(
        app, ["simulate", "predictor=known", "asymmetry.steer_dead_time=0.037", *lean]
    )
    assert out.exit_code == 0, out.output
    (run_dir,) = (tmp_path / "simulate").iterdir()
    info = json.loads((run_dir / "run.json").read_text())
    assert info["steer_dead_time_steps"] == 4 and info["steer_dead_time"] == pytest.approx(0.037)


def test_simulate_on_the_robots_own_model(tmp_path, monkeypatch):
    # controller.model=known from the command line: the law takes the run's asymmetry as
    # known, and its saved config says so
    monkeypatch.setenv("ACKERMANN_RESULTS", str(tmp_path))
    lean = ["obstacles=none", "sim.duration=5", "output.figures=false", "output.timeseries=false"]
    runs = {}
    for model in ("nominal", "known"):
        out = runner.invoke(
            app,
            [
                "simulate",
                "asymmetry=asymmetric",
                "predictor=known",
                f"controller.model={model}",
                f"hydra.run.dir={tmp_path / model}",
                *lean,
            ],
        )
        assert out.exit_code == 0, out.output
        config = yaml.safe_load((tmp_path / model / ".hydra" / "config.yaml").read_text())
        assert config["controller"]["model"] == model
        with open(tmp_path / model / "metrics.csv", newline="") as fh:
            runs[model] = float(next(csv.DictReader(fh))["rms_error_steady"])
    assert runs["known"] < 0.5 * runs["nominal"], runs
    bad = runner.invoke(app, ["simulate", "controller.model=exact", *lean])
    assert bad.exit_code == 2 and "controller.model must be one of nominal, known" in bad.output
