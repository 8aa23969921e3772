"""The read side of the cloud database: open it read-only, check it, load roadmaps.

Example::

    from db.store import open_store
    store = open_store("db/roombots.sqlite")
    roadmap = store.roadmap("SRS")        # roombots.planning.roadmap.Roadmap, bitsets (E, W) uint64
    index = store.edge_index("SRS")
    e = index.find(0, 5)                  # edge id of milestone 0 -> 5, or None

Every problem that makes a database unusable (missing file, not SQLite, truncated or
corrupt, another schema version, built for another model or cloud parameters, an
unfinished build) is a :class:`~db.errors.DatabaseError` saying which, and what to run.
"""

from __future__ import annotations

import json
import os
import sqlite3
import threading
import time
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any
from urllib.parse import quote

import numpy as np
import numpy.typing as npt

from db import DEFAULT_DB_PATH, SCHEMA_VERSION
from db.errors import DatabaseError, rebuild_hint
from db.format import database_hash, read_cloud_settings, verify_database
from roombots.clouds.api import Cloud, CloudSettings, SelfCollision
from roombots.model.constants import Connection, FloatArray, IntArray
from roombots.model.grid import U64, Grid
from roombots.planning.roadmap import Roadmap


@dataclass(frozen=True)
class Milestones:
    """The milestones of one connection type; row i is milestone ``ids[i]``.

    Attributes:
        connection: the connection type.
        ids: milestone ids (shape-table rows), shape (M,).
        q_rad: joint vectors (rad), shape (M, 6).
        q_move: joint vectors in move units, shape (M, 6) int64.
        names: shape names.
        kinds: basic shape kinds (I, L, S, 3dS, U).
        element_boxes: box of each element, shape (M, 4, 3).
        end_position: end connector position (m), shape (M, 3).
    """

    connection: Connection
    ids: IntArray
    q_rad: FloatArray
    q_move: IntArray
    names: tuple[str, ...]
    kinds: tuple[str, ...]
    element_boxes: IntArray
    end_position: FloatArray

    def __len__(self) -> int:
        return len(self.ids)

    def row_of(self, ids: npt.ArrayLike) -> IntArray:
        """Rows of milestone ids (K,); an unknown id is a ``ValueError``."""
        want = np.asarray(ids, dtype=np.int64).reshape(-1)
        rows = np.searchsorted(self.ids, want)
        rows = np.minimum(rows, len(self.ids) - 1)
        if len(want) and not np.array_equal(self.ids[rows], want):
            bad = want[self.ids[rows] != want][0]
            raise ValueError(f"milestone id: expected one of the {len(self.ids)} milestones of "
                             f"{self.connection.value}, got {int(bad)}")
        return rows


@dataclass(frozen=True)
class EdgeIndex:
    """Fast lookup of edge ids by (src, dst) rows of a roadmap.

    Attributes:
        n_milestones: M.
        codes: ``src * M + dst`` of each edge, shape (E,), sorted.
        order: edge id of each sorted code, shape (E,).
    """

    n_milestones: int
    codes: IntArray
    order: IntArray

    @classmethod
    def of(cls, roadmap: Roadmap) -> EdgeIndex:
        """The index of a roadmap's edges."""
        m = roadmap.n_milestones
        codes = roadmap.src.astype(np.int64) * m + roadmap.dst.astype(np.int64)
        order = np.argsort(codes, kind="stable").astype(np.int64)
        return cls(m, codes[order], order)

    def find_many(self, src: npt.ArrayLike, dst: npt.ArrayLike) -> IntArray:
        """Edge ids of the moves src -> dst (K,) (milestone rows); -1 where there is none."""
        s = np.asarray(src, dtype=np.int64).reshape(-1)
        d = np.asarray(dst, dtype=np.int64).reshape(-1)
        want = s * self.n_milestones + d
        pos = np.minimum(np.searchsorted(self.codes, want), max(len(self.codes) - 1, 0))
        if not len(self.codes):
            return np.full(len(want), -1, dtype=np.int64)
        hit = (self.codes[pos] == want) & (s >= 0) & (d >= 0)
        return np.where(hit, self.order[pos], -1)

    def find(self, src: int, dst: int) -> int | None:
        """Edge id of the move src -> dst (milestone rows), or ``None``."""
        e = int(self.find_many([src], [dst])[0])
        return None if e < 0 else e


