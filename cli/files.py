"""File helpers of the CLI (a leaf: numpy only, nothing of the project): atomic writes, CSV
tables, run status files.

A file appears under its final name only once complete (written to a temporary name in the
same directory, then renamed).
"""

from __future__ import annotations

import io
import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

JOB_TIME = "job_time.txt"  # a sweep job's wall time [s]: summary.csv's job_seconds


def write_atomic(path: Path, write: Callable[[Path], Any]) -> None:
    """Call ``write(tmp_path)`` then rename to ``path``, so readers never see a partial file."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as exc:  # named by the file the caller writes, not its temporary
        raise OSError(exc.errno, exc.strerror, str(path)) from exc
    os.close(fd)
    try:
        write(Path(tmp))
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except OSError as exc:
        Path(tmp).unlink(missing_ok=True)
        raise OSError(exc.errno, exc.strerror, str(path)) from exc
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
    names = list(columns)
    n = len(next(iter(columns.values()))) if columns else 0
    numeric, text = [], {}
    for name in names:
        col = np.asarray(columns[name])
        if len(col) != n:
            raise ValueError(f"column {name} has {len(col)} rows, not {n}")
        if col.dtype.kind == "f":
            numeric.append(name)
        elif col.dtype.kind in "iu":  # exactly (a seed of 12 digits is not 1.23e+11)
            text[name] = [str(int(v)) for v in col.tolist()]
        else:
            text[name] = [quote(str(v)) for v in col.tolist()]

    def write(tmp: Path) -> None:
        cells: list[list[str]] = [[] for _ in range(n)]
        if numeric:
            block = np.column_stack([np.asarray(columns[c], dtype=float) for c in numeric])
            buf = io.StringIO()
            np.savetxt(buf, block, fmt="%.10g", delimiter=",")
            cells = [r.split(",") for r in buf.getvalue().replace("nan", "").splitlines()]
        pos = {c: i for i, c in enumerate(numeric)}
        with open(tmp, "w") as fh:
            fh.write(",".join(quote(str(c)) for c in names) + "\n")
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


def quote(cell: str) -> str:
    """A text cell as CSV needs it: quoted when it holds a comma, quote or line break."""
    if any(c in cell for c in ',"\n\r'):
        return '"' + cell.replace('"', '""') + '"'
    return cell


def one_row(values: dict[str, Any]) -> dict[str, list]:
    """A one-row table (metrics.csv)."""
    return {k: [v] for k, v in values.items()}


def write_json(path: Path, value: Any) -> None:
    """``value`` as indented JSON, atomically."""
    write_atomic(path, lambda tmp: tmp.write_text(json.dumps(value, indent=2, default=str) + "\n"))


def mark_failed(run_dir: Path, reason: str) -> bool:
    """Record a failed run (``FAILED`` holds the one-line reason); False where even that
    cannot be written (a full or read-only disk): the caller says so on its one line."""
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        write_atomic(run_dir / "FAILED", lambda tmp: tmp.write_text(reason.rstrip() + "\n"))
    except OSError:
        return False
    return True


def disk_error(exc: OSError, where: Path | str) -> str:
    """A full, read-only or forbidden disk as one line naming the place."""
    return f"cannot write in {where}: {exc.strerror or exc}"


def write_job_time(run_dir: Path, seconds: float) -> None:
    """Record how long a sweep job's task took (wall clock), for ``summary.csv``."""
    write_atomic(run_dir / JOB_TIME, lambda tmp: tmp.write_text(f"{seconds:.3f}\n"))
