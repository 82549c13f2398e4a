"""Errors a user can act on (kept free of heavy imports so the CLI can catch them cheaply)."""

from __future__ import annotations


class CheckpointError(RuntimeError):
    """A checkpoint that cannot be trusted or does not fit this run."""


class SolveInterrupted(RuntimeError):
    """A solver stopped by SIGINT (OSQP catches SIGINT during a solve and returns its
    ``interrupted`` status): the partial iterate is never used as a result."""


class Interrupted(RuntimeError):
    """A command stopped by SIGINT or SIGTERM at a safe point; the message says how to
    continue. ``signum`` is the signal's number (the CLI exits with 128 + signum)."""

    def __init__(self, message: str, signum: int) -> None:
        super().__init__(message, signum)  # both in args: it pickles (reproduce's processes)
        self.signum = signum

    def __str__(self) -> str:
        return str(self.args[0])
