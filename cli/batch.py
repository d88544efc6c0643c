"""``ackermann sweep --batch``: sweep points run as populations, many robots in one compiled
batch, each batch (a shard) one ordinary Hydra job on any launcher.

Pre-flight, in this process:
  1. the points: Hydra's grid of the overrides, or ``--samples N`` drawn from their
     ``interval(a, b)`` / ``choice(...)`` values (``--method random|lhs|sobol``);
  2. each point split into its structural overrides (map, plant, scenario, sim, groups, ...:
     composed once per distinct set) and its batch values (``BATCH_KEYS``: typed by the
     config schema once per distinct value, then set on the group's plain values);
  3. every point built and checked as ``ackermann simulate`` would (~0.3 ms a point);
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

import copy
import csv
import json
import math
import re
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from hydra.core.hydra_config import HydraConfig
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.core.override_parser.types import ChoiceSweep, IntervalSweep, Override, RangeSweep
from omegaconf import DictConfig, OmegaConf, open_dict
from omegaconf.errors import OmegaConfBaseException

from ackermann.core.params import ParameterError
from ackermann.core.study import (
    Dimension,
    batches,
    check_method,
    draw,
    points_drawn,
    sensitivity_table,
    shards_of,
)

from . import build, commands, figures
from .errors import UsageError
from .files import (
    JOB_TIME,
    as_number,
    disk_error,
    late_last,
    mark_failed,
    one_row,
    write_atomic,
    write_csv,
    write_json,
)
from .jobs import (
    check_results_root,
    progress_every,
    progress_line,
    say,
    say_if_first_run,
    start_output,
    sweep_job,
)
from .multirun import (
    Launch,
    SeedUse,
    check_launcher,
    expand,
    job_dirs_by_number,
    launch,
    outcomes_said,
    parse_override,
    read_reason,
    relative_dir,
    sweep_directory,
)
from .runner import (
    check_user_configs,
    composing,
    describe_composition_error,
    hydra_path,
    override_key,
    split_args,
)

PLAN = "batch.json"
PLAN_FORMAT = 1
SHARD_CONFIG = "batch_shard"
DEFAULT_SHARD_SIZE = 1024
MAX_POINTS = 1_000_000  # the pre-flight builds each (~0.5 ms) and the plan keeps each (~300 B)
# a shard's counts (its metrics.csv)
SHARD_COLUMNS = ("points", "ok", "failed", "diverged", "sim_time", "robot_steps_per_s")
SLICE = 128  # closed-loop robots per compiled call (turn tests: 4x): Ctrl-C is seen between
# Slices after the first are sized from the time its robots took, to about SLICE_SECONDS each,
# so that a progress line (and Ctrl-C) comes every few seconds whatever a robot costs.
SLICE_SECONDS = 2.0
SLICE_RANGE = (16, 4096)
PROGRESS_FILE = ".progress"  # "<robots done> <robots>" of a running shard, in its directory


# --- sampled points -------------------------------------------------------------------------


def dimension(override: Override, text: str) -> Dimension:
    """The :class:`~ackermann.core.study.Dimension` of a sweep override: an ``interval(a, b)``
    (``int(...)`` whole numbers, ``tag(log, ...)`` log-uniform) or a ``choice(...)`` (a comma
    list and a ``range(...)`` are choices too); UsageError for one that cannot be sampled."""
    key = override.key_or_group
    prefix = "++" if override.is_force_add() else "+" if override.is_add() else ""
    value = override.value()
    try:
        if isinstance(value, IntervalSweep):
            low, high = value.start, value.end
            assert low is not None and high is not None
            integer = isinstance(low, int) and isinstance(high, int)
            if integer:  # Hydra passes the bounds through floats: wide ones come back rounded
                low, high = _whole_bounds(text) or (low, high)
            return Dimension.interval(key, low, high, integer=integer, log="log" in value.tags,
                                      prefix=prefix)  # fmt: skip
        if isinstance(value, RangeSweep):
            return Dimension.choice(key, tuple(override.sweep_iterator()), prefix=prefix)
        if isinstance(value, ChoiceSweep):
            return Dimension.choice(key, tuple(value.list), prefix=prefix)
    except ParameterError as exc:
        raise UsageError(f"{text}: {exc.detail}") from None
    raise UsageError(f"{text}: --samples draws from interval(a, b) and choice(...) values "
                     "(glob(...) is not sampled)")  # fmt: skip


SENSITIVITY_EXTRA = (
    "pip install 'ackermann-runner[sensitivity]' (in a clone: .venv/bin/pip "
    "install -e '.[sensitivity]')"
)


def require_salib() -> None:
    """UsageError (one line) if SALib, which only ``--method sobol`` needs, is not installed
    (it brings pandas: the base install leaves both out)."""
    import importlib.util  # noqa: PLC0415 (only for --method sobol)

    if importlib.util.find_spec("SALib") is None:
        raise UsageError(f"--method sobol needs SALib, which the base install leaves out: "
                         f"{SENSITIVITY_EXTRA}")  # fmt: skip


_WHOLE_INTERVAL = re.compile(r"interval\(\s*([+-]?\d[\d_]*)\s*,\s*([+-]?\d[\d_]*)\s*\)")


def _whole_bounds(text: str) -> tuple[int, int] | None:
    """The bounds of ``int(interval(a, b))`` exactly as written (None: not whole literals)."""
    found = _WHOLE_INTERVAL.search(text)
    return (int(found.group(1)), int(found.group(2))) if found else None


def format_value(value: Any) -> str:
    """A value as an override's text that Hydra parses back to the same value."""
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, str):
        return value
    return json.dumps(value) if isinstance(value, (list, dict)) else str(value)


