"""A sweep job runs in one process at a time: its directory's lock (``cli/joblock.py``), held
for as long as it runs and let go by the kernel however its process ends."""

from __future__ import annotations

import csv
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import the_sweep_dir
from typer.testing import CliRunner

from ackermann.cli import multirun
from ackermann.cli.app import app
from ackermann.cli.joblock import LOCK, holder, holding

runner = CliRunner()
FAST = ["scenario=turn_test", "sim.duration=6", "output.figures=false"]
HOLD = """
import fcntl, os, sys, time
fd = os.open(sys.argv[1], os.O_RDWR | os.O_CREAT, 0o644)
fcntl.flock(fd, fcntl.LOCK_EX)
os.ftruncate(fd, 0)
os.pwrite(fd, b"pid %d on a test host" % os.getpid(), 0)
print("held", flush=True)
time.sleep(float(sys.argv[2]))
"""


def _hold(lock: Path, seconds: float) -> subprocess.Popen:
    """Another process holding ``lock`` for ``seconds`` (as a job running there would)."""
    proc = subprocess.Popen(
        [sys.executable, "-c", HOLD, str(lock), str(seconds)], stdout=subprocess.PIPE, text=True
    )
    assert proc.stdout is not None and proc.stdout.readline().strip() == "held"
    return proc


def _summary(sweep_dir: Path) -> list[dict]:
    with (sweep_dir / "summary.csv").open() as fh:
        return list(csv.DictReader(fh))


def test_a_held_directory_is_another_processs_until_that_process_dies(tmp_path):
    proc = _hold(tmp_path / LOCK, 60)
    try:
        assert holder(tmp_path) == f"pid {proc.pid} on a test host"
        with holding(tmp_path) as other:
            assert other == f"pid {proc.pid} on a test host"  # not ours: do not run
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    # killed, it holds nothing (no stale lock to clean up): the next job takes it
    assert holder(tmp_path) is None
    with holding(tmp_path) as other:
        assert other is None
        assert f"pid {os.getpid()} on " in (tmp_path / LOCK).read_text()
    assert holder(tmp_path) is None  # let go when the job ends


def test_a_job_running_elsewhere_is_not_run_again_nor_counted_failed(results, monkeypatch):
    out = runner.invoke(app, ["sweep", "friction=0.2,0.4", *FAST])
    assert out.exit_code == 0, out.output
    sweep_dir = the_sweep_dir(results)
    (sweep_dir / "1" / "metrics.csv").unlink()  # job 1 as if an earlier launch still ran it
    proc = _hold(sweep_dir / "1" / LOCK, 60)
    try:
        out = runner.invoke(app, ["sweep", "--aggregate", str(sweep_dir)])
        rows = _summary(sweep_dir)
        assert [r["status"] for r in rows] == ["ok", "running"]
        assert f"pid {proc.pid}" in rows[1]["reason"]
        assert out.exit_code == 1
        assert (
            f"1 of 2 jobs succeeded; 1 job still running elsewhere (pid {proc.pid} on a "
            "test host): `ackermann sweep --resume"
        ) in out.output
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    # a resume while it runs skips it, waits for it, and counts what it left (nothing here:
    # the holder is killed as soon as the wait has seen it)
    proc = _hold(sweep_dir / "1" / LOCK, 600)
    looked = multirun.held_jobs

    def held_then_gone(dirs):
        found = looked(dirs)
        if found:
            proc.send_signal(signal.SIGKILL)
            proc.wait()
        return found

    monkeypatch.setattr(multirun, "held_jobs", held_then_gone)
    monkeypatch.setattr(multirun, "WAIT_POLL", 0.05)
    out = runner.invoke(app, ["sweep", "--resume", str(sweep_dir)])
    assert proc.poll() is not None
    assert "job 1: running in another process (pid" in out.output
    assert "sweep: 1 job still running in another process" in out.output  # and it waited
    assert out.exit_code == 1
    assert "failed: job 1 friction=0.4: did not finish" in out.output
    assert f"`ackermann sweep --resume {sweep_dir}` runs what did not finish again" in out.output
    out = runner.invoke(app, ["sweep", "--resume", str(sweep_dir)])
    assert out.exit_code == 0 and "2 of 2 jobs succeeded" in out.output, out.output


def test_a_batch_shard_running_elsewhere_gives_its_points_as_running(results):
    args = ["sweep", "--batch", "--shard-size", "2", "scenario=turn_test", "sim.duration=6"]
    out = runner.invoke(app, [*args, "asymmetry.rear_stiffness_right=0.6,0.8,1.0"])
    assert out.exit_code == 0, out.output
    sweep_dir = the_sweep_dir(results)
    for name in ("metrics.csv", "points.csv"):  # shard 0 as if an earlier launch still ran it
        (sweep_dir / "0" / name).unlink()
    proc = _hold(sweep_dir / "0" / LOCK, 60)
    try:
        out = runner.invoke(app, ["sweep", "--aggregate", str(sweep_dir)])
        rows = _summary(sweep_dir)
        assert [r["status"] for r in rows] == ["running", "running", "ok"]
        assert (
            rows[0]["reason"]
            == f"shard 0 still running in another process (pid {proc.pid} on a test host)"
        )
        assert out.exit_code == 1
        assert (
            f"1 of 3 points succeeded; 2 points still running elsewhere (pid {proc.pid} on a "
            "test host): "
        ) in out.output
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    out = runner.invoke(app, ["sweep", "--resume", str(sweep_dir)])
    assert out.exit_code == 0 and "3 of 3 points succeeded" in out.output, out.output


