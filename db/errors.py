"""Errors of the database layer."""

from __future__ import annotations


class DatabaseError(ValueError):
    """A database that cannot be served from: missing, corrupt or truncated, another schema
    version or another model hash. The message says which and what command to run."""


REBUILD_HINT = "run `roombots build-db` to build it"
"""What to do about most database problems."""
