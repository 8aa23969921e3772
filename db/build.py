"""The offline database builder: milestones, neighbour edges and their clouds into SQLite.

Steps (format in ``docs/database.md``):

1. For each connection type: the milestones (valid shape positions) and the directed
   neighbour pairs (:func:`roombots.planning.milestones.neighbour_pairs`), and, on request, every
   ordered pair of shape positions with joint 5 at 0 (direct moves, absolute targets).
2. Each move has a canonical key (:func:`roombots.planning.milestones.canonical_keys`): moves that
   differ only by joint 0 (turns of the whole metamodule about the root-frame diagonal) or by
   joint 5's start value share one cloud, and mirror-image moves (SRS <-> SRZ, PAR and PER
   with themselves) share one up to the x <-> y reflection
   (:func:`roombots.planning.milestones.representative_keys`). Every distinct cloud is computed
   once, in
   chunks of ``chunk_size`` moves (one batched :func:`roombots.clouds.api.compute_clouds`
   call each), on local processes or a Dask cluster; durations and EETL are computed for
   every edge (they depend on joint 5).
3. Every finished chunk is committed to ``<out>.partial`` at once, so a killed build
   resumes from the chunks done. When all are done, the grid extent is the smallest
   centred grid containing every cloud, the edges are written as bitsets over it, the
   file is checked (``PRAGMA integrity_check``, row counts, the checksum of the cloud
   blobs) and renamed over ``<out>``. Until then ``<out>`` is untouched.

The content depends only on the parameters (rows ordered by keys, not by completion
order); only the ``build`` entry of ``meta`` (date, duration, workers) differs.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import io
import json
import os
import sqlite3
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from db import DEFAULT_DB_PATH, SCHEMA_PATH, SCHEMA_VERSION
from db.errors import DatabaseError
from db.format import checksum as _checksum
from db.format import database_hash, verify_database
from db.store import fine_checksum
from roombots import model
from roombots.clouds.api import DEFAULT_CLOUD, CloudSettings, compute_clouds
from roombots.model.constants import Connection, FloatArray, IntArray
from roombots.model.grid import U64, Grid
from roombots.model.shapes import ShapeTable, shape_table
from roombots.planning.fine import RESOLUTION_NAME as FINE_RESOLUTION
from roombots.planning.fine import all_fine_keys, moves_from_fine_keys, unpack_keys
from roombots.planning.milestones import (
    DEFAULT_NEIGHBOURS,
    NeighbourSettings,
    canonical_keys,
    milestone_ids,
    moves_from_keys,
    neighbour_pairs,
    representative_keys,
    wrapped_increments,
)

ProgressFn = Callable[[int, int], None]
"""Progress callback: (moves done, moves in total)."""


@dataclass(frozen=True)
class BuildSettings:
    """Parameters of a build; two builds with equal settings have equal content."""

    connections: tuple[Connection, ...] = tuple(Connection)
    neighbours: NeighbourSettings = field(default_factory=lambda: DEFAULT_NEIGHBOURS)
    cloud: CloudSettings = field(default_factory=lambda: DEFAULT_CLOUD)
    direct_pairs: tuple[Connection, ...] = ()
    """Connection types whose direct clouds (432² moves each) are built."""
    limit: int | None = None
    """Only the first ``limit`` milestones of each connection are sources (tests); None: all."""
    chunk_size: int = 256
    """Moves per task (one batched cloud computation)."""
    eetl_chunk_size: int = 4096
    """Edges per EETL task."""
    fine: tuple[Connection, ...] = ()
    """Connection types whose fine level (:mod:`roombots.planning.fine`: every fine key's
    cloud, ``--resolution fine``) is built too; ``limit`` bounds it to the first ``limit``
    start classes (72 keys each)."""

    def __post_init__(self) -> None:
        if not self.connections:
            raise ValueError("connections: expected at least one connection type, got none")
        for c in self.direct_pairs:
            if c not in self.connections:
                raise ValueError(
                    "direct_pairs: expected connections among "
                    f"{[x.value for x in self.connections]}, got {c.value}"
                )
        for c in self.fine:
            if c not in self.connections:
                raise ValueError("fine: expected connections among "
                                 f"{[x.value for x in self.connections]}, got {c.value}")
        if self.limit is not None and self.limit < 1:
            raise ValueError(f"limit: expected a positive number of milestones, got {self.limit}")
        if self.chunk_size < 1 or self.eetl_chunk_size < 1:
            raise ValueError(
                f"chunk_size: expected >= 1, got {self.chunk_size} and {self.eetl_chunk_size}"
            )

    def key(self) -> dict[str, Any]:
        """The parameters that decide the content, as a JSON-able dict (meta ``build_params``)."""
        return {
            "schema_version": SCHEMA_VERSION,
            "model_hash": database_hash(self.cloud),
            "connections": [c.value for c in self.connections],
            "neighbours": self.neighbours.key(),
            "cloud": self.cloud.key(),
            "direct_pairs": [c.value for c in self.direct_pairs],
            "limit": self.limit,
            "symmetries": ["joint0", "joint5_start", "mirror"],
            # only when asked: a build without the fine level keeps the key it always had
            **({"fine": {"connections": [c.value for c in self.fine],
                         "lattice": FINE_RESOLUTION}} if self.fine else {}),
        }

    def chunking(self) -> dict[str, int]:
        """How the work is cut into tasks (a partial build resumes only with the same)."""
        return {"chunk_size": self.chunk_size, "eetl_chunk_size": self.eetl_chunk_size}


@dataclass(frozen=True)
class BuildResult:
    """Outcome of a build.

    Attributes:
        path: the database written.
        grid: the grid of the bitsets.
        edges: number of edges per connection type.
        self_colliding: self-colliding neighbour moves dropped, per connection type.
        tasks_total: number of tasks (chunks) of the build.
        tasks_resumed: tasks found done in a partial file from an earlier run.
        clouds_computed: distinct clouds computed by this run.
        duration_s: wall time of this run (s).
        file_size: size of the database (bytes).
        checksum: SHA-256 of the cloud blobs.
    """

    path: Path
    grid: Grid
    edges: dict[str, int]
    self_colliding: dict[str, int]
    tasks_total: int
    tasks_resumed: int
    clouds_computed: int
    duration_s: float
    file_size: int
    checksum: str


# --- tasks (run in worker processes or on Dask workers) ---------------------------------------

@dataclass(frozen=True)
class Task:
    """One chunk of work: the clouds (``kind="clouds"``) or the EETL and durations
    (``kind="eetl"``) of moves ``q_from`` -> ``q_to`` (rad), shape (K, 6) each."""

    name: str
    kind: str
    connection: str
    q_from: FloatArray
    q_to: FloatArray
    cloud: CloudSettings

    @property
    def size(self) -> int:
        """Number of moves."""
        return len(self.q_from)


def run_task(task: Task) -> tuple[str, bytes]:
    """Compute one task; returns its name and its encoded result (a ``.npz`` payload)."""
    buf = io.BytesIO()
    if task.kind == "clouds":
        clouds = compute_clouds(task.q_from, task.q_to, task.connection, task.cloud)
        sizes = np.array([c.size for c in clouds], dtype=np.int64)
        boxes = (np.concatenate([c.boxes for c in clouds]) if clouds
                 else np.zeros((0, 3))).astype(np.int64)
        if len(boxes) and np.abs(boxes).max() > 127:
            raise ValueError(f"cloud: box coordinates beyond ±127 in {task.name}")
        collision = np.full((len(clouds), 3), -1.0)
        for i, c in enumerate(clouds):
            if c.self_collision is not None:
                a, b = c.self_collision.submodules
                collision[i] = (a, b, c.self_collision.time_s)
        np.savez(buf, sizes=sizes, boxes=boxes.astype(np.int8),
                 durations=np.array([c.duration_s for c in clouds], dtype=np.float64),
                 collision=collision)
    elif task.kind == "eetl":
        from roombots.clouds.eetl import eetl_timed

        res = eetl_timed(task.q_from, task.q_to, task.connection, task.cloud.motion)
        np.savez(buf, eetl=np.asarray(res.length, dtype=np.float64),
                 durations=np.asarray(res.duration_s, dtype=np.float64))
    else:  # pragma: no cover - tasks are made here
        raise ValueError(f"task kind: expected clouds or eetl, got {task.kind!r}")
    return task.name, buf.getvalue()


def _decode(payload: bytes) -> dict[str, np.ndarray]:
    with np.load(io.BytesIO(payload)) as z:
        return {k: z[k] for k in z.files}


# --- planning the build ----------------------------------------------------------------------

@dataclass(frozen=True)
class _ConnectionPlan:
    connection: Connection
    table: ShapeTable
    ids: IntArray            # (M,) milestone ids
    src: IntArray            # (E,) neighbour edges
    dst: IntArray
    edge_key: IntArray       # (E,) row into keys
    edge_turns: IntArray     # (E,)
    direct_src: IntArray     # (D,) direct pairs (empty unless requested)
    direct_dst: IntArray
    direct_key: IntArray
    direct_turns: IntArray
    keys: IntArray           # (U, 10) distinct canonical keys, sorted


def _plan_connection(conn: Connection, settings: BuildSettings) -> _ConnectionPlan:
    table = shape_table(conn)
    ids = milestone_ids(table)
    sources = ids if settings.limit is None else ids[: settings.limit]
    src, dst = neighbour_pairs(table, settings.neighbours, sources)
    ekeys, eturns = canonical_keys(table, src, dst)
    if conn in settings.direct_pairs:
        flat = ids[table.q_move[ids, 5] == 0]
        dsrc_pool = flat if settings.limit is None else flat[: settings.limit]
        ds = np.repeat(dsrc_pool, len(flat))
        dd = np.tile(flat, len(dsrc_pool))
        qm = np.asarray(table.q_move, dtype=np.int64)
        dkeys = np.concatenate([qm[ds][:, 1:5], qm[dd] - qm[ds]], axis=1)
        dturns = qm[ds, 0].copy()
    else:
        ds = dd = dturns = np.zeros(0, dtype=np.int64)
        dkeys = np.zeros((0, 10), dtype=np.int64)
    keys, inverse = np.unique(np.concatenate([ekeys, dkeys]), axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    return _ConnectionPlan(
        connection=conn, table=table, ids=ids, src=src, dst=dst,
        edge_key=inverse[: len(src)], edge_turns=eturns,
        direct_src=ds, direct_dst=dd, direct_key=inverse[len(src):], direct_turns=dturns,
        keys=keys,
    )


@dataclass(frozen=True)
class _Placement:
    """Where the clouds of a plan's distinct keys come from: representative connection,
    row of each key's representative in that connection's table, and whether mirrored."""

    rep_connection: str
    rows: IntArray           # (U,)
    mirrored: np.ndarray     # (U,) bool


def _representatives(
    plans: Sequence[_ConnectionPlan],
) -> tuple[dict[str, IntArray], dict[str, _Placement]]:
    """The keys to compute per representative connection (sorted, distinct), and each
    plan's placement in them (mirror symmetry: SRZ from SRS, PAR and PER halved)."""
    found: dict[str, list[IntArray]] = {}
    per: dict[str, tuple[str, IntArray, np.ndarray]] = {}
    for p in plans:
        rep, rk, mir = representative_keys(p.connection, p.keys)
        found.setdefault(rep.value, []).append(rk)
        per[p.connection.value] = (rep.value, rk, mir)
    tables = {c: np.unique(np.concatenate(v), axis=0) for c, v in sorted(found.items())}
    placements: dict[str, _Placement] = {}
    for conn, (rc, rk, mir) in per.items():
        table = tables[rc]
        _, inverse = np.unique(np.concatenate([table, rk]), axis=0, return_inverse=True)
        placements[conn] = _Placement(rc, inverse.reshape(-1)[len(table):], mir)
    return tables, placements


