"""``ackermann sweep --batch``: points as compiled populations in shards that are Hydra jobs.

A point in a batch gives the metrics of the same point run alone with ``ackermann simulate``;
structure splits groups; sampling follows Hydra's interval/choice values; failures stay with
their point or shard; resume and aggregate rebuild what a run would have written."""

from __future__ import annotations

import csv
import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import the_sweep_dir
from typer.testing import CliRunner

from ackermann.cli import batch_plan
from ackermann.cli import plan as planning
from ackermann.cli.app import app
from ackermann.core import experiment
from ackermann.core.study import METHODS

runner = CliRunner()
SHORT = ["sim.duration=20"]  # a closed loop cut at 20 s: the way out, ~1 s a point alone
IDS = {
    "scenario",
    "map",
    "robot",
    "plant",
    "asymmetry",
    "surface",
    "unevenness",
    "residual",
    "compensation",
    "overrides",
    "config_hash",
}


def plan_of(*args):
    """A plan as batch.json holds it (``Plan.to_json``)."""
    return planning.plan_points(*args).to_json()


def _rows(path: Path) -> list[dict]:
    with path.open() as fh:
        return list(csv.DictReader(fh))


def _simulate(results: Path, overrides: list[str]) -> dict:
    """The metrics of ``ackermann simulate`` alone (its figures and timeseries not written)."""
    lean = ["output.figures=false", "output.timeseries=false"]
    out = runner.invoke(
        app,
        [
            "simulate",
            *overrides,
            *lean,
            f"hydra.run.dir={results}/alone/{abs(hash(tuple(overrides)))}",
        ],
    )
    assert out.exit_code == 0, out.output
    run_dir = Path(out.output.strip().splitlines()[-1].split(": ", 1)[1])
    return _rows(run_dir / "metrics.csv")[0]


def _same_metrics(row: dict, alone: dict) -> None:
    for key, value in alone.items():
        if key in ("sim_time", "overrides"):
            continue
        mine = row[key]
        if key in IDS or key == "outcome" or value in ("True", "False", ""):
            assert mine == value, key  # "": a NaN (first_collision_time without contact)
        else:
            a, b = float(mine), float(value)
            assert math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12), (key, a, b)


@pytest.mark.parametrize(
    "case",
    [
        [
            "plant=dynamic",
            "surface=table5",
            "compensation=integral",
            "friction=0.3,0.9",
            "asymmetry.steer_misalignment_deg=0,1.5",
        ],
        [
            "plant=kinematic",
            "compensation=observer",
            "asymmetry=asymmetric",
            "seed=0,1",
            "scenario.initial_offset=0.2",
            "controller.kp=1.0,1.5",
        ],
    ],
)
def test_a_point_in_a_batch_gives_its_metrics_run_alone(results, case):
    out = runner.invoke(app, ["sweep", "--batch", *case, *SHORT])
    assert out.exit_code == 0, out.output
    sweep_dir = the_sweep_dir(results)
    rows = _rows(sweep_dir / "summary.csv")
    assert len(rows) == 4 and all(r["status"] == "ok" for r in rows)
    plan = json.loads((sweep_dir / "batch.json").read_text())
    assert len(plan["groups"]) == 1 and len(plan["shards"]) == 1  # one compiled batch
    for r in (rows[0], rows[3]):
        overrides = plan["points"][int(r["job"])]["overrides"]
        _same_metrics(r, _simulate(results, [*overrides, *SHORT]))


def test_a_turn_test_point_gives_its_metrics_run_alone(results):
    case = [
        "scenario=turn_test",
        "sim.duration=6",
        "plant=dynamic",
        "asymmetry.rear_stiffness_right=0.7,1.0",
        "robot.mass=1.2,1.8",
    ]
    out = runner.invoke(app, ["sweep", "--batch", *case])
    assert out.exit_code == 0, out.output
    rows = _rows(the_sweep_dir(results) / "summary.csv")
    assert len(rows) == 4
    assert float(rows[0]["turn_radius_asymmetry"]) > 1e-4  # stiffness 0.7: asymmetric
    assert float(rows[1]["turn_radius_asymmetry"]) > 1e-4
    assert float(rows[2]["turn_radius_asymmetry"]) < 1e-9  # 1.0: the symmetric robot
    plan = json.loads((the_sweep_dir(results) / "batch.json").read_text())
    _same_metrics(rows[1], _simulate(results, plan["points"][1]["overrides"]))


def test_structure_and_dead_time_split_groups_and_shards():
    plan = plan_of(
        "simulate",
        [
            "friction=0.3,0.8",
            "asymmetry.steer_dead_time=0,0.05",
            "obstacles=shapes,dense",
            "plant=dynamic",
            *SHORT,
        ],
        batch_plan.Options(shard_size=3),
    )
    assert len(plan["points"]) == 8
    # map x dead time (0 or 5 samples of the delay line): 4 groups of the 2 frictions each
    assert len(plan["groups"]) == 4
    assert sorted(g["delay_steps"] for g in plan["groups"]) == [0, 0, 5, 5]
    assert all(len(s["points"]) <= 3 for s in plan["shards"])
    assert sorted(i for s in plan["shards"] for i in s["points"]) == list(range(8))
    for s in plan["shards"]:  # a shard holds one group's points only
        assert {plan["points"][i]["group"] for i in s["points"]} == {s["group"]}
    recorded = [i for i, p in enumerate(plan["points"]) if p.get("record")]
    assert len(recorded) == 4  # the first point of each group, by default on a grid


