"""The fine level of the database (``roombots build-db --resolution fine``, issue 13): the same
rows on one process, on the process pool and on a Dask ``LocalCluster``; resumable; every
stored cloud is the kernel's cloud of its fine key; the roadmap's tables and checksum are
those of the build without it; the store loads it and the fallback uses it without computing."""

from __future__ import annotations

import sqlite3
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from db.build import build_database, fine_level_keys, partial_path
from db.errors import DatabaseError
from db.store import open_store
from roombots.clouds.api import compute_clouds
from roombots.planning import fine
from roombots.planning.fallback import FineClouds
from tests.db.conftest import SMALL, content

FINE: dict[str, Any] = {**SMALL, "fine": True, "limit": 2}
"""SMALL with the fine level of its first 2 start classes (144 fine keys)."""


def fine_rows(path: Path) -> list[tuple[Any, ...]]:
    con = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    try:
        return con.execute("SELECT * FROM fine_clouds ORDER BY 1, 2").fetchall()
    finally:
        con.close()


@pytest.fixture(scope="module")
def fine_db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("fine") / "fine.sqlite"
    build_database(out, workers=1, **FINE)
    return out


def test_fine_level_is_additive(fine_db: Path, small_db: tuple[Path, Any]) -> None:
    """Roadmap rows and checksum equal the build without the fine level; only meta's
    build_params and fine entries are new."""
    plain = content(small_db[0])
    with_fine = content(fine_db)
    for table in ("milestones", "edges", "direct_clouds"):
        assert with_fine[table] == plain[table]
    meta_plain, meta_fine = dict(plain["meta"]), dict(with_fine["meta"])
    assert meta_fine["checksum"] == meta_plain["checksum"]
    assert set(meta_fine) - set(meta_plain) == {"fine"}
    assert {k for k in meta_plain if meta_plain[k] != meta_fine[k]} == {"build_params"}
    con = sqlite3.connect(f"file:{small_db[0]}?mode=ro", uri=True)
    try:  # the plain build has no fine table at all
        assert con.execute("SELECT COUNT(*) FROM sqlite_master WHERE name = 'fine_clouds'"
                           ).fetchone()[0] == 0
    finally:
        con.close()


def test_stored_fine_clouds_are_the_kernels(fine_db: Path) -> None:
    with open_store(fine_db) as store:
        assert store.fine_levels() == ["SRS"]
        store.verify()
        level = store.fine_level("SRS")
        assert level is not None
        codes, offsets, boxes, sc = level
    assert np.array_equal(codes, fine_level_keys(2)) and len(codes) == 144
    pick = np.arange(0, 144, 7)
    a, b = fine.moves_from_fine_keys(fine.unpack_keys(codes[pick]))
    for i, c in zip(pick.tolist(), compute_clouds(a, b, "SRS"), strict=True):
        assert sorted(boxes[offsets[i]:offsets[i + 1]].tolist()) == sorted(c.boxes.tolist())
        assert bool(sc[i]) == (c.self_collision is not None)
    clouds = FineClouds("SRS")
    clouds.load(codes, offsets, boxes, sc)
    hit = clouds.get(int(codes[5]))
    assert hit is not None and clouds.computed == 0 and clouds.stored == 144


def test_pool_and_dask_builds_have_the_same_fine_rows(fine_db: Path, tmp_path: Path) -> None:
    from dask.distributed import LocalCluster

    pool = tmp_path / "pool.sqlite"
    build_database(pool, workers=2, **FINE)
    assert fine_rows(pool) == fine_rows(fine_db)
    assert content(pool) == content(fine_db)
    out = tmp_path / "dask.sqlite"
    with LocalCluster(n_workers=1, threads_per_worker=2, processes=False, protocol="tcp://",
                      host="127.0.0.1", dashboard_address=None) as cluster:
        build_database(out, scheduler=cluster.scheduler_address, **FINE)
    assert fine_rows(out) == fine_rows(fine_db)
    assert content(out) == content(fine_db)


def test_interrupted_fine_build_resumes(fine_db: Path, tmp_path: Path) -> None:
    out = tmp_path / "resume.sqlite"
    seen: list[int] = []

    class Stop(Exception):
        pass

    def progress(done: int, total: int) -> None:
        seen.append(done)
        if len(seen) == 6:  # after a few chunks committed
            raise Stop

    with pytest.raises(Stop):
        build_database(out, workers=1, progress=progress, **FINE)
    assert not out.exists() and partial_path(out).exists()
    res = build_database(out, workers=1, **FINE)
    assert res.tasks_resumed >= 5
    assert fine_rows(out) == fine_rows(fine_db)
    assert content(out) == content(fine_db)


def test_corrupt_fine_level_fails_verify(fine_db: Path, tmp_path: Path) -> None:
    bad = tmp_path / "bad.sqlite"
    bad.write_bytes(fine_db.read_bytes())
    con = sqlite3.connect(bad)
    con.execute("UPDATE fine_clouds SET self_collides = 1 - self_collides WHERE key = "
                "(SELECT MIN(key) FROM fine_clouds)")
    con.commit()
    con.close()
    with open_store(bad) as store, pytest.raises(DatabaseError, match="fine level"):
        store.verify()


def test_cli_resolution_fine(tmp_path: Path) -> None:
    out = tmp_path / "cli.sqlite"
    proc = subprocess.run([sys.executable, "-m", "cli", "build-db", "--out", str(out),
                           "--connection", "SRS", "--limit", "1", "--max-end-displacement",
                           "0.08", "--resolution", "fine", "--workers", "1", "--no-progress"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    with open_store(out) as store:
        assert store.fine_levels() == ["SRS"]
        assert store.info()["fine"]["counts"]["SRS"]["keys"] == 72
    bad = subprocess.run([sys.executable, "-m", "cli", "build-db", "--out", str(out),
                          "--resolution", "finest"], capture_output=True, text=True,
                         timeout=60)
    assert bad.returncode != 0 and "resolution" in bad.stderr
