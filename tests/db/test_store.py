"""The read side: roadmaps and milestones from a real build, and every refusal."""

from __future__ import annotations

import json
import shutil
import sqlite3
from pathlib import Path

import numpy as np
import pytest

from db.build import BuildResult, partial_path
from db.errors import DatabaseError
from db.store import open_store
from roombots.clouds.api import CloudSettings
from roombots.model.shapes import shape_table


def _copy(small_db: tuple[Path, BuildResult], tmp_path: Path, name: str = "copy.sqlite") -> Path:
    out = tmp_path / name
    shutil.copyfile(small_db[0], out)
    return out


def _set_meta(path: Path, key: str, value: object) -> None:
    con = sqlite3.connect(path)
    con.execute("UPDATE meta SET value = ? WHERE key = ?", (json.dumps(value), key))
    con.commit()
    con.close()


def test_roadmap_arrays_match_the_table(small_db: tuple[Path, BuildResult]) -> None:
    path, result = small_db
    with open_store(path) as store:
        rm = store.roadmap("SRS")
        assert rm.n_edges == result.edges["SRS"]
        assert rm.words.shape == (rm.n_edges, store.grid.n_words)
        assert rm.words.dtype == np.uint64
        assert store.roadmap("srs") is rm  # cached
        con = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
        rows = con.execute("SELECT src, dst, cloud, cloud_size, duration, eetl FROM edges "
                           "ORDER BY src, dst").fetchall()
        con.close()
        ms = store.milestones("SRS")
        for e, (s, d, blob, size, dur, length) in enumerate(rows):
            assert (ms.ids[rm.src[e]], ms.ids[rm.dst[e]]) == (s, d)
            assert np.array_equal(rm.words[e], np.frombuffer(blob, dtype="<u8"))
            assert len(store.grid.boxes_from_words(rm.words[e])) == size == rm.cloud_size[e]
            assert rm.duration[e] == dur and rm.eetl is not None and rm.eetl[e] == length


def test_milestones_are_the_shape_positions(small_db: tuple[Path, BuildResult]) -> None:
    with open_store(small_db[0]) as store:
        ms = store.milestones("SRS")
        table = shape_table("SRS")
        assert np.array_equal(ms.ids, np.arange(1296))
        assert np.array_equal(ms.q_move, table.q_move)
        assert np.allclose(ms.q_rad, table.q_rad)
        assert np.array_equal(ms.element_boxes, table.element_boxes)
        assert np.allclose(ms.end_position, table.end_position)
        assert ms.names == table.names and ms.kinds == table.kinds
        rm = store.roadmap("SRS")
        assert np.array_equal(rm.element_boxes, table.element_boxes)
        with pytest.raises(ValueError, match="milestone id"):
            ms.row_of([5000])


def test_edge_index_finds_every_edge(small_db: tuple[Path, BuildResult]) -> None:
    with open_store(small_db[0]) as store:
        rm = store.roadmap("SRS")
        index = store.edge_index("SRS")
        found = index.find_many(rm.src, rm.dst)
        assert np.array_equal(found, np.arange(rm.n_edges))
        e = rm.n_edges // 2
        assert index.find(int(rm.src[e]), int(rm.dst[e])) == e
        assert index.find(int(rm.src[e]), int(rm.src[e])) is None  # no self edge
        assert index.find_many([-1, 1295], [0, 1294])[0] == -1
        assert index.find(int(rm.src[e]), int(rm.dst[e])) == rm.edge_between(
            int(rm.src[e]), int(rm.dst[e]))


def test_info_and_grid(small_db: tuple[Path, BuildResult]) -> None:
    path, result = small_db
    with open_store(path) as store:
        info = store.info()
        assert info["connections"] == ["SRS"] and store.connections[0].value == "SRS"
        assert info["counts"]["SRS"]["edges"] == result.edges["SRS"]
        assert info["grid"]["n_bits"] == store.grid.n_bits == result.grid.n_bits
        assert info["checksum"] == result.checksum
        json.dumps(info)
        store.verify()
        with pytest.raises(ValueError, match="connection"):
            store.roadmap("PAR")
        with pytest.raises(DatabaseError, match="--direct-pairs"):
            store.direct_cloud("SRS", 0, 1)


def test_opened_read_only(small_db: tuple[Path, BuildResult]) -> None:
    with open_store(small_db[0]) as store, pytest.raises(sqlite3.OperationalError,
                                                         match="readonly"):
        store._con.execute("DELETE FROM edges")


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(DatabaseError, match=r"missing file.*roombots build-db"):
        open_store(tmp_path / "nope.sqlite")


