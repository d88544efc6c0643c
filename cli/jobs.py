"""The run-directory and failure protocol, in one place, for every command's Hydra task.

A run writes into its Hydra run directory and ``metrics.csv`` last. A run that fails leaves
``FAILED`` with its one-line reason: a bad configuration (:class:`UsageError`) exits 2, any
other error exits 1, both with one line on stderr and no traceback. A sweep job never raises
or exits (a ``SystemExit`` in a joblib worker would kill its siblings): it records ``FAILED``
and returns "failed", and with ``--resume`` a finished job is skipped.
"""

from __future__ import annotations

import io
import logging
import os
import re
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager, redirect_stderr, redirect_stdout
from pathlib import Path
from typing import Any

from hydra.core.hydra_config import HydraConfig

import ackermann.core  # noqa: F401 (its kernels cache in the folder of these sources)

from .errors import SIGNALS, OutputClosed, Terminated, UsageError, stopped
from .files import JOB_TIME, disk_error, mark_failed, write_job_time
from .joblock import holding

RESUME_ENV = "ACKERMANN_SWEEP_RESUME"  # "1" in a resumed sweep's jobs (set through Hydra)
# the sweep's size and start, for each job's progress line (set through Hydra: any launcher)
PROGRESS_ENV = "ACKERMANN_SWEEP_PROGRESS"  # "<jobs> <unit> <start time.time()>"
RECORD = 32  # [bytes] one finished job in the sweep's progress file
RUN_MARK = ".ackermann-run"  # created exclusively in a directory claimed for one run or sweep
Work = Callable[[Path, dict[str, Any]], Any]  # work(run_dir, config-group choices)


LOG = logging.getLogger("ackermann")
SWEEP_PROCESS = {"pid": -1}  # the process that launches a sweep's jobs (see output_closed)
_ESCAPE = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")


class _Tee(io.TextIOBase):
    """A text stream that writes to ``stream`` and logs each whole line at ``level`` (the
    run's log file; Hydra's job logging here has no terminal handler, so nothing shows
    twice). Terminal redraws (a progress bar's escapes and carriage returns) are not logged."""

    def __init__(self, stream: Any, level: int) -> None:
        self.stream, self.level, self.pending, self.busy = stream, level, "", False

    def write(self, text: str) -> int:
        self.stream.write(text)
        if "\n" in text:  # whole lines reach the terminal (and a pipe) in the order written
            self.stream.flush()
        self.pending += text
        while "\n" in self.pending and not self.busy:
            line, self.pending = self.pending.split("\n", 1)
            if "\x1b" not in line and "\r" not in line and line.strip():
                self.busy = True  # a log that cannot be written must not log its own error
                try:
                    LOG.log(self.level, line)
                finally:
                    self.busy = False
        return len(text)

    def flush(self) -> None:
        self.stream.flush()

    def isatty(self) -> bool:
        return bool(self.stream.isatty())

    def fileno(self) -> int:
        return int(self.stream.fileno())


@contextmanager
def logged() -> Iterator[None]:
    """Within: what the run prints also goes, line by line, into the run's log
    (``<run dir>/<command>.log``), stdout at INFO and stderr at WARNING."""
    raising = logging.raiseExceptions
    logging.raiseExceptions = False  # a full disk under the log: the run goes on, unlogged
    try:
        with (
            redirect_stdout(_Tee(sys.stdout, logging.INFO)),
            redirect_stderr(_Tee(sys.stderr, logging.WARNING)),
        ):
            yield
    finally:
        logging.raiseExceptions = raising


# the kernel families a command may wait for, by the core module whose COMPILED names them
KERNEL_MODULES = {
    "closed loop": "closed_loop",
    "population": "population",
    "turn tests": "population",
    "plant": "plant",
    "identification": "identification.model",
    "excitation": "identification.excitation",
}


