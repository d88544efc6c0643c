"""The plan of ``ackermann sweep --batch`` (``batch.json``): its points, Hydra's grid of
the overrides or drawn from their ``interval(a, b)`` / ``choice(...)`` values by a design of
:mod:`ackermann.core.study`, each built and checked as ``ackermann simulate`` would, grouped
by what a compiled batch must share (:func:`ackermann.core.study.batches`) and cut into
shards. A shard job reads the plan alone (:mod:`ackermann.cli.shard`).
"""

from __future__ import annotations

import copy
import json
import re
from dataclasses import dataclass
from typing import Any

from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.core.override_parser.types import (
    ChoiceSweep,
    IntervalSweep,
    Override,
    RangeSweep,
    ValueType,
)
from omegaconf import DictConfig, OmegaConf, open_dict
from omegaconf.errors import OmegaConfBaseException

from ackermann.conf import assembly as build
from ackermann.conf import values as config_values
from ackermann.core.params import ParameterError
from ackermann.core.study import (
    Dimension,
    batches,
    draw,
    points_drawn,
    shards_of,
)

from . import commands
from .batch_plan import MAX_POINTS, PLAN_FORMAT, Options, Plan
from .errors import UsageError
from .multirun import (
    SeedUse,
    expand,
    parse_override,
)
from .runner import (
    composing,
    describe_composition_error,
    override_key,
)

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
            return Dimension.interval(
                key, low, high, integer=integer, log="log" in value.tags, prefix=prefix
            )
        if isinstance(value, RangeSweep):
            return Dimension.choice(key, tuple(override.sweep_iterator()), prefix=prefix)
        if isinstance(value, ChoiceSweep):
            return Dimension.choice(key, tuple(value.list), prefix=prefix)
    except ParameterError as exc:
        raise UsageError(f"{text}: {exc.detail}") from None
    raise UsageError(
        f"{text}: --samples draws from interval(a, b) and choice(...) values "
        "(glob(...) is not sampled)"
    )


SENSITIVITY_EXTRA = (
    "pip install 'ackermann-runner[sensitivity]' (in a clone: .venv/bin/pip "
    "install -e '.[sensitivity]')"
)


def require_salib() -> None:
    """UsageError (one line) if SALib, which only ``--method sobol`` needs, is not installed
    (it brings pandas: the base install leaves both out)."""
    import importlib.util  # noqa: PLC0415 (only for --method sobol)

    if importlib.util.find_spec("SALib") is None:
        raise UsageError(
            f"--method sobol needs SALib, which the base install leaves out: {SENSITIVITY_EXTRA}"
        )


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


@dataclass
class Point:
    """One point of the plan: the overrides of its swept keys (as text), split into the
    structural ones and the batch values (typed)."""

    overrides: list[str]
    structural: tuple[str, ...]
    values: dict[str, Any]


def points_of(
    overrides: list[str], options: Options
) -> tuple[list[list[str]], list[str], list[Dimension]]:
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
    dims = [
        dimension(o, text)
        for o, text in zip(parsed, overrides, strict=True)
        if o.is_sweep_override()
    ]
    if not dims:
        raise UsageError(
            "--samples draws from interval(a, b) or choice(...) values: give at "
            "least one, e.g. friction='interval(0.1,0.9)'"
        )
    keys = [d.key for d in dims]
    if len(set(keys)) != len(keys):
        raise UsageError(f"a key is sampled twice: {' '.join(keys)}")
    count = options.samples or 0
    total = points_drawn(count, len(dims), options.method)
    if total > MAX_POINTS:
        raise UsageError(f"--samples {count} gives {total} points (at most {MAX_POINTS})")
    if options.method == "sobol":
        require_salib()  # one line naming the extra, before core imports it
    drawn = draw(dims, count, options.method, options.sample_seed)
    points = [
        fixed + [f"{d.prefix}{d.key}={format_value(v)}" for d, v in zip(dims, row, strict=True)]
        for row in drawn
    ]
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
        self.kinds: dict[str, str | None] = {}

    def _numeric(self, key: str) -> str | None:
        """How the schema types a number at ``key``: "float" (a float node: 1 -> 1.0),
        "plain" (untyped: kept as given) or None (anything else: typed the slow way)."""
        if key not in self.kinds:
            kind = None
            try:
                OmegaConf.update(self.scratch, key, 1, merge=True)
                one = OmegaConf.select(self.scratch, key, throw_on_missing=True)
                OmegaConf.update(self.scratch, key, 0.5, merge=True)
                half = OmegaConf.select(self.scratch, key, throw_on_missing=True)
                if type(one) is float and type(half) is float and (one, half) == (1.0, 0.5):
                    kind = "float"
                elif type(one) is int and type(half) is float and (one, half) == (1, 0.5):
                    kind = "plain"
            except OmegaConfBaseException:
                pass
            self.kinds[key] = kind
        return self.kinds[key]

    def __call__(self, override: str, parsed: Override) -> Any:
        if len(self.seen) > 100_000:  # drawn values are all distinct: memory bounded
            self.seen.clear()
        given = parsed.value()
        if isinstance(given, int | float) and not isinstance(given, bool):
            kind = self._numeric(parsed.key_or_group)  # a drawn number: typed at once
            if kind is not None and parsed.value_type == ValueType.ELEMENT:
                return float(given) if kind == "float" else given
        if override not in self.seen:
            key = parsed.key_or_group
            try:
                OmegaConf.update(self.scratch, key, parsed.value(), merge=True)
                value = OmegaConf.select(self.scratch, key, throw_on_missing=True)
                if OmegaConf.is_config(value):
                    value = OmegaConf.to_container(value, resolve=True)
            except OmegaConfBaseException as exc:
                raise UsageError(
                    describe_composition_error(exc, [override], self.config_name)
                ) from exc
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


