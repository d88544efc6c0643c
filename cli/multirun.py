"""The multirun of ``ackermann sweep``, plain and ``--batch`` alike: its directory, the
launch of its jobs under Hydra (any launcher), Ctrl-C and the summary after it, and what both
kinds read of a sweep's job directories.

A plain sweep's jobs are its points (:mod:`ackermann.cli.sweep`); a batch sweep's are its
shards (:mod:`ackermann.cli.batch`). Both are checked in full before :func:`launch` starts
the first job; after the last (or at Ctrl-C) the sweep's own ``aggregate`` writes
``summary.csv`` from what the jobs left, and its ``report`` gives the exit code.
"""

from __future__ import annotations

import os
import re
import shutil
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
from hydra.core.global_hydra import GlobalHydra
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.core.override_parser.types import Glob, Override, OverrideType, ValueType
from hydra.core.plugins import Plugins
from omegaconf import DictConfig

from .errors import UsageError, stopped
from .joblock import GRACE_LOOKS, WAIT_POLL, held_jobs
from .jobs import RESUME_ENV, claim, exit_code, launching, progress_setting, say, watching
from .runner import composing, hydra_path, override_key, run_hydra


@dataclass(frozen=True)
class Launch:
    """One multirun: its job function and primary config, its Hydra arguments (the points,
    or a batch sweep's ``shard=range(...)``, then the user's settings), where it goes, and
    how its progress line counts (``total`` of ``unit``, ``done()`` so far)."""

    task: Callable[[DictConfig], Any]
    config_name: str
    arguments: list[str]
    settings: list[str]  # the user's overrides (the launcher's, for the progress line)
    sweep_dir: Path
    hydra_dir: str  # the directory as Hydra is given it
    resume: bool
    jobs: int  # Hydra's jobs (points, or shards)
    kind: str  # "jobs" or "shards", as the lines say
    total: int
    unit: str
    done: Callable[[], int]
    start: float = field(default_factory=time.time)
    flags: tuple[str, ...] = ()


def sweep_directory(given: list[str], resume: Path | None, *, resolve: bool = False) -> Path:
    """The sweep's directory, claimed (UsageError if it cannot be): ``--resume``'s, the
    user's ``hydra.sweep.dir`` (given: its overrides; used once, like a run's), or a new one
    under ``results/sweeps/<timestamp>/``. ``resolve``: checked as an absolute path."""

    def checked(path: Path, source: str) -> Path:
        hydra_path(path.resolve() if resolve else path, source)
        return path

    if resume is not None:
        return checked(resume, "--resume")
    if given:
        sweep_dir = checked(Path(given[-1].split("=", 1)[1].strip("'\"")), "hydra.sweep.dir")
        return claim(sweep_dir, "hydra.sweep.dir", unique=False)
    root = Path(os.environ.get("ACKERMANN_RESULTS", "results"))
    sweep_dir = checked(root / "sweeps" / time.strftime("%Y-%m-%d_%H-%M-%S"), "ACKERMANN_RESULTS")
    return claim(sweep_dir, "ACKERMANN_RESULTS", unique=True)