class Store:
    """A cloud database opened read-only (use :func:`open_store`).

    Thread-safe: one SQLite connection behind a lock; loaded roadmaps are cached.
    """

    def __init__(self, path: Path, con: sqlite3.Connection, meta: dict[str, Any],
                 cloud_settings: CloudSettings) -> None:
        self.path = path
        self.cloud_settings = cloud_settings
        """The cloud settings the database was built with (clouds computed beside the
        stored ones must use these)."""
        self._con = con
        self._meta = meta
        self._lock = threading.Lock()
        self._roadmaps: dict[Connection, Roadmap] = {}
        self._milestones: dict[Connection, Milestones] = {}
        self._indices: dict[Connection, EdgeIndex] = {}

    # -- description --------------------------------------------------------------------------
    @cached_property
    def grid(self) -> Grid:
        """The grid every cloud bitset is over."""
        g = self._meta["grid"]
        return Grid(tuple(g["lo"]), tuple(g["shape"]))  # type: ignore[arg-type]

    @property
    def connections(self) -> tuple[Connection, ...]:
        """The connection types in the database."""
        return tuple(Connection(c) for c in self._meta["connections"])

    @property
    def meta(self) -> dict[str, Any]:
        """Every meta entry (a copy)."""
        return json.loads(json.dumps(self._meta))

    def info(self) -> dict[str, Any]:
        """A JSON-able summary: hash, schema, grid, connections, counts, build."""
        m = self._meta
        return {
            "path": str(self.path),
            "file_size": self.path.stat().st_size if self.path.exists() else None,
            "schema_version": m["schema_version"],
            "model_hash": m["model_hash"],
            "model_constants_hash": m["model_constants_hash"],
            "box_size": m["box_size"],
            "grid": {"lo": list(self.grid.lo), "shape": list(self.grid.shape),
                     "n_bits": self.grid.n_bits, "n_hex": self.grid.n_hex,
                     "n_words": self.grid.n_words},
            "connections": list(m["connections"]),
            "counts": m["counts"],
            "neighbours": m["neighbours"],
            "cloud_settings": m["cloud_settings"],
            "direct_pairs": m["direct_pairs"],
            "limit": m["limit"],
            "checksum": m["checksum"],
            "build": m["build"],
            **({"fine": m["fine"]} if "fine" in m else {}),
        }

    def _check_connection(self, connection: Connection | str) -> Connection:
        conn = Connection.parse(connection)
        if conn not in self.connections:
            raise ValueError(
                f"connection: expected one of {[c.value for c in self.connections]} (the types "
                f"in {self.path.name}), got {conn.value}; build it with "
                f"`roombots build-db --connection {conn.value}`"
            )
        return conn

    def _query(self, sql: str, args: tuple[Any, ...] = ()) -> list[Any]:
        with self._lock:
            try:
                return self._con.execute(sql, args).fetchall()
            except sqlite3.DatabaseError as exc:
                raise DatabaseError(
                    f"database {self.path}: corrupt or truncated ({exc}); "
                    f"{rebuild_hint(self.path)}"
                ) from None

    # -- milestones and roadmaps -----------------------------------------------------------------
    def milestones(self, connection: Connection | str) -> Milestones:
        """The milestones of a connection type, ordered by id."""
        conn = self._check_connection(connection)
        if conn not in self._milestones:
            rows = self._query(
                "SELECT id, q0, q1, q2, q3, q4, q5, u0, u1, u2, u3, u4, u5, element_boxes, "
                "end_x, end_y, end_z, name, kind FROM milestones WHERE connection = ? "
                "ORDER BY id", (conn.value,))
            self._milestones[conn] = Milestones(
                connection=conn,
                ids=np.array([r[0] for r in rows], dtype=np.int64),
                q_rad=np.array([r[1:7] for r in rows], dtype=np.float64).reshape(-1, 6),
                q_move=np.array([r[7:13] for r in rows], dtype=np.int64).reshape(-1, 6),
                names=tuple(r[17] for r in rows),
                kinds=tuple(r[18] for r in rows),
                element_boxes=np.array([json.loads(r[13]) for r in rows],
                                       dtype=np.int64).reshape(-1, 4, 3),
                end_position=np.array([r[14:17] for r in rows], dtype=np.float64).reshape(-1, 3),
            )
        return self._milestones[conn]

    def roadmap(self, connection: Connection | str) -> Roadmap:
        """The milestones and edges of a connection type as arrays (cached).

        Edges are ordered by (src, dst); ``src``/``dst`` are milestone rows (row i is
        ``milestones(connection).ids[i]``)."""
        conn = self._check_connection(connection)
        if conn not in self._roadmaps:
            ms = self.milestones(conn)
            rows = self._query(
                "SELECT src, dst, duration, cloud_size, eetl, cloud FROM edges "
                "WHERE connection = ? ORDER BY src, dst", (conn.value,))
            n = len(rows)
            w = self.grid.n_words
            blob = b"".join(r[5] for r in rows)
            if len(blob) != n * w * 8:
                raise DatabaseError(
                    f"database {self.path}: edge clouds of {conn.value}: expected {w} words "
                    f"each, got {len(blob)} bytes for {n} edges; {rebuild_hint(self.path)}"
                )
            words = np.frombuffer(blob, dtype="<u8").astype(np.uint64).reshape(n, w)
            cols = list(zip(*rows, strict=True)) if rows else [(), (), (), (), (), ()]
            self._roadmaps[conn] = Roadmap(
                connection=conn,
                grid=self.grid,
                q_rad=ms.q_rad,
                end_position=ms.end_position,
                element_boxes=ms.element_boxes,
                src=ms.row_of(np.array(cols[0], dtype=np.int64)),
                dst=ms.row_of(np.array(cols[1], dtype=np.int64)),
                duration=np.array(cols[2], dtype=np.float64),
                cloud_size=np.array(cols[3], dtype=np.int64),
                words=words,
                eetl=np.array(cols[4], dtype=np.float64),
                self_collides=np.zeros(n, dtype=bool),
            )
        return self._roadmaps[conn]

    def edge_index(self, connection: Connection | str) -> EdgeIndex:
        """Lookup of edge ids by (src, dst) milestone rows of :meth:`roadmap` (cached)."""
        conn = self._check_connection(connection)
        if conn not in self._indices:
            self._indices[conn] = EdgeIndex.of(self.roadmap(conn))
        return self._indices[conn]

    def has_direct(self, connection: Connection | str) -> bool:
        """Whether the direct clouds of this connection type were built."""
        conn = self._check_connection(connection)
        return conn.value in self._meta["direct_pairs"]

    def direct_cloud(self, connection: Connection | str, i: int, j: int) -> Cloud:
        """The cloud of the direct move from milestone ``i`` to milestone ``j`` (ids).

        The move goes to ``j``'s absolute joint values with joint 5 held still (the
        table ignores the last servo: joint 5's value does not change the swept solid).
        Raises :class:`DatabaseError` if the direct clouds were not built.
        """
        conn = self._check_connection(connection)
        if not self.has_direct(conn):
            raise DatabaseError(
                f"database {self.path}: no direct clouds for {conn.value}; run "
                f"`roombots build-db --direct-pairs {conn.value}` to build them"
            )
        a, b = (int(x) for x in self._flat_ids(conn)[self.milestones(conn).row_of([i, j])])
        rows = self._query(
            "SELECT cloud, duration, self_collision FROM direct_clouds "
            "WHERE connection = ? AND src = ? AND dst = ?", (conn.value, a, b))
        if not rows:
            raise DatabaseError(
                f"database {self.path}: no direct cloud {a} -> {b} for {conn.value} (a limited "
                f"build?); run `roombots build-db --direct-pairs {conn.value}`"
            )
        blob, duration, sc = rows[0]
        words = np.frombuffer(blob, dtype="<u8").astype(np.uint64)
        collision = None
        if sc is not None:
            d = json.loads(sc)
            collision = SelfCollision(tuple(d["submodules"]), float(d["time_s"]))  # type: ignore[arg-type]
        boxes = self.grid.boxes_from_words(words)
        boxes = boxes[np.lexsort(boxes.T[::-1])]  # Cloud.boxes are sorted lexicographically
        return Cloud(boxes=boxes, duration_s=float(duration),
                     self_collision=collision)

    def _flat_ids(self, conn: Connection) -> IntArray:
        """For each milestone row, the id of the milestone with joint 5 at 0 and the same
        other joints (-1 if there is none), shape (M,)."""
        ms = self.milestones(conn)
        q = ms.q_move.copy()
        q[:, 5] = 0
        lookup = {tuple(r): int(m) for r, m, u5 in zip(q.tolist(), ms.ids.tolist(),
                                                       ms.q_move[:, 5].tolist(), strict=True)
                  if u5 == 0}
        return np.array([lookup.get(tuple(r), -1) for r in q.tolist()], dtype=np.int64)

    def edge_words(self, connection: Connection | str, edge: int) -> U64:
        """The bitset (W,) of one edge of :meth:`roadmap`."""
        return self.roadmap(connection).words[edge]

    def verify(self) -> None:
        """Full check: integrity, row counts and the checksum of the cloud blobs (slower),
        and of the fine level when there is one."""
        verify_database(self.path)
        fine = self._meta.get("fine")
        if fine is not None:
            for conn in fine["connections"]:
                n = self._query("SELECT COUNT(*) FROM fine_clouds WHERE connection = ?",
                                (conn,))[0][0]
                if n != fine["counts"][conn]["keys"]:
                    raise DatabaseError(f"database {self.path}: fine_clouds of {conn}: "
                                        f"expected {fine['counts'][conn]['keys']} rows, got {n}; "
                                        f"{rebuild_hint(self.path)}")
            if fine_checksum(self._con, self._lock) != fine["checksum"]:
                raise DatabaseError(f"database {self.path}: the checksum of the fine level "
                                    f"differs; {rebuild_hint(self.path)}")

    # -- the fine level (built with --resolution fine) ------------------------------------------
    def fine_levels(self) -> list[str]:
        """Connection types whose fine level the database holds (usually none)."""
        fine = self._meta.get("fine")
        return list(fine["connections"]) if fine is not None else []

    def fine_level(self, connection: Connection | str
                   ) -> tuple[IntArray, IntArray, npt.NDArray[np.int8],
                              npt.NDArray[np.bool_]] | None:
        """The fine level of a connection type, or ``None`` when it was not built: packed fine
        keys (K,) sorted, CSR offsets (K + 1,), the boxes (N, 3) int8 in each key's canonical frame
        and whether each move self-collides (K,) (one query, one ``np.frombuffer``)."""
        conn = self._check_connection(connection)
        if conn.value not in self.fine_levels():
            return None
        # Read in blocks of rows (a peak of one block's Python objects, not the level's).
        parts: list[tuple[Any, Any, Any, bytes]] = []
        with self._lock:
            try:
                cur = self._con.execute("SELECT key, cloud_size, self_collides, boxes FROM "
                                        "fine_clouds WHERE connection = ? ORDER BY key",
                                        (conn.value,))
                while block := cur.fetchmany(65536):
                    keys, sizes, sc, blobs = zip(*block, strict=True)
                    parts.append((np.array(keys, dtype=np.int64),
                                  np.array(sizes, dtype=np.int64), np.array(sc, dtype=bool),
                                  b"".join(blobs)))
            except sqlite3.DatabaseError as exc:
                raise DatabaseError(f"database {self.path}: corrupt or truncated ({exc}); "
                                    f"{rebuild_hint(self.path)}") from None
        if not parts:
            return None
        codes = np.concatenate([p[0] for p in parts])
        offsets = np.concatenate([[0], np.cumsum(np.concatenate([p[1] for p in parts]))])
        self_collides = np.concatenate([p[2] for p in parts])
        boxes = np.frombuffer(b"".join(p[3] for p in parts), dtype=np.int8).reshape(-1, 3)
        if len(boxes) != offsets[-1]:
            raise DatabaseError(f"database {self.path}: fine_clouds of {conn.value}: box "
                                f"counts differ from cloud_size; {rebuild_hint(self.path)}")
        return codes, offsets.astype(np.int64), boxes, self_collides

    def close(self) -> None:
        """Close the SQLite connection (loaded roadmaps stay usable)."""
        with self._lock:
            self._con.close()

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def fine_checksum(con: sqlite3.Connection, lock: Any = None) -> str:
    """SHA-256 (hex) over the fine level in (connection, key) order: connection (UTF-8), key
    (8 bytes little-endian), the boxes blob and the self-collision flag (the builder writes
    it to ``meta.fine.checksum``, :meth:`Store.verify` checks it)."""
    import contextlib
    import hashlib

    h = hashlib.sha256()
    with lock if lock is not None else contextlib.nullcontext():
        for conn, key, blob, sc in con.execute(
                "SELECT connection, key, boxes, self_collides FROM fine_clouds "
                "ORDER BY connection, key"):
            h.update(conn.encode())
            h.update(int(key).to_bytes(8, "little", signed=True))
            h.update(blob)
            h.update(b"\x01" if sc else b"\x00")
    return h.hexdigest()


