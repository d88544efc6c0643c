"""``ackermann sweep``: a real Hydra multirun over any keys, validated before any job starts,
with per-job status files and one summary table and figures at the sweep root.

Layout of a sweep directory (``results/sweeps/<timestamp>/``, or ``--resume DIR``):
  ``0/ 1/ ...`` one Hydra job each (the files of ``simulate``, plus ``.hydra/``);
  ``multirun.yaml`` Hydra's record of the sweep; ``summary.csv`` one row per job; figures.
A job never raises: it records ``FAILED`` with its one-line reason and the others go on.
"""

from __future__ import annotations

import copy
import csv
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import yaml
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.core.override_parser.types import Override
from omegaconf import DictConfig, OmegaConf, open_dict
from omegaconf.errors import OmegaConfBaseException

from . import commands, sweep_plots
from .errors import UsageError
from .files import JOB_TIME, as_number, disk_error, write_csv
from .joblock import holder
from .jobs import (
    RESUME_ENV,
    check_results_root,
    jobs_done,
    say,
    say_if_first_run,
    start_output,
)
from .multirun import (
    Launch,
    SeedUse,
    check_launcher,
    describe,
    expand,
    job_dirs,
    job_number,
    launch,
    outcomes_said,
    parse_override,
    read_reason,
    relative_dir,
    sweep_directory,
    unfinished,
)
from .output import late_last
from .runner import (
    as_run,
    check_user_configs,
    composing,
    describe_composition_error,
    hydra_path,
    kernel_families,
    override_key,
    split_args,
)


def preflight(
    config_name: str,
    check: Callable[[DictConfig], Any],
    overrides: list[str],
    seen: Callable[[Any], None] | None = None,
    composed: Callable[[DictConfig], None] | None = None,
) -> tuple[int, list[str]]:
    """Compose and validate every point; a bad one raises UsageError naming it. ``seen``
    gets each point's checked result (None where its check raised an unexpected error),
    ``composed`` each point's composed config.

    Hydra composes a point in ~0.15 s (it reloads every config file), so points that differ
    from an already composed one only in plain ``key=value`` overrides of non-group keys are
    derived from it by typed updates (the structured schema converts and checks them as a
    composition would); any other point is composed in full. All compositions share one
    Hydra initialization.
    """
    points, swept = expand(overrides, config_name)
    parser = OverridesParser.create()
    # structural overrides -> (the composed config, a struct copy of its task part: derived
    # points copy that, not the large ``hydra`` node, which plain overrides never change)
    bases: dict[tuple, tuple[Any, Any]] = {}
    current: tuple | None = None  # whose ``hydra`` node is the current Hydra config
    parsed_once: dict[str, Any] = {}  # points share their key=value strings: parse each once
    with composing(config_name) as compose_one:
        groups: set[str] = set(compose_one.groups)

        def base(structural: tuple) -> tuple[Any, Any]:
            if structural not in bases:
                full = compose_one(list(structural))
                task_part = copy.deepcopy(full)  # keeps the schema's types at the root
                with open_dict(task_part):
                    del task_part["hydra"]
                bases[structural] = (full, task_part)
            return bases[structural]

        for i, point in enumerate(points):
            try:
                for p in point:
                    if p not in parsed_once:
                        parsed_once[p] = parse_override(parser, p)
                parsed = [parsed_once[p] for p in point]

                def split(
                    parsed: list[Override] = parsed, point: list[str] = point
                ) -> tuple[list[Override], tuple[str, ...]]:
                    plain = [
                        o
                        for o in parsed
                        if not (o.is_add() or o.is_delete() or o.is_force_add())
                        and o.package is None
                        and not o.is_hydra_override()
                        and o.key_or_group not in groups
                        and "/" not in o.key_or_group
                    ]
                    # a key that a structural override (+, ++, ~) also sets is composed in
                    # full: Hydra applies the two in command-line order
                    others = {o.key_or_group for o in parsed if o not in plain}
                    plain = [o for o in plain if o.key_or_group not in others]
                    return plain, tuple(
                        p for p, o in zip(point, parsed, strict=True) if o not in plain
                    )

                plain, structural = split()
                if structural not in bases:
                    full, _ = base(structural)
                    current = structural
                    # a search-path override can bring config groups of its own
                    groups.update(full.hydra.runtime.choices.keys())
                    plain, structural = split()
                full, task_part = base(structural)
                if current != structural:
                    as_run(full)
                    current = structural
                cfg = copy.deepcopy(task_part) if plain else task_part
                try:
                    for o in plain:
                        OmegaConf.update(cfg, o.key_or_group, o.value(), merge=True)
                    if composed is not None:
                        composed(cfg)
                    checked = _check_point(check, cfg)
                    if seen is not None:
                        seen(checked)
                except OmegaConfBaseException as exc:
                    raise UsageError(describe_composition_error(exc, point, config_name)) from exc
            except UsageError as exc:
                raise UsageError(f"sweep point {i} ({describe(point, swept)}): {exc}") from exc
    return len(points), swept


