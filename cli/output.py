"""Result files of a run: CSV tables (written atomically), figures, run status.

A file appears under its final name only once complete (written to a temporary name in the
same directory, then renamed), and ``metrics.csv`` is written last: a run directory with
``metrics.csv`` is a finished run; one with ``FAILED`` is not.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

TIMESERIES_COLUMNS = ["t", "direction", "x", "y", "psi", "v_x", "delta", "omega_delta", "u1", "u2"]
TURN_METRICS = ["turn_radius_left", "turn_radius_right", "turn_radius_asymmetry"]


def write_atomic(path: Path, write: Any) -> None:
    """Call ``write(tmp_path)`` then rename to ``path``, so readers never see a partial file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        write(Path(tmp))
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_csv(path: Path, columns: dict[str, Any]) -> None:
    """Write a table, given as ordered columns (name -> 1-D array or list), as CSV atomically.

    Numbers with 10 significant digits, NaN as an empty cell, booleans as True/False, text
    as is (quoted, CSV-style, where it holds a comma, quote or line break). numpy formats
    the numeric block (pandas would take ~3x longer for 10^4 rows and cost its import); text
    columns are spliced in.
    """
    import io

    names = list(columns)
    n = len(next(iter(columns.values()))) if columns else 0
    numeric, text = [], {}
    for name in names:
        col = np.asarray(columns[name])
        if len(col) != n:
            raise ValueError(f"column {name} has {len(col)} rows, not {n}")
        if col.dtype.kind in "fiu":
            numeric.append(name)
        else:
            text[name] = [_quote(str(v)) for v in col.tolist()]

    def write(tmp: Path) -> None:
        cells: list[list[str]] = [[] for _ in range(n)]
        if numeric:
            block = np.column_stack([np.asarray(columns[c], dtype=float) for c in numeric])
            buf = io.StringIO()
            np.savetxt(buf, block, fmt="%.10g", delimiter=",")
            cells = [r.split(",") for r in buf.getvalue().replace("nan", "").splitlines()]
        pos = {c: i for i, c in enumerate(numeric)}
        with open(tmp, "w") as fh:
            fh.write(",".join(_quote(str(c)) for c in names) + "\n")
            for k in range(n):
                fh.write(",".join(cells[k][pos[c]] if c in pos else text[c][k] for c in names))
                fh.write("\n")

    write_atomic(path, write)


def as_number(value: Any) -> float | None:
    """A CSV cell as a number; None when it is not one (text, empty, NaN)."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        return None
    return x if x == x else None


def _quote(cell: str) -> str:
    """A text cell as CSV needs it: quoted when it holds a comma, quote or line break."""
    if any(c in cell for c in ',"\n\r'):
        return '"' + cell.replace('"', '""') + '"'
    return cell


def _row(values: dict[str, Any]) -> dict[str, list]:
    """A one-row table (metrics.csv)."""
    return {k: [v] for k, v in values.items()}


def mark_failed(run_dir: Path, reason: str) -> None:
    """Record a failed run (``FAILED`` holds the one-line reason)."""
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "FAILED").write_text(reason.rstrip() + "\n")


JOB_TIME = "job_time.txt"  # a sweep job's wall time [s]: summary.csv's job_seconds


def write_job_time(run_dir: Path, seconds: float) -> None:
    """Record how long a sweep job's task took (wall clock), for ``summary.csv``."""
    write_atomic(run_dir / JOB_TIME, lambda tmp: tmp.write_text(f"{seconds:.3f}\n"))


def turn_test_timeseries(result: Any) -> dict[str, Any]:
    """Long-format table: one row per time step per direction (SI units).

    u1, u2 are the commands held from each row's time to the next; the last row has none
    (empty cells).
    """
    from ackermann.core.scenarios import DIRECTIONS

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