def _tasks(plans: Sequence[_ConnectionPlan], tables: dict[str, IntArray],
           settings: BuildSettings) -> list[Task]:
    out: list[Task] = []
    step = settings.chunk_size
    for conn, keys in tables.items():
        q_from, q_to = moves_from_keys(keys)
        for n, lo in enumerate(range(0, len(keys), step)):
            out.append(Task(f"clouds/{conn}/{n:06d}", "clouds", conn, q_from[lo: lo + step],
                            q_to[lo: lo + step], settings.cloud))
    for conn in settings.fine:
        codes = fine_level_keys(settings.limit)
        q_from, q_to = moves_from_fine_keys(unpack_keys(codes))
        for n, lo in enumerate(range(0, len(codes), settings.chunk_size)):
            hi = lo + settings.chunk_size
            out.append(Task(f"fine/{conn.value}/{n:06d}", "clouds", conn.value, q_from[lo:hi],
                            q_to[lo:hi], settings.cloud))
    step = settings.eetl_chunk_size
    for plan in plans:
        conn = plan.connection.value
        qa = plan.table.q_rad[plan.src]
        qb = qa + wrapped_increments(qa, plan.table.q_rad[plan.dst])
        for n, lo in enumerate(range(0, len(plan.src), step)):
            out.append(Task(f"eetl/{conn}/{n:06d}", "eetl", conn, qa[lo: lo + step],
                            qb[lo: lo + step], settings.cloud))
    return out


