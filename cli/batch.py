"""``ackermann sweep --batch``: sweep points run as populations, many robots in one compiled
batch, each batch (a shard) one ordinary Hydra job on any launcher.

Pre-flight, in this process:
  1. the points: Hydra's grid of the overrides, or ``--samples N`` drawn from their
     ``interval(a, b)`` / ``choice(...)`` values (``--method random|lhs|sobol``);
  2. each point split into its structural overrides (map, plant, scenario, sim, groups, ...:
     composed once per distinct set) and its batch values (``BATCH_KEYS``: typed by the
     config schema once per distinct value, then set on the group's plain values);
  3. every point built and checked as ``ackermann simulate`` would (about 2.5 ms a point:
     ``benchmarks/bench_preflight.py``);
     groups = (structural overrides, steering dead-time samples), each cut into shards of
     at most ``--shard-size`` points;
  4. the plan written to ``batch.json``; one Hydra multirun over ``shard=0..S-1``
     (config ``batch_shard``) runs the shards; then ``summary.csv`` and the figures.

A shard job builds its points from ``batch.json`` alone (no composition), runs a closed
loop's points with :func:`ackermann.core.population.run_population` (a turn test's with
:func:`~ackermann.core.population.run_turn_tests`), writes ``points.csv`` (a row per point)
and then ``metrics.csv`` (its counts, last: a finished shard). A point that fails to build,
diverges or whose course cannot be planned fails alone, with its reason; a shard that fails
or is interrupted leaves ``FAILED`` and ``--resume`` runs it again.

Layout of a batch sweep directory (``results/sweeps/<timestamp>/``):
  ``batch.json``   the plan: options, groups (overrides, resolved config, choices), points
  ``0/ 1/ ...``    one Hydra job per shard: ``.hydra/``, ``points.csv``, ``metrics.csv``,
                   ``points/<point>/`` the files of ``simulate`` for each recorded point
  ``summary.csv``  one row per point; ``population_*.png|svg``; with ``--method sobol``
                   ``sensitivity.csv`` and ``sensitivity.png|svg``
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path
from typing import Any

from ackermann.conf import values as config_values
from ackermann.core.study import (
    sensitivity_table,
)

from . import figures, population_plots, sweep_plots
from .batch_plan import PLAN, Options, Plan, read_plan
from .errors import UsageError
from .files import (
    JOB_TIME,
    as_number,
    disk_error,
    write_csv,
    write_json,
)
from .joblock import holder
from .jobs import (
    check_results_root,
    say,
    say_if_first_run,
    start_output,
)
from .multirun import (
    Launch,
    check_launcher,
    job_dirs_by_number,
    launch,
    outcomes_said,
    relative_dir,
    sweep_directory,
    unfinished,
)
from .output import late_last
from .plan import plan_points, require_salib
from .runner import (
    check_user_configs,
    composing,
    hydra_path,
    override_key,
    split_args,
)
from .shard import (
    SHARD_CONFIG,
    shard_finished,
    shard_robots_done,
    shard_rows,
    shard_task,
)

# --- the command ----------------------------------------------------------------------------


def run(args: list[str], options: Options, *, resume: Path | None = None) -> int:
    """``ackermann sweep --batch``: plan, launch the shards, aggregate; the exit code."""
    start_output()
    try:
        overrides, flags, info_only = split_args(args)
        if flags or info_only:
            shown = " ".join(flags)
            raise UsageError(
                f"{shown}: not taken by a batch sweep (to see one point's "
                f"configuration: ackermann simulate ... {shown})"
            )
        check_results_root()
        if resume is not None:
            plan = read_plan(resume)
            overrides = _resumed_settings(plan, overrides, resume)
            _check_settings(overrides)
            check_launcher(overrides)
            with composing(SHARD_CONFIG) as compose_shard:  # a bad launcher: one line now
                compose_shard(overrides)
            sweep_dir = sweep_directory([], resume, resolve=True)
        else:
            options.check()
            check_user_configs(overrides)
            check_launcher(overrides)
            _check_settings(overrides)
            given = [o for o in overrides if override_key(o) == "hydra.sweep.dir"]
            overrides = [o for o in overrides if o not in given]
            t0 = time.perf_counter()
            plan = plan_points("simulate", overrides, options)
            planned = time.perf_counter() - t0
            # Hydra is given the directory's full path: checked before it is claimed
            sweep_dir = sweep_directory(given, None, resolve=True)
            write_json(sweep_dir / PLAN, plan.to_json())
            overrides = plan.hydra
    except UsageError as exc:
        print(f"ackermann sweep: {exc}", file=sys.stderr)
        return 2
    scenarios = {g.scenario for g in plan.groups}
    kernels = {
        "closed_loop": "population",
        "turn_test": "turn tests",
        "step_steer": "plant",
        "sine_with_dwell": "plant",
        "constant_radius": "closed loop",
        "double_lane_change": "closed loop",
    }
    say_if_first_run("sweep", tuple(kernels[s] for s in sorted(scenarios) if s in kernels))
    n_points, n_shards = len(plan.points), len(plan.shards)
    if resume is None:
        for note in plan.notes[:5]:
            print(f"ackermann sweep: note: {note}", file=sys.stderr, flush=True)
        say(
            f"sweep --batch: {n_points} points ({plan.method}) in {len(plan.groups)} "
            f"group{'s' if len(plan.groups) != 1 else ''}, {n_shards} "
            f"shard{'s' if n_shards != 1 else ''} of at most "
            f"{plan.options.shard_size} (checked in {planned:.1f} s) -> {sweep_dir}"
        )
        samples = plan.options.samples or 0
        if plan.options.method == "sobol" and samples & (samples - 1):
            print(
                "sweep --batch: note: Sobol' indices converge best with --samples a power of "
                "2 (e.g. 512, 1024)",
                file=sys.stderr,
            )
    else:
        dirs = job_dirs_by_number(sweep_dir)

        left = [k for k in range(n_shards) if not shard_finished(dirs.get(k), k)]
        points_left = sum(len(plan.shards[k].points) for k in left)
        say(
            f"sweep --batch: resuming: {len(left)} of {n_shards} shard"
            f"{'s' if n_shards != 1 else ''} unfinished ({points_left} of {n_points} points) "
            f"-> {sweep_dir}"
        )
    hydra_dir = hydra_path(sweep_dir.resolve(), "hydra.sweep.dir")
    return launch(
        Launch(
            shard_task,
            SHARD_CONFIG,
            [f"shard=range(0,{n_shards})", *overrides],
            overrides,
            sweep_dir,
            hydra_dir,
            resume is not None,
            n_shards,
            "shards",
            n_points,
            "robots",
            lambda: shard_robots_done(sweep_dir),
        ),
        aggregate,
        report,
    )


def _check_settings(settings: list[str]) -> None:
    """Hydra settings a batch sweep cannot take: its shard directories are its job numbers."""
    for o in settings:
        if override_key(o) in ("hydra.sweep.subdir", "hydra.job.chdir"):
            raise UsageError(
                f"{o}: not taken by a batch sweep (its shards' directories are "
                "their job numbers, 0/ 1/ ..., and a shard reads the sweep's "
                "plan from there)"
            )


def _resumed_settings(plan: Plan, given: list[str], sweep_dir: Path) -> list[str]:
    """The recorded Hydra settings, with those given now (they win); a task override is
    refused (the recorded points are re-run as planned)."""
    task = [g for g in given if not override_key(g).startswith("hydra")]
    if task:
        raise UsageError(
            f"--resume {sweep_dir} runs the recorded points of its plan; besides "
            f"it, pass only Hydra settings such as hydra/launcher=joblib (got "
            f"{' '.join(task)})"
        )
    if any(override_key(g) == "hydra.sweep.dir" for g in given):
        raise UsageError(f"--resume {sweep_dir}: the sweep directory is that one")
    replaced = {override_key(g) for g in given}
    return [s for s in plan.hydra if override_key(s) not in replaced] + given


def report(summary: dict[str, Any], sweep_dir: Path) -> int:
    """Print where the summary is and the points that failed; the exit code."""
    rows = summary["rows"]
    failed = [r for r in rows if r["status"] not in ("ok", "running")]
    running = [r for r in rows if r["status"] == "running"]
    say(f"summary: {sweep_dir / 'summary.csv'}")
    if not failed and not running:
        say(f"{len(rows)} of {len(rows)} points succeeded{outcomes_said(rows)}")
        return 0
    print(
        f"ackermann sweep: {len(rows) - len(failed) - len(running)} of {len(rows)} points "
        "succeeded" + unfinished(failed, running, "point", "points", sweep_dir),
        file=sys.stderr,
    )
    return 1


# --- aggregate ------------------------------------------------------------------------------


def aggregate(sweep_dir: Path) -> dict[str, Any]:
    """Rebuild ``summary.csv``, the population figures and (Sobol) ``sensitivity.csv`` of a
    batch sweep from its plan and its shards' ``points.csv``."""
    sweep_dir = Path(sweep_dir)
    plan = read_plan(sweep_dir)
    swept = list(plan.swept)
    dirs = job_dirs_by_number(sweep_dir)
    rows: list[dict[str, Any]] = []
    metric_names: list[str] = []
    for k, entry in enumerate(plan.shards):
        d = dirs.get(k)
        found, why = shard_rows(d, k)
        who = holder(d) if d is not None and not found else None
        timing = (d / JOB_TIME) if d is not None else None
        seconds = timing.read_text().strip() if timing is not None and timing.is_file() else ""
        by_point = {str(r.get("job")): r for r in found}
        for i in entry.points:
            point = plan.points[i]
            row: dict[str, Any] | None = by_point.get(str(i))
            if row is None:
                row = {
                    "job": str(i),
                    "shard": str(k),
                    **point.shown,
                    "status": "failed" if who is None else "running",
                    "holder": who or "",
                    "reason": (
                        f"shard {k} still running in another process ({who})"
                        if who is not None
                        else why or f"shard {k} has no row for it"
                    ),
                }
            for name in row:
                if (
                    name not in metric_names
                    and name not in swept
                    and name not in ("job", "shard", "status", "reason", "dir", "holder")
                ):
                    metric_names.append(name)
            row["job_seconds"] = seconds
            # a recorded point's files (<shard>/points/<point>/, wherever the sweep directory
            # lies now), else its shard's; relative to the sweep directory
            here = (d / "points" / str(row["job"]) if row.get("dir") else d) if d else None
            row["dir"] = relative_dir(here, sweep_dir) if here is not None else ""
            row["point"] = " ".join(f"{key}={point.shown.get(key, '')}" for key in swept)
            rows.append(row)
    rows.sort(key=lambda r: int(r["job"]))
    columns = late_last(
        ["job", "shard", *swept, *metric_names, "status", "reason", "dir", "job_seconds"]
    )
    try:
        write_csv(
            sweep_dir / "summary.csv", {c: [str(r.get(c, "")) for r in rows] for c in columns}
        )
    except OSError as exc:  # a full or read-only disk: the shards' own files are intact
        raise UsageError(
            f"summary.csv: {disk_error(exc, exc.filename or sweep_dir)} (the "
            "shards' files are intact: `ackermann sweep --aggregate` rebuilds "
            "it)"
        ) from None
    summary = {"rows": rows, "swept": swept, "metrics": metric_names, "plan": plan}
    try:
        if plan.options.method == "sobol" and plan.options.samples:
            try:
                sensitivity(sweep_dir, summary)
            except UsageError as exc:  # no SALib here: the summary and figures still come
                print(f"ackermann sweep: note: no sensitivity.csv: {exc}", file=sys.stderr)
        written = (
            population_plots.population_figures(sweep_dir, summary)
            if any(r["status"] == "ok" for r in rows)
            else []
        )
        # the figures of an earlier aggregation that this one did not draw
        sweep_plots.remove_stale_figures(
            sweep_dir, list(population_plots.POPULATION_STEMS), written
        )
    except OSError as exc:  # a full disk: the summary is written, the rest is not
        raise UsageError(
            f"summary.csv is complete, but the figures and sensitivity are not: "
            f"{disk_error(exc, exc.filename or sweep_dir)}"
        ) from None
    return summary


