"""The plan of ``ackermann sweep --batch`` as a file: ``batch.json``'s types (``Plan``,
``Group``, ``Shard``, ``PlanPoint``, the sweep's ``Options``), written by ``to_json`` and read
back with its structure checked (``Plan.from_json``, :func:`read_plan`). How the plan is made
is :mod:`ackermann.cli.plan`."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ackermann.core.params import ParameterError
from ackermann.core.study import (
    check_method,
)

from .errors import UsageError

# the scenario kinds a plan's group may hold (ackermann.conf.assembly.SCENARIO_KINDS, tested)
SCENARIOS = (
    "closed_loop",
    "turn_test",
    "step_steer",
    "sine_with_dwell",
    "constant_radius",
    "double_lane_change",
    "identification",  # refused by the plan: one robot a job
)

PLAN = "batch.json"
PLAN_FORMAT = 1
DEFAULT_SHARD_SIZE = 1024
MAX_POINTS = 1_000_000  # the pre-flight builds each (~0.5 ms) and the plan keeps each (~300 B)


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


def _need(ok: bool, what: str) -> None:
    if not ok:
        raise ValueError(what)


@dataclass(frozen=True)
class Group:
    """Points that share one compiled batch: their structural overrides and steering dead
    time (``delay_steps``; -1: points that could not be built, never run), the resolved
    config they share (``values``), its group choices and the scenario kind."""

    id: int
    structural: list[str]
    delay_steps: int
    values: dict[str, Any]
    choices: dict[str, Any]
    scenario: str

    @classmethod
    def from_json(cls, d: Any) -> Group:
        _need(isinstance(d, dict), "a group is not a mapping")
        group = cls(
            d["id"], d["structural"], d["delay_steps"], d["values"], d["choices"], d["scenario"]
        )
        _need(
            isinstance(group.id, int)
            and isinstance(group.structural, list)
            and isinstance(group.delay_steps, int)
            and isinstance(group.values, dict)
            and isinstance(group.choices, dict)
            and group.scenario in SCENARIOS,
            "a malformed group",
        )
        return group


@dataclass(frozen=True)
class PlanPoint:
    """One point: its group, its batch values (``set``, typed), its swept keys as given
    (``shown``), its overrides; ``error`` where it could not be built, ``record`` where its
    files are written."""

    group: int
    set: dict[str, Any]
    shown: dict[str, Any]
    overrides: list[str]
    error: str | None = None
    record: bool = False

    @classmethod
    def from_json(cls, d: Any, groups: int) -> PlanPoint:
        _need(isinstance(d, dict), "a point is not a mapping")
        point = cls(
            d["group"], d["set"], d["shown"], d["overrides"], d.get("error"), d.get("record", False)
        )
        _need(
            isinstance(point.set, dict)
            and isinstance(point.shown, dict)
            and isinstance(point.overrides, list)
            and isinstance(point.group, int)
            and 0 <= point.group < groups
            and (point.error is None or isinstance(point.error, str))
            and isinstance(point.record, bool),
            "a malformed point",
        )
        return point

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "group": self.group,
            "set": self.set,
            "shown": self.shown,
            "overrides": self.overrides,
        }
        if self.error is not None:
            out["error"] = self.error
        if self.record:
            out["record"] = True
        return out


@dataclass(frozen=True)
class Shard:
    """One Hydra job of the sweep: points of one group, by number."""

    group: int
    points: list[int]

    @classmethod
    def from_json(cls, d: Any, groups: int, points: int) -> Shard:
        _need(isinstance(d, dict), "a shard is not a mapping")
        shard = cls(d["group"], d["points"])
        _need(
            isinstance(shard.group, int)
            and 0 <= shard.group < groups
            and isinstance(shard.points, list)
            and all(isinstance(i, int) and 0 <= i < points for i in shard.points),
            "a malformed shard",
        )
        return shard


@dataclass(frozen=True)
class Plan:
    """What ``batch.json`` holds: the command's overrides, the options, the swept keys and
    sampled dimensions, the Hydra settings, the groups, shards and points, and the notes said
    before the run."""

    overrides: list[str]
    options: Options  # ``record``: the points recorded per group, as resolved
    swept: list[str]
    sampled: list[dict[str, Any]]
    hydra: list[str]
    groups: list[Group]
    shards: list[Shard]
    points: list[PlanPoint]
    notes: list[str]
    command: str = "simulate"

    @property
    def method(self) -> str:
        """How the points came: ``grid``, or the sampling method."""
        return self.options.method if self.options.samples else "grid"

    def to_json(self) -> dict[str, Any]:
        """The plan as ``batch.json`` writes it (format ``PLAN_FORMAT``)."""
        return {
            "format": PLAN_FORMAT,
            "command": self.command,
            "overrides": self.overrides,
            "options": {
                "shard_size": self.options.shard_size,
                "samples": self.options.samples,
                "method": self.options.method,
                "sample_seed": self.options.sample_seed,
                "record": self.options.recorded,
            },
            "swept": self.swept,
            "sampled": self.sampled,
            "hydra": self.hydra,
            "groups": [dataclasses.asdict(g) for g in self.groups],
            "shards": [dataclasses.asdict(s) for s in self.shards],
            "points": [p.to_json() for p in self.points],
            "notes": self.notes,
        }

    @classmethod
    def from_json(cls, d: Any) -> Plan:
        """The plan of a ``batch.json`` (ValueError, KeyError or TypeError unless it has the
        structure :meth:`to_json` writes: shards' groups and points in range, every point's
        values a mapping)."""
        _need(isinstance(d, dict), "not a mapping")
        _need(d.get("format") == PLAN_FORMAT, f"format {d.get('format')!r}, not {PLAN_FORMAT}")
        o = d["options"]
        _need(isinstance(o, dict), "options: not a mapping")
        options = Options(o["shard_size"], o["samples"], o["method"], o["sample_seed"], o["record"])
        for key in ("groups", "shards", "points", "swept", "hydra", "overrides"):
            _need(isinstance(d[key], list), f"{key}: not a list")
        groups = [Group.from_json(g) for g in d["groups"]]
        points = [PlanPoint.from_json(p, len(groups)) for p in d["points"]]
        return cls(
            overrides=d["overrides"],
            options=options,
            swept=d["swept"],
            sampled=list(d.get("sampled", [])),
            hydra=d["hydra"],
            groups=groups,
            shards=[Shard.from_json(s, len(groups), len(points)) for s in d["shards"]],
            points=points,
            notes=list(d.get("notes", [])),
            command=str(d.get("command", "simulate")),
        )


def read_plan(sweep_dir: Path) -> Plan:
    """The plan of a batch sweep directory (UsageError when it is not one, or damaged)."""
    path = Path(sweep_dir) / PLAN
    try:
        plan = Plan.from_json(json.loads(path.read_text()))
    except FileNotFoundError:
        raise UsageError(f"{sweep_dir}: no {PLAN} there (not a batch sweep directory)") from None
    except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError, AttributeError) as exc:
        raise UsageError(
            f"{path}: unreadable or not a batch sweep's plan ({type(exc).__name__})"
        ) from None
    return plan
