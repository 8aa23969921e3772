"""``GET /v1/rooms/{room}/events``: the room's event log as Server-Sent Events.

Every change of the world database is an event (``seq``, ``time``, ``kind``, ``robot``,
``data``), appended in the same transaction as the change. The stream sends each as
``id: <seq>`` / ``event: <kind>`` / ``data: <json>``, from ``after`` (or the
``Last-Event-ID`` header, so a reconnecting client misses nothing), polling the database
(shared by every worker process) every ``poll_ms``. ``once=true`` sends what is there and
ends (scripts and tests); ``format=json`` answers the same events as one JSON object
``{events, last}``.

A robot whose walk answered ``wait`` (or ``yield``) follows this stream and asks again when
a ``wake`` event (``data: {waiting: [robot ids], released_by}``) names it: the supervisor
appends one whenever a robot others wait for gives boxes up (docs/fleet.md, "After a wait").
"""

from __future__ import annotations

import asyncio
import json
from collections.abc import AsyncIterator
from typing import Annotated, Any, Literal

from anyio import to_thread
from fastapi import APIRouter, Header, Query, Request
from fastapi.responses import JSONResponse, StreamingResponse
from pydantic import BaseModel

from server.deps import SettingsDep
from server.routes.rooms import ROOM_ERRORS, WorldDep, _mapped, _need_reader

router = APIRouter(prefix="/v1/rooms", tags=["rooms"], responses=ROOM_ERRORS)


class EventOut(BaseModel):
    seq: int
    time: float
    kind: str
    robot: int | None
    data: dict[str, Any]


class EventsOut(BaseModel):
    """``format=json``: the events after ``after`` (at most 1000) and the last seq."""

    events: list[EventOut]
    last: int


def _sse(ev: dict[str, Any]) -> bytes:
    return (f"id: {ev['seq']}\nevent: {ev['kind']}\n"
            f"data: {json.dumps(ev, separators=(',', ':'))}\n\n").encode()


@router.get("/{room}/events", response_model=EventsOut,
            responses={200: {"content": {"text/event-stream": {}}}})
async def events(room: str, world: WorldDep, settings: SettingsDep, request: Request,
                 after: Annotated[int, Query(ge=0, le=2**63 - 1)] = 0, once: bool = False,
                 format: Literal["sse", "json"] = "sse",
                 poll_ms: Annotated[float, Query(ge=10, le=10_000)] = 200,
                 last_event_id: Annotated[str | None, Header()] = None,
                 authorization: Annotated[str | None, Header()] = None) -> Any:
    """Server-Sent Events of every change of the room (or ``format=json``: a list)."""
    await to_thread.run_sync(_need_reader, world, room, authorization, settings)
    if last_event_id is not None and last_event_id.strip().isdigit():
        after = max(after, min(int(last_event_id), 2**63 - 1))  # SQLite's integer range
    with _mapped():
        first = await to_thread.run_sync(world.events, room, after, 1000)
        await to_thread.run_sync(world.snapshot, room)  # an unknown room is a 404 now
    if format == "json":
        return JSONResponse({"events": first, "last": first[-1]["seq"] if first else after})

    async def stream() -> AsyncIterator[bytes]:
        seq = after
        batch = first
        idle = 0.0
        while True:
            for ev in batch:
                seq = ev["seq"]
                yield _sse(ev)
            if once and len(batch) < 1000:
                return
            if batch:
                idle = 0.0
            else:
                if await request.is_disconnected():
                    return
                await asyncio.sleep(poll_ms / 1e3)
                idle += poll_ms / 1e3
                if idle >= 15.0:
                    idle = 0.0
                    yield b": keep-alive\n\n"
            batch = await to_thread.run_sync(world.events, room, seq, 1000)

    return StreamingResponse(stream(), media_type="text/event-stream",
                             headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"})