def launch(
    run: Launch,
    aggregate: Callable[[Path], dict[str, Any]],
    report: Callable[[dict[str, Any], Path], int],
) -> int:
    """Run the multirun's jobs under Hydra, then ``aggregate`` what they left and
    ``report`` it; the exit code. At Ctrl-C (or SIGTERM) the finished jobs are kept and
    summarized, and the line says how ``--resume`` runs the rest."""
    # the resume flag travels in each job's config (Hydra sets it in the job's environment),
    # so it reaches jobs on any launcher: worker processes, cluster nodes, Ray; Hydra's
    # parser takes the overrides together, before its flags (--cfg job, ...)
    hydra_args = [
        *run.arguments,
        f"hydra.sweep.dir={run.hydra_dir}",
        "hydra.mode=MULTIRUN",
        f"++hydra.job.env_set.{RESUME_ENV}={'1' if run.resume else '0'}",
        progress_setting(run.jobs, run.kind, run.start),
        *run.flags,
    ]
    try:
        with (
            preflighted(),
            launching(),
            watching(run.settings, "sweep", run.total, run.unit, run.done),
        ):
            code = run_hydra(run.task, run.config_name, hydra_args)
        # a launcher that failed (a task killed) may leave jobs running, or still starting:
        # none is left computing unseen, and the summary counts what they write
        wait_for_held(run.sweep_dir, run.kind, GRACE_LOOKS if code else 1)
    except KeyboardInterrupt as exc:
        reason, code = stopped(exc)
        print(
            f"ackermann sweep: {reason.split(' (')[0]}; the finished {run.kind} are kept: "
            f"`ackermann sweep --resume {run.sweep_dir}` runs the rest",
            file=sys.stderr,
        )
        try:
            aggregate(run.sweep_dir)
        except UsageError:  # e.g. stopped before any job wrote its directory
            pass
        return code
    try:
        summary = aggregate(run.sweep_dir)
    except UsageError as exc:  # e.g. every job failed before writing its directory
        print(f"ackermann sweep: {exc}", file=sys.stderr)
        return exit_code(1)
    return exit_code(report(summary, run.sweep_dir))


def wait_for_held(sweep_dir: Path, kind: str, looks: int = 1) -> None:
    """Wait (a look at every job every few seconds, asleep between) while any job of
    ``sweep_dir`` runs in another process (:mod:`.joblock`), until ``looks`` looks in a row
    find none (more than one: after a launcher failed, a job may still be starting); says
    so once."""
    said, empty = False, 0
    while empty < looks and sweep_dir.is_dir():
        held = held_jobs(job_dirs(sweep_dir))
        if not held:
            empty += 1
        else:
            empty = 0
            if not said:
                n = len(held)
                say(
                    f"sweep: {n} {kind if n > 1 else kind[:-1]} still running in "
                    f"{'other processes' if n > 1 else 'another process'} "
                    f"({next(iter(held.values()))}{', ...' if n > 1 else ''}); waiting for "
                    f"{'them' if n > 1 else 'it'} (Ctrl-C stops the wait; jobs on a cluster "
                    f"run on, and `ackermann sweep --resume {sweep_dir}` collects them after)"
                )
                said = True
        if empty < looks:
            time.sleep(WAIT_POLL)


def unfinished(
    failed: list[dict[str, Any]],
    running: list[dict[str, Any]],
    word: str,
    words: str,
    sweep_dir: Path,
) -> str:
    """The rest of a summary line whose sweep is not complete: the failed ``word``s (five
    named; a job that never started is one, with that reason), those still running
    elsewhere, and what to do."""
    parts = []
    if failed:
        named = "; ".join(f"{word} {r['job']} {r['point']}: {r['reason']}" for r in failed[:5])
        more = f"; and {len(failed) - 5} more" if len(failed) > 5 else ""
        parts.append(f"failed: {named}{more}")
    if running:
        n, holders = len(running), {r["holder"] for r in running}
        parts.append(
            f"{n} {word if n == 1 else words} still running elsewhere ({running[0]['holder']}"
            f"{', ...' if len(holders) > 1 else ''}): `ackermann sweep --resume {sweep_dir}` "
            f"collects {'it' if n == 1 else 'them'} after"
        )
    if failed:
        parts.append(f"`ackermann sweep --resume {sweep_dir}` runs what did not finish again")
    return "".join(f"; {p}" for p in parts)


# said once, before a sweep over ``seed`` runs, when no point draws anything from it
SEED_NOTE = (
    "seed is swept, but nothing in these runs draws from it (a flat floor or the "
    "no-slip plant, ideal sensors, no random start): the points are identical "
    "copies; the seed matters with surface=table5 on plant=dynamic, sensors=typical "
    "or scenario.initial_offset / scenario.initial_heading_offset"
)


class SeedUse:
    """Whether any checked point draws from its ``seed`` (``draws``: the command's
    :attr:`~ackermann.cli.commands.Command.seed_draws`; None: not known, never noted)."""

    def __init__(self, draws: Callable[[Any], list[str]] | None) -> None:
        self.draws, self.used = draws, draws is None

    def see(self, setup: Any) -> None:
        """One point's built setup (None: it could not be built here; not known)."""
        if not self.used:
            self.used = setup is None or bool(self.draws(setup))  # type: ignore[misc]

    def note(self, swept: list[str]) -> str | None:
        return SEED_NOTE if "seed" in swept and not self.used else None


