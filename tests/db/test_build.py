"""The database builder: content against compute_clouds, grid extent, determinism across
executors (local processes, Dask), safety and resumption after SIGKILL."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import sqlite3
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from db.build import BuildResult, build_database, database_hash, partial_path, verify_database
from db.errors import DatabaseError
from roombots import model
from roombots.clouds.api import compute_clouds
from roombots.clouds.eetl import eetl
from roombots.model.grid import Grid
from roombots.model.motion import simulate_moves
from roombots.model.shapes import shape_table
from roombots.planning.milestones import neighbour_pairs, wrapped_increments
from tests.db.conftest import SMALL, content

REPO = Path(__file__).resolve().parents[2]


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _edges(path: Path, connection: str = "SRS") -> list[tuple]:  # type: ignore[type-arg]
    con = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    try:
        return con.execute(
            "SELECT src, dst, cloud, cloud_size, duration, eetl FROM edges "
            "WHERE connection = ? ORDER BY src, dst", (connection,)
        ).fetchall()
    finally:
        con.close()


def _meta(path: Path) -> dict:  # type: ignore[type-arg]
    con = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    try:
        return {k: json.loads(v) for k, v in con.execute("SELECT key, value FROM meta")}
    finally:
        con.close()


@pytest.mark.parametrize("which", ["small_db", "mirror_db"])
def test_edges_hold_the_clouds_of_the_moves(which: str, request: pytest.FixtureRequest) -> None:
    """Every stored cloud (computed once per representative key, then mirrored and turned)
    is the cloud compute_clouds gives for the edge's own move."""
    path, result = request.getfixturevalue(which)
    meta = _meta(path)
    grid = Grid(tuple(meta["grid"]["lo"]), tuple(meta["grid"]["shape"]))  # type: ignore[arg-type]
    all_boxes = []
    for connection in meta["connections"]:
        table = shape_table(connection)
        src, dst = neighbour_pairs(table, SMALL["neighbours"], sources=[0, 1])
        qa = table.q_rad[src]
        qb = qa + wrapped_increments(qa, table.q_rad[dst])
        clouds = compute_clouds(qa, qb, connection)
        free = [c.self_collision is None for c in clouds]
        stored = {(r[0], r[1]): r for r in _edges(path, connection)}
        # Every neighbour move that does not self-collide is an edge, and only those.
        assert set(stored) == {(int(s), int(d)) for s, d, f in
                               zip(src, dst, free, strict=True) if f}
        counts = meta["counts"][connection]
        assert counts["edges"] == sum(free) == result.edges[connection]
        assert counts["self_colliding_dropped"] == len(src) - sum(free)
        assert counts["neighbour_moves"] == len(src)
        durations = simulate_moves(qa, qb).durations
        lengths = eetl(qa, qb, connection)
        for k, (s, d, c) in enumerate(zip(src, dst, clouds, strict=True)):
            if c.self_collision is not None:
                continue
            row = stored[(int(s), int(d))]
            words = np.frombuffer(row[2], dtype="<u8")
            assert np.array_equal(grid.boxes_from_words(words),
                                  grid.boxes_from_words(c.words(grid)))
            assert row[3] == c.size
            assert row[4] == pytest.approx(durations[k])
            assert row[5] == pytest.approx(lengths[k])
            all_boxes.append(c.boxes)
    # The grid is the smallest centred one holding every cloud.
    reach = np.abs(np.concatenate(all_boxes)).max(axis=0)
    assert list(grid.lo) == (-reach).tolist()
    assert meta["grid"]["half_extent"] == reach.tolist()
    assert meta["grid_extent_edges"] == reach.tolist()


def test_mirrored_build_computes_fewer_clouds(mirror_db: tuple[Path, BuildResult]) -> None:
    meta = _meta(mirror_db[0])
    # SRZ's clouds come from SRS moves; PAR's from the smaller of each key and its mirror.
    assert set(meta["clouds_computed"]) == {"SRS", "PAR"}
    assert meta["clouds_computed"]["PAR"] <= meta["counts"]["PAR"]["distinct_clouds"]


def test_meta_records_the_parameters(small_db: tuple[Path, BuildResult]) -> None:
    path, result = small_db
    meta = _meta(path)
    assert meta["schema_version"] == 1
    assert meta["model_hash"] == database_hash()
    assert meta["model_constants_hash"] == model.model_hash()
    assert meta["neighbours"]["max_end_displacement"] == 0.08
    assert meta["connections"] == ["SRS"]
    assert meta["limit"] == 2
    assert meta["checksum"] == result.checksum
    assert meta["counts"]["SRS"]["milestones"] == 1296
    assert {"date", "duration_s"} <= set(meta["build"])
    assert not partial_path(path).exists()
    assert verify_database(path)["checksum"] == result.checksum


def test_process_pool_gives_the_same_content(
    small_db: tuple[Path, BuildResult], tmp_path: Path
) -> None:
    out = tmp_path / "pool.sqlite"
    result = build_database(out, workers=2, **SMALL)
    assert result.checksum == small_db[1].checksum
    assert content(out) == content(small_db[0])


def test_dask_cluster_gives_the_same_content(
    small_db: tuple[Path, BuildResult], tmp_path: Path
) -> None:
    from dask.distributed import LocalCluster

    out = tmp_path / "dask.sqlite"
    with LocalCluster(n_workers=1, threads_per_worker=2, processes=False, protocol="tcp://",
                      host="127.0.0.1", dashboard_address=None) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        result = build_database(out, scheduler=cluster.scheduler_address, **SMALL)
    assert result.checksum == small_db[1].checksum
    assert content(out) == content(small_db[0])