def test_a_drawn_dead_time_batches_by_its_line_length():
    """Dead times drawn from an interval are any fraction of a period: each point's group is
    its line's length, ceil(dead time / dt)."""
    plan = plan_of(
        "simulate",
        ["asymmetry.steer_dead_time=interval(0,0.06)", *SHORT],
        batch_plan.Options(samples=12, sample_seed=1),
    )
    assert len(plan["points"]) == 12
    dead = [p["set"]["asymmetry.steer_dead_time"] for p in plan["points"]]
    assert all(0 <= d <= 0.06 for d in dead) and len({round(d / 0.01, 6) for d in dead}) == 12
    groups = {g_id: g["delay_steps"] for g_id, g in enumerate(plan["groups"])}
    for p, d in zip(plan["points"], dead, strict=True):
        assert groups[p["group"]] == math.ceil(d / 0.01 - 1e-9)


def test_a_fractional_dead_time_in_a_batch_gives_its_metrics_run_alone(results):
    out = runner.invoke(
        app,
        [
            "sweep",
            "--batch",
            "--samples",
            "3",
            "asymmetry.steer_dead_time=interval(0.011,0.019)",
            *SHORT,
        ],
    )
    assert out.exit_code == 0, out.output
    sweep_dir = the_sweep_dir(results)
    rows = _rows(sweep_dir / "summary.csv")
    assert len(rows) == 3 and all(r["status"] == "ok" for r in rows)
    plan = json.loads((sweep_dir / "batch.json").read_text())
    assert len(plan["groups"]) == 1  # one line of 2 samples, each robot its own fraction
    overrides = plan["points"][int(rows[1]["job"])]["overrides"]
    _same_metrics(rows[1], _simulate(results, [*overrides, *SHORT]))
    (info,) = [json.loads(p.read_text()) for p in (results / "alone").glob("*/run.json")]
    assert info["steer_dead_time_steps"] == 2  # the line's length
    assert info["steer_dead_time"] == pytest.approx(
        plan["points"][int(rows[1]["job"])]["set"]["asymmetry.steer_dead_time"], rel=1e-12
    )


def test_values_are_typed_by_the_schema_and_checked_per_point():
    plan = plan_of("simulate", ["robot.mass=2,1.5", *SHORT], batch_plan.Options())
    assert [p["set"]["robot.mass"] for p in plan["points"]] == [2.0, 1.5]
    assert isinstance(plan["points"][0]["set"]["robot.mass"], float)
    with pytest.raises(
        planning.UsageError,
        match=r"^sweep point 1 \(robot.mass=-1\): robot.mass "
        r"must be in \(0, 1000\] \(got -1",
    ):
        plan_of("simulate", ["robot.mass=1.5,-1"], batch_plan.Options())
    with pytest.raises(planning.UsageError, match=r"sweep point 1 \(robot.mass=abc\): robot.mass"):
        plan_of("simulate", ["robot.mass=1.5,abc"], batch_plan.Options())
    with pytest.raises(planning.UsageError, match=r"robot.nope"):
        plan_of("simulate", ["robot.nope=1,2"], batch_plan.Options())


def test_samples_follow_hydra_intervals_and_choices():
    overrides = [
        "friction=interval(0.2,0.9)",
        "seed=int(interval(0,9))",
        "surface.lateral_per_friction=tag(log,interval(0.01,1))",
        "asymmetry=choice(symmetric,asymmetric)",
        "scenario=turn_test",
    ]
    points, keys, dims = planning.points_of(
        overrides, batch_plan.Options(samples=400, sample_seed=3)
    )
    assert len(points) == 400 and keys == [
        "friction",
        "seed",
        "surface.lateral_per_friction",
        "asymmetry",
    ]
    values = {k: [p[j + 1].split("=", 1)[1] for p in points] for j, k in enumerate(keys)}
    mu = np.array(values["friction"], dtype=float)
    assert mu.min() >= 0.2 and mu.max() < 0.9 and 0.45 < mu.mean() < 0.65
    seeds = [int(v) for v in values["seed"]]  # whole numbers, both ends included
    assert set(seeds) == set(range(10))
    lat = np.log10(np.array(values["surface.lateral_per_friction"], dtype=float))
    assert lat.min() >= -2 and lat.max() < 0 and abs(lat.mean() + 1) < 0.15  # log-uniform
    assert 150 < values["asymmetry"].count("symmetric") < 250
    again, _, _ = planning.points_of(overrides, batch_plan.Options(samples=400, sample_seed=3))
    other, _, _ = planning.points_of(overrides, batch_plan.Options(samples=400, sample_seed=4))
    assert again == points and other != points  # the seed of the draw decides it
    lhs, _, _ = planning.points_of(
        ["friction=interval(0,1)"], batch_plan.Options(samples=50, method="lhs")
    )
    strata = np.floor(np.array([float(p[0].split("=")[1]) for p in lhs]) * 50)
    assert sorted(strata) == list(range(50))  # a Latin hypercube: one point per stratum
    sobol, _, dims = planning.points_of(
        ["friction=interval(0.1,0.9)", "seed=int(interval(0,5))"],
        batch_plan.Options(samples=16, method="sobol"),
    )
    assert len(sobol) == 16 * (2 + 2)  # Saltelli: N (d + 2)


