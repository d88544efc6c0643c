"""``ackermann sweep``: a real Hydra multirun, validated up front, with per-job status,
a summary table and figures, faults that do not stop the others, resume and re-aggregation."""

from __future__ import annotations

import csv
import os
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import the_sweep_dir
from typer.testing import CliRunner

from ackermann.cli import commands, tasks
from ackermann.cli.app import app
from ackermann.cli.sweep import expand
from ackermann.conf import assembly as build

runner = CliRunner()
FAST = ["scenario=turn_test", "sim.duration=6", "output.figures=false"]  # a second per job


def _summary(sweep_dir: Path) -> list[dict]:
    with (sweep_dir / "summary.csv").open() as fh:
        return list(csv.DictReader(fh))


def test_expansion_follows_hydra():
    points, swept = expand(["friction=0.1,0.2", "seed=range(0,3)", "plant=dynamic"])
    assert len(points) == 6 and swept == ["friction", "seed"]
    assert points[0] == ["friction=0.1", "seed=0", "plant=dynamic"]


def test_a_sweep_runs_one_job_per_point_and_summarizes(results):
    out = runner.invoke(app, ["sweep", "friction=0.2,0.9", "asymmetry=symmetric,asymmetric", *FAST])
    assert out.exit_code == 0, out.output
    sweep_dir = the_sweep_dir(results)
    assert "4 of 4 jobs succeeded" in out.output
    # a progress line after each job (any launcher: jobs append to the sweep's progress file)
    assert [
        line.split(" (")[0]
        for line in out.output.splitlines()
        if line.startswith("sweep: ") and " done " in line
    ] == [f"sweep: {k} of 4 jobs done" for k in range(1, 5)]
    assert "left)" in out.output
    rows = _summary(sweep_dir)
    assert [r["job"] for r in rows] == ["0", "1", "2", "3"]
    assert {(r["friction"], r["asymmetry"]) for r in rows} == {
        ("0.2", "symmetric"),
        ("0.2", "asymmetric"),
        ("0.9", "symmetric"),
        ("0.9", "asymmetric"),
    }
    assert all(r["status"] == "ok" for r in rows)
    assert all(float(r["job_seconds"]) > 0 for r in rows)  # each job's own wall time
    assert [r["dir"] for r in rows] == [str(sweep_dir / k) for k in ("0", "1", "2", "3")]
    for r in rows:  # each job wrote what simulate writes, in its own directory
        assert (sweep_dir / r["dir"] / "metrics.csv").is_file()
        assert (sweep_dir / r["dir"] / ".hydra" / "overrides.yaml").is_file()
        asym = float(r["turn_radius_asymmetry"])
        assert (asym < 1e-9) == (r["asymmetry"] == "symmetric")
    assert (sweep_dir / "multirun.yaml").is_file()
    assert (sweep_dir / "sweep_friction.png").is_file()


def test_a_bad_point_stops_the_sweep_before_any_job(results):
    out = _cli("sweep", "friction=0.1,7", *FAST, env_root=results)
    assert out.returncode == 2
    assert out.stderr.strip() == (
        "ackermann sweep: sweep point 1 (friction=7): friction must be in (0, 1.5] (got 7)"
    )
    assert not results.exists()


# Bad values of plain keys: the pre-flight derives such points from one composed config
# (typed updates, no recomposition); the message must be the one a full composition gives.
@pytest.mark.parametrize(
    "key, good, bad",
    [
        ("friction", "0.2", "abc"),
        ("seed", "1", "1.5"),
        ("seed", "1", "-1"),
        ("robot.mass", "5", "abc"),
        ("robot.mass", "5", "-1"),
        ("robot.nosuch", "1", "2"),
        ("sede", "1", "2"),
        ("obstacles.goal", "[12,1]", "[1]"),
        ("residual.filter_time_constant", "1", "-1"),
    ],
)
def test_a_derived_point_fails_as_its_full_composition_does(key, good, bad, results, capsys):
    from ackermann.cli import runner as cli_runner
    from ackermann.cli.errors import UsageError
    from ackermann.cli.sweep import preflight

    with pytest.raises(UsageError) as err:
        preflight("simulate", commands.task("simulate").check, [f"{key}={good},{bad}"])
    # the first failing point: the bad value, or the good one when the key itself is unknown
    i = 0 if key in ("robot.nosuch", "sede") else 1
    point = f"{key}={(good, bad)[i]}"
    prefix = f"sweep point {i} ({point}): "
    assert str(err.value).startswith(prefix)
    assert cli_runner.run("simulate", [point]) == 2  # composed in full; stops before running
    single = capsys.readouterr().err.strip().removeprefix("ackermann simulate: ")
    assert str(err.value).removeprefix(prefix) == single


