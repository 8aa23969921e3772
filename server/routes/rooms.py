"""``/v1/rooms``: a persistent room shared by many metamodules (issue 15).

- ``PUT /v1/rooms/{room}`` (admin): the room (``{shape, solid, sites}`` of docs/room.md, or
  ``{preset}``); ``GET /v1/rooms/{room}``: its robots, plates, active reservations, waits.
- ``POST /v1/rooms/{room}/robots`` (admin) ``{name, connection, fixed, site, q, units?}`` ->
  ``{id, token}``: the robot's own bearer token.
- ``POST .../robots/{id}/walk`` (the robot's token) ``{goal, horizon?, units?}`` -> ``{status,
  steps, reservation, waiting_for, ...}`` (:mod:`roombots.room.fleet` plans,
  :mod:`db.world` grants in one write transaction).
- ``POST .../robots/{id}/progress`` (the robot's token) ``{step, status: done|failed, q?,
  fixed?, site?, plan?}``: idempotent (a resend of a reported step answers the first answer
  with ``repeated: true``; a different report of it is a 409).
- ``POST .../robots/{id}/heartbeat`` (the robot's token): renews its lease.
- ``POST .../robots/{id}/clear`` (admin), ``POST .../plates`` (admin).

Tokens: the robot routes need ``Authorization: Bearer <robot token>`` (401 without a known
token, 403 with another robot's); the admin routes need ``ROOMBOTS_TOKEN`` when it is set
(401 otherwise); reading (``GET``, events) needs, when ``ROOMBOTS_TOKEN`` is set, it or a
robot token of the room. The guard middleware leaves ``/v1/rooms`` to these checks.
"""

from __future__ import annotations

import gc
import hmac
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace
from typing import Annotated, Any, Literal

import numpy as np
from fastapi import APIRouter, Depends, Header, HTTPException, Request
from fastapi import Path as PathParam
from pydantic import BaseModel, ConfigDict, Field

from db.world import Conflict, NotFound, World, default_world_path
from roombots import model
from roombots.room.fleet import (
    FleetSettings,
    RoomCache,
    keys_to_boxes,
    parse_goal,
    robot_boxes,
    snapshot_planner,
)
from roombots.room.fleet_plans import FleetPlans
from roombots.room.reservations import box_keys
from roombots.room.room import Room
from roombots.room.walk import prepare_room
from server.deps import SettingsDep, SupervisorDep
from server.schemas import ERROR_RESPONSES, ErrorOut
from server.settings import ServerSettings

ROOM_ERRORS: dict[int | str, dict[str, Any]] = {
    **ERROR_RESPONSES,
    403: {"model": ErrorOut, "description": "another robot's token"},
    404: {"model": ErrorOut, "description": "no such room, robot or plate"},
    409: {"model": ErrorOut, "description": "not allowed in the current state"},
}

router = APIRouter(prefix="/v1/rooms", tags=["rooms"], responses=ROOM_ERRORS)

_open_lock = threading.Lock()


def world_of(app: Any) -> World:
    """The app's world database (opened once per process from the settings)."""
    w: World | None = getattr(app.state, "world", None)
    if w is not None:
        return w
    with _open_lock:
        w = getattr(app.state, "world", None)
        if w is None:
            s: ServerSettings = app.state.settings
            path = s.world_db if s.world_db is not None else default_world_path(s.db)
            w = World(path, lease_s=s.lease_s)
            w.start_grace()  # no lease expires in this process's first lease_s
            app.state.world = w
            app.state.room_cache = RoomCache()
            app.state.fleet_plans = FleetPlans()
    return w


async def get_world(request: Request) -> World:
    return world_of(request.app)


WorldDep = Annotated[World, Depends(get_world)]


@contextmanager
def _mapped() -> Iterator[None]:
    """World errors as HTTP: NotFound 404, Conflict 409."""
    try:
        yield
    except NotFound as exc:
        raise HTTPException(404, str(exc)) from None
    except Conflict as exc:
        raise HTTPException(409, str(exc)) from None


def _bearer(authorization: str | None) -> str | None:
    if not authorization:
        return None
    scheme, _, value = authorization.partition(" ")
    return value.strip() if scheme.lower() == "bearer" and value.strip() else None


def _is_admin(settings: ServerSettings, token: str | None) -> bool:
    return settings.token is None or (token is not None and hmac.compare_digest(
        token.encode(), settings.token.encode()))