def expand(
    overrides: list[str], config_name: str = "simulate"
) -> tuple[list[list[str]], list[str]]:
    """All sweep points (lists of ``key=value``) and the swept keys, Hydra's own way (a
    ``glob(...)`` of a group's options is matched against ``config_name``'s groups)."""
    parsed = [parse_override(OverridesParser.create(), o) for o in overrides]
    if any(isinstance(o.value(), Glob) for o in parsed):
        with composing(config_name):  # the groups' options, as Hydra's sweeper reads them
            loader = GlobalHydra.instance().config_loader()
            for o in parsed:
                o.config_loader = loader  # as Hydra's parse_overrides sets it
            points, empty = _split(parsed, overrides)
    else:
        points, empty = _split(parsed, overrides)
    if not points:  # a key swept over no values: nothing would run, and nothing be reported
        raise UsageError(
            f"{(empty or overrides)[0]}: sweeps over no values, so the sweep "
            "has no points; give the key at least one, e.g. "
            "'seed=range(0,5)'"
        )
    return points, [o.key_or_group for o in parsed if o.is_sweep_override()]


def _split(parsed: list[Override], texts: list[str]) -> tuple[list[list[str]], list[str]]:
    """(the points of ``parsed``, the overrides among ``texts`` that sweep over no values)."""
    points = [p for batch in BasicSweeper.split_arguments(parsed, None) for p in batch]
    empty = (
        []
        if points
        else [
            text
            for o, text in zip(parsed, texts, strict=True)
            if o.is_sweep_override() and not any(True for _ in o.sweep_string_iterator())
        ]
    )
    return points, empty


# ``key=number`` as the sampling designs write it (Python's repr of a float or an int): parsed
# without Hydra's grammar (about 1 ms an override), to the same Override (tested)
PLAIN_NUMBER = re.compile(
    r"(?P<key>[A-Za-z_][A-Za-z0-9_]*(?:\.[A-Za-z_][A-Za-z0-9_]*)*)="
    r"(?P<value>-?(?:0|[1-9][0-9]*)(?P<frac>\.[0-9]+)?(?P<exp>e[-+]?[0-9]+)?)"
)


def parse_override(parser: OverridesParser, override: str) -> Override:
    plain = PLAIN_NUMBER.fullmatch(override)
    if plain is not None:
        text = plain["value"]
        number = float(text) if plain["frac"] or plain["exp"] else int(text)
        return Override(
            type=OverrideType.CHANGE,
            key_or_group=plain["key"],
            value_type=ValueType.ELEMENT,
            _value=number,
            package=None,
            input_line=override,
        )
    try:
        return parser.parse_override(override)
    except Exception as exc:  # noqa: BLE001 (a parse error is the user's: one line)
        raise UsageError(f"cannot parse override: {str(exc).splitlines()[0]}") from exc


def describe(point: list[str], swept: list[str]) -> str:
    """The swept part of a point, e.g. ``friction=0.2 seed=3``."""
    shown = [p for p in point if override_key(p) in swept]
    return " ".join(shown) or " ".join(point)


# the launchers that submit to Slurm (submitit's, and the shipped preset on it) and the
# commands they call: sbatch submits the array, srun starts each task on its node
SLURM_LAUNCHERS = ("submitit_slurm", "slurm_cpu")
SLURM_COMMANDS = ("sbatch", "srun")


def check_launcher(overrides: list[str]) -> None:
    """A launcher that cannot work on this machine is refused before any job and before the
    pre-flight (Slurm's needs ``sbatch`` and ``srun``; submitit would otherwise fail inside
    Hydra, job by job)."""
    for o in overrides:
        key, _, value = o.replace(" ", "").lstrip("+").partition("=")
        if key != "hydra/launcher" or value not in SLURM_LAUNCHERS:
            continue
        missing = [c for c in SLURM_COMMANDS if shutil.which(c) is None]
        if missing:
            raise UsageError(
                f"hydra/launcher={value}: no Slurm on this machine ({' and '.join(missing)} "
                f"{'is' if len(missing) == 1 else 'are'} not on PATH); run the sweep where "
                "Slurm is, or try it here with hydra/launcher=submitit_local"
            )


