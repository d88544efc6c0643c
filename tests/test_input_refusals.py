"""Legal-looking but absurd input: a boolean key given a number, settings whose data would not
fit in memory, a map too large to plan, values at the far ends of their ranges. Each is run or
refused on one line naming the key; none ends in a traceback or a warning's source line."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from omegaconf import OmegaConf
from typer.testing import CliRunner

from ackermann.cli.app import app
from ackermann.cli.runner import UsageError, compose, composing
from ackermann.conf.assembly import build_simulation
from ackermann.conf.train_setup import build_training
from ackermann.conf.values import flag
from ackermann.core.experiment import keep_out
from ackermann.core.geometry import MapError, make_map
from ackermann.core.params import GRAVITY, ParameterError, RobotParams
from ackermann.core.planner import PlannerParams, Traction, make_reference

runner = CliRunner()


def _boolean_keys(cfg) -> list[str]:
    """Every key of a composed config (Hydra's own node left out) whose value is a boolean."""
    found = []

    def walk(node, prefix):
        for key, value in node.items():
            if isinstance(value, dict):
                walk(value, f"{prefix}{key}.")
            elif isinstance(value, bool):
                found.append(f"{prefix}{key}")

    walk(
        {
            str(k): OmegaConf.to_container(cfg[k], resolve=True)
            if OmegaConf.is_config(cfg[k])
            else cfg[k]
            for k in cfg
            if k != "hydra"
        },
        "",
    )
    return found


SIMULATE_FLAGS = _boolean_keys(compose("simulate", []))
TRAIN_FLAGS = _boolean_keys(compose("train_residual", []))


def test_the_boolean_keys_are_all_found():
    assert {
        "controller.traction_aware",
        "robot.reflect_motor_inertia",
        "residual.enabled",
        "scenario.stop_at_collision",
    } <= set(SIMULATE_FLAGS)
    assert {"controller.traction_aware", "data.cache"} <= set(TRAIN_FLAGS)


@pytest.mark.parametrize("config", ["simulate", "train_residual"])
def test_a_boolean_key_takes_only_true_or_false(config):
    keys = SIMULATE_FLAGS if config == "simulate" else TRAIN_FLAGS
    with composing(config) as compose_one:
        for key in keys:

            def build(value, key=key):
                cfg = compose_one([f"{key}={value}"])
                return (
                    build_simulation(cfg, plan=False)
                    if config == "simulate"
                    else build_training(cfg)
                )

            for value, shown in (("3", "3"), ("yes", "'yes'")):  # (OmegaConf: both true)
                with pytest.raises(UsageError) as err:
                    build(value)
                assert str(err.value) == f"{key} must be true or false (got {shown})"
            try:
                build("false")  # still accepted (true: the presets' values, or the default)
            except UsageError as exc:  # another check may object
                assert "must be true or false" not in str(exc)


@pytest.mark.parametrize("value", [0, 1, 1.0, "true", "on", None, [True]])
def test_flag_takes_a_boolean_only(value):
    with pytest.raises(UsageError, match=r"^data.cache must be true or false \(got "):
        flag("data.cache", value)
    assert flag("data.cache", True) is True and flag("data.cache", False) is False
    assert flag("x", None, optional=True) is None


def test_a_boolean_key_given_a_number_is_one_line_exit_2(tmp_path, monkeypatch):
    monkeypatch.setenv("ACKERMANN_RESULTS", str(tmp_path))
    out = runner.invoke(app, ["simulate", "controller.traction_aware=3", "obstacles=none"])
    assert out.exit_code == 2
    assert out.output.strip() == (
        "ackermann simulate: controller.traction_aware must be true or false (got 3)"
    )
    assert not (tmp_path / "simulate").exists()


# --- values far out in their ranges: planner, traction, robot --------------------------------

ABSURD_PLANNER = [
    ("max_jerk", 5e-324),
    ("max_jerk", 1e-300),
    ("max_jerk", 1e300),
    ("smoothing", 1e-300),
    ("smoothing", 1e9),
    ("smoothing", 10.0),
    ("turn_radius", 1e-300),
    ("turn_radius", 1e300),
    ("clearance", 1e300),
    ("influence", 1e300),
    ("grid", 5e-324),
    ("max_acceleration", 5e-324),
    ("max_acceleration", 1e300),
    ("max_lateral_acceleration", 1e-300),
    ("max_lateral_acceleration", 1e300),
    ("max_speed", 1e-300),
    ("friction_share", 5e-324),
]


@pytest.mark.parametrize("key, value", ABSURD_PLANNER)
def test_an_absurd_planner_value_plans_or_is_refused_on_one_line(key, value):
    """Each was a ZeroDivisionError, OverflowError, MemoryError or a RuntimeWarning's source
    line: now a finite reference, or a ParameterError / MapError of one line, and no
    warning (with and without a traction-aware speed profile)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            p = PlannerParams(**{key: value})
        except ParameterError as exc:
            assert str(exc).startswith(f"{key} must be in "), exc
            return
        m = make_map("none", [0, 0], [8, 5], [], keep_out=keep_out(RobotParams(), p))
        for traction in (None, Traction(grip=0.8 * GRAVITY, drive_load=0.45)):
            try:
                ref = make_reference(m, p, dt=0.01, duration=20.0, traction=traction)
            except (MapError, ParameterError) as exc:
                assert "\n" not in str(exc)
                continue
            assert np.isfinite(ref.values).all()


def test_a_ground_too_slippery_to_plan_on_is_refused_naming_friction(tmp_path, monkeypatch):
    """friction = 5e-324 is inside (0, 1.5], but the traction-aware limits underflow to 0 (a
    ZeroDivisionError in the planner's timing); mu = 1e-3 is slow but plans."""
    p = PlannerParams()
    with pytest.raises(
        ParameterError,
        match=r"^friction = 4.94e-324 leaves the traction-aware "
        r"reference 9.88e-324 m/s\^2 of acceleration",
    ):
        Traction(grip=5e-324 * GRAVITY, drive_load=0.45).check(p)
    Traction(grip=1e-3 * GRAVITY, drive_load=0.45).check(p)
    monkeypatch.setenv("ACKERMANN_RESULTS", str(tmp_path))
    out = runner.invoke(app, ["simulate", "friction=5e-324", "obstacles=none"])
    assert out.exit_code == 2 and len(out.output.strip().splitlines()) == 1, out.output
    assert out.output.startswith("ackermann simulate: friction = 4.94e-324 leaves the ")
    assert "controller.traction_aware=false" in out.output
    assert not (tmp_path / "simulate").exists()


@pytest.mark.parametrize(
    "values, key",
    [
        ({"wheel_radius": 5e-324}, "drive_gain"),
        ({"armature_resistance": 5e-324}, "drive_gain"),
        ({"wheel_radius": 1e300}, "drive_damping"),
        ({"wheelbase": 1e300}, "equivalent_inertia"),
    ],
)
def test_robot_values_whose_derived_quantities_overflow_are_refused(values, key):
    with pytest.raises(ParameterError, match=rf"^{key} \(derived from .* comes out as (inf|nan)"):
        RobotParams(**values)


def test_a_mass_near_zero_is_too_stiff_without_a_warning():
    from ackermann.core.params import AsymmetryParams, GroundParams
    from ackermann.core.plant import MAX_SUBSTEPS, automatic_substeps, pack_parameters

    assert RobotParams(drive_damping=0.0).top_speed == math.inf  # was a ZeroDivisionError
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        packed = pack_parameters(RobotParams(mass=5e-324), AsymmetryParams(), GroundParams())
        assert automatic_substeps(packed, "dynamic", 0.01) > MAX_SUBSTEPS


# --- sizes: the training data, a map's obstacles ----------------------------------------------


def test_training_data_that_cannot_fit_in_memory_is_refused_naming_the_keys(tmp_path, monkeypatch):
    """400 courses took 3.2 GB: on a machine of 4 GB (2 GB usable) they are refused before
    any is simulated; 150 courses fit, unless the samples kept of them do not."""
    from ackermann.conf import train_setup

    monkeypatch.setattr(train_setup, "physical_memory", lambda: 4e9)
    with composing("train_residual") as compose_one:
        build_training(compose_one(["data.trajectories=150"]))
        for overrides in (
            ["data.trajectories=400"],
            ["data.trajectories=150", "data.samples=10000000"],
        ):
            with pytest.raises(
                UsageError,
                match=r"^data.trajectories = \d+ courses of up to "
                r".* steps and data.samples = \d+ would need "
                r"about .* GB of memory .*at most 2 GB",
            ):
                build_training(compose_one(overrides))
        # a dataset given by data.path is not simulated
        data = tmp_path / "data.npz"
        data.write_bytes(b"")
        build_training(compose_one(["data.trajectories=400", f"data.path={data}"]))
    monkeypatch.setenv("ACKERMANN_RESULTS", str(tmp_path))
    out = runner.invoke(
        app, ["train-residual", "data.trajectories=100000", "data.samples=10000000"]
    )
    assert out.exit_code == 2 and len(out.output.strip().splitlines()) == 1, out.output
    assert "lower data.trajectories (about " in out.output and "or data.samples" in out.output
    assert not (tmp_path / "train-residual").exists()


def _map_file(folder, count):
    lines = ["start: [0.0, 0.0]", "goal: [9.0, 9.0]", "obstacles:"]
    lines += [
        f"  - {{name: O{i}, type: circle, center: [{1 + i % 7}.5, {1 + i // 7 % 7}.5], "
        f"radius: 0.1}}"
        for i in range(count)
    ]
    (folder / "obstacles").mkdir(parents=True, exist_ok=True)
    (folder / "obstacles" / f"n{count}.yaml").write_text("\n".join(lines) + "\n")


def test_a_map_of_more_than_the_most_obstacles_is_refused_before_hydra_reads_it(tmp_path):
    """10,000 obstacles took 126 s in Hydra's composition before anything was said; a map
    file of MAX_OBSTACLES + 1 is refused on one line (by its size, in the file), and a map
    given any other way by make_map."""
    from ackermann.core.geometry import MAX_OBSTACLES

    _map_file(tmp_path, MAX_OBSTACLES + 1)
    for extra in ([], ["--cfg", "job"]):
        out = runner.invoke(
            app,
            [
                "simulate",
                f"obstacles=n{MAX_OBSTACLES + 1}",
                f"hydra.searchpath=[file://{tmp_path}]",
                *extra,
            ],
        )
        assert out.exit_code == 2 and len(out.output.strip().splitlines()) == 1, out.output
        assert out.output.strip() == (
            f"ackermann simulate: {tmp_path / 'obstacles' / f'n{MAX_OBSTACLES + 1}.yaml'}: "
            f"{MAX_OBSTACLES + 1} obstacles; a map holds at most {MAX_OBSTACLES} (the planner "
            "and the bumper rays visit each)"
        )
    circle = {"type": "circle", "center": [5.0, 5.0], "radius": 0.1}
    with pytest.raises(
        MapError,
        match=rf"^map big: {MAX_OBSTACLES + 1} obstacles; a map holds "
        rf"at most {MAX_OBSTACLES} ",
    ):
        make_map("big", [0, 0], [9, 9], [circle] * (MAX_OBSTACLES + 1), keep_out=0.4)
    _map_file(tmp_path, 40)  # below it: composed as before
    out = runner.invoke(
        app, ["simulate", "obstacles=n40", f"hydra.searchpath=[file://{tmp_path}]", "--cfg", "job"]
    )
    assert out.exit_code == 0 and "name: O39" in out.output, out.output


# --- warnings: one line each kind, never a source line ----------------------------------------


def test_warnings_are_one_line_for_each_kind():
    import io

    from ackermann.cli.notices import OneLineWarnings

    stream = io.StringIO()
    show = OneLineWarnings("ackermann simulate")
    for code in range(0x969C, 0x969C + 17):  # 17 characters of names the font lacks
        show(
            UserWarning(
                f"Glyph {code} (\\N{{CJK UNIFIED IDEOGRAPH-{code:X}}}) missing from "
                "font(s) DejaVu Sans."
            ),
            UserWarning,
            "/x/cli/figures.py",
            221,
            file=stream,
        )
    for _ in range(3):
        show(
            RuntimeWarning("overflow encountered in divide"),
            RuntimeWarning,
            "/x/core/planner.py",
            441,
            file=stream,
        )
    assert stream.getvalue().splitlines() == [
        "ackermann simulate: warning: the figures' font (DejaVu Sans) lacks characters of the "
        "names drawn (e.g. '\u969c'): they show as boxes",
        "ackermann simulate: warning: RuntimeWarning in planner: overflow encountered in divide",
    ]


@pytest.mark.slow  # a short closed loop and its figures
def test_names_the_figure_font_lacks_give_one_line_and_the_figures(tmp_path, monkeypatch):
    monkeypatch.setenv("ACKERMANN_RESULTS", str(tmp_path))
    folder = tmp_path / "maps" / "obstacles"
    folder.mkdir(parents=True)
    (folder / "names.yaml").write_text(
        "start: [0.0, 0.0]\ngoal: [6.0, 0.0]\nobstacles:\n"
        "  - {name: 障碍物, type: circle, center: [3.0, 1.5], radius: 0.3}\n"
        "  - {name: عقبة, type: circle, center: [3.0, -1.5], radius: 0.3}\n"
    )
    out = runner.invoke(
        app,
        [
            "simulate",
            "obstacles=names",
            "sim.duration=1",
            f"hydra.searchpath=[file://{tmp_path / 'maps'}]",
            f"hydra.run.dir={tmp_path / 'run'}",
        ],
    )
    assert out.exit_code == 0, out.output
    assert "Warning:" not in out.output and ".py:" not in out.output, out.output
    assert out.output.count("warning:") <= 1
    assert (tmp_path / "run" / "closed_loop.png").stat().st_size > 0
    assert (tmp_path / "run" / "metrics.csv").is_file()


# --- notes that say what a setting does ---------------------------------------------------------


def test_the_friction_note_of_the_no_slip_plant_says_what_friction_does_there():
    """On plant=kinematic friction still sets the traction-aware reference's and law's limits
    (mu = 0.1 vs 0.9 changes rms_error_steady by 13%); it does nothing in the open-loop turn
    test or with controller.traction_aware=false."""
    from ackermann.conf.assembly import kinematic_friction_note

    with composing("simulate") as compose_one:

        def note(*overrides):
            return kinematic_friction_note(
                build_simulation(compose_one(list(overrides)), plan=False)
            )

        aware = note("friction=0.1", "obstacles=none")
        assert aware.startswith(
            "friction acts on plant=kinematic only through the "
            "traction-aware reference and tracking law"
        )
        assert "plant=dynamic only" not in aware
        assert note("friction=0.1", "obstacles=none", "controller.traction_aware=false") == (
            "friction acts on plant=dynamic only here (the no-slip plant never slides; "
            "controller.traction_aware=false)"
        )
        assert note("friction=0.1", "scenario=turn_test", "sim.duration=6") == (
            "friction acts on plant=dynamic only here (the no-slip plant never slides; the "
            "open-loop turn test has no traction-aware reference or law)"
        )