# --- pre-flight -----------------------------------------------------------------------------


@dataclass(frozen=True)
class Options:
    """The command-line options of a batch sweep."""

    shard_size: int = DEFAULT_SHARD_SIZE
    samples: int | None = None
    method: str = "random"
    sample_seed: int = 0
    record: int | None = None  # default: 0 with --samples, else 1 per group

    def check(self) -> None:
        if not 1 <= self.shard_size <= 1_000_000:
            raise UsageError(f"--shard-size must be in [1, 1000000] (got {self.shard_size})")
        if self.samples is not None and not 1 <= self.samples <= MAX_POINTS:
            raise UsageError(f"--samples must be in [1, {MAX_POINTS}] (got {self.samples})")
        try:
            check_method(self.method, self.samples)
        except ParameterError as exc:  # its key is the option's name
            raise UsageError(f"--{exc}") from None
        if self.method != "random" and self.samples is None:
            raise UsageError(f"--method {self.method} draws points: give --samples N")
        if self.sample_seed < 0:
            raise UsageError(f"--sample-seed must be >= 0 (got {self.sample_seed})")
        if self.record is not None and self.record < 0:
            raise UsageError(f"--record must be >= 0 (got {self.record})")

    @property
    def recorded(self) -> int:
        return self.record if self.record is not None else (0 if self.samples else 1)


@dataclass
class Point:
    """One point of the plan: the overrides of its swept keys (as text), split into the
    structural ones and the batch values (typed)."""

    overrides: list[str]
    structural: tuple[str, ...]
    values: dict[str, Any]


def points_of(overrides: list[str], options: Options
              ) -> tuple[list[list[str]], list[str], list[Dimension]]:  # fmt: skip
    """(each point's overrides, the swept keys, the sampled dimensions) of the task
    overrides: Hydra's grid, or ``options.samples`` points drawn."""
    parser = OverridesParser.create()
    parsed = [parse_override(parser, o) for o in overrides]
    if options.samples is None:
        for o, text in zip(parsed, overrides, strict=True):
            if isinstance(o.value(), IntervalSweep):
                raise UsageError(f"{text}: interval(a, b) is drawn from: give --samples N")
        points, swept = expand(overrides)
        if len(points) > MAX_POINTS:
            raise UsageError(f"the grid has {len(points)} points (at most {MAX_POINTS})")
        return points, swept, []
    fixed = [text for o, text in zip(parsed, overrides, strict=True) if not o.is_sweep_override()]
    dims = [dimension(o, text) for o, text in zip(parsed, overrides, strict=True)
            if o.is_sweep_override()]  # fmt: skip
    if not dims:
        raise UsageError("--samples draws from interval(a, b) or choice(...) values: give at "
                         "least one, e.g. friction='interval(0.1,0.9)'")  # fmt: skip
    keys = [d.key for d in dims]
    if len(set(keys)) != len(keys):
        raise UsageError(f"a key is sampled twice: {' '.join(keys)}")
    count = options.samples or 0
    total = points_drawn(count, len(dims), options.method)
    if total > MAX_POINTS:
        raise UsageError(f"--samples {count} gives {total} points (at most {MAX_POINTS})")
    drawn = draw(dims, count, options.method, options.sample_seed)
    points = [fixed + [f"{d.prefix}{d.key}={format_value(v)}"
                       for d, v in zip(dims, row, strict=True)] for row in drawn]  # fmt: skip
    return points, keys, dims


