"""One shard of ``ackermann sweep --batch`` (one Hydra job): its points built from the plan
alone (no composition), run as populations (:func:`ackermann.core.population.run_population`,
or :func:`~ackermann.core.population.run_turn_tests`) in slices that show progress and see
Ctrl-C within seconds, then ``points.csv`` (a row per point) and ``metrics.csv`` (its
counts, last: a finished shard).
"""

from __future__ import annotations

import csv
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from ackermann.conf import assembly as build
from ackermann.conf import values as config_values

from .batch_plan import PlanPoint, read_plan
from .errors import UsageError
from .files import (
    mark_failed,
    one_row,
    write_atomic,
    write_csv,
)
from .jobs import (
    progress_every,
    progress_line,
    say,
    sweep_job,
)
from .multirun import read_reason
from .output import late_last, metrics_row
from .plan import with_values

SHARD_CONFIG = "batch_shard"
# a shard's counts (its metrics.csv)
SHARD_COLUMNS = ("points", "ok", "failed", "diverged", "sim_time", "robot_steps_per_s")
SLICE = 128  # closed-loop robots per compiled call (turn tests: 4x): Ctrl-C is seen between
# Slices after the first are sized from the time its robots took, to about SLICE_SECONDS each,
# so that a progress line (and Ctrl-C) comes every few seconds whatever a robot costs.
SLICE_SECONDS = 2.0
SLICE_RANGE = (16, 4096)
PROGRESS_FILE = ".progress"  # "<robots done> <robots>" of a running shard, in its directory


# --- a shard (one Hydra job) ----------------------------------------------------------------


def shard_task(cfg: DictConfig) -> str:
    """One shard of a batch sweep: its points from the sweep's plan; never raises."""
    sweep_dir = Path(str(HydraConfig.get().sweep.dir))
    shard = int(cfg.shard)
    return sweep_job(
        lambda run_dir, _: run_shard(sweep_dir, shard, run_dir),
        done=lambda run_dir: shard_finished(run_dir, shard),
    )


def shard_finished(run_dir: Path | None, shard: int) -> bool:
    """A finished shard: its counts and a readable ``points.csv`` (what aggregate reads)."""
    return run_dir is not None and not shard_rows(run_dir, shard)[1]


def _closed_loop_columns() -> list[str]:
    """The metric columns of a closed loop's metrics.csv, in its order (sim_time included)."""
    from ackermann.core.evaluation import METRICS  # noqa: PLC0415 (numba kernels: in the job)

    names = list(METRICS) + ["outcome"]
    names.insert(names.index("returned_home") + 1, "sim_time")
    return names


class Ticker:
    """A shard's progress: at most one line every ``every`` seconds (the first after as long),
    with robots done, elapsed time and an estimate of the time left, and a last line when a
    shard that talked is done. Printed to stdout: the terminal with the basic and joblib
    launchers, the job's log with submitit (and ``<job>/batch_shard.log`` on every launcher);
    with ``record`` also written there (``.progress``), where the sweep's own process reads it
    for launchers whose jobs print elsewhere."""

    def __init__(
        self,
        label: str,
        total: int,
        every: float | None = None,
        out: Callable[[str], None] | None = None,
        record: Path | None = None,
        clock: Callable[[], float] = time.perf_counter,
    ) -> None:
        self.label, self.total = label, total
        self.every = progress_every() if every is None else every
        self.out = out or say  # jobs.say: a closed output pipe is noted, never raised
        self.record, self.clock = record, clock
        self.start = self.last = clock()
        self.talked = False
        self._write(0)

    def _write(self, done: int) -> None:
        if self.record is None:
            return
        try:  # progress is a courtesy: never fails a shard
            write_atomic(self.record, lambda tmp: tmp.write_text(f"{done} {self.total}\n"))
        except (OSError, UsageError):
            pass

    def __call__(self, done: int) -> None:
        self._write(done)
        now = self.clock()
        if now - self.last < self.every and not (done >= self.total and self.talked):
            return
        self.out(progress_line(self.label, done, self.total, "robots", now - self.start))
        self.last, self.talked = now, True


def shard_robots_done(sweep_dir: Path) -> int:
    """Robots done over the sweep's running and finished shards (their ``.progress``)."""
    done = 0
    for record in sweep_dir.glob(f"*/{PROGRESS_FILE}"):
        try:
            done += int(record.read_text().split()[0])
        except (OSError, ValueError, IndexError):
            continue
    return done


def in_slices(
    run: Callable[[int, int], Any],
    total: int,
    first: int,
    tick: Ticker,
    seconds: float = SLICE_SECONDS,
) -> list[Any]:
    """``run(i, j)`` over ``[0, total)`` in consecutive slices: the first of ``first`` items,
    each next one sized from the last one's time per item to take about ``seconds``; between
    slices a progress tick (and a Ctrl-C or SIGTERM is seen)."""
    parts, i, size = [], 0, max(1, first)
    while i < total:
        j = min(total, i + size)
        t0 = tick.clock()
        parts.append(run(i, j))
        per_item = (tick.clock() - t0) / (j - i)
        i = j
        tick(i)
        low, high = SLICE_RANGE
        size = int(min(high, max(low, seconds / per_item))) if per_item > 0 else high
    return parts