def fine_level_keys(limit: int | None) -> IntArray:
    """The packed fine keys a fine level holds, sorted (all 663,552, or the first ``limit``
    start classes: ``72 * limit`` keys)."""
    keys = all_fine_keys()
    return keys if limit is None else keys[: 72 * limit]


FINE_TABLE = (
    "CREATE TABLE IF NOT EXISTS fine_clouds (connection TEXT NOT NULL, key INTEGER NOT NULL, "
    "boxes BLOB NOT NULL, cloud_size INTEGER NOT NULL, self_collides INTEGER NOT NULL, "
    "PRIMARY KEY (connection, key)) WITHOUT ROWID"
)
"""The fine level's table (docs/database.md, "The fine level"; only in a database built with
``--resolution fine``, so the default database keeps its schema): one row per fine key, its
cloud in the key's canonical frame as int8 triples (i, j, k)."""


def _write_fine(con: sqlite3.Connection, settings: BuildSettings,
                results: dict[str, bytes]) -> dict[str, Any]:
    """The fine level's rows from the finished tasks; returns its meta entry."""
    con.execute(FINE_TABLE)
    codes = fine_level_keys(settings.limit)
    counts: dict[str, dict[str, int]] = {}
    for conn in settings.fine:
        cl = _collect_clouds(results, conn.value, len(codes), prefix="fine")
        sizes = np.diff(cl.offsets)
        blobs = cl.boxes.astype(np.int8)
        sc = cl.collision[:, 0] >= 0
        con.executemany(
            "INSERT INTO fine_clouds VALUES (?, ?, ?, ?, ?)",
            ((conn.value, int(k), blobs[int(a):int(b)].tobytes(), int(n), int(x))
             for k, a, b, n, x in zip(codes.tolist(), cl.offsets[:-1].tolist(),
                                      cl.offsets[1:].tolist(), sizes.tolist(), sc.tolist(),
                                      strict=True)))
        counts[conn.value] = {"keys": len(codes), "self_colliding": int(sc.sum()),
                              "boxes": int(sizes.sum())}
    return {"connections": [c.value for c in settings.fine], "lattice": FINE_RESOLUTION,
            "limit": settings.limit, "counts": counts, "checksum": fine_checksum(con),
            "frame": "canonical: the fine key's move (roombots/planning/fine.py); a move's "
                     "cloud is its key's turned by its joint-0 class"}