class Typist:
    """Batch values typed and checked by a group's composed config (its structured schema),
    once per distinct override: ``robot.mass=2`` -> 2.0, ``robot.mass=abc`` -> UsageError."""

    def __init__(self, cfg: DictConfig, config_name: str) -> None:
        self.scratch = copy.deepcopy(cfg)
        with open_dict(self.scratch):
            del self.scratch["hydra"]
        self.config_name = config_name
        self.seen: dict[str, Any] = {}

    def __call__(self, override: str, parsed: Override) -> Any:
        if len(self.seen) > 100_000:  # drawn values are all distinct: memory bounded
            self.seen.clear()
        if override not in self.seen:
            key = parsed.key_or_group
            try:
                OmegaConf.update(self.scratch, key, parsed.value(), merge=True)
                value = OmegaConf.select(self.scratch, key, throw_on_missing=True)
                if OmegaConf.is_config(value):
                    value = OmegaConf.to_container(value, resolve=True)
            except OmegaConfBaseException as exc:
                raise UsageError(describe_composition_error(exc, [override], self.config_name)
                                 ) from exc  # fmt: skip
            self.seen[override] = value
        return self.seen[override]


def with_values(base: dict[str, Any], values: dict[str, Any]) -> dict[str, Any]:
    """A group's plain values with a point's batch values set (copies along each key's path;
    the rest is shared)."""
    out = dict(base)
    for key, value in values.items():
        parts = key.split(".")
        where = out
        for part in parts[:-1]:
            where[part] = dict(where[part])
            where = where[part]
        where[parts[-1]] = value
    return out


def plan_points(config_name: str, overrides: list[str], options: Options
                ) -> dict[str, Any]:  # fmt: skip
    """The plan of a batch sweep (what ``batch.json`` holds): every point built and checked;
    a bad one raises UsageError naming it."""
    task = [o for o in overrides if not override_key(o).startswith("hydra")]
    settings = [o for o in overrides if o not in task]
    for o in task:
        if "${" in o:  # resolved with its group's values, before a point's are set
            raise UsageError(f"{o}: an interpolation is not taken by --batch (a point's batch "
                             "values are set after its group's config is resolved); give the "
                             "value itself, or sweep without --batch")  # fmt: skip
    points, swept, dims = points_of(task, options)
    if not swept and not points[1:]:
        raise UsageError("nothing to sweep: give a key several values, e.g. "
                         "friction=0.2,0.8, or draw points with --samples N "
                         "friction='interval(0.1,0.9)'")  # fmt: skip
    parser = OverridesParser.create()
    parsed_once: dict[str, Override] = {}
    groups: dict[tuple, dict[str, Any]] = {}  # (structural, delay steps) -> group
    bases: dict[tuple[str, ...], tuple[dict[str, Any], dict[str, Any], Typist]] = {}
    plan_points_: list[dict[str, Any]] = []
    notes: list[str] = []
    seed_use = SeedUse(commands.task("simulate").seed_draws)
    with composing(config_name) as compose_one:
        known_groups = set(compose_one.groups)
        for i, point in enumerate(points):
            shown = {override_key(p): p.split("=", 1)[1] for p in point
                     if override_key(p) in swept}  # fmt: skip
            if len(parsed_once) > 100_000:  # drawn points: every value new; memory bounded
                parsed_once.clear()
            try:
                for p in point:
                    if p not in parsed_once:
                        parsed_once[p] = parse_override(parser, p)
                batch = [
                    p
                    for p in point
                    if override_key(p) in swept
                    and _plain(parsed_once[p], known_groups)
                    and batches(override_key(p))
                ]
                structural = tuple(p for p in point if p not in batch)
                if structural not in bases:
                    cfg = compose_one([*structural, *settings])
                    build.check_simulation(cfg)  # the group's own values, checked in full
                    bases[structural] = (build.values_of(cfg), dict(cfg.hydra.runtime.choices),
                                         Typist(cfg, config_name))  # fmt: skip
                values, picked, typist = bases[structural]
                typed = {override_key(p): typist(p, parsed_once[p]) for p in batch}
                try:
                    setup = build.build_simulation(with_values(values, typed), plan=False,
                                                   picked=picked)  # fmt: skip
                except UsageError:
                    raise
                except Exception as exc:  # noqa: BLE001 (not the input's fault: the point fails alone)
                    error = f"{type(exc).__name__}: {exc}"
                    alone = (structural, -1)  # a group of its own, never run: see run_shard
                    if alone not in groups:
                        groups[alone] = {"id": len(groups), "structural": list(structural),
                                         "delay_steps": -1, "values": values,
                                         "choices": picked, "scenario": "closed_loop",
                                         "points": []}  # fmt: skip
                    groups[alone]["points"].append(i)
                    seed_use.see(None)
                    plan_points_.append({"group": groups[alone]["id"], "set": typed,
                                         "shown": shown, "overrides": list(point),
                                         "error": error})  # fmt: skip
                    continue
            except UsageError as exc:
                shown_text = " ".join(f"{k}={v}" for k, v in shown.items()) or " ".join(point)
                raise UsageError(f"sweep point {i} ({shown_text}): {exc}") from exc
            seed_use.see(setup)
            for note in setup.notes:
                if note not in notes:
                    notes.append(note)
            if setup.plant.kind == "kinematic" and "friction" in typed and not any(
                    n.startswith("friction") for n in notes):  # fmt: skip
                notes.append(build.kinematic_friction_note(setup))
            key = (structural, setup.plant.delay_steps)
            if key not in groups:
                groups[key] = {"id": len(groups), "structural": list(structural),
                               "delay_steps": setup.plant.delay_steps, "values": values,
                               "choices": picked, "scenario": setup.scenario_kind,
                               "points": []}  # fmt: skip
            group = groups[key]
            group["points"].append(i)
            plan_points_.append({"group": group["id"], "set": typed, "shown": shown,
                                 "overrides": list(point)})  # fmt: skip
    if seed_note := seed_use.note(swept):  # first: at most 5 notes are shown
        notes.insert(0, seed_note)
    shards = []
    for group in groups.values():
        members = group.pop("points")
        shards += [{"group": group["id"], "points": shard}
                   for shard in shards_of(members, options.shard_size)]  # fmt: skip
        for i in members[: options.recorded]:
            plan_points_[i]["record"] = True
    return {
        "format": PLAN_FORMAT, "command": "simulate", "overrides": overrides,
        "options": {"shard_size": options.shard_size, "samples": options.samples,
                    "method": options.method, "sample_seed": options.sample_seed,
                    "record": options.recorded},
        "swept": swept, "sampled": [d.describe() for d in dims], "hydra": settings,
        "groups": list(groups.values()), "shards": shards, "points": plan_points_,
        "notes": notes,
    }  # fmt: skip


