"""The world database: the supervisor's persistent room state (issue 15).

One SQLite file in WAL mode (``world_schema.sql``), writable, separate from the read-only
cloud database: rooms, robots (metamodules), plates, plans, reservations, waits and an
append-only event log. Several uvicorn workers (processes) share it: **every decision that
must be exclusive is taken inside one write transaction** (``BEGIN IMMEDIATE``: one writer at
a time across processes), never in a worker's memory. A grant is decided like this:

1. a snapshot of the room is read and the walk planned *outside* any write lock (planning is
   the slow part);
2. in one ``BEGIN IMMEDIATE`` transaction the state is read again and the boxes to reserve
   are checked against every other robot's reservation, current boxes and the lying plates
   (:func:`roombots.room.reservations.conflicts`); only if nothing conflicts is the
   reservation written (with its event) and committed. Otherwise the transaction is rolled
   back and the walk re-planned on the new state (``replans``).

A commit is what an HTTP answer acknowledges; SQLite's WAL makes a committed transaction
survive a killed process (SIGKILL), and an uncommitted one vanish whole: after a restart the
state is what the last acknowledged answers said, with no half-granted plan.

Geometry stays out of this module: callers (``roombots.room.fleet``) plan and give the boxes
(flat room keys ``(k*ny + j)*nx + i``). Times come from ``clock`` (seconds; the benchmark
runs an accelerated one). Leases: a reservation expires ``lease_s`` after its grant or its
robot's last call; an expired one marks the robot ``stale`` and **keeps its boxes reserved**
(a robot that stopped reporting may still be in them) until an admin clears it. A robot's
own call renews a lease that ran out before anyone marked it stale, ``heartbeat`` renews
it on demand, and a process expires no lease during its first ``lease_s`` after it starts
(``start_grace``). Progress reports are idempotent (``progress_reports``: a resend gets the
first answer, ``repeated``); a robot that gives boxes up wakes the robots waiting for it
(a ``wake`` event).
"""

from __future__ import annotations

import hashlib
import json
import secrets
import sqlite3
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Final

from roombots.room.reservations import Holding, choose_victim, conflicts, find_cycle

WORLD_SCHEMA_PATH: Final = Path(__file__).with_name("world_schema.sql")
WORLD_SCHEMA_VERSION: Final = 1
BLOCKING: Final = ("active", "failed", "stale")
"""Reservation states that hold their boxes."""
ROBOT_STATES: Final = ("idle", "moving", "waiting", "failed", "stale")
PROGRESS_SCHEMA: Final = """
CREATE TABLE IF NOT EXISTS progress_reports (
    id          INTEGER PRIMARY KEY AUTOINCREMENT,
    room        TEXT NOT NULL,
    robot       INTEGER NOT NULL REFERENCES robots(id),
    plan        INTEGER,               -- the robot's plan when it reported
    plan_after  INTEGER,               -- its plan after (a relay may grant the next leg)
    step        INTEGER NOT NULL,
    status      TEXT NOT NULL,         -- done | failed
    pose        TEXT,                  -- the reported pose (failed with q), JSON, or NULL
    answer      TEXT NOT NULL,         -- the answer given (JSON): what a resend gets back
    time        REAL NOT NULL
);
CREATE INDEX IF NOT EXISTS progress_reports_robot ON progress_reports (robot, plan, step);
"""
"""Every applied progress report and its answer (``World.progress``: a resent report is
answered from here, idempotently). Created beside ``world_schema.sql``'s tables (an older
world file gains it on open; the schema version is unchanged: nothing else moved)."""


class NotFound(LookupError):
    """An unknown room, robot or plate (a 404 at the HTTP edge)."""


class Conflict(RuntimeError):
    """A request that the state does not allow now (a 409): e.g. a stale robot asking for a
    walk, a progress report for a step that is not the next one."""


