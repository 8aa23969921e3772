"""Small database builds shared by the db tests (one connection type, a few sources)."""

from __future__ import annotations

import sqlite3
from pathlib import Path
from typing import Any

import pytest

from db.build import BuildResult, build_database
from roombots.planning.milestones import NeighbourSettings

SMALL: dict[str, Any] = {
    "connections": ["SRS"],
    "neighbours": NeighbourSettings(max_end_displacement=0.08),
    "limit": 2,
    "chunk_size": 8,
}
"""A build small enough for tests: SRS, 2 source milestones, 8 cm neighbourhood."""

SMALL_ARGS = ["--connection", "SRS", "--limit", "2", "--max-end-displacement", "0.08"]
"""The same on the command line."""


def content(path: Path) -> dict[str, Any]:
    """Everything in a database except the ``build`` entry of meta (date, duration, workers)."""
    con = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    try:
        out: dict[str, Any] = {}
        for table in ("milestones", "edges", "direct_clouds"):
            out[table] = con.execute(f"SELECT * FROM {table} ORDER BY 1, 2, 3").fetchall()
        out["meta"] = con.execute(
            "SELECT key, value FROM meta WHERE key != 'build' ORDER BY key").fetchall()
        return out
    finally:
        con.close()


@pytest.fixture(scope="session")
def small_db(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, BuildResult]:
    """The small build, in this process (workers=1)."""
    path = tmp_path_factory.mktemp("db") / "small.sqlite"
    result = build_database(path, workers=1, **SMALL)
    return path, result


@pytest.fixture(scope="session")
def mirror_db(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, BuildResult]:
    """The small build of SRZ and PAR, whose clouds come from mirrored representatives."""
    path = tmp_path_factory.mktemp("db") / "mirror.sqlite"
    result = build_database(path, workers=1, **{**SMALL, "connections": ["SRZ", "PAR"]})
    return path, result
