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
