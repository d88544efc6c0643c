"""``ackermann tune``: gains tuned on a population of robots, with Optuna.

The command line says three things apart:
  * ``--search KEY=SPEC`` (repeated): the SEARCHED keys, the parameters tuned, each a
    ``GROUP.KEY`` that holds a number: ``interval(a,b)`` (uniform), ``tag(log,interval(a,b))``
    (log-uniform), ``int(interval(a,b))`` (whole numbers) or ``choice(a,b,...)``;
  * overrides with ``interval(...)`` / ``choice(...)`` values: the ROBOT POPULATION, drawn as
    ``ackermann sweep --batch --samples`` draws its points (``--robots`` training robots with
    ``--seed``, ``--holdout`` held-out robots with ``--holdout-seed``); each robot draws its
    own ``seed`` (the ground's random field, noise, a random start) unless it is given;
  * plain overrides (``obstacles=none``, ``plant=dynamic``): the same for every robot.

Each trial sets the searched values on every training robot and runs them as one compiled
population per course (:func:`ackermann.core.population.run_population`); each course is
planned once, before the first trial, and its reference reused (the planner's per-process
cache). The objective is a statistic of a metric over the robots
(:mod:`ackermann.core.tuning`): a robot that diverged, collided or could not be built counts
with ``--penalty``. Optuna's TPE sampler (seeded) proposes the trials; the study lives in
``RUN_DIR/study.db`` (sqlite), so ``--resume RUN_DIR`` continues it and Ctrl-C loses only
the trial under way. At the end the best trial and the defaults run on the held-out robots.

Files of a run directory (``results/tune/<timestamp>/``): ``.hydra/config.yaml`` (the base
config) and ``.hydra/overrides.yaml``, ``tune.json`` (the search space, population and
options), ``study.db``, ``trials.csv`` (rewritten after each trial), ``holdout.csv``,
``<group>/tuned.yaml`` (the whole group with the tuned keys: ``controller=tuned
hydra.searchpath=[file://RUN_DIR]``), ``tune.png|svg`` and ``summary.csv`` (last: a finished
study).
"""

from __future__ import annotations

import importlib.util
import inspect
import json
import math
import os
import re
import sys
import time
import warnings
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml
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

from . import figures, population_plots
from .errors import UsageError, stopped
from .files import disk_error, write_atomic, write_csv, write_json
from .jobs import (
    check_results_root,
    claim,
    exit_code,
    progress_line,
    say,
    say_if_first_run,
    start_output,
)
from .plan import Options as BatchOptions
from .plan import dimension, plan_points, with_values
from .runner import check_user_configs, composing, hydra_path, override_key, split_args