def write_turn_test(run_dir: Path, result: Any, ids: dict[str, Any], plant: Any) -> None:
    """timeseries.csv, figures, run.json, then metrics.csv (last: marks the run complete)."""
    from . import figures

    write_csv(run_dir / "timeseries.csv", turn_test_timeseries(result))
    fig = figures.turn_test_figure(result, ids)
    figures.save(fig, run_dir / "turn_test")
    write_atomic(
        run_dir / "run.json",
        lambda tmp: tmp.write_text(json.dumps(run_info(plant), indent=2) + "\n"),
    )
    metrics = {
        "turn_radius_left": result.radius_left,
        "turn_radius_right": result.radius_right,
        "turn_radius_asymmetry": result.radius_asymmetry,
        **ids,
    }
    write_csv(run_dir / "metrics.csv", _row(metrics))


def run_info(plant: Any) -> dict[str, Any]:
    """Numerics actually used and package versions (the config itself is in .hydra/)."""
    from importlib.metadata import PackageNotFoundError, version

    def v(pkg: str) -> str:
        try:
            return version(pkg)
        except PackageNotFoundError:
            return "unknown"

    return {
        "plant_kind": plant.kind,
        "dt": plant.dt,
        "substeps": plant.substeps,
        "steer_dead_time_steps": plant.delay_steps,
        "versions": {
            p: v(p) for p in ("ackermann", "numpy", "numba", "hydra-core", "pandas", "matplotlib")
        },
    }


CLOSED_LOOP_EXTRA = ["x_ref", "y_ref", "dx_ref", "dy_ref", "ddx_ref", "ddy_ref", "error", "a_lat",
                     "clearance"]  # fmt: skip
BUMPER_COLUMNS = [f"bumper_{i:02d}" for i in range(16)]
CORRECTION_COLUMNS = ["du1", "du2"]  # compensation's part of u1, u2 (zero without one)


def closed_loop_timeseries(result: Any) -> dict[str, Any]:
    """One row per step: the foundation's columns (``direction`` = outbound / return / home),
    the reference and its derivatives, error (eq. 14), a_lat, clearance, 16 bumper ranges,
    and du1, du2: the compensation's part of the applied u1, u2."""
    run = result.run
    cmds = np.vstack([run.commands[:, 0, :], np.full((1, 2), np.nan)])
    data: dict[str, Any] = {"t": run.t, "direction": result.legs}
    for name in ("x", "y", "psi", "v_x", "delta", "omega_delta"):
        data[name] = run.state(name)[:, 0]
    data["u1"], data["u2"] = cmds[:, 0], cmds[:, 1]
    for j, name in enumerate(CLOSED_LOOP_EXTRA[:6]):
        data[name] = run.references[:, 0, j]
    data["error"], data["a_lat"], data["clearance"] = result.error, result.a_lat, result.clearance
    for i, name in enumerate(BUMPER_COLUMNS):
        data[name] = result.bumper[:, i]
    corr = np.vstack([run.corrections[:, 0, :], np.full((1, 2), np.nan)])
    data["du1"], data["du2"] = corr[:, 0], corr[:, 1]
    columns = TIMESERIES_COLUMNS + CLOSED_LOOP_EXTRA + BUMPER_COLUMNS + CORRECTION_COLUMNS
    return {c: data[c] for c in columns}


def write_closed_loop(run_dir: Path, result: Any, ids: dict[str, Any], plant: Any) -> None:
    """timeseries.csv, the Fig. 10/11 panels and composite, run.json, then metrics.csv."""
    from . import figures

    write_csv(run_dir / "timeseries.csv", closed_loop_timeseries(result))
    fig, panels = figures.closed_loop_figures(result, ids)
    figures.save_with_panels(fig, run_dir / "closed_loop", panels)
    info = run_info(plant)
    info["reference"] = {"arrival_time": result.reference.arrival_time,
                         "goal_time": result.reference.goal_time,
                         "path_length": float(result.reference.s[-1])}  # fmt: skip
    write_atomic(run_dir / "run.json", lambda tmp: tmp.write_text(json.dumps(info, indent=2)
                                                                  + "\n"))  # fmt: skip
    write_csv(run_dir / "metrics.csv", _row({**result.metrics, **ids}))