def _count_done(partial: Path) -> int:
    try:
        con = sqlite3.connect(f"file:{partial}?mode=ro", uri=True, timeout=0.2)
        try:
            return int(con.execute("SELECT COUNT(*) FROM build_work").fetchone()[0])
        finally:
            con.close()
    except sqlite3.Error:
        return 0


def test_sigkill_leaves_the_old_database_and_the_rerun_resumes(
    small_db: tuple[Path, BuildResult], tmp_path: Path
) -> None:
    out = tmp_path / "roombots.sqlite"
    # The old database: a different (smaller) build at the same path.
    old = build_database(out, workers=1, **{**SMALL, "limit": 1})
    old_sha = _sha(out)
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    # A real build in its own process whose progress callback (called after each committed
    # task) reports on stdout and then waits for this test: it is killed after two tasks.
    script = (
        "import sys\n"
        "from db.build import build_database\n"
        "from tests.db.conftest import SMALL\n"
        "def progress(done, total):\n"
        "    print(done, total, flush=True)\n"
        "    sys.stdin.readline()\n"
        f"build_database({str(out)!r}, workers=1, progress=progress, "
        "**{**SMALL, 'chunk_size': 4})\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", script], cwd=REPO, env=env, text=True,
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    partial = partial_path(out)
    try:
        assert proc.stdin is not None and proc.stdout is not None
        lines = []
        while len(lines) < 3:  # the resumed count, then two committed tasks
            line = proc.stdout.readline()
            assert line, proc.stderr.read() if proc.stderr else "the build stopped"
            lines.append(line)
            if len(lines) < 3:
                proc.stdin.write("\n")
                proc.stdin.flush()
        assert _count_done(partial) == 2
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    assert _sha(out) == old_sha, "a killed build must not touch the old database"
    assert _meta(out)["checksum"] == old.checksum
    assert partial.exists()
    done = _count_done(partial)
    assert done >= 2
    resumed = build_database(out, workers=1, **{**SMALL, "chunk_size": 4})
    assert resumed.tasks_resumed >= done
    # The first tasks are cloud chunks of 4 moves: at least 2 of them were not recomputed.
    total_clouds = sum(_meta(out)["clouds_computed"].values())
    assert resumed.clouds_computed <= total_clouds - 8
    assert not partial.exists()
    assert content(out) == content(small_db[0])


def test_stale_partial_of_other_parameters_is_discarded(
    small_db: tuple[Path, BuildResult], tmp_path: Path
) -> None:
    out = tmp_path / "x.sqlite"
    partial = partial_path(out)
    partial.write_bytes(b"not a database at all")
    result = build_database(out, workers=1, **SMALL)
    assert result.tasks_resumed == 0
    assert content(out) == content(small_db[0])


def test_verify_detects_a_changed_blob(small_db: tuple[Path, BuildResult], tmp_path: Path) -> None:
    out = tmp_path / "tampered.sqlite"
    out.write_bytes(small_db[0].read_bytes())
    con = sqlite3.connect(out)
    con.execute("UPDATE edges SET cloud = zeroblob(length(cloud)) "
                "WHERE (src, dst) = (SELECT src, dst FROM edges ORDER BY src, dst LIMIT 1)")
    con.commit()
    con.close()
    with pytest.raises(DatabaseError, match="checksum"):
        verify_database(out)


def test_bad_arguments_are_value_errors(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="connection"):
        build_database(tmp_path / "a.sqlite", connections=["XYZ"], limit=1)
    with pytest.raises(ValueError, match="limit"):
        build_database(tmp_path / "a.sqlite", connections=["SRS"], limit=0)
    with pytest.raises(ValueError, match="direct_pairs"):
        build_database(tmp_path / "a.sqlite", connections=["SRS"], direct_pairs=["PAR"], limit=1)
    assert not (tmp_path / "a.sqlite").exists()


def _edge_boxes(path: Path, connection: str) -> dict[tuple[int, int], list[list[int]]]:
    meta = _meta(path)
    grid = Grid(tuple(meta["grid"]["lo"]), tuple(meta["grid"]["shape"]))  # type: ignore[arg-type]
    return {(r[0], r[1]): grid.boxes_from_words(np.frombuffer(r[2], dtype="<u8")).tolist()
            for r in _edges(path, connection)}


def test_first_stage_is_served_early_and_the_full_build_is_unchanged(
    mirror_db: tuple[Path, BuildResult], tmp_path: Path
) -> None:
    """With ``first=``, the first connection type's database is written (checked, renamed
    into place) as soon as its tasks are done, while the rest is still to do; the full
    database is the same as without ``first`` and the first-stage file goes away."""
    from db.build import first_stage_path
    from db.store import open_store

    out = tmp_path / "staged.sqlite"
    seen: dict[str, object] = {}

    def on_first(stage: Path) -> None:
        assert stage == first_stage_path(out)
        assert not out.exists()  # the full database is not there yet
        with open_store(stage) as store:
            seen["connections"] = [c.value for c in store.connections]
        seen["PAR"] = _edge_boxes(stage, "PAR")
        seen["done"] = _count_done(partial_path(out))

    result = build_database(out, workers=1, first="PAR", on_first=on_first,
                            **{**SMALL, "connections": ["SRZ", "PAR"]})
    assert seen["connections"] == ["PAR"]
    assert 0 < seen["done"] < result.tasks_total  # type: ignore[operator]
    assert seen["PAR"] == _edge_boxes(mirror_db[0], "PAR")
    assert result.checksum == mirror_db[1].checksum
    assert content(out) == content(mirror_db[0])
    assert not first_stage_path(out).exists()
    with pytest.raises(ValueError, match="first"):
        build_database(tmp_path / "b.sqlite", workers=1, first="PER", **SMALL)