# --- executors ---------------------------------------------------------------------------------

def _run_local(tasks: Sequence[Task], workers: int) -> Iterator[tuple[str, bytes]]:
    """Results of ``tasks`` in completion order, on ``workers`` local processes (1: here)."""
    if workers <= 1 or len(tasks) <= 1:
        for t in tasks:
            yield run_task(t)
        return
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        pending: set[Future[tuple[str, bytes]]] = set()
        queue = list(tasks)[::-1]
        try:
            while queue or pending:
                while queue and len(pending) < 2 * workers:
                    pending.add(pool.submit(run_task, queue.pop()))
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for f in done:
                    yield f.result()
        finally:
            for f in pending:
                f.cancel()


def _run_dask(tasks: Sequence[Task], address: str) -> Iterator[tuple[str, bytes]]:
    """Results of ``tasks`` in completion order, on the Dask cluster at ``address``."""
    from dask.distributed import Client, as_completed

    token = os.urandom(4).hex()
    with Client(address, set_as_default=False) as client:
        futures = [client.submit(run_task, t, key=f"roombots-{token}-{t.name}", pure=False)
                   for t in tasks]
        for fut in as_completed(futures, loop=client.loop):
            yield fut.result()


# --- the partial file ----------------------------------------------------------------------------

_WORK_TABLE = (
    "CREATE TABLE IF NOT EXISTS build_work (task TEXT PRIMARY KEY, payload BLOB NOT NULL) "
    "WITHOUT ROWID"
)


def partial_path(out: Path) -> Path:
    """Where a build of ``out`` keeps its work until it is complete."""
    return out.with_name(out.name + ".partial")


def first_stage_path(out: Path) -> Path:
    """Where a build of ``out`` with ``first=`` writes the database of its first connection
    type alone (until ``out`` is written)."""
    return out.with_name(out.name + ".partial-first")


def _write_stage(out: Path, plans: list[_ConnectionPlan], plan: _ConnectionPlan,
                 settings: BuildSettings, results: dict[str, bytes]) -> Path:
    """The database of ``plan``'s connection type alone, from the results so far, written
    to a temporary file, checked and renamed to :func:`first_stage_path`."""
    path = first_stage_path(out)
    tmp = path.with_name(path.name + ".tmp")
    _remove_db(tmp)
    con = sqlite3.connect(tmp)
    try:
        con.executescript(SCHEMA_PATH.read_text())
        info = {"date": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
                "first_stage_of": [p.connection.value for p in plans]}
        with con:
            _finalise(con, plans, settings, results, info, write=[plan])
    finally:
        con.close()
    try:
        verify_database(tmp)
    except DatabaseError:
        _remove_db(tmp)
        raise
    with open(tmp, "rb") as fh:
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    return path


def _remove_db(path: Path) -> None:
    for p in (path, Path(str(path) + "-wal"), Path(str(path) + "-shm"),
              Path(str(path) + "-journal")):
        with contextlib.suppress(FileNotFoundError):
            p.unlink()


