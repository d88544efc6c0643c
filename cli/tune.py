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

import json
import os
import sys
import time
import warnings
from dataclasses import replace
from pathlib import Path
from typing import Any

import yaml
from hydra.core.override_parser.overrides_parser import OverridesParser

from ackermann.conf import assembly as build
from ackermann.conf import values as config_values
from ackermann.core.evaluation import METRICS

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
from .multirun import parse_override
from .plan import with_values
from .runner import check_user_configs, composing, hydra_path, override_key, split_args
from .tune_space import (
    CLOSED_LOOPS_ONLY,
    RECORDED,
    REPLANNED,
    SEED_RANGE,
    Evaluation,
    Options,
    Robots,
    Searched,
    check_options,
    draw_population,
    evaluate,
    parse_search,
    require_optuna,
    resolved,
    unit_of,
    value_at,
)

SPEC = "tune.json"
SPEC_FORMAT = 1
STORAGE = "study.db"
STUDY = "tune"
TRIALS = "trials.csv"
HOLDOUT = "holdout.csv"
SUMMARY = "summary.csv"  # written last: a finished study
FIGURE = "tune"
TUNED = "tuned"  # the option name of the written config-group files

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
        tuned = {s.key.split(".", 1)[1]: best[s.key] for s in searched if s.group == group}
        values = with_values(base[group], tuned)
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
        parsed = [(parse_override(parser, o), o) for o in task]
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
        base = config_values.values_of(cfg)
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
    defaults = {s.key: value_at(base, s.key) for s in searched}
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