def _connect_ro(path: Path) -> sqlite3.Connection:
    uri = f"file:{quote(str(path.resolve()))}?mode=ro"
    return sqlite3.connect(uri, uri=True, check_same_thread=False)


def open_store(
    path: str | os.PathLike[str] = DEFAULT_DB_PATH,
    cloud: CloudSettings | None = None,
    quick_check: bool = True,
) -> Store:
    """Open a cloud database read-only and check that it can be served from.

    Checks, in order: the file exists; it is a SQLite database of the right size (not
    truncated); its schema version; its cloud settings (meta ``cloud_settings``: valid
    :class:`CloudSettings` of this code's cloud kernel, or equal to ``cloud`` when given);
    its model hash against this code's model constants and those settings; that the build
    finished; and, with ``quick_check``, ``PRAGMA quick_check`` and the row counts. Each
    failure is a :class:`DatabaseError` saying which and what to run.
    """
    p = Path(path)
    hint = rebuild_hint(p)  # the same words for every failure below
    if not p.is_file():
        raise DatabaseError(f"database {p}: missing file; {hint}")
    t0 = time.perf_counter()
    try:
        con = _connect_ro(p)
    except sqlite3.Error as exc:
        raise DatabaseError(f"database {p}: cannot open ({exc}); {hint}") from None
    try:
        meta, settings = _check(p, con, cloud, quick_check)
    except BaseException:
        con.close()
        raise
    meta["_open_s"] = time.perf_counter() - t0
    return Store(p, con, meta, settings)