def _need_admin(settings: ServerSettings, authorization: str | None) -> None:
    if not _is_admin(settings, _bearer(authorization)):
        raise HTTPException(401, "authorization: this admin operation needs 'Authorization: "
                            "Bearer <ROOMBOTS_TOKEN>'", headers={"WWW-Authenticate": "Bearer"})


def _need_robot(world: World, room: str, robot: int, authorization: str | None,
                settings: ServerSettings, admin_ok: bool) -> None:
    token = _bearer(authorization)
    if admin_ok and settings.token is not None and _is_admin(settings, token):
        return
    with _mapped():
        verdict = world.auth_robot(room, robot, token)
    if verdict == "ok":
        return
    if verdict == "forbidden":
        raise HTTPException(403, f"authorization: that token is another robot's, not robot "
                            f"{robot}'s")
    raise HTTPException(401, f"authorization: expected 'Authorization: Bearer <token of robot "
                        f"{robot}>' (the token POST /v1/rooms/{room}/robots answered)",
                        headers={"WWW-Authenticate": "Bearer"})


def _need_reader(world: World, room: str, authorization: str | None,
                 settings: ServerSettings) -> None:
    token = _bearer(authorization)
    if _is_admin(settings, token) or world.room_token_ok(room, token):
        return
    raise HTTPException(401, "authorization: reading a room needs ROOMBOTS_TOKEN or the token "
                        "of one of its robots", headers={"WWW-Authenticate": "Bearer"})


AuthHeader = Annotated[str | None, Header()]


# --- models --------------------------------------------------------------------------------



RobotId = Annotated[int, PathParam(ge=1, le=2**63 - 1, description="the robot's id (from POST "
                                   ".../robots)")]
"""A robot id in a path: a positive 64-bit integer (SQLite's rowid range)."""

class RoomIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    shape: list[int] | None = None
    solid: list[list[int]] | str | None = None
    sites: list[list[int]] | str | None = None
    name: str | None = None
    format: str | None = None
    version: int | None = None
    preset: str | None = Field(None, description="a preset room of docs/room.md instead")


class RoomPutOut(BaseModel):
    room: str
    version: int
    shape: list[int]
    sites: int


class RobotOut(BaseModel):
    id: int
    name: str
    connection: str
    fixed: str
    site: list[int]
    q: list[float]
    state: str
    boxes: list[list[int]]
    plan: int | None = None


class ReservationOut(BaseModel):
    id: int
    robot: int
    boxes: list[list[int]]
    steps: list[int] = Field(description="[first, last): the plan steps it covers, from the "
                             "next one to report")
    expires_at: float
    plan: int | None = None
    state: str = "active"


class PlateOut(BaseModel):
    id: int
    name: str
    boxes: list[list[int]]
    state: str
    carrier: int | None = None


class RoomOut(BaseModel):
    room: str
    version: int
    shape: list[int]
    time: float
    robots: list[RobotOut]
    plates: list[PlateOut]
    reservations: list[ReservationOut]
    waits: dict[str, list[int]]
    last_event: int
    room_json: dict[str, Any] | None = None


class RobotIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str
    connection: str = "SRS"
    fixed: Literal["C0X", "C3X"] = "C0X"
    site: list[int]
    q: list[float] = Field(default_factory=lambda: [0.0] * 6)
    units: Literal["move", "rad"] = "move"


class RobotCreated(BaseModel):
    id: int
    token: str
    boxes: list[list[int]]


class GoalIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    site: list[int]
    fixed: Literal["C0X", "C3X"] | None = None
    q: list[float] | None = None


class WalkIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    goal: GoalIn
    horizon: int | None = Field(None, ge=1, le=10_000, description="reserve only the next k "
                                "steps (a rolling horizon); null: all of them")
    units: Literal["move", "rad"] = "move"


class WalkOut(BaseModel):
    status: str
    steps: list[dict[str, Any]]
    reservation: ReservationOut | None
    waiting_for: list[int]
    replans: int
    plan: int | None
    reason: str
    deadlock: list[int] | None = None
    planning_ms: float | None = None
    duration_s: float | None = None
    retry_after_ms: float | None = Field(None, description="with status 'planning': ask "
                                         "again (the same goal) after this long (ms)")
    units: str = "move"


class ProgressIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    step: int = Field(ge=0, le=2**31 - 1)
    status: Literal["done", "failed"]
    q: list[float] | None = Field(None, description="with failed: where the robot is (its "
                                  "joints); releases what it held")
    fixed: Literal["C0X", "C3X"] | None = None
    site: list[int] | None = None
    units: Literal["move", "rad"] = "move"
    plan: int | None = Field(None, ge=1, le=2**63 - 1, description="the plan the step belongs "
                             "to (the walk answer's plan); null: the robot's current plan")


class ProgressOut(BaseModel):
    robot: int
    state: str
    reservation: ReservationOut | None
    plan_done: bool = False
    repeated: bool = Field(False, description="true: this step was already reported the same "
                           "way; this is the first answer again and nothing changed")


class HeartbeatOut(BaseModel):
    robot: int
    state: str
    lease_s: float
    expires_at: float | None = Field(description="when its lease now runs out (null: it holds "
                                     "no active reservation)")


class PoseIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    fixed: Literal["C0X", "C3X"] | None = None
    site: list[int] | None = None
    q: list[float] | None = None
    units: Literal["move", "rad"] = "move"


class ClearedOut(BaseModel):
    robot: int
    state: str


class PlateIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str
    boxes: list[list[int]]


class PlateCreated(BaseModel):
    id: int


# --- helpers -------------------------------------------------------------------------------


def _room(request: Request, name: str, world: World,
          alive: int | None = None) -> tuple[Room, Any]:
    """The room (parsed, cached) and a snapshot; ``alive``: the robot calling (its own lease
    is renewed, not expired, by its call)."""
    with _mapped():
        snap = world.snapshot(name, alive)
    cache: RoomCache = request.app.state.room_cache
    return cache.get(snap.room, snap.version, snap.room_json), snap


_prepare_lock = threading.Lock()
_prepared: set[tuple[Room, int]] = set()


def _prepare_once(room: Room, roadmap: Any) -> None:
    """Build the room's foothold graph once per process before planning in it: the first
    walk requests after a (re)start come together, and each would build it itself (tens of
    seconds in a 32 x 32 x 16 room, times the requests sharing the GIL); here one builds it
    and the others wait for it."""
    key = (room, id(roadmap))
    if key in _prepared:
        return
    with _prepare_lock:
        if key not in _prepared:
            prepare_room(room, roadmap)
            # What it built (and the kernels it loaded) lives as long as the process: out of
            # the collector's full passes, as at start-up (server/app.py).
            gc.collect()
            gc.freeze()
            if len(_prepared) >= 64:
                _prepared.clear()
            _prepared.add(key)


def _q_move(q: list[float], units: str, name: str) -> list[float]:
    arr = np.asarray(q, dtype=np.float64)
    if arr.shape != (6,) or not np.isfinite(arr).all():
        raise ValueError(f"{name}: expected 6 finite numbers, got {q!r}")
    mv = arr if units == "move" else model.move_from_rad(arr)
    out: list[float] = (np.round(mv, 9) + 0.0).tolist()
    return out


def _res_out(res: dict[str, Any] | None, shape: tuple[int, int, int],
             robot: int) -> dict[str, Any] | None:
    if res is None:
        return None
    return {**res, "robot": res.get("robot", robot), "boxes": keys_to_boxes(res["boxes"], shape)}


def _steps_out(steps: tuple[dict[str, Any], ...], units: str) -> list[dict[str, Any]]:
    out = []
    for st in steps:
        v = {k: val for k, val in st.items() if k not in ("boxes", "after")}
        if units == "rad" and "path" in v:
            v["path"] = (np.round(model.rad_from_move(np.asarray(v["path"])), 12) + 0.0
                         ).tolist()
        out.append(v)
    return out


def _pose(room: Room, fixed: str, site: list[int], q_move: list[float], connection: str,
          name: str) -> dict[str, Any]:
    if not room.is_site(site):
        raise ValueError(f"{name}.site: {site} is not a site of the room")
    boxes = robot_boxes(fixed, site, q_move, connection)
    if not room.contains(boxes).all() or room.is_solid(boxes).any():
        raise ValueError(f"{name}: the robot at {fixed} on {site} with q {q_move} (move) has "
                         f"boxes {boxes.tolist()} outside the room or in solid boxes")
    return {"fixed": fixed, "site": [int(v) for v in site], "q": q_move,
            "boxes": sorted(box_keys(boxes, room.shape))}