def _check_point(check: Callable[[DictConfig], Any], cfg: DictConfig) -> Any:
    """``check(cfg)``, its result: a bad value raises (UsageError, one line). Any other error
    is not the input's: the point's job meets it again and fails alone, with its reason
    (None here)."""
    try:
        return check(cfg)
    except (UsageError, OmegaConfBaseException):
        raise
    except Exception:  # noqa: BLE001 (recorded by the job; the other points run)
        return None


def run(command: str, args: list[str], *, resume: Path | None = None) -> int:
    """Validate all points, launch the multirun, aggregate; returns the exit code."""
    start_output()
    try:
        overrides, flags, info_only = split_args(args)
        if info_only:  # Hydra prints one run's config, and refuses sweep values there
            raise UsageError(
                f"{' '.join(flags)} prints one run's configuration: give one "
                f"point to `ackermann {command} ... {' '.join(flags)}`"
            )
        if resume is not None:  # the recorded sweep, of the recorded command
            command, overrides = _resumed(resume, overrides)
        spec = commands.task(command)
        check_results_root()
        check_user_configs(overrides)
        check_launcher(overrides)
        if (
            resume is None
            and not expand(overrides, spec.config_name)[1]
            and not any(override_key(o).startswith("hydra.sweeper") for o in overrides)
        ):
            raise UsageError(
                "nothing to sweep: give a key several values, e.g. "
                "friction=0.2,0.8 or 'seed=range(0,5)' (one run: ackermann "
                f"{command})"
            )
        seed_use = SeedUse(spec.seed_draws)
        families: set[str] = set()  # the kernels the points' runs wait for

        def kernels(cfg: DictConfig) -> None:
            families.update(kernel_families(command, cfg))

        count, swept = preflight(spec.config_name, spec.check, overrides, seed_use.see, kernels)
        given = [o for o in overrides if override_key(o) == "hydra.sweep.dir"]
        overrides = [o for o in overrides if o not in given]
        sweep_dir = sweep_directory(given, resume)
    except UsageError as exc:
        print(f"ackermann sweep: {exc}", file=sys.stderr)
        return 2
    say_if_first_run("sweep", tuple(sorted(families)))
    if resume is None and (note := seed_use.note(swept)):
        print(f"ackermann sweep: note: {note}", file=sys.stderr, flush=True)
    say(f"sweep: {count} jobs -> {sweep_dir}")
    start = time.time()
    return launch(
        Launch(
            spec.sweep_job,
            spec.config_name,
            overrides,
            overrides,
            sweep_dir,
            hydra_path(sweep_dir, "hydra.sweep.dir"),
            resume is not None,
            count,
            "jobs",
            count,
            "jobs",
            lambda: jobs_done(sweep_dir, start),
            start,
            tuple(flags),
        ),
        aggregate,
        report,
    )


