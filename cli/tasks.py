"""The Hydra tasks of ``ackermann simulate`` and of its sweep jobs: thin, over the builders
(:mod:`ackermann.conf.assembly`), the core experiment and the run protocol
(:mod:`ackermann.cli.jobs`)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from ackermann.conf import assembly as build
from ackermann.conf import values as config_values
from ackermann.core.identification.excitation import ExcitationResult, run_excitation
from ackermann.core.manoeuvres import ManoeuvreResult, run_closed, run_open
from ackermann.core.scenarios import ClosedLoopResult, TurnTestResult, run_turn_test

from . import output
from .jobs import run_task, sweep_job

Result = ClosedLoopResult | TurnTestResult | ManoeuvreResult | ExcitationResult


def run_setup(setup: build.SimulationSetup) -> Result:
    """Run a built setup; returns the scenario's result object."""
    if setup.experiment is not None:
        return setup.experiment.run()
    if setup.excitation is not None:
        return run_excitation(
            setup.excitation,
            setup.plant,
            setup.robot,
            duration=setup.sim.duration,
            initial=build.start_state(setup),
            noise=setup.shared.sensors.pack(setup.seed, 0, gyro=setup.plant.kind == "dynamic"),
        )
    manoeuvre = setup.manoeuvre
    if manoeuvre is not None:
        if manoeuvre.loop == "closed":
            return run_closed(manoeuvre, setup.experiments)  # type: ignore[arg-type]
        return run_open(
            manoeuvre,  # type: ignore[arg-type]
            setup.plant,
            setup.robot,
            duration=setup.sim.duration,
            initial=build.start_state(setup),
        )
    assert setup.turn_test is not None
    return run_turn_test(
        setup.plant, setup.turn_test, duration=setup.sim.duration, initial=build.start_state(setup)
    )


def run_and_write(setup: build.SimulationSetup, run_dir: Path, ids: dict[str, Any]) -> Result:
    """Run a built setup and write its files into ``run_dir`` (metrics.csv last)."""
    result = run_setup(setup)
    if isinstance(result, ExcitationResult):
        output.write_excitation(run_dir, result, ids, setup.plant, setup.outputs)
    elif isinstance(result, ManoeuvreResult):
        output.write_manoeuvre(run_dir, result, ids, setup.plant, setup.outputs)
    elif isinstance(result, TurnTestResult):
        output.write_turn_test(run_dir, result, ids, setup.plant, setup.outputs)
    else:
        output.write_closed_loop(run_dir, result, ids, setup.plant, setup.outputs)
    return result


def seed_draws(setup: build.SimulationSetup) -> list[str]:
    """What in a built run draws from its ``seed``: the random ground (a surface with
    unevenness, e.g. ``surface=table5``, on the slip plant: the no-slip plant ignores it),
    measurement noise (``sensors=typical``: a closed loop's), a random start
    (``scenario.initial_offset`` / ``initial_heading_offset``). Empty: the seed changes
    nothing in this run."""
    uses = []
    surface = setup.shared.surface
    if setup.plant.kind == "dynamic" and (
        surface.lateral_per_friction > 0 or surface.yaw_per_friction > 0
    ):
        uses.append("the ground's random field")
    if setup.excitation is not None and setup.shared.sensors.active:
        uses.append("measurement noise")
    experiment = setup.experiment or (setup.experiments[0] if setup.experiments else None)
    if experiment is not None:
        if experiment.sensors.active:
            uses.append("measurement noise")
        scenario = experiment.scenario
        if scenario.initial_offset != 0 or scenario.initial_heading_offset != 0:
            uses.append("the random start")
    return uses


def outcome(result: Result, ids: dict[str, Any]) -> str:
    """The run's outcome and main metrics, in a line or two."""
    if isinstance(result, ExcitationResult):
        m = output.excitation_metrics(result)
        return (
            f"identification log: {m['duration']:g} s ({m['cycles']:.3g} cycles), steering "
            f"{m['max_delta_left_deg']:.3g} deg left to {m['max_delta_right_deg']:.3g} deg right, "
            f"speed up to {m['max_speed']:.3g} m/s; identify it with: ackermann identify "
            "RUN_DIR/timeseries.csv"
        )
    if isinstance(result, ManoeuvreResult):
        table = result.table()
        shown = result.manoeuvre.HEADLINE
        parts = [
            f"{m} {table[m + '_left']:.4g} left, {table[m + '_right']:.4g} right "
            f"(asymmetry {table[m + '_asymmetry']:.3g})"
            for m in shown
        ]
        return f"{result.manoeuvre.name}: " + "\n  ".join(parts)
    if isinstance(result, TurnTestResult):
        return (
            f"turn test: radius left {result.radius_left:.4f} m, right "
            f"{result.radius_right:.4f} m, asymmetry {result.radius_asymmetry:.3g}"
        )
    m = result.metrics
    parts = [
        "goal reached" if m["goal_reached"] else "goal NOT reached",
        "returned home" if m["returned_home"] else "NOT returned home",
        f"{m['collisions']} collision{'s' if m['collisions'] != 1 else ''}",
    ]
    if m["outcome"] == "collided":
        ended = result.run.t[-1] == m["first_collision_time"]
        parts.append(
            f"first contact at t = {m['first_collision_time']:.2f} s"
            + (", where the run ended" if ended else "")
        )
    course = ", ".join(parts)
    steady, worst = 1e3 * float(m["rms_error_steady"]), 1e3 * float(m["max_error"])  # [mm]
    return (
        f"closed loop on {ids['map']}: {m['outcome']}: {course}\n"
        f"  rms_error_steady {steady:.3g} mm, max_error {worst:.3g} mm, "
        f"min_clearance {m['min_clearance']:.3g} m"
    )


def _notes(cfg: DictConfig, setup: build.SimulationSetup, ids: dict[str, Any]) -> None:
    """One-line notes on settings that have no effect in this run, or not the one asked for."""
    notes = list(setup.notes)
    given = list(HydraConfig.get().overrides.task)
    if setup.plant.kind == "kinematic":
        if ids["unevenness"] != "flat":
            notes.append(
                f"surface={ids['unevenness']} acts on plant=dynamic only (the no-slip "
                "plant's constraints carry any lateral force)"
            )
        if any(o.split("=", 1)[0] == "friction" for o in given):
            notes.append(build.kinematic_friction_note(setup))
    ignored = [
        o for o in given if o.startswith("residual.") and not o.startswith("residual.enabled")
    ]
    if ignored and not cfg.residual.enabled:
        notes.append(f"{ignored[0]} has no effect without residual=on")
    for note in notes:
        print(f"ackermann simulate: note: {note}", file=sys.stderr)


def simulate_task(cfg: DictConfig) -> None:
    """``ackermann simulate``: run the configured scenario and write its results."""

    def work(run_dir: Path, picked: dict[str, Any]) -> None:
        setup = build.build_simulation(cfg)
        ids = config_values.identifiers(cfg, picked)
        _notes(cfg, setup, ids)
        print(outcome(run_and_write(setup, run_dir, ids), ids))

    run_task("simulate", work)


def sweep_job_task(cfg: DictConfig) -> str:
    """One job of ``ackermann sweep``: like ``simulate`` but it never raises or exits."""
    return sweep_job(
        lambda run_dir, picked: run_and_write(
            build.build_simulation(cfg), run_dir, config_values.identifiers(cfg, picked)
        )
    )