def test_a_key_set_twice_is_checked_in_command_line_order(results):
    from ackermann.cli.errors import UsageError
    from ackermann.cli.sweep import preflight

    check = commands.task("simulate").check
    with pytest.raises(UsageError, match=r"point 0 .*friction must be in \(0, 1.5\] \(got 7\)"):
        preflight("simulate", check, ["friction=0.2,0.9", "++friction=7"])  # 7 wins
    assert preflight("simulate", check, ["++friction=7", "friction=0.2,0.9"])[0] == 2


def test_hydra_composes_each_point_once(results, monkeypatch):
    """The pre-flight has composed and checked every point, so Hydra's sweeper does not
    compose them all again before launching: one composition per job (the launcher's)."""
    from hydra._internal.config_loader_impl import ConfigLoaderImpl
    from hydra.plugins.sweeper import Sweeper

    calls = []
    real = ConfigLoaderImpl.load_sweep_config
    monkeypatch.setattr(
        ConfigLoaderImpl,
        "load_sweep_config",
        lambda self, cfg, overrides: calls.append(overrides) or real(self, cfg, overrides),
    )
    out = runner.invoke(app, ["sweep", "friction=0.2,0.4,0.9", *FAST])
    assert out.exit_code == 0, out.output
    assert sorted(o[0] for o in calls) == ["friction=0.2", "friction=0.4", "friction=0.9"]
    from hydra._internal.core_plugins.basic_sweeper import BasicSweeper

    assert BasicSweeper.validate_batch_is_legal is Sweeper.validate_batch_is_legal  # restored


def test_a_course_the_planner_cannot_solve_fails_that_job_only(results):
    out = runner.invoke(app, ["sweep", "planner.turn_radius=1,30", "sim.duration=5"])
    assert out.exit_code == 1
    rows = _summary(the_sweep_dir(results))
    assert [r["status"] for r in rows] == ["ok", "failed"]
    assert "no room for a turn-around of radius 30 m" in rows[1]["reason"]
    assert "1 of 2 jobs succeeded; failed: job 1 planner.turn_radius=30" in out.output


def test_a_course_that_cannot_be_planned_is_planned_once(results, monkeypatch):
    from ackermann.core import planner

    calls = []
    real = planner.make_reference
    monkeypatch.setattr(build, "_REFERENCES", {})  # nothing planned before in this process
    monkeypatch.setattr(build, "make_reference", lambda *a, **k: calls.append(1) or real(*a, **k))
    out = runner.invoke(app, ["sweep", "planner.turn_radius=30", "seed=0,1,2", "sim.duration=5"])
    assert out.exit_code == 1
    rows = _summary(the_sweep_dir(results))
    assert [r["status"] for r in rows] == ["failed"] * 3
    assert len({r["reason"] for r in rows}) == 1
    assert all(float(r["job_seconds"]) >= 0 for r in rows)  # failed jobs are timed too
    assert len(calls) == 1  # the failure is remembered: the other jobs fail at once


def test_a_failing_job_does_not_stop_the_others(results, monkeypatch):
    real = tasks.run_setup

    def flaky(setup):
        if setup.ground.friction == 0.9:
            raise RuntimeError("simulated divergence")
        return real(setup)

    monkeypatch.setattr(tasks, "run_setup", flaky)
    out = runner.invoke(app, ["sweep", "friction=0.2,0.9,0.4", *FAST])
    assert out.exit_code == 1
    assert (
        "2 of 3 jobs succeeded; failed: job 1 friction=0.9: RuntimeError: simulated divergence"
    ) in out.output
    sweep_dir = the_sweep_dir(results)
    rows = _summary(sweep_dir)
    assert [r["status"] for r in rows] == ["ok", "failed", "ok"]
    assert float(rows[1]["job_seconds"]) > 0
    assert (sweep_dir / rows[1]["dir"] / "FAILED").is_file()
    assert not (sweep_dir / rows[1]["dir"] / "metrics.csv").exists()