def _open_partial(
    path: Path, params: dict[str, Any], chunking: dict[str, int]
) -> tuple[sqlite3.Connection, bool]:
    """The partial database, created or reopened; (connection, whether it was resumed).

    An existing partial file is resumed when it was made with the same parameters and
    chunking (or is already complete with the same parameters); otherwise it is deleted."""
    text = json.dumps(params, sort_keys=True)
    chunks = json.dumps(chunking, sort_keys=True)
    if path.exists():
        try:
            con = sqlite3.connect(path)
            meta = dict(con.execute(
                "SELECT key, value FROM meta WHERE key IN ('build_params', 'build_chunking')"))
            working = con.execute(
                "SELECT COUNT(*) FROM sqlite_master WHERE name = 'build_work'").fetchone()[0]
            if meta.get("build_params") == text and (
                not working or meta.get("build_chunking") == chunks
            ):
                return con, True
            con.close()
        except sqlite3.DatabaseError:
            pass
        _remove_db(path)
    con = sqlite3.connect(path)
    con.execute("PRAGMA journal_mode = WAL")
    con.executescript(SCHEMA_PATH.read_text())
    con.execute(_WORK_TABLE)
    con.executemany("INSERT INTO meta (key, value) VALUES (?, ?)",
                    [("build_params", text), ("build_chunking", chunks)])
    con.commit()
    return con, False


# --- assembling ---------------------------------------------------------------------------

@dataclass
class _Clouds:
    """Decoded canonical clouds of one connection, in key order."""

    offsets: IntArray        # (U + 1,)
    boxes: IntArray          # (sum, 3)
    durations: FloatArray    # (U,)
    collision: FloatArray    # (U, 3): submodule a, b, time; -1 if none

    def extent(self) -> IntArray:
        """Largest |coordinate| per axis of each cloud, shape (U, 3)."""
        sizes = np.diff(self.offsets)
        out = np.zeros((len(sizes), 3), dtype=np.int64)
        nz = sizes > 0
        if self.boxes.size:
            absb = np.abs(self.boxes)
            out[nz] = np.maximum.reduceat(absb, self.offsets[:-1][nz], axis=0)
        return out


def _collect_clouds(results: dict[str, bytes], conn: str, n_keys: int,
                    prefix: str = "clouds") -> _Clouds:
    names = sorted(k for k in results if k.startswith(f"{prefix}/{conn}/"))
    parts = [_decode(results[n]) for n in names]
    sizes = np.concatenate([p["sizes"] for p in parts]) if parts else np.zeros(0, np.int64)
    if len(sizes) != n_keys:
        raise DatabaseError(f"build: expected {n_keys} clouds for {conn}, got {len(sizes)}")
    boxes = (np.concatenate([p["boxes"] for p in parts]).astype(np.int64) if parts
             else np.zeros((0, 3), np.int64))
    return _Clouds(
        offsets=np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64),
        boxes=boxes.reshape(-1, 3),
        durations=np.concatenate([p["durations"] for p in parts]) if parts else np.zeros(0),
        collision=(np.concatenate([p["collision"] for p in parts]) if parts
                   else np.zeros((0, 3))).reshape(-1, 3),
    )


def _collect_eetl(
    results: dict[str, bytes], conn: str, n_edges: int
) -> tuple[FloatArray, FloatArray]:
    names = sorted(k for k in results if k.startswith(f"eetl/{conn}/"))
    parts = [_decode(results[n]) for n in names]
    e = np.concatenate([p["eetl"] for p in parts]) if parts else np.zeros(0)
    d = np.concatenate([p["durations"] for p in parts]) if parts else np.zeros(0)
    if len(e) != n_edges:
        raise DatabaseError(f"build: expected {n_edges} EETL values for {conn}, got {len(e)}")
    return e, d


_PERM = ([0, 1, 2], [2, 0, 1], [1, 2, 0])
"""Column order of a box after 0, 1, 2 turns about the diagonal (see rotate_boxes)."""