SPEC = "tune.json"
SPEC_FORMAT = 1
STORAGE = "study.db"
STUDY = "tune"
TRIALS = "trials.csv"
HOLDOUT = "holdout.csv"
SUMMARY = "summary.csv"  # written last: a finished study
FIGURE = "tune"
TUNED = "tuned"  # the option name of the written config-group files
MAX_ROBOTS = 100_000
MAX_TRIALS = 100_000
SEED_RANGE = "int(interval(0,2147483647))"  # each robot's own seed, when none is given
DIRECTIONS = ("minimize", "maximize")
REPLANNED = ("planner", "sim", "obstacles")  # groups whose keys change a course's reference
CLOSED_LOOPS_ONLY = (
    "tune runs closed loops (its metrics are theirs): scenario=turn_test is not taken"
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


def _parse(parser: OverridesParser, override: str) -> Any:
    """Hydra's parse of one override (a parse error: UsageError, one line)."""
    try:
        return parser.parse_override(override)
    except Exception as exc:  # noqa: BLE001 (a parse error is the user's: one line)
        raise UsageError(f"cannot parse override: {str(exc).splitlines()[0]}") from None


def _number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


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
            o = _parse(parser, text)
        except UsageError as exc:
            raise UsageError(f"{where}: {exc}") from None
        key = o.key_or_group
        group, _, name = key.partition(".")
        if o.is_add() or o.is_delete() or o.package is not None or o.is_hydra_override():
            raise UsageError(f"{where}: give a plain GROUP.KEY=SPEC (no +, ~, @ or hydra keys)")
        if group not in groups or group == "hydra" or not name or "." in name:
            names = ", ".join(sorted(groups - {"hydra"}))
            raise UsageError(
                f"{where}: {key} is not a key of a config group; searched keys "
                f"are GROUP.KEY (groups: {names})"
            )
        if name not in base.get(group, {}):
            keys = ", ".join(base.get(group, {}))
            raise UsageError(f"{where}: unknown key '{name}'; keys in {group}: {keys}")
        default = base[group][name]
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


# --- files -----------------------------------------------------------------------------------


def read_spec(run_dir: Path) -> dict[str, Any]:
    """The recorded study of a tune run directory (UsageError when it is not one)."""
    path = run_dir / SPEC
    try:
        spec = json.loads(path.read_text())
        if not isinstance(spec, dict) or spec.get("format") != SPEC_FORMAT:
            raise ValueError("format")
        for key in ("overrides", "search", "options"):
            spec[key]  # noqa: B018 (present)
        if not (isinstance(spec["overrides"], list) and isinstance(spec["search"], list)):
            raise ValueError("overrides and search: lists")
        Options(search=tuple(spec["search"]), **spec["options"])
    except FileNotFoundError:
        raise UsageError(
            f"--resume {run_dir}: no {SPEC} there (not a tune run directory)"
        ) from None
    except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError) as exc:
        raise UsageError(
            f"--resume {run_dir}: {SPEC} is unreadable or not a tune study's ({type(exc).__name__})"
        ) from None
    return spec


def write_config(run_dir: Path, base: dict[str, Any], overrides: list[str]) -> None:
    """The run's config where every run keeps it: ``.hydra/config.yaml`` (the base config:
    the population's ranges are in ``tune.json``) and ``.hydra/overrides.yaml``."""
    for name, value in (("config.yaml", base), ("overrides.yaml", overrides)):
        write_text(run_dir / ".hydra" / name, yaml.safe_dump(value, sort_keys=False))


def write_text(path: Path, text: str) -> None:
    """``text`` into ``path``, atomically."""

    def write(tmp: Path) -> None:
        tmp.write_text(text)

    write_atomic(path, write)


def write_trials(run_dir: Path, study: Any, searched: list[Searched]) -> dict[str, list[Any]]:
    """``trials.csv``: one row per trial (number, each searched key, objective, state, the
    robots counted with the penalty, diverged and collided, seconds); returns the table."""
    table: dict[str, list[Any]] = {"number": []}
    for s in searched:
        table[s.key] = []
    for name in ("objective", "state", "penalized", "diverged", "collided", "seconds"):
        table[name] = []
    for t in study.get_trials(deepcopy=False):
        table["number"].append(t.number)
        for s in searched:
            table[s.key].append(t.params.get(s.key, float("nan")))
        table["objective"].append(t.value if t.value is not None else float("nan"))
        table["state"].append(t.state.name)
        for name in ("penalized", "diverged", "collided", "seconds"):
            table[name].append(t.user_attrs.get(name, float("nan")))
    write_csv(run_dir / TRIALS, table)
    return table