def token_sha(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()


@dataclass(frozen=True)
class RobotRow:
    id: int
    room: str
    name: str
    connection: str
    fixed: str
    site: tuple[int, ...]
    q: tuple[float, ...]
    """Joints in move units (6)."""
    boxes: frozenset[int]
    state: str
    plan: int | None


@dataclass(frozen=True)
class ReservationRow:
    id: int
    robot: int
    plan: int
    first_step: int
    last_step: int
    next_step: int
    boxes: frozenset[int]
    state: str
    expires_at: float


@dataclass(frozen=True)
class PlateRow:
    id: int
    name: str
    boxes: frozenset[int]
    state: str
    carrier: int | None


@dataclass(frozen=True)
class Snapshot:
    """A consistent read of one room: what a planner plans against."""

    room: str
    room_json: dict[str, Any]
    version: int
    robots: tuple[RobotRow, ...]
    reservations: tuple[ReservationRow, ...]
    """The blocking ones (active, failed, stale)."""
    plates: tuple[PlateRow, ...]
    time: float

    @property
    def shape(self) -> tuple[int, int, int]:
        s = self.room_json["shape"]
        return int(s[0]), int(s[1]), int(s[2])

    def robot(self, robot_id: int) -> RobotRow:
        for r in self.robots:
            if r.id == robot_id:
                return r
        raise NotFound(f"robot: no robot {robot_id} in room {self.room!r}")

    def holdings(self) -> list[Holding]:
        res: dict[int, set[int]] = {}
        for v in self.reservations:
            res.setdefault(v.robot, set()).update(v.boxes)
        return [Holding(r.id, r.boxes, frozenset(res.get(r.id, ()))) for r in self.robots]

    def lying_plates(self) -> dict[int, frozenset[int]]:
        return {p.id: p.boxes for p in self.plates if p.state == "lying" and p.boxes}


@dataclass(frozen=True)
class Proposal:
    """What a planner proposes for one robot (see ``roombots.room.fleet``).

    Attributes:
        status: ``found`` | ``wait`` | ``planning`` (not decided within the request's
            planning time: ask again) | ``no_path`` | ``limit_reached`` | ``invalid_goal``
            | ``invalid_start``.
        steps: the walk's steps (JSON objects); each carries ``boxes`` (flat keys it sweeps)
            and ``after`` (``{fixed, site, q, boxes}``: the robot after it).
        waiting_for: for ``wait``, the robots whose reservations are in the way.
        reason: why, for anything but ``found``.
        extra: fields passed through to the answer (planning time, duration, ...).
    """

    status: str
    steps: tuple[dict[str, Any], ...] = ()
    waiting_for: tuple[int, ...] = ()
    reason: str = ""
    extra: dict[str, Any] = field(default_factory=dict)


Planner = Callable[[Snapshot, RobotRow], Any]
"""(snapshot, robot) -> a :class:`Proposal` (or any object with its fields)."""


@dataclass(frozen=True)
class WalkAnswer:
    status: str
    steps: tuple[dict[str, Any], ...]
    reservation: dict[str, Any] | None
    waiting_for: tuple[int, ...]
    replans: int
    plan: int | None
    reason: str
    deadlock: tuple[int, ...] | None
    extra: dict[str, Any]


def _keys(text: str) -> frozenset[int]:
    return frozenset(json.loads(text))


def _dump_keys(keys: Sequence[int] | set[int] | frozenset[int]) -> str:
    return json.dumps(sorted(int(k) for k in keys))


ProgressHook = Callable[["World", sqlite3.Connection, str, int, int, str, float], None]
"""(world, transaction, room, robot, step, status, now): run by :meth:`World.progress` in its
write transaction after the report is applied (``db.relay.on_progress`` registers itself)."""


class World:
    """The world database at ``path`` (created with its schema if missing)."""

    progress_hooks: ClassVar[list[ProgressHook]] = []
    """Run in every progress report's transaction (the relay's auto-advance, ``db/relay.py``)."""

    def __init__(self, path: Path | str, lease_s: float = 30.0,
                 clock: Callable[[], float] = time.time, max_replans: int = 3,
                 busy_timeout_s: float = 60.0) -> None:
        if not lease_s > 0:
            raise ValueError(f"lease_s: expected a number > 0, got {lease_s!r}")
        self.path = Path(path)
        self.lease_s = float(lease_s)
        self.clock = clock
        self.max_replans = int(max_replans)
        self.busy_timeout_s = busy_timeout_s
        self._grace_until = float("-inf")
        self._local = threading.local()
        self._all: list[sqlite3.Connection] = []
        self._all_lock = threading.Lock()
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ValueError(f"world: cannot create the directory of {self.path}: {exc}"
                             ) from None
        con = self._con()
        con.executescript(WORLD_SCHEMA_PATH.read_text())
        con.executescript(PROGRESS_SCHEMA)
        with self._tx() as c:
            row = c.execute("SELECT value FROM world_meta WHERE key='schema_version'").fetchone()
            if row is None:
                c.execute("INSERT INTO world_meta VALUES ('schema_version', ?)",
                          (str(WORLD_SCHEMA_VERSION),))
            elif int(row[0]) != WORLD_SCHEMA_VERSION:
                raise ValueError(f"world: {self.path} has schema version {row[0]}, expected "
                                 f"{WORLD_SCHEMA_VERSION}")

    # --- connections and transactions -------------------------------------------------

    def _con(self) -> sqlite3.Connection:
        con: sqlite3.Connection | None = getattr(self._local, "con", None)
        if con is None:
            try:
                con = sqlite3.connect(self.path, timeout=self.busy_timeout_s,
                                      isolation_level=None, check_same_thread=False)
            except sqlite3.Error as exc:
                raise ValueError(f"world: cannot open {self.path}: {exc}") from None
            con.execute("PRAGMA journal_mode=WAL")
            con.execute("PRAGMA synchronous=FULL")
            con.execute("PRAGMA foreign_keys=ON")
            self._local.con = con
            with self._all_lock:
                self._all.append(con)
        return con

    def close(self) -> None:
        with self._all_lock:
            for con in self._all:
                try:
                    con.close()
                except sqlite3.Error:
                    pass
            self._all.clear()
        self._local = threading.local()

    @contextmanager
    def _tx(self) -> Iterator[sqlite3.Connection]:
        """One write transaction (``BEGIN IMMEDIATE``: the write lock from the start)."""
        con = self._con()
        con.execute("BEGIN IMMEDIATE")
        try:
            yield con
        except BaseException:
            con.execute("ROLLBACK")
            raise
        con.execute("COMMIT")

    @contextmanager
    def _read(self) -> Iterator[sqlite3.Connection]:
        con = self._con()
        con.execute("BEGIN")
        try:
            yield con
        finally:
            con.execute("COMMIT")

    def _event(self, c: sqlite3.Connection, room: str, kind: str, robot: int | None,
               data: dict[str, Any], now: float) -> None:
        c.execute("INSERT INTO events (room, time, kind, robot, data) VALUES (?, ?, ?, ?, ?)",
                  (room, now, kind, robot, json.dumps(data, separators=(",", ":"))))

    # --- rooms ----------------------------------------------------------------------

    def put_room(self, name: str, room_json: dict[str, Any]) -> int:
        """Create or replace the room ``name`` (its JSON, ``Room.to_json``); returns its
        version. Replacing a room that robots stand in is a :class:`Conflict` when its shape
        changes (their boxes would mean other boxes)."""
        _check_name(name, "room")
        now = self.clock()
        with self._tx() as c:
            row = c.execute("SELECT version, room FROM rooms WHERE name=?", (name,)).fetchone()
            if row is None:
                version = 1
                c.execute("INSERT INTO rooms VALUES (?, ?, ?, ?)",
                          (name, json.dumps(room_json), version, now))
            else:
                old = json.loads(row[1])
                n = c.execute("SELECT COUNT(*) FROM robots WHERE room=?", (name,)).fetchone()[0]
                if n and list(old["shape"]) != list(room_json["shape"]):
                    raise Conflict(f"room: {name!r} has {n} robots; its shape "
                                   f"{list(old['shape'])} cannot change to "
                                   f"{list(room_json['shape'])}")
                version = int(row[0]) + 1
                c.execute("UPDATE rooms SET room=?, version=?, updated=? WHERE name=?",
                          (json.dumps(room_json), version, now, name))
            self._event(c, name, "room", None, {"version": version}, now)
        return version

    def _room_row(self, c: sqlite3.Connection, name: str) -> tuple[dict[str, Any], int]:
        row = c.execute("SELECT room, version FROM rooms WHERE name=?", (name,)).fetchone()
        if row is None:
            raise NotFound(f"room: no room {name!r} (PUT /v1/rooms/{name} first)")
        return json.loads(row[0]), int(row[1])

    def rooms(self) -> list[str]:
        with self._read() as c:
            return [r[0] for r in c.execute("SELECT name FROM rooms ORDER BY name")]

    # --- reading ------------------------------------------------------------------

    def _robots(self, c: sqlite3.Connection, room: str) -> tuple[RobotRow, ...]:
        rows = c.execute("SELECT id, room, name, connection, fixed, site, q, boxes, state, "
                         "plan FROM robots WHERE room=? ORDER BY id", (room,)).fetchall()
        return tuple(RobotRow(int(r[0]), r[1], r[2], r[3], r[4], tuple(json.loads(r[5])),
                              tuple(json.loads(r[6])), _keys(r[7]), r[8], r[9])
                     for r in rows)

    def _reservations(self, c: sqlite3.Connection, room: str) -> tuple[ReservationRow, ...]:
        rows = c.execute("SELECT id, robot, plan, first_step, last_step, next_step, boxes, "
                         "state, expires_at FROM reservations WHERE room=? AND state IN "
                         "('active', 'failed', 'stale') ORDER BY id", (room,)).fetchall()
        return tuple(ReservationRow(int(r[0]), int(r[1]), int(r[2]), int(r[3]), int(r[4]),
                                    int(r[5]), _keys(r[6]), r[7], float(r[8])) for r in rows)

    def _plates(self, c: sqlite3.Connection, room: str) -> tuple[PlateRow, ...]:
        rows = c.execute("SELECT id, name, boxes, state, carrier FROM plates WHERE room=? "
                         "ORDER BY id", (room,)).fetchall()
        return tuple(PlateRow(int(r[0]), r[1], _keys(r[2]), r[3], r[4]) for r in rows)

    def _snapshot(self, c: sqlite3.Connection, room: str, now: float) -> Snapshot:
        rj, version = self._room_row(c, room)
        return Snapshot(room, rj, version, self._robots(c, room), self._reservations(c, room),
                        self._plates(c, room), now)

    def snapshot(self, room: str, alive: int | None = None) -> Snapshot:
        """The room's state now (expired leases turned stale first; ``alive``: the calling
        robot, whose lease is renewed instead)."""
        self.expire(room, alive)
        with self._read() as c:
            return self._snapshot(c, room, self.clock())

    def events(self, room: str, after: int = 0, limit: int = 1000) -> list[dict[str, Any]]:
        """Events of ``room`` with ``seq > after``, oldest first (at most ``limit``)."""
        if not 1 <= limit <= 100_000:
            raise ValueError(f"limit: expected 1..100000, got {limit}")
        with self._read() as c:
            rows = c.execute("SELECT seq, time, kind, robot, data FROM events WHERE room=? AND "
                             "seq > ? ORDER BY seq LIMIT ?", (room, after, limit)).fetchall()
        return [{"seq": int(r[0]), "time": float(r[1]), "kind": r[2], "robot": r[3],
                 "data": json.loads(r[4])} for r in rows]

    def all_events(self) -> list[dict[str, Any]]:
        """Every event of every room (the independent checkers replay them)."""
        with self._read() as c:
            rows = c.execute("SELECT seq, room, time, kind, robot, data FROM events "
                             "ORDER BY seq").fetchall()
        return [{"seq": int(r[0]), "room": r[1], "time": float(r[2]), "kind": r[3],
                 "robot": r[4], "data": json.loads(r[5])} for r in rows]

    def plan_steps(self, plan: int) -> list[dict[str, Any]]:
        with self._read() as c:
            row = c.execute("SELECT steps FROM plans WHERE id=?", (plan,)).fetchone()
        if row is None:
            raise NotFound(f"plan: no plan {plan}")
        out: list[dict[str, Any]] = json.loads(row[0])
        return out

    # --- robots and plates ----------------------------------------------------------

    def add_robot(self, room: str, name: str, connection: str, fixed: str,
                  site: Sequence[int], q_move: Sequence[float], boxes: set[int] | frozenset[int]
                  ) -> tuple[int, str]:
        """A robot standing in ``boxes`` (flat keys) at (fixed, site, q); returns (id, token).
        Boxes that another robot stands in or holds reserved, or a plate lies in, are a
        :class:`Conflict` (two robots cannot be in one box)."""
        _check_name(name, "name")
        token = secrets.token_urlsafe(24)
        now = self.clock()
        with self._tx() as c:
            self._expire(c, room, now)
            snap = self._snapshot(c, room, now)
            if any(r.name == name for r in snap.robots):
                raise Conflict(f"name: room {room!r} already has a robot named {name!r}")
            hit = conflicts(frozenset(boxes), -1, snap.holdings(), snap.lying_plates())
            if hit["reserved"] or hit["current"] or hit["plates"]:
                raise Conflict(f"boxes: the robot's boxes meet robots {hit['current']} "
                               f"(standing), reservations of {hit['reserved']}, plates "
                               f"{hit['plates']}")
            cur = c.execute(
                "INSERT INTO robots (room, name, connection, fixed, site, q, boxes, state, "
                "token_sha, plan, created) VALUES (?, ?, ?, ?, ?, ?, ?, 'idle', ?, NULL, ?)",
                (room, name, connection, fixed, json.dumps(list(site)),
                 json.dumps([float(v) for v in q_move]), _dump_keys(boxes), token_sha(token),
                 now))
            rid = int(cur.lastrowid or 0)
            self._event(c, room, "robot", rid, {"name": name, "robot_boxes": {
                str(rid): sorted(boxes)}, "state": "idle", "fixed": fixed,
                "site": list(site), "q": [float(v) for v in q_move]}, now)
        return rid, token

    def add_plate(self, room: str, name: str, boxes: set[int] | frozenset[int]) -> int:
        """A plate lying in ``boxes``; they must be free of robots and reservations."""
        _check_name(name, "name")
        now = self.clock()
        with self._tx() as c:
            self._expire(c, room, now)
            snap = self._snapshot(c, room, now)
            hit = conflicts(frozenset(boxes), -1, snap.holdings(), snap.lying_plates())
            if hit["reserved"] or hit["current"] or hit["plates"]:
                raise Conflict(f"boxes: the plate's boxes meet robots {hit['current']}, "
                               f"reservations of {hit['reserved']}, plates {hit['plates']}")
            cur = c.execute("INSERT INTO plates (room, name, boxes, state, carrier) VALUES "
                            "(?, ?, ?, 'lying', NULL)", (room, name, _dump_keys(boxes)))
            pid = int(cur.lastrowid or 0)
            self._event(c, room, "plate", None, {"plate": pid, "name": name,
                                                 "plate_boxes": sorted(boxes),
                                                 "state": "lying"}, now)
        return pid

    def move_plate(self, room: str, plate: int, state: str, boxes: set[int] | frozenset[int],
                   carrier: int | None) -> None:
        """A plate picked up (``carried`` by ``carrier``, no boxes of its own: it moves with
        the carrier's reservation) or put down (``lying`` in ``boxes``, which must be free
        of other robots' boxes and reservations: the carrier's own are allowed)."""
        if state not in ("lying", "carried", "delivered"):
            raise ValueError(f"state: expected lying, carried or delivered, got {state!r}")
        now = self.clock()
        with self._tx() as c:
            self._expire(c, room, now)
            snap = self._snapshot(c, room, now)
            if not any(p.id == plate for p in snap.plates):
                raise NotFound(f"plate: no plate {plate} in room {room!r}")
            if state == "lying":
                others = [h for h in snap.holdings() if h.robot != carrier]
                hit = conflicts(frozenset(boxes), -1, others,
                                {k: v for k, v in snap.lying_plates().items() if k != plate})
                if hit["reserved"] or hit["current"] or hit["plates"]:
                    raise Conflict(f"boxes: the plate would meet robots {hit['current']}, "
                                   f"reservations of {hit['reserved']}, plates "
                                   f"{hit['plates']}")
            keep = boxes if state != "carried" else frozenset()
            c.execute("UPDATE plates SET boxes=?, state=?, carrier=? WHERE id=?",
                      (_dump_keys(keep), state, carrier, plate))
            self._event(c, room, "plate", carrier, {"plate": plate, "plate_boxes": sorted(keep),
                                                    "state": state, "carrier": carrier}, now)

    def auth_robot(self, room: str, robot: int, token: str | None) -> str:
        """``ok`` (the token is this robot's), ``unknown`` (no robot of the room has it: 401)
        or ``forbidden`` (another robot's: 403). An unknown robot is :class:`NotFound`."""
        sha = token_sha(token) if token else ""
        with self._read() as c:
            row = c.execute("SELECT token_sha FROM robots WHERE id=? AND room=?",
                            (robot, room)).fetchone()
            if row is None:
                raise NotFound(f"robot: no robot {robot} in room {room!r}")
            if token and secrets.compare_digest(row[0], sha):
                return "ok"
            if not token:
                return "unknown"
            other = c.execute("SELECT id FROM robots WHERE token_sha=?", (sha,)).fetchone()
        return "forbidden" if other is not None else "unknown"

    def room_token_ok(self, room: str, token: str | None) -> bool:
        """Whether ``token`` is the token of some robot of ``room``."""
        if not token:
            return False
        with self._read() as c:
            return c.execute("SELECT 1 FROM robots WHERE room=? AND token_sha=?",
                             (room, token_sha(token))).fetchone() is not None

    # --- leases ---------------------------------------------------------------------

    def _expire(self, c: sqlite3.Connection, room: str, now: float,
                alive: int | None = None) -> list[int]:
        """Turn expired active leases stale. ``alive``: the robot whose authenticated call
        this is: a lease of its that ran out is renewed first (a call is a sign of life; a
        robot already marked stale stays stale; a lease still running is left as it is)."""
        if alive is not None:
            c.execute("UPDATE reservations SET expires_at=? WHERE robot=? AND state='active' "
                      "AND expires_at < ?", (now + self.lease_s, alive, now))
        if now < self._grace_until:
            return []
        rows = c.execute("SELECT id, robot FROM reservations WHERE room=? AND state='active' "
                         "AND expires_at < ?", (room, now)).fetchall()
        out = []
        for rid, robot in rows:
            c.execute("UPDATE reservations SET state='stale' WHERE id=?", (rid,))
            c.execute("UPDATE robots SET state='stale' WHERE id=?", (robot,))
            c.execute("DELETE FROM waits WHERE robot=?", (robot,))
            self._event(c, room, "stale", int(robot), {"reservation": int(rid),
                                                       "state": "stale"}, now)
            out.append(int(robot))
        return out

    def expire(self, room: str, alive: int | None = None) -> list[int]:
        """Turn the room's expired leases stale (their boxes stay reserved); the robots.
        ``alive``: the calling robot, whose own lease is renewed first."""
        now = self.clock()
        if now < self._grace_until:
            return []
        with self._read() as c:
            due = c.execute("SELECT 1 FROM reservations WHERE room=? AND state='active' AND "
                            "expires_at < ? LIMIT 1", (room, now)).fetchone()
        if due is None:
            return []
        with self._tx() as c:
            return self._expire(c, room, now, alive)

    def heartbeat(self, room: str, robot: int) -> dict[str, Any]:
        """Robot ``robot`` is alive: renew its lease (every active reservation it holds runs
        ``lease_s`` from now). No event (heartbeats would flood the log; ``GET`` shows the
        new ``expires_at``). A stale robot is a :class:`Conflict` (an admin must clear it)."""
        now = self.clock()
        with self._tx() as c:
            self._expire(c, room, now, alive=robot)
            me = self._snapshot(c, room, now).robot(robot)
            if me.state == "stale":
                raise Conflict(f"robot: {robot} is stale (its lease expired before this "
                               f"heartbeat); an admin must clear it")
            self._renew(c, robot, now)
            rows = c.execute("SELECT expires_at FROM reservations WHERE robot=? AND "
                             "state='active'", (robot,)).fetchall()
        return {"robot": robot, "state": me.state, "lease_s": self.lease_s,
                "expires_at": max((float(r[0]) for r in rows), default=None)}

    def start_grace(self) -> float:
        """Start-up grace: this process expires no lease during its first ``lease_s`` (a
        robot cannot report while the supervisor is down or a restarted worker is not yet
        answering, so a lease is never shorter than one full lease after a (re)start).
        Nothing in the database changes (``expires_at`` stays as granted: the state after a
        restart is what the last answers said); a lease still past its end after the grace
        turns stale as usual. Called when a server process opens the world; returns the
        time the grace ends."""
        self._grace_until = self.clock() + self.lease_s
        return self._grace_until

    # --- walks ----------------------------------------------------------------------

    def request_walk(self, room: str, robot: int, goal: dict[str, Any], planner: Planner,
                     horizon: int | None = None) -> WalkAnswer:
        """Plan (``planner``, outside the write lock) and, if found, grant the reservation of
        the first ``horizon`` steps (all if ``None``) in one write transaction, re-planning
        (at most ``max_replans`` times) when the state changed in between so that the grant
        would conflict. ``wait``: the robot keeps what it holds and is recorded as waiting
        for ``waiting_for``; a wait that closes a cycle of the wait-for graph is a deadlock,
        broken by this robot yielding (:meth:`_yield`): status ``yield``."""
        if horizon is not None and (isinstance(horizon, bool) or not isinstance(horizon, int)
                                    or horizon < 1):
            raise ValueError(f"horizon: expected an integer >= 1 or null, got {horizon!r}")
        replans = 0
        while True:
            snap = self.snapshot(room, alive=robot)
            me = snap.robot(robot)
            if me.state in ("stale", "failed"):
                raise Conflict(f"robot: {robot} is {me.state}; "
                               + ("an admin must clear it (POST /v1/rooms/{room}/robots/"
                                  "{id}/clear)" if me.state == "stale" else
                                  "report where it is first (progress failed with q)"))
            prop = planner(snap, me)
            if prop.status == "planning" and not any(v.robot == robot
                                                     for v in snap.reservations):
                # not decided, and nothing of the robot's to renew: no write at all (a
                # robot asks again every retry_after_ms while a long walk is planned)
                return WalkAnswer("planning", (), None, (), replans, None, prop.reason,
                                  None, prop.extra)
            now = self.clock()
            with self._tx() as c:
                self._expire(c, room, now, alive=robot)
                cur = self._snapshot(c, room, now)
                me = cur.robot(robot)
                if me.state in ("stale", "failed"):
                    raise Conflict(f"robot: {robot} is {me.state}")
                if prop.status == "found" and prop.steps:
                    n = len(prop.steps) if horizon is None else min(horizon, len(prop.steps))
                    wanted = set(me.boxes)
                    for st in prop.steps[:n]:
                        wanted.update(st["boxes"])
                    hit = conflicts(frozenset(wanted), robot, cur.holdings(),
                                    cur.lying_plates())
                    if hit["reserved"] or hit["current"] or hit["plates"]:
                        if replans < self.max_replans:
                            replans += 1
                            c.execute("ROLLBACK")
                            c.execute("BEGIN")  # the context manager commits this empty one
                            continue
                        waiting = tuple(sorted(set(hit["reserved"]) | set(hit["current"])))
                        return self._wait(c, cur, robot, waiting, replans, now,
                                          "the state changed while planning", prop.extra)
                    return self._grant(c, cur, me, goal, prop, n, wanted, replans, now)
                if prop.status == "found":  # already there: nothing to reserve
                    self._release_all(c, room, robot, now)
                    c.execute("UPDATE robots SET state='idle' WHERE id=?", (robot,))
                    c.execute("DELETE FROM waits WHERE robot=?", (robot,))
                    return WalkAnswer("found", (), None, (), replans, None, "", None,
                                      prop.extra)
                if prop.status == "wait":
                    return self._wait(c, cur, robot, prop.waiting_for, replans, now,
                                      prop.reason, prop.extra)
                self._renew(c, robot, now)
                if prop.status == "planning":  # not decided yet: it stays as it was
                    return WalkAnswer("planning", (), None, (), replans, None, prop.reason,
                                      None, prop.extra)
                c.execute("DELETE FROM waits WHERE robot=?", (robot,))
                if me.state == "waiting" and not any(v.robot == robot
                                                     for v in cur.reservations):
                    # it waits no more (no walk, or another answer): others may count on
                    # it staying where it is
                    c.execute("UPDATE robots SET state='idle' WHERE id=?", (robot,))
                return WalkAnswer(prop.status, (), None, tuple(prop.waiting_for), replans,
                                  None, prop.reason, None, prop.extra)

    def _renew(self, c: sqlite3.Connection, robot: int, now: float) -> None:
        c.execute("UPDATE reservations SET expires_at=? WHERE robot=? AND state='active'",
                  (now + self.lease_s, robot))

    def _release_all(self, c: sqlite3.Connection, room: str, robot: int, now: float) -> bool:
        """Release every reservation ``robot`` holds (and wake who waits for it); whether
        there was one."""
        rows = c.execute("SELECT id FROM reservations WHERE robot=? AND state IN "
                         "('active', 'failed', 'stale')", (robot,)).fetchall()
        for (rid,) in rows:
            c.execute("UPDATE reservations SET state='released', boxes='[]' WHERE id=?", (rid,))
            self._event(c, room, "reservation", robot, {"reservation": int(rid),
                                                        "robot": robot, "boxes": [],
                                                        "state": "released"}, now)
        if rows:
            self._wake(c, room, robot, now)
        return bool(rows)

    def _wake(self, c: sqlite3.Connection, room: str, robot: int, now: float) -> None:
        """``robot`` gave up boxes (a reservation released or shrunk, a step done, a yield,
        a clear): a ``wake`` event naming the robots waiting for it, so that they ask again
        now instead of polling (``robot`` of the event: the one that gave way)."""
        waiters = sorted(int(r) for r, wf in c.execute(
            "SELECT robot, waiting_for FROM waits WHERE room=?", (room,))
            if robot in json.loads(wf) and int(r) != robot)
        if waiters:
            self._event(c, room, "wake", robot, {"waiting": waiters, "released_by": robot},
                        now)

    def _grant(self, c: sqlite3.Connection, snap: Snapshot, me: RobotRow,
               goal: dict[str, Any], prop: Proposal, n: int, wanted: set[int], replans: int,
               now: float) -> WalkAnswer:
        room = snap.room
        self._release_all(c, room, me.id, now)
        cur = c.execute("INSERT INTO plans (room, robot, goal, steps, created) VALUES "
                        "(?, ?, ?, ?, ?)", (room, me.id, json.dumps(goal),
                                            json.dumps(list(prop.steps)), now))
        plan = int(cur.lastrowid or 0)
        expires = now + self.lease_s
        cur = c.execute("INSERT INTO reservations (room, robot, plan, first_step, last_step, "
                        "next_step, boxes, state, expires_at, created) VALUES "
                        "(?, ?, ?, 0, ?, 0, ?, 'active', ?, ?)",
                        (room, me.id, plan, n, _dump_keys(wanted), expires, now))
        rid = int(cur.lastrowid or 0)
        c.execute("UPDATE robots SET state='moving', plan=? WHERE id=?", (plan, me.id))
        c.execute("DELETE FROM waits WHERE robot=?", (me.id,))
        res = {"id": rid, "boxes": sorted(wanted), "steps": [0, n], "expires_at": expires,
               "plan": plan, "state": "active"}
        self._event(c, room, "reservation", me.id, {
            "reservation": rid, "robot": me.id, "boxes": sorted(wanted), "state": "active",
            "steps": [0, n], "plan": plan, "expires_at": expires, "replans": replans}, now)
        return WalkAnswer("found", prop.steps, res, (), replans, plan, "", None, prop.extra)

    def _wait(self, c: sqlite3.Connection, snap: Snapshot, robot: int,
              waiting_for: Sequence[int], replans: int, now: float, reason: str,
              extra: dict[str, Any]) -> WalkAnswer:
        room = snap.room
        waiting = tuple(sorted(int(w) for w in waiting_for if int(w) != robot))
        self._renew(c, robot, now)
        c.execute("INSERT OR REPLACE INTO waits (robot, room, waiting_for, since) VALUES "
                  "(?, ?, ?, ?)", (robot, room, json.dumps(list(waiting)), now))
        holders = {v.robot for v in snap.reservations} | {robot}
        graph: dict[int, list[int]] = {}
        for r, wf in c.execute("SELECT robot, waiting_for FROM waits WHERE room=?", (room,)):
            graph[int(r)] = [int(x) for x in json.loads(wf) if int(x) in holders]
        cycle = find_cycle(graph, start=robot)
        if cycle is not None:
            victim = choose_victim(cycle, robot)
            self._event(c, room, "deadlock", victim, {"cycle": cycle, "victim": victim}, now)
            self._yield(c, snap, victim, now)
            return WalkAnswer("yield", (), None, waiting, replans, None,
                              f"deadlock {cycle}: this robot gives way (its reservation is "
                              f"cut to where it stands and the step in progress); ask again",
                              tuple(cycle), extra)
        c.execute("UPDATE robots SET state='waiting' WHERE id=?", (robot,))
        self._event(c, room, "wait", robot, {"waiting_for": list(waiting), "state": "waiting"},
                    now)
        return WalkAnswer("wait", (), None, waiting, replans, None, reason or
                          "the way is reserved by other robots", None, extra)

    def _yield(self, c: sqlite3.Connection, snap: Snapshot, robot: int, now: float) -> None:
        """Break a deadlock: ``robot`` keeps only its current boxes and those of the step in
        progress (the next one it has not reported done: it may be executing it)."""
        me = snap.robot(robot)
        c.execute("DELETE FROM waits WHERE robot=?", (robot,))
        for v in snap.reservations:
            if v.robot != robot:
                continue
            keep = set(me.boxes)
            if v.next_step < v.last_step:
                steps = json.loads(c.execute("SELECT steps FROM plans WHERE id=?",
                                             (v.plan,)).fetchone()[0])
                keep.update(steps[v.next_step]["boxes"])
            last = min(v.last_step, v.next_step + 1)
            c.execute("UPDATE reservations SET boxes=?, last_step=? WHERE id=?",
                      (_dump_keys(keep), last, v.id))
            self._event(c, snap.room, "reservation", robot, {
                "reservation": v.id, "robot": robot, "boxes": sorted(keep), "state": v.state,
                "steps": [v.first_step, last], "yield": True}, now)
        c.execute("UPDATE robots SET state=? WHERE id=?",
                  ("moving" if any(v.robot == robot and v.next_step < v.last_step
                                   for v in snap.reservations) else "idle", robot))
        self._wake(c, snap.room, robot, now)

    # --- progress and admin -----------------------------------------------------------

    def progress(self, room: str, robot: int, step: int, status: str,
                 pose: dict[str, Any] | None = None, plan: int | None = None
                 ) -> dict[str, Any]:
        """Robot ``robot`` reports plan step ``step`` ``done`` or ``failed``.

        ``done``: it must be the reservation's next step; the robot's state becomes the
        step's ``after`` (foothold, joints, boxes), the reservation shrinks to the boxes of
        its remaining steps and the robot's new boxes, the lease is renewed; after its last
        step the reservation is released. ``failed``: the reservation keeps everything
        (state ``failed``) until the robot reports where it is: ``pose`` = ``{fixed, site, q,
        boxes}`` (with ``failed``) releases it and stands the robot there.
        Returns the robot's new state and its reservation (or ``None``), ``repeated``
        ``False``.

        Idempotent: every applied report is stored with its answer (``progress_reports``,
        in the report's transaction). A report of a step already reported (of the robot's
        current plan, or ``plan`` when given; also the last report before a relay granted
        the robot its next leg) with the same status and pose is answered with the first
        answer and ``repeated: True``, changing nothing and writing no event (a resend after
        a lost answer, also across a restart). A *different* report of a reported step is a
        :class:`Conflict` naming the first one, except ``failed`` with the pose after a
        ``failed`` without it (the protocol's follow-up). The calling robot's own lease is
        renewed before leases are checked (a report is a sign of life)."""
        if status not in ("done", "failed"):
            raise ValueError(f"status: expected 'done' or 'failed', got {status!r}")
        now = self.clock()
        with self._tx() as c:
            self._expire(c, room, now, alive=robot)
            snap = self._snapshot(c, room, now)
            me = snap.robot(robot)
            pose_json = None if pose is None else _pose_json(pose)
            prev = self._previous_report(c, robot, me.plan, step, plan)
            if prev is not None:
                p_status, p_pose, p_answer, p_plan = prev
                if p_status == status and p_pose == pose_json:
                    out: dict[str, Any] = {**json.loads(p_answer), "repeated": True}
                    return out
                if not (p_status == "failed" and p_pose is None and status == "failed"
                        and pose is not None):
                    raise Conflict(
                        f"step: step {step} of plan {p_plan} was already reported "
                        f"{p_status}" + (f" with pose {json.loads(p_pose)}" if p_pose else
                                         " (without q)")
                        + f"; this report ({status}" + (" with q" if pose else "") + ") "
                        "differs: resend the same report to get its answer again")
            elif plan is not None and plan != me.plan:
                raise Conflict(f"plan: robot {robot} is on plan {me.plan}, not {plan}")
            out = self._progress(c, snap, me, step, status, pose, now)
            after = c.execute("SELECT plan FROM robots WHERE id=?", (robot,)).fetchone()
            c.execute("INSERT INTO progress_reports (room, robot, plan, plan_after, step, "
                      "status, pose, answer, time) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                      (room, robot, me.plan, after[0] if after else None, step, status,
                       pose_json, json.dumps(out), now))
            return {**out, "repeated": False}

    @staticmethod
    def _previous_report(c: sqlite3.Connection, robot: int, current: int | None, step: int,
                         plan: int | None) -> tuple[str, str | None, str, int | None] | None:
        """The stored report of ``step`` this one repeats, if any: (status, pose, answer,
        plan). Looked up in ``plan`` if given, else the robot's current plan, else (a relay
        granted the next leg in that report's transaction) the robot's last report if it
        led to the current plan."""
        want = current if plan is None else plan
        if want is not None:
            row = c.execute("SELECT status, pose, answer, plan FROM progress_reports WHERE "
                            "robot=? AND plan=? AND step=? ORDER BY id DESC LIMIT 1",
                            (robot, want, step)).fetchone()
            if row is not None:
                return row[0], row[1], row[2], row[3]
        if plan is None:
            row = c.execute("SELECT status, pose, answer, plan, plan_after, step FROM "
                            "progress_reports WHERE robot=? ORDER BY id DESC LIMIT 1",
                            (robot,)).fetchone()
            if (row is not None and int(row[5]) == step and row[4] == current
                    and row[3] != current):
                return row[0], row[1], row[2], row[3]
        return None

    def _progress(self, c: sqlite3.Connection, snap: Snapshot, me: RobotRow, step: int,
                  status: str, pose: dict[str, Any] | None, now: float) -> dict[str, Any]:
        """Apply one (new) progress report in the transaction ``c``; the answer."""
        room, robot = snap.room, me.id
        mine = [v for v in snap.reservations if v.robot == robot]
        if status == "failed":
            if pose is not None:
                hit = conflicts(frozenset(pose["boxes"]), robot, snap.holdings(),
                                snap.lying_plates())
                self._release_all(c, room, robot, now)
                self._set_pose(c, room, robot, pose, "idle", now,
                               {"failed_at": step, "meets": hit})
                for hook in self.progress_hooks:
                    hook(self, c, room, robot, step, status, now)
                return {"robot": robot, "state": "idle", "reservation": None}
            if not mine:
                raise Conflict(f"robot: {robot} holds no reservation to fail")
            for v in mine:
                c.execute("UPDATE reservations SET state='failed' WHERE id=?", (v.id,))
                self._event(c, room, "reservation", robot, {
                    "reservation": v.id, "robot": robot, "boxes": sorted(v.boxes),
                    "state": "failed", "step": step}, now)
            c.execute("UPDATE robots SET state='failed' WHERE id=?", (robot,))
            for hook in self.progress_hooks:
                hook(self, c, room, robot, step, status, now)
            return {"robot": robot, "state": "failed",
                    "reservation": self._res_view(mine[0], "failed")}
        if me.state == "stale":
            raise Conflict(f"robot: {robot} is stale (its lease expired); an admin must "
                           f"clear it")
        active = [v for v in mine if v.state == "active"]
        if not active:
            raise Conflict(f"robot: {robot} holds no active reservation (state "
                           f"{me.state})")
        v = active[0]
        if step != v.next_step:
            raise Conflict(f"step: expected {v.next_step} (the next step of reservation "
                           f"{v.id}, steps {v.first_step}..{v.last_step - 1}), got {step}")
        steps = json.loads(c.execute("SELECT steps FROM plans WHERE id=?",
                                     (v.plan,)).fetchone()[0])
        after = steps[step]["after"]
        nxt = step + 1
        keep = set(after["boxes"])
        for st in steps[nxt:v.last_step]:
            keep.update(st["boxes"])
        finished = nxt >= v.last_step
        state = "idle" if finished else "moving"
        self._set_pose(c, room, robot, after, state, now, {"step": step})
        if steps[step].get("plate") is not None:  # a relay's grab or release
            self._plate_step(c, room, steps[step]["plate"], now)
        if finished:
            c.execute("UPDATE reservations SET state='released', boxes='[]', next_step=? "
                      "WHERE id=?", (nxt, v.id))
            self._event(c, room, "reservation", robot, {
                "reservation": v.id, "robot": robot, "boxes": [], "state": "released",
                "step": step}, now)
            res = None
        else:
            exp = now + self.lease_s
            c.execute("UPDATE reservations SET next_step=?, boxes=?, expires_at=? "
                      "WHERE id=?", (nxt, _dump_keys(keep), exp, v.id))
            self._event(c, room, "reservation", robot, {
                "reservation": v.id, "robot": robot, "boxes": sorted(keep),
                "state": "active", "step": step, "expires_at": exp}, now)
            res = {"id": v.id, "boxes": sorted(keep), "steps": [nxt, v.last_step],
                   "expires_at": exp, "plan": v.plan, "state": "active"}
        self._wake(c, room, robot, now)
        for hook in self.progress_hooks:
            hook(self, c, room, robot, step, status, now)
        return {"robot": robot, "state": state, "reservation": res,
                "plan_done": finished and v.last_step >= len(steps)}

    def _plate_step(self, c: sqlite3.Connection, room: str, change: dict[str, Any],
                    now: float) -> None:
        """A plan step's plate change (a relay's grab or release, ``roombots.room.relay``):
        the plate's state, boxes, carrier and pose, in the progress report's transaction."""
        pid = int(change["plate"])
        keep = [] if change["state"] == "carried" else sorted(int(k) for k in change["boxes"])
        c.execute("UPDATE plates SET boxes=?, state=?, carrier=? WHERE id=? AND room=?",
                  (_dump_keys(keep), change["state"], change.get("carrier"), pid, room))
        if change.get("pose") is not None:
            c.execute("INSERT OR REPLACE INTO plate_poses (plate, pose) VALUES (?, ?)",
                      (pid, json.dumps(change["pose"])))
        self._event(c, room, "plate", change.get("carrier"), {
            "plate": pid, "plate_boxes": keep, "state": change["state"],
            "carrier": change.get("carrier"), "pose": change.get("pose")}, now)

    def _set_pose(self, c: sqlite3.Connection, room: str, robot: int, pose: dict[str, Any],
                  state: str, now: float, extra: dict[str, Any]) -> None:
        c.execute("UPDATE robots SET fixed=?, site=?, q=?, boxes=?, state=? WHERE id=?",
                  (pose["fixed"], json.dumps(list(pose["site"])),
                   json.dumps([float(x) for x in pose["q"]]), _dump_keys(pose["boxes"]),
                   state, robot))
        self._event(c, room, "robot", robot, {
            "robot_boxes": {str(robot): sorted(pose["boxes"])}, "state": state,
            "fixed": pose["fixed"], "site": list(pose["site"]),
            "q": [float(x) for x in pose["q"]], **extra}, now)

    @staticmethod
    def _res_view(v: ReservationRow, state: str | None = None) -> dict[str, Any]:
        return {"id": v.id, "robot": v.robot, "boxes": sorted(v.boxes),
                "steps": [v.next_step, v.last_step], "expires_at": v.expires_at,
                "plan": v.plan, "state": state or v.state}

    def clear(self, room: str, robot: int, pose: dict[str, Any] | None = None) -> None:
        """Admin: release every reservation of ``robot``, forget its waits, and make it idle
        (standing at ``pose`` = ``{fixed, site, q, boxes}`` if given)."""
        now = self.clock()
        with self._tx() as c:
            snap = self._snapshot(c, room, now)
            snap.robot(robot)
            released = self._release_all(c, room, robot, now)
            c.execute("DELETE FROM waits WHERE robot=?", (robot,))
            if pose is not None:
                self._set_pose(c, room, robot, pose, "idle", now, {"cleared": True})
            else:
                c.execute("UPDATE robots SET state='idle' WHERE id=?", (robot,))
                self._event(c, room, "robot", robot, {"state": "idle", "cleared": True}, now)
            if pose is not None and not released:  # it stood elsewhere: its boxes moved
                self._wake(c, room, robot, now)

    def remove_robot(self, room: str, robot: int) -> None:
        """Admin: the robot leaves the room (its reservations released)."""
        now = self.clock()
        with self._tx() as c:
            snap = self._snapshot(c, room, now)
            snap.robot(robot)
            released = self._release_all(c, room, robot, now)
            c.execute("DELETE FROM waits WHERE robot=?", (robot,))
            c.execute("UPDATE robots SET room=room || '/removed', boxes='[]', state='idle' "
                      "WHERE id=?", (robot,))
            self._event(c, room, "robot", robot, {"robot_boxes": {str(robot): []},
                                                  "state": "removed"}, now)
            if not released:  # its standing boxes are free now
                self._wake(c, room, robot, now)

    def state_view(self, room: str) -> dict[str, Any]:
        """The room's state as ``GET /v1/rooms/{room}`` answers it (boxes as flat keys here;
        the route turns them into box triples)."""
        snap = self.snapshot(room)
        with self._read() as c:
            last = c.execute("SELECT MAX(seq) FROM events WHERE room=?", (room,)).fetchone()[0]
            waits = {int(r): json.loads(w) for r, w in c.execute(
                "SELECT robot, waiting_for FROM waits WHERE room=?", (room,))}
        return {"snapshot": snap, "waits": waits, "last_event": int(last or 0)}


