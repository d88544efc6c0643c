"""What an ``ackermann tune`` study searches and scores on: its options, the searched keys
(``--search KEY=SPEC``, each a :class:`~ackermann.core.study.Dimension` and its Optuna
distribution), and the population of robots it draws and evaluates as compiled batches.
The command, its files and the Optuna study are :mod:`ackermann.cli.tune`."""

from __future__ import annotations

import importlib.util
import inspect
import math
import re
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np
from hydra.core.override_parser.overrides_parser import OverridesParser

from ackermann.conf import assembly as build
from ackermann.core.compensation import CompensationSettings, ResidualSettings
from ackermann.core.controller import ControllerGains
from ackermann.core.evaluation import METRICS
from ackermann.core.experiment import MapSpec, SimSettings
from ackermann.core.measurement import SensorNoise
from ackermann.core.params import AsymmetryParams, ParameterError, RobotParams, SurfaceParams
from ackermann.core.planner import PlannerParams
from ackermann.core.plant import PlantSettings
from ackermann.core.population import run_population
from ackermann.core.scenarios import ClosedLoop
from ackermann.core.study import Dimension
from ackermann.core.tuning import FAILED_OUTCOMES, check_statistic, objective, penalized

from .batch_plan import Options as BatchOptions
from .errors import UsageError
from .multirun import parse_override
from .plan import dimension, plan_points, with_values

MAX_ROBOTS = 100_000
MAX_TRIALS = 100_000
SEED_RANGE = "int(interval(0,2147483647))"  # each robot's own seed, when none is given
DIRECTIONS = ("minimize", "maximize")
REPLANNED = ("planner", "sim", "obstacles")  # groups whose keys change a course's reference
CLOSED_LOOPS_ONLY = (
    "tune runs closed loops on the course (its metrics are theirs): scenario=closed_loop only "
    "(the turn test and the standard manoeuvres are not taken)"
)
TUNE_EXTRA = "pip install 'ackermann-runner[tune]' (in a clone: .venv/bin/pip install -e '.[tune]')"
# the core dataclass of each group, whose field comments give the searched keys' units
GROUP_CLASSES: dict[str, type] = {
    "robot": RobotParams,
    "asymmetry": AsymmetryParams,
    "surface": SurfaceParams,
    "planner": PlannerParams,
    "controller": ControllerGains,
    "sim": SimSettings,
    "compensation": CompensationSettings,
    "residual": ResidualSettings,
    "sensors": SensorNoise,
    "plant": PlantSettings,
    "scenario": ClosedLoop,
    "obstacles": MapSpec,
}


def require_optuna() -> None:
    """UsageError (one line) if Optuna, which only ``ackermann tune`` needs, is not installed."""
    if importlib.util.find_spec("optuna") is None:
        raise UsageError(f"tune needs Optuna, which the base install leaves out: {TUNE_EXTRA}")


# --- options ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Options:
    """The command-line options of ``ackermann tune`` (None: not given)."""

    search: tuple[str, ...] = ()
    trials: int | None = None
    robots: int | None = None
    holdout: int | None = None
    seed: int | None = None
    holdout_seed: int | None = None
    metric: str | None = None
    statistic: str | None = None
    direction: str | None = None
    penalty: float | None = None


DEFAULTS = Options(
    trials=50,
    robots=64,
    holdout=200,
    seed=0,
    metric="rms_error_steady",
    statistic="mean",
    direction="minimize",
)
PENALTY = {"minimize": 1.0, "maximize": -1.0}  # the default penalty: worse than any robot that
# tracks (1 m of tracking error; for a metric maximized, e.g. min_clearance, -1)
RECORDED = (
    "robots",
    "holdout",
    "seed",
    "holdout_seed",
    "metric",
    "statistic",
    "direction",
    "penalty",
)  # what a resumed study keeps