def plan_points(config_name: str, overrides: list[str], options: Options) -> Plan:
    """The plan of a batch sweep (what ``batch.json`` holds): every point built and checked;
    a bad one raises UsageError naming it."""
    task = [o for o in overrides if not override_key(o).startswith("hydra")]
    settings = [o for o in overrides if o not in task]
    for o in task:
        if "${" in o:  # resolved with its group's values, before a point's are set
            raise UsageError(
                f"{o}: an interpolation is not taken by --batch (a point's batch "
                "values are set after its group's config is resolved); give the "
                "value itself, or sweep without --batch"
            )
    points, swept, dims = points_of(task, options)
    if not swept and not points[1:]:
        raise UsageError(
            "nothing to sweep: give a key several values, e.g. "
            "friction=0.2,0.8, or draw points with --samples N "
            "friction='interval(0.1,0.9)'"
        )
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
            shown = {override_key(p): p.split("=", 1)[1] for p in point if override_key(p) in swept}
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
                    bases[structural] = (
                        config_values.values_of(cfg),
                        dict(cfg.hydra.runtime.choices),
                        Typist(cfg, config_name),
                    )
                values, picked, typist = bases[structural]
                typed = {override_key(p): typist(p, parsed_once[p]) for p in batch}
                try:
                    setup = build.build_simulation(
                        with_values(values, typed), plan=False, picked=picked
                    )
                except UsageError:
                    raise
                except Exception as exc:  # noqa: BLE001 (not the input's fault: the point fails alone)
                    error = f"{type(exc).__name__}: {exc}"
                    alone = (structural, -1)  # a group of its own, never run: see run_shard
                    if alone not in groups:
                        groups[alone] = {
                            "id": len(groups),
                            "structural": list(structural),
                            "delay_steps": -1,
                            "values": values,
                            "choices": picked,
                            "scenario": "closed_loop",
                            "points": [],
                        }
                    groups[alone]["points"].append(i)
                    seed_use.see(None)
                    plan_points_.append(
                        {
                            "group": groups[alone]["id"],
                            "set": typed,
                            "shown": shown,
                            "overrides": list(point),
                            "error": error,
                        }
                    )
                    continue
            except UsageError as exc:
                shown_text = " ".join(f"{k}={v}" for k, v in shown.items()) or " ".join(point)
                raise UsageError(f"sweep point {i} ({shown_text}): {exc}") from exc
            if setup.scenario_kind == "identification":
                raise UsageError(
                    "scenario=identification records one robot's log a job: sweep it "
                    "without --batch (ackermann sweep ... scenario=identification)"
                )
            seed_use.see(setup)
            for note in setup.notes:
                if note not in notes:
                    notes.append(note)
            if (
                setup.plant.kind == "kinematic"
                and "friction" in typed
                and not any(n.startswith("friction") for n in notes)
            ):
                notes.append(build.kinematic_friction_note(setup))
            key = (structural, setup.plant.delay_steps)
            if key not in groups:
                groups[key] = {
                    "id": len(groups),
                    "structural": list(structural),
                    "delay_steps": setup.plant.delay_steps,
                    "values": values,
                    "choices": picked,
                    "scenario": setup.scenario_kind,
                    "points": [],
                }
            group = groups[key]
            group["points"].append(i)
            plan_points_.append(
                {"group": group["id"], "set": typed, "shown": shown, "overrides": list(point)}
            )
    if seed_note := seed_use.note(swept):  # first: at most 5 notes are shown
        notes.insert(0, seed_note)
    shards = []
    for group in groups.values():
        members = group.pop("points")
        shards += [
            {"group": group["id"], "points": shard}
            for shard in shards_of(members, options.shard_size)
        ]
        for i in members[: options.recorded]:
            plan_points_[i]["record"] = True
    return Plan.from_json(
        {
            "format": PLAN_FORMAT,
            "command": "simulate",
            "overrides": overrides,
            "options": {
                "shard_size": options.shard_size,
                "samples": options.samples,
                "method": options.method,
                "sample_seed": options.sample_seed,
                "record": options.recorded,
            },
            "swept": swept,
            "sampled": [d.describe() for d in dims],
            "hydra": settings,
            "groups": list(groups.values()),
            "shards": shards,
            "points": plan_points_,
            "notes": notes,
        }
    )


def _plain(o: Override, groups: set[str]) -> bool:
    """A plain ``key=value`` (or ``++key=value``: the same for a key the config has) of a
    config key: not a group choice, +, ~ or a package."""
    return (
        not (o.is_add() or o.is_delete())
        and o.package is None
        and not o.is_hydra_override()
        and o.key_or_group not in groups
        and "/" not in o.key_or_group
    )
