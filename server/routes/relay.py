"""``/v1/rooms/{room}/tasks/relay``: the plate relay (issue 15, report objective 3).

- ``POST /v1/rooms/{room}/tasks/relay`` (admin) ``{plate, to: {at: [x, y, z]}, robots?,
  dry_run?, steps?}``: :func:`roombots.room.relay.plan_relay` chooses the chain and plans
  every leg; unless ``dry_run``, a task is stored and its first leg reserved
  (:mod:`db.relay`). ``status``: ``planned`` (dry run), ``started``, ``wait``, ``no_chain``
  (with ``why``), ``done`` (the plate already lies there).
- ``POST .../tasks/relay/{task}/advance`` (admin, or the token of a robot of the chain): the
  next leg once the one before is done (``granted`` | ``running`` | ``wait`` | ``done``).
- ``POST .../tasks/relay/{task}/cancel`` or ``DELETE .../tasks/relay/{task}`` (admin): end
  a running task ``cancelled`` (:func:`db.relay.cancel`).
- ``GET .../tasks/relay/{task}`` (a reader of the room): the task's state.

The robots report their steps with ``POST .../robots/{id}/progress`` like a walk's; a grab or
a release step changes the plate in the same transaction, and a leg's last step done grants
the next leg in that transaction too (or it waits, and is granted when the reservation in
its way is released by its robot's progress); a ``failed`` step fails the task.
"""

from __future__ import annotations

from typing import Any, Literal

from fastapi import APIRouter, HTTPException, Request
from fastapi import Path as PathParam
from pydantic import BaseModel, ConfigDict, Field

from db import relay as tasks
from roombots.room.fleet import keys_to_boxes
from roombots.room.relay import (
    RelaySettings,
    check_spot,
    plan_relay,
    relay_view,
    spot_from_boxes,
)
from roombots.room.reservations import boxes_of_keys
from roombots.room.walk import WalkSettings
from server.deps import SettingsDep, SupervisorDep
from server.routes.rooms import (
    ROOM_ERRORS,
    AuthHeader,
    WorldDep,
    _bearer,
    _is_admin,
    _mapped,
    _need_admin,
    _need_reader,
    _room,
)
from server.state import ConnectionBuilding

router = APIRouter(prefix="/v1/rooms", tags=["rooms"], responses=ROOM_ERRORS)


class TargetIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    at: list[float] = Field(description="the box under which the plate must lie, [x, y, z] "
                            "(box units; x and y whole or half boxes), like the plate "
                            "instruction")


class RelayIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    plate: int = Field(ge=1, le=2**63 - 1, description="a lying plate of the room")
    to: TargetIn
    robots: list[int] | None = Field(None, max_length=256, description="force the chain: "
                                     "these robots, in order (else chosen from the room)")
    dry_run: bool = False
    steps: bool = Field(True, description="include every leg's steps in the answer")


class RelayOut(BaseModel):
    status: Literal["planned", "started", "wait", "no_chain", "done"]
    reason: str
    why: str | None = None
    chain: list[int]
    legs: list[dict[str, Any]]
    waiting_for: list[int]
    start: list[float] | None
    to: list[float] | None
    candidates: list[int]
    duration_s: float
    task: int | None = None
    reservation: dict[str, Any] | None = None


class AdvanceOut(BaseModel):
    task: int
    status: Literal["granted", "running", "wait", "done", "failed", "cancelled"]
    leg: int
    robot: int | None
    plan: int | None
    reservation: dict[str, Any] | None
    waiting_for: list[int]
    reason: str


class CancelOut(BaseModel):
    task: int
    state: Literal["cancelled"]
    plate: int
    leg: int
    carrier: int | None = Field(description="the robot that carries the plate (it stays "
                                "with it), or null: the plate lies, no longer claimed")
    reason: str


class TaskOut(BaseModel):
    task: int
    plate: int
    state: str
    leg: int
    chain: list[int]
    plans: list[int | None]
    target: dict[str, Any]


TaskId = PathParam(ge=1, le=2**63 - 1, description="the task id (from POST .../tasks/relay)")


def _res(res: dict[str, Any] | None, shape: tuple[int, int, int], robot: int | None
         ) -> dict[str, Any] | None:
    if res is None:
        return None
    return {**res, "robot": robot, "boxes": keys_to_boxes(res["boxes"], shape)}


