"""HTTP client of the supervisor (docs/api.md), as the viewer uses it.

Every failure (connection refused, timeout, a 4xx/5xx, a body that is not the
documented JSON) becomes a :class:`SupervisorError` whose message says which
request failed and why, so that the GUI can show it instead of swallowing it.
Replies are parsed into small frozen dataclasses at this edge.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import httpx
import numpy as np
import numpy.typing as npt

from roombots import model
from roombots.model.constants import FloatArray, IntArray


class SupervisorError(RuntimeError):
    """A request to the supervisor failed; the message is meant for people."""

    def __init__(self, message: str, status_code: int | None = None) -> None:
        super().__init__(message)
        self.status_code = status_code


@dataclass(frozen=True)
class GridInfo:
    """The occupancy grid of the database: boxes ``lo .. lo + shape - 1``."""

    lo: tuple[int, int, int]
    shape: tuple[int, int, int]

    @property
    def hi(self) -> tuple[int, int, int]:
        """Last box index on each axis (inclusive)."""
        return (
            self.lo[0] + self.shape[0] - 1,
            self.lo[1] + self.shape[1] - 1,
            self.lo[2] + self.shape[2] - 1,
        )

    def contains(self, boxes: npt.ArrayLike) -> npt.NDArray[np.bool_]:
        """Whether each box lies in the grid, shape (N, 3) -> (N,)."""
        b = np.asarray(boxes, dtype=np.int64).reshape(-1, 3)
        lo = np.asarray(self.lo)
        hi = np.asarray(self.hi)
        return np.all((b >= lo) & (b <= hi), axis=1)


@dataclass(frozen=True)
class Milestone:
    """One milestone of a connection type, joints in move units, shape (6,)."""

    id: int
    q_move: tuple[float, ...]
    name: str
    kind: str


@dataclass(frozen=True)
class CloudReply:
    """``GET /v1/cloud``: the boxes, shape (M, 3), and what the supervisor said of them."""

    boxes: IntArray
    size: int
    duration_s: float
    self_collision: dict[str, Any] | None
    source: str


@dataclass(frozen=True)
class PathStep:
    """One step of a path: joints in move units, shape (6,), and its cloud, shape (M, 3)."""

    q_from: FloatArray
    q_to: FloatArray
    cloud: IntArray
    duration_s: float


@dataclass(frozen=True)
class PathReply:
    """``POST /v1/path``.

    Attributes:
        status: ``found``, ``no_path``, ``invalid_start``, ...
        path: milestones of the path in move units, shape (K, 6).
        steps: the K-1 moves between them with their clouds.
    """

    status: str
    path: FloatArray
    milestone_ids: tuple[int | None, ...]
    """Database ids of the path's milestones; ``None`` for a node of the fine lattice (a path
    of the online fallback passes between milestones)."""
    steps: tuple[PathStep, ...]
    cost: float | None
    edges_checked: int
    elapsed_ms: float


@dataclass(frozen=True)
class ProgramReply:
    """``POST /v1/programs``: the timed joint trajectory (rad) and each move's cloud.

    Attributes:
        times: sample times (s), shape (T,).
        q: joint vectors (rad), shape (T, 6).
        moves: the raw ``moves`` objects (line, instruction, from, to (rad), t_start,
            root2world, cloud in the move's root frame, free, colliding_boxes, ...).
        locks: the raw lock events.
        plates: the raw plate objects (index, plate2world, held_by) at the end.
        roots: the root at each sample, 0 (C0X) or 1 (C3X), shape (T,).
        plate_events: the raw plate events (time_s, plate, action, plate2world, connector).
        issues: the raw issues (line, kind, message).
    """

    duration_s: float
    times: FloatArray
    q: FloatArray
    moves: tuple[dict[str, Any], ...]
    locks: tuple[dict[str, Any], ...]
    plates: tuple[dict[str, Any], ...]
    roots: IntArray | None = None
    plate_events: tuple[dict[str, Any], ...] = ()
    issues: tuple[dict[str, Any], ...] = ()


def _q_list(q: npt.ArrayLike, name: str) -> list[float]:
    arr = np.asarray(q, dtype=np.float64).reshape(-1)
    if arr.shape != (6,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: expected 6 finite joint values, got {arr.tolist()}")
    return [float(x) for x in arr]


def _boxes_array(value: Any, name: str) -> IntArray:
    arr = np.asarray(value if value is not None else [], dtype=np.int64)
    if arr.size == 0:
        return np.zeros((0, 3), dtype=np.int64)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise SupervisorError(f"{name}: expected a list of [i, j, k] boxes, got shape {arr.shape}")
    return arr


class SupervisorClient:
    """Synchronous client of one supervisor, e.g. ``SupervisorClient("http://127.0.0.1:8000")``."""

    def __init__(
        self, base_url: str, timeout_s: float = 60.0, token: str | None = None
    ) -> None:
        if not base_url.startswith(("http://", "https://")):
            raise ValueError(f"server_url: expected http://host:port, got {base_url!r}")
        self.base_url = base_url.rstrip("/")
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        self._http = httpx.Client(base_url=self.base_url, timeout=timeout_s, headers=headers)

    def close(self) -> None:
        """Close the connection pool."""
        self._http.close()

    # --- transport ---------------------------------------------------------------
    def _request(
        self, method: str, path: str, *, params: dict[str, Any] | None = None,
        body: dict[str, Any] | None = None,
    ) -> dict[str, Any]:
        what = f"{method} {path}"
        try:
            response = self._http.request(method, path, params=params, json=body)
        except httpx.TimeoutException:
            raise SupervisorError(f"{what}: the supervisor at {self.base_url} timed out") from None
        except httpx.HTTPError as exc:
            raise SupervisorError(
                f"{what}: cannot reach the supervisor at {self.base_url} ({exc})"
            ) from None
        if response.status_code >= 400:
            raise SupervisorError(
                f"{what} -> {response.status_code}: {_detail(response)}", response.status_code
            )
        try:
            data = response.json()
        except ValueError:
            raise SupervisorError(
                f"{what}: expected a JSON reply, got {response.text[:200]!r}"
            ) from None
        if not isinstance(data, dict):
            raise SupervisorError(f"{what}: expected a JSON object, got {type(data).__name__}")
        return data

    # --- routes --------------------------------------------------------------------
    def healthz(self) -> bool:
        """Whether ``/healthz`` answers ``ok``."""
        return self._request("GET", "/healthz").get("status") == "ok"

    def info(self) -> dict[str, Any]:
        """``GET /v1/info``."""
        return self._request("GET", "/v1/info")

    def grid(self) -> GridInfo:
        """The occupancy grid of ``/v1/info``."""
        g = self.info().get("grid", {})
        try:
            lo = tuple(int(x) for x in g["lo"])
            shape = tuple(int(x) for x in g["shape"])
        except (KeyError, TypeError, ValueError):
            raise SupervisorError(
                f"GET /v1/info: expected grid.lo and grid.shape, got {g!r}"
            ) from None
        if len(lo) != 3 or len(shape) != 3:
            raise SupervisorError(f"GET /v1/info: expected 3 grid axes, got {g!r}")
        return GridInfo(lo, shape)  # type: ignore[arg-type]

    def milestones(self, connection: str) -> list[Milestone]:
        """``GET /v1/milestones`` in move units."""
        data = self._request(
            "GET", "/v1/milestones", params={"connection": connection, "units": "move"}
        )
        return [
            Milestone(int(m["id"]), tuple(float(x) for x in m["q_move"]), str(m.get("name", "")),
                      str(m.get("kind", "")))
            for m in data.get("milestones", [])
        ]

    def cloud(self, connection: str, q_from: npt.ArrayLike, q_to: npt.ArrayLike) -> CloudReply:
        """``GET /v1/cloud`` of the move ``q_from -> q_to`` (move units)."""
        qf, qt = _q_list(q_from, "from"), _q_list(q_to, "to")
        data = self._request("GET", "/v1/cloud", params={
            "connection": connection, "units": "move",
            "from": ",".join(repr(x) for x in qf), "to": ",".join(repr(x) for x in qt),
        })
        sc = data.get("self_collision")
        return CloudReply(
            boxes=_boxes_array(data.get("boxes"), "GET /v1/cloud: boxes"),
            size=int(data.get("size", 0)),
            duration_s=float(data.get("duration_s", 0.0)),
            self_collision=sc if isinstance(sc, dict) else None,
            source=str(data.get("source", "")),
        )

    def check(
        self, connection: str, q_from: npt.ArrayLike, q_to: npt.ArrayLike,
        obstacles: npt.ArrayLike,
    ) -> dict[str, Any]:
        """``POST /v1/check`` of one move against the obstacle boxes, shape (N, 3)."""
        return self._request("POST", "/v1/check", body={
            "connection": connection, "units": "move", "from": _q_list(q_from, "from"),
            "to": _q_list(q_to, "to"), "occupancy": _occupancy(obstacles),
        })

    def path(
        self, connection: str, start: npt.ArrayLike, goal: npt.ArrayLike,
        obstacles: npt.ArrayLike, cost: str = "time", algorithm: str = "astar",
    ) -> PathReply:
        """``POST /v1/path`` from ``start`` to ``goal`` (move units) among the obstacles."""
        data = self._request("POST", "/v1/path", body={
            "connection": connection, "units": "move", "start": _q_list(start, "start"),
            "goal": _q_list(goal, "goal"), "occupancy": _occupancy(obstacles),
            "cost": cost, "algorithm": algorithm,
        })
        path = np.asarray(data.get("path") or [], dtype=np.float64).reshape(-1, 6)
        steps = tuple(
            PathStep(
                q_from=np.asarray(s["from"], dtype=np.float64),
                q_to=np.asarray(s["to"], dtype=np.float64),
                cloud=_boxes_array(s.get("cloud"), "POST /v1/path: steps[].cloud"),
                duration_s=float(s.get("duration_s", 0.0)),
            )
            for s in data.get("steps") or []
        )
        cost_value = data.get("cost")
        return PathReply(
            status=str(data.get("status", "")),
            path=path,
            milestone_ids=tuple(None if i is None else int(i)
                                for i in data.get("milestone_ids") or []),
            steps=steps,
            cost=None if cost_value is None else float(cost_value),
            edges_checked=int(data.get("edges_checked", 0)),
            elapsed_ms=float(data.get("elapsed_ms", 0.0)),
        )

    def program(
        self, connection: str, text: str, obstacles: npt.ArrayLike | None = None,
        q_start_move: npt.ArrayLike | None = None,
    ) -> ProgramReply:
        """``POST /v1/programs``: run an instruction program (joints of the reply in rad)."""
        body: dict[str, Any] = {"connection": connection, "text": text, "units": "rad"}
        if obstacles is not None:
            body["occupancy"] = _occupancy(obstacles)
        if q_start_move is not None:
            q0 = np.asarray(_q_list(q_start_move, "q_start"), dtype=np.float64)
            body["q_start"] = [float(x) for x in model.rad_from_move(q0)]
        data = self._request("POST", "/v1/programs", body=body)
        traj = data.get("trajectory") or {}
        times = np.asarray(traj.get("times") or [], dtype=np.float64).reshape(-1)
        q = np.asarray(traj.get("q") or [], dtype=np.float64).reshape(-1, 6)
        if len(times) != len(q):
            raise SupervisorError(
                f"POST /v1/programs: expected as many times as joint vectors, got "
                f"{len(times)} and {len(q)}"
            )
        return ProgramReply(
            duration_s=float(data.get("duration_s", times[-1] if len(times) else 0.0)),
            times=times, q=q,
            moves=tuple(data.get("moves") or []),
            locks=tuple(data.get("locks") or []),
            plates=tuple(data.get("plates") or []),
            roots=_roots(traj.get("roots"), len(times)),
            plate_events=tuple(data.get("plate_events") or []),
            issues=tuple(data.get("issues") or []),
        )

    def lift(self, body: dict[str, Any]) -> LiftReply:
        """``POST /v1/lifts`` (docs/api.md, "Lifts"): a cooperative lift of a large plate by
        two metamodules; ``body`` is the request, its ``units`` forced to rad."""
        data = self._request("POST", "/v1/lifts", body={**body, "units": "rad"})
        return lift_reply(data)

    def walk(
        self, connection: str, room: dict[str, Any], start_fixed: str,
        start_site: npt.ArrayLike, start_q_move: npt.ArrayLike, goal_site: npt.ArrayLike,
        goal_fixed: str | None = None, goal_q_move: npt.ArrayLike | None = None,
        max_ms: float | None = None,
    ) -> WalkReply:
        """``POST /v1/walk`` (docs/room.md, "The walk planner"): a walk in ``room`` (its JSON,
        ``{shape, solid, sites}``) from ``start_fixed`` (``C0X``/``C3X``) locked on
        ``start_site`` [7] at ``start_q_move`` (a milestone, move units) to ``goal_site``
        (6 numbers: any roll, or 7); joints of the reply in move units."""
        goal: dict[str, Any] = {"site": _ints(goal_site, "goal.site")}
        if goal_fixed is not None:
            goal["fixed"] = goal_fixed
        if goal_q_move is not None:
            goal["q"] = _q_list(goal_q_move, "goal.q")
        body: dict[str, Any] = {
            "connection": connection, "units": "move",
            "room": {k: v for k, v in room.items() if k in ("shape", "solid", "sites")},
            "start": {"fixed": start_fixed, "site": _ints(start_site, "start.site"),
                      "q": _q_list(start_q_move, "start.q")},
            "goal": goal,
        }
        if max_ms is not None:
            body["max_ms"] = float(max_ms)
        return walk_reply(self._request("POST", "/v1/walk", body=body))


@dataclass(frozen=True)
class WalkStepReply:
    """One step of a walk (``POST /v1/walk``, units move).

    Attributes:
        kind: ``move``, ``lock`` or ``unlock``.
        fixed: move: the end held still (``C0X``/``C3X``).
        site: move: the foothold's site; lock: the site locked on (7 numbers).
        path: move: joint vectors (move units, forward servo order), shape (K, 6), the
            current joints first; else shape (0, 6).
        cloud: move: the room boxes it sweeps, shape (M, 3).
        connector: lock / unlock: the connector (``C0X``/``C3X``).
    """

    kind: str
    fixed: str | None
    site: tuple[int, ...] | None
    path: FloatArray
    cloud: IntArray
    duration_s: float
    approach: str | None
    connector: str | None


@dataclass(frozen=True)
class WalkReply:
    """``POST /v1/walk``: the status, the steps and what the planner reports."""

    status: str
    reason: str
    steps: tuple[WalkStepReply, ...]
    program: str
    duration_s: float
    cost_s: float | None
    locks: int
    unlocks: int
    footholds_expanded: int
    clouds_checked: int
    elapsed_ms: float
    optimal: bool
    verified: bool
    final_q: FloatArray | None


def walk_reply(data: dict[str, Any]) -> WalkReply:
    """Parse the JSON of ``POST /v1/walk`` (units move) into a :class:`WalkReply`."""
    what = "POST /v1/walk"
    steps = []
    for n, s in enumerate(data.get("steps") or []):
        kind = str(s.get("kind", ""))
        if kind not in ("move", "lock", "unlock"):
            raise SupervisorError(f"{what}: steps[{n}].kind: expected move, lock or unlock, "
                                  f"got {kind!r}")
        path = np.asarray(s.get("path") or [], dtype=np.float64).reshape(-1, 6)
        if kind == "move" and len(path) < 1:
            raise SupervisorError(f"{what}: steps[{n}].path: expected joint vectors, got none")
        site = s.get("site")
        steps.append(WalkStepReply(
            kind=kind, fixed=s.get("fixed"),
            site=None if site is None else tuple(int(v) for v in site),
            path=path, cloud=_boxes_array(s.get("cloud"), f"{what}: steps[{n}].cloud"),
            duration_s=float(s.get("duration_s") or 0.0), approach=s.get("approach"),
            connector=s.get("connector"),
        ))
    final = data.get("final_q")
    cost = data.get("cost_s")
    return WalkReply(
        status=str(data.get("status", "")), reason=str(data.get("reason", "")),
        steps=tuple(steps), program=str(data.get("program", "")),
        duration_s=float(data.get("duration_s", 0.0)),
        cost_s=None if cost is None else float(cost),
        locks=int(data.get("locks", 0)), unlocks=int(data.get("unlocks", 0)),
        footholds_expanded=int(data.get("footholds_expanded", 0)),
        clouds_checked=int(data.get("clouds_checked", 0)),
        elapsed_ms=float(data.get("elapsed_ms", 0.0)),
        optimal=bool(data.get("optimal", False)), verified=bool(data.get("verified", False)),
        final_q=None if final is None else np.asarray(final, dtype=np.float64).reshape(6),
    )


def _ints(value: npt.ArrayLike, name: str) -> list[int]:
    arr = np.asarray(value).reshape(-1)
    if arr.size not in (6, 7) or not np.all(np.asarray(arr, dtype=np.float64) % 1 == 0):
        raise ValueError(f"{name}: expected 6 or 7 integers, got {arr.tolist()}")
    return [int(v) for v in arr]


@dataclass(frozen=True)
class LiftCloud:
    """One chunk of a lift's clouds (room boxes): both robots' bodies and the plate."""

    t_start: float
    t_end: float
    robots: tuple[IntArray, IntArray]
    plate: IntArray


@dataclass(frozen=True)
class LiftReply:
    """``POST /v1/lifts`` (joints in rad, room frame).

    Attributes:
        status: ``ok``, ``out_of_reach``, ``no_consistent_ik``, ``collision``,
            ``violation_over_tolerance``; ``reason`` says why.
        times: servo step times (s), shape (T,).
        q: both robots' joints at every step, shape (T, 2, 6).
        plate_poses: the plate's pose at every step, shape (T, 4, 4).
        grip: the interval (s) during which both connectors hold the plate, or ``None``.
        max_position_error / max_angle_error: the constraint error over the motion (m, rad).
    """

    status: str
    reason: str
    times: FloatArray
    q: FloatArray
    plate_poses: FloatArray
    grip: tuple[float, float] | None
    max_position_error: float | None
    max_angle_error: float | None
    clouds: tuple[LiftCloud, ...]
    phases: tuple[dict[str, Any], ...]
    program: str


def lift_reply(data: dict[str, Any]) -> LiftReply:
    """Parse the JSON of ``POST /v1/lifts`` (units rad) into a :class:`LiftReply`."""
    what = "POST /v1/lifts"
    traj = data.get("trajectory") or {}
    times = np.asarray(traj.get("times") or [], dtype=np.float64).reshape(-1)
    q = np.asarray(traj.get("q") or [], dtype=np.float64).reshape(-1, 2, 6)
    poses = np.asarray(data.get("plate_poses") or [], dtype=np.float64).reshape(-1, 4, 4)
    if not len(times) == len(q) == len(poses):
        raise SupervisorError(f"{what}: expected as many times, joint pairs and plate poses, "
                              f"got {len(times)}, {len(q)} and {len(poses)}")
    clouds = []
    for c in data.get("clouds") or []:
        rb = c.get("robots") or [[], []]
        if len(rb) != 2:
            raise SupervisorError(f"{what}: expected 2 robot clouds per chunk, got {len(rb)}")
        clouds.append(LiftCloud(float(c["t_start"]), float(c["t_end"]),
                                (_boxes_array(rb[0], f"{what}: clouds[].robots[0]"),
                                 _boxes_array(rb[1], f"{what}: clouds[].robots[1]")),
                                _boxes_array(c.get("plate"), f"{what}: clouds[].plate")))
    grip = data.get("grip")
    err = data.get("max_constraint_error") or {}
    return LiftReply(
        status=str(data.get("status", "")), reason=str(data.get("reason", "")),
        times=times, q=q, plate_poses=poses,
        grip=None if grip is None else (float(grip[0]), float(grip[1])),
        max_position_error=None if err.get("position_m") is None else float(err["position_m"]),
        max_angle_error=None if err.get("angle_rad") is None else float(err["angle_rad"]),
        clouds=tuple(clouds), phases=tuple(data.get("phases") or []),
        program=str(data.get("program", "")),
    )


def _roots(value: Any, n: int) -> IntArray | None:
    if value is None:
        return None
    roots = np.asarray(value, dtype=np.int64).reshape(-1)
    if len(roots) != n:
        raise SupervisorError(
            f"POST /v1/programs: expected one root per sample ({n}), got {len(roots)}"
        )
    return roots


def _occupancy(obstacles: npt.ArrayLike) -> dict[str, Any]:
    b = np.asarray(obstacles, dtype=np.int64).reshape(-1, 3)
    return {"boxes": b.tolist()}


def _detail(response: httpx.Response) -> str:
    try:
        body = response.json()
    except ValueError:
        return response.text[:300] or response.reason_phrase
    detail = body.get("detail", body) if isinstance(body, dict) else body
    if isinstance(detail, list):  # FastAPI validation errors
        parts = []
        for d in detail:
            if isinstance(d, dict):
                loc = ".".join(str(x) for x in d.get("loc", []) if x != "body")
                parts.append(f"{loc}: {d.get('msg', d)}")
            else:
                parts.append(str(d))
        return "; ".join(parts)
    return str(detail)


# --- rooms and robots (issue 15, docs/api.md "Rooms and robots") --------------------------


@dataclass(frozen=True)
class RoomRobot:
    """One robot of ``GET /v1/rooms/{room}``: its foothold, joints (move units), shape (6,),
    state (``idle``, ``moving``, ``waiting``, ``stale``, ``failed``, ...) and boxes (N, 3)."""

    id: int
    name: str
    connection: str
    fixed: str
    site: tuple[int, ...]
    q_move: tuple[float, ...]
    state: str
    boxes: IntArray
    plan: int | None


@dataclass(frozen=True)
class RoomReservation:
    """An active reservation: the robot's plan steps ``[first, last)`` and their boxes (N, 3)."""

    id: int
    robot: int
    boxes: IntArray
    steps: tuple[int, int]
    expires_at: float
    state: str


@dataclass(frozen=True)
class RoomPlate:
    """A plate of the room: the boxes (N, 3) it lies in, its state and carrier."""

    id: int
    name: str
    boxes: IntArray
    state: str
    carrier: int | None


@dataclass(frozen=True)
class RoomState:
    """``GET /v1/rooms/{room}``: robots, plates, active reservations, waits (robot -> the
    robots it waits for), the last event's seq, and the room JSON when asked for."""

    room: str
    version: int
    shape: tuple[int, int, int]
    time: float
    robots: tuple[RoomRobot, ...]
    plates: tuple[RoomPlate, ...]
    reservations: tuple[RoomReservation, ...]
    waits: dict[int, tuple[int, ...]]
    last_event: int
    room_json: dict[str, Any] | None

    def robot(self, robot_id: int) -> RoomRobot | None:
        """The robot ``robot_id``, or ``None``."""
        return next((r for r in self.robots if r.id == robot_id), None)


@dataclass(frozen=True)
class RoomWalkReply:
    """``POST .../robots/{id}/walk``: ``status`` (``found``, ``wait``, ``yield``,
    ``planning``, ``no_path``, ...), the plan's steps (the raw step objects of ``POST
    /v1/walk``, move units), the reservation (or ``None``), the robots waited for, the plan
    id, the reason, and with ``planning`` when to ask again (``retry_after_ms``)."""

    status: str
    steps: tuple[dict[str, Any], ...]
    reservation: RoomReservation | None
    waiting_for: tuple[int, ...]
    replans: int
    plan: int | None
    reason: str
    deadlock: tuple[int, ...] | None
    retry_after_ms: float | None = None


@dataclass(frozen=True)
class RoomEvent:
    """One event of the room's log (``GET /v1/rooms/{room}/events``)."""

    seq: int
    time: float
    kind: str
    robot: int | None
    data: dict[str, Any]


def _room_reservation(v: dict[str, Any], what: str) -> RoomReservation:
    steps = v.get("steps") or [0, 0]
    return RoomReservation(int(v["id"]), int(v["robot"]), _boxes_array(v.get("boxes"), what),
                           (int(steps[0]), int(steps[1])), float(v.get("expires_at", 0.0)),
                           str(v.get("state", "active")))


def room_state(data: dict[str, Any]) -> RoomState:
    """Parse the JSON of ``GET /v1/rooms/{room}`` into a :class:`RoomState`."""
    what = "GET /v1/rooms"
    try:
        robots = tuple(RoomRobot(
            int(r["id"]), str(r["name"]), str(r["connection"]), str(r["fixed"]),
            tuple(int(x) for x in r["site"]), tuple(float(x) for x in r["q"]),
            str(r["state"]), _boxes_array(r.get("boxes"), f"{what}: robots[].boxes"),
            None if r.get("plan") is None else int(r["plan"]))
            for r in data.get("robots") or [])
        plates = tuple(RoomPlate(int(p["id"]), str(p["name"]),
                                 _boxes_array(p.get("boxes"), f"{what}: plates[].boxes"),
                                 str(p.get("state", "")),
                                 None if p.get("carrier") is None else int(p["carrier"]))
                       for p in data.get("plates") or [])
        res = tuple(_room_reservation(v, f"{what}: reservations[].boxes")
                    for v in data.get("reservations") or [])
        shape = tuple(int(x) for x in data["shape"])
        waits = {int(k): tuple(int(x) for x in v) for k, v in (data.get("waits") or {}).items()}
        room_json = data.get("room_json")
        return RoomState(str(data["room"]), int(data["version"]), shape,  # type: ignore[arg-type]
                         float(data.get("time", 0.0)), robots, plates, res, waits,
                         int(data.get("last_event", 0)),
                         room_json if isinstance(room_json, dict) else None)
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise SupervisorError(f"{what}: not the documented room state ({exc!r})") from None


def parse_sse(lines: Any) -> Any:
    """Server-Sent Events from an iterator of text lines -> :class:`RoomEvent` objects (the
    ``data:`` JSON of each event; comments and keep-alives skipped)."""
    import json

    data: list[str] = []
    for line in lines:
        if line == "":
            if data:
                ev = json.loads("\n".join(data))
                data = []
                yield RoomEvent(int(ev["seq"]), float(ev["time"]), str(ev["kind"]),
                                None if ev.get("robot") is None else int(ev["robot"]),
                                dict(ev.get("data") or {}))
            continue
        if line.startswith(":"):
            continue
        field_name, _, value = line.partition(":")
        if field_name == "data":
            data.append(value[1:] if value.startswith(" ") else value)


class RoomClient:
    """The rooms API (``/v1/rooms``) over a :class:`SupervisorClient`'s connection pool.

    Admin and reading calls use the client's token (``ROOMBOTS_TOKEN`` when the supervisor
    has one); a robot's calls (walk, progress) take that robot's own token, the one
    :meth:`add_robot` returns."""

    def __init__(self, client: SupervisorClient) -> None:
        self.client = client

    def _call(self, method: str, path: str, body: dict[str, Any] | None = None,
              params: dict[str, Any] | None = None, token: str | None = None
              ) -> dict[str, Any]:
        what = f"{method} {path}"
        headers = {"Authorization": f"Bearer {token}"} if token else None
        c = self.client
        try:
            response = c._http.request(method, path, params=params, json=body, headers=headers)
        except httpx.TimeoutException:
            raise SupervisorError(f"{what}: the supervisor at {c.base_url} timed out") from None
        except httpx.HTTPError as exc:
            raise SupervisorError(f"{what}: cannot reach the supervisor at {c.base_url} "
                                  f"({exc})") from None
        if response.status_code >= 400:
            raise SupervisorError(f"{what} -> {response.status_code}: {_detail(response)}",
                                  response.status_code)
        try:
            data = response.json()
        except ValueError:
            raise SupervisorError(f"{what}: expected a JSON reply, got "
                                  f"{response.text[:200]!r}") from None
        if not isinstance(data, dict):
            raise SupervisorError(f"{what}: expected a JSON object, got {type(data).__name__}")
        return data

    def put_room(self, room: str, body: dict[str, Any]) -> dict[str, Any]:
        """``PUT /v1/rooms/{room}`` with ``{shape, solid, sites}`` or ``{preset}`` (admin)."""
        return self._call("PUT", f"/v1/rooms/{room}", body)

    def state(self, room: str, include_room: bool = False) -> RoomState:
        """``GET /v1/rooms/{room}`` (with the room JSON when ``include_room``)."""
        params = {"include_room": "true"} if include_room else None
        return room_state(self._call("GET", f"/v1/rooms/{room}", params=params))

    def add_robot(self, room: str, name: str, site: npt.ArrayLike, fixed: str = "C0X",
                  q_move: npt.ArrayLike | None = None, connection: str = "SRS"
                  ) -> tuple[int, str]:
        """``POST /v1/rooms/{room}/robots`` (admin) -> (robot id, the robot's token)."""
        q = [0.0] * 6 if q_move is None else _q_list(q_move, "q")
        data = self._call("POST", f"/v1/rooms/{room}/robots", {
            "name": name, "connection": connection, "fixed": fixed,
            "site": [int(x) for x in np.asarray(site).reshape(-1)], "q": q, "units": "move"})
        return int(data["id"]), str(data["token"])

    def walk(self, room: str, robot: int, token: str | None, goal_site: npt.ArrayLike,
             horizon: int | None = None) -> RoomWalkReply:
        """``POST .../robots/{robot}/walk`` to ``goal_site`` (7 ints) with the robot's token."""
        body: dict[str, Any] = {"goal": {"site": [int(x) for x in
                                                  np.asarray(goal_site).reshape(-1)]},
                                "units": "move"}
        if horizon is not None:
            body["horizon"] = int(horizon)
        what = f"POST /v1/rooms/{room}/robots/{robot}/walk"
        data = self._call("POST", f"/v1/rooms/{room}/robots/{robot}/walk", body, token=token)
        res = data.get("reservation")
        dl = data.get("deadlock")
        return RoomWalkReply(
            str(data.get("status", "")), tuple(data.get("steps") or []),
            None if res is None else _room_reservation(res, f"{what}: reservation.boxes"),
            tuple(int(x) for x in data.get("waiting_for") or []), int(data.get("replans", 0)),
            None if data.get("plan") is None else int(data["plan"]),
            str(data.get("reason", "")), None if dl is None else tuple(int(x) for x in dl),
            None if data.get("retry_after_ms") is None else float(data["retry_after_ms"]))

    def progress(self, room: str, robot: int, token: str | None, step: int,
                 status: str = "done") -> dict[str, Any]:
        """``POST .../robots/{robot}/progress`` ``{step, status}`` with the robot's token."""
        return self._call("POST", f"/v1/rooms/{room}/robots/{robot}/progress",
                          {"step": int(step), "status": status}, token=token)

    def clear(self, room: str, robot: int) -> dict[str, Any]:
        """``POST .../robots/{robot}/clear`` (admin)."""
        return self._call("POST", f"/v1/rooms/{room}/robots/{robot}/clear")

    def events(self, room: str, after: int = 0) -> tuple[list[RoomEvent], int]:
        """``GET .../events?format=json``: the events after ``after`` and the last seq."""
        data = self._call("GET", f"/v1/rooms/{room}/events",
                          params={"after": int(after), "format": "json"})
        evs = [RoomEvent(int(e["seq"]), float(e["time"]), str(e["kind"]),
                         None if e.get("robot") is None else int(e["robot"]),
                         dict(e.get("data") or {})) for e in data.get("events") or []]
        return evs, int(data.get("last", after))