@pytest.mark.parametrize("method", METHODS)
def test_wide_integer_intervals_are_drawn_exactly_within_their_range(method):
    """Bounds beyond 2^53 (Hydra passes them through floats) and draws of whole numbers:
    exact integers, inside the range as written, for every method."""
    top = 2**63 - 1  # the largest seed
    for low, high in ((top - 10, top), (0, 9_000_000_000_000_000_000)):
        points, _, dims = planning.points_of(
            [f"seed=int(interval({low}, {high}))"], batch_plan.Options(samples=16, method=method)
        )
        assert (dims[0].low, dims[0].high) == (low, high)
        seeds = [int(p[0].split("=")[1]) for p in points]
        assert all(low <= s <= high for s in seeds) and len(set(seeds)) > 3
    if method == "random":  # numpy's integer draws: not the multiples of 2^k of a float
        assert any(s % 1024 for s in seeds)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--samples", "4", "friction=0.2,0.4"], "--samples goes with --batch (add it)"),
        (
            ["--batch", "--method", "lhs", "friction=0.2,0.4"],
            "--method lhs draws points: give --samples N",
        ),
        (
            ["--batch", "--shard-size", "0", "friction=0.2,0.4"],
            "--shard-size must be in [1, 1000000] (got 0)",
        ),
        (
            ["--batch", "--samples", "1", "--method", "sobol", "friction=interval(0,1)"],
            "--samples must be >= 16 with method sobol (got 1): fewer base samples give no "
            "meaningful",
        ),
        (
            ["--batch", "--samples", "4", "--method", "halton", "friction=interval(0,1)"],
            "--method must be one of random, lhs, sobol (got 'halton')",
        ),
        (
            ["--batch", "friction=interval(0.1,0.9)"],
            "friction=interval(0.1,0.9): interval(a, b) is drawn from: give --samples N",
        ),
        (
            ["--batch", "--samples", "4", "friction=0.3"],
            "--samples draws from interval(a, b) or "
            "choice(...) values: give at least one, e.g. friction='interval(0.1,0.9)'",
        ),
        (
            ["--batch", "plant=dynamic"],
            "nothing to sweep: give a key several values, e.g. "
            "friction=0.2,0.8, or draw points with --samples N friction='interval(0.1,0.9)'",
        ),
        (
            ["--batch", "--task", "train-residual", "train.lr=0.1,0.2"],
            "--batch runs simulate points (train-residual sweeps run one job a point)",
        ),
        (["--batch", "friction=0.2,0.4", "--cfg", "job"], "--cfg job: not taken by a batch sweep"),
    ],
)
def test_bad_options_are_refused_on_one_line(results, args, message):
    out = runner.invoke(app, ["sweep", *args])
    assert out.exit_code == 2, out.output
    assert out.output.strip().splitlines()[0].startswith(f"ackermann sweep: {message}")
    assert not (results / "sweeps").exists()


def test_a_point_that_diverges_fails_alone(results, monkeypatch):
    real = experiment.ClosedLoopExperiment.initial_state

    def poisoned(self):
        state = real(self)
        return state * np.nan if self.seed == 1 else state

    monkeypatch.setattr(experiment.ClosedLoopExperiment, "initial_state", poisoned)
    out = runner.invoke(app, ["sweep", "--batch", "seed=0,1,2", *SHORT])
    assert out.exit_code == 1
    rows = _rows(the_sweep_dir(results) / "summary.csv")
    assert [r["status"] for r in rows] == ["ok", "failed", "ok"]
    assert rows[1]["reason"].startswith("diverged at t = ")
    assert rows[1]["rms_error"] == "" and float(rows[2]["rms_error"]) > 0
    assert [r["outcome"] for r in rows] == ["timed_out", "diverged", "timed_out"]  # 20 s
    # the columns added since come last, whatever the first point did
    header = (the_sweep_dir(results) / "summary.csv").read_text().splitlines()[0].split(",")
    assert header[-2:] == ["first_collision_time", "outcome"]
    assert header[header.index("status") :][:4] == ["status", "reason", "dir", "job_seconds"]
    assert "2 of 3 points succeeded; failed: point 1 seed=1: diverged at t" in out.output


def test_a_course_that_cannot_be_planned_fails_its_points_only(results, monkeypatch):
    from ackermann.conf import assembly as build
    from ackermann.core.geometry import MapError

    real = build.make_reference

    def planner(obstacle_map, planner_params, **kwargs):
        if obstacle_map.name == "dense":
            raise MapError("no path from start to goal (test)")
        return real(obstacle_map, planner_params, **kwargs)

    monkeypatch.setattr(build, "make_reference", planner)
    monkeypatch.setattr(build, "_REFERENCES", {})
    out = runner.invoke(app, ["sweep", "--batch", "obstacles=shapes,dense", "seed=0,1", *SHORT])
    assert out.exit_code == 1
    rows = _rows(the_sweep_dir(results) / "summary.csv")
    status = {(r["obstacles"], r["seed"]): (r["status"], r["reason"]) for r in rows}
    assert status[("shapes", "0")] == status[("shapes", "1")] == ("ok", "")
    assert status[("dense", "0")] == ("failed", "obstacles: no path from start to goal (test)")