def cold_kernels(families: tuple[str, ...]) -> list[str]:
    """The kernel families of ``families`` that numba has no machine code for here: no entry
    for this CPU and these core sources in the cache it will actually load from (the
    folder ackermann.core sets, or numba's fallback where that one is not writable)."""
    import importlib  # noqa: PLC0415 (the core modules: only when a command runs)

    cold = []
    for family in families:
        module = importlib.import_module(f"ackermann.core.{KERNEL_MODULES[family]}")
        kernel = module.COMPILED[family]
        try:
            magic = kernel.targetctx.codegen().magic_tuple()
            index = kernel._cache._cache_file._load_index()  # {} if absent or stale
            warm = any(isinstance(key, tuple) and len(key) > 1 and key[1] == magic for key in index)
        except Exception:  # noqa: BLE001 (numba's internals moved: say nothing rather than wrong)
            warm = True
        if not warm:
            cold.append(family)
    return cold


def say_if_first_run(command: str, families: tuple[str, ...] = ("closed loop",)) -> None:
    """One line naming the kernel families this command will compile first (numba has none
    cached for this CPU and these core sources): 20-60 s each, once; later runs load them."""
    cold = cold_kernels(families)
    if cold:
        print(
            f"ackermann {command}: note: compiling the {' and '.join(cold)} kernels for this "
            "CPU and these core sources (20-60 s each, once; later runs load them)",
            file=sys.stderr,
        )


def output_closed() -> None:
    """The reader of stdout went away (``ackermann sweep ... | head``): what this process
    writes there from now on is discarded (no later line fails, and no logging handler prints
    a traceback), and a sweep launched from this process stops before its next job."""
    SIGNALS["output_closed"] = True
    try:
        fd = os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(fd, sys.stdout.fileno())
        finally:
            os.close(fd)
    except (OSError, ValueError):  # no file descriptor (a test's captured stdout): nothing to do
        pass


def start_output() -> None:
    """At the start of a sweep command: its output pipe is not known to be closed (a test's
    earlier sweep in this process may have found its own closed)."""
    SIGNALS["output_closed"] = False


def say(text: str) -> None:
    """Print ``text`` on stdout at once; a closed output pipe is noted (:func:`output_closed`),
    never raised."""
    try:
        print(text, flush=True)
    except BrokenPipeError:
        output_closed()


@contextmanager
def launching() -> Iterator[None]:
    """Around the launch of a sweep's jobs, in the process that launches them: if its output
    pipe closes, the sweep stops there before its next job (a job in a worker process of a
    parallel launcher runs on, its lines going nowhere), and a logging handler's write to
    the closed pipe (Hydra's launcher logs each job) prints no traceback. (A pipe found
    closed before, by the sweep's first lines, stops it before its first job.)"""
    SWEEP_PROCESS["pid"] = os.getpid()
    raising = logging.raiseExceptions
    logging.raiseExceptions = False
    try:
        yield
    finally:
        logging.raiseExceptions = raising
        SWEEP_PROCESS["pid"] = -1


def exit_code(code: int) -> int:
    """A sweep's exit code: ``code``, or 141 (as a shell reports SIGPIPE) when its output pipe
    was closed on the way (its files are complete all the same)."""
    try:
        sys.stdout.flush()
    except BrokenPipeError:
        output_closed()
    except (OSError, ValueError):
        pass
    return 141 if SIGNALS["output_closed"] else code


def check_results_root() -> None:
    """``ACKERMANN_RESULTS`` set but empty would root results at ``/``: refused."""
    if os.environ.get("ACKERMANN_RESULTS") == "":
        raise UsageError(
            "ACKERMANN_RESULTS is set but empty: unset it (results go to results/) "
            "or set it to a directory"
        )