@contextmanager
def preflighted() -> Iterator[None]:
    """Hydra's basic sweeper composes every point once more before it launches them (its own
    early check; ~0.15 s a point, facebookresearch/hydra#1324). The pre-flight has just
    composed and checked every point, a stricter check, so within this call that second pass
    is skipped."""
    Plugins.instance()  # discovery (re)loads the plugin modules: patch the class it loaded
    sweeper = sys.modules["hydra._internal.core_plugins.basic_sweeper"].BasicSweeper
    own = sweeper.__dict__.get("validate_batch_is_legal")  # None: inherited
    sweeper.validate_batch_is_legal = lambda self, batch: None
    try:
        yield
    finally:
        if own is None:
            del sweeper.validate_batch_is_legal  # the inherited check again
        else:
            sweeper.validate_batch_is_legal = own


OUTCOME_WORDS = {
    "timed_out": "timed out (not home within sim.duration)",
    "collided": "collided",
    "diverged": "diverged",
}


def outcomes_said(rows: list[dict[str, Any]]) -> str:
    """``"; of them 4 timed out (...)"`` for the finished closed loops that did not complete
    the course (``outcome`` other than completed), or ``""``."""
    counts: dict[str, int] = {}
    for r in rows:
        outcome = str(r.get("outcome") or "")
        if r.get("status") == "ok" and outcome and outcome != "completed":
            counts[outcome] = counts.get(outcome, 0) + 1
    if not counts:
        return ""
    return "; of them " + ", ".join(
        f"{n} {OUTCOME_WORDS.get(k, k)}" for k, n in sorted(counts.items())
    )


def job_dirs(sweep_dir: Path) -> list[Path]:
    """The job directories of a sweep, in job order (see :func:`job_dirs_by_number`)."""
    return list(job_dirs_by_number(sweep_dir).values())


def job_dirs_by_number(sweep_dir: Path) -> dict[int, Path]:
    """Job number -> directory, in job order: ``0/``, ``1/``, ... by default, or any
    directory whose ``.hydra/hydra.yaml`` gives its job number (``hydra.sweep.subdir`` set,
    e.g. to ``${hydra.job.override_dirname}``); of two with one number, the first by name."""
    found = []
    for d in sweep_dir.iterdir():
        if d.is_dir() and (num := job_number(d)) is not None:
            found.append((num, d.name, d))
    out: dict[int, Path] = {}
    for num, _, d in sorted(found):
        out.setdefault(num, d)
    return out


def relative_dir(path: Path | str, sweep_dir: Path) -> str:
    """A job's or point's directory as ``summary.csv``'s ``dir`` gives it: the sweep directory
    as the command was given it (absolute, or relative to where it ran), then the job's way
    inside it (``<sweep>/0``, ``<sweep>/3/points/7``), for plain and batch sweeps alike,
    however Hydra spelled the job's own path."""
    full, base = Path(path).resolve(), sweep_dir.resolve()
    try:
        inside = full.relative_to(base)
    except ValueError:  # outside the sweep directory: the way there from it
        inside = Path(os.path.relpath(full, base))
    return str(sweep_dir / inside)


def job_number(job_dir: Path) -> int | None:
    if job_dir.name.isdigit():
        return int(job_dir.name)
    try:
        record = yaml.safe_load((job_dir / ".hydra" / "hydra.yaml").read_text())
        return int(record["hydra"]["job"]["num"])
    except (OSError, UnicodeDecodeError, yaml.YAMLError, KeyError, TypeError, ValueError):
        return None


def read_reason(path: Path) -> str:
    """A FAILED file's one-line reason (whatever its bytes)."""
    try:
        text = path.read_bytes().decode("utf-8", errors="replace").strip()
    except OSError as exc:
        return f"unreadable FAILED ({exc.strerror or exc})"
    return (text.splitlines() or ["failed (no reason recorded)"])[0][:500]
