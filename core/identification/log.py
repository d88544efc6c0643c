"""A robot's log, read and checked for identification.

The log is a CSV file with a header row: ``t`` [s] and the commands ``u1`` [rad/s] (the
steering-rate command) and ``u2`` [V] (the drive voltage), each held from its row's time to
the next (zero-order hold), and whatever of the state was measured:

=================  =======  ==========================================================
column             unit     what
=================  =======  ==========================================================
``x``, ``y``       m        the centre of gravity's position (world frame)
``psi``            rad      the heading (counter-clockwise; any number of turns)
``v_x``            m/s      the body-x speed (the rear axle's, the wheel encoders')
``delta``          rad      the servo's steering angle (> 0 left), as its sensor reads it
``omega_delta``    rad/s    the servo's rate
``v_y``            m/s      the body-y speed of the centre of gravity (slip plant)
``yaw_rate``       rad/s    the gyro's yaw rate (slip plant)
=================  =======  ==========================================================

A column ``<name>_measured`` is taken before ``<name>``: a simulated run's ``timeseries.csv``
holds the true state under the plain names and, where sensors were simulated, what they
measured under these. Empty cells are not measured there; the commands may be empty on a
record's last row only (nothing is held after it). A ``direction`` column (``timeseries.csv``
of the turn test and the manoeuvres: one record a direction) starts a new record wherever its
value changes; within a record ``t`` must rise by one period ``dt`` a row.
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

CHANNELS = ("x", "y", "psi", "v_x", "delta", "omega_delta", "v_y", "yaw_rate")
UNITS = {
    "x": "m",
    "y": "m",
    "psi": "rad",
    "v_x": "m/s",
    "delta": "rad",
    "omega_delta": "rad/s",
    "v_y": "m/s",
    "yaw_rate": "rad/s",
}
MAX_LOG_BYTES = 1_000_000_000  # [B] a log file (a 100 Hz hour with every column: ~50 MB)
MAX_LOG_ROWS = 1_000_000  # samples (about 2.8 h at 100 Hz)
MIN_ROWS = 50  # samples of a record worth fitting
PERIOD_TOLERANCE = 0.01  # a row's step in t may differ from dt by this fraction of dt
MIN_PERIOD, MAX_PERIOD = 1e-4, 0.1  # [s] the log's period (10 kHz to 10 Hz)


class LogError(ValueError):
    """A log that cannot be identified from: one line naming the file and what is wrong."""


@dataclass(frozen=True)
class Log:
    """A checked log: ``t`` ``(K+1,)`` [s], ``commands`` ``(K+1, 2)`` (u1, u2; held from each
    sample to the next; NaN on a record's last sample), ``measured`` the measured channels
    ``{name: (K+1,)}`` (NaN where a sample was not measured), ``records`` the ``(start, stop)``
    sample ranges of its continuous records, ``dt`` [s] the period."""

    path: str
    t: np.ndarray
    commands: np.ndarray
    measured: dict[str, np.ndarray]
    records: tuple[tuple[int, int], ...]
    dt: float

    @property
    def samples(self) -> int:
        return int(self.t.shape[0])

    @property
    def duration(self) -> float:
        """[s] the records' summed length."""
        return float(sum((stop - start - 1) * self.dt for start, stop in self.records))

    def columns(self) -> list[str]:
        """The measured channels, in :data:`CHANNELS` order."""
        return [c for c in CHANNELS if c in self.measured]


def _number(text: str, row: int, column: str, where: str) -> float:
    text = text.strip()
    if text == "":
        return math.nan
    try:
        if "_" in text:  # float() takes "1_0"; a log's number does not
            raise ValueError(text)
        value = float(text)
    except ValueError:
        raise LogError(f"{where}: row {row}: {column} is {text[:40]!r}, not a number") from None
    if not math.isfinite(value):
        raise LogError(f"{where}: row {row}: {column} is {text[:40]}; give finite numbers")
    return value


def read_log(path: str | os.PathLike[str], min_duration: float = 0.0) -> Log:
    """Read and check a log (module docstring); :class:`LogError` (one line) for a file that
    is missing, too large, not CSV, lacks ``t``, ``u1`` or ``u2``, measures nothing, has NaN
    or non-numbers, a ``t`` that does not rise by one period a row, fewer than ``MIN_ROWS``
    samples or ``min_duration`` seconds, or commands that never change."""
    where = str(path)
    p = Path(path)
    if not p.is_file():
        raise LogError(f"{where}: no such log file")
    size = p.stat().st_size
    if size > MAX_LOG_BYTES:
        raise LogError(
            f"{where}: {size / 1e9:.2f} GB; a log may hold at most {MAX_LOG_BYTES / 1e9:g} GB "
            "(cut it into shorter logs)"
        )
    try:
        with p.open(newline="", encoding="utf-8-sig") as f:  # (an Excel export's BOM)
            reader = csv.reader(f)
            header = next(reader, None)
            if header is None:
                raise LogError(f"{where}: empty file; a log is a CSV file with a header row")
            names = [h.strip() for h in header]
            repeated = sorted({n for n in names if names.count(n) > 1})
            if repeated:
                raise LogError(
                    f"{where}: column {repeated[0]} appears {names.count(repeated[0])} times; "
                    "give each column once"
                )
            missing = [c for c in ("t", "u1", "u2") if c not in names]
            if missing:
                raise LogError(
                    f"{where}: no column {', '.join(missing)}; a log needs t [s], u1 [rad/s] "
                    f"and u2 [V] and some of {', '.join(CHANNELS)} (columns found: "
                    f"{', '.join(names[:12])}{', ...' if len(names) > 12 else ''})"
                )
            picked = {}
            for channel in CHANNELS:
                for name in (f"{channel}_measured", channel):
                    if name in names:
                        picked[channel] = names.index(name)
                        break
            if not picked:
                raise LogError(
                    f"{where}: no measured channel; a log needs some of {', '.join(CHANNELS)}"
                )
            wanted = {"t": names.index("t"), "u1": names.index("u1"), "u2": names.index("u2")}
            wanted.update(picked)
            direction = names.index("direction") if "direction" in names else None
            columns: dict[str, list[float]] = {k: [] for k in wanted}
            labels: list[str] = []
            width = len(names)
            for row, cells in enumerate(reader, start=2):
                if not cells:
                    continue
                if len(cells) != width:
                    raise LogError(f"{where}: row {row} has {len(cells)} cells for {width} columns")
                if len(labels) >= MAX_LOG_ROWS:
                    raise LogError(
                        f"{where}: more than {MAX_LOG_ROWS} rows; cut it into shorter logs "
                        "(or resample it to a longer period)"
                    )
                for key, i in wanted.items():
                    columns[key].append(_number(cells[i], row, names[i], where))
                labels.append(cells[direction].strip() if direction is not None else "")
    except UnicodeDecodeError:
        raise LogError(f"{where}: not a text (UTF-8) CSV file") from None
    except csv.Error as exc:
        raise LogError(f"{where}: not a readable CSV file ({exc})") from None
    return _checked(where, columns, labels, min_duration)


def _checked(
    where: str, columns: dict[str, list[float]], labels: list[str], min_duration: float
) -> Log:
    t = np.asarray(columns["t"], dtype=float)
    n = t.shape[0]
    if n < 2:
        raise LogError(f"{where}: {n} data rows; too short to identify from")
    if np.isnan(t).any():
        raise LogError(f"{where}: row {int(np.flatnonzero(np.isnan(t))[0]) + 2}: t is empty")
    starts = [0] + [i for i in range(1, n) if labels[i] != labels[i - 1]]
    records = tuple(zip(starts, starts[1:] + [n], strict=True))
    steps = np.concatenate([np.diff(t[a:b]) for a, b in records])
    if steps.size == 0:
        raise LogError(f"{where}: every record has one row; too short to identify from")
    if np.any(steps <= 0):
        bad = _first_row(records, t, lambda d: d <= 0)
        raise LogError(
            f"{where}: row {bad}: t does not increase (t must rise by one period a row "
            "within a record)"
        )
    dt = float(np.median(steps))
    if not MIN_PERIOD <= dt <= MAX_PERIOD:
        raise LogError(
            f"{where}: its period is {dt:.6g} s; identify takes {MIN_PERIOD:g} to "
            f"{MAX_PERIOD:g} s (the servo's lag and dead time last tens of milliseconds: t "
            "in seconds? resample the log)"
        )
    if np.any(np.abs(steps - dt) > PERIOD_TOLERANCE * dt):
        bad = _first_row(records, t, lambda d: abs(d - dt) > PERIOD_TOLERANCE * dt)
        raise LogError(
            f"{where}: row {bad}: irregular t (a step of {_step_at(t, bad):.6g} s where the "
            f"log's period is {dt:.6g} s); resample the log to a fixed period first"
        )
    commands = np.column_stack([columns["u1"], columns["u2"]])
    for a, b in records:
        body = commands[a : b - 1]
        if np.isnan(body).any():
            i, j = np.argwhere(np.isnan(body))[0]
            raise LogError(
                f"{where}: row {a + int(i) + 2}: {('u1', 'u2')[j]} is empty (the commands may "
                "be empty on a record's last row only)"
            )
        commands[b - 1] = np.nan  # nothing is held after a record's last sample
    kept = [(a, b) for a, b in records if b - a >= MIN_ROWS]
    if not kept:
        raise LogError(
            f"{where}: too short: no record of at least {MIN_ROWS} samples "
            f"({MIN_ROWS * dt:g} s at its period of {dt:g} s)"
        )
    duration = sum((b - a - 1) * dt for a, b in kept)
    if duration < min_duration:
        raise LogError(
            f"{where}: too short: {duration:.6g} s of records of at least {MIN_ROWS} samples; "
            f"the fit needs more than {min_duration:.6g} s (two identify.segment lengths)"
        )
    measured = {c: np.asarray(columns[c], dtype=float) for c in CHANNELS if c in columns}
    if all(np.isnan(v).all() for v in measured.values()):
        raise LogError(f"{where}: every measured column is empty")
    measured = {c: v for c, v in measured.items() if not np.isnan(v).all()}
    body = np.concatenate([commands[a : b - 1] for a, b in kept])
    if np.ptp(body[:, 0]) == 0.0 and np.ptp(body[:, 1]) == 0.0:
        raise LogError(
            f"{where}: no excitation: u1 and u2 never change, so no parameter shows in the log "
            "(record scenario=identification, or any run with steering in both directions)"
        )
    return Log(path=where, t=t, commands=commands, measured=measured, records=tuple(kept), dt=dt)


def _first_row(
    records: tuple[tuple[int, int], ...] | list[tuple[int, int]],
    t: np.ndarray,
    bad: Callable[[float], bool],
) -> int:
    for a, b in records:
        for i in range(a + 1, b):
            if bad(t[i] - t[i - 1]):
                return i + 2  # the CSV's row number (the header is row 1)
    return 0


def _step_at(t: np.ndarray, row: int) -> float:
    i = row - 2
    return float(t[i] - t[i - 1])
