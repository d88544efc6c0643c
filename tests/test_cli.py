"""The command line as a user meets it: help, a real Hydra run into a temporary results
root, one-line errors with exit code 2 and nothing left behind, lazy imports."""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from ackermann.cli.app import app

runner = CliRunner()
ACKERMANN = [sys.executable, "-m", "ackermann.cli.app"]


@pytest.fixture
def results(tmp_path, monkeypatch):
    root = tmp_path / "results"
    monkeypatch.setenv("ACKERMANN_RESULTS", str(root))
    return root


def _run(*args, env_root=None):
    env = dict(os.environ)
    if env_root is not None:
        env["ACKERMANN_RESULTS"] = str(env_root)
    return subprocess.run([*ACKERMANN, *args], capture_output=True, text=True, env=env, timeout=120)


def _only_run_dir(root: Path) -> Path:
    runs = list((root / "simulate").iterdir())
    assert len(runs) == 1
    return runs[0]


def test_help_lists_commands_and_examples():
    out = runner.invoke(app, ["--help"])
    assert out.exit_code == 0
    for cmd in ("simulate", "train-residual", "sweep"):
        assert cmd in out.output
    sim = runner.invoke(app, ["simulate", "--help"])
    assert sim.exit_code == 0
    assert "ackermann simulate obstacles=dense asymmetry=asymmetric" in sim.output
    assert "OVERRIDES" in sim.output


@pytest.mark.parametrize("command", [[], ["simulate"], ["train-residual"], ["sweep"]])
def test_dash_h_is_help_wherever_help_is(command):
    long, short = runner.invoke(app, [*command, "--help"]), runner.invoke(app, [*command, "-h"])
    assert short.exit_code == 0 and short.output == long.output


def test_version():
    from importlib.metadata import version

    out = runner.invoke(app, ["--version"])
    assert out.exit_code == 0 and out.output.strip() == f"ackermann {version('ackermann-runner')}"


def test_shell_completion_completes_commands_and_options():
    exe = str(Path(sys.executable).parent / "ackermann")
    for words, cword, want in (
        ("ackermann sw", "1", {"sweep"}),
        ("ackermann sweep --sa", "2", {"--samples", "--sample-seed"}),
    ):
        env = {
            **os.environ,
            "_ACKERMANN_COMPLETE": "complete_bash",
            "COMP_WORDS": words,
            "COMP_CWORD": cword,
        }
        out = subprocess.run([exe], capture_output=True, text=True, env=env, timeout=60)
        assert set(out.stdout.split()) == want, out.stdout + out.stderr
    # the script --install-completion writes (asked through the protocol, since
    # --show-completion detects the shell from the process tree, which a test cannot fix)
    env = {**os.environ, "_ACKERMANN_COMPLETE": "source_bash"}
    script = subprocess.run([exe], capture_output=True, text=True, env=env, timeout=60)
    assert "_ACKERMANN_COMPLETE" in script.stdout and "complete_bash" in script.stdout
    # Hydra's own completion needs an app script of its own: pointed to Typer's
    hydra_sc = runner.invoke(app, ["simulate", "-sc", "install=bash"])
    assert hydra_sc.exit_code == 2
    assert "ackermann --install-completion" in hydra_sc.output


