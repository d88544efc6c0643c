"""The user-error type every layer of the CLI raises (a leaf: it imports nothing)."""

from __future__ import annotations


class UsageError(Exception):
    """A bad configuration or input: the message is the one line shown to the user (exit 2)."""