def run_shard(sweep_dir: Path, shard: int, run_dir: Path) -> None:
    """Build, run and write one shard's points (``points.csv``, then ``metrics.csv``)."""
    from ackermann.core.population import (  # noqa: PLC0415 (numba kernels: in the job)
        run_population,
        run_turn_tests,
    )

    from .tasks import run_and_write  # noqa: PLC0415 (its figures: in the job)

    plan = read_plan(sweep_dir)
    if not 0 <= shard < len(plan.shards):
        raise UsageError(f"shard {shard}: the plan has shards 0..{len(plan.shards) - 1}")
    entry = plan.shards[shard]
    group = plan.groups[entry.group]
    picked = group.choices
    rows: list[dict[str, Any]] = []
    built: list[tuple[int, PlanPoint, build.SimulationSetup, dict[str, Any]]] = []
    for i in entry.points:
        point = plan.points[i]
        row = {"job": i, "shard": shard, **point.shown}
        rows.append(row)
        if point.error:  # it could not be built in the pre-flight either
            row.update(status="failed", reason=point.error)
            continue
        values = with_values(group.values, point.set)
        try:
            ids = config_values.identifiers(values, picked, overrides=point.overrides)
            setup = build.build_simulation(values, picked=picked)
        except UsageError as exc:
            row.update(status="failed", reason=str(exc))
            continue
        except Exception as exc:  # noqa: BLE001 (its planning or build: this point fails alone)
            row.update(status="failed", reason=f"{type(exc).__name__}: {exc}")
            continue
        built.append((len(rows) - 1, point, setup, ids))
    start = time.perf_counter()
    steps = 0
    if group.scenario == "closed_loop" and built:
        experiments = [setup.experiment for _, _, setup, _ in built]
        # in slices, so that progress shows and Ctrl-C (or a scheduler's SIGTERM) is seen
        # within seconds
        tick = Ticker(f"shard {shard}", len(experiments), record=run_dir / PROGRESS_FILE)
        parts = in_slices(
            lambda i, j: run_population(experiments[i:j]),  # type: ignore[arg-type]
            len(experiments),
            min(SLICE, 32),
            tick,
        )
        share = sum(p.sim_time for p in parts) / len(built)
        diverged_at = np.concatenate([p.diverged_at for p in parts])
        found = {
            name: np.concatenate([p.metrics[name] for p in parts]) for name in parts[0].metrics
        }
        columns = _closed_loop_columns()
        for b, (r, _, setup, ids) in enumerate(built):
            if not np.isnan(diverged_at[b]):
                rows[r].update(
                    outcome="diverged",
                    status="failed",
                    reason=f"diverged at t = {diverged_at[b]:.4g} s (a state turned "
                    "NaN or infinite)",
                )
                continue  # (its metrics stay empty; late_last keeps its outcome at the end)
            metrics = {
                name: (share if name == "sim_time" else found[name][b].item()) for name in columns
            }
            rows[r].update({**metrics_row(metrics, ids), "status": "ok", "reason": ""})
            steps += int(round(setup.sim.duration / setup.sim.dt))
    elif built and group.scenario != "turn_test":  # a standard manoeuvre, robot by robot
        steps = _manoeuvres(shard, built, rows, run_dir)
    elif built:
        setups = [setup for _, _, setup, _ in built]
        starts = np.vstack([build.start_state(s) for s in setups])
        tick = Ticker(f"shard {shard}", len(setups), record=run_dir / PROGRESS_FILE)
        slices = in_slices(
            lambda i, j: run_turn_tests(
                [s.plant for s in setups[i:j]],
                [s.turn_test for s in setups[i:j]],  # type: ignore[misc]
                duration=setups[0].sim.duration,
                initial=starts[i:j],
            ),
            len(setups),
            4 * 32,
            tick,
        )
        left = np.concatenate([t.radius_left for t in slices])
        right = np.concatenate([t.radius_right for t in slices])
        asymmetry = np.concatenate([t.radius_asymmetry for t in slices])
        diverged = np.concatenate([t.diverged for t in slices])
        for b, (r, _, setup, ids) in enumerate(built):
            if diverged[b]:
                rows[r].update(
                    status="failed",
                    reason="diverged (a state or a fitted turn radius is not finite)",
                )
                continue
            rows[r].update(
                {
                    "turn_radius_left": left[b].item(),
                    "turn_radius_right": right[b].item(),
                    "turn_radius_asymmetry": asymmetry[b].item(),
                    **ids,
                    "status": "ok",
                    "reason": "",
                }
            )
            steps += 2 * int(round(setup.sim.duration / setup.sim.dt))
    elapsed = time.perf_counter() - start
    for r, point, setup, ids in built:  # the recorded points: simulate's files, run alone
        if point.record and rows[r].get("status") == "ok":
            point_dir = run_dir / "points" / str(rows[r]["job"])
            try:
                run_and_write(setup, point_dir, ids)
            except OSError:  # a full or read-only disk: the shard's, not the point's
                raise
            except Exception as exc:  # noqa: BLE001 (its recorded run: this point fails alone)
                mark_failed(point_dir, f"{type(exc).__name__}: {exc}")
                rows[r].update(
                    status="failed",
                    reason=f"its recorded run (files in "
                    f"{point_dir}) failed: {type(exc).__name__}: {exc}",
                )
                continue
            # its full config, where a run keeps it (`ackermann animate` reads it there)
            text = yaml.safe_dump(with_values(group.values, point.set), sort_keys=False)

            def write_config(tmp: Path, text: str = text) -> None:
                tmp.write_text(text)

            write_atomic(point_dir / ".hydra" / "config.yaml", write_config)
            rows[r]["dir"] = str(point_dir)
    write_points(run_dir / "points.csv", rows, plan.swept)
    ok = sum(1 for r in rows if r.get("status") == "ok")
    n_diverged = sum(1 for r in rows if str(r.get("reason", "")).startswith("diverged"))
    counts = {
        "points": len(rows),
        "ok": ok,
        "failed": len(rows) - ok,
        "diverged": n_diverged,
        "sim_time": elapsed,
        "robot_steps_per_s": steps / elapsed if elapsed > 0 else 0.0,
    }
    write_csv(run_dir / "metrics.csv", one_row(counts))
    print(f"shard {shard}: {ok} of {len(rows)} points ok ({elapsed:.2f} s)")


