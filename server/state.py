"""The supervisor's state: the open store, the roadmaps and the computed-cloud cache.

One :class:`Supervisor` object owns everything the routes share (no module globals),
so that a future multi-metamodule supervisor can hold several of them or extend it.
Roadmaps are loaded once per connection (the edge clouds as numpy bitsets); clouds of
moves that are not in the database are computed with :mod:`roombots.clouds.api` and kept in a
bounded LRU cache.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from db.errors import DatabaseError
from db.store import Milestones, Store, open_store
from roombots.clouds.api import Cloud, CloudSettings, compute_clouds
from roombots.model.constants import Connection, FloatArray, IntArray, rad_from_move, wrap_angle
from roombots.model.grid import U64, Grid
from roombots.planning.lookup import MATCH_TOLERANCE, MilestoneIndex
from roombots.planning.roadmap import MilestoneId, Roadmap, Row
from server.settings import ServerSettings


class ConnectionBuilding(DatabaseError):
    """A connection type that a first start is still building (a 503 at the HTTP edge)."""



@dataclass(frozen=True)
class ServedCloud:
    """The cloud of one move as the API serves it.

    Attributes:
        boxes: boxes of the cloud, shape (M, 3).
        words: the cloud as a bitset over the grid (n_words,), or ``None`` if it leaves it.
        duration_s: duration of the move (s).
        self_collision: ``None`` or ``(submodule a, submodule b, time_s)``.
        source: ``"database"`` (a roadmap edge or a stored direct pair) or ``"computed"``.
        from_id, to_id: milestone ids of the two ends, or ``None``.
        mask: ``words`` as one Python int (:meth:`Grid.mask_from_words`) for a roadmap edge's
            stored cloud (inside the grid, boxes sorted): the check's AND in plain Python;
            ``None`` for the others.
    """

    boxes: IntArray
    words: U64 | None
    duration_s: float
    self_collision: tuple[int, int, float] | None
    source: str
    from_id: MilestoneId | None
    to_id: MilestoneId | None
    mask: int | None = None

    @property
    def size(self) -> int:
        return len(self.boxes)


@dataclass(frozen=True)
class ConnectionData:
    """What the supervisor keeps per connection type."""

    roadmap: Roadmap
    milestones: Milestones
    """The store's milestones (ids, names, kinds, q_move, ...), row-aligned with ``roadmap``."""
    index: MilestoneIndex
    """Ids, unique names and lookups of the roadmap's rows (ids are not rows)."""

    @classmethod
    def of(cls, roadmap: Roadmap, milestones: Milestones) -> ConnectionData:
        """A roadmap and its row-aligned milestones, with their index (hashed once)."""
        if len(milestones) != roadmap.n_milestones:
            raise ValueError(f"milestones: expected {roadmap.n_milestones} (one per roadmap "
                             f"row), got {len(milestones)}")
        return cls(roadmap, milestones, MilestoneIndex.build(
            roadmap.q_rad, milestones.ids, milestones.names, milestones.kinds))

    # Per-edge data of the check's hot path, built once on first use (plain Python: a dict
    # lookup instead of numpy's per-call overhead on arrays of a few elements).
    @cached_property
    def edge_of(self) -> dict[tuple[int, int], int]:
        """(from row, to row) -> edge id: :meth:`Roadmap.edge_between` (its first edge)."""
        rm = self.roadmap
        offsets, out, dst = rm.out_offsets.tolist(), rm.out_edges.tolist(), rm.dst.tolist()
        table: dict[tuple[int, int], int] = {}
        for i in range(rm.n_milestones):
            for e in out[offsets[i]:offsets[i + 1]]:
                table.setdefault((i, dst[e]), e)
        return table

    @cached_property
    def _steps(self) -> dict[int, list[float]]:
        return {}

    def edge_step(self, e: int) -> list[float]:
        """The wrapped joint difference (6,) of edge ``e`` (rad) as Python floats (cached)."""
        step = self._steps.get(e)
        if step is None:
            rm = self.roadmap
            i, j = int(rm.src[e]), int(rm.dst[e])
            step = self._steps[e] = wrap_angle(rm.q_rad[j] - rm.q_rad[i]).tolist()
        return step


def sorted_boxes(boxes: IntArray) -> IntArray:
    """Boxes (M, 3) sorted lexicographically (the order of ``Cloud.boxes``)."""
    b = np.asarray(boxes, dtype=np.int64).reshape(-1, 3)
    return b[np.lexsort((b[:, 2], b[:, 1], b[:, 0]))]