@pytest.mark.parametrize("stage", ["shard", "pre-flight"])
def test_a_point_whose_build_raises_fails_alone(results, monkeypatch, stage):
    """An unexpected error building or planning one point (not a bad value: the input is in
    range) fails that point alone, with its reason; the others of its shard complete."""
    from ackermann.conf import assembly as build

    real = build.build_simulation

    def flaky(cfg, plan=True, picked=None):
        if cfg["friction"] == 0.3 and plan == (stage == "shard"):  # the shard plans
            raise ZeroDivisionError("float division by zero (test)")
        return real(cfg, plan=plan, picked=picked)

    monkeypatch.setattr(build, "build_simulation", flaky)
    out = runner.invoke(
        app, ["sweep", "--batch", "friction=0.2,0.3,0.4", "scenario=turn_test", "sim.duration=6"]
    )
    assert out.exit_code == 1, out.output
    rows = _rows(the_sweep_dir(results) / "summary.csv")
    assert [r["status"] for r in rows] == ["ok", "failed", "ok"]
    assert rows[1]["reason"] == "ZeroDivisionError: float division by zero (test)"
    assert float(rows[2]["turn_radius_left"]) > 0


def test_a_tiny_friction_is_refused_before_the_sweep_runs(results):
    """The smallest positive friction (in the allowed range) leaves the traction-aware
    reference no acceleration: the pre-flight refuses that point on one line, naming it and
    the keys that help, before anything is claimed (a point that raises unexpectedly fails
    alone instead: the test above)."""
    out = runner.invoke(
        app, ["sweep", "--batch", "plant=dynamic", "sim.duration=5", "friction=5e-324,0.5"]
    )
    assert out.exit_code == 2, out.output
    line = out.output.strip()
    assert len(line.splitlines()) == 1 and "Traceback" not in line
    assert line.startswith("ackermann sweep: sweep point 0 (friction=5e-324): friction = ")
    assert "raise friction or planner.friction_share" in line
    assert not (results / "sweeps").exists()


CLOSED = ["obstacles=none", "sim.duration=5"]
TURN = ["scenario=turn_test", "sim.duration=6"]


@pytest.mark.parametrize(
    "case",
    [
        CLOSED,
        [*CLOSED, "surface=table5"],
        TURN,
        [*TURN, "surface=table5"],  # identical copies
        [*CLOSED, "sensors=typical"],
        [*CLOSED, "scenario.initial_offset=0.1"],
        [*CLOSED, "scenario.initial_heading_offset=0.1"],
        [*TURN, "plant=dynamic", "surface=table5"],
    ],
)
def test_a_seed_that_draws_nothing_is_noted_once(results, case):
    """The note that a swept seed changes nothing comes exactly when two seeds give the same
    metrics (what draws from the seed: the slip plant's random ground, sensor noise, a random
    start)."""
    out = runner.invoke(app, ["sweep", "--batch", "seed=0,1", *case])
    assert out.exit_code == 0, out.output
    rows = _rows(the_sweep_dir(results) / "summary.csv")
    labels = {
        "job",
        "shard",
        "seed",
        "dir",
        "job_seconds",
        "overrides",
        "config_hash",
        "sim_time",
        "point",
    }
    same = all(rows[0][k] == rows[1][k] for k in rows[0] if k not in labels)
    assert out.output.count("note: seed is swept, but nothing in these runs draws") == int(same)


def test_record_writes_the_files_of_the_first_points_only(results, monkeypatch):
    out = runner.invoke(app, ["sweep", "--batch", "--record", "2", "seed=0,1,2", *SHORT])
    assert out.exit_code == 0, out.output
    sweep_dir = the_sweep_dir(results)
    rows = _rows(sweep_dir / "summary.csv")
    recorded = [Path(r["dir"]) for r in rows[:2]]
    assert [r["dir"] for r in rows] == [
        str(sweep_dir / d) for d in ("0/points/0", "0/points/1", "0")
    ]
    for d in recorded:  # simulate's files, and its metrics equal the batch row's
        assert (d / "timeseries.csv").is_file() and (d / "closed_loop.png").is_file()
    _same_metrics(rows[0], _rows(recorded[0] / "metrics.csv")[0])
    out = runner.invoke(app, ["animate", str(recorded[0]), "--fps", "2"])  # its config kept
    assert out.exit_code == 0, out.output
    assert not (sweep_dir / "0" / "points" / "2").exists()  # not recorded: its shard
    assert len(list((sweep_dir / "0" / "points").iterdir())) == 2
    # the sweep directory moved, aggregated by a relative path: every dir in that form (the
    # recorded points' rebuilt from their shards), each true from where the command ran
    moved = results.parent / "moved"
    sweep_dir.rename(moved)
    monkeypatch.chdir(results.parent)
    out = runner.invoke(app, ["sweep", "--aggregate", "moved"])
    assert out.exit_code == 0, out.output
    again = _rows(moved / "summary.csv")
    assert [r["dir"] for r in again] == ["moved/0/points/0", "moved/0/points/1", "moved/0"]
    assert all((Path(r["dir"]) / "metrics.csv").is_file() for r in again[:2])


