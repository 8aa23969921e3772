"""``GET /v1/cloud``: the cloud of one move, by joint vectors or by milestone ids.

The body is :func:`roombots.clouds.views.cloud_view` (what ``roombots cloud --json`` prints)
plus what only the database knows: the milestone ids of the ends, the bitset over its grid
and the cloud's source.

The route returns the bytes FastAPI would make of the :class:`CloudOut` (its response model,
dumped by alias, see :func:`cloud_json`), and keeps those of a stored cloud asked by milestone
ids (:class:`StoredCloudBytes`): a robot asks the same edges again and again, and a stored
cloud's answer depends only on the served roadmap and the query."""

from __future__ import annotations

import weakref
from typing import Annotated

import numpy as np
from fastapi import APIRouter, Query, Response
from pydantic import TypeAdapter
from starlette.concurrency import run_in_threadpool

from roombots import model
from roombots.clouds.views import cloud_view
from roombots.planning.roadmap import MilestoneId
from server.deps import SupervisorDep
from server.schemas import ERROR_RESPONSES, CloudOut, Units
from server.state import ConnectionData, ServedCloud, Supervisor
from server.units import parse_joint_list, rad_from_units

router = APIRouter(prefix="/v1", tags=["clouds"], responses=ERROR_RESPONSES)


async def served_cloud(sup: Supervisor, conn: model.Connection, q_from: np.ndarray,
                       q_to: np.ndarray) -> ServedCloud:
    """Database or cache inline; a computation in the thread pool (it takes milliseconds)."""
    hit = sup.lookup(conn, q_from, q_to)
    if hit is not None:
        return hit
    sup.check_computable(q_from, q_to)
    return await run_in_threadpool(sup.compute, conn, q_from, q_to)


_CLOUD_OUT = TypeAdapter(CloudOut)


def cloud_json(out: CloudOut) -> bytes:
    """The JSON body of ``out`` as FastAPI serialises a ``response_model`` (pydantic's
    ``dump_json`` by alias)."""
    return _CLOUD_OUT.dump_json(out, by_alias=True)


StoredKey = tuple[model.Connection, str, int, int]
"""(connection, units, from_id, to_id) of a query by milestone ids."""


class StoredCloudBytes:
    """The response bytes of stored clouds asked by milestone ids, per supervisor: valid as
    long as the supervisor serves the same :class:`ConnectionData` (``Supervisor.use`` swaps
    it) and at most ``size`` of them (then it starts again)."""

    size = 4096
    """~4 KB each (boxes and bitset of one move): ~16 MB per supervisor at most."""

    def __init__(self) -> None:
        self._by_sup: weakref.WeakKeyDictionary[
            Supervisor, dict[StoredKey, tuple[ConnectionData, bytes]]] = (
            weakref.WeakKeyDictionary())

    def get(self, sup: Supervisor, key: StoredKey, data: ConnectionData) -> bytes | None:
        hit = self._by_sup.get(sup, {}).get(key)
        return hit[1] if hit is not None and hit[0] is data else None

    def put(self, sup: Supervisor, key: StoredKey, data: ConnectionData, raw: bytes) -> None:
        kept = self._by_sup.setdefault(sup, {})
        if len(kept) >= self.size:
            kept.clear()
        kept[key] = (data, raw)


STORED = StoredCloudBytes()


@router.get("/cloud", response_model=CloudOut)
async def cloud(
    sup: SupervisorDep,
    connection: Annotated[model.Connection, Query()] = model.DEFAULT_CONNECTION,
    units: Annotated[Units, Query()] = "move",
    from_: Annotated[str | None, Query(
        alias="from", max_length=200,
        description="start joint vector, 6 comma-separated values")] = None,
    to: Annotated[str | None, Query(
        max_length=200, description="end joint vector, 6 comma-separated values")] = None,
    from_id: Annotated[int | None, Query(ge=0, le=2**31, description="start milestone id")] = None,
    to_id: Annotated[int | None, Query(ge=0, le=2**31, description="end milestone id")] = None,
) -> Response:
    """The boxes the metamodule sweeps moving from ``from`` to ``to`` (``source`` says
    whether the database had it or it was computed)."""
    if from_ is not None and from_id is not None:
        raise ValueError("from, from_id: expected one of them, got both")
    if to is not None and to_id is not None:
        raise ValueError("to, to_id: expected one of them, got both")
    if from_ is None and from_id is None:
        raise ValueError("from: expected a joint vector 'from' or a milestone id 'from_id'")
    if to is None and to_id is None:
        raise ValueError("to: expected a joint vector 'to' or a milestone id 'to_id'")
    key: StoredKey | None = None
    if from_id is not None and to_id is not None:
        key = (connection, units, from_id, to_id)
        data = sup.connection(connection)
        raw = STORED.get(sup, key, data)
        if raw is not None:
            return Response(raw, media_type="application/json")

    def end(text: str | None, mid: int | None, name: str) -> np.ndarray:
        if text is not None:
            return rad_from_units(parse_joint_list(text, name), units, name)
        assert mid is not None
        row = sup.row_from_id(connection, MilestoneId(mid), f"{name}_id")
        return np.asarray(sup.connection(connection).roadmap.q_rad[row], dtype=np.float64)

    q_from = end(from_, from_id, "from")
    q_to = end(to, to_id, "to")
    if from_id is not None and to_id is not None:
        # Between two milestones the move turns each joint by the wrapped difference.
        q_to = q_from + model.wrap_angle(q_to - q_from)
    c = await served_cloud(sup, connection, q_from, q_to)
    view = cloud_view(connection, units, q_from, q_to, c.boxes, c.duration_s, c.self_collision)
    view.update({"from_id": c.from_id, "to_id": c.to_id, "source": c.source,
                 "bits": None if c.words is None else sup.grid.hex_from_words(c.words)})
    raw = cloud_json(CloudOut.model_validate(view))
    if key is not None and c.source == "database":
        STORED.put(sup, key, data, raw)
    return Response(raw, media_type="application/json")