def _plain(o: Override, groups: set[str]) -> bool:
    """A plain ``key=value`` (or ``++key=value``: the same for a key the config has) of a
    config key: not a group choice, +, ~ or a package."""
    return (not (o.is_add() or o.is_delete()) and o.package is None
            and not o.is_hydra_override() and o.key_or_group not in groups
            and "/" not in o.key_or_group)  # fmt: skip


def _check_plan(plan: Any) -> None:
    """ValueError unless ``plan`` has the structure :func:`plan_points` writes (its shards'
    groups and points in range, every point's values a mapping)."""
    if not isinstance(plan, dict):
        raise ValueError("not a mapping")
    groups, shards, points = plan["groups"], plan["shards"], plan["points"]
    if not (isinstance(groups, list) and isinstance(shards, list) and isinstance(points, list)
            and isinstance(plan["swept"], list) and isinstance(plan["hydra"], list)
            and isinstance(plan["options"], dict)):  # fmt: skip
        raise ValueError("groups, shards, points, swept, hydra: lists; options: a mapping")
    for key in ("shard_size", "samples", "method", "sample_seed", "record"):
        plan["options"][key]  # noqa: B018 (present)
    for g in groups:
        if not (isinstance(g, dict) and isinstance(g["values"], dict)
                and isinstance(g["choices"], dict) and isinstance(g["structural"], list)
                and g["scenario"] in ("closed_loop", "turn_test")
                and isinstance(g["delay_steps"], int)):  # fmt: skip
            raise ValueError("a malformed group")
    for p in points:
        if not (isinstance(p, dict) and isinstance(p["set"], dict) and isinstance(p["shown"], dict)
                and isinstance(p["overrides"], list) and isinstance(p["group"], int)
                and 0 <= p["group"] < len(groups)):  # fmt: skip
            raise ValueError("a malformed point")
    for sh in shards:
        if not (
            isinstance(sh, dict)
            and isinstance(sh["group"], int)
            and 0 <= sh["group"] < len(groups)
            and isinstance(sh["points"], list)
            and all(isinstance(i, int) and 0 <= i < len(points) for i in sh["points"])
        ):
            raise ValueError("a malformed shard")  # fmt: skip