def test_resume_reruns_unfinished_shards_and_aggregate_rebuilds(results):
    args = [
        "sweep",
        "--batch",
        "--shard-size",
        "2",
        "scenario=turn_test",
        "sim.duration=6",
        "asymmetry.rear_stiffness_right=0.6,0.7,0.8,0.9,1.0",
    ]
    out = runner.invoke(app, args)
    assert out.exit_code == 0, out.output
    sweep_dir = the_sweep_dir(results)
    first = _rows(sweep_dir / "summary.csv")
    assert [r["shard"] for r in first] == ["0", "0", "1", "1", "2"]
    assert "sweep: 3 of 3 shards done" in out.output
    (sweep_dir / "1" / "metrics.csv").unlink()  # shard 1 did not finish
    (sweep_dir / "1" / "points.csv").unlink()
    kept = (sweep_dir / "0" / "points.csv").stat().st_mtime_ns
    out = runner.invoke(app, ["sweep", "--aggregate", str(sweep_dir)])
    assert out.exit_code == 1
    rows = _rows(sweep_dir / "summary.csv")
    assert [r["status"] for r in rows] == ["ok", "ok", "failed", "failed", "ok"]
    assert rows[2]["reason"] == "shard 1 did not finish (no points.csv and metrics.csv)"
    out = runner.invoke(app, ["sweep", "--resume", str(sweep_dir)])
    assert out.exit_code == 0, out.output
    assert "resuming: 1 of 3 shards unfinished (2 of 5 points)" in out.output
    assert (sweep_dir / "0" / "points.csv").stat().st_mtime_ns == kept  # skipped
    rows = _rows(sweep_dir / "summary.csv")
    assert [r["status"] for r in rows] == ["ok"] * 5
    for a, b in zip(first, rows, strict=True):
        assert a["turn_radius_asymmetry"] == b["turn_radius_asymmetry"]
    out = runner.invoke(app, ["sweep", "--resume", str(sweep_dir), "friction=0.2"])
    assert out.exit_code == 2
    assert "runs the recorded points of its plan" in out.output


def test_a_damaged_plan_or_shard_is_reported_on_one_line(results):
    out = runner.invoke(
        app,
        [
            "sweep",
            "--batch",
            "--shard-size",
            "1",
            "scenario=turn_test",
            "sim.duration=6",
            "robot.mass=1.4,1.6",
        ],
    )
    assert out.exit_code == 0, out.output
    sweep_dir = the_sweep_dir(results)
    (sweep_dir / "1" / "points.csv").write_bytes(b"job,status\n1,ok,extra,cells\n\x00\xff")
    out = runner.invoke(app, ["sweep", "--aggregate", str(sweep_dir)])
    assert out.exit_code == 1
    rows = _rows(sweep_dir / "summary.csv")
    assert rows[0]["status"] == "ok" and rows[1]["status"] == "failed"
    assert rows[1]["reason"].startswith("shard 1: ")
    (sweep_dir / "batch.json").write_text("{not json")
    for flag in ("--aggregate", "--resume"):
        out = runner.invoke(app, ["sweep", flag, str(sweep_dir)])
        assert out.exit_code == 2
        assert out.output.strip() == (
            f"ackermann sweep: {sweep_dir / 'batch.json'}: unreadable "
            "or not a batch sweep's plan (JSONDecodeError)"
        )


def test_sobol_indices_find_the_key_that_matters(results):
    """The turn test's radius asymmetry: the steering misalignment makes it, the seed (a flat
    surface: no randomness) cannot. Saltelli's estimates: ST ~ 1 and ~ 0."""
    out = runner.invoke(
        app,
        [
            "sweep",
            "--batch",
            "--samples",
            "64",
            "--method",
            "sobol",
            "scenario=turn_test",
            "sim.duration=6",
            "asymmetry.steer_misalignment_deg=interval(-2,2)",
            "seed=int(interval(0,1000))",
        ],
    )
    assert out.exit_code == 0, out.output
    sweep_dir = the_sweep_dir(results)
    assert len(_rows(sweep_dir / "summary.csv")) == 64 * 4
    table = {(r["metric"], r["parameter"]): r for r in _rows(sweep_dir / "sensitivity.csv")}
    misalign = table[("turn_radius_asymmetry", "asymmetry.steer_misalignment_deg")]
    seed = table[("turn_radius_asymmetry", "seed")]
    assert float(misalign["ST"]) > 0.9 and abs(float(seed["ST"])) < 0.02
    assert (sweep_dir / "sensitivity.png").is_file()
    assert (sweep_dir / "population_distributions.png").is_file()
    assert not any((sweep_dir / "0").glob("points"))  # --samples records nothing by default


def test_sensitivity_is_the_same_on_every_aggregate_and_refuses_too_few_samples(results):
    """The default --sample-seed 0 (SALib's "unseeded") seeds the bootstrap too: the same
    sweep aggregated again gives the same confidence half-widths. A plan of fewer base
    samples than the minimum (an older sweep's) gets no indices, and says why."""
    out = runner.invoke(
        app,
        [
            "sweep",
            "--batch",
            "--samples",
            "16",
            "--method",
            "sobol",
            "scenario=turn_test",
            "sim.duration=6",
            "asymmetry.steer_misalignment_deg=interval(-2,2)",
            "robot.mass=interval(1.2,1.8)",
        ],
    )
    assert out.exit_code == 0, out.output
    sweep_dir = the_sweep_dir(results)
    first = (sweep_dir / "sensitivity.csv").read_text()
    assert any(float(r["ST_conf"]) > 0 for r in _rows(sweep_dir / "sensitivity.csv"))
    for _ in range(2):
        assert runner.invoke(app, ["sweep", "--aggregate", str(sweep_dir)]).exit_code == 0
        assert (sweep_dir / "sensitivity.csv").read_text() == first
    plan = json.loads((sweep_dir / "batch.json").read_text())
    plan["options"]["samples"] = 1
    (sweep_dir / "batch.json").write_text(json.dumps(plan))
    assert runner.invoke(app, ["sweep", "--aggregate", str(sweep_dir)]).exit_code == 0
    rows = _rows(sweep_dir / "sensitivity.csv")
    assert all(r["S1"] == r["ST"] == "" for r in rows)  # NaN, not nonsense
    assert rows[0]["note"] == (
        "1 base samples: too few for meaningful indices (at least 16): not computed"
    )