def _pose_json(pose: dict[str, Any]) -> str:
    """A reported pose as canonical JSON (to compare a resend with the first report)."""
    return json.dumps({"fixed": pose["fixed"], "site": [int(v) for v in pose["site"]],
                       "q": [float(v) for v in pose["q"]],
                       "boxes": sorted(int(k) for k in pose["boxes"])},
                      separators=(",", ":"))


def _check_name(name: str, what: str) -> None:
    if not isinstance(name, str) or not 1 <= len(name) <= 100 or not all(
            ch.isalnum() or ch in "-_." for ch in name):
        raise ValueError(f"{what}: expected 1..100 letters, digits, '-', '_' or '.', got "
                         f"{name!r}")


__all__ = [
    "BLOCKING",
    "Conflict",
    "NotFound",
    "Planner",
    "PlateRow",
    "Proposal",
    "ReservationRow",
    "RobotRow",
    "Snapshot",
    "WalkAnswer",
    "World",
    "default_world_path",
    "token_sha",
]


def default_world_path(cloud_db: Path | str) -> Path:
    """Where the world database lives by default: ``world.sqlite`` beside the cloud database
    when that directory is writable, else ``$XDG_DATA_HOME/roombots/world.sqlite``
    (``~/.local/share/roombots``)."""
    import os

    here = Path(cloud_db).resolve().parent
    if os.access(here, os.W_OK):
        return here / "world.sqlite"
    base = Path(os.environ.get("XDG_DATA_HOME") or Path.home() / ".local" / "share")
    return base / "roombots" / "world.sqlite"