def _words_of(clouds: _Clouds, key_rows: IntArray, mirrored: np.ndarray, turns: IntArray,
              grid: Grid) -> U64:
    """Bitsets (K, W) of the representative clouds ``key_rows`` (K,), mirrored where
    ``mirrored`` (K,) (x <-> y), then turned ``turns`` (K,) times about the diagonal."""
    sizes = np.diff(clouds.offsets)[key_rows]
    owner = np.repeat(np.arange(len(key_rows)), sizes)
    starts = np.repeat(clouds.offsets[:-1][key_rows], sizes)
    within = np.arange(len(owner)) - np.repeat(np.cumsum(sizes) - sizes, sizes)
    boxes = clouds.boxes[starts + within]
    mir = np.asarray(mirrored, dtype=bool)[owner]
    boxes[mir] = boxes[mir][:, [1, 0, 2]]
    t = np.mod(turns, 3)[owner]
    rotated = boxes.copy()
    for k in (1, 2):
        sel = t == k
        rotated[sel] = boxes[sel][:, _PERM[k]]
    idx = grid.bit_index(rotated, "cloud")
    words = np.zeros((len(key_rows), grid.n_words), dtype=np.uint64)
    np.bitwise_or.at(words, (owner, idx // 64),
                     np.left_shift(np.uint64(1), (idx % 64).astype(np.uint64)))
    return words


def _milestone_rows(plan: _ConnectionPlan) -> Iterable[tuple[Any, ...]]:
    t = plan.table
    for i in plan.ids.tolist():
        yield (
            plan.connection.value, i, *map(float, t.q_rad[i]), *map(int, t.q_move[i]),
            json.dumps(np.asarray(t.element_boxes[i]).astype(int).tolist()),
            *map(float, t.end_position[i]), t.names[i], t.kinds[i],
        )


def _extent(ext: IntArray, rows: IntArray, mirrored: np.ndarray, turns: IntArray) -> IntArray:
    """Largest |coordinate| per axis (3,) over clouds ``rows``, mirrored and turned."""
    e = ext[rows]
    mir = np.asarray(mirrored, dtype=bool)
    e[mir] = e[mir][:, [1, 0, 2]]
    out = np.zeros(3, dtype=np.int64)
    for k in range(3):
        sel = np.mod(turns, 3) == k
        if sel.any():
            np.maximum(out, e[sel][:, _PERM[k]].max(axis=0), out=out)
    return out


def _finalise(con: sqlite3.Connection, plans: list[_ConnectionPlan], settings: BuildSettings,
              results: dict[str, bytes], build_info: dict[str, Any],
              write: list[_ConnectionPlan] | None = None) -> str:
    """Write milestones, edges, direct clouds and meta; drop the work; returns the checksum.

    ``write``: only these plans (a first stage of the build, see ``first`` in
    :func:`build_database`); the representative clouds are still those of all ``plans``, so
    that the same task results serve both. Default: every plan."""
    tables, placements = _representatives(plans)
    if write is not None:
        needed = {placements[p.connection.value].rep_connection for p in write}
        tables = {c: k for c, k in tables.items() if c in needed}
        plans = write
    clouds = {c: _collect_clouds(results, c, len(keys)) for c, keys in tables.items()}
    extents = {c: cl.extent() for c, cl in clouds.items()}
    # Per plan: representative row and mirror flag of every edge and direct move.
    edge_rep: dict[str, tuple[_Clouds, IntArray, np.ndarray, np.ndarray]] = {}
    direct_rep: dict[str, tuple[IntArray, np.ndarray]] = {}
    # Grid extent: over every stored cloud (edges that do not self-collide, direct clouds).
    half_edges = np.zeros(3, dtype=np.int64)
    half_all = np.zeros(3, dtype=np.int64)
    for p in plans:
        pl = placements[p.connection.value]
        c = clouds[pl.rep_connection]
        ext = extents[pl.rep_connection]
        rows, mir = pl.rows[p.edge_key], pl.mirrored[p.edge_key]
        ok = c.collision[rows, 0] < 0
        edge_rep[p.connection.value] = (c, rows, mir, ok)
        e = _extent(ext, rows[ok], mir[ok], p.edge_turns[ok])
        np.maximum(half_edges, e, out=half_edges)
        np.maximum(half_all, e, out=half_all)
        drows, dmir = pl.rows[p.direct_key], pl.mirrored[p.direct_key]
        direct_rep[p.connection.value] = (drows, dmir)
        if len(drows):
            np.maximum(half_all, _extent(ext, drows, dmir, p.direct_turns), out=half_all)
    grid = Grid.centred((int(half_all[0]), int(half_all[1]), int(half_all[2])))

    counts: dict[str, dict[str, int]] = {}
    for p in plans:
        conn = p.connection.value
        c, rows, mir, ok = edge_rep[conn]
        eetl_all, dur_all = _collect_eetl(results, conn, len(p.src))
        con.executemany(
            "INSERT INTO milestones VALUES (?,?, ?,?,?,?,?,?, ?,?,?,?,?,?, ?, ?,?,?, ?,?)",
            _milestone_rows(p),
        )
        sizes = np.diff(c.offsets)
        words = _words_of(c, rows[ok], mir[ok], p.edge_turns[ok], grid).astype("<u8")
        edge_rows = zip(
            p.src[ok].tolist(), p.dst[ok].tolist(), (w.tobytes() for w in words),
            sizes[rows[ok]].tolist(), dur_all[ok].tolist(), eetl_all[ok].tolist(),
            strict=True,
        )
        con.executemany(
            "INSERT INTO edges VALUES (?, ?, ?, ?, ?, ?, ?)",
            ((conn, *r) for r in edge_rows),
        )
        drows, dmir = direct_rep[conn]
        n_direct = len(p.direct_src)
        for lo in range(0, n_direct, 20000):
            sl = slice(lo, lo + 20000)
            dk = drows[sl]
            dw = _words_of(c, dk, dmir[sl], p.direct_turns[sl], grid).astype("<u8")
            col = c.collision[dk]
            con.executemany(
                "INSERT INTO direct_clouds VALUES (?, ?, ?, ?, ?, ?, ?)",
                ((conn, int(s), int(d), w.tobytes(), int(sz), float(du),
                  None if cc[0] < 0 else json.dumps(
                      {"submodules": [int(cc[0]), int(cc[1])], "time_s": float(cc[2])}))
                 for s, d, w, sz, du, cc in zip(
                     p.direct_src[sl], p.direct_dst[sl], dw, sizes[dk], c.durations[dk], col,
                     strict=True)),
            )
        counts[conn] = {
            "milestones": len(p.ids),
            "neighbour_moves": len(p.src),
            "edges": int(ok.sum()),
            "self_colliding_dropped": int((~ok).sum()),
            "distinct_clouds": len(p.keys),
            "direct_clouds": n_direct,
            "direct_self_colliding": int((c.collision[drows, 0] >= 0).sum()),
        }
    computed = {c: len(keys) for c, keys in tables.items()}
    checksum = _checksum(con)
    meta: dict[str, Any] = {
        "schema_version": SCHEMA_VERSION,
        "model_hash": database_hash(settings.cloud),
        "model_constants_hash": model.model_hash(),
        "cloud_settings": settings.cloud.key(),
        "box_size": model.BOX,
        "grid": {"lo": list(grid.lo), "shape": list(grid.shape),
                 "half_extent": [int(v) for v in half_all], "n_bits": grid.n_bits,
                 "n_words": grid.n_words},
        "grid_extent_edges": [int(v) for v in half_edges],
        "neighbours": settings.neighbours.key(),
        "connections": [p.connection.value for p in plans],
        "direct_pairs": [c.value for c in settings.direct_pairs
                         if c in {p.connection for p in plans}],
        "limit": settings.limit,
        "symmetry": "joint 0 (turns about the root-frame diagonal, box (i,j,k) -> (k,i,j)), "
                    "joint 5's start value, mirror (SRS<->SRZ, PAR, PER; box (i,j,k) -> "
                    "(j,i,k)); see roombots/planning/milestones.py",
        "clouds_computed": computed,
        "counts": counts,
        "checksum": checksum,
        "build": build_info,
    }
    if settings.fine and write is None:
        meta["fine"] = _write_fine(con, settings, results)
    con.executemany("INSERT OR REPLACE INTO meta (key, value) VALUES (?, ?)",
                    [(k, json.dumps(v, sort_keys=True)) for k, v in meta.items()])
    con.execute("DELETE FROM meta WHERE key = 'build_chunking'")
    con.execute("DROP TABLE IF EXISTS build_work")
    return checksum


# --- the build ----------------------------------------------------------------------------

def build_database(
    out_path: str | os.PathLike[str] = DEFAULT_DB_PATH,
    connections: Sequence[Connection | str] | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    direct_pairs: Sequence[Connection | str] | bool = False,
    progress: ProgressFn | None = None,
    *,
    neighbours: NeighbourSettings = DEFAULT_NEIGHBOURS,
    cloud: CloudSettings = DEFAULT_CLOUD,
    limit: int | None = None,
    chunk_size: int = 256,
    first: Connection | str | None = None,
    on_first: Callable[[Path], None] | None = None,
    fine: Sequence[Connection | str] | bool = False,
) -> BuildResult:
    """Build the database at ``out_path`` (see the module docstring).

    Args:
        out_path: the database file; replaced only when the new one is complete and checked.
        connections: connection types (default all four).
        workers: local worker processes (default: the number of CPUs; 1: in this process).
        scheduler: address of a Dask distributed scheduler (``tcp://host:port``); when given,
            the chunks run there instead of on local processes.
        direct_pairs: also build the direct clouds: ``True`` for every connection built, or
            the connection types.
        progress: called with (moves done, moves in total) as chunks finish.
        neighbours: thresholds of the neighbour relation.
        cloud: parameters of the cloud computation.
        limit: only the first ``limit`` milestones of each connection are sources (tests).
        chunk_size: moves per cloud task.
        first: build this connection type's tasks first and, as soon as they are done,
            write a database of it alone to :func:`first_stage_path` (atomically, checked)
            and call ``on_first`` with its path; the rest of the build goes on. The full
            database is the same as without ``first`` (only the task order changes); the
            first-stage file is removed once ``out_path`` is written.
        on_first: see ``first``.
        fine: also build the fine level (``--resolution fine``): ``True`` for every
            connection built, or the connection types. The roadmap's tables and checksum
            are those of the same build without it.
    """
    t0 = time.perf_counter()
    out = Path(out_path)
    conns = tuple(Connection.parse(c) for c in (connections or list(Connection)))
    if len(set(conns)) != len(conns):
        raise ValueError(f"connections: expected distinct values, got {[c.value for c in conns]}")
    if direct_pairs is True:
        direct = conns
    elif direct_pairs is False:
        direct = ()
    else:
        direct = tuple(Connection.parse(c) for c in direct_pairs)
    fine_conns = (conns if fine is True else () if fine is False
                  else tuple(Connection.parse(c) for c in fine))
    settings = BuildSettings(connections=conns, neighbours=neighbours, cloud=cloud,
                             direct_pairs=direct, limit=limit, chunk_size=chunk_size,
                             fine=fine_conns)
    n_workers = max(1, int(workers if workers is not None else (os.cpu_count() or 1)))
    out.parent.mkdir(parents=True, exist_ok=True)
    partial = partial_path(out)

    first_conn = None if first is None else Connection.parse(first)
    if first_conn is not None and first_conn not in conns:
        raise ValueError(f"first: expected one of the connections built "
                         f"{[c.value for c in conns]}, got {first_conn.value}")
    plans = [_plan_connection(c, settings) for c in conns]
    tables, placements = _representatives(plans)
    tasks = _tasks(plans, tables, settings)
    total = sum(t.size for t in tasks)
    stage_plan: _ConnectionPlan | None = None
    stage_names: set[str] = set()
    if first_conn is not None and len(conns) > 1:
        stage_plan = next(p for p in plans if p.connection == first_conn)
        rep = placements[first_conn.value].rep_connection
        stage_names = {t.name for t in tasks if t.name.startswith(
            (f"clouds/{rep}/", f"eetl/{first_conn.value}/"))}
        # The first stage's tasks first (the order of tasks does not change the content).
        tasks = ([t for t in tasks if t.name in stage_names]
                 + [t for t in tasks if t.name not in stage_names])
    stage_written = False

    def write_stage(results: dict[str, bytes]) -> None:
        nonlocal stage_written
        assert stage_plan is not None
        stage_written = True
        path = _write_stage(out, plans, stage_plan, settings, results)
        if on_first is not None:
            on_first(path)

    con, _ = _open_partial(partial, settings.key(), settings.chunking())
    try:
        complete = con.execute(
            "SELECT COUNT(*) FROM sqlite_master WHERE name = 'build_work'"
        ).fetchone()[0] == 0
        results: dict[str, bytes] = {}
        if not complete:
            results = dict(con.execute("SELECT task, payload FROM build_work"))
        names = {t.name for t in tasks}
        results = {k: v for k, v in results.items() if k in names}
        resumed = len(results)
        todo = [t for t in tasks if t.name not in results]
        done = total - sum(t.size for t in todo) if not complete else total
        if progress is not None:
            progress(done, total)
        computed = 0
        if not complete and stage_plan is not None and stage_names <= results.keys():
            write_stage(results)
        if not complete:
            runner = (_run_dask(todo, scheduler) if scheduler
                      else _run_local(todo, n_workers))
            sizes = {t.name: t.size for t in todo}
            for name, payload in runner:
                con.execute("INSERT OR REPLACE INTO build_work (task, payload) VALUES (?, ?)",
                            (name, payload))
                con.commit()
                results[name] = payload
                done += sizes[name]
                if name.startswith(("clouds/", "fine/")):
                    computed += sizes[name]
                if progress is not None:
                    progress(done, total)
                if (stage_plan is not None and not stage_written
                        and stage_names <= results.keys()):
                    write_stage(results)
            build_info = {
                "date": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
                "duration_s": round(time.perf_counter() - t0, 3),
                "workers": n_workers if not scheduler else None,
                "scheduler": bool(scheduler),
                "tasks": len(tasks),
                "tasks_resumed": resumed,
                **settings.chunking(),
            }
            with con:
                _finalise(con, plans, settings, results, build_info)
            build_info["computed_s"] = build_info.pop("duration_s")
            build_info["duration_s"] = round(time.perf_counter() - t0, 3)
            with con:
                con.execute("UPDATE meta SET value = ? WHERE key = 'build'",
                            (json.dumps(build_info, sort_keys=True),))
            con.execute("VACUUM")
        con.execute("PRAGMA journal_mode = DELETE")
    finally:
        con.close()
    try:
        meta = verify_database(partial)
    except DatabaseError:
        _remove_db(partial)
        raise
    with open(partial, "rb") as fh:
        os.fsync(fh.fileno())
    os.replace(partial, out)
    _remove_db(first_stage_path(out))
    grid_meta = meta["grid"]
    return BuildResult(
        path=out,
        grid=Grid(tuple(grid_meta["lo"]), tuple(grid_meta["shape"])),  # type: ignore[arg-type]
        edges={k: v["edges"] for k, v in meta["counts"].items()},
        self_colliding={k: v["self_colliding_dropped"] for k, v in meta["counts"].items()},
        tasks_total=len(tasks),
        tasks_resumed=resumed,
        clouds_computed=computed,
        duration_s=time.perf_counter() - t0,
        file_size=out.stat().st_size,
        checksum=meta["checksum"],
    )


__all__ = [
    "BuildResult",
    "BuildSettings",
    "Task",
    "build_database",
    "database_hash",
    "fine_checksum",
    "fine_level_keys",
    "first_stage_path",
    "partial_path",
    "run_task",
    "verify_database",
]