def resolved(given: Options, base: Options = DEFAULTS) -> Options:
    """``given``'s values, ``base``'s where not given; the held-out seed defaults to seed + 1."""
    values = {
        k: (v if v is not None else getattr(base, k))
        for k, v in asdict(given).items()
        if k != "search"
    }
    out = replace(base, **values, search=given.search or base.search)
    if out.holdout_seed is None:
        out = replace(out, holdout_seed=int(out.seed or 0) + 1)
    if out.penalty is None:
        out = replace(out, penalty=PENALTY.get(str(out.direction), 1.0))
    return out


def check_options(o: Options) -> None:
    """One-line UsageErrors for option values out of range."""
    assert o.trials is not None and o.robots is not None and o.holdout is not None
    if not 1 <= o.trials <= MAX_TRIALS:
        raise UsageError(f"--trials must be in [1, {MAX_TRIALS}] (got {o.trials})")
    if not 1 <= o.robots <= MAX_ROBOTS:
        raise UsageError(f"--robots must be in [1, {MAX_ROBOTS}] (got {o.robots})")
    if not 1 <= o.holdout <= MAX_ROBOTS:
        raise UsageError(f"--holdout must be in [1, {MAX_ROBOTS}] (got {o.holdout})")
    for name, value in (("--seed", o.seed), ("--holdout-seed", o.holdout_seed)):
        if value is None or not 0 <= value < 2**63:
            raise UsageError(f"{name} must be an integer in [0, 2^63 - 1] (got {value})")
    if o.holdout_seed == o.seed:
        raise UsageError(
            f"--holdout-seed must differ from --seed ({o.seed}): the held-out "
            "robots would be the training robots"
        )
    if o.metric not in METRICS:
        raise UsageError(
            f"--metric must be a metric column of metrics.csv: "
            f"{', '.join(METRICS)} (got {o.metric!r})"
        )
    try:
        check_statistic(str(o.statistic))
    except ParameterError as exc:
        raise UsageError(f"--{exc}") from None
    if o.direction not in DIRECTIONS:
        raise UsageError(f"--direction must be minimize or maximize (got {o.direction!r})")
    if o.penalty is None or not math.isfinite(o.penalty):
        raise UsageError(f"--penalty must be a finite number (got {o.penalty})")


# --- the search space ------------------------------------------------------------------------


@dataclass(frozen=True)
class Searched:
    """One searched key: its range (a :class:`~ackermann.core.study.Dimension`), as given."""

    text: str  # KEY=SPEC as given
    dim: Dimension
    whole: bool  # the key holds whole numbers (else floats)

    @property
    def key(self) -> str:
        return self.dim.key

    @property
    def group(self) -> str:
        return self.dim.key.split(".", 1)[0]

    def typed(self, value: Any) -> Any:
        """A proposed value as the config holds it (a float key gets a float)."""
        return int(value) if self.whole else float(value)

    def bounds(self) -> list[Any]:
        """The values to check before any trial: the interval's ends, or every option."""
        return list(self.dim.options) if self.dim.is_choice else [self.dim.low, self.dim.high]

    def distribution(self) -> Any:
        """Optuna's distribution of the key."""
        import optuna  # noqa: PLC0415 (Optuna: an extra, only for tune)

        d = self.dim
        if d.is_choice:
            return optuna.distributions.CategoricalDistribution(list(d.options))
        if d.integer:
            return optuna.distributions.IntDistribution(int(d.low), int(d.high), log=d.log)
        return optuna.distributions.FloatDistribution(float(d.low), float(d.high), log=d.log)


def _number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _lookup(node: Any, group: str, name: str, where: str) -> Any:
    """The value at ``name`` (dotted, e.g. ``params.lookahead_time``) in a group's values;
    UsageError naming the level where it is unknown."""
    path = group
    for part in name.split("."):
        if not isinstance(node, dict) or part not in node:
            keys = ", ".join(node) if isinstance(node, dict) else "none"
            raise UsageError(f"{where}: unknown key '{part}'; keys in {path}: {keys}")
        node, path = node[part], f"{path}.{part}"
    return node