def _check(p: Path, con: sqlite3.Connection, cloud: CloudSettings | None,
           quick_check: bool) -> tuple[dict[str, Any], CloudSettings]:
    hint = rebuild_hint(p)
    try:
        page_size = con.execute("PRAGMA page_size").fetchone()[0]
        page_count = con.execute("PRAGMA page_count").fetchone()[0]
        size = p.stat().st_size
        if page_count == 0 or size < page_size * page_count:
            raise DatabaseError(
                f"database {p}: truncated file ({size} bytes, expected "
                f"{page_size * page_count}); {hint}"
            )
        tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        if "meta" not in tables:
            raise DatabaseError(f"database {p}: not a Roombots cloud database (no meta "
                                f"table); {hint}")
        meta = {k: json.loads(v) for k, v in con.execute("SELECT key, value FROM meta")}
    except sqlite3.DatabaseError as exc:
        raise DatabaseError(
            f"database {p}: corrupt or truncated, or not SQLite ({exc}); {hint}"
        ) from None
    version = meta.get("schema_version")
    if version != SCHEMA_VERSION:
        raise DatabaseError(
            f"database {p}: schema version {version}, this code reads version "
            f"{SCHEMA_VERSION}; {hint}"
        )
    if "build_work" in tables or "checksum" not in meta:
        raise DatabaseError(f"database {p}: an unfinished build; rerun "
                            f"`roombots build-db --out {p}` to finish it")
    try:
        built_with = read_cloud_settings(meta)
    except DatabaseError as exc:
        raise DatabaseError(f"database {p}: {exc}; {hint}") from None
    if cloud is not None and cloud.key() != built_with.key():
        raise DatabaseError(
            f"database {p}: built with cloud parameters {built_with.key()}, expected "
            f"{cloud.key()} (model hash {database_hash(built_with)}, expected "
            f"{database_hash(cloud)}); {hint}"
        )
    expected = database_hash(built_with)
    if meta.get("model_hash") != expected:
        raise DatabaseError(
            f"database {p}: built for model hash {meta.get('model_hash')}, this code's model "
            f"and the database's cloud parameters hash to {expected}; {hint}"
        )
    if quick_check:
        try:
            status = con.execute("PRAGMA quick_check").fetchone()[0]
            if status != "ok":
                first = " / ".join(str(status).splitlines()[:3])
                raise DatabaseError(f"database {p}: corrupt ({first}); {hint}")
            for conn, c in meta["counts"].items():
                for table in ("milestones", "edges"):
                    n = con.execute(f"SELECT COUNT(*) FROM {table} WHERE connection = ?",
                                    (conn,)).fetchone()[0]
                    if n != c[table]:
                        raise DatabaseError(
                            f"database {p}: {table} of {conn}: expected {c[table]} rows, got "
                            f"{n}; {hint}"
                        )
        except sqlite3.DatabaseError as exc:
            raise DatabaseError(f"database {p}: corrupt or truncated ({exc}); "
                                f"{hint}") from None
    return meta, built_with


__all__ = ["EdgeIndex", "Milestones", "Store", "fine_checksum", "open_store"]