def read_plan(sweep_dir: Path) -> dict[str, Any]:
    """The plan of a batch sweep directory (UsageError when it is not one, or damaged)."""
    path = Path(sweep_dir) / PLAN
    try:
        plan = json.loads(path.read_text())
        if plan.get("format") != PLAN_FORMAT:
            raise ValueError(f"format {plan.get('format')!r}, not {PLAN_FORMAT}")
        _check_plan(plan)
    except FileNotFoundError:
        raise UsageError(f"{sweep_dir}: no {PLAN} there (not a batch sweep directory)") from None
    except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError, AttributeError) as exc:
        raise UsageError(f"{path}: unreadable or not a batch sweep's plan "
                         f"({type(exc).__name__})") from None  # fmt: skip
    return plan


# --- the command ----------------------------------------------------------------------------


def run(args: list[str], options: Options, *, resume: Path | None = None) -> int:
    """``ackermann sweep --batch``: plan, launch the shards, aggregate; the exit code."""
    start_output()
    try:
        overrides, flags, info_only = split_args(args)
        if flags or info_only:
            shown = " ".join(flags)
            raise UsageError(f"{shown}: not taken by a batch sweep (to see one point's "
                             f"configuration: ackermann simulate ... {shown})")  # fmt: skip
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
            write_json(sweep_dir / PLAN, plan)
            overrides = plan["hydra"]
    except UsageError as exc:
        print(f"ackermann sweep: {exc}", file=sys.stderr)
        return 2
    scenarios = {g.get("scenario") for g in plan["groups"]}
    kernels = {"closed_loop": "population", "turn_test": "turn tests"}
    say_if_first_run("sweep", tuple(kernels[s] for s in sorted(scenarios) if s in kernels))
    n_points, n_shards = len(plan["points"]), len(plan["shards"])
    if resume is None:
        method = plan["options"]["method"] if plan["options"]["samples"] else "grid"
        for note in plan["notes"][:5]:
            print(f"ackermann sweep: note: {note}", file=sys.stderr, flush=True)
        say(
            f"sweep --batch: {n_points} points ({method}) in {len(plan['groups'])} "
            f"group{'s' if len(plan['groups']) != 1 else ''}, {n_shards} "
            f"shard{'s' if n_shards != 1 else ''} of at most "
            f"{plan['options']['shard_size']} (checked in {planned:.1f} s) -> {sweep_dir}"
        )
        if plan["options"]["method"] == "sobol" and plan["options"]["samples"] & (
                plan["options"]["samples"] - 1):  # fmt: skip
            print("sweep --batch: note: Sobol' indices converge best with --samples a power of "
                  "2 (e.g. 512, 1024)", file=sys.stderr)  # fmt: skip
    else:
        dirs = job_dirs_by_number(sweep_dir)

        left = [k for k in range(n_shards) if not shard_finished(dirs.get(k), k)]
        points_left = sum(len(plan["shards"][k]["points"]) for k in left)
        say(f"sweep --batch: resuming: {len(left)} of {n_shards} shard"
            f"{'s' if n_shards != 1 else ''} unfinished ({points_left} of {n_points} points) "
            f"-> {sweep_dir}")  # fmt: skip
    hydra_dir = hydra_path(sweep_dir.resolve(), "hydra.sweep.dir")
    return launch(Launch(shard_task, SHARD_CONFIG, [f"shard=range(0,{n_shards})", *overrides],
                         overrides, sweep_dir, hydra_dir, resume is not None, n_shards,
                         "shards", n_points, "robots", lambda: shard_robots_done(sweep_dir)),
                  aggregate, report)  # fmt: skip


def _check_settings(settings: list[str]) -> None:
    """Hydra settings a batch sweep cannot take: its shard directories are its job numbers."""
    for o in settings:
        if override_key(o) in ("hydra.sweep.subdir", "hydra.job.chdir"):
            raise UsageError(f"{o}: not taken by a batch sweep (its shards' directories are "
                             "their job numbers, 0/ 1/ ..., and a shard reads the sweep's "
                             "plan from there)")  # fmt: skip