def write_groups(
    run_dir: Path, base: dict[str, Any], best: dict[str, Any], searched: list[Searched], trial: int
) -> list[Path]:
    """``<group>/tuned.yaml`` for each group with a searched key: the whole group, its tuned
    keys replaced (a config-group option: ``<group>=tuned hydra.searchpath=[file://RUN_DIR]``)."""
    written = []
    for group in dict.fromkeys(s.group for s in searched):
        values = dict(base[group])
        for s in searched:
            if s.group == group:
                values[s.key.split(".", 1)[1]] = best[s.key]
        keys = ", ".join(s.key for s in searched if s.group == group)
        text = (
            f"# {group} tuned by `ackermann tune` (trial {trial}; searched: {keys}); use "
            f"it with {group}={TUNED} hydra.searchpath=[file://{run_dir.resolve()}]\n"
            + yaml.safe_dump(values, sort_keys=False)
        )
        path = run_dir / group / f"{TUNED}.yaml"
        write_text(path, text)
        written.append(path)
    return written


def holdout_rows(
    robots: Robots, which: str, e: Evaluation, searched: dict[str, Any], table: dict[str, list[Any]]
) -> None:
    """Append one row per held-out robot of configuration ``which`` (tuned | default)."""
    for i in range(len(robots.sets)):
        table["config"].append(which)
        table["robot"].append(i)
        for k in robots.drawn:
            table[k].append(robots.shown[i].get(k, ""))
        for k, v in searched.items():
            table[k].append(v)
        for m in METRICS:
            table[m].append(e.metrics[m][i])
        table["outcome"].append(e.outcome[i])
        table["penalized"].append(bool(e.failed[i]))
        table["value"].append(float(e.values[i]))
        table["reason"].append(e.reasons.get(i, ""))


# --- the command -----------------------------------------------------------------------------