# --- routes --------------------------------------------------------------------------------


@router.put("/{room}", response_model=RoomPutOut)
def put_room(room: str, body: RoomIn, world: WorldDep, settings: SettingsDep,
             request: Request, authorization: AuthHeader = None) -> dict[str, Any]:
    """Create or replace a room (admin)."""
    _need_admin(settings, authorization)
    data = body.model_dump(exclude_none=True)
    if "preset" in data:
        from roombots.room.builders import preset

        if len(data) > 1:
            raise ValueError(f"room: a preset takes no other field, got {sorted(data)}")
        r = preset(data["preset"])
    else:
        r = Room.from_json(data)
    with _mapped():
        version = world.put_room(room, r.to_json(bits=True))
    world_of(request.app)
    return {"room": room, "version": version, "shape": list(r.shape), "sites": r.n_sites}


@router.get("/{room}", response_model=RoomOut)
def get_room(room: str, world: WorldDep, settings: SettingsDep, request: Request,
             authorization: AuthHeader = None, include_room: bool = False) -> dict[str, Any]:
    """The room's state: robots, plates, active reservations, waits."""
    _need_reader(world, room, authorization, settings)
    with _mapped():
        view = world.state_view(room)
    snap = view["snapshot"]
    shape = snap.shape
    return {
        "room": room, "version": snap.version, "shape": list(shape), "time": snap.time,
        "robots": [{"id": r.id, "name": r.name, "connection": r.connection, "fixed": r.fixed,
                    "site": list(r.site), "q": list(r.q), "state": r.state,
                    "boxes": keys_to_boxes(r.boxes, shape), "plan": r.plan}
                   for r in snap.robots],
        "plates": [{"id": p.id, "name": p.name, "boxes": keys_to_boxes(p.boxes, shape),
                    "state": p.state, "carrier": p.carrier} for p in snap.plates],
        "reservations": [{"id": v.id, "robot": v.robot, "boxes": keys_to_boxes(v.boxes, shape),
                          "steps": [v.next_step, v.last_step], "expires_at": v.expires_at,
                          "plan": v.plan, "state": v.state} for v in snap.reservations],
        "waits": {str(k): v for k, v in view["waits"].items()},
        "last_event": view["last_event"],
        "room_json": snap.room_json if include_room else None,
    }


@router.post("/{room}/robots", response_model=RobotCreated)
def add_robot(room: str, body: RobotIn, world: WorldDep, settings: SettingsDep,
              sup: SupervisorDep, request: Request,
              authorization: AuthHeader = None) -> dict[str, Any]:
    """A robot standing on its start foothold (admin) -> its id and bearer token."""
    _need_admin(settings, authorization)
    conn = sup.connection(body.connection).roadmap.connection  # the database must have it
    r, _ = _room(request, room, world)
    q = _q_move(body.q, body.units, "q")
    pose = _pose(r, body.fixed, body.site, q, conn.value, "robot")
    with _mapped():
        rid, token = world.add_robot(room, body.name, conn.value, body.fixed, pose["site"],
                                     q, frozenset(pose["boxes"]))
    return {"id": rid, "token": token, "boxes": keys_to_boxes(pose["boxes"], r.shape)}


@router.post("/{room}/robots/{robot}/walk", response_model=WalkOut)
def walk(room: str, robot: RobotId, body: WalkIn, world: WorldDep, settings: SettingsDep,
         sup: SupervisorDep, request: Request,
         authorization: AuthHeader = None) -> dict[str, Any]:
    """Plan the robot to ``goal`` around the others and reserve the boxes of its next steps
    (``wait`` with ``waiting_for`` when only others' reservations are in the way)."""
    _need_robot(world, room, robot, authorization, settings, admin_ok=True)
    goal = parse_goal(body.goal.model_dump(exclude_none=True), body.units)
    r, snap = _room(request, room, world, alive=robot)
    with _mapped():
        _prepare_once(r, sup.connection(snap.robot(robot).connection).roadmap)
    # The fleet's walk settings (FAST_WALK phases) with this server's time budgets.
    fleet = FleetSettings(walk=replace(FleetSettings().walk, max_ms=settings.room_walk_ms),
                          request_ms=settings.fleet_request_ms or None)
    planner = snapshot_planner(goal, lambda c: sup.connection(c).roadmap,
                               request.app.state.room_cache, fleet, sup.cloud_settings,
                               request.app.state.fleet_plans)
    with _mapped():
        ans = world.request_walk(room, robot, body.goal.model_dump(exclude_none=True),
                                 planner, body.horizon)
    return {"status": ans.status, "steps": _steps_out(ans.steps, body.units),
            "reservation": _res_out(ans.reservation, r.shape, robot),
            "waiting_for": list(ans.waiting_for), "replans": ans.replans, "plan": ans.plan,
            "reason": ans.reason, "deadlock": None if ans.deadlock is None else list(
                ans.deadlock), "planning_ms": ans.extra.get("planning_ms"),
            "duration_s": ans.extra.get("duration_s"),
            "retry_after_ms": ans.extra.get("retry_after_ms") if ans.status == "planning"
            else None, "units": body.units}