def _resumed(sweep_dir: Path, given: list[str]) -> tuple[str, list[str]]:
    """(command, overrides) that re-run the sweep recorded in ``sweep_dir``: its own overrides,
    plus Hydra settings given now (``hydra/launcher=joblib``, ``hydra.launcher.n_jobs=2``)."""
    path = sweep_dir / "multirun.yaml"
    if not path.is_file():
        raise UsageError(f"--resume {sweep_dir}: no multirun.yaml there (not a sweep directory)")
    try:
        hydra_node = yaml.safe_load(path.read_text())["hydra"]
        recorded = [str(o) for o in hydra_node["overrides"]["task"]]
        hydra_overrides = [str(o) for o in hydra_node["overrides"]["hydra"]]
        config_name = str(hydra_node["job"]["config_name"])
    except (OSError, UnicodeDecodeError, yaml.YAMLError, KeyError, TypeError) as exc:
        raise UsageError(
            f"--resume {sweep_dir}: multirun.yaml is unreadable or not Hydra's "
            f"record of a sweep ({type(exc).__name__})"
        ) from None
    # and its Hydra settings (launcher, search path, ...), but for what each run sets itself
    ours = ("hydra.sweep.dir", "hydra.mode", f"hydra.job.env_set.{RESUME_ENV}")
    settings = [o for o in hydra_overrides if override_key(o) not in ours]
    command = commands.CONFIG_COMMANDS.get(config_name, "simulate")
    parser = OverridesParser.create()
    parsed = [parse_override(parser, g) for g in given]
    task_given = [g for g, o in zip(given, parsed, strict=True) if not o.is_hydra_override()]
    if task_given and task_given != recorded:
        raise UsageError(
            f"--resume {sweep_dir} re-runs its recorded sweep "
            f"({' '.join(recorded) or 'no overrides'}); besides "
            f"it, pass only Hydra settings such as hydra/launcher=joblib (got "
            f"{' '.join(task_given)})"
        )
    given_settings = [(g, o) for g, o in zip(given, parsed, strict=True) if o.is_hydra_override()]
    replaced = {o.key_or_group for _, o in given_settings}  # a setting given now wins
    settings = [s for s in settings if override_key(s) not in replaced]
    return command, recorded + settings + [g for g, _ in given_settings]


def report(summary: dict[str, Any], sweep_dir: Path) -> int:
    rows = summary["rows"]
    failed = [r for r in rows if r["status"] not in ("ok", "running")]
    running = [r for r in rows if r["status"] == "running"]
    ok = len(rows) - len(failed) - len(running)
    say(f"summary: {sweep_dir / 'summary.csv'}")
    scored = [
        r
        for r in rows
        if r["status"] == "ok"
        and "best_validation_loss" in r
        and as_number(r.get("validation_loss")) is not None
    ]
    if scored:  # a grid search of train-residual: the paper chose by validation loss
        # the final epoch's: the weights residual.pt holds
        best = min(scored, key=lambda r: as_number(r["validation_loss"]) or 0.0)
        say(
            f"best by validation loss: job {best['job']} {best['point']} "
            f"(final validation loss {as_number(best['validation_loss']):.4g}, test R^2 "
            f"{as_number(best.get('r2_mean')) or float('nan'):.3f}): {best['dir']}"
        )
    if not failed and not running:
        say(f"{ok} of {len(rows)} jobs succeeded{outcomes_said(rows)}")
        return 0
    print(
        f"ackermann sweep: {ok} of {len(rows)} jobs succeeded"
        + unfinished(failed, running, "job", "jobs", sweep_dir),
        file=sys.stderr,
    )
    return 1


def _read_metrics(path: Path) -> tuple[dict[str, str] | None, str]:
    """(the one row of a job's metrics.csv, "") or (None, why it is not one)."""
    try:
        with path.open(newline="", encoding="utf-8") as fh:
            rows = list(csv.reader(fh))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        return None, f"unreadable metrics.csv ({type(exc).__name__})"
    if len(rows) != 2 or not rows[0] or len(rows[1]) != len(rows[0]):
        return None, (
            f"garbled metrics.csv ({len(rows)} lines; a finished job's has a header "
            "and one row of as many fields)"
        )
    return dict(zip(rows[0], rows[1], strict=True)), ""


def _planned(sweep_dir: Path) -> list[list[str]]:
    """The points of the sweep recorded in ``sweep_dir`` (its ``multirun.yaml``), in job
    order; [] where there is no readable record (then only the job directories count)."""
    try:
        hydra_node = yaml.safe_load((sweep_dir / "multirun.yaml").read_text())["hydra"]
        recorded = [str(o) for o in hydra_node["overrides"]["task"]]
        config_name = str(hydra_node["job"]["config_name"])
        return expand(recorded, config_name)[0]
    except (OSError, UnicodeDecodeError, yaml.YAMLError, KeyError, TypeError, UsageError):
        return []
    except Exception:  # noqa: BLE001 (a record Hydra cannot expand: the directories count)
        return []