class CloudCache:
    """A bounded, thread-safe LRU cache of computed clouds."""

    def __init__(self, size: int) -> None:
        self.size = size
        self._data: OrderedDict[tuple[Any, ...], ServedCloud] = OrderedDict()
        self._lock = threading.Lock()
        self.hits = 0
        self.misses = 0

    def get(self, key: tuple[Any, ...]) -> ServedCloud | None:
        with self._lock:
            hit = self._data.get(key)
            if hit is None:
                self.misses += 1
                return None
            self._data.move_to_end(key)
            self.hits += 1
            return hit

    def put(self, key: tuple[Any, ...], value: ServedCloud) -> None:
        if self.size <= 0:
            return
        with self._lock:
            self._data[key] = value
            self._data.move_to_end(key)
            while len(self._data) > self.size:
                self._data.popitem(last=False)

    def __len__(self) -> int:
        return len(self._data)


class Supervisor:
    """Owns the read-only store, the per-connection roadmaps and the cloud cache."""

    def __init__(self, store: Store, settings: ServerSettings) -> None:
        self.store = store
        self.settings = settings
        self.grid: Grid = store.grid
        self._info: dict[str, Any] = dict(store.info())
        # The settings the database was built with (read from it by the store, which checks
        # them against its hash): computed clouds use the same ones as the stored clouds.
        self.cloud_settings: CloudSettings = store.cloud_settings
        self.building: tuple[Connection, ...] = ()
        """Connection types of a first start that are still being built (503 until then)."""
        self.cache = CloudCache(settings.cloud_cache_size)
        self._connections: dict[Connection, ConnectionData] = {}
        self._lock = threading.Lock()
        self._edge_clouds: dict[tuple[Connection, int], ServedCloud] = {}
        self.available = tuple(Connection.parse(c) for c in store.connections)
        from roombots.planning.fallback import FallbackSettings
        from roombots.planning.planner import PlannerSettings

        self.planner_settings = PlannerSettings(edge_check=settings.edge_check)
        self.fallback_settings = FallbackSettings(budget_s=settings.fallback_ms / 1e3)
        """The online fallback's bounds (``ROOMBOTS_FALLBACK_MS``)."""
        self._fine: dict[Connection, Any] = {}

    @classmethod
    def open(cls, settings: ServerSettings, path: Path | None = None,
             building: tuple[Connection, ...] = ()) -> Supervisor:
        """Open the database of ``settings`` (or ``path``) read-only (checked by the store)
        and, if ``settings.preload``, load every connection's roadmap. ``building``: the
        connection types a first start is still building (their routes answer 503)."""
        sup = cls(open_store(Path(settings.db) if path is None else path), settings)
        sup.building = tuple(c for c in building if c not in sup.available)
        if settings.preload:
            from roombots.planning.planner import prepare

            for conn in sup.available:
                prepare(sup.connection(conn).roadmap)
            for name in getattr(sup.store, "fine_levels", lambda: [])():
                sup.fine_clouds(Connection.parse(name))  # load a stored fine level now
        return sup

    def close(self) -> None:
        """Close the store (the loaded roadmaps stay usable)."""
        self.store.close()

    # --- database ------------------------------------------------------------

    def info(self) -> dict[str, Any]:
        """The store's description (model hash, schema version, build parameters)."""
        return self._info

    def has(self, connection: Connection) -> bool:
        return connection in self.available

    def connection(self, connection: Connection | str) -> ConnectionData:
        """The roadmap and milestones of a connection type in the database (loaded once);
        a connection type that the database lacks is a ``ValueError``."""
        conn = Connection.parse(connection)
        data = self._connections.get(conn)
        if data is not None:
            return data
        if conn in self.building:
            raise ConnectionBuilding(
                f"connection {conn.value} is being built (first start; the database "
                f"has {[c.value for c in self.available]} so far); it is served once its "
                f"build finishes, try again in a few minutes (GET /v1/info: building)"
            )
        if conn not in self.available:
            raise ValueError(
                f"connection: the database has {[c.value for c in self.available]}, "
                f"not {conn.value} (build it with `roombots build-db --connection ...`)"
            )
        with self._lock:
            data = self._connections.get(conn)
            if data is None:
                data = ConnectionData.of(self.store.roadmap(conn), self.store.milestones(conn))
                self._connections[conn] = data
        return data

    def fine_clouds(self, connection: Connection) -> Any:
        """The fine clouds of ``connection`` for the online fallback
        (:class:`roombots.planning.fallback.FineClouds`): the database's fine level when it
        has one (``Store.fine_level``), and the clouds computed online, shared by queries."""
        from roombots.planning.fallback import FineClouds, warm_up

        with self._lock:
            fc = self._fine.get(connection)
            if fc is None:
                fc = FineClouds(connection, self.cloud_settings)
                load = getattr(self.store, "fine_level", None)
                level = load(connection) if load is not None else None
                if level is not None:
                    fc.load(*level)  # and its index, for the indexed search
                    del level
                    if connection in self._connections:
                        warm_up(self._connections[connection].roadmap, fc)
                self._fine[connection] = fc
        return fc

    def fine_info(self) -> dict[str, Any]:
        """What the fallback holds per connection type: stored and computed fine clouds."""
        levels: list[Any] = list(getattr(self.store, "fine_levels", lambda: [])())
        return {"fallback_ms": self.settings.fallback_ms, "stored_levels": list(levels),
                "clouds": {c.value: {"stored": f.stored, "cached": len(f) - f.stored,
                                     "indexed": f.index is not None}
                           for c, f in self._fine.items()}}

    def use(self, connection: Connection, data: ConnectionData) -> None:
        """Serve ``data`` (a roadmap and its milestones, e.g. over a subset or a reordering of
        the store's milestones: ids stay the store's) for ``connection``."""
        if connection not in self.available:
            raise ValueError(f"connection: the database has {[c.value for c in self.available]}"
                             f", not {connection.value}")
        with self._lock:
            self._connections[connection] = data
            self._edge_clouds = {k: v for k, v in self._edge_clouds.items()
                                 if k[0] is not connection}

    def milestone_row(self, connection: Connection, q_rad: FloatArray) -> Row | None:
        """Roadmap row of the milestone at ``q_rad`` (6,) (equal modulo 2π), or ``None``."""
        if connection not in self.available and connection not in self.building:
            return None
        return self.connection(connection).index.row_of_q(q_rad)

    def row_from_id(self, connection: Connection, milestone_id: MilestoneId, name: str) -> Row:
        """Roadmap row of a milestone id; an unknown id is a ``ValueError`` naming ``name``."""
        index = self.connection(connection).index
        row = index.row_of_id(milestone_id)
        if row is None:
            ids = index.ids
            raise ValueError(f"{name}: no milestone {milestone_id} for {connection.value} "
                             f"(ids {int(ids.min())}..{int(ids.max())})")
        return row

    # --- clouds ----------------------------------------------------------------

    def edge_move(self, connection: Connection, q_from: FloatArray,
                  q_to: FloatArray) -> tuple[int | None, Row | None, Row | None]:
        """(edge id, from row, to row) of the move q_from -> q_to (rad): the edge is the
        roadmap's when both ends are milestones and the move turns each joint by the
        edge's wrapped difference; ``None`` where there is none."""
        i = self.milestone_row(connection, q_from)
        j = self.milestone_row(connection, q_to) if i is not None else None
        if i is None or j is None:
            return None, i, j
        data = self.connection(connection)
        e = data.edge_of.get((i, j))
        if e is None:
            return None, i, j
        # np.abs((q_to - q_from) - step).max() on six Python floats (the same IEEE values)
        step = data.edge_step(e)
        if max(abs((b - a) - s) for a, b, s in zip(q_from.tolist(), q_to.tolist(), step,
                                                   strict=True)) > MATCH_TOLERANCE:
            return None, i, j
        return e, i, j

    def edge_cloud(self, connection: Connection, e: int, i: Row, j: Row) -> ServedCloud:
        """The stored cloud of roadmap edge ``e`` (from row i to row j), decoded once."""
        key = (connection, e)
        hit = self._edge_clouds.get(key)
        if hit is not None:
            return hit
        data = self.connection(connection)
        rm = data.roadmap
        words = rm.words[e]
        sc = None
        if rm.self_collides is not None and bool(rm.self_collides[e]):
            sc = (-1, -1, 0.0)
        served = ServedCloud(sorted_boxes(self.grid.boxes_from_words(words)), words,
                             float(rm.duration[e]), sc, "database", data.index.id_of(i),
                             data.index.id_of(j), self.grid.mask_from_words(words))
        self._edge_clouds[key] = served  # at most one per edge
        return served

    def _cache_key(self, connection: Connection, q_from: FloatArray,
                   q_to: FloatArray) -> tuple[Any, ...]:
        return (connection.value, tuple(np.round(wrap_angle(q_from), 9).tolist()),
                tuple(np.round(q_to - q_from, 9).tolist()))

    def _ids(self, connection: Connection, i: Row | None,
             j: Row | None) -> tuple[MilestoneId | None, MilestoneId | None]:
        if i is None and j is None:
            return (None, None)
        index = self.connection(connection).index
        return (None if i is None else index.id_of(i), None if j is None else index.id_of(j))

    def lookup(self, connection: Connection, q_from: FloatArray,
               q_to: FloatArray) -> ServedCloud | None:
        """The cloud of the move q_from -> q_to (rad, (6,) each) if it is known without
        computing: a roadmap edge, a stored direct pair, or a cached computed cloud."""
        e, i, j = self.edge_move(connection, q_from, q_to)
        if e is not None:
            assert i is not None and j is not None
            return self.edge_cloud(connection, e, i, j)
        ids = self._ids(connection, i, j)
        if i is not None and j is not None:
            direct = self._direct(connection, i, j, q_from, q_to, ids)
            if direct is not None:
                return direct
        hit = self.cache.get(self._cache_key(connection, q_from, q_to))
        if hit is None:
            return None
        return ServedCloud(hit.boxes, hit.words, hit.duration_s, hit.self_collision,
                           hit.source, ids[0], ids[1])

    def check_computable(self, q_from: FloatArray, q_to: FloatArray, name: str = "to") -> None:
        """A move to compute may turn no joint by more than ``max_joint_change_rad``
        (a bound on the work of one request); beyond it, a ``ValueError``."""
        delta = np.abs(q_to - q_from)
        limit = self.settings.max_joint_change_rad
        if delta.max() > limit:
            raise ValueError(f"{name}: a move that is not in the database may turn a joint by "
                             f"at most {limit} rad; this one turns joint {int(delta.argmax())} "
                             f"by {float(delta.max()):.4g} rad")

    def compute(self, connection: Connection, q_from: FloatArray,
                q_to: FloatArray) -> ServedCloud:
        """Compute the cloud of a move (rad, (6,) each) and cache it."""
        self.check_computable(q_from, q_to)
        i = self.milestone_row(connection, q_from)
        j = self.milestone_row(connection, q_to)
        c = compute_clouds(q_from[None], q_to[None], connection, self.cloud_settings)[0]
        served = self._served(c, "computed", self._ids(connection, i, j))
        self.cache.put(self._cache_key(connection, q_from, q_to), served)
        return served

    def cloud(self, connection: Connection, q_from: FloatArray,
              q_to: FloatArray) -> ServedCloud:
        """The cloud of the move q_from -> q_to (rad, (6,) each): from the database when it
        is an edge or a stored direct pair, else computed (and cached)."""
        hit = self.lookup(connection, q_from, q_to)
        return hit if hit is not None else self.compute(connection, q_from, q_to)

    def _served(self, c: Cloud, source: str,
                ids: tuple[MilestoneId | None, MilestoneId | None]) -> ServedCloud:
        words = c.words(self.grid) if bool(self.grid.contains(c.boxes).all()) else None
        sc = None
        if c.self_collision is not None:
            a, b = c.self_collision.submodules
            sc = (int(a), int(b), float(c.self_collision.time_s))
        return ServedCloud(np.asarray(c.boxes, dtype=np.int64), words, float(c.duration_s),
                           sc, source, ids[0], ids[1])

    def _direct(self, connection: Connection, i: Row, j: Row, q_from: FloatArray,
                q_to: FloatArray,
                ids: tuple[MilestoneId | None, MilestoneId | None]) -> ServedCloud | None:
        """A stored direct shape-to-shape cloud, when the database has it for this move: the
        move to j's absolute joint values (move units of the shape table) with joint 5 still."""
        if ids[0] is None or ids[1] is None or not self.store.has_direct(connection):
            return None
        ms = self.connection(connection).milestones
        expected = rad_from_move(np.asarray(ms.q_move[j] - ms.q_move[i], dtype=np.float64))
        if abs(float(q_to[5] - q_from[5])) > MATCH_TOLERANCE or np.abs(
                (q_to - q_from)[:5] - expected[:5]).max() > MATCH_TOLERANCE:
            return None
        try:
            c = self.store.direct_cloud(connection, ids[0], ids[1])
        except DatabaseError:  # a limited build lacks some pairs: compute it instead
            return None
        return self._served(c, "database", ids)
