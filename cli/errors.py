"""The user-error type every layer of the CLI raises, and how a run was stopped (a leaf: it
imports nothing)."""

from __future__ import annotations


class UsageError(Exception):
    """A bad configuration or input: the message is the one line shown to the user (exit 2)."""


class Terminated(KeyboardInterrupt):
    """SIGTERM (a scheduler's time limit, ``kill``): stops a run as Ctrl-C does (exit 143)."""


# set when SIGTERM came: an exception raised inside a garbage-collector or weakref callback is
# swallowed by Python, so the sweep checks this between jobs and the exit status follows it
SIGNALS = {"terminated": False}


def stopped(exc: BaseException) -> tuple[str, int]:
    """(the reason recorded in ``FAILED``, the exit code) of a run stopped by ``exc``."""
    if isinstance(exc, Terminated):
        return "terminated (SIGTERM)", 143
    return "interrupted (Ctrl-C)", 130