def test_help_imports_no_heavy_library():
    code = (
        "import sys; import ackermann.cli.app as a; "
        "heavy = [m for m in ('numpy', 'numba', 'torch', 'matplotlib', 'pandas', 'scipy', "
        "'hydra', 'omegaconf') if m in sys.modules]; print(heavy)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr


def test_turn_test_writes_a_complete_run(results):
    out = runner.invoke(app, ["simulate", "scenario=turn_test"])
    assert out.exit_code == 0, out.output
    run_dir = _only_run_dir(results)
    assert f"run directory: {run_dir}" in out.output
    for name in (
        "timeseries.csv",
        "metrics.csv",
        "turn_test.png",
        "turn_test.svg",
        "run.json",
        ".hydra/config.yaml",
        ".hydra/overrides.yaml",
    ):
        assert (run_dir / name).is_file(), name
    assert not (run_dir / "FAILED").exists()
    ts = pd.read_csv(run_dir / "timeseries.csv")
    assert list(ts.columns) == [
        "t",
        "direction",
        "x",
        "y",
        "psi",
        "v_x",
        "delta",
        "omega_delta",
        "u1",
        "u2",
    ]
    assert set(ts.direction) == {"left", "right"}
    assert len(ts) == 2 * 2001  # 20 s at T = 0.01 s, both directions
    m = pd.read_csv(run_dir / "metrics.csv")
    assert list(m.columns[:3]) == ["turn_radius_left", "turn_radius_right", "turn_radius_asymmetry"]
    row = m.iloc[0]
    assert row.turn_radius_asymmetry <= 1e-9
    assert (row.plant, row.asymmetry, row.friction, row.seed) == ("kinematic", "symmetric", 0.8, 0)
    assert row.surface == "very rough"


def test_asymmetric_dynamic_run_and_explicit_run_dir(tmp_path):
    target = tmp_path / "my_run"
    out = runner.invoke(
        app,
        [
            "simulate",
            "scenario=turn_test",
            "asymmetry=asymmetric",
            "plant=dynamic",
            "friction=0.2",
            f"hydra.run.dir={target}",
        ],
    )
    assert out.exit_code == 0, out.output
    m = pd.read_csv(target / "metrics.csv").iloc[0]
    assert m.turn_radius_asymmetry > 0.1
    assert (m.plant, m.asymmetry, m.surface) == ("dynamic", "asymmetric", "smooth")


def test_same_config_gives_the_same_numbers(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    for d in (a, b):
        out = runner.invoke(
            app,
            [
                "simulate",
                "asymmetry=asymmetric",
                "plant=dynamic",
                "obstacles=dense",
                f"hydra.run.dir={d}",
            ],
        )
        assert out.exit_code == 0
    assert (a / "timeseries.csv").read_bytes() == (b / "timeseries.csv").read_bytes()
    ma, mb = (pd.read_csv(d / "metrics.csv").drop(columns="sim_time") for d in (a, b))
    pd.testing.assert_frame_equal(ma, mb)  # everything but the wall-clock time


@pytest.mark.parametrize(
    "override",
    [
        "robot.mass=-1",
        "robot.mass=abc",
        "robot.mas=1",
        "+robot.mas=1",
        "friction=7",
        "friction=abc",
        "sim.dt=0",
        "plant=warp",
    ],
)
def test_bad_input_exits_2_with_one_line_and_no_run_dir(tmp_path, override):
    root = tmp_path / "results"
    out = _run("simulate", override, env_root=root)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("ackermann simulate: "), out.stderr
    assert "Traceback" not in out.stderr + out.stdout
    key = override.lstrip("+").split("=")[0]
    assert key in lines[0]
    assert not root.exists()


@pytest.mark.parametrize("flag", ["-cd", "--config-name", "-m"])
def test_flags_that_would_bypass_the_check_are_refused(tmp_path, flag):
    out = _run("simulate", flag, "x", env_root=tmp_path / "results")
    assert out.returncode == 2
    assert f"{flag} is not supported here" in out.stderr
    assert not (tmp_path / "results").exists()


def test_closed_loop_is_the_default_and_completes_the_course(results):
    out = runner.invoke(app, ["simulate"])
    assert out.exit_code == 0, out.output
    run_dir = _only_run_dir(results)
    for name in (
        "timeseries.csv",
        "metrics.csv",
        "closed_loop.png",
        "closed_loop.svg",
        "fig_a_trajectory.png",
        "fig_b_error.png",
        "fig_c_reference.png",
        "fig_d_positions.png",
        "run.json",
    ):
        assert (run_dir / name).is_file(), name
    ts = pd.read_csv(run_dir / "timeseries.csv")
    foundation = ["t", "direction", "x", "y", "psi", "v_x", "delta", "omega_delta", "u1", "u2"]
    extra = ["x_ref", "y_ref", "dx_ref", "dy_ref", "ddx_ref", "ddy_ref", "error", "a_lat"]
    assert list(ts.columns[:18]) == foundation + extra
    assert [c for c in ts.columns if c.startswith("bumper_")] == [
        f"bumper_{i:02d}" for i in range(16)
    ]
    assert set(ts.direction) == {"outbound", "return", "home"}
    assert len(ts) == 10001  # 100 s at T = 0.01 s
    m = pd.read_csv(run_dir / "metrics.csv").iloc[0]
    for key in (
        "rms_error",
        "rms_error_steady",
        "max_error",
        "mean_error",
        "final_error",
        "collisions",
        "min_clearance",
        "goal_reached",
        "returned_home",
        "sim_time",
        "map",
        "plant",
        "asymmetry",
        "friction",
        "seed",
    ):
        assert key in m.index, key
    assert m["map"] == "shapes" and m.collisions == 0 and m.goal_reached and m.returned_home
    assert 0 < m.rms_error_steady < m.max_error < 0.2
    assert m.outcome == "completed" and np.isnan(m.first_collision_time)
    # columns added since are appended: the earlier ones keep their places
    assert list(m.index[-3:]) == ["config_hash", "first_collision_time", "outcome"]
    assert list(m.index[:13]) == [
        "rms_error",
        "rms_error_steady",
        "max_error",
        "mean_error",
        "final_error",
        "collisions",
        "min_clearance",
        "goal_reached",
        "returned_home",
        "sim_time",
        "steer_saturation",
        "a_lat_rms",
        "a_lat_oscillation",
    ]
    assert "completed: goal reached, returned home, 0 collisions" in out.output


def test_a_collision_ends_the_run_and_says_when(results):
    misaligned = ["controller=paper_fl", "asymmetry.steer_misalignment_deg=10"]  # it collides
    out = runner.invoke(app, ["simulate", "obstacles=dense", "sim.duration=20", *misaligned])
    assert out.exit_code == 0, out.output
    assert "collided: goal NOT reached" in out.output and "where the run ended" in out.output
    run_dir = _only_run_dir(results)
    m = pd.read_csv(run_dir / "metrics.csv").iloc[0]
    ts = pd.read_csv(run_dir / "timeseries.csv")
    assert m.outcome == "collided" and m.collisions == 1
    assert ts.t.iloc[-1] == pytest.approx(m.first_collision_time) and ts.clearance.iloc[-1] < 0


def test_a_diverged_run_is_marked_failed_with_its_time(results, monkeypatch):
    from ackermann.core import experiment

    real = experiment.ClosedLoopExperiment.initial_state
    monkeypatch.setattr(
        experiment.ClosedLoopExperiment, "initial_state", lambda self: real(self) * np.nan
    )
    out = runner.invoke(app, ["simulate", "sim.duration=2"])
    assert out.exit_code == 1
    assert "run failed: Diverged: the run diverged at t = 0.00 s" in out.output
    assert "Traceback" not in out.output
    run_dir = _only_run_dir(results)
    assert "diverged at t = 0.00 s" in (run_dir / "FAILED").read_text()
    assert not (run_dir / "metrics.csv").exists()


@pytest.mark.parametrize(
    "override, message",
    [
        (
            "obstacles.goal=[2.2,-0.3]",
            "obstacles: map shapes: goal (2.2, -0.3) is inside obstacle O1",
        ),
        ("obstacles.goal=[0.5,0.0]", "obstacles: map shapes: start (0.0, 0.0) and goal (0.5, 0.0)"),
        ("obstacles.obstacles.0.radius=0", "obstacles: obstacle O1: radius must be > 0"),
        ("scenario.steady_start=-1", "scenario.steady_start must be in [0, inf)"),
        ("controller.kp=0", "controller.kp must be in (0, inf)"),
        ("obstacles.obstacles=[foo]", "obstacles: map shapes: obstacle 1 must be a mapping"),
        ("obstacles.bounds=[0,0,1]", "obstacles: map shapes: bounds must be"),
        ("obstacles.goal=[2.2,0.85]", "obstacles: map shapes: goal (2.2, 0.85) is too close to"),
        ("scenario.stop_at_collision=3", "scenario.stop_at_collision must be true or false"),
        ("planner.max_jerk=0", "planner.max_jerk must be in (0, inf)"),
        ("controller.friction_share=1.5", "controller.friction_share must be in (0, 1]"),
    ],
)
def test_bad_maps_and_settings_fail_before_simulating(tmp_path, override, message):
    out = _run("simulate", override, env_root=tmp_path / "results")
    assert out.returncode == 2, out.stderr
    assert out.stderr.strip().startswith(f"ackermann simulate: {message}"), out.stderr
    assert not (tmp_path / "results").exists()


def test_a_user_map_in_its_own_folder(tmp_path):
    maps = tmp_path / "my_conf" / "obstacles"
    maps.mkdir(parents=True)
    (maps / "corridor.yaml").write_text(
        "start: [0.0, 0.0]\ngoal: [6.0, 0.0]\nbounds: [-1.0, -2.6, 8.6, 2.6]\n"
        "obstacles:\n  - {name: Box, type: rectangle, center: [3.0, 0.6], size: [0.6, 2.2]}\n"
    )
    out = runner.invoke(
        app,
        [
            "simulate",
            "obstacles=corridor",
            f"hydra.searchpath=[file://{tmp_path / 'my_conf'}]",
            f"hydra.run.dir={tmp_path / 'run'}",
        ],
    )
    assert out.exit_code == 0, out.output
    m = pd.read_csv(tmp_path / "run" / "metrics.csv").iloc[0]
    assert m["map"] == "corridor" and m.collisions == 0 and m.returned_home


def test_print_config_runs_nothing(results):
    out = runner.invoke(app, ["simulate", "--cfg", "job", "robot.mass=2.5"])
    assert out.exit_code == 0
    assert "mass: 2.5" in out.output
    assert not results.exists()


def test_console_script_runs(tmp_path):
    out = _run(
        "simulate", "scenario=turn_test", "sim.duration=8", f"hydra.run.dir={tmp_path / 'r'}"
    )
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "r" / "metrics.csv").is_file()


def test_the_console_script_runs_exit_handlers_and_keeps_the_exit_code(tmp_path):
    """main() ends the process without the interpreter's teardown, after the exit handlers:
    one registered during the command still runs, and the command's exit status is kept."""
    mark = tmp_path / "handler_ran"
    code = (
        "import atexit, sys\n"
        "import ackermann.conf.assembly as build\n"
        "real = build.build_simulation\n"
        "def build_hook(*a, **k):  # registers a handler while the command runs\n"
        f"    atexit.register(lambda: open({str(mark)!r}, 'w').write('ran'))\n"
        "    return real(*a, **k)\n"
        "build.build_simulation = build_hook\n"
        "sys.argv = ['ackermann', *sys.argv[1:]]\n"
        "from ackermann.cli.app import main\n"
        "main()\n"
    )
    env = dict(os.environ, ACKERMANN_RESULTS=str(tmp_path / "results"))
    bad = subprocess.run(
        [sys.executable, "-c", code, "simulate", "friction=7"],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert bad.returncode == 2
    assert bad.stderr.strip() == "ackermann simulate: friction must be in (0, 1.5] (got 7)"
    assert mark.read_text() == "ran"
    ok = subprocess.run(
        [sys.executable, "-c", code, "--help"], capture_output=True, text=True, env=env, timeout=120
    )
    assert ok.returncode == 0 and "Commands:" in ok.stdout


def test_a_run_directory_that_holds_a_run_is_refused(tmp_path):
    target = tmp_path / "run"
    args = ["simulate", "scenario=turn_test", "sim.duration=6", f"hydra.run.dir={target}"]
    assert runner.invoke(app, args).exit_code == 0
    before = (target / "metrics.csv").read_bytes()
    again = runner.invoke(app, [*args, "friction=0.3"])
    assert again.exit_code == 2
    assert again.output.strip() == (
        f"ackermann simulate: hydra.run.dir: {target} already holds "
        "a run (or one is running there); choose a new directory or "
        "remove that one"
    )
    assert (target / "metrics.csv").read_bytes() == before  # nothing of the first run lost
    assert not (target / "FAILED").exists()


def test_integral_action_above_the_loops_stability_bound_is_refused(results):
    """k_i >= kp kd makes s^3 + kd s^2 + kp s + ki unstable (Routh): the tuned k_i (3.5) with
    the paper's gains (kp kd = 1.44 x 2.4 = 3.456) is refused before anything runs."""
    out = runner.invoke(app, ["simulate", "controller=paper_fl", "compensation=integral"])
    assert out.exit_code == 2 and len(out.output.strip().splitlines()) == 1, out.output
    assert out.output.startswith(
        "ackermann simulate: compensation.integral_gain must be below "
        "controller.kp x controller.kd = 3.456 (got 3.5)"
    )
    assert not results.exists() or not any(results.rglob("metrics.csv"))
    ok = runner.invoke(
        app,
        [
            "simulate",
            "controller=paper_fl",
            "compensation=integral",
            "compensation.integral_gain=0.3",
            "sim.duration=2",
            "obstacles=none",
            "output.figures=false",
        ],
    )
    assert ok.exit_code == 0, ok.output


def test_empty_or_unusable_result_locations_are_refused(tmp_path, monkeypatch):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    cases = [
        (["hydra.run.dir="], "hydra.run.dir: empty; give a directory for the results"),
        ([f"hydra.run.dir={blocker}/run"], "hydra.run.dir: cannot create"),
    ]
    for overrides, message in cases:
        out = runner.invoke(app, ["simulate", "scenario=turn_test", *overrides])
        assert out.exit_code == 2 and out.output.startswith(f"ackermann simulate: {message}")
        assert len(out.output.strip().splitlines()) == 1
    monkeypatch.setenv("ACKERMANN_RESULTS", "")
    for command in (["simulate"], ["sweep", "friction=0.2,0.3"]):
        out = runner.invoke(app, command)
        assert out.exit_code == 2 and "ACKERMANN_RESULTS is set but empty" in out.output


def test_a_claim_is_exclusive_under_concurrency(tmp_path):
    """However many commands claim the same default directory at once, each gets its own."""
    from concurrent.futures import ThreadPoolExecutor

    from ackermann.cli.errors import UsageError
    from ackermann.cli.jobs import claim

    base = tmp_path / "2026-01-01_00-00-00"
    with ThreadPoolExecutor(8) as pool:
        got = list(pool.map(lambda _: claim(base, "k", unique=True), range(16)))
    assert len(set(got)) == 16 and base in got
    with pytest.raises(UsageError, match="k: .* already holds a run"):
        claim(base, "k", unique=False)


@pytest.mark.parametrize(
    "overrides, message",
    [
        (
            ["~robot"],
            "~robot: the robot group cannot be deleted (every run needs one); pick an "
            "option instead: robot=derived|paper_literal",
        ),
        (["hydra/launcher=ray"], "hydra/launcher=ray: not installed here (install Ray's launcher"),
        (
            ["hydra/launcher=ray_cluster"],
            "hydra/launcher=ray_cluster: not installed here (install Ray's launcher",
        ),
        (
            ["planner.max_speed=1e6"],
            "planner.max_speed must be <= the robot's top speed at "
            "robot.max_drive_voltage (1.427 m/s); got 1e+06",
        ),
        (["scenario=turn_test", "planner.clearance=-1"], "planner.clearance must be in (0, 10]"),
    ],
)
def test_settings_that_used_to_run_silently_are_refused(overrides, message, tmp_path, monkeypatch):
    monkeypatch.setenv("ACKERMANN_RESULTS", str(tmp_path))
    out = runner.invoke(app, ["simulate", *overrides])
    assert out.exit_code == 2, out.output
    assert out.output.startswith(f"ackermann simulate: {message}"), out.output
    assert len(out.output.strip().splitlines()) == 1
    assert not (tmp_path / "simulate").exists()


def test_an_empty_map_file_is_refused(tmp_path):
    maps = tmp_path / "maps" / "obstacles"
    maps.mkdir(parents=True)
    (maps / "mine.yaml").write_text("")
    out = runner.invoke(
        app, ["simulate", "obstacles=mine", f"hydra.searchpath=[file://{tmp_path / 'maps'}]"]
    )
    assert out.exit_code == 2
    assert "obstacles: map mine: no start (a map gives start: [x, y] and goal" in out.output


def test_notes_on_settings_that_act_otherwise(tmp_path):
    out = runner.invoke(
        app,
        [
            "simulate",
            "scenario=turn_test",
            "sim.duration=6",
            "robot=paper_literal",
            "sim.substeps=1",
            "friction=0.3",
            f"hydra.run.dir={tmp_path / 'r'}",
        ],
    )
    assert out.exit_code == 0, out.output
    assert "note: sim.substeps=1 is below the 10 RK4 sub-steps" in out.output
    assert "note: friction acts on plant=dynamic only" in out.output


def test_a_run_says_what_it_ran_and_how_it_went(tmp_path):
    base = ["simulate", "scenario=turn_test", "sim.duration=6"]
    rows = {}
    for name, extra in (("a", []), ("b", []), ("c", ["robot.mass=1.6"])):
        out = runner.invoke(app, [*base, *extra, f"hydra.run.dir={tmp_path / name}"])
        assert out.exit_code == 0, out.output
        assert out.output.splitlines()[-2].startswith("turn test: radius left ")
        rows[name] = pd.read_csv(tmp_path / name / "metrics.csv").iloc[0]
    assert rows["c"].overrides == "scenario=turn_test sim.duration=6 robot.mass=1.6"
    assert rows["a"].config_hash == rows["b"].config_hash != rows["c"].config_hash
    assert rows["a"].config_hash.startswith("cfg-") and len(rows["a"].config_hash) == 20
    closed = runner.invoke(
        app, ["simulate", "obstacles=none", "sim.duration=40", f"hydra.run.dir={tmp_path / 'cl'}"]
    )
    assert closed.exit_code == 0
    lines = closed.output.splitlines()  # a cold machine adds its compile notes
    outcome = [i for i, line in enumerate(lines) if line.startswith("closed loop on none: ")]
    assert len(outcome) == 1, closed.output
    assert lines[outcome[0]] == (
        "closed loop on none: completed: goal reached, returned home, 0 collisions"
    )
    assert lines[outcome[0] + 1].startswith("  rms_error_steady ")
    assert lines[-1].startswith("run directory: ")


def test_ways_around_the_run_directory_claim_are_closed(tmp_path):
    target = tmp_path / "given"
    args = ["simulate", "scenario=turn_test", "sim.duration=6", f"++hydra.run.dir={target}"]
    assert runner.invoke(app, args).exit_code == 0
    again = runner.invoke(app, args)  # the ++ form names the directory too: refused, not -1
    assert again.exit_code == 2 and "already holds a run" in again.output
    assert not (tmp_path / "given-1").exists()
    for bad, message in (
        (["hydra.mode=MULTIRUN"], "hydra.mode=MULTIRUN is not supported here"),
        (["--experimental-rerun", "x.pickle"], "--experimental-rerun is not supported here"),
        ([f"hydra.run.dir={tmp_path}/a\\\\b"], "a results path with a backslash"),
    ):
        out = runner.invoke(app, ["simulate", *bad])
        assert out.exit_code == 2 and message in out.output, out.output


def test_the_first_run_says_what_it_compiles(monkeypatch, capsys):
    """The note names the cold kernel families (tests/test_progress.py checks which are cold);
    none cold: nothing said."""
    from ackermann.cli import jobs

    monkeypatch.setattr(jobs, "cold_kernels", lambda families: ["closed loop"])
    jobs.say_if_first_run("simulate")
    assert capsys.readouterr().err.startswith(
        "ackermann simulate: note: compiling the closed loop kernels for this CPU"
    )
    monkeypatch.setattr(jobs, "cold_kernels", lambda families: [])
    jobs.say_if_first_run("simulate")
    assert capsys.readouterr().err == ""


BOMB = "\n".join([
    'a: &a ["x", "x", "x", "x", "x", "x", "x", "x", "x"]',
    *(f"{n}: &{n} [{', '.join([f'*{p}'] * 9)}]" for p, n in zip("abcdef", "bcdefg", strict=True)),
    "start: [0, 0]", "goal: [5, 0]", "obstacles: *g",
])  # fmt: skip  # 9^7 = 4.8e6 obstacles once expanded


@pytest.mark.parametrize(
    "name, text, message",
    [
        ("bomb", BOMB, "YAML anchors and aliases (& and *) are not accepted"),
        (
            "huge",
            "start: [0, 0]\ngoal: [5, 0]\nobstacles:\n"
            + "  - {type: circle, center: [3, 9], radius: 0.1}\n" * 25_000,
            "config files of a search path may hold at most 1 MB",
        ),
        (
            "broken",
            "start: [0, 0]\ngoal: [5, 0\n",
            "not valid YAML (while parsing a flow sequence)",
        ),
    ],
)
def test_hostile_map_files_are_refused_fast(name, text, message, tmp_path):
    maps = tmp_path / "maps" / "obstacles"
    maps.mkdir(parents=True)
    (maps / f"{name}.yaml").write_text(text)
    for command in (["simulate"], ["sweep", "friction=0.1,0.2"]):
        out = runner.invoke(
            app, [*command, f"obstacles={name}", f"hydra.searchpath=[file://{tmp_path / 'maps'}]"]
        )
        assert out.exit_code == 2, out.output
        # the message is the check's own, made before Hydra reads the file (that took minutes)
        assert message in out.output and len(out.output.strip().splitlines()) == 1


@pytest.mark.parametrize(
    "overrides, message",
    [
        (
            ["scenario=turn_test", "sim.dt=1e-6", "sim.duration=10"],
            "sim.duration / sim.dt = 1e+07 steps would need about",
        ),
        (
            ["robot.mass=1e-6", "plant=dynamic"],
            "robot: these parameters make the model too stiff to integrate",
        ),
    ],
)
def test_runs_that_would_never_end_are_refused_before_they_start(
    overrides, message, tmp_path, monkeypatch
):
    monkeypatch.setenv("ACKERMANN_RESULTS", str(tmp_path))
    out = runner.invoke(app, ["simulate", *overrides])
    assert out.exit_code == 2 and out.output.startswith(f"ackermann simulate: {message}")
    assert not (tmp_path / "simulate").exists()  # refused by the estimate: nothing was run


@pytest.mark.slow
@pytest.mark.parametrize(
    ("signame", "code", "reason"),
    [("SIGINT", 130, "interrupted (Ctrl-C)"), ("SIGTERM", 143, "terminated (SIGTERM)")],
)
def test_ctrl_c_stops_a_run_at_once_and_marks_it(tmp_path, signame, code, reason):
    """Ctrl-C, or a scheduler's SIGTERM at its time limit: the run stops (long before the
    hour it was asked to simulate, which would take many minutes), says so on one line, and
    leaves FAILED with the reason. No timing is asserted: the time-out only guards a hang."""
    import signal

    env = dict(os.environ, ACKERMANN_RESULTS=str(tmp_path))
    run_dir = tmp_path / "long"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "ackermann.cli.app",
            "simulate",
            "plant=dynamic",
            "robot=paper_literal",
            "sim.duration=3600",
            f"hydra.run.dir={run_dir}",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    deadline = time.time() + 60
    while not (run_dir / ".hydra").is_dir() and time.time() < deadline:  # the run has begun
        time.sleep(0.1)
    time.sleep(1.0)
    proc.send_signal(getattr(signal, signame))
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == code, err
    assert (
        err.strip().splitlines()[-1]
        == f"ackermann simulate: {reason.split(' (')[0]}; {run_dir} is marked FAILED"
    )
    assert (run_dir / "FAILED").read_text().strip() == reason
    assert not (run_dir / "metrics.csv").exists()


def test_the_run_log_holds_what_the_run_printed(tmp_path, monkeypatch):
    """<run dir>/simulate.log: the outcome, notes and directory the terminal showed, with times
    (and only once on the terminal: Hydra's job logging writes the file alone)."""
    monkeypatch.setenv("ACKERMANN_RESULTS", str(tmp_path))
    out = runner.invoke(
        app,
        [
            "simulate",
            "scenario=turn_test",
            "sim.duration=6",
            "friction=0.5",
            f"hydra.run.dir={tmp_path / 'run'}",
        ],
    )
    assert out.exit_code == 0, out.output
    log = (tmp_path / "run" / "simulate.log").read_text()
    assert "[INFO] turn test: radius left" in log
    assert f"[INFO] run directory: {tmp_path / 'run'}" in log
    assert "[WARNING] ackermann simulate: note: friction acts on plant=dynamic only" in log
    assert out.output.count("turn test: radius left") == 1
    assert "[INFO]" not in out.output


def test_animate_writes_a_gif_of_a_run(tmp_path, monkeypatch):
    from PIL import Image

    monkeypatch.setenv("ACKERMANN_RESULTS", str(tmp_path))
    for name, overrides in (
        ("loop", ["sim.duration=4"]),
        ("turns", ["scenario=turn_test", "sim.duration=6"]),
    ):
        run_dir = tmp_path / name
        out = runner.invoke(app, ["simulate", *overrides, f"hydra.run.dir={run_dir}"])
        assert out.exit_code == 0, out.output
        out = runner.invoke(app, ["animate", str(run_dir), "--fps", "5"])
        assert out.exit_code == 0, out.output
        gif = Image.open(run_dir / "animation.gif")
        seconds = 4 if name == "loop" else 6
        assert gif.n_frames == seconds * 5 + 1  # a frame every 0.2 s of simulated time
        assert gif.height >= 400  # 4 in at 100 dpi: its 8-pt labels are ~11 px high
        assert f"animation: {run_dir / 'animation.gif'} ({seconds * 5 + 1} frames" in out.output
    (tmp_path / "loop" / "FAILED").write_text("interrupted (Ctrl-C)\n")
    import shutil

    for name, keep in (
        ("left", lambda line: ",right," not in line),  # one turn only
        ("nan", lambda line: True),
    ):
        shutil.copytree(tmp_path / "turns", tmp_path / name)
        lines = (tmp_path / name / "timeseries.csv").read_text().splitlines()
        if name == "nan":  # a diverged run: x not finite
            head = lines[0].split(",")
            cells = lines[5].split(",")
            cells[head.index("x")] = "nan"
            lines[5] = ",".join(cells)
        (tmp_path / name / "timeseries.csv").write_text(
            "\n".join(line for line in lines if keep(line)) + "\n\n"
        )  # a trailing blank line
    for args, message in (
        ([str(tmp_path / "nope")], "no such run directory"),
        ([str(tmp_path / "loop")], "the run failed (FAILED); animate a finished run"),
        ([str(tmp_path / "turns"), "--fps", "0"], "--fps must be in [0.05, 50] (got 0)"),
        ([str(tmp_path)], "no timeseries.csv"),
        ([str(tmp_path / "left")], "a turn test has both a left and a right turn"),
        ([str(tmp_path / "nan")], "column x is empty or not finite"),
    ):
        out = runner.invoke(app, ["animate", *args])
        assert out.exit_code == 2 and message in out.output, out.output
        assert len(out.output.strip().splitlines()) == 1


def test_a_start_pose_on_an_obstacle_is_refused_on_one_line(tmp_path, monkeypatch):
    monkeypatch.setenv("ACKERMANN_RESULTS", str(tmp_path))
    out = runner.invoke(app, ["simulate", "obstacles=dense", "sim.x0=2.0", "sim.y0=0.0"])
    assert out.exit_code == 2
    assert out.output.strip() == (
        "ackermann simulate: sim.x0 (with y0) gives the pose (2, 0, 0), which puts the robot's "
        "footprint on an obstacle or outside the walls of map dense (clearance -0.433 m); "
        "leave it null to start at the map's start (0.0, 0.0)"
    )
    # -0.433 m: the CG on the circle's centre, the footprint reaches 0.35 m (the radius) +
    # 0.0826 m (half the track) into it
    assert not (tmp_path / "simulate").exists()


def _full_disk(*args, **kwargs):
    import errno

    raise OSError(errno.ENOSPC, "No space left on device", "/results/file")


def test_a_full_disk_is_one_line(tmp_path, monkeypatch):
    """No space left: while the run writes its files (and FAILED cannot be written either), or
    while Hydra writes .hydra/: one line, exit 1, no traceback."""
    import hydra.core.utils

    from ackermann.cli import figures, files, output  # noqa: F401 (imported before the patch:
    # a module first imported under it would keep the patched function)

    monkeypatch.setenv("ACKERMANN_RESULTS", str(tmp_path))
    with monkeypatch.context() as m:
        m.setattr(files, "write_atomic", _full_disk)
        out = runner.invoke(app, ["simulate", "scenario=turn_test", "sim.duration=6"])
    assert out.exit_code == 1
    assert out.output.strip().splitlines()[-1] == (
        "ackermann simulate: run failed: cannot write in /results/file: No space left on "
        "device (FAILED could not be written either)"
    )
    with monkeypatch.context() as m:
        m.setattr(hydra.core.utils, "_save_config", _full_disk)
        out = runner.invoke(app, ["simulate", "scenario=turn_test", "sim.duration=6"])
    assert out.exit_code == 1 and "Traceback" not in out.output
    assert out.output.strip().splitlines()[-1] == (
        "ackermann: cannot write in /results/file: No space left on device (Hydra writing the "
        "run's .hydra/ files)"
    )


def test_a_full_disk_while_a_sweep_draws_keeps_its_summary(tmp_path, monkeypatch):
    from ackermann.cli import sweep_plots

    monkeypatch.setenv("ACKERMANN_RESULTS", str(tmp_path))
    monkeypatch.setattr(sweep_plots, "sweep_figures", _full_disk)  # the sweep's own figures
    out = runner.invoke(app, ["sweep", "scenario=turn_test", "sim.duration=6", "friction=0.3,0.5"])
    assert out.exit_code == 1 and "Traceback" not in out.output
    assert out.output.strip().splitlines()[-1] == (
        "ackermann sweep: summary.csv is complete, but the figures are not: cannot write in "
        "/results/file: No space left on device"
    )
    (sweep_dir,) = list((tmp_path / "sweeps").iterdir())
    assert (sweep_dir / "summary.csv").is_file()


@pytest.mark.parametrize("module", ["ackermann", "ackermann.cli"])
def test_python_dash_m_runs_the_command(module):
    from importlib.metadata import version

    out = subprocess.run(
        [sys.executable, "-m", module, "--version"], capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 0 and out.stdout.strip() == f"ackermann {version('ackermann-runner')}"


def test_a_log_that_cannot_be_written_does_not_loop():
    """The run's log on a full disk: the tee's log handler fails; the run goes on (the line
    still reaches the terminal), with no logging-error storm and no recursion."""
    import io
    import logging

    from ackermann.cli import jobs

    class Full(logging.Handler):  # as logging.FileHandler on a full disk
        def emit(self, record):
            try:
                raise OSError(28, "No space left on device")
            except OSError:
                self.handleError(record)  # prints "--- Logging error ---" to stderr: the tee

    handler = Full()
    jobs.LOG.addHandler(handler)
    seen = io.StringIO()
    try:
        with contextlib.redirect_stdout(seen), contextlib.redirect_stderr(seen), jobs.logged():
            print("outcome line")
            print("a note", file=sys.stderr)
    finally:
        jobs.LOG.removeHandler(handler)
    assert seen.getvalue() == "outcome line\na note\n"


def test_a_claim_that_cannot_be_written_is_given_up(tmp_path, monkeypatch):
    from ackermann.cli import jobs

    monkeypatch.setattr(jobs.os, "fdopen", _full_disk)
    with pytest.raises(jobs.UsageError, match=r"hydra.run.dir: cannot write in .*No space"):
        jobs.claim(tmp_path / "run", "hydra.run.dir", unique=False)
    assert not (tmp_path / "run" / jobs.RUN_MARK).exists()  # the directory stays usable


def test_a_closed_output_pipe_keeps_a_finished_run(tmp_path):
    env = dict(os.environ, ACKERMANN_RESULTS=str(tmp_path))
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "ackermann.cli",
            "simulate",
            "scenario=turn_test",
            "sim.duration=6",
            f"hydra.run.dir={tmp_path / 'run'}",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=env,
    )
    proc.stdout.close()  # as `ackermann simulate ... | true`
    proc.wait(timeout=120)
    assert proc.returncode in (0, 141)  # as a shell reports SIGPIPE, or done before it
    assert (tmp_path / "run" / "metrics.csv").is_file()
    assert not (tmp_path / "run" / "FAILED").exists()
    # `| head -1`: the reader leaves after the outcome line, before "run directory: ..."
    line = (
        f"{sys.executable} -m ackermann.cli simulate scenario=turn_test sim.duration=6 "
        f"hydra.run.dir={tmp_path / 'head'} | head -1"
    )
    head = subprocess.run(line, shell=True, capture_output=True, text=True, env=env, timeout=120)
    assert head.stdout.startswith("turn test: radius left")
    assert "Error executing job" not in head.stderr and "Traceback" not in head.stderr
    assert (tmp_path / "head" / "metrics.csv").is_file()
    assert not (tmp_path / "head" / "FAILED").exists()


def test_outputs_on_demand(tmp_path, monkeypatch):
    """output.figures=false and output.timeseries=false leave those files out; the metrics,
    run.json and the config are written as always, with the same numbers."""
    monkeypatch.setenv("ACKERMANN_RESULTS", str(tmp_path))
    args = ["simulate", "scenario=turn_test", "sim.duration=6"]
    for name, extra in (("all", []), ("lean", ["output.figures=false", "output.timeseries=false"])):
        out = runner.invoke(app, [*args, *extra, f"hydra.run.dir={tmp_path / name}"])
        assert out.exit_code == 0, out.output
    full, lean = tmp_path / "all", tmp_path / "lean"
    assert (full / "timeseries.csv").is_file() and (full / "turn_test.png").is_file()
    shown = sorted(p.name for p in lean.iterdir() if not p.name.startswith("."))
    assert shown == ["metrics.csv", "run.json", "simulate.log"]
    assert (lean / ".hydra" / "config.yaml").is_file()
    a, b = pd.read_csv(full / "metrics.csv"), pd.read_csv(lean / "metrics.csv")
    assert a.turn_radius_left.item() == b.turn_radius_left.item()
    assert a.config_hash.item() == b.config_hash.item()  # which files: not the numbers' config
    loop = ["simulate", "obstacles=none", "sim.duration=3", "output.figures=false"]
    out = runner.invoke(app, [*loop, f"hydra.run.dir={tmp_path / 'loop'}"])
    assert out.exit_code == 0, out.output
    assert (tmp_path / "loop" / "timeseries.csv").is_file()
    assert not list((tmp_path / "loop").glob("*.png"))


@pytest.mark.parametrize(
    "override, message",
    [
        ("output.figures=maybe", "output.figures"),
        ("output.pictures=false", "output.pictures"),
    ],
)
def test_output_keys_refuse_what_they_do_not_take(override, message, tmp_path, monkeypatch):
    monkeypatch.setenv("ACKERMANN_RESULTS", str(tmp_path))
    out = runner.invoke(app, ["simulate", override])
    assert out.exit_code == 2, out.output
    assert message in out.output and len(out.output.strip().splitlines()) == 1
    assert not (tmp_path / "simulate").exists()


def test_animating_a_run_without_its_timeseries_says_why(tmp_path, monkeypatch):
    monkeypatch.setenv("ACKERMANN_RESULTS", str(tmp_path))
    run_dir = tmp_path / "lean"
    out = runner.invoke(
        app,
        [
            "simulate",
            "obstacles=none",
            "sim.duration=3",
            "output.timeseries=false",
            f"hydra.run.dir={run_dir}",
        ],
    )
    assert out.exit_code == 0, out.output
    out = runner.invoke(app, ["animate", str(run_dir)])
    assert out.exit_code == 2 and len(out.output.strip().splitlines()) == 1
    assert "the run was made with output.timeseries=false" in out.output


def test_a_launchers_error_that_a_preset_answers_says_which():
    from ackermann.cli.runner import launcher_hint

    said = "When connecting to an existing cluster, object_store_memory must not be provided."
    assert "use hydra/launcher=ray_cluster" in launcher_hint(said)
    assert launcher_hint("some other launcher error") == ""
