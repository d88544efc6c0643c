"""The bad-input error every layer above core raises (a leaf: it imports nothing)."""

from __future__ import annotations


class UsageError(Exception):
    """A bad configuration or input: the message is the one line shown to the user (exit 2)."""