def claim(path: Path, key: str, *, unique: bool) -> Path:
    """Create ``path`` and claim it for one run (or one sweep), atomically: the claim is a
    marker file created with O_EXCL, so of any number of concurrent commands exactly one gets
    a directory. A directory that holds a run already (or whose run is going on) is refused,
    naming ``key``; with ``unique`` (a default, timestamped name) the next free
    ``<name>-1``, ``<name>-2``, ... is taken instead."""
    if not str(path).strip() or str(path) == ".":
        raise UsageError(f"{key}: empty; give a directory for the results")
    for i in range(1000 if unique else 1):
        where = path if i == 0 else path.with_name(f"{path.name}-{i}")
        try:
            where.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UsageError(f"{key}: cannot create {where} ({exc.strerror or exc})") from None
        used = any((where / name).exists() for name in ("metrics.csv", "FAILED", "multirun.yaml"))
        try:
            fd = (
                -1
                if used
                else os.open(where / RUN_MARK, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            )
        except FileExistsError:
            fd = -1
        except OSError as exc:
            raise UsageError(f"{key}: cannot write in {where} ({exc.strerror or exc})") from None
        if fd >= 0:
            try:
                with os.fdopen(fd, "w") as fh:
                    fh.write(f"pid {os.getpid()}\n")
            except OSError as exc:  # a full disk: the claim is given up, not left behind
                (where / RUN_MARK).unlink(missing_ok=True)
                raise UsageError(
                    f"{key}: cannot write in {where} ({exc.strerror or exc})"
                ) from None
            return where
    raise UsageError(
        f"{key}: {path} already holds a run (or one is running there); choose a "
        "new directory or remove that one"
    )


def run_task(command: str, work: Work, publish: Work | None = None) -> None:
    """Run ``work`` as the one run of ``ackermann <command>`` (exit codes above), then
    ``publish`` (copies of the finished run's files elsewhere): a failure there exits 1 with
    one line but leaves the run directory as it is, complete."""
    with logged():
        _run_task(command, work, publish)


def _run_task(command: str, work: Work, publish: Work | None) -> None:
    hc = HydraConfig.get()
    run_dir = Path(hc.runtime.output_dir)
    picked = dict(hc.runtime.choices)
    try:
        work(run_dir, picked)
    except KeyboardInterrupt as exc:
        reason, code = stopped(exc)
        mark_failed(run_dir, reason)
        print(
            f"ackermann {command}: {reason.split(' (')[0]}; {run_dir} is marked FAILED",
            file=sys.stderr,
        )
        raise SystemExit(code) from None
    except UsageError as exc:
        mark_failed(run_dir, str(exc))
        print(f"ackermann {command}: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    except BrokenPipeError:  # the reader of our output went away (`... | head`)
        if not (run_dir / "metrics.csv").is_file():
            mark_failed(run_dir, "stopped: its output pipe was closed")
        raise SystemExit(141) from None  # as a shell reports SIGPIPE
    except OSError as exc:  # a full, read-only or forbidden disk under the run's files
        reason = disk_error(exc, exc.filename or run_dir)
        kept = mark_failed(run_dir, reason)
        print(
            f"ackermann {command}: run failed: {reason}"
            + ("" if kept else " (FAILED could not be written either)"),
            file=sys.stderr,
        )
        raise SystemExit(1) from None
    except Exception as exc:  # noqa: BLE001 (recorded, then reported on one line)
        mark_failed(run_dir, f"{type(exc).__name__}: {exc}")
        print(
            f"ackermann {command}: run failed: {type(exc).__name__}: {exc} (details in {run_dir})",
            file=sys.stderr,
        )
        raise SystemExit(1) from None
    if publish is not None:
        try:
            publish(run_dir, picked)
        except Exception as exc:  # noqa: BLE001 (reported on one line; the run is complete)
            print(
                f"ackermann {command}: could not publish the result: {type(exc).__name__}: "
                f"{exc} (the run itself is complete in {run_dir})",
                file=sys.stderr,
            )
            raise SystemExit(1) from None
    try:
        print(f"run directory: {run_dir}", flush=True)
    except BrokenPipeError:  # the reader left after the outcome: the run is complete
        raise SystemExit(141) from None


def progress_setting(jobs: int, unit: str, start: float | None = None) -> str:
    """The Hydra override that gives every job of a sweep of ``jobs`` its progress line
    (``start``: the sweep's ``time.time()``, which names its progress file)."""
    start = time.time() if start is None else start
    return f"++hydra.job.env_set.{PROGRESS_ENV}='{jobs} {unit} {start:.3f}'"


def progress_file(sweep_dir: Path, start: float) -> Path:
    """The progress file of the sweep run that started at ``start``: a record a finished job."""
    return sweep_dir / f".progress-{start:.3f}"


def jobs_done(sweep_dir: Path, start: float) -> int:
    """How many jobs of the sweep run that started at ``start`` have finished (its progress
    file's records)."""
    try:
        return progress_file(sweep_dir, start).stat().st_size // RECORD
    except OSError:
        return 0


def prints_here(settings: list[str]) -> bool:
    """Whether the jobs of a multirun with these Hydra settings print to this terminal: the
    basic launcher runs them in this process, joblib's workers share its output; submitit's
    and Ray's jobs print to their own logs."""
    chosen = [
        value.strip()
        for key, _, value in (o.partition("=") for o in settings)
        if key.lstrip("+~").strip() == "hydra/launcher"
    ]
    return not chosen or chosen[-1] in ("basic", "joblib")


@contextmanager
def watching(
    settings: list[str], label: str, total: int, unit: str, done: Callable[[], int]
) -> Iterator[None]:
    """While a multirun's jobs print elsewhere (``prints_here`` false), a thread of this
    process prints ``done()`` of ``total`` at most every few seconds (``ACKERMANN_PROGRESS_
    EVERY``, default 5), when it changed: the terminal sees the sweep advance."""
    if prints_here(settings):
        yield
        return
    stop = threading.Event()
    start = time.perf_counter()
    shown = [0]  # the count last printed (nothing printed for none done)

    def show() -> None:
        try:
            now = min(int(done()), total)
        except Exception:  # noqa: BLE001 (progress is a courtesy: never fails the sweep)
            return
        if now != shown[0]:
            say(progress_line(label, now, total, unit, time.perf_counter() - start))
            shown[0] = now

    def watch() -> None:
        while not stop.wait(max(0.2, progress_every())):
            show()

    thread = threading.Thread(target=watch, name="ackermann-progress", daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join(timeout=1.0)
        if not thread.is_alive():
            show()  # where the sweep ended, if the last interval moved it


PROGRESS_EVERY = 5.0  # [s] at most one progress line this often (ACKERMANN_PROGRESS_EVERY)


def progress_every() -> float:
    """Seconds between progress lines: ``ACKERMANN_PROGRESS_EVERY`` or PROGRESS_EVERY."""
    try:
        return max(0.0, float(os.environ.get("ACKERMANN_PROGRESS_EVERY", PROGRESS_EVERY)))
    except ValueError:
        return PROGRESS_EVERY


def progress_line(label: str, done: int, total: int, unit: str, elapsed: float) -> str:
    """``<label>: <done> of <total> <unit> done (<elapsed> elapsed, about <left> left)``."""
    left = f", about {clock(elapsed / done * (total - done))} left" if 0 < done < total else ""
    return f"{label}: {done} of {total} {unit} done ({clock(elapsed)} elapsed{left})"


def say_progress(sweep_dir: Path, num: int) -> None:
    """One line after each job: how many of the sweep's jobs are done, and an estimate of the
    time left. Each finished job appends a fixed-size record to the sweep's progress file
    (one per sweep run: O_APPEND, so jobs in other processes or on other nodes may append at
    once); its size counts them."""
    setting = os.environ.get(PROGRESS_ENV, "").split()
    if len(setting) != 3:
        return
    try:
        total, unit, start = int(setting[0]), setting[1], float(setting[2])
        path = progress_file(sweep_dir, start)
        record = f"{num:>12d} {time.time():>18.3f}\n".encode()
        fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            os.write(fd, record)
            done = os.fstat(fd).st_size // RECORD
        finally:
            os.close(fd)
    except (OSError, ValueError):  # progress is a courtesy: never fails a job
        return
    say(progress_line("sweep", min(done, total), total, unit, time.time() - start))


def clock(seconds: float) -> str:
    seconds = max(0, int(round(seconds)))
    hours, rest = divmod(seconds, 3600)
    return f"{hours}:{rest // 60:02d}:{rest % 60:02d}" if hours else f"{rest // 60}:{rest % 60:02d}"


def finished(run_dir: Path) -> bool:
    """A finished run or sweep job: ``metrics.csv`` (written last) and no ``FAILED``."""
    return (run_dir / "metrics.csv").is_file() and not (run_dir / "FAILED").is_file()


def sweep_job(work: Work, done: Callable[[Path], bool] = finished) -> str:
    """Run ``work`` as one sweep job: "ok", "failed" (``FAILED`` recorded), "skipped" (a
    resumed sweep's job that ``done`` says finished before) or "running" (another process
    runs it now: :mod:`.joblock`)."""
    hc = HydraConfig.get()
    with logged():
        outcome = _sweep_job(work, hc, done)  # Ctrl-C: no progress line, the sweep stops
        try:
            if outcome != "running":  # that one counts where it runs
                say_progress(Path(str(hc.sweep.dir)), int(hc.job.num))
        except BrokenPipeError:  # the job is done; the next one is not started
            output_closed()
    return outcome


def _sweep_job(work: Work, hc: Any, finished_before: Callable[[Path], bool]) -> str:
    if SIGNALS["terminated"]:  # a SIGTERM that a callback swallowed: no further job starts
        raise Terminated
    if SIGNALS["output_closed"] and os.getpid() == SWEEP_PROCESS["pid"]:
        raise OutputClosed  # as SIGPIPE would stop it, but between jobs: nothing half-written
    run_dir = Path(hc.runtime.output_dir)
    with holding(run_dir) as other:  # one process a job, however many launches ask for it
        if other is not None:
            say(f"job {hc.job.num}: running in another process ({other}): skipped")
            return "running"
        return _run_job(work, hc, run_dir, finished_before)


def _run_job(work: Work, hc: Any, run_dir: Path, finished_before: Callable[[Path], bool]) -> str:
    done = finished_before(run_dir)
    if os.environ.get(RESUME_ENV) == "1" and done:
        say(f"job {hc.job.num}: finished before, skipped")
        return "skipped"
    for stale in ("FAILED", "metrics.csv", JOB_TIME):
        (run_dir / stale).unlink(missing_ok=True)
    start = time.perf_counter()
    try:
        work(run_dir, dict(hc.runtime.choices))
    except KeyboardInterrupt as exc:  # the whole sweep stops; this job is not finished
        mark_failed(run_dir, stopped(exc)[0])
        raise
    except BrokenPipeError:  # a line to a closed output pipe: the job's files say if it is done
        output_closed()
        write_job_time(run_dir, time.perf_counter() - start)
        if finished_before(run_dir):  # complete before the line that failed
            return "ok"
        mark_failed(run_dir, stopped(OutputClosed())[0])
        return "failed"
    except Exception as exc:  # noqa: BLE001 (recorded; the sweep reports it on one line)
        reason = str(exc) if isinstance(exc, UsageError) else f"{type(exc).__name__}: {exc}"
        mark_failed(run_dir, reason)
        write_job_time(run_dir, time.perf_counter() - start)
        print(f"job {hc.job.num} failed: {reason}", file=sys.stderr)
        return "failed"
    write_job_time(run_dir, time.perf_counter() - start)
    return "ok"
