"""Result files of a run: timeseries and metrics tables, figures, ``run.json``.

Every file is written atomically (:mod:`ackermann.cli.files`) and ``metrics.csv`` last: a run
directory with ``metrics.csv`` is a finished run; one with ``FAILED`` is not.
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import numpy as np

from ackermann.conf.assembly import Outputs
from ackermann.core.dynamics import P_MISALIGN
from ackermann.core.identification.excitation import ExcitationResult
from ackermann.core.manoeuvres import ManoeuvreResult
from ackermann.core.plant import Plant
from ackermann.core.scenarios import (
    DIRECTIONS,
    LATE_METRICS,
    ClosedLoopResult,
    TurnTestResult,
)

from . import DISTRIBUTION, figures
from .files import one_row, write_csv, write_json

TIMESERIES_COLUMNS = ["t", "direction", "x", "y", "psi", "v_x", "delta", "omega_delta", "u1", "u2"]
TURN_METRICS = ["turn_radius_left", "turn_radius_right", "turn_radius_asymmetry"]


def turn_test_timeseries(result: TurnTestResult) -> dict[str, Any]:
    """Long-format table: one row per time step per direction (SI units).

    u1, u2 are the commands held from each row's time to the next; the last row has none
    (empty cells).
    """
    traj = result.trajectory
    n = len(traj.t)
    table: dict[str, Any] = {c: [] for c in TIMESERIES_COLUMNS}
    for b, direction in enumerate(DIRECTIONS):
        cmds = np.vstack([traj.commands[:, b, :], np.full((1, 2), np.nan)])
        table["t"].append(traj.t)
        table["direction"].append(np.full(n, direction))
        for name in ("x", "y", "psi", "v_x", "delta", "omega_delta"):
            table[name].append(traj.state(name)[:, b])
        table["u1"].append(cmds[:, 0])
        table["u2"].append(cmds[:, 1])
    return {c: np.concatenate(v) for c, v in table.items()}


# a manoeuvre's timeseries.csv: the turn test's columns (as run, in the world frame), then
# the yaw rate, the CG's body-lateral acceleration and, closed loop, the reference and error
MANOEUVRE_EXTRA = ["yaw_rate", "a_lat", "x_ref", "y_ref", "error"]


def manoeuvre_timeseries(result: ManoeuvreResult) -> dict[str, Any]:
    """Long-format table of both runs: one row per sample per direction (SI units); u1, u2
    held from each row to the next (empty on the last row); the reference and error empty
    for an open-loop manoeuvre."""
    table: dict[str, Any] = {c: [] for c in TIMESERIES_COLUMNS + MANOEUVRE_EXTRA}
    for direction, run, signals in zip(DIRECTIONS, result.runs, result.signals, strict=True):
        n = len(run.t)
        cmds = np.vstack([run.commands[:, 0, :], np.full((1, 2), np.nan)])
        table["t"].append(run.t)
        table["direction"].append(np.full(n, direction))
        for name in ("x", "y", "psi", "v_x", "delta", "omega_delta"):
            table[name].append(run.state(name)[:, 0])
        table["u1"].append(cmds[:, 0])
        table["u2"].append(cmds[:, 1])
        table["yaw_rate"].append(signals.yaw_rate)
        table["a_lat"].append(signals.a_lat)
        refs = run.references
        table["x_ref"].append(refs[:, 0, 0] if refs is not None else np.full(n, np.nan))
        table["y_ref"].append(refs[:, 0, 1] if refs is not None else np.full(n, np.nan))
        table["error"].append(signals.error)
    return {c: np.concatenate(v) for c, v in table.items()}


def write_manoeuvre(
    run_dir: Path,
    result: ManoeuvreResult,
    ids: dict[str, Any],
    plant: Plant,
    outputs: Outputs = Outputs(),
) -> None:
    """timeseries.csv, the manoeuvre's figure, run.json, then metrics.csv (last: marks the
    run complete): each metric left, right and their asymmetry index, then the identifiers."""
    if outputs.timeseries:
        write_csv(run_dir / "timeseries.csv", manoeuvre_timeseries(result))
    if outputs.figures:
        from . import manoeuvre_figures  # noqa: PLC0415 (matplotlib: only when drawing)

        figures.save(manoeuvre_figures.figure(result, ids), run_dir / result.manoeuvre.name)
    write_json(run_dir / "run.json", run_info(plant))
    write_csv(run_dir / "metrics.csv", one_row({**result.table(), **ids}))


# scenario=identification's timeseries.csv: the turn test's columns (the true state), the slip
# plant's lateral speed and yaw rate (NaN on the no-slip plant), the steering-angle reference,
# then what the sensors measured of each state (the true value with sensors=ideal)
MEASURED_COLUMNS = [
    f"{name}_measured"
    for name in ("x", "y", "psi", "v_x", "delta", "omega_delta", "v_y", "yaw_rate")
]
EXCITATION_EXTRA = ["v_y", "yaw_rate", "delta_reference", *MEASURED_COLUMNS]


def excitation_timeseries(result: ExcitationResult) -> dict[str, Any]:
    """One row per sample (SI units); u1, u2 held from each row to the next (empty on the
    last row)."""
    run = result.run
    n = len(run.t)
    names = run.state_names
    table: dict[str, Any] = {"t": run.t, "direction": np.full(n, "excitation")}
    for name in ("x", "y", "psi", "v_x", "delta", "omega_delta"):
        table[name] = run.state(name)[:, 0]
    cmds = np.vstack([run.commands[:, 0, :], np.full((1, 2), np.nan)])
    table["u1"], table["u2"] = cmds[:, 0], cmds[:, 1]
    for name in ("v_y", "yaw_rate"):
        table[name] = run.state(name)[:, 0] if name in names else np.full(n, np.nan)
    table["delta_reference"] = result.reference
    for name, column in zip(
        ("x", "y", "psi", "v_x", "delta", "omega_delta", "v_y", "yaw_rate"),
        MEASURED_COLUMNS,
        strict=True,
    ):
        if name in names and not (name == "v_y"):  # the lateral speed: no sensor reads it
            table[column] = result.measured[:, 0, names.index(name)]
        else:
            table[column] = np.full(n, np.nan)
    return table


def excitation_metrics(result: ExcitationResult) -> dict[str, Any]:
    """What the log holds: its length, cycles, the steering's reach each way and time in
    each branch, and the speeds."""
    run = result.run
    delta = run.state("delta")[:, 0]
    u1 = run.commands[:, 0, 0]
    dt = float(run.t[1] - run.t[0])
    return {
        "duration": float(run.t[-1]),
        "cycles": float(run.t[-1] / result.excitation.cycle_time),
        "max_delta_left_deg": float(np.degrees(max(delta.max(), 0.0))),
        "max_delta_right_deg": float(np.degrees(max(-delta.min(), 0.0))),
        "steer_left_time": float(dt * np.sum(u1 > 0)),
        "steer_right_time": float(dt * np.sum(u1 < 0)),
        "max_speed": float(run.state("v_x")[:, 0].max()),
        "max_steer_rate_command": float(np.abs(u1).max()),
    }


def write_excitation(
    run_dir: Path,
    result: ExcitationResult,
    ids: dict[str, Any],
    plant: Plant,
    outputs: Outputs = Outputs(),
) -> None:
    """timeseries.csv (the log: always, whatever output.timeseries says, as it is the run's
    product), the figure, run.json, then metrics.csv (last: marks the run complete)."""
    write_csv(run_dir / "timeseries.csv", excitation_timeseries(result))
    if outputs.figures:
        figures.save(figures.excitation_figure(result, ids), run_dir / "identification")
    write_json(run_dir / "run.json", run_info(plant))
    write_csv(run_dir / "metrics.csv", one_row({**excitation_metrics(result), **ids}))


def late_last(columns: list[str]) -> list[str]:
    """``columns`` with the metrics added to metrics.csv since its first release
    (``LATE_METRICS``) moved to the end, so that earlier columns keep their places."""
    return [c for c in columns if c not in LATE_METRICS] + [c for c in LATE_METRICS if c in columns]


def write_turn_test(
    run_dir: Path,
    result: TurnTestResult,
    ids: dict[str, Any],
    plant: Plant,
    outputs: Outputs = Outputs(),
) -> None:
    """timeseries.csv, figures, run.json, then metrics.csv (last: marks the run complete)."""
    if outputs.timeseries:
        write_csv(run_dir / "timeseries.csv", turn_test_timeseries(result))
    if outputs.figures:
        misalignment = float(plant.params[0, P_MISALIGN])
        figures.save(
            figures.turn_test_figure(result, ids, misalignment=misalignment), run_dir / "turn_test"
        )
    write_json(run_dir / "run.json", run_info(plant))
    metrics = {
        "turn_radius_left": result.radius_left,
        "turn_radius_right": result.radius_right,
        "turn_radius_asymmetry": result.radius_asymmetry,
        **ids,
    }
    write_csv(run_dir / "metrics.csv", one_row(metrics))


def run_info(plant: Plant) -> dict[str, Any]:
    """Numerics actually used and package versions (the config itself is in .hydra/)."""

    def v(pkg: str) -> str:
        try:
            return version(pkg)
        except PackageNotFoundError:
            return "unknown"

    return {
        "plant_kind": plant.kind,
        "dt": plant.dt,
        "substeps": plant.substeps,
        "steer_dead_time_steps": plant.delay_steps,  # the line's length: ceil(dead time / dt)
        "steer_dead_time": float(plant.dead_times[0]),  # [s] the exact dead time
        "versions": {
            p: v(p) for p in (DISTRIBUTION, "numpy", "numba", "hydra-core", "pandas", "matplotlib")
        },
    }


CLOSED_LOOP_EXTRA = [
    "x_ref",
    "y_ref",
    "dx_ref",
    "dy_ref",
    "ddx_ref",
    "ddy_ref",
    "error",
    "a_lat",
    "clearance",
]
BUMPER_COLUMNS = [f"bumper_{i:02d}" for i in range(16)]
CORRECTION_COLUMNS = ["du1", "du2"]  # compensation's part of u1, u2 (zero without one)
# what the state estimator made of the measurement (only with estimator=kalman)
ESTIMATE_COLUMNS = [f"{name}_estimated" for name in TIMESERIES_COLUMNS[2:8]]


def closed_loop_timeseries(result: ClosedLoopResult) -> dict[str, Any]:
    """One row per step: the foundation's columns (``direction`` = outbound / return / home),
    the reference and its derivatives, error (eq. 14), a_lat, clearance, 16 bumper ranges,
    and du1, du2: the compensation's part of the applied u1, u2; with a state estimator, then
    its estimate of each state (``ESTIMATE_COLUMNS``, NaN on the last row)."""
    run = result.run
    assert run.corrections is not None  # recorded by default
    cmds = np.vstack([run.commands[:, 0, :], np.full((1, 2), np.nan)])
    data: dict[str, Any] = {"t": run.t, "direction": result.legs}
    for name in ("x", "y", "psi", "v_x", "delta", "omega_delta"):
        data[name] = run.state(name)[:, 0]
    data["u1"], data["u2"] = cmds[:, 0], cmds[:, 1]
    for j, name in enumerate(CLOSED_LOOP_EXTRA[:6]):
        data[name] = result.references[:, 0, j]
    data["error"], data["a_lat"], data["clearance"] = result.error, result.a_lat, result.clearance
    for i, name in enumerate(BUMPER_COLUMNS):
        data[name] = result.bumper[:, i]
    corr = np.vstack([run.corrections[:, 0, :], np.full((1, 2), np.nan)])
    data["du1"], data["du2"] = corr[:, 0], corr[:, 1]
    columns = TIMESERIES_COLUMNS + CLOSED_LOOP_EXTRA + BUMPER_COLUMNS + CORRECTION_COLUMNS
    if run.state_estimates is not None:
        est = np.vstack([run.state_estimates[:, 0, :], np.full((1, 6), np.nan)])
        for j, name in enumerate(ESTIMATE_COLUMNS):
            data[name] = est[:, j]
        columns = columns + ESTIMATE_COLUMNS
    return {c: data[c] for c in columns}


def write_closed_loop(
    run_dir: Path,
    result: ClosedLoopResult,
    ids: dict[str, Any],
    plant: Plant,
    outputs: Outputs = Outputs(),
) -> None:
    """timeseries.csv, the Fig. 10/11 panels and composite, run.json, then metrics.csv."""
    if outputs.timeseries:
        write_csv(run_dir / "timeseries.csv", closed_loop_timeseries(result))
    if outputs.figures:
        fig, panels = figures.closed_loop_figures(result, ids)
        figures.save_with_panels(fig, run_dir / "closed_loop", panels)
    info = run_info(plant)
    info["reference"] = {
        "arrival_time": result.reference.arrival_time,
        "goal_time": result.reference.goal_time,
        "path_length": float(result.reference.s[-1]),
    }
    write_json(run_dir / "run.json", info)
    write_csv(run_dir / "metrics.csv", one_row(metrics_row(result.metrics, ids)))


def metrics_row(metrics: dict[str, Any], ids: dict[str, Any]) -> dict[str, Any]:
    """A closed loop's metrics.csv row: its metrics, the run's identifiers, then the metrics
    added since (``LATE_METRICS``), so that earlier columns keep their places."""
    late = {k: metrics[k] for k in LATE_METRICS if k in metrics}
    return {**{k: v for k, v in metrics.items() if k not in late}, **ids, **late}
