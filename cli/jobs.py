"""The run-directory and failure protocol, in one place, for every command's Hydra task.

A run writes into its Hydra run directory and ``metrics.csv`` last. A run that fails leaves
``FAILED`` with its one-line reason: a bad configuration (:class:`UsageError`) exits 2, any
other error exits 1, both with one line on stderr and no traceback. A sweep job never raises
or exits (a ``SystemExit`` in a joblib worker would kill its siblings): it records ``FAILED``
and returns "failed", and with ``--resume`` a finished job is skipped.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from hydra.core.hydra_config import HydraConfig

from .errors import UsageError
from .files import JOB_TIME, mark_failed, write_job_time

RESUME_ENV = "ACKERMANN_SWEEP_RESUME"  # "1" in a resumed sweep's jobs (set through Hydra)
Work = Callable[[Path, dict[str, Any]], Any]  # work(run_dir, config-group choices)


def run_task(command: str, work: Work, publish: Work | None = None) -> None:
    """Run ``work`` as the one run of ``ackermann <command>`` (exit codes above), then
    ``publish`` (copies of the finished run's files elsewhere): a failure there exits 1 with
    one line but leaves the run directory as it is, complete."""
    hc = HydraConfig.get()
    run_dir = Path(hc.runtime.output_dir)
    picked = dict(hc.runtime.choices)
    try:
        work(run_dir, picked)
    except UsageError as exc:
        mark_failed(run_dir, str(exc))
        print(f"ackermann {command}: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    except Exception as exc:  # noqa: BLE001 (recorded, then reported on one line)
        mark_failed(run_dir, f"{type(exc).__name__}: {exc}")
        print(f"ackermann {command}: run failed: {type(exc).__name__}: {exc} "
              f"(details in {run_dir})", file=sys.stderr)  # fmt: skip
        raise SystemExit(1) from None
    if publish is not None:
        try:
            publish(run_dir, picked)
        except Exception as exc:  # noqa: BLE001 (reported on one line; the run is complete)
            print(f"ackermann {command}: could not publish the result: {type(exc).__name__}: "
                  f"{exc} (the run itself is complete in {run_dir})", file=sys.stderr)  # fmt: skip
            raise SystemExit(1) from None
    print(f"run directory: {run_dir}")


def sweep_job(work: Work) -> str:
    """Run ``work`` as one sweep job: "ok", "failed" (``FAILED`` recorded) or "skipped"."""
    hc = HydraConfig.get()
    run_dir = Path(hc.runtime.output_dir)
    done = (run_dir / "metrics.csv").is_file() and not (run_dir / "FAILED").is_file()
    if os.environ.get(RESUME_ENV) == "1" and done:
        print(f"job {hc.job.num}: finished before, skipped")
        return "skipped"
    for stale in ("FAILED", "metrics.csv", JOB_TIME):
        (run_dir / stale).unlink(missing_ok=True)
    start = time.perf_counter()
    try:
        work(run_dir, dict(hc.runtime.choices))
    except Exception as exc:  # noqa: BLE001 (recorded; the sweep reports it on one line)
        reason = str(exc) if isinstance(exc, UsageError) else f"{type(exc).__name__}: {exc}"
        mark_failed(run_dir, reason)
        write_job_time(run_dir, time.perf_counter() - start)
        print(f"job {hc.job.num} failed: {reason}", file=sys.stderr)
        return "failed"
    write_job_time(run_dir, time.perf_counter() - start)
    return "ok"