def aggregate(sweep_dir: Path) -> dict[str, Any]:
    """Rebuild ``summary.csv`` and the figures from the job directories of a sweep."""
    sweep_dir = Path(sweep_dir)
    if not sweep_dir.is_dir():
        raise UsageError(f"{sweep_dir}: no such sweep directory")
    record = sweep_dir / "multirun.yaml"
    if record.is_file() and "config_name: batch_shard" in record.read_text(errors="replace"):
        raise UsageError(
            f"{sweep_dir}: a batch sweep without its plan (batch.json): its "
            "summary cannot be rebuilt; the shards' points.csv hold the points' "
            "rows"
        )
    jobs = job_dirs(sweep_dir)
    if not jobs:
        raise UsageError(f"{sweep_dir}: no job directories (0/, 1/, ... or with .hydra/) in it")
    overrides: dict[Path, list[str]] = {}
    unreadable: dict[Path, str] = {}
    for d in jobs:
        path = d / ".hydra" / "overrides.yaml"
        try:
            loaded = yaml.safe_load(path.read_text()) if path.is_file() else []
        except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
            loaded, unreadable[d] = [], f"unreadable .hydra/overrides.yaml ({type(exc).__name__})"
        if not (isinstance(loaded, list) and all(isinstance(o, str) for o in loaded)):
            loaded, unreadable[d] = [], "garbled .hydra/overrides.yaml (not a list of overrides)"
        overrides[d] = loaded
    # the points the sweep planned that never started (no directory: a launcher that failed)
    numbers = {job_number(d) for d in jobs}
    never = {i: p for i, p in enumerate(_planned(sweep_dir)) if i not in numbers}
    values: dict[str, set] = {}
    for ov in [*overrides.values(), *never.values()]:
        for item in ov:
            key, _, value = item.partition("=")
            values.setdefault(key.lstrip("+~"), set()).add(value)
    swept = [k for k, v in values.items() if len(v) > 1] or list(values)
    rows, metric_names = [], []
    for d in jobs:
        point = dict(item.lstrip("+~").split("=", 1) for item in overrides[d] if "=" in item)
        row: dict[str, Any] = {"job": job_number(d), **{k: point.get(k, "") for k in swept}}
        metrics = d / "metrics.csv"
        if (who := holder(d)) is not None:
            row.update(
                status="running", reason=f"still running in another process ({who})", holder=who
            )
        elif (d / "FAILED").is_file():
            row.update(status="failed", reason=read_reason(d / "FAILED"))
        elif d in unreadable:
            row.update(status="failed", reason=unreadable[d])
        elif metrics.is_file():
            data, problem = _read_metrics(metrics)
            if data is None:
                row.update(status="failed", reason=problem)
            else:
                for k in data:
                    if k not in metric_names and k not in swept:
                        metric_names.append(k)
                row.update({k: v for k, v in data.items() if k not in swept})
                row.update(status="ok", reason="")
        else:
            row.update(status="failed", reason="did not finish (no metrics.csv)")
        row["dir"] = relative_dir(d, sweep_dir)
        timing = d / JOB_TIME
        row["job_seconds"] = timing.read_text().strip() if timing.is_file() else ""
        row["point"] = " ".join(f"{k}={point.get(k, '')}" for k in swept)
        rows.append(row)
    for i, planned in never.items():
        point = dict(item.lstrip("+~").split("=", 1) for item in planned if "=" in item)
        row = {"job": i, **{k: point.get(k, "") for k in swept}}
        row.update(status="failed", reason="never started (the launcher stopped before it)")
        row.update(dir="", job_seconds="", point=" ".join(f"{k}={point.get(k, '')}" for k in swept))
        rows.append(row)
    rows.sort(key=lambda r: int(r["job"]))
    columns = late_last(["job", *swept, *metric_names, "status", "reason", "dir", "job_seconds"])
    table = {c: [str(r.get(c, "")) for r in rows] for c in columns}
    try:
        write_csv(sweep_dir / "summary.csv", table)
    except OSError as exc:  # a full or read-only disk: the jobs' own files are intact
        raise UsageError(
            f"summary.csv: {disk_error(exc, exc.filename or sweep_dir)} (the "
            "jobs' files are intact: `ackermann sweep --aggregate` rebuilds "
            "it)"
        ) from None
    summary = {"rows": rows, "swept": swept, "metrics": metric_names}
    ok_rows = [r for r in rows if r["status"] == "ok"]
    try:
        written = sweep_plots.sweep_figures(sweep_dir, summary) if ok_rows else []
        # the figures of an earlier aggregation that this one did not draw
        ours = [sweep_plots.FIG12_STEM, *(sweep_plots.sweep_figure_stem(k) for k in values)]
        sweep_plots.remove_stale_figures(sweep_dir, ours, written)
    except OSError as exc:  # a full disk: the summary is written, the figures are not
        raise UsageError(
            f"summary.csv is complete, but the figures are not: "
            f"{disk_error(exc, exc.filename or sweep_dir)}"
        ) from None
    return summary