def run(args: list[str], given: Options, *, resume: Path | None = None) -> int:
    """``ackermann tune``: check, draw, run the study, evaluate the best; the exit code."""
    start_output()
    try:
        require_optuna()
        overrides, flags, _ = split_args(args)
        if flags:
            shown = " ".join(flags)
            raise UsageError(
                f"{shown}: not taken by tune (to see a robot's configuration: "
                f"ackermann simulate ... {shown})"
            )
        check_results_root()
        if resume is not None:
            spec = read_spec(resume)
            recorded = Options(search=tuple(spec["search"]), **spec["options"])
            for name in RECORDED:
                mine = getattr(given, name)
                if mine is not None and mine != getattr(recorded, name):
                    flag = "--" + name.replace("_", "-")
                    raise UsageError(
                        f"{flag} {mine}: the study in {resume} was run with "
                        f"{flag} {getattr(recorded, name)}; a resumed study keeps "
                        "it"
                    )
            if given.search and sorted(given.search) != sorted(recorded.search):
                raise UsageError(
                    f"--search: the study in {resume} searches "
                    f"{' '.join(recorded.search)}; a resumed study keeps its "
                    "search space (start a new study for another)"
                )
            if overrides and overrides != spec["overrides"]:
                recorded_overrides = " ".join(spec["overrides"]) or "none"
                raise UsageError(
                    f"--resume {resume}: the study's overrides are recorded "
                    f"({recorded_overrides}); give none"
                )
            options = resolved(replace(given, search=()), recorded)
            overrides = list(spec["overrides"])
        else:
            options = resolved(given)
        check_options(options)
        check_user_configs(overrides)
        run_dir_given = [o for o in overrides if override_key(o) == "hydra.run.dir"]
        overrides = [o for o in overrides if o not in run_dir_given]
        settings = [o for o in overrides if override_key(o).startswith("hydra")]
        task = [o for o in overrides if o not in settings]
        parser = OverridesParser.create()
        parsed = [(_parse(parser, o), o) for o in task]
        drawn = [o for p, o in parsed if p.is_sweep_override()]
        fixed = [o for p, o in parsed if not p.is_sweep_override()]
        population = {p.key_or_group for p, _ in parsed}
        if "seed" not in population:  # each robot its own seed (ground, noise, start)
            drawn.append(f"seed={SEED_RANGE}")
        elif not drawn:
            raise UsageError(
                "no population to draw from: give ranges such as "
                "asymmetry.steer_gain_right='interval(0.8,1)', or leave seed "
                "free (each robot then draws its own)"
            )
        with composing("simulate") as compose_one:
            cfg = compose_one([*fixed, *settings])
            groups = set(compose_one.groups)
        base = build.values_of(cfg)
        if base["scenario"].get("kind") != "closed_loop":
            raise UsageError(CLOSED_LOOPS_ONLY)
        searched = parse_search(
            options.search,
            base,
            groups,
            population,
            {p.key_or_group for p, _ in parsed if p.is_sweep_override()},
        )
        t0 = time.perf_counter()
        training = draw_population(
            [*fixed, *drawn], settings, int(options.robots or 0), int(options.seed or 0), "training"
        )
        check_bounds(training, searched)
        if resume is not None:
            run_dir = resume
        elif run_dir_given:
            run_dir = Path(run_dir_given[-1].split("=", 1)[1].strip("'\""))
            hydra_path(run_dir, "hydra.run.dir")
            run_dir = claim(run_dir, "hydra.run.dir", unique=False)
        else:
            root = Path(os.environ.get("ACKERMANN_RESULTS", "results"))
            run_dir = root / "tune" / time.strftime("%Y-%m-%d_%H-%M-%S")
            run_dir = claim(run_dir, "ACKERMANN_RESULTS", unique=True)
        if resume is None:
            write_config(run_dir, base, [*overrides, *run_dir_given])
            write_json(
                run_dir / SPEC,
                {
                    "format": SPEC_FORMAT,
                    "overrides": [*overrides, *run_dir_given],
                    "search": list(options.search),
                    "space": [s.dim.describe() for s in searched],
                    "population": drawn,
                    "options": {k: getattr(options, k) for k in ("trials", *RECORDED)},
                },
            )
        prepared = time.perf_counter() - t0
    except UsageError as exc:
        print(f"ackermann tune: {exc}", file=sys.stderr)
        return 2
    say_if_first_run("tune", ("population",))
    replans = [s.key for s in searched if s.group in REPLANNED]
    if replans:
        print(
            f"ackermann tune: note: {replans[0]} shapes the planned reference: each trial "
            "plans its courses anew (the planner is the costly part)",
            file=sys.stderr,
        )
    broken = len(training.broken)
    say(
        f"tune: {len(searched)} searched key{'s' if len(searched) != 1 else ''} "
        f"({', '.join(s.key for s in searched)}) on {len(training.sets)} training robots in "
        f"{len(training.groups)} course group{'s' if len(training.groups) != 1 else ''} "
        f"(built and planned in {prepared:.1f} s"
        + (f"; {broken} cannot run and count with the penalty" if broken else "")
        + f") -> {run_dir}"
    )
    try:
        return exit_code(
            study(run_dir, options, searched, training, base, [*fixed, *drawn], settings)
        )
    except UsageError as exc:
        print(f"ackermann tune: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a full or read-only disk under the run's files
        print(
            f"ackermann tune: {disk_error(exc, exc.filename or run_dir)} (the finished "
            f"trials are kept in {run_dir / STORAGE}: `ackermann tune --resume {run_dir}`)",
            file=sys.stderr,
        )
        return 1
    except Exception as exc:  # noqa: BLE001 (the study's storage, Optuna: one line)
        print(
            f"ackermann tune: the study failed: {type(exc).__name__}: "
            f"{str(exc).strip().splitlines()[0] if str(exc).strip() else ''} (the trials "
            f"finished before it are listed in {run_dir / TRIALS})",
            file=sys.stderr,
        )
        return 1


def check_bounds(robots: Robots, searched: list[Searched]) -> None:
    """Each searched key at each end of its range (each option of a choice), on the first
    training robot that builds: a value its group refuses is named now, before any trial."""
    first = next(
        (
            (values, picked, i)
            for values, picked, members in robots.groups
            for i in members
            if i not in robots.broken
        ),
        None,
    )
    if first is None:
        return
    values, picked, i = first
    for s in searched:
        for bound in s.bounds():
            try:
                build.build_simulation(
                    with_values(values, {**robots.sets[i], s.key: s.typed(bound)}),
                    plan=False,
                    picked=picked,
                )
            except UsageError as exc:
                raise UsageError(f"--search {s.text}: at {s.key}={bound}: {exc}") from None


def study(
    run_dir: Path,
    o: Options,
    searched: list[Searched],
    training: Robots,
    base: dict[str, Any],
    population: list[str],
    settings: list[str],
) -> int:
    """Run the trials left (up to ``o.trials`` finished), then evaluate the best on the
    held-out robots and write the results; the exit code."""
    import optuna  # noqa: PLC0415 (Optuna: an extra, only for tune)

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    storage = f"sqlite:///{(run_dir / STORAGE).resolve()}"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        study_ = optuna.create_study(
            storage=storage,
            study_name=STUDY,
            load_if_exists=True,
            direction="maximize" if o.direction == "maximize" else "minimize",
        )
    space = {s.key: s.distribution() for s in searched}
    for t in study_.get_trials(deepcopy=False):
        if t.state == optuna.trial.TrialState.RUNNING:  # a run killed mid-trial: not finished
            study_.tell(t.number, state=optuna.trial.TrialState.FAIL)
        elif t.distributions and t.distributions != {
            k: space[k] for k in t.distributions if k in space
        }:
            raise UsageError(
                f"{run_dir / STORAGE}: its trials searched another space; a "
                "resumed study keeps its search space"
            )
    complete = optuna.trial.TrialState.COMPLETE
    done = len(study_.get_trials(deepcopy=False, states=(complete,)))
    total = int(o.trials or 0)
    # seeded: the same study, the same proposals; a resumed one goes on from a new seed
    study_.sampler = optuna.samplers.TPESampler(
        seed=int(o.seed or 0) + len(study_.get_trials(deepcopy=False))
    )
    minimize = o.direction == "minimize"
    start = time.perf_counter()
    if done < total:
        say(
            f"tune: trials {done + 1} to {total} ({o.statistic} of {o.metric} over "
            f"{len(training.sets)} robots, {o.direction})"
        )
    first_done = done
    trial = None
    if done < total:  # an earlier finish's summary no longer describes the study
        (run_dir / SUMMARY).unlink(missing_ok=True)
    try:
        while done < total:
            t0 = time.perf_counter()
            trial = study_.ask(space)
            values = {s.key: s.typed(trial.params[s.key]) for s in searched}
            e = evaluate(training, values, o)
            for name, value in (
                ("penalized", int(e.failed.sum())),
                ("diverged", e.count("diverged")),
                ("collided", e.count("collided")),
                ("seconds", round(time.perf_counter() - t0, 3)),
            ):
                trial.set_user_attr(name, value)
            study_.tell(trial, e.objective)
            number, trial = trial.number, None
            done += 1
            write_trials(run_dir, study_, searched)
            best = study_.best_trial
            shown = " ".join(
                f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in values.items()
            )
            unit = figures.METRIC_UNITS.get(str(o.metric), "-")
            penal = f", {int(e.failed.sum())} penalized" if e.failed.any() else ""
            say(
                progress_line(
                    "tune",
                    done - first_done,
                    total - first_done,
                    "trials",
                    time.perf_counter() - start,
                )
                + f": trial {number} {shown}: {e.objective:.5g} {unit}{penal}"
                f" (best {best.value:.5g}, trial {best.number})"
            )
    except KeyboardInterrupt as exc:
        reason, code = stopped(exc)
        if trial is not None:  # the trial under way: not finished
            study_.tell(trial, state=optuna.trial.TrialState.FAIL)
        write_trials(run_dir, study_, searched)
        print(
            f"ackermann tune: {reason.split(' (')[0]}; {done} finished trials kept in "
            f"{run_dir / STORAGE}: `ackermann tune --resume {run_dir}` goes on",
            file=sys.stderr,
        )
        return code
    table = write_trials(run_dir, study_, searched)
    best = study_.best_trial
    tuned = {s.key: s.typed(best.params[s.key]) for s in searched}
    paths = write_groups(run_dir, base, tuned, searched, best.number)
    say(
        f"tune: best trial {best.number}: "
        + " ".join(f"{k}={v:.6g}" if isinstance(v, float) else f"{k}={v}" for k, v in tuned.items())
        + f" ({o.statistic} of {o.metric} {best.value:.5g}); held-out robots next"
    )
    try:
        holdout = draw_population(
            population, settings, int(o.holdout or 0), int(o.holdout_seed or 0), "held-out"
        )
        on_holdout = {"tuned": evaluate(holdout, tuned, o), "default": evaluate(holdout, {}, o)}
        on_training = {
            "tuned": float(best.value or 0.0),
            "default": evaluate(training, {}, o).objective,
        }
    except KeyboardInterrupt as exc:
        reason, code = stopped(exc)
        print(
            f"ackermann tune: {reason.split(' (')[0]} in the held-out evaluation; the trials "
            f"are kept: `ackermann tune --resume {run_dir}` evaluates again",
            file=sys.stderr,
        )
        return code
    columns = [
        "config",
        "robot",
        *holdout.drawn,
        *tuned,
        *METRICS,
        "outcome",
        "penalized",
        "value",
        "reason",
    ]
    rows: dict[str, list[Any]] = {c: [] for c in columns}
    defaults = {s.key: base[s.group][s.key.split(".", 1)[1]] for s in searched}
    holdout_rows(holdout, "tuned", on_holdout["tuned"], tuned, rows)
    holdout_rows(holdout, "default", on_holdout["default"], defaults, rows)
    write_csv(run_dir / HOLDOUT, rows)
    summary: dict[str, list[Any]] = {
        c: []
        for c in (
            "config",
            "metric",
            "statistic",
            "holdout_objective",
            "holdout_robots",
            "holdout_penalized",
            "training_objective",
            "training_robots",
            "best_trial",
            "trials",
            *tuned,
        )
    }
    for which, keys in (("tuned", tuned), ("default", defaults)):
        e = on_holdout[which]
        train = on_training[which]
        summary["config"].append(which)
        summary["metric"].append(o.metric)
        summary["statistic"].append(o.statistic)
        summary["holdout_objective"].append(e.objective)
        summary["holdout_robots"].append(len(holdout.sets))
        summary["holdout_penalized"].append(int(e.failed.sum()))
        summary["training_objective"].append(train)
        summary["training_robots"].append(len(training.sets))
        summary["best_trial"].append(best.number if which == "tuned" else "")
        summary["trials"].append(done)
        for k, v in keys.items():
            summary[k].append(v)
    units = {s.key: unit_of(s.key) for s in searched}
    logs = frozenset(s.key for s in searched if s.dim.log)
    figure = population_plots.tune_figure(
        table, [s.key for s in searched], units, str(o.metric), str(o.statistic), minimize, logs
    )
    figures.save(figure, run_dir / FIGURE)
    write_csv(run_dir / SUMMARY, summary)  # last: the study is finished
    unit = figures.METRIC_UNITS.get(str(o.metric), "-")
    say(
        f"held-out ({len(holdout.sets)} robots, seed {o.holdout_seed}): {o.statistic} of "
        f"{o.metric} {on_holdout['tuned'].objective:.5g} {unit} tuned, "
        f"{on_holdout['default'].objective:.5g} {unit} with the defaults"
    )
    for path in paths:
        group = path.parent.name
        say(
            f"tuned {group}: {path} (ackermann simulate {group}={TUNED} "
            f"hydra.searchpath=[file://{run_dir.resolve()}])"
        )
    say(f"run directory: {run_dir}")
    return 0