def value_at(base: dict[str, Any], key: str) -> Any:
    """The value of ``key`` (``GROUP.KEY``, or deeper: ``controller.params.gain``) in a
    config's plain values."""
    node: Any = base
    for part in key.split("."):
        node = node[part]
    return node


def parse_search(
    texts: tuple[str, ...], base: dict[str, Any], groups: set[str], given: set[str], drawn: set[str]
) -> list[Searched]:
    """The searched keys of ``--search KEY=SPEC`` options (UsageError, one line, naming the
    option, for a key that is unknown, not a number, given twice or also set, and for an
    empty or malformed range). ``base``: the config's plain values; ``groups``: its config
    groups; ``given``: the keys and groups the overrides set; ``drawn``: those drawn."""
    if not texts:
        raise UsageError(
            "nothing to tune: give the searched keys with --search KEY=SPEC, e.g. "
            "--search controller.kp='interval(0.5,4)'"
        )
    parser = OverridesParser.create()
    out: list[Searched] = []
    for text in texts:
        where = f"--search {text}"
        if "=" not in text:
            raise UsageError(f"{where}: give KEY=SPEC, e.g. controller.kp='interval(0.5,4)'")
        try:
            o = parse_override(parser, text)
        except UsageError as exc:
            raise UsageError(f"{where}: {exc}") from None
        key = o.key_or_group
        group, _, name = key.partition(".")
        if o.is_add() or o.is_delete() or o.package is not None or o.is_hydra_override():
            raise UsageError(f"{where}: give a plain GROUP.KEY=SPEC (no +, ~, @ or hydra keys)")
        if group not in groups or group == "hydra" or not name:
            names = ", ".join(sorted(groups - {"hydra"}))
            raise UsageError(
                f"{where}: {key} is not a key of a config group; searched keys "
                f"are GROUP.KEY or GROUP.KEY.KEY (groups: {names})"
            )
        default = _lookup(base.get(group, {}), group, name, where)
        if not _number(default):
            raise UsageError(
                f"{where}: {key} is not a number (it holds {default!r}); only "
                "numeric keys are searched"
            )
        if not o.is_sweep_override():
            raise UsageError(
                f"{where}: give a range: interval(a,b), tag(log,interval(a,b)), "
                "int(interval(a,b)) or choice(a,b,...)"
            )
        try:
            dim = dimension(o, text)
        except UsageError as exc:
            raise UsageError(f"--search {exc}") from None
        whole = isinstance(default, int)
        if dim.is_choice:
            bad = [v for v in dim.options if not _number(v) or (whole and isinstance(v, float))]
            if bad:
                kind = "whole numbers" if whole else "numbers"
                raise UsageError(f"{where}: {key} takes {kind}; {bad[0]!r} is not one")
        elif whole and not dim.integer:
            raise UsageError(
                f"{where}: {key} holds whole numbers: search it with "
                "int(interval(a,b)) or a choice of whole numbers"
            )
        if key in given:
            raise UsageError(
                f"{where}: {key} is also set by an override; a key is either "
                "searched or set (drawn or fixed)"
            )
        if group in drawn:
            raise UsageError(
                f"{where}: the {group} group is drawn by the population; a "
                "searched key's group is the same for every robot"
            )
        if any(s.key == key for s in out):
            raise UsageError(f"{where}: {key} is searched twice")
        out.append(Searched(text, dim, whole))
    return out


def unit_of(key: str) -> str:
    """A searched key's unit, from its field's comment in the core dataclass (``[1/s^2]``);
    ``-`` where it has none (shares, counts)."""
    group, _, name = key.partition(".")
    cls = GROUP_CLASSES.get(group)
    if cls is None:
        return "-"
    try:
        source = inspect.getsource(cls)
    except (OSError, TypeError):
        return "-"
    found = re.search(rf"^\s*{re.escape(name)}\s*:[^#\n]*#\s*\[([^\]]+)\]", source, re.M)
    return found.group(1) if found else "-"


# --- a drawn population ----------------------------------------------------------------------


