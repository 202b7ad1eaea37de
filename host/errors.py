"""The host's exception tree: every error a user can fix carries its message and exit status."""

from __future__ import annotations


class HostError(Exception):
    """Base of all host errors; the message tells the user what to fix."""

    exit_status = 1


class UsageError(HostError):
    """Bad input from the user (scenario file, CSV, arguments): exit status 2."""

    exit_status = 2


class DynamicsError(HostError):
    """The shared C dynamics reported a failure (singular matrix, non-finite value)."""