def test_an_unexpected_error_of_a_point_fails_its_job_alone(results, monkeypatch):
    """The pre-flight refuses bad values; an error that is not one (a point in range whose
    build raises) is left to its job, which records it; the others run."""
    real = build.build_simulation

    def flaky(cfg, plan=True, picked=None):
        if cfg["friction"] == 0.9:
            raise ZeroDivisionError("float division by zero (test)")
        return real(cfg, plan=plan, picked=picked)

    monkeypatch.setattr(build, "build_simulation", flaky)
    out = runner.invoke(app, ["sweep", "friction=0.2,0.9", *FAST])
    assert out.exit_code == 1
    assert "failed: job 1 friction=0.9: ZeroDivisionError: float division by zero" in out.output
    assert [r["status"] for r in _summary(the_sweep_dir(results))] == ["ok", "failed"]


@pytest.mark.parametrize(
    ("case", "noted"), [(FAST, True), ([*FAST, "plant=dynamic", "surface=table5"], False)]
)
def test_a_sweep_over_a_seed_that_draws_nothing_says_so_before_it_runs(results, case, noted):
    out = runner.invoke(app, ["sweep", "seed=0,1", *case])
    assert out.exit_code == 0, out.output
    note = "ackermann sweep: note: seed is swept, but nothing in these runs draws from it"
    assert (note in out.output) == noted
    if noted:  # once, before the jobs
        assert out.output.count(note) == 1
        assert out.output.index(note) < out.output.index("sweep: 2 jobs -> ")
    rows = _summary(the_sweep_dir(results))
    assert (rows[0]["turn_radius_left"] == rows[1]["turn_radius_left"]) == noted


def test_resume_reruns_only_unfinished_jobs(results):
    out = runner.invoke(app, ["sweep", "friction=0.2,0.4", *FAST])
    assert out.exit_code == 0
    sweep_dir = the_sweep_dir(results)
    done = sweep_dir / "0" / "metrics.csv"
    stamp = done.stat().st_mtime_ns
    (sweep_dir / "1" / "metrics.csv").unlink()  # job 1 did not finish
    out = runner.invoke(app, ["sweep", "--resume", str(sweep_dir)])
    assert out.exit_code == 0, out.output
    assert "job 0: finished before, skipped" in out.output
    assert done.stat().st_mtime_ns == stamp
    assert all(float(r["job_seconds"]) > 0 for r in _summary(sweep_dir))  # job 0: its first run
    assert (sweep_dir / "1" / "metrics.csv").is_file()


def test_resume_takes_only_hydra_settings_beside_the_recorded_sweep(results):
    out = runner.invoke(app, ["sweep", "friction=0.2,0.4", *FAST])
    assert out.exit_code == 0
    sweep_dir = the_sweep_dir(results)
    bad = _cli("sweep", "--resume", str(sweep_dir), "friction=0.9", env_root=results)
    assert bad.returncode == 2
    assert bad.stderr.strip() == (
        f"ackermann sweep: --resume {sweep_dir} re-runs its recorded sweep (friction=0.2,0.4 "
        f"{' '.join(FAST)}); besides it, pass only Hydra settings such as "
        "hydra/launcher=joblib (got friction=0.9)"
    )
    same = runner.invoke(app, ["sweep", "--resume", str(sweep_dir), "friction=0.2,0.4", *FAST])
    assert same.exit_code == 0 and same.output.count("finished before, skipped") == 2