def _resumed_settings(plan: dict[str, Any], given: list[str], sweep_dir: Path) -> list[str]:
    """The recorded Hydra settings, with those given now (they win); a task override is
    refused (the recorded points are re-run as planned)."""
    task = [g for g in given if not override_key(g).startswith("hydra")]
    if task:
        raise UsageError(f"--resume {sweep_dir} runs the recorded points of its plan; besides "
                         f"it, pass only Hydra settings such as hydra/launcher=joblib (got "
                         f"{' '.join(task)})")  # fmt: skip
    if any(override_key(g) == "hydra.sweep.dir" for g in given):
        raise UsageError(f"--resume {sweep_dir}: the sweep directory is that one")
    replaced = {override_key(g) for g in given}
    return [s for s in plan["hydra"] if override_key(s) not in replaced] + given


def report(summary: dict[str, Any], sweep_dir: Path) -> int:
    """Print where the summary is and the points that failed; the exit code."""
    rows = summary["rows"]
    failed = [r for r in rows if r["status"] != "ok"]
    say(f"summary: {sweep_dir / 'summary.csv'}")
    if not failed:
        say(f"{len(rows)} of {len(rows)} points succeeded{outcomes_said(rows)}")
        return 0
    account = "; ".join(f"point {r['job']} {r['point']}: {r['reason']}" for r in failed[:5])
    more = f"; and {len(failed) - 5} more" if len(failed) > 5 else ""
    print(f"ackermann sweep: {len(rows) - len(failed)} of {len(rows)} points succeeded; "
          f"failed: {account}{more}", file=sys.stderr)  # fmt: skip
    return 1


# --- a shard (one Hydra job) ----------------------------------------------------------------


def shard_task(cfg: DictConfig) -> str:
    """One shard of a batch sweep: its points from the sweep's plan; never raises."""
    sweep_dir = Path(str(HydraConfig.get().sweep.dir))
    shard = int(cfg.shard)
    return sweep_job(lambda run_dir, _: run_shard(sweep_dir, shard, run_dir),
                     done=lambda run_dir: shard_finished(run_dir, shard))  # fmt: skip


def shard_finished(run_dir: Path | None, shard: int) -> bool:
    """A finished shard: its counts and a readable ``points.csv`` (what aggregate reads)."""
    return run_dir is not None and not _shard_rows(run_dir, shard)[1]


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

    def __init__(self, label: str, total: int, every: float | None = None,
                 out: Callable[[str], None] | None = None, record: Path | None = None,
                 clock: Callable[[], float] = time.perf_counter) -> None:  # fmt: skip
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


