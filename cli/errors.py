"""The user-error type every layer of the CLI raises (the config's own,
:class:`ackermann.conf.errors.UsageError`), and how a run was stopped (a leaf: it imports
only that one)."""

from __future__ import annotations

from ackermann.conf.errors import UsageError

__all__ = ["UsageError", "Terminated", "OutputClosed", "SIGNALS", "stopped"]


class Terminated(KeyboardInterrupt):
    """SIGTERM (a scheduler's time limit, ``kill``): stops a run as Ctrl-C does (exit 143)."""


class OutputClosed(KeyboardInterrupt):
    """The reader of stdout went away (``ackermann sweep ... | head``): stops a sweep before
    its next job, as Ctrl-C does, the finished jobs kept (exit 141, as a shell reports
    SIGPIPE)."""


# set when SIGTERM came: an exception raised inside a garbage-collector or weakref callback is
# swallowed by Python, so the sweep checks this between jobs and the exit status follows it;
# and when a write to stdout found its reader gone (the sweep stops before its next job)
SIGNALS = {"terminated": False, "output_closed": False}


def stopped(exc: BaseException) -> tuple[str, int]:
    """(the reason recorded in ``FAILED``, the exit code) of a run stopped by ``exc``."""
    if isinstance(exc, Terminated):
        return "terminated (SIGTERM)", 143
    if isinstance(exc, OutputClosed):
        return "stopped: its output pipe was closed", 141
    return "interrupted (Ctrl-C)", 130