def test_not_sqlite(tmp_path: Path) -> None:
    p = tmp_path / "text.sqlite"
    p.write_text("hello, this is not a database\n" * 200)
    with pytest.raises(DatabaseError, match=r"not SQLite.*roombots build-db"):
        open_store(p)


def test_truncated_file(small_db: tuple[Path, BuildResult], tmp_path: Path) -> None:
    p = _copy(small_db, tmp_path)
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2])
    with pytest.raises(DatabaseError, match=r"truncated.*roombots build-db"):
        open_store(p)


def test_corrupt_pages(small_db: tuple[Path, BuildResult], tmp_path: Path) -> None:
    p = _copy(small_db, tmp_path)
    data = bytearray(p.read_bytes())
    page = 4096
    for k in range(2 * page, len(data) - page, 3 * page):  # scribble over many pages
        data[k + 16: k + 400] = b"\xa5" * 384
    p.write_bytes(bytes(data))
    with pytest.raises(DatabaseError, match=r"(?s)corrupt.*roombots build-db"):
        store = open_store(p)
        store.roadmap("SRS")  # if the header pages survived, reading the edges fails
        store.verify()


def test_other_schema_version(small_db: tuple[Path, BuildResult], tmp_path: Path) -> None:
    p = _copy(small_db, tmp_path)
    _set_meta(p, "schema_version", 99)
    with pytest.raises(DatabaseError, match=r"schema version 99.*roombots build-db"):
        open_store(p)


def test_other_model_hash(small_db: tuple[Path, BuildResult], tmp_path: Path) -> None:
    p = _copy(small_db, tmp_path)
    _set_meta(p, "model_hash", "0123456789abcdef")
    with pytest.raises(DatabaseError, match=r"model hash 0123456789abcdef.*roombots build-db"):
        open_store(p)
    # The same file checked against other cloud parameters is refused too.
    with pytest.raises(DatabaseError, match="model hash"):
        open_store(small_db[0], cloud=CloudSettings(accuracy=0.004))


def test_unfinished_build(small_db: tuple[Path, BuildResult], tmp_path: Path) -> None:
    p = _copy(small_db, tmp_path)
    con = sqlite3.connect(p)
    con.execute("CREATE TABLE build_work (task TEXT PRIMARY KEY, payload BLOB)")
    con.commit()
    con.close()
    with pytest.raises(DatabaseError, match="unfinished"):
        open_store(p)


def test_wrong_row_count(small_db: tuple[Path, BuildResult], tmp_path: Path) -> None:
    p = _copy(small_db, tmp_path)
    con = sqlite3.connect(p)
    con.execute("DELETE FROM edges WHERE (src, dst) = "
                "(SELECT src, dst FROM edges ORDER BY src, dst LIMIT 1)")
    con.commit()
    con.close()
    with pytest.raises(DatabaseError, match="rows"):
        open_store(p)
    assert not partial_path(p).exists()


def test_direct_clouds(tmp_path: Path) -> None:
    """A build with the direct clouds of one source: the stored clouds are the absolute moves."""
    from db.build import build_database
    from roombots.clouds.api import compute_clouds
    from tests.db.conftest import SMALL

    out = tmp_path / "direct.sqlite"
    build_database(out, workers=1, direct_pairs=True, **{**SMALL, "limit": 1, "chunk_size": 64})
    table = shape_table("SRS")
    flat = np.nonzero(table.q_move[:, 5] == 0)[0]
    src = int(flat[0])
    with open_store(out) as store:
        assert store.has_direct("SRS")
        assert store.info()["counts"]["SRS"]["direct_clouds"] == len(flat) == 432
        picks = [int(j) for j in flat[[0, 7, 100, 431]]]
        qa = np.repeat(table.q_rad[[src]], len(picks), axis=0)
        qb = table.q_rad[picks]  # absolute targets, joint 5 at 0 on both ends
        expected = compute_clouds(qa, qb, "SRS")
        for j, c in zip(picks, expected, strict=True):
            got = store.direct_cloud("SRS", src, j)
            assert np.array_equal(got.boxes, np.unique(c.boxes, axis=0))
            assert got.duration_s == pytest.approx(c.duration_s)
            assert (got.self_collision is None) == (c.self_collision is None)
            # Any milestone stands for its twin with joint 5 at 0 (the last servo is ignored).
            twin_src = int(np.nonzero((table.q_move[:, :5] == table.q_move[src, :5]).all(axis=1)
                                      & (table.q_move[:, 5] == 1))[0][0])
            again = store.direct_cloud("SRS", twin_src, j)
            assert np.array_equal(again.boxes, got.boxes)
        with pytest.raises(DatabaseError, match="direct cloud"):
            store.direct_cloud("SRS", int(flat[1]), src)  # not a source of this limited build