def in_slices(run: Callable[[int, int], Any], total: int, first: int, tick: Ticker,
              seconds: float = SLICE_SECONDS) -> list[Any]:  # fmt: skip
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

    from . import output  # noqa: PLC0415 (its figures: in the job)
    from .tasks import run_and_write  # noqa: PLC0415 (its figures: in the job)

    plan = read_plan(sweep_dir)
    if not 0 <= shard < len(plan["shards"]):
        raise UsageError(f"shard {shard}: the plan has shards 0..{len(plan['shards']) - 1}")
    entry = plan["shards"][shard]
    group = plan["groups"][entry["group"]]
    picked = group["choices"]
    rows: list[dict[str, Any]] = []
    built: list[tuple[int, dict[str, Any], build.SimulationSetup, dict[str, Any]]] = []
    for i in entry["points"]:
        point = plan["points"][i]
        row = {"job": i, "shard": shard, **point["shown"]}
        rows.append(row)
        if point.get("error"):  # it could not be built in the pre-flight either
            row.update(status="failed", reason=point["error"])
            continue
        values = with_values(group["values"], point["set"])
        try:
            ids = build.identifiers(values, picked, overrides=point["overrides"])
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
    if group["scenario"] == "closed_loop" and built:
        experiments = [setup.experiment for _, _, setup, _ in built]
        # in slices, so that progress shows and Ctrl-C (or a scheduler's SIGTERM) is seen
        # within seconds
        tick = Ticker(f"shard {shard}", len(experiments), record=run_dir / PROGRESS_FILE)
        parts = in_slices(lambda i, j: run_population(experiments[i:j]),  # type: ignore[arg-type]
                          len(experiments), min(SLICE, 32), tick)  # fmt: skip
        share = sum(p.sim_time for p in parts) / len(built)
        diverged_at = np.concatenate([p.diverged_at for p in parts])
        found = {
            name: np.concatenate([p.metrics[name] for p in parts]) for name in parts[0].metrics
        }
        columns = _closed_loop_columns()
        for b, (r, _, setup, ids) in enumerate(built):
            if not np.isnan(diverged_at[b]):
                rows[r].update(outcome="diverged", status="failed",
                               reason=f"diverged at t = {diverged_at[b]:.4g} s (a state turned "
                               "NaN or infinite)")  # fmt: skip
                continue  # (its metrics stay empty; late_last keeps its outcome at the end)
            metrics = {name: (share if name == "sim_time" else found[name][b].item())
                       for name in columns}  # fmt: skip
            rows[r].update({**output.metrics_row(metrics, ids), "status": "ok", "reason": ""})
            steps += int(round(setup.sim.duration / setup.sim.dt))
    elif built:
        setups = [setup for _, _, setup, _ in built]
        starts = np.vstack([build.start_state(s) for s in setups])
        tick = Ticker(f"shard {shard}", len(setups), record=run_dir / PROGRESS_FILE)
        slices = in_slices(
            lambda i, j: run_turn_tests([s.plant for s in setups[i:j]],
                                        [s.turn_test for s in setups[i:j]],  # type: ignore[misc]
                                        duration=setups[0].sim.duration, initial=starts[i:j]),
            len(setups), 4 * 32, tick)  # fmt: skip
        left = np.concatenate([t.radius_left for t in slices])
        right = np.concatenate([t.radius_right for t in slices])
        asymmetry = np.concatenate([t.radius_asymmetry for t in slices])
        diverged = np.concatenate([t.diverged for t in slices])
        for b, (r, _, setup, ids) in enumerate(built):
            if diverged[b]:
                rows[r].update(status="failed", reason="diverged (a state or a fitted turn "
                               "radius is not finite)")  # fmt: skip
                continue
            rows[r].update({"turn_radius_left": left[b].item(),
                            "turn_radius_right": right[b].item(),
                            "turn_radius_asymmetry": asymmetry[b].item(),
                            **ids, "status": "ok", "reason": ""})  # fmt: skip
            steps += 2 * int(round(setup.sim.duration / setup.sim.dt))
    elapsed = time.perf_counter() - start
    for r, point, setup, ids in built:  # the recorded points: simulate's files, run alone
        if point.get("record") and rows[r].get("status") == "ok":
            point_dir = run_dir / "points" / str(rows[r]["job"])
            try:
                run_and_write(setup, point_dir, ids)
            except OSError:  # a full or read-only disk: the shard's, not the point's
                raise
            except Exception as exc:  # noqa: BLE001 (its recorded run: this point fails alone)
                mark_failed(point_dir, f"{type(exc).__name__}: {exc}")
                rows[r].update(status="failed", reason=f"its recorded run (files in "
                               f"{point_dir}) failed: {type(exc).__name__}: {exc}")  # fmt: skip
                continue
            # its full config, where a run keeps it (`ackermann animate` reads it there)
            text = yaml.safe_dump(with_values(group["values"], point["set"]), sort_keys=False)

            def write_config(tmp: Path, text: str = text) -> None:
                tmp.write_text(text)

            write_atomic(point_dir / ".hydra" / "config.yaml", write_config)
            rows[r]["dir"] = str(point_dir)
    write_points(run_dir / "points.csv", rows, plan["swept"])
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
    numeric = {n for n in names if n not in swept and all(
        isinstance(r.get(n), (int, float)) and not isinstance(r.get(n), bool)
        for r in rows if n in r)}  # fmt: skip
    for r in rows:
        for n in names:
            v = r.get(n, "")
            table[n].append(float("nan") if (n in numeric and v == "") else v)
    write_csv(path, {n: (np.asarray(v, dtype=float) if n in numeric else [str(x) for x in v])
                     for n, v in table.items()})  # fmt: skip


# --- aggregate ------------------------------------------------------------------------------