@router.post("/{room}/robots/{robot}/progress", response_model=ProgressOut)
def progress(room: str, robot: RobotId, body: ProgressIn, world: WorldDep, settings: SettingsDep,
             request: Request, authorization: AuthHeader = None) -> dict[str, Any]:
    """Step ``step`` done (its boxes released, the robot moves on) or failed (everything
    kept reserved until the robot says where it is: ``q``, and ``fixed``/``site`` if they
    changed)."""
    _need_robot(world, room, robot, authorization, settings, admin_ok=False)
    r, snap = _room(request, room, world, alive=robot)
    pose = None
    if body.q is not None:
        if body.status != "failed":
            raise ValueError("q: only with status 'failed' (a done step's pose is the plan's)")
        with _mapped():
            me = snap.robot(robot)
        q = _q_move(body.q, body.units, "q")
        pose = _pose(r, body.fixed or me.fixed, body.site if body.site is not None
                     else list(me.site), q, me.connection, "progress")
    with _mapped():
        out = world.progress(room, robot, body.step, body.status, pose, body.plan)
    return {**out, "reservation": _res_out(out["reservation"], r.shape, robot)}


@router.post("/{room}/robots/{robot}/heartbeat", response_model=HeartbeatOut)
def heartbeat(room: str, robot: RobotId, world: WorldDep, settings: SettingsDep,
              authorization: AuthHeader = None) -> dict[str, Any]:
    """The robot is alive: its lease runs ``lease_s`` from now (send one every lease / 3
    while a step takes long or reports may be delayed); 409 once it is stale."""
    _need_robot(world, room, robot, authorization, settings, admin_ok=False)
    with _mapped():
        return world.heartbeat(room, robot)


@router.post("/{room}/robots/{robot}/clear", response_model=ClearedOut)
def clear(room: str, robot: RobotId, world: WorldDep, settings: SettingsDep, request: Request,
          body: PoseIn | None = None, authorization: AuthHeader = None) -> dict[str, Any]:
    """Admin: release the robot's reservations (a stale or failed robot), optionally
    standing it at a new pose."""
    _need_admin(settings, authorization)
    r, snap = _room(request, room, world)
    pose = None
    if body is not None and (body.q is not None or body.site is not None):
        with _mapped():
            me = snap.robot(robot)
        q = _q_move(body.q if body.q is not None else list(me.q), body.units, "q")
        pose = _pose(r, body.fixed or me.fixed, body.site if body.site is not None
                     else list(me.site), q, me.connection, "clear")
    with _mapped():
        world.clear(room, robot, pose)
    return {"robot": robot, "state": "idle"}


@router.post("/{room}/plates", response_model=PlateCreated)
def add_plate(room: str, body: PlateIn, world: WorldDep, settings: SettingsDep,
              request: Request, authorization: AuthHeader = None) -> dict[str, Any]:
    """Admin: a plate lying in ``boxes`` (solid for every plan)."""
    _need_admin(settings, authorization)
    r, _ = _room(request, room, world)
    keys = box_keys(body.boxes, r.shape)
    if r.is_solid(np.asarray(body.boxes, dtype=np.int64).reshape(-1, 3)).any():
        raise ValueError("boxes: a plate lies in free boxes of the room")
    with _mapped():
        pid = world.add_plate(room, body.name, frozenset(keys))
    return {"id": pid}
