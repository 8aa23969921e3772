"""Errors of the database layer."""

from __future__ import annotations

import os


class DatabaseError(ValueError):
    """A database that cannot be served from: missing, corrupt or truncated, another schema
    version or another model hash. The message says which and what command to run."""


REBUILD_HINT = "run `roombots build-db` to build it"
"""What to do about most database problems (see :func:`rebuild_hint` for one file)."""


def rebuild_hint(path: str | os.PathLike[str] | None = None) -> str:
    """The command that rebuilds the database at ``path`` (the default one without it)."""
    if path is None:
        return REBUILD_HINT
    return f"run `roombots build-db --out {os.fspath(path)}` to rebuild it"