def _manoeuvres(
    shard: int,
    built: list[tuple[int, PlanPoint, build.SimulationSetup, dict[str, Any]]],
    rows: list[dict[str, Any]],
    run_dir: Path,
) -> int:
    """Run a shard's standard manoeuvres (each robot's left and right runs; in slices, so
    that progress shows and Ctrl-C is seen) into their ``rows``; the robot-steps run."""
    from ackermann.core.scenarios import Diverged  # noqa: PLC0415 (numba kernels: in the job)

    from .tasks import run_setup  # noqa: PLC0415 (its figures: in the job)

    def one(setup: build.SimulationSetup) -> dict[str, float] | str:
        try:
            result = run_setup(setup)
        except Diverged as exc:
            return f"diverged: {exc}"
        if not all(np.isfinite(run.states).all() for run in result.runs):  # type: ignore[union-attr]
            return "diverged (a state turned NaN or infinite)"
        return result.table()  # type: ignore[union-attr]

    tick = Ticker(f"shard {shard}", len(built), record=run_dir / PROGRESS_FILE)
    parts = in_slices(lambda i, j: [one(b[2]) for b in built[i:j]], len(built), 4, tick)
    found = [item for part in parts for item in part]
    steps = 0
    for (r, _, setup, ids), metrics in zip(built, found, strict=True):
        if isinstance(metrics, str):
            rows[r].update(status="failed", reason=metrics)
            continue
        rows[r].update({**metrics, **ids, "status": "ok", "reason": ""})
        steps += 2 * int(round(setup.sim.duration / setup.sim.dt))
    return steps


def write_points(path: Path, rows: list[dict[str, Any]], swept: list[str]) -> None:
    """Rows of points as a CSV: job, shard, swept keys, metrics and identifiers, status,
    reason, dir (a recorded point's files)."""
    names: list[str] = ["job", "shard", *swept]
    for r in rows:
        for k in r:
            if k not in names and k not in ("status", "reason", "dir"):
                names.append(k)
    names = late_last(names + ["status", "reason", "dir"])
    table: dict[str, list[Any]] = {n: [] for n in names}
    numeric = {
        n
        for n in names
        if n not in swept
        and all(
            isinstance(r.get(n), (int, float)) and not isinstance(r.get(n), bool)
            for r in rows
            if n in r
        )
    }
    for r in rows:
        for n in names:
            v = r.get(n, "")
            table[n].append(float("nan") if (n in numeric and v == "") else v)
    write_csv(
        path,
        {
            n: (np.asarray(v, dtype=float) if n in numeric else [str(x) for x in v])
            for n, v in table.items()
        },
    )


def shard_rows(d: Path | None, shard: int) -> tuple[list[dict[str, str]], str]:
    """(the rows of a finished shard's points.csv, "") or ([], why there are none)."""
    if d is None:
        return [], f"shard {shard} did not run (no job directory)"
    if (d / "FAILED").is_file():
        return [], f"shard {shard} failed: {read_reason(d / 'FAILED')}"
    if not (d / "metrics.csv").is_file() or not (d / "points.csv").is_file():
        return [], f"shard {shard} did not finish (no points.csv and metrics.csv)"
    try:
        with (d / "points.csv").open(newline="", encoding="utf-8") as fh:
            found = list(csv.DictReader(fh))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        return [], f"shard {shard}: unreadable points.csv ({type(exc).__name__})"
    if any(None in r or None in r.values() or "job" not in r or "status" not in r for r in found):
        return [], f"shard {shard}: garbled points.csv (rows of other widths than its header)"
    return found, ""
