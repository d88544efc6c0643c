"""``ackermann animate``: what it refuses before drawing anything (an output that would
destroy a file, a frame count too large), on one line with exit code 2."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from ackermann.cli.app import app

runner = CliRunner()


@pytest.fixture
def run_dir(tmp_path):
    """A finished turn test of 2 s as `ackermann simulate` leaves it (the columns animate
    reads, and the composed config's robot and scenario)."""
    run = tmp_path / "run"
    (run / ".hydra").mkdir(parents=True)
    (run / ".hydra" / "config.yaml").write_text("robot: {}\nscenario: {kind: turn_test}\n")
    rows = ["t,direction,x,y,psi,delta"]
    for name, sign in (("left", 1), ("right", -1)):
        rows += [
            f"{k * 0.1:.1f},{name},{k * 0.05:.2f},{sign * k * 0.001:.3f},"
            f"{sign * k * 0.01:.2f},{sign * 0.2}"
            for k in range(21)
        ]
    (run / "timeseries.csv").write_text("\n".join(rows) + "\n")
    (run / "metrics.csv").write_text("radius_left,radius_right\n1.0,1.1\n")
    return run


def _refused(args, message):
    out = runner.invoke(app, ["animate", *args])
    assert out.exit_code == 2, out.output
    assert len(out.output.strip().splitlines()) == 1 and message in out.output, out.output


def test_an_output_that_is_not_a_new_or_earlier_gif_is_refused(run_dir, tmp_path):
    """The run's own files, any existing file that is not a GIF (whatever its name), a
    directory, a name that does not end in .gif: refused, and left as they were."""
    files = {p: p.read_bytes() for p in run_dir.rglob("*") if p.is_file()}
    (tmp_path / "notes.gif").write_text("my notes, not a GIF\n")
    (tmp_path / "folder.gif").mkdir()
    for target, message in (
        (run_dir / "timeseries.csv", "must be a .gif file (got suffix '.csv')"),
        (run_dir / ".hydra" / "config.yaml", "must be a .gif file (got suffix '.yaml')"),
        (run_dir / "metrics.csv", "must be a .gif file"),
        (tmp_path / "new.png", "must be a .gif file (got suffix '.png')"),
        (tmp_path / "no_suffix", "must be a .gif file (got suffix 'none')"),
        (tmp_path / "notes.gif", "exists and is not a GIF; refusing to overwrite it"),
        (tmp_path / "folder.gif", "is a directory"),
    ):
        _refused([str(run_dir), "--output", str(target)], f"--output {target}: {message}")
    link = run_dir / "data.gif"  # a GIF name that is the run's data
    link.symlink_to(run_dir / "timeseries.csv")
    _refused([str(run_dir), "--output", str(link)], "exists and is not a GIF")
    assert {p: p.read_bytes() for p in files} == files
    assert (tmp_path / "notes.gif").read_text() == "my notes, not a GIF\n"


def test_an_earlier_animation_is_replaced(run_dir, tmp_path):
    from PIL import Image

    for _ in range(2):  # the second replaces the first
        out = runner.invoke(app, ["animate", str(run_dir), "--fps", "5"])
        assert out.exit_code == 0, out.output
    assert Image.open(run_dir / "animation.gif").n_frames == 11
    out = runner.invoke(
        app, ["animate", str(run_dir), "--fps", "5", "--output", str(run_dir / "animation.gif")]
    )
    assert out.exit_code == 0, out.output


@pytest.mark.parametrize(
    "speed, fps, frames",
    [("1e-9", "10", "2e+10"), ("5e-324", "10", "inf"), ("0.001", "50", "1e+05")],
)
def test_too_many_frames_are_refused_before_any_is_made(run_dir, speed, fps, frames):
    """The count comes from the settings before anything of its size is allocated (1e-9 was a
    MemoryError); the line names --speed and --fps and the range of --speed that fits."""
    _refused(
        [str(run_dir), "--speed", speed, "--fps", fps],
        f"makes {frames} frames of this 2 s run (at most 3000): --speed must be in [",
    )
    assert not (run_dir / "animation.gif").exists()


def test_a_timeseries_too_large_for_this_machine_is_refused_before_it_is_read(run_dir, monkeypatch):
    from ackermann.cli import animate

    monkeypatch.setattr(animate, "physical_memory", lambda: 1e4)  # ~ 400 B may be read
    _refused(
        [str(run_dir)],
        f"{run_dir / 'timeseries.csv'}: 1.33e-06 GB is too large to animate "
        "here (at most 4.17e-07 GB on this machine's 0 GB)",
    )


@pytest.mark.parametrize(
    "config, message",
    [
        ("robot: {mas: 2.0}\n", "config.yaml: robot.mas: unknown key 'mas'; keys in robot:"),
        ("robot: {mass: -1}\n", "config.yaml: robot.mass must be in (0, 1000] (got -1)"),
        (
            "robot: {}\nscenario: {kind: closed_loop}\nobstacles: {start: [0, 0], goal: [2, 0],"
            " typo: 1}\n",
            "config.yaml: obstacles.typo: unknown key 'typo'",
        ),
    ],
)
def test_a_run_config_is_built_as_the_run_built_it(run_dir, config, message):
    """The run's saved config goes through the same assembly as the run: a key no run has,
    or a value out of range, is refused on one line (not dropped or read silently)."""
    (run_dir / ".hydra" / "config.yaml").write_text(
        config + "scenario: {kind: turn_test}\n" if "scenario" not in config else config
    )
    _refused([str(run_dir)], message)
