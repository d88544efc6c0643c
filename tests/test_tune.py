"""``ackermann tune``: a study on a tiny population (two robots, short courses without
obstacles), its files, the tuned config group used by ``simulate``, resuming and Ctrl-C, the
penalty for failed robots, and the one-line refusals of bad input."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import optuna
import pandas as pd
import pytest
import yaml
from typer.testing import CliRunner

from ackermann.cli import population_plots, tune, tune_space
from ackermann.cli.app import app
from ackermann.cli.errors import UsageError
from ackermann.core.controller import ControllerGains
from ackermann.core.params import ParameterError
from ackermann.core.tuning import check_statistic, objective, penalized

runner = CliRunner()
TINY = ["obstacles=none", "sim.duration=3", "output.figures=false"]
KP = "controller.kp=interval(0.5,4)"
SMALL = ["--robots", "2", "--holdout", "2"]


@pytest.fixture
def results(tmp_path, monkeypatch):
    root = tmp_path / "results"
    monkeypatch.setenv("ACKERMANN_RESULTS", str(root))
    return root


def _tune(*args: str):
    return runner.invoke(app, ["tune", *args])


def _run_dir(root: Path) -> Path:
    (run_dir,) = (root / "tune").iterdir()
    return run_dir


def _stderr_line(out) -> str:
    lines = [line for line in out.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, out.output
    return lines[0]


# --- the objective ---------------------------------------------------------------------------


def test_failed_robots_count_with_the_penalty_and_statistics_follow_numpy():
    values = penalized(
        np.array([0.1, np.nan, 0.3, 0.2]), np.array([False, False, True, False]), 5.0
    )
    assert values.tolist() == [0.1, 5.0, 5.0, 0.2]  # NaN and failed: the penalty, never dropped
    assert objective(values, "mean") == pytest.approx(np.mean(values))
    assert objective(values, "q90") == pytest.approx(np.percentile(values, 90))
    assert objective(values, "median") == pytest.approx(np.median(values))
    assert objective(values, "max") == 5.0
    for bad in ("q101", "mode", "q", "90"):
        with pytest.raises(ParameterError, match="statistic must be one of"):
            check_statistic(bad)


def test_a_diverged_or_collided_robot_counts_with_the_penalty(monkeypatch):
    """The outcome of each robot, as the population reports it, decides its penalty."""
    from ackermann.core.evaluation import METRICS

    class Fake:
        def __init__(self, n):
            self.metrics = {m: np.full(n, 0.25) for m in METRICS}
            self.metrics["outcome"] = np.array(["completed", "collided", "diverged"][:n])
            self.metrics["rms_error_steady"][2] = np.nan

    def build(values, **_):  # robot 4 refuses the searched value (a range its group checks)
        if values.get("robot") == 4:
            raise UsageError("controller.kp must be > 0 (got -1)")
        return type("Setup", (), {"experiment": object()})()

    monkeypatch.setattr(tune_space, "run_population", lambda experiments: Fake(len(experiments)))
    monkeypatch.setattr(tune_space, "with_values", lambda values, point: point)
    monkeypatch.setattr(tune_space.build, "build_simulation", build)
    robots = tune_space.Robots(
        groups=[({}, {}, [0, 1, 2, 3, 4])],
        sets=[{"robot": i} for i in range(5)],
        shown=[{}] * 5,
        broken={3: "its course cannot be planned"},
        drawn=[],
    )
    # the default penalty is worse than any tracking robot, whichever way the metric goes
    assert tune_space.resolved(tune_space.Options()).penalty == 1.0
    assert tune_space.resolved(tune_space.Options(direction="maximize")).penalty == -1.0
    options = tune_space.resolved(tune_space.Options(penalty=7.0))
    e = tune_space.evaluate(robots, {}, options)
    assert e.outcome == ["completed", "collided", "diverged", "not built", "not built"]
    assert e.values.tolist() == [0.25, 7.0, 7.0, 7.0, 7.0]
    assert e.objective == pytest.approx((0.25 + 28.0) / 5)
    assert "controller.kp must be > 0" in e.reasons[4]


# --- a study ---------------------------------------------------------------------------------


@pytest.mark.slow  # a whole study, the held-out runs and its files
def test_a_study_writes_its_files_and_a_tuned_group_that_simulate_uses(results):
    out = _tune(
        "--search",
        KP,
        "--search",
        "compensation.integral_gain=interval(0.1,0.5)",
        "--trials",
        "2",
        *SMALL,
        "asymmetry.steer_gain_right=interval(0.8,1)",
        *TINY,
    )
    assert out.exit_code == 0, out.output
    run_dir = _run_dir(results)
    for name in (
        ".hydra/config.yaml",
        ".hydra/overrides.yaml",
        "tune.json",
        "study.db",
        "trials.csv",
        "holdout.csv",
        "summary.csv",
        "tune.png",
        "tune.svg",
        "controller/tuned.yaml",
    ):
        assert (run_dir / name).is_file(), name
    assert "tune: 2 of 2 trials done" in out.output
    trials = pd.read_csv(run_dir / "trials.csv")
    assert trials["state"].tolist() == ["COMPLETE", "COMPLETE"]
    assert trials["controller.kp"].between(0.5, 4).all()
    assert np.isfinite(trials["objective"]).all() and (trials["penalized"] == 0).all()
    holdout = pd.read_csv(run_dir / "holdout.csv")
    assert sorted(holdout["config"]) == ["default"] * 2 + ["tuned"] * 2
    # the held-out robots are drawn with another seed than the training robots
    train_robots = tune.draw_population(
        ["asymmetry.steer_gain_right=interval(0.8,1)", f"seed={tune.SEED_RANGE}", *TINY],
        [],
        2,
        0,
        "t",
    )
    assert set(holdout["seed"]).isdisjoint(s["seed"] for s in train_robots.sets)
    summary = pd.read_csv(run_dir / "summary.csv").set_index("config")
    best = trials.loc[trials["objective"].idxmin()]
    assert summary.loc["tuned", "controller.kp"] == pytest.approx(best["controller.kp"])
    assert summary.loc["default", "controller.kp"] == pytest.approx(ControllerGains().kp)
    tuned = yaml.safe_load((run_dir / "controller" / "tuned.yaml").read_text())
    defaults = yaml.safe_load((run_dir / ".hydra" / "config.yaml").read_text())["controller"]
    assert set(tuned) == set(defaults)  # the whole group
    assert tuned == {**defaults, "kp": pytest.approx(best["controller.kp"])}
    # a file per group, each holding its own group's keys only
    compensation = yaml.safe_load((run_dir / "compensation" / "tuned.yaml").read_text())
    base = yaml.safe_load((run_dir / ".hydra" / "config.yaml").read_text())["compensation"]
    assert compensation == {
        **base,
        "integral_gain": pytest.approx(best["compensation.integral_gain"]),
    }

    sim = runner.invoke(
        app,
        [
            "simulate",
            "controller=tuned",
            f"hydra.searchpath=[file://{run_dir.resolve()}]",
            *TINY,
            "output.timeseries=false",
        ],
    )
    assert sim.exit_code == 0, sim.output
    (sim_dir,) = (results / "simulate").iterdir()
    used = yaml.safe_load((sim_dir / ".hydra" / "config.yaml").read_text())["controller"]
    assert used["kp"] == pytest.approx(best["controller.kp"])


def test_a_trackers_own_key_is_searched_and_lands_in_its_tuned_group(results):
    out = _tune(
        "controller=stanley",
        "--search",
        "controller.params.gain=interval(1,6)",
        "--trials",
        "2",
        *SMALL,
        *TINY,
    )
    assert out.exit_code == 0, out.output
    run_dir = _run_dir(results)
    trials = pd.read_csv(run_dir / "trials.csv")
    assert trials["controller.params.gain"].between(1, 6).all()
    best = trials.loc[trials["objective"].idxmin()]
    summary = pd.read_csv(run_dir / "summary.csv").set_index("config")
    assert summary.loc["default", "controller.params.gain"] == pytest.approx(
        ControllerGains(tracker="stanley").tracker_settings.gain
    )
    tuned = yaml.safe_load((run_dir / "controller" / "tuned.yaml").read_text())
    defaults = yaml.safe_load((run_dir / ".hydra" / "config.yaml").read_text())["controller"]
    assert tuned["tracker"] == "stanley"
    assert tuned["params"] == {
        **defaults["params"],
        "gain": pytest.approx(best["controller.params.gain"]),
    }


@pytest.mark.slow  # a whole study, the held-out runs and its files
def test_a_resumed_study_goes_on_with_its_search_space_and_refuses_another(results, monkeypatch):
    args = ["--search", KP, *SMALL, *TINY]
    assert _tune(*args, "--trials", "1").exit_code == 0
    run_dir = _run_dir(results)
    out = _tune("--resume", str(run_dir), "--trials", "2")
    assert out.exit_code == 0, out.output
    assert "tune: 1 of 1 trials done" in out.output  # the one trial left
    trials = pd.read_csv(run_dir / "trials.csv")
    assert trials["number"].tolist() == [0, 1]
    assert (trials["state"] == "COMPLETE").all()
    assert len(pd.read_csv(run_dir / "summary.csv")) == 2  # evaluated again, with 2 trials
    other = _tune("--resume", str(run_dir), "--search", "controller.kd=interval(1,3)")
    assert other.exit_code == 2
    assert "keeps its search space" in _stderr_line(other)
    metric = _tune("--resume", str(run_dir), "--metric", "max_error")
    assert metric.exit_code == 2 and "a resumed study keeps it" in _stderr_line(metric)
    overrides = _tune("--resume", str(run_dir), "obstacles=dense")
    assert overrides.exit_code == 2 and "give none" in _stderr_line(overrides)
    assert len(pd.read_csv(run_dir / "trials.csv")) == 2  # nothing lost

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(tune, "evaluate", interrupted)  # going on to 3, stopped in the trial
    assert _tune("--resume", str(run_dir), "--trials", "3").exit_code == 130
    assert not (run_dir / "summary.csv").exists()  # the earlier finish no longer stands
    assert pd.read_csv(run_dir / "trials.csv")["state"].tolist() == ["COMPLETE"] * 2 + ["FAIL"]


@pytest.mark.slow  # a whole study, the held-out runs and its files
def test_ctrl_c_keeps_the_finished_trials_and_resume_finishes_the_study(results, monkeypatch):
    real = tune.evaluate
    calls = {"n": 0}

    def interrupted(*a, **k):
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt
        return real(*a, **k)

    monkeypatch.setattr(tune, "evaluate", interrupted)
    out = _tune("--search", KP, "--trials", "3", *SMALL, *TINY)
    assert out.exit_code == 130, out.output
    assert "--resume" in out.stderr
    run_dir = _run_dir(results)
    assert not (run_dir / "summary.csv").exists()  # not presented as finished
    study = optuna.load_study(study_name=tune.STUDY, storage=f"sqlite:///{run_dir / tune.STORAGE}")
    assert [t.state.name for t in study.trials] == ["COMPLETE", "FAIL"]
    monkeypatch.setattr(tune, "evaluate", real)
    assert _tune("--resume", str(run_dir)).exit_code == 0
    states = pd.read_csv(run_dir / "trials.csv")["state"].tolist()
    assert states.count("COMPLETE") == 3 and states.count("FAIL") == 1
    assert (run_dir / "summary.csv").is_file()


# --- refusals --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--search", "controller.kpp=interval(1,2)"], "unknown key 'kpp'"),
        (
            ["--search", "controller.kp=interval(2,1)"],
            "needs an interval with low < high (got [2.0, 1.0])",
        ),
        (["--search", "controller.kp=interval(-1,2)"], "at controller.kp=-1.0: controller.kp"),
        (["--search", "controller.kp=3"], "give a range"),
        (["--search", "controller.kp"], "give KEY=SPEC"),
        (["--search", "plant.kind=choice(1,2)"], "plant.kind is not a number"),
        (["--search", "controller.traction_aware=choice(0,1)"], "is not a number"),
        (["--search", "controller.kp=choice(1,fast)"], "'fast' is not one"),
        (["--search", "robot.gear_teeth_wheel=interval(70,90)"], "holds whole numbers"),
        (["--search", "friction=interval(0.1,0.9)"], "not a key of a config group"),
        (["--search", KP, "--search", KP], "searched twice"),
        (["--search", KP, "controller.kp=2"], "also set by an override"),
        (["--search", KP, "controller=choice(feedback_linearization)"], "group is drawn"),
        (
            ["--search", "controller.params.gain=interval(1,2)"],
            "unknown key 'gain'; keys in controller.params: ",
        ),
        (
            ["controller=stanley", "--search", "controller.params.gian=interval(1,2)"],
            "unknown key 'gian'; keys in controller.params: gain, softening",
        ),
        (["--search", "controller.kp.x=interval(1,2)"], "unknown key 'x'; keys in controller.kp"),
        (["--search", KP, "--trials", "0"], "--trials must be in [1, 100000]"),
        (["--search", KP, "--robots", "0"], "--robots must be in"),
        (["--search", KP, "--holdout-seed", "0"], "--holdout-seed must differ"),
        (["--search", KP, "--metric", "outcome"], "--metric must be a metric column"),
        (["--search", KP, "--statistic", "q200"], "--statistic must be one of"),
        (["--search", KP, "--direction", "up"], "--direction must be minimize or maximize"),
        (["--search", KP, "robot.mas=interval(1,2)"], "robot.mas"),
        (["--search", KP, "scenario=turn_test"], "tune runs closed loops"),
        (["--search", KP, "--cfg", "job"], "not taken by tune"),
        (["--search", KP, "seed=3"], "no population to draw from"),
        ([], "nothing to tune"),
    ],
)
def test_bad_input_is_one_line_exit_2_and_no_run_directory(results, args, words):
    out = _tune(*SMALL, *args, *TINY)  # (the later of two same options wins)
    assert out.exit_code == 2, out.output
    line = _stderr_line(out)
    assert line.startswith("ackermann tune: ") and words in line, line
    assert "Traceback" not in out.output
    assert not (results / "tune").exists()


def test_resume_of_a_directory_without_a_study_is_refused(results, tmp_path):
    out = _tune("--resume", str(tmp_path))
    assert out.exit_code == 2
    assert "not a tune run directory" in _stderr_line(out)
    for text in (
        "{not json",
        '{"format": 1, "overrides": [], "search": [], "options": {"robotz": 3}}',
    ):
        (tmp_path / tune.SPEC).write_text(text)
        out = _tune("--resume", str(tmp_path))
        assert out.exit_code == 2
        assert "unreadable or not a tune study's" in _stderr_line(out)


@pytest.mark.slow  # a whole study
def test_a_chosen_run_directory_is_used_and_never_written_over(results, tmp_path):
    where = tmp_path / "my_study"
    args = ["--search", KP, "--trials", "1", *SMALL, *TINY, f"hydra.run.dir={where}"]
    assert _tune(*args).exit_code == 0
    assert (where / "summary.csv").is_file() and not (results / "tune").exists()
    again = _tune(*args)
    assert again.exit_code == 2 and "already holds a run" in _stderr_line(again)
    assert len(pd.read_csv(where / "trials.csv")) == 1


@pytest.mark.slow  # a whole study first
def test_a_damaged_study_database_is_one_line_and_exit_1(results):
    assert _tune("--search", KP, "--trials", "1", *SMALL, *TINY).exit_code == 0
    run_dir = _run_dir(results)
    (run_dir / tune.STORAGE).write_bytes(b"not a database" * 100)
    out = _tune("--resume", str(run_dir), "--trials", "2")
    assert out.exit_code == 1
    line = _stderr_line(out)
    assert line.startswith("ackermann tune: the study failed: ") and "Traceback" not in out.output
    # the database is what failed: the line points at the trials table, which stays
    assert line.endswith(f"(the trials finished before it are listed in {run_dir / 'trials.csv'})")
    assert len(pd.read_csv(run_dir / "trials.csv")) == 1  # what was written stays


def test_without_optuna_the_command_says_how_to_install_it(results, monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "optuna" else real(name, *a)
    )
    out = _tune("--search", KP, *TINY)
    assert out.exit_code == 2
    line = _stderr_line(out)
    assert "tune needs Optuna" in line and "ackermann-runner[tune]" in line


def test_tune_help_loads_neither_optuna_nor_the_numerics():
    code = (
        "import sys\nfrom typer.testing import CliRunner\nfrom ackermann.cli.app import app\n"
        "out = CliRunner().invoke(app, ['tune', '--help'])\n"
        "assert out.exit_code == 0 and '--search' in out.output and '--resume' in out.output\n"
        "print(sorted(m for m in ('optuna', 'numpy', 'numba', 'matplotlib', 'hydra') "
        "if m in sys.modules))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.stdout.strip() == "[]", done.stdout + done.stderr


def test_the_study_figure_has_a_panel_per_key_with_units():

    trials = {
        "number": [0, 1, 2],
        "objective": [0.3, float("nan"), 0.2],
        "controller.kp": [1.0, 2.0, 3.0],
        "controller.kd": [2.0, 3.0, 4.0],
    }
    fig = population_plots.tune_figure(
        trials,
        ["controller.kp", "controller.kd"],
        {"controller.kp": "1/s^2", "controller.kd": "1/s"},
        "rms_error_steady",
        "q90",
        log=frozenset({"controller.kd"}),
    )
    visible = [ax for ax in fig.axes if ax.get_visible()]
    assert len(visible) == 3
    assert visible[0].get_ylabel() == "q90 of rms_error_steady [m]"
    assert [ax.get_xlabel() for ax in visible[1:]] == [
        "controller.kp [1/s^2]",
        "controller.kd [1/s]",
    ]
    assert [ax.get_xscale() for ax in visible[1:]] == ["linear", "log"]
    assert tune.unit_of("controller.kp") == "1/s^2"
    assert tune.unit_of("controller.steer_use") == "-"