def aggregate(sweep_dir: Path) -> dict[str, Any]:
    """Rebuild ``summary.csv``, the population figures and (Sobol) ``sensitivity.csv`` of a
    batch sweep from its plan and its shards' ``points.csv``."""
    sweep_dir = Path(sweep_dir)
    plan = read_plan(sweep_dir)
    swept = list(plan["swept"])
    dirs = job_dirs_by_number(sweep_dir)
    rows: list[dict[str, Any]] = []
    metric_names: list[str] = []
    for k, entry in enumerate(plan["shards"]):
        d = dirs.get(k)
        found, why = _shard_rows(d, k)
        timing = (d / JOB_TIME) if d is not None else None
        seconds = timing.read_text().strip() if timing is not None and timing.is_file() else ""
        by_point = {str(r.get("job")): r for r in found}
        for i in entry["points"]:
            point = plan["points"][i]
            row: dict[str, Any] | None = by_point.get(str(i))
            if row is None:
                row = {"job": str(i), "shard": str(k), **point["shown"], "status": "failed",
                       "reason": why or f"shard {k} has no row for it"}  # fmt: skip
            for name in row:
                if name not in metric_names and name not in swept and name not in (
                        "job", "shard", "status", "reason", "dir"):  # fmt: skip
                    metric_names.append(name)
            row["job_seconds"] = seconds
            # a recorded point's files (<shard>/points/<point>/, wherever the sweep directory
            # lies now), else its shard's; relative to the sweep directory
            here = (d / "points" / str(row["job"]) if row.get("dir") else d) if d else None
            row["dir"] = relative_dir(here, sweep_dir) if here is not None else ""
            row["point"] = " ".join(f"{key}={point['shown'].get(key, '')}" for key in swept)
            rows.append(row)
    rows.sort(key=lambda r: int(r["job"]))
    columns = late_last(["job", "shard", *swept, *metric_names, "status", "reason", "dir",
                         "job_seconds"])  # fmt: skip
    try:
        write_csv(
            sweep_dir / "summary.csv", {c: [str(r.get(c, "")) for r in rows] for c in columns}
        )
    except OSError as exc:  # a full or read-only disk: the shards' own files are intact
        raise UsageError(f"summary.csv: {disk_error(exc, exc.filename or sweep_dir)} (the "
                         "shards' files are intact: `ackermann sweep --aggregate` rebuilds "
                         "it)") from None  # fmt: skip
    summary = {"rows": rows, "swept": swept, "metrics": metric_names, "plan": plan}
    try:
        if plan["options"]["method"] == "sobol" and plan["options"]["samples"]:
            try:
                sensitivity(sweep_dir, summary)
            except UsageError as exc:  # no SALib here: the summary and figures still come
                print(f"ackermann sweep: note: no sensitivity.csv: {exc}", file=sys.stderr)
        written = (figures.population_figures(sweep_dir, summary)
                   if any(r["status"] == "ok" for r in rows) else [])  # fmt: skip
        # the figures of an earlier aggregation that this one did not draw
        figures.remove_stale_figures(sweep_dir, list(figures.POPULATION_STEMS), written)
    except OSError as exc:  # a full disk: the summary is written, the rest is not
        raise UsageError(f"summary.csv is complete, but the figures and sensitivity are not: "
                         f"{disk_error(exc, exc.filename or sweep_dir)}") from None  # fmt: skip
    return summary


def _shard_rows(d: Path | None, shard: int) -> tuple[list[dict[str, str]], str]:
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
    if any(None in r or None in r.values() or "job" not in r or "status" not in r
           for r in found):  # fmt: skip
        return [], f"shard {shard}: garbled points.csv (rows of other widths than its header)"
    return found, ""


def sensitivity(sweep_dir: Path, summary: dict[str, Any]) -> None:
    """First-order and total Sobol indices (SALib) of every numeric metric with respect to
    the sampled keys, with their 95 % confidence half-widths: ``sensitivity.csv`` and a
    figure. A metric with a failed point (no value) gets none, and says why."""
    require_salib()
    plan = summary["plan"]
    rows = summary["rows"]
    metrics: dict[str, list[float | None]] = {}
    for metric in summary["metrics"]:
        if metric in build.IDENTIFIER_KEYS or metric == "sim_time":
            continue
        values = [_value(r.get(metric, "")) if r["status"] == "ok" else None for r in rows]
        if any(v is not None for v in values):
            metrics[metric] = values
    # the draw's seed seeds the bootstrap: the same sweep always gives the same half-widths
    table = sensitivity_table([d["key"] for d in plan["sampled"]], metrics,
                              int(plan["options"]["samples"]),
                              int(plan["options"]["sample_seed"]))  # fmt: skip
    write_csv(sweep_dir / "sensitivity.csv", table)
    summary["sensitivity"] = table
    if any(math.isfinite(v) for v in table["ST"]):
        figures.save(figures.sensitivity_figure(table), sweep_dir / "sensitivity")


def _value(cell: Any) -> float | None:
    """A summary cell as a number (True/False as 1/0); None where there is none."""
    if cell in ("True", "False", True, False):
        return float(cell in ("True", True))
    return as_number(cell)