@router.post("/{room}/tasks/relay", response_model=RelayOut)
def relay(room: str, body: RelayIn, world: WorldDep, settings: SettingsDep, sup: SupervisorDep,
          request: Request, authorization: AuthHeader = None) -> dict[str, Any]:
    """Relay a lying plate to ``to`` by a chain of metamodules standing along the way."""
    _need_admin(settings, authorization)
    to = check_spot(body.to.at, "to.at")
    r, snap = _room(request, room, world)
    with _mapped():
        pose, state, boxes = tasks.plate_pose(world, room, body.plate)
    if state != "lying":
        raise HTTPException(409, f"plate: {body.plate} is {state}, expected lying")
    busy = tasks.running_task(world, room, body.plate)
    if busy is not None:
        raise HTTPException(409, f"plate: {body.plate} is being relayed (task {busy})")
    start = tuple(pose["at"]) if pose else spot_from_boxes(boxes_of_keys(boxes, r.shape))
    try:  # the turns between a robot's legs are walks over the SRS roadmap
        roadmap = sup.connection("SRS").roadmap
    except (ValueError, ConnectionBuilding):
        roadmap = None
    settings_r = RelaySettings(turn_walk=WalkSettings(max_ms=settings.room_walk_ms))
    plan = plan_relay(r, snap.robots, snap.reservations, snap.lying_plates(), body.plate,
                      start, to, body.robots, settings_r, roadmap, sup.cloud_settings)
    out = relay_view(plan, body.steps)
    out.update(task=None, reservation=None)
    if plan.status != "planned" or body.dry_run:
        return out
    if not plan.legs:
        return {**out, "status": "done"}
    legs = [{"robot": leg.robot, "pick": list(leg.pick), "put": list(leg.put),
             "steps": list(leg.steps)} for leg in plan.legs]
    with _mapped():
        tid = tasks.create_task(world, room, body.plate, {"at": list(to)}, legs)
        first = tasks.advance(world, room, tid)
    status = "started" if first["status"] == "granted" else "wait"
    return {**out, "status": status, "task": tid, "reservation": _res(first["reservation"],
                                                                        r.shape, first["robot"]),
            "waiting_for": first["waiting_for"], "reason": first["reason"]}


@router.post("/{room}/tasks/relay/{task}/advance", response_model=AdvanceOut)
def advance(room: str, world: WorldDep, settings: SettingsDep, request: Request,
            task: int = TaskId, authorization: AuthHeader = None) -> dict[str, Any]:
    """Grant the next leg once the one before is done."""
    token = _bearer(authorization)
    with _mapped():
        view = tasks.task_view(world, room, task)
    if not _is_admin(settings, token):
        ok = False
        for rid in view["chain"]:
            with _mapped():
                if world.auth_robot(room, rid, token) == "ok":
                    ok = True
                    break
        if not ok:
            _need_admin(settings, authorization)
    r, _ = _room(request, room, world)
    with _mapped():
        out = tasks.advance(world, room, task)
    return {**out, "reservation": _res(out["reservation"], r.shape, out["robot"])}


@router.get("/{room}/tasks/relay/{task}", response_model=TaskOut)
def get_task(room: str, world: WorldDep, settings: SettingsDep, task: int = TaskId,
             authorization: AuthHeader = None) -> dict[str, Any]:
    """A relay task's state."""
    _need_reader(world, room, authorization, settings)
    with _mapped():
        return tasks.task_view(world, room, task)


@router.post("/{room}/tasks/relay/{task}/cancel", response_model=CancelOut)
def cancel(room: str, world: WorldDep, settings: SettingsDep, task: int = TaskId,
           authorization: AuthHeader = None) -> dict[str, Any]:
    """Cancel a running relay task (admin)."""
    _need_admin(settings, authorization)
    with _mapped():
        return tasks.cancel(world, room, task)


@router.delete("/{room}/tasks/relay/{task}", response_model=CancelOut)
def delete_task(room: str, world: WorldDep, settings: SettingsDep, task: int = TaskId,
                authorization: AuthHeader = None) -> dict[str, Any]:
    """The same as ``POST .../cancel``."""
    _need_admin(settings, authorization)
    with _mapped():
        return tasks.cancel(world, room, task)