@dataclass
class Robots:
    """A drawn population, built and its courses planned: per course group (values,
    config-group choices, robot indices), each robot's drawn values and why a robot cannot
    run at all (it counts with the penalty in every evaluation)."""

    groups: list[tuple[dict[str, Any], dict[str, Any], list[int]]]
    sets: list[dict[str, Any]]
    shown: list[dict[str, Any]]
    broken: dict[int, str]
    drawn: list[str]  # the population's keys


def draw_population(
    overrides: list[str], settings: list[str], count: int, seed: int, label: str
) -> Robots:
    """``count`` robots drawn with ``seed`` from the population overrides, each built and its
    course planned (once: later evaluations reuse the reference)."""
    options = BatchOptions(shard_size=MAX_ROBOTS, samples=count, method="random", sample_seed=seed)
    try:
        plan = plan_points("simulate", [*overrides, *settings], options)
    except UsageError as exc:
        raise UsageError(str(exc).replace("sweep point", f"{label} robot", 1)) from None
    if any(g.scenario != "closed_loop" for g in plan.groups):
        raise UsageError(CLOSED_LOOPS_ONLY)
    sets = [p.set for p in plan.points]
    shown = [p.shown for p in plan.points]
    broken = {i: str(p.error) for i, p in enumerate(plan.points) if p.error}
    groups = []
    for g in plan.groups:
        points = [i for i, p in enumerate(plan.points) if p.group == g.id]
        # each course planned now (the planner's cache keeps its reference for the trials)
        for i in (i for i in points if i not in broken):
            try:
                build.build_simulation(with_values(g.values, sets[i]), picked=g.choices)
            except Exception as exc:  # noqa: BLE001 (its course or build: this robot fails alone)
                broken[i] = (
                    str(exc) if isinstance(exc, UsageError) else (f"{type(exc).__name__}: {exc}")
                )
        groups.append((g.values, g.choices, points))
    return Robots(groups, sets, shown, broken, list(plan.swept))


@dataclass(frozen=True)
class Evaluation:
    """One configuration on a population: per robot its metrics, outcome and objective value
    (the penalty in), and the objective."""

    metrics: dict[str, np.ndarray]
    outcome: list[str]
    values: np.ndarray
    failed: np.ndarray
    reasons: dict[int, str]
    objective: float

    def count(self, outcome: str) -> int:
        return sum(1 for o in self.outcome if o == outcome)


def evaluate(robots: Robots, searched: dict[str, Any], o: Options) -> Evaluation:
    """The robots with the ``searched`` values set, run as one compiled population per course."""
    n = len(robots.sets)
    metrics = {m: np.full(n, np.nan) for m in METRICS}
    outcome = ["not run"] * n
    reasons = dict(robots.broken)
    for i in robots.broken:
        outcome[i] = "not built"
    for values, picked, members in robots.groups:
        experiments, index = [], []
        for i in members:
            if i in robots.broken:
                continue
            try:
                setup = build.build_simulation(
                    with_values(values, {**robots.sets[i], **searched}), picked=picked
                )
            except Exception as exc:  # noqa: BLE001 (these values on this robot: it fails alone)
                reasons[i] = (
                    str(exc) if isinstance(exc, UsageError) else (f"{type(exc).__name__}: {exc}")
                )
                outcome[i] = "not built"
                continue
            experiments.append(setup.experiment)
            index.append(i)
        if not experiments:
            continue
        population = run_population(experiments)  # type: ignore[arg-type]
        for j, i in enumerate(index):
            for m in METRICS:
                metrics[m][i] = float(population.metrics[m][j])
            outcome[i] = str(population.metrics["outcome"][j])
    failed = np.array([out in FAILED_OUTCOMES or out == "not built" for out in outcome])
    values_ = penalized(metrics[str(o.metric)], failed, float(o.penalty or 0.0))
    return Evaluation(
        metrics, outcome, values_, failed, reasons, objective(values_, str(o.statistic))
    )
