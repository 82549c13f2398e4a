"""Errors a user can act on (kept free of heavy imports so the CLI can catch them cheaply)."""

from __future__ import annotations


class CheckpointError(RuntimeError):
    """A checkpoint that cannot be trusted or does not fit this run."""
