"""Long work that talks: a batch shard's progress lines and slices, the sweep's own progress
line for launchers whose jobs print elsewhere, and the compile note naming the kernel
families that are cold."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
from pathlib import Path

import pytest
from typer.testing import CliRunner

from ackermann.cli import shard
from ackermann.cli.app import app
from ackermann.cli.jobs import cold_kernels

runner = CliRunner()


class FakeClock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def test_a_shard_talks_at_most_every_few_seconds_and_when_done():
    clock, lines = FakeClock(), []
    tick = shard.Ticker("shard 3", 100, every=5.0, out=lines.append, clock=clock)
    for t, done in ((1.0, 10), (4.9, 20), (6.0, 30), (7.0, 40), (12.0, 60)):
        clock.now = t
        tick(done)
    assert lines == [
        "shard 3: 30 of 100 robots done (0:06 elapsed, about 0:14 left)",
        "shard 3: 60 of 100 robots done (0:12 elapsed, about 0:08 left)",
    ]
    clock.now = 13.0
    tick(100)  # the last line of a shard that talked, whenever it comes
    assert lines[-1] == "shard 3: 100 of 100 robots done (0:13 elapsed)"
    quiet, said = (
        shard.Ticker("shard 0", 8, every=5.0, out=lines.append, clock=FakeClock()),
        len(lines),
    )
    quiet(8)  # a shard done within the first interval says nothing
    assert len(lines) == said


def test_progress_is_recorded_for_the_sweeps_own_process(tmp_path):
    record = tmp_path / shard.PROGRESS_FILE
    tick = shard.Ticker("shard 0", 50, every=1e9, out=lambda line: None, record=record)
    assert record.read_text().split() == ["0", "50"]
    tick(20)
    assert record.read_text().split() == ["20", "50"]


@pytest.mark.parametrize("per_item, second", [(0.5, 16), (0.01, 200), (1e-6, 4096)])
def test_slices_are_sized_to_a_few_seconds(per_item, second):
    """After the first slice, each is sized from the time per robot to about SLICE_SECONDS,
    within SLICE_RANGE; every item is run exactly once, in order."""
    clock, sizes, ran = FakeClock(), [], []

    def run(i, j):
        sizes.append(j - i)
        ran.extend(range(i, j))
        clock.now += per_item * (j - i)
        return (i, j)

    tick = shard.Ticker("shard 0", 10_000, every=1e9, out=lambda line: None, clock=clock)
    parts = shard.in_slices(run, 10_000, 32, tick, seconds=2.0)
    assert sizes[0] == 32 and sizes[1] == second
    assert ran == list(range(10_000)) and parts[0] == (0, 32)


def test_a_batch_sweep_prints_its_progress(results, monkeypatch):
    monkeypatch.setenv("ACKERMANN_PROGRESS_EVERY", "0")
    out = runner.invoke(
        app, ["sweep", "--batch", "scenario=turn_test", "sim.duration=6", "friction=0.3,0.5,0.7"]
    )
    assert out.exit_code == 0, out.output
    assert "shard 0: 3 of 3 robots done (" in out.output


def test_the_compile_note_names_the_cold_families(tmp_path):
    """An empty cache: every family is cold (the note names them); this machine's cache after
    a run of the closed loop: that family is warm."""
    code = (
        "from ackermann.cli.jobs import cold_kernels; "
        "print(cold_kernels(('closed loop', 'population')))"
    )
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "empty")}
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300
    )
    assert out.stdout.strip() == "['closed loop', 'population']", out.stderr
    from ackermann.cli.runner import compose
    from ackermann.conf.assembly import build_simulation

    build_simulation(compose("simulate", ["obstacles=none", "sim.duration=2"])).experiment.run()
    assert cold_kernels(("closed loop",)) == []


@pytest.mark.slow
def test_no_compile_note_where_kernels_load_from_numbas_fallback(tmp_path):
    """NUMBA_CACHE_DIR that cannot be written (here: under a file): numba caches elsewhere (the
    sources' __pycache__); once the plant's kernels are there, no note claims a compile."""
    blocker = tmp_path / "file"
    blocker.write_text("")
    env = {**os.environ, "NUMBA_CACHE_DIR": str(blocker / "cache")}
    warm = (
        "from ackermann.core.params import AsymmetryParams, GroundParams, RobotParams\n"
        "from ackermann.core.plant import Plant\nimport numpy as np\n"
        "p = Plant.create(RobotParams(), AsymmetryParams(), GroundParams(0.8))\n"
        "p.rollout(np.zeros((1, p.n_states)), np.zeros((3, 1, 2)))\n"
        "from ackermann.cli.jobs import cold_kernels; print(cold_kernels(('plant',)))"
    )
    for _ in range(2):
        out = subprocess.run(
            [sys.executable, "-c", warm], capture_output=True, text=True, env=env, timeout=600
        )
        assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "[]"


@pytest.mark.parametrize(
    "settings, here",
    [
        ([], True),
        (["hydra/launcher=joblib", "hydra.launcher.n_jobs=2"], True),
        (["hydra/launcher=submitit_local"], False),
        (["hydra/launcher=submitit_slurm", "hydra/launcher=basic"], True),  # the last one counts
        (["hydra/launcher=ray"], False),
    ],
)
def test_which_launchers_print_to_this_terminal(settings, here):
    from ackermann.cli.jobs import prints_here

    assert prints_here(settings) is here


def test_the_sweeps_own_process_prints_progress_for_jobs_elsewhere(capsys, monkeypatch):
    """With a launcher whose jobs print to their own logs, a thread of the sweep's process
    prints the count as it changes, and where it ended; with the basic launcher, nothing."""
    from ackermann.cli.jobs import watching

    monkeypatch.setenv("ACKERMANN_PROGRESS_EVERY", "0")
    counts = iter([1, 1, 2, 3])
    seen = ""
    with watching(["hydra/launcher=submitit_local"], "sweep", 4, "jobs", lambda: next(counts, 4)):
        for _ in range(400):  # until the thread has looked a few times (a hang guard only)
            seen += capsys.readouterr().out
            if "4 of 4" in seen:
                break
            threading.Event().wait(0.05)
    seen += capsys.readouterr().out
    lines = [line.split(" (")[0] for line in seen.splitlines()]
    assert lines == [f"sweep: {k} of 4 jobs done" for k in (1, 2, 3, 4)]
    with watching([], "sweep", 4, "jobs", lambda: 4):
        pass
    assert capsys.readouterr().out == ""


def test_a_sweep_says_how_many_finished_runs_did_not_complete_the_course():
    """A report of all points succeeded said nothing of runs cut short by sim.duration: it
    names the finished closed loops whose outcome is not completed (failed ones apart)."""
    from ackermann.cli.multirun import outcomes_said

    rows = [
        {"status": "ok", "outcome": "completed"},
        {"status": "ok", "outcome": "timed_out"},
        {"status": "ok", "outcome": "timed_out"},
        {"status": "ok", "outcome": "collided"},
        {"status": "failed", "outcome": "diverged"},
        {"status": "ok"},
    ]
    assert outcomes_said(rows) == (
        "; of them 1 collided, 2 timed out (not home within sim.duration)"
    )
    assert outcomes_said(rows[:1]) == outcomes_said([{"status": "ok", "turn_radius_left": 1}]) == ""


def test_a_short_batch_sweep_reports_its_timed_out_runs(results):
    out = runner.invoke(app, ["sweep", "--batch", "seed=0,1", "sim.duration=8"])
    assert out.exit_code == 0, out.output
    assert "2 of 2 points succeeded; of them 2 timed out" in out.output


def test_the_core_kernels_cache_in_their_own_folder_and_no_other_packages(tmp_path):
    """Importing ackermann leaves numba's cache settings as they were: its kernels cache in
    the folder of these sources (under XDG_CACHE_HOME/ackermann), a kernel of another package
    where numba would put it anyway (its source's __pycache__)."""
    (tmp_path / "other.py").write_text(
        "from numba import njit\n\n@njit(cache=True)\ndef twice(x):\n    return 2 * x\n"
    )
    code = (
        "import sys; sys.path.insert(0, sys.argv[1])\n"
        "from numba.core import config; before = config.CACHE_DIR\n"
        "import ackermann.core as core\n"
        "from ackermann.core.dynamics import flush\n"
        "import other\n"
        "flush(1.0); other.twice(2.0)\n"
        "print(config.CACHE_DIR == before, core.cache_dir())\n"
    )
    env = {**os.environ, "XDG_CACHE_HOME": str(tmp_path / "cache")}
    env.pop("NUMBA_CACHE_DIR", None)
    env.pop("NUMBA_CACHE_LOCATOR_CLASSES", None)
    out = subprocess.run(
        [sys.executable, "-c", code, str(tmp_path)],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr
    unchanged, folder = out.stdout.split()
    assert unchanged == "True"
    assert Path(folder).parent == tmp_path / "cache" / "ackermann"
    assert any(p.name.startswith("dynamics.flush") for p in Path(folder).rglob("*.nbi"))
    assert not list(Path(folder).rglob("other.*"))  # not ours: numba's own place for it
    assert list((tmp_path / "__pycache__").glob("other.twice*.nbi"))
