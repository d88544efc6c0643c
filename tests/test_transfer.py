"""Training data from a population of robots (``data.asymmetry_ranges``) and under
measurement noise (``sensors``): each course's robot is drawn from the ranges, the courses
stay those of the one-robot dataset, and bad ranges are refused on one line."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from ackermann.cli.app import app
from ackermann.core.controller import ControllerGains
from ackermann.core.measurement import SensorNoise
from ackermann.core.params import AsymmetryParams, ParameterError, RobotParams
from ackermann.core.planner import PlannerParams
from ackermann.core.training_data import DataSettings, draw_asymmetry, forward_mean, generate

runner = CliRunner()
SMALL = ["data.trajectories=4", "data.samples=400", "train.epochs=1", "data.max_distance=5"]
RANGES = {
    "steer_misalignment_deg": [-2.0, 2.0],
    "steer_dead_time": [0.0, 0.08],
    "drive_torque_right": [0.8, 1.2],
}


def test_a_drawn_robot_keeps_to_its_ranges():
    rng = np.random.default_rng(0)
    base = AsymmetryParams(steer_gain_right=0.85)
    drawn = [draw_asymmetry(rng, base, RANGES, 0.01) for _ in range(400)]
    mis = np.array([d.steer_misalignment_deg for d in drawn])
    dead = np.array([d.steer_dead_time for d in drawn])
    assert mis.min() >= -2 and mis.max() <= 2 and abs(mis.mean()) < 0.25  # uniform: sd 1.15
    assert dead.min() >= 0 and dead.max() <= 0.08 and abs(dead.mean() - 0.04) < 0.005
    assert np.abs(dead / 0.01 - np.round(dead / 0.01)).max() > 0.1  # not rounded to samples
    assert all(d.steer_gain_right == 0.85 for d in drawn)  # the keys not drawn stay the base's


def _data(**kw):
    settings = DataSettings(trajectories=4, samples=800, seed=5, max_distance=5.0, **kw)
    return generate(
        settings,
        RobotParams(),
        AsymmetryParams(steer_misalignment_deg=1.5),
        plant_kind="kinematic",
        dt=0.01,
        surface=None,
        planner=PlannerParams(),
        gains=ControllerGains(),
    )


def test_a_population_dataset_has_the_same_courses_and_other_robots():
    one, many = _data(), _data(asymmetry_ranges=RANGES)
    # the same courses, sampled at the same instants: the reference features agree
    assert np.array_equal(one.trajectory, many.trajectory)
    assert np.array_equal(one.time, many.time)
    ref = [one.feature_names.index(f) for f in ("x_ref", "y_ref", "dx_ref", "dy_ref")]
    assert np.array_equal(one.features[:, ref], many.features[:, ref])
    # another robot on each course: a steady heading residual of each course's own sign
    psi = one.target_names.index("d_psi")
    per_course = [np.median(many.targets[many.trajectory == b, psi]) for b in range(4)]
    single = [np.median(one.targets[one.trajectory == b, psi]) for b in range(4)]
    assert np.ptp(per_course) > 5 * np.ptp(single)
    again = _data(asymmetry_ranges=RANGES)
    assert np.array_equal(again.features, many.features)


def test_noisy_training_data_hold_the_measured_residuals():
    exact = _data()
    noisy = generate(
        DataSettings(trajectories=4, samples=800, seed=5, max_distance=5.0),
        RobotParams(),
        AsymmetryParams(steer_misalignment_deg=1.5),
        plant_kind="kinematic",
        dt=0.01,
        surface=None,
        planner=PlannerParams(),
        gains=ControllerGains(),
        sensors=SensorNoise(heading_std=0.005),
    )
    psi = exact.target_names.index("d_psi")
    # a heading residual differences two measured headings: its noise is sqrt(2) * 0.005
    spread = np.std(noisy.targets[:, psi] - np.median(noisy.targets[:, psi]))
    assert spread == pytest.approx(np.sqrt(2) * 0.005, rel=0.15)
    assert np.std(exact.targets[:, psi]) < 0.1 * spread


@pytest.mark.parametrize(
    "ranges, message",
    [
        (
            {"steer_misalignment": [-1, 1]},
            "asymmetry_ranges.steer_misalignment is not an asymmetry key that can be drawn",
        ),
        ({"steer_misalignment_deg": [2, -2]}, "two finite numbers with low <= high"),
        ({"steer_misalignment_deg": [1]}, "must be [low, high]"),
        (
            {"drive_torque_right": [0.5, 3.0]},
            "asymmetry_ranges.drive_torque_right end 3: drive_torque_right must be in [0, 2]",
        ),
    ],
)
def test_bad_ranges_are_refused(ranges, message):
    with pytest.raises(ParameterError, match=None) as info:
        DataSettings(asymmetry_ranges=ranges)
    assert message in str(info.value)


def test_train_residual_on_a_noisy_population_records_how(tmp_path, monkeypatch):
    monkeypatch.setenv("ACKERMANN_RESULTS", str(tmp_path))
    out = runner.invoke(
        app,
        [
            "train-residual",
            "data.trajectories=4",
            "data.samples=400",
            "train.epochs=2",
            "data.max_distance=5",
            "sensors=typical",
            "features=adaptive",
            "data.asymmetry_ranges={steer_misalignment_deg: [-2, 2]}",
        ],
    )
    assert out.exit_code == 0, out.output
    (run_dir,) = list((tmp_path / "train-residual").iterdir())
    config = yaml.safe_load((run_dir / ".hydra" / "config.yaml").read_text())
    assert config["data"]["asymmetry_ranges"] == {"steer_misalignment_deg": [-2, 2]}
    assert config["sensors"]["position_std"] == 0.01
    (info,) = list((tmp_path / "residual" / "datasets").glob("*.json"))
    recorded = json.loads(info.read_text())
    assert recorded["sensors"]["heading_std"] == 0.005
    assert recorded["data"]["asymmetry_ranges"] == {"steer_misalignment_deg": [-2, 2]}


@pytest.mark.parametrize("horizon", [1, 3, 50])
def test_the_multi_step_target_is_the_mean_of_the_next_steps(horizon):
    t = np.random.default_rng(2).normal(size=(40, 3, 4))
    want = np.stack([t[k : k + horizon].mean(axis=0) for k in range(40)])
    assert np.allclose(forward_mean(t, horizon), want, rtol=1e-12, atol=1e-14)


def test_two_runs_that_fill_the_same_dataset_cache_at_once_do_not_collide(tmp_path):
    """Two trainings with the same data settings write the same cache file: each through a
    temporary file of its own, the last rename wins, and the file is whole."""
    from concurrent.futures import ThreadPoolExecutor  # noqa: PLC0415

    from ackermann.core.training_data import Dataset  # noqa: PLC0415

    data = _data()
    target = tmp_path / "cache.npz"
    with ThreadPoolExecutor(4) as pool:
        list(pool.map(lambda _: data.save(target), range(8)))
    assert np.array_equal(Dataset.load(target).features, data.features)
    assert [p.name for p in tmp_path.iterdir()] == ["cache.npz"]


def test_a_population_of_slip_plants_with_other_sub_steps_is_simulated():
    """Rear stiffness changes the automatic sub-steps, and a stacked batch shares them."""
    settings = DataSettings(
        trajectories=4,
        samples=400,
        seed=2,
        max_distance=5.0,
        asymmetry_ranges={"rear_stiffness_right": [0.6, 1.0], "steer_dead_time": [0.0, 0.02]},
    )
    data = generate(
        settings,
        RobotParams(),
        AsymmetryParams(),
        plant_kind="dynamic",
        dt=0.01,
        surface=None,
        planner=PlannerParams(),
        gains=ControllerGains(),
    )
    assert np.isfinite(data.targets).all() and len(np.unique(data.trajectory)) == 4


def test_a_dead_time_range_within_one_period_is_drawn_inside_it():
    rng = np.random.default_rng(3)
    drawn = [
        draw_asymmetry(
            rng, AsymmetryParams(), {"steer_dead_time": [0.003, 0.007]}, 0.01
        ).steer_dead_time
        for _ in range(300)
    ]
    assert 0.003 <= min(drawn) < 0.0035 and 0.0065 < max(drawn) <= 0.007
    with pytest.raises(ParameterError, match="target_horizon must be a whole number"):
        DataSettings(target_horizon=2.5)


def test_a_saved_dataset_of_another_population_or_target_is_refused(tmp_path, monkeypatch):
    monkeypatch.setenv("ACKERMANN_RESULTS", str(tmp_path))
    out = runner.invoke(app, ["train-residual", *SMALL])
    assert out.exit_code == 0, out.output
    (run_dir,) = list((tmp_path / "train-residual").iterdir())
    data = f"data.path={run_dir / 'dataset.npz'}"
    for override, message in (
        (
            "data.asymmetry_ranges={steer_misalignment_deg: [-2, 2]}",
            "was simulated with data.asymmetry_ranges = null, this config has ",
        ),
        ("data.target_horizon=100", "was simulated with data.target_horizon = 1"),
        ("sensors=typical", "was simulated with sensors.position_std = 0.0"),
    ):
        out = runner.invoke(app, ["train-residual", *SMALL, data, override])
        assert out.exit_code == 2, (override, out.output)
        assert message in out.output, (override, out.output)


@pytest.mark.parametrize(
    "command, override, message",
    [
        (
            "train-residual",
            "data.asymmetry_ranges={steer_misalignment_deg: [2, -2]}",
            "data.asymmetry_ranges.steer_misalignment_deg must be [low, high], two finite numbers",
        ),
        (
            "train-residual",
            "data.asymmetry_ranges={nope: [0, 1]}",
            "data.asymmetry_ranges.nope is not an asymmetry",
        ),
        (
            "train-residual",
            "data.asymmetry_ranges=[1, 2]",
            "data.asymmetry_ranges must be a mapping",
        ),
        ("train-residual", "sensors.speed_std=-0.1", "sensors.speed_std must be in [0, 1]"),
        ("train-residual", "data.target_horizon=0", "data.target_horizon must be in [1, 10000]"),
        ("simulate", "seed=9223372036854775808", "seed must be an integer in [0, 2^63 - 1]"),
        (
            "train-residual",
            "train.seed=18446744073709551616",
            "train.seed must be in [0, 9.22337e+18]",
        ),
        ("train-residual", "data.seed=-1", "data.seed must be in [0, 9.22337e+18]"),
        (
            "train-residual",
            "data.asymmetry_ranges={steer_misalignment_deg: [-.inf, 2]}",
            "two finite numbers with low <= high",
        ),
        (
            "train-residual",
            "data.asymmetry_ranges.steer_misalignment_deg=[-2,2]",
            "give the ranges as one mapping, data.asymmetry_ranges='{steer_misalignment_deg: [low, "
            "high], ...}' (or add a key with +data.asymmetry_ranges.steer_misalignment_deg=",
        ),
    ],
)
def test_population_noise_seed_and_horizon_keys_a_run_cannot_take_are_one_line_errors(
    command, override, message, tmp_path, monkeypatch
):
    monkeypatch.setenv("ACKERMANN_RESULTS", str(tmp_path / "r"))
    out = runner.invoke(app, [command, override])
    assert out.exit_code == 2, out.output
    assert message in out.output, out.output
    assert len(out.output.strip().splitlines()) == 1
    assert "Traceback" not in out.output
    assert not (tmp_path / "r").exists()


def test_a_drawn_dead_time_need_not_be_whole_samples(tmp_path, monkeypatch):
    """At sim.dt = 0.02 every course draws its own dead time from the range, most of them
    fractions of a period; the asymmetric preset's 0.05 s is 2.5 samples."""
    monkeypatch.setenv("ACKERMANN_RESULTS", str(tmp_path))
    out = runner.invoke(
        app,
        [
            "train-residual",
            *SMALL,
            "sim.dt=0.02",
            "data.asymmetry_ranges={steer_dead_time: [0, 0.08]}",
        ],
    )
    assert out.exit_code == 0, out.output


def test_train_residual_notes_the_settings_the_study_advises_against(tmp_path, monkeypatch):
    monkeypatch.setenv("ACKERMANN_RESULTS", str(tmp_path))
    out = runner.invoke(app, ["train-residual", *SMALL, "sensors=typical", "features=adaptive"])
    assert out.exit_code == 0, out.output
    assert "data.target_horizon=100 averages it out" in out.output
    assert "draw a population with data.asymmetry_ranges" in out.output
    quiet = runner.invoke(app, ["train-residual", *SMALL, "data.seed=1"])
    assert "target_horizon" not in quiet.output and "population" not in quiet.output