@pytest.mark.slow
def test_a_sharded_study_on_submitit_local(tmp_path):
    """Shards as jobs of submitit's local launcher (separate processes, as on a cluster)."""
    root = tmp_path / "results"
    env = {**os.environ, "ACKERMANN_RESULTS": str(root)}
    cmd = [
        shutil.which("ackermann") or str(Path(sys.executable).parent / "ackermann"),
        "sweep",
        "--batch",
        "--shard-size",
        "2",
        "scenario=turn_test",
        "sim.duration=6",
        "asymmetry.rear_stiffness_right=0.7,0.8,0.9,1.0",
        "hydra/launcher=submitit_local",
        "hydra.launcher.timeout_min=10",
    ]
    env["ACKERMANN_PROGRESS_EVERY"] = "0"  # every line (the watcher still waits 0.2 s)
    done = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    assert done.returncode == 0, done.stderr
    # submitit's jobs print to their logs; the sweep's own process says how far it is
    assert "sweep: 4 of 4 robots done" in done.stdout, done.stdout
    sweep_dir = the_sweep_dir(root)
    logs = "".join(p.read_text() for p in (sweep_dir / ".submitit").rglob("*_log.out"))
    assert "shard 0: 2 of 2 robots done" in logs  # each shard's own line, in its log
    rows = _rows(sweep_dir / "summary.csv")
    assert [r["status"] for r in rows] == ["ok"] * 4 and [r["shard"] for r in rows] == [
        "0",
        "0",
        "1",
        "1",
    ]
    assert (sweep_dir / ".submitit").is_dir()  # the launcher's own records


def test_the_readme_slurm_study_is_a_valid_plan(monkeypatch):
    """The README's 100,000-robot Slurm command: its options and overrides (the launcher's
    keys included) plan as written, here with 8 points instead of 100,000."""
    import shlex

    readme = (Path(__file__).parents[1] / "README.md").read_text()
    block = readme.split("**On a Slurm cluster**", 1)[1].split("```bash", 1)[1].split("```")[0]
    command = block.replace("\\\n", " ").splitlines()
    study = next(line for line in command if "--samples" in line)
    args = shlex.split(study.replace("$USER", "user"))[2:]  # after `ackermann sweep`
    assert args[:4] == ["--batch", "--samples", "100000", "--method"]
    overrides = [a for a in args[5:] if not a.startswith("--") and a != "1024"]
    assert "hydra/launcher=slurm_cpu" in overrides
    plan = plan_of(
        "simulate", overrides, batch_plan.Options(samples=8, method="lhs", shard_size=1024)
    )
    assert len(plan["points"]) == 8 and "hydra/launcher=slurm_cpu" in plan["hydra"]
    assert [d["key"] for d in plan["sampled"]] == [
        "friction",
        "asymmetry.steer_misalignment_deg",
        "asymmetry.rear_stiffness_right",
    ]