def sensitivity(sweep_dir: Path, summary: dict[str, Any]) -> None:
    """First-order and total Sobol indices (SALib) of every numeric metric with respect to
    the sampled keys, with their 95 % confidence half-widths: ``sensitivity.csv`` and a
    figure. A metric with a failed point (no value) gets none, and says why."""
    require_salib()
    plan: Plan = summary["plan"]
    rows = summary["rows"]
    metrics: dict[str, list[float | None]] = {}
    for metric in summary["metrics"]:
        if metric in config_values.IDENTIFIER_KEYS or metric == "sim_time":
            continue
        values = [_value(r.get(metric, "")) if r["status"] == "ok" else None for r in rows]
        if any(v is not None for v in values):
            metrics[metric] = values
    # the draw's seed seeds the bootstrap: the same sweep always gives the same half-widths
    table = sensitivity_table(
        [d["key"] for d in plan.sampled],
        metrics,
        int(plan.options.samples or 0),
        int(plan.options.sample_seed),
    )
    write_csv(sweep_dir / "sensitivity.csv", table)
    summary["sensitivity"] = table
    if any(math.isfinite(v) for v in table["ST"]):
        figures.save(population_plots.sensitivity_figure(table), sweep_dir / "sensitivity")


def _value(cell: Any) -> float | None:
    """A summary cell as a number (True/False as 1/0); None where there is none."""
    if cell in ("True", "False", True, False):
        return float(cell in ("True", True))
    return as_number(cell)
