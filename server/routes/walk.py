"""``POST /v1/walk``: plan a walk across a room (issue 14).

The request names a room (``{shape, solid, sites}``: box lists or hex bitsets over the room
grid, read by :meth:`roombots.room.room.Room.from_json`), a start foothold (``fixed`` end
locked on ``site`` [7] at joints ``q`` [6], a milestone) and a goal (a ``site`` [6] any roll
or [7] that roll; optionally which end, ``fixed``, and the final joints ``q``). The core
(:func:`roombots.room.walk.plan_walk`) plans moves, locks and unlocks; every step is
re-verified in the room before the answer is sent; the body is
:func:`roombots.room.walk.walk_view` (the object ``roombots walk --json`` prints).

A malformed room, a room over the size limit, a start foothold that is not on a site of the
room, a goal site that is not a site, or a bad joint vector is a 422 naming the field
(``room.shape: ...``, ``start.site: ...``, ``goal.site: ...``, ``start.q: ...``). A start or
goal joint vector that is not a milestone, or a start pose that meets the room, is an answer
with status ``invalid_start`` / ``invalid_goal`` and the reason.

The request and response models live here (not in ``server/schemas.py``): they are this
route's only.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Response
from pydantic import BaseModel, ConfigDict, Field, StrictInt

from roombots.model.constants import Connection
from roombots.room.footholds import Fixed, check_site_in
from roombots.room.room import Room
from roombots.room.walk import WalkGoal, WalkSettings, WalkStart, plan_walk, walk_view
from server.deps import SupervisorDep
from server.responses import json_response
from server.schemas import ERROR_RESPONSES, JointVector, Strict, Units
from server.state import Supervisor
from server.units import rad_from_units

router = APIRouter(prefix="/v1", tags=["walk"], responses=ERROR_RESPONSES)

MAX_WALK_MS = 30_000.0
"""The largest ``max_ms`` a request may ask for (ms)."""
DEFAULT_WALK_MS = 10_000.0

Int = Annotated[int, Field(ge=-(2**31), le=2**31)]
BoxIn = Annotated[list[Int], Field(min_length=3, max_length=3)]
BoxesOrBits = Annotated[list[BoxIn], Field(max_length=300_000)] | Annotated[
    str, Field(max_length=70_000)]


class RoomIn(Strict):
    """A room: ``shape`` [nx, ny, nz], its ``solid`` boxes and the solid boxes that carry
    ``sites``, each a list of [i, j, k] or a hex bitset over the room grid (bit
    ``(k*ny + j)*nx + i``, least significant bit first)."""

    shape: Annotated[list[StrictInt], Field(min_length=3, max_length=3)]
    solid: BoxesOrBits
    sites: BoxesOrBits | None = None
    name: Annotated[str, Field(max_length=200)] | None = None
    format: str | None = None
    version: int | None = None


class WalkStartIn(Strict):
    fixed: Literal["C0X", "C3X"] = Field("C0X", description="the end locked at the start")
    site: Annotated[list[Int], Field(min_length=7, max_length=7)] = Field(
        description="site i j k sx sy sz r the fixed end is locked on")
    q: JointVector = Field(description="start joints (a milestone), forward servo order")


class WalkGoalIn(Strict):
    site: Annotated[list[Int], Field(min_length=6, max_length=7)] = Field(
        description="goal site: 6 numbers (any roll) or 7 (that roll)")
    fixed: Literal["C0X", "C3X"] | None = Field(
        None, description="which end must end locked on it (default: either)")
    q: JointVector | None = Field(None, description="final joints (default: any)")


class WalkIn(Strict):
    """A walk query."""

    connection: Connection = Connection.SRS
    units: Units = "move"
    room: RoomIn
    start: WalkStartIn
    goal: WalkGoalIn
    max_ms: Annotated[float, Field(gt=0, le=MAX_WALK_MS, strict=True)] | None = Field(
        None, description=f"search time limit (ms), default {DEFAULT_WALK_MS:g}")
    max_expansions: Annotated[int, Field(ge=1, le=1_000_000, strict=True)] | None = Field(
        None, description="limit on (foothold, milestone) states expanded")
    max_cost_s: Annotated[float, Field(gt=0, allow_inf_nan=False, strict=True)] | None = Field(
        None, description="only walks cheaper than this (search cost, s): none is "
        "cost_limit (a costlier walk may exist), and the search stays near the start")

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [{
        "connection": "SRS", "units": "move",
        "room": {"shape": [4, 3, 5], "solid": [[i, j, 0] for i in range(4) for j in range(3)],
                 "sites": [[i, j, 0] for i in range(4) for j in range(3)]},
        "start": {"fixed": "C0X", "site": [0, 1, 1, 0, 0, -1, 0], "q": [0, 0, 1, 1, 0, 0]},
        "goal": {"site": [3, 1, 1, 0, 0, -1]}}]})


class WalkStepOut(BaseModel):
    kind: Literal["move", "lock", "unlock"]
    fixed: str | None = Field(None, description="move: the end held still")
    site: list[int] | None = Field(None, description="move: the foothold's site; lock: the "
                                   "site locked on (7 numbers)")
    path: list[list[float]] | None = Field(
        None, description="move: joint vectors (request units, forward servo order), the "
        "current joints first, one roadmap edge or approach segment apart")
    cloud: list[list[int]] | None = Field(None, description="move: room boxes it sweeps")
    duration_s: float | None = None
    approach: str | None = Field(None, description="move: none, vc or direct (the approach "
                                 "of report 2.3 before a lock), direct_fallback")
    connector: str | None = Field(None, description="lock/unlock: C0X or C3X")


class ProgramFrameOut(BaseModel):
    rotation: list[list[int]]
    shift: list[int]


class WalkOut(BaseModel):
    status: Literal["found", "no_path", "invalid_start", "invalid_goal", "limit_reached",
                    "cost_limit"]
    reason: str
    connection: str
    steps: list[WalkStepOut]
    program: str = Field(description="the walk in the instruction language (runs with "
                         "POST /v1/programs from the start joints, occupancy: the room in the "
                         "program frame)")
    duration_s: float
    cost_s: float | None = Field(description="the search cost (edge times + lock times)")
    locks: int
    unlocks: int
    footholds_expanded: int
    footholds_prepared: int
    clouds_checked: int
    elapsed_ms: float
    optimal: bool
    verified: bool
    final_q: list[float] | None
    program_frame: ProgramFrameOut | None = Field(
        description="the program frame (the start root frame) in the room: box b of the "
        "program is room box rotation·b + shift")
    units: str


def parse_room(body: RoomIn) -> Room:
    """The room of a request; errors name the field under ``room.``."""
    try:
        return Room.from_json(body.model_dump(exclude_none=True))
    except ValueError as exc:
        msg = str(exc)
        raise ValueError(msg if msg.startswith("room") else f"room.{msg}") from None


def walk_query(body: WalkIn) -> tuple[Room, WalkStart, WalkGoal]:
    """The core values of a request (``ValueError`` naming the field otherwise)."""
    room = parse_room(body.room)
    start_site = check_site_in(room, body.start.site, "start.site")
    goal_site = check_site_in(room, body.goal.site, "goal.site",
                              roll=len(body.goal.site) == 7)
    q0 = rad_from_units(body.start.q, body.units, "start.q")
    qg = None if body.goal.q is None else rad_from_units(body.goal.q, body.units, "goal.q")
    start = WalkStart(Fixed.parse(body.start.fixed, "start.fixed"), start_site, q0)  # type: ignore[arg-type]
    goal = WalkGoal(goal_site, None if body.goal.fixed is None else Fixed.parse(
        body.goal.fixed, "goal.fixed"), qg)
    return room, start, goal


def walk_json(sup: Supervisor, body: WalkIn) -> dict[str, Any]:
    """Plan the walk; the body of :class:`WalkOut` as plain JSON."""
    room, start, goal = walk_query(body)
    data = sup.connection(body.connection)
    settings = WalkSettings(
        max_ms=body.max_ms if body.max_ms is not None else DEFAULT_WALK_MS,
        max_expansions=body.max_expansions or WalkSettings().max_expansions,
        max_cost_s=body.max_cost_s if body.max_cost_s is not None else math.inf)
    res = plan_walk(room, start, goal, data.roadmap, settings, sup.cloud_settings)
    out = walk_view(res, body.units)
    out["connection"] = data.roadmap.connection.value
    return out


@router.post("/walk", response_model=WalkOut)
def walk(body: WalkIn, sup: SupervisorDep) -> Response:
    """Plan a walk of moves, locks and unlocks from a foothold to a goal site in a room."""
    return json_response(walk_json(sup, body))