@pytest.mark.slow
def test_sigterm_stops_a_batch_within_seconds(tmp_path):
    """A scheduler's SIGTERM in the middle of a shard of closed loops: the shard stops at the
    next slice of robots, FAILED says why, exit 143 (--resume then runs it: tested above)."""
    import signal
    import time

    root = tmp_path / "results"
    env = {**os.environ, "ACKERMANN_RESULTS": str(root)}
    exe = str(Path(sys.executable).parent / "ackermann")
    proc = subprocess.Popen(
        [exe, "sweep", "--batch", "seed=range(0,600)", "plant=dynamic", "obstacles=dense"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    deadline = time.time() + 120
    while not list(root.glob("sweeps/*/0/.hydra")) and time.time() < deadline:
        time.sleep(0.2)
    time.sleep(3.0)  # inside the shard's compiled runs
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=300)  # guards a hang only: no timing is asserted
    assert proc.returncode == 143, err
    assert "ackermann sweep: terminated; the finished shards are kept" in err
    sweep_dir = the_sweep_dir(root)
    assert (sweep_dir / "0" / "FAILED").read_text().strip() == "terminated (SIGTERM)"
    assert not (sweep_dir / "0" / "points.csv").exists()


@pytest.mark.slow
def test_a_closed_output_pipe_keeps_finished_shards_and_the_summary(tmp_path):
    """``ackermann sweep --batch ... | head -1``: the shard that saw the pipe closed had
    finished (its points stay ok), the next one is not started, the summary is written,
    no traceback, exit 141; --resume runs the rest."""
    from test_sweep import closed_after_first_line

    root = tmp_path / "results"
    code, first, err = closed_after_first_line(
        [
            "sweep",
            "--batch",
            "--shard-size",
            "2",
            "scenario=turn_test",
            "sim.duration=6",
            "robot.mass=1.4,1.6,1.8,2.0",
        ],
        root,
    )
    assert first.startswith("sweep --batch: 4 points (grid)")
    assert code == 141, err
    assert "Traceback" not in err and "Logging error" not in err
    sweep_dir = the_sweep_dir(root)
    rows = _rows(sweep_dir / "summary.csv")
    assert [r["status"] for r in rows[:2]] == ["ok", "ok"]
    assert not (sweep_dir / "0" / "FAILED").exists()
    assert all(r["status"] == "ok" or r["reason"].startswith("shard 1 did not") for r in rows[2:])
    env = {**os.environ, "ACKERMANN_RESULTS": str(root)}
    done = subprocess.run(
        [sys.executable, "-m", "ackermann.cli", "sweep", "--resume", str(sweep_dir)],
        capture_output=True,
        text=True,
        env=env,
    )
    assert done.returncode == 0, done.stderr
    assert [r["status"] for r in _rows(sweep_dir / "summary.csv")] == ["ok"] * 4


def test_review_cases_are_refused_on_one_line(results):
    """Settings a batch sweep cannot honour: an interpolation (resolved with the group, before
    the point's values are set), a shard directory layout of the user's, batch options with
    --resume."""
    cases = [
        (
            [
                "asymmetry.rear_stiffness_right=0.6,1.0",
                "asymmetry.rear_stiffness_left=${asymmetry.rear_stiffness_right}",
            ],
            "an interpolation is not taken by --batch",
        ),
        (["friction=0.2,0.8", "hydra.sweep.subdir=fixed"], "hydra.sweep.subdir=fixed: not taken"),
        (["friction=0.2,0.8", "hydra.job.chdir=true"], "hydra.job.chdir=true: not taken"),
    ]
    for overrides, message in cases:
        out = runner.invoke(app, ["sweep", "--batch", "scenario=turn_test", *overrides])
        assert out.exit_code == 2, out.output
        assert message in out.output and len(out.output.strip().splitlines()) == 1
    assert not (results / "sweeps").exists()
    out = runner.invoke(app, ["sweep", "--resume", str(results), "--samples", "5"])
    assert out.exit_code == 2
    assert "--samples is not taken with --resume" in out.output


def test_force_add_of_a_batch_key_batches_and_log_integers_are_log_uniform():
    plan = plan_of("simulate", ["++friction=0.2,0.8", "scenario=turn_test"], batch_plan.Options())
    assert len(plan["groups"]) == 1 and [p["set"]["friction"] for p in plan["points"]] == [0.2, 0.8]
    points, _, _ = planning.points_of(
        ["seed=tag(log,int(interval(1,100)))"], batch_plan.Options(samples=2000)
    )
    seeds = np.array([int(p[0].split("=")[1]) for p in points])
    assert seeds.min() >= 1 and seeds.max() <= 100
    assert 0.4 < np.mean(seeds < 10) < 0.6  # log-uniform: half of them below sqrt(100)


def test_resume_reruns_a_shard_whose_rows_are_damaged_and_refuses_bad_settings(results):
    out = runner.invoke(
        app,
        [
            "sweep",
            "--batch",
            "--shard-size",
            "1",
            "scenario=turn_test",
            "sim.duration=6",
            "robot.mass=1.4,1.6,1.8",
        ],
    )
    assert out.exit_code == 0, out.output
    sweep_dir = the_sweep_dir(results)
    (sweep_dir / "1" / "points.csv").unlink()  # counts there, rows gone
    text = (sweep_dir / "2" / "points.csv").read_text().splitlines()
    (sweep_dir / "2" / "points.csv").write_text(text[0] + "\n" + text[1][:20] + "\n")
    out = runner.invoke(app, ["sweep", "--aggregate", str(sweep_dir)])
    rows = _rows(sweep_dir / "summary.csv")
    assert [r["status"] for r in rows] == ["ok", "failed", "failed"]
    assert rows[2]["reason"] == (
        "shard 2: garbled points.csv (rows of other widths than its header)"
    )
    out = runner.invoke(app, ["sweep", "--resume", str(sweep_dir), "hydra/launcher=nonesuch"])
    assert out.exit_code == 2 and "hydra/launcher=nonesuch: unknown option" in out.output
    out = runner.invoke(app, ["sweep", "--resume", str(sweep_dir)])
    assert out.exit_code == 0, out.output
    assert "resuming: 2 of 3 shards unfinished (2 of 3 points)" in out.output
    assert [r["status"] for r in _rows(sweep_dir / "summary.csv")] == ["ok"] * 3
    # a plan damaged in its structure, not only its syntax: one line, exit 2
    plan = json.loads((sweep_dir / "batch.json").read_text())
    for damage in (
        {"shards": 5},
        {"shards": [{"group": 0, "points": [99]}]},
        {"points": [{"group": 0, "set": None}]},
        {"options": {}},
    ):
        (sweep_dir / "batch.json").write_text(json.dumps({**plan, **damage}))
        out = runner.invoke(app, ["sweep", "--aggregate", str(sweep_dir)])
        assert out.exit_code == 2 and "not a batch sweep's plan" in out.output, out.output
        assert len(out.output.strip().splitlines()) == 1
    (sweep_dir / "batch.json").unlink()  # the plan lost: not summarised as an ordinary sweep
    out = runner.invoke(app, ["sweep", "--aggregate", str(sweep_dir)])
    assert out.exit_code == 2 and "a batch sweep without its plan" in out.output


def test_a_plan_reads_back_as_written_and_a_damaged_one_is_refused(tmp_path):
    plan = planning.plan_points(
        "simulate", ["friction=0.2,0.8", "obstacles=none", "sim.duration=2"], batch_plan.Options()
    )
    text = json.dumps(plan.to_json())
    assert batch_plan.Plan.from_json(json.loads(text)) == plan
    assert plan.method == "grid" and [p.set["friction"] for p in plan.points] == [0.2, 0.8]
    data = json.loads(text)
    data["shards"][0]["points"] = [0, 7]  # a point the plan does not have
    (tmp_path / "batch.json").write_text(json.dumps(data))
    with pytest.raises(planning.UsageError, match="not a batch sweep's plan"):
        batch_plan.read_plan(tmp_path)


def test_a_plan_written_before_the_plan_was_typed_reads_back_byte_for_byte():
    """batch.json as earlier versions wrote it (a failed point, a recorded one, a sampled
    dimension): read and written again unchanged, so their sweeps resume."""
    old = {
        "format": 1,
        "command": "simulate",
        "overrides": ["friction=interval(0.2,0.8)", "robot.mass=-1,2"],
        "options": {
            "shard_size": 2,
            "samples": 2,
            "method": "random",
            "sample_seed": 0,
            "record": 1,
        },
        "swept": ["friction"],
        "sampled": [{"key": "friction", "interval": [0.2, 0.8], "integer": False, "log": False}],
        "hydra": ["hydra/launcher=joblib"],
        "groups": [
            {
                "id": 0,
                "structural": [],
                "delay_steps": 0,
                "values": {"friction": 0.8},
                "choices": {"obstacles": "none"},
                "scenario": "closed_loop",
            },
            {
                "id": 1,
                "structural": ["plant=dynamic"],
                "delay_steps": -1,
                "values": {},
                "choices": {},
                "scenario": "closed_loop",
            },
        ],
        "shards": [{"group": 0, "points": [0]}, {"group": 1, "points": [1]}],
        "points": [
            {
                "group": 0,
                "set": {"friction": 0.3},
                "shown": {"friction": "0.3"},
                "overrides": ["friction=0.3"],
                "record": True,
            },
            {
                "group": 1,
                "set": {},
                "shown": {"friction": "0.5"},
                "overrides": ["friction=0.5"],
                "error": "ValueError: no course",
            },
        ],
        "notes": ["a note"],
    }
    plan = batch_plan.Plan.from_json(json.loads(json.dumps(old)))
    assert json.dumps(plan.to_json()) == json.dumps(old)
    assert plan.points[1].error == "ValueError: no course" and plan.points[0].record


def test_a_drawn_points_overrides_parse_as_hydra_parses_them():
    """``key=number`` as the sampling designs write it skips Hydra's grammar: the Override is
    the one Hydra's parser gives; anything else goes to the parser."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    from ackermann.cli.multirun import PLAIN_NUMBER, parse_override

    parser = OverridesParser.create()
    rng = np.random.default_rng(0)
    values = [repr(float(v)) for v in rng.normal(0, 10.0 ** rng.uniform(-8, 8, 300))]
    values += ["0", "7", "-3", "12345", "1e-05", "2.5e+20", "-0.0", "0.1"]
    for value in values:
        text = f"asymmetry.steer_misalignment_deg={value}"
        assert PLAIN_NUMBER.fullmatch(text), text
        fast, slow = parse_override(parser, text), parser.parse_override(text)
        assert fast == slow and type(fast.value()) is type(slow.value()), text
    for other in ["x=007", "seed=range(0,4)", "obstacles=dense", "+robot.mass=2", "a.b=1_000"]:
        assert not PLAIN_NUMBER.fullmatch(other)
        assert parse_override(parser, other) == parser.parse_override(other)


def test_drawn_numbers_are_typed_as_the_schema_types_them():
    """A drawn number is typed from its key's node at once (a float node makes 2 into 2.0;
    an untyped one keeps it), as the full update and select would type it; other keys (an
    integer node, a boolean) go the full way, a bad value still fails."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    from ackermann.cli.multirun import parse_override
    from ackermann.cli.plan import Typist
    from ackermann.cli.runner import compose

    cfg = compose("simulate", [])
    parser = OverridesParser.create()
    fast, slow = Typist(cfg, "simulate"), Typist(cfg, "simulate")
    slow._numeric = lambda key: None  # the full update and select for every value
    for text in [
        "friction=0.5",
        "friction=1",
        "robot.mass=2",
        "robot.mass=1.25",
        "asymmetry.steer_misalignment_deg=-1.5",
        "asymmetry.steer_dead_time=0",
        "seed=7",
        "controller.kp=3",
        "scenario.initial_offset=0.2",
    ]:
        parsed = parse_override(parser, text)
        a, b = fast(text, parsed), slow(text, parsed)
        assert a == b and type(a) is type(b), (text, a, b)
    with pytest.raises(planning.UsageError):
        fast("seed=0.5", parse_override(parser, "seed=0.5"))  # an integer node: refused