@pytest.mark.slow
def test_resume_on_the_parallel_launcher(results):
    """The resume flag reaches worker processes (it travels in each job's config)."""
    joblib = ["hydra/launcher=joblib", "hydra.launcher.n_jobs=2"]
    out = _cli("sweep", "friction=0.2,0.4", *FAST, *joblib, env_root=results)
    assert out.returncode == 0, out.stderr[-2000:]
    sweep_dir = the_sweep_dir(results)
    done = sweep_dir / "0" / "metrics.csv"
    stamp = done.stat().st_mtime_ns
    (sweep_dir / "1" / "metrics.csv").unlink()
    out = _cli("sweep", "--resume", str(sweep_dir), "--cfg", "hydra", env_root=results)
    assert out.returncode == 2  # one run's config only; nothing runs
    assert out.stderr.strip() == (
        "ackermann sweep: --cfg hydra prints one run's "
        "configuration: give one point to `ackermann simulate ... "
        "--cfg hydra`"
    )
    assert not (sweep_dir / "1" / "metrics.csv").exists()
    out = _cli("sweep", "--resume", str(sweep_dir), env_root=results)  # the recorded launcher
    assert out.returncode == 0, out.stderr[-2000:]
    assert "Joblib.Parallel(n_jobs=2" in out.stdout + out.stderr
    assert done.stat().st_mtime_ns == stamp  # job 0 skipped in its worker
    assert (sweep_dir / "1" / "metrics.csv").is_file()


def test_aggregate_rebuilds_the_summary(results):
    out = runner.invoke(app, ["sweep", "friction=0.2,0.4", *FAST])
    assert out.exit_code == 0
    sweep_dir = the_sweep_dir(results)
    (sweep_dir / "summary.csv").unlink()
    assert (sweep_dir / "sweep_friction.png").is_file()
    # figures this aggregation will not draw (Fig. 12 of a closed loop, a key not swept
    # now), and the user's own files
    stale = ["fig12_lateral_acceleration.png", "sweep_scenario.svg", "sweep_sim_duration.png"]
    mine = ["sweep_notes.png", "my_figure.png"]
    for name in stale + mine:
        (sweep_dir / name).write_text("x")
    out = runner.invoke(app, ["sweep", "--aggregate", str(sweep_dir)])
    assert out.exit_code == 0
    assert len(_summary(sweep_dir)) == 2
    assert not any((sweep_dir / name).exists() for name in stale)
    assert all((sweep_dir / name).is_file() for name in [*mine, "sweep_friction.png"])
    bad = runner.invoke(app, ["sweep", "--aggregate", str(results / "nowhere")])
    assert bad.exit_code == 2


def _cli(*args, env_root):
    env = dict(os.environ, ACKERMANN_RESULTS=str(env_root))
    return subprocess.run(
        [sys.executable, "-m", "ackermann.cli.app", *args],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )


def closed_after_first_line(args: list[str], root: Path) -> tuple[int, str, str]:
    """(exit code, first line, stderr) of ``ackermann ARGS`` whose stdout is read for one
    line and then closed, as ``ackermann ... | head -1`` does."""
    env = dict(os.environ, ACKERMANN_RESULTS=str(root))
    proc = subprocess.Popen(
        [sys.executable, "-m", "ackermann.cli", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    assert proc.stdout is not None and proc.stderr is not None
    first = proc.stdout.readline()
    proc.stdout.close()
    err = proc.stderr.read()
    return proc.wait(timeout=300), first, err


@pytest.mark.slow
def test_a_closed_output_pipe_stops_the_sweep_and_keeps_its_finished_jobs(results):
    code, first, err = closed_after_first_line(["sweep", "friction=0.2,0.4,0.6", *FAST], results)
    assert first.startswith("sweep: 3 jobs -> ")
    assert code == 141, err  # as a shell reports SIGPIPE
    assert "Traceback" not in err and "Logging error" not in err
    assert err.strip().endswith("runs the rest")  # one line: stopped, the finished jobs kept
    sweep_dir = the_sweep_dir(results)
    rows = _summary(sweep_dir)
    assert rows[0]["status"] == "ok"  # the job that saw the pipe closed had finished
    assert len(rows) == 3  # every job planned, those never started too
    assert all(
        r["status"] == "ok"
        or r["reason"]
        in ("did not finish (no metrics.csv)", "never started (the launcher stopped before it)")
        for r in rows
    )
    out = runner.invoke(app, ["sweep", "--resume", str(sweep_dir)])
    assert out.exit_code == 0 and "3 of 3 jobs succeeded" in out.output


def test_closed_loop_friction_sweep_draws_fig12(results):
    out = runner.invoke(
        app,
        [
            "sweep",
            "friction=0.2,0.9",
            "plant=dynamic",
            "surface=table5",
            "obstacles=none",
            "sim.duration=40",
        ],
    )
    assert out.exit_code == 0, out.output
    sweep_dir = the_sweep_dir(results)
    assert (sweep_dir / "fig12_lateral_acceleration.png").is_file()
    rows = _summary(sweep_dir)
    assert float(rows[1]["a_lat_oscillation"]) > float(rows[0]["a_lat_oscillation"])


def test_text_cells_with_commas_survive_the_csv(tmp_path):
    from ackermann.cli.files import write_csv

    write_csv(tmp_path / "t.csv", {"point": ["network.hidden=[16,8]", 'say "hi"'], "x": [1.5, 2]})
    with (tmp_path / "t.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert rows == [{"point": "network.hidden=[16,8]", "x": "1.5"}, {"point": 'say "hi"', "x": "2"}]


def test_two_sweeps_in_the_same_second_get_their_own_directories(results, monkeypatch):
    from ackermann.cli import sweep as sweeping

    monkeypatch.setattr(sweeping.time, "strftime", lambda fmt: "2026-01-01_00-00-00")
    first = runner.invoke(app, ["sweep", "friction=0.3,0.4", *FAST])
    second = runner.invoke(app, ["sweep", "seed=7,8,9", *FAST])
    assert first.exit_code == 0 and second.exit_code == 0, first.output + second.output
    dirs = sorted((results / "sweeps").iterdir())
    assert [d.name for d in dirs] == ["2026-01-01_00-00-00", "2026-01-01_00-00-00-1"]
    assert [len(_summary(d)) for d in dirs] == [2, 3]
    assert {r["friction"] for r in _summary(dirs[0])} == {"0.3", "0.4"}


@pytest.mark.slow
def test_concurrent_sweeps_do_not_mix(results):
    """Two sweeps started together, each with its own directory, jobs and
    summary, and each reporting its own jobs."""
    cmd = [sys.executable, "-m", "ackermann.cli.app", "sweep", *FAST]
    pipe = subprocess.PIPE
    procs = [
        subprocess.Popen([*cmd, points], stdout=pipe, stderr=pipe, text=True)
        for points in ("friction=0.3,0.4", "seed=7,8,9")
    ]
    outs = [p.communicate(timeout=300) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outs
    assert "2 of 2 jobs succeeded" in outs[0][0] and "3 of 3 jobs succeeded" in outs[1][0]
    dirs = sorted((results / "sweeps").iterdir())
    assert sorted(len(_summary(d)) for d in dirs) == [2, 3]


def test_a_slurm_sweep_where_there_is_no_slurm_is_refused(results, monkeypatch):
    import shutil

    monkeypatch.setattr(shutil, "which", lambda name: None)
    out = runner.invoke(app, ["sweep", "hydra/launcher=submitit_slurm", "friction=0.2,0.3", *FAST])
    assert out.exit_code == 2
    assert (
        "hydra/launcher=submitit_slurm: no Slurm on this machine (sbatch and srun are not on "
        "PATH)" in out.output
    )
    assert not (results / "sweeps").exists()
    # a cluster's login node with sbatch but no srun: refused before the pre-flight too
    monkeypatch.setattr(
        shutil, "which", lambda name: "/usr/bin/sbatch" if name == "sbatch" else None
    )
    out = runner.invoke(app, ["sweep", "--batch", "hydra/launcher=slurm_cpu", "seed=0,1", *FAST])
    assert out.exit_code == 2
    assert "hydra/launcher=slurm_cpu: no Slurm on this machine (srun is not on PATH)" in out.output
    assert not (results / "sweeps").exists()


def test_the_slurm_preset_is_submitits_slurm_launcher_with_a_cluster_users_options():
    from ackermann.cli.runner import compose

    launcher = compose("simulate", ["hydra/launcher=slurm_cpu"]).hydra.launcher
    assert launcher._target_.endswith("SlurmLauncher")
    for key in ("partition", "account", "qos", "mem_gb", "cpus_per_task", "timeout_min", "setup"):
        assert key in launcher, key
    assert launcher.cpus_per_task == 8 and list(launcher.setup) == []


def test_a_given_sweep_directory_is_used_once(results, tmp_path):
    mine = tmp_path / "my_sweep"
    args = ["sweep", "friction=0.3,0.4", *FAST, f"hydra.sweep.dir={mine}"]
    assert runner.invoke(app, args).exit_code == 0
    assert len(_summary(mine)) == 2 and not (results / "sweeps").exists()
    again = runner.invoke(app, args)
    assert again.exit_code == 2 and f"hydra.sweep.dir: {mine} already holds a run" in again.output
    assert runner.invoke(app, ["sweep", "--resume", str(mine)]).exit_code == 0  # resume: reuse


def test_a_glob_of_a_group_sweeps_its_matching_options(results):
    points, swept = expand(["asymmetry=glob(sym*)", "friction=0.2,0.4"])
    assert swept == ["asymmetry", "friction"] and points == [
        ["asymmetry=symmetric", "friction=0.2"],
        ["asymmetry=symmetric", "friction=0.4"],
    ]


@pytest.mark.parametrize(
    ("command", "where", "bad"),
    [
        (["sweep", "friction=0.2,0.4"], "hydra.sweep.dir", "a\\b"),
        (["sweep", "friction=0.2,0.4"], "hydra.sweep.dir", "${oc.env:HOME}"),
        (["sweep", "friction=0.2,0.4"], "ACKERMANN_RESULTS", "${oc.env:HOME}"),
        (["sweep", "--batch", "friction=0.2,0.4"], "hydra.sweep.dir", "a\\b"),
        (["sweep", "--batch", "friction=0.2,0.4"], "ACKERMANN_RESULTS", "a\\b"),
        (["simulate"], "hydra.run.dir", "a\\b"),
        (["simulate"], "ACKERMANN_RESULTS", "${oc.env:HOME}"),
    ],
)
def test_a_results_path_hydra_cannot_take_is_refused_before_it_is_claimed(
    tmp_path, monkeypatch, command, where, bad
):
    """A backslash or '${' in the results directory: Hydra would read it as an escape or an
    interpolation. One line naming the setting, exit 2, and nothing created or claimed."""
    root = tmp_path / "results"
    monkeypatch.setenv(
        "ACKERMANN_RESULTS", str(root / bad if where == "ACKERMANN_RESULTS" else root)
    )
    given = [f"{where}={root / bad}"] if where.startswith("hydra") else []
    out = runner.invoke(app, [*command, *FAST, *given])
    assert out.exit_code == 2, out.output
    assert out.output.startswith(f"ackermann {command[0]}: {where}: ")
    assert "a results path with a backslash or '${' cannot be given to Hydra" in out.output
    assert len(out.output.strip().splitlines()) == 1
    assert not root.exists()


def test_resuming_a_sweep_moved_to_a_path_hydra_cannot_take_is_refused(results, tmp_path):
    out = runner.invoke(app, ["sweep", "--batch", "friction=0.3,0.4", *FAST])
    assert out.exit_code == 0, out.output
    moved = tmp_path / "a\\b"
    the_sweep_dir(results).rename(moved)
    out = runner.invoke(app, ["sweep", "--resume", str(moved)])
    assert out.exit_code == 2
    assert out.output.startswith("ackermann sweep: --resume: ") and "backslash" in out.output


@pytest.mark.parametrize("args", [[], ["friction=0.3"]])
def test_a_sweep_with_nothing_to_sweep_is_refused(results, args):
    out = runner.invoke(app, ["sweep", *args])
    assert out.exit_code == 2
    assert out.output.startswith("ackermann sweep: nothing to sweep: give a key several values")
    assert not results.exists()


@pytest.mark.parametrize("batch", [[], ["--batch"]])
@pytest.mark.parametrize("empty", ["seed=range(0,0)", "seed=range(5,2)", "asymmetry=glob(zz*)"])
def test_a_sweep_over_no_values_is_refused(results, batch, empty):
    out = runner.invoke(app, ["sweep", *batch, "friction=0.2,0.4", empty, *FAST])
    assert out.exit_code == 2
    assert out.output.strip() == (
        f"ackermann sweep: {empty}: sweeps over no values, so the "
        "sweep has no points; give the key at least one, e.g. "
        "'seed=range(0,5)'"
    )
    assert not results.exists()


def test_aggregate_and_resume_over_damaged_files(results):
    assert runner.invoke(app, ["sweep", "friction=0.2,0.3,0.4,0.5", *FAST]).exit_code == 0
    sweep_dir = the_sweep_dir(results)
    jobs = [sweep_dir / str(i) for i in range(4)]
    header = (jobs[0] / "metrics.csv").read_text().splitlines()[0]
    (jobs[0] / "metrics.csv").write_text(header + "\n")  # header only
    (jobs[1] / "metrics.csv").write_bytes(bytes(range(256)) * 4)  # binary junk
    (jobs[2] / ".hydra" / "overrides.yaml").write_text("{a: [unclosed")  # not YAML
    out = runner.invoke(app, ["sweep", "--aggregate", str(sweep_dir)])
    assert out.exit_code == 1 and "Traceback" not in out.output
    assert len(out.output.strip().splitlines()) == 2  # the summary's path, one line of failures
    rows = _summary(sweep_dir)
    assert [r["status"] for r in rows] == ["failed", "failed", "failed", "ok"]
    assert rows[0]["reason"].startswith("garbled metrics.csv (1 lines")
    assert rows[1]["reason"].startswith(("unreadable metrics.csv", "garbled metrics.csv"))
    assert rows[2]["reason"].startswith("unreadable .hydra/overrides.yaml")
    (sweep_dir / "multirun.yaml").write_text("hydra: [1, 2")
    out = runner.invoke(app, ["sweep", "--resume", str(sweep_dir)])
    assert out.exit_code == 2
    assert out.output.strip().startswith(
        f"ackermann sweep: --resume {sweep_dir}: multirun.yaml is unreadable"
    )
    assert len(out.output.strip().splitlines()) == 1


def test_a_custom_job_subdir_is_summarised_and_resumed(results):
    """hydra.sweep.subdir works as Hydra users expect (it ended in a traceback)."""
    out = runner.invoke(
        app,
        ["sweep", "friction=0.2,0.3", *FAST, "hydra.sweep.subdir=${hydra.job.override_dirname}"],
    )
    assert out.exit_code == 0, out.output
    sweep_dir = the_sweep_dir(results)
    rows = _summary(sweep_dir)
    assert [(r["job"], r["friction"], r["status"]) for r in rows] == [
        ("0", "0.2", "ok"),
        ("1", "0.3", "ok"),
    ]
    assert all(Path(r["dir"]).parent == sweep_dir for r in rows)
    assert all(Path(r["dir"]).name.startswith("friction=") for r in rows)
    assert all((Path(r["dir"]) / "metrics.csv").is_file() for r in rows)
    again = runner.invoke(app, ["sweep", "--resume", str(sweep_dir)])
    assert again.exit_code == 0 and "2 of 2 jobs succeeded" in again.output


def test_a_summary_that_cannot_be_written_is_one_line(results, monkeypatch):
    import errno

    from ackermann.cli import sweep

    out = runner.invoke(app, ["sweep", "friction=0.2,0.9", *FAST])
    assert out.exit_code == 0, out.output

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device", "summary.csv")

    monkeypatch.setattr(sweep, "write_csv", full)
    out = runner.invoke(app, ["sweep", "--aggregate", str(the_sweep_dir(results))])
    assert out.exit_code == 2 and "Traceback" not in out.output
    assert out.output.strip() == (
        "ackermann sweep: summary.csv: cannot write in summary.csv: No space left on device "
        "(the jobs' files are intact: `ackermann sweep --aggregate` rebuilds it)"
    )


def test_the_late_metrics_go_last():
    from ackermann.cli.output import late_last

    assert late_last(["job", "outcome", "rms_error", "first_collision_time", "status"]) == [
        "job",
        "rms_error",
        "status",
        "first_collision_time",
        "outcome",
    ]