def test_after_a_launcher_fails_the_sweep_waits_for_its_jobs_still_running(results, monkeypatch):
    """A launcher that fails while a job runs on in another process (a killed task's
    sibling): the sweep waits for that job and counts what it wrote."""
    out = runner.invoke(app, ["sweep", "friction=0.2,0.4", *FAST])
    assert out.exit_code == 0, out.output
    sweep_dir = the_sweep_dir(results)
    metrics = sweep_dir / "1" / "metrics.csv"
    written = metrics.read_bytes()
    metrics.unlink()
    proc = _hold(sweep_dir / "1" / LOCK, 600)
    looked = multirun.held_jobs

    def finishes_when_seen(dirs):  # the job ends (its metrics written) once the wait saw it
        found = looked(dirs)
        if found:
            metrics.write_bytes(written)
            proc.send_signal(signal.SIGKILL)
            proc.wait()
        return found

    def failing_launcher(*_):
        print("ackermann: Hydra could not run the job: a launcher's error", file=sys.stderr)
        return 1

    monkeypatch.setattr(multirun, "held_jobs", finishes_when_seen)
    monkeypatch.setattr(multirun, "WAIT_POLL", 0.05)
    monkeypatch.setattr(multirun, "run_hydra", failing_launcher)
    out = runner.invoke(app, ["sweep", "--resume", str(sweep_dir)])
    assert proc.poll() is not None  # it was seen, waited for
    assert "sweep: 1 job still running in another process" in out.output
    assert out.exit_code == 0 and "2 of 2 jobs succeeded" in out.output, out.output


def test_a_job_that_never_started_is_in_the_summary_and_resume_runs_it(results):
    """A launcher that stopped before a job began leaves no directory for it: the summary
    (rebuilt by --aggregate too) has its row all the same, from the sweep's record."""
    out = runner.invoke(app, ["sweep", "friction=0.2,0.4,0.6", *FAST])
    assert out.exit_code == 0, out.output
    sweep_dir = the_sweep_dir(results)
    shutil.rmtree(sweep_dir / "2")
    out = runner.invoke(app, ["sweep", "--aggregate", str(sweep_dir)])
    rows = _summary(sweep_dir)
    assert [(r["job"], r["friction"], r["status"]) for r in rows] == [
        ("0", "0.2", "ok"),
        ("1", "0.4", "ok"),
        ("2", "0.6", "failed"),
    ]
    assert rows[2]["reason"] == "never started (the launcher stopped before it)"
    assert out.exit_code == 1
    assert "2 of 3 jobs succeeded; failed: job 2 friction=0.6: never started" in out.output
    out = runner.invoke(app, ["sweep", "--resume", str(sweep_dir)])
    assert out.exit_code == 0 and "3 of 3 jobs succeeded" in out.output, out.output


@pytest.mark.slow
@pytest.mark.parametrize(
    "launcher",
    [
        ["hydra/launcher=joblib", "hydra.launcher.n_jobs=2"],
        ["hydra/launcher=submitit_local", "hydra.launcher.timeout_min=5"],
    ],
    ids=["joblib", "submitit_local"],
)
def test_a_worker_killed_mid_sweep_then_resume_computes_each_point_once(tmp_path, launcher):
    """kill -9 of the process running job 0: the sweep counts all its jobs and names
    ``--resume``, no job is left running, and the resumed sweep's summary is an uninterrupted
    sweep's."""
    points = ["friction=0.2,0.4", "scenario=turn_test", "sim.duration=600"]
    points += ["output.figures=false"]
    env = dict(os.environ, ACKERMANN_RESULTS=str(tmp_path / "results"))
    sweep_dir = tmp_path / "sweep"
    cmd = [sys.executable, "-m", "ackermann.cli.app", "sweep", *points, *launcher]
    proc = subprocess.Popen(
        [*cmd, f"hydra.sweep.dir={sweep_dir}"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    lock, deadline = sweep_dir / "0" / LOCK, time.monotonic() + 240
    while not (who := (holder(lock.parent) if lock.is_file() else None) or "").startswith("pid"):
        assert time.monotonic() < deadline and proc.poll() is None, "job 0 never ran"
        time.sleep(0.05)
    os.kill(int(who.split()[1]), signal.SIGKILL)  # the job's own process (a worker)
    out, err = proc.communicate(timeout=240)
    assert proc.returncode == 1, err[-2000:]
    assert "of 2 jobs succeeded" in err  # every job counted, started or not
    assert f"`ackermann sweep --resume {sweep_dir}` runs what did not finish again" in err
    assert not any(holder(d) for d in sweep_dir.iterdir() if d.is_dir())  # none left running
    done = {
        d.name: (d / "metrics.csv").stat().st_mtime_ns
        for d in sweep_dir.iterdir()
        if (d / "metrics.csv").is_file()
    }
    assert "0" not in done
    resumed = subprocess.run(
        [sys.executable, "-m", "ackermann.cli.app", "sweep", "--resume", str(sweep_dir)],
        capture_output=True,
        text=True,
        env=env,
        timeout=240,
    )
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert "2 of 2 jobs succeeded" in resumed.stdout
    # the jobs' progress reaches this terminal: joblib's workers print here, submitit's jobs
    # to their logs (the sweep's own process prints the count for them)
    assert "sweep: 2 of 2 jobs done" in resumed.stdout, resumed.stdout
    # the jobs finished before are not run again
    assert {n: (sweep_dir / n / "metrics.csv").stat().st_mtime_ns for n in done} == done
    plain = runner.invoke(app, ["sweep", *points, f"hydra.sweep.dir={tmp_path / 'plain'}"], env=env)
    assert plain.exit_code == 0, plain.output
    drop = ("dir", "job_seconds")
    ours = [{k: v for k, v in r.items() if k not in drop} for r in _summary(sweep_dir)]
    theirs = [{k: v for k, v in r.items() if k not in drop} for r in _summary(tmp_path / "plain")]
    assert ours == theirs
