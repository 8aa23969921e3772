"""``POST /v1/path``: a collision-free path of milestones between two milestones.

``astar`` masks every edge whose cloud meets the occupancy and runs A* on the rest
(:func:`roombots.planning.planner.astar`, optimal); ``report`` is the report's greedy
depth-first search (:func:`roombots.planning.planner.greedy_report`, not optimal), kept for
comparison. Start and goal are joint vectors, milestone ids or unique milestone names
(:meth:`roombots.planning.lookup.MilestoneIndex.resolve`). Every path found is re-verified
against the occupancy (:func:`roombots.planning.planner.verify_path`) before it is sent; the
body is :func:`roombots.planning.views.path_view`.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from fastapi import APIRouter, Response
from starlette.concurrency import run_in_threadpool

from roombots.model.constants import FloatArray
from roombots.planning import planner
from roombots.planning.lookup import MilestoneIndex
from roombots.planning.roadmap import Roadmap, Row
from roombots.planning.views import path_view
from server.deps import SupervisorDep
from server.occupancy import words_from_occupancy
from server.responses import json_response
from server.schemas import ERROR_RESPONSES, PathIn, PathOut
from server.state import Supervisor
from server.units import rad_from_units

router = APIRouter(prefix="/v1", tags=["planning"], responses=ERROR_RESPONSES)


class UnsafePath(RuntimeError):
    """A planner returned a path that is not free: a bug, never sent to a client."""


def endpoint(index: MilestoneIndex, roadmap: Roadmap, spec: list[float] | int | str,
             units: str, name: str) -> tuple[Row, FloatArray]:
    """Row and joint vector (6,) rad of a path end given by joint vector, id or name."""
    if isinstance(spec, list):
        q = rad_from_units(spec, units, name)
        return index.resolve(q, name, f"{spec} ({units})"), q
    row = index.resolve(spec, name)
    return row, np.asarray(roadmap.q_rad[row], dtype=np.float64)


def verify(roadmap: Roadmap, path: np.ndarray, edges: np.ndarray, occ: np.ndarray) -> None:
    """The server's own re-check of a path before it is sent (the core's one
    :func:`~roombots.planning.planner.verify_path`); a failure is a planner bug."""
    if not planner.verify_path(roadmap, edges, occ, path):
        raise UnsafePath("path: the planner returned a path that fails re-verification "
                         "against the occupancy; not sent")


def plan_json(sup: Supervisor, body: PathIn) -> dict[str, Any]:
    """Run the query (sync: the greedy search may take a while); the body of
    :class:`PathOut` as plain JSON (built once, see :mod:`server.responses`)."""
    t0 = time.perf_counter()
    conn = body.connection
    data = sup.connection(conn)
    rm, index = data.roadmap, data.index
    s, q_start = endpoint(index, rm, body.start, body.units, "start")
    g, _ = endpoint(index, rm, body.goal, body.units, "goal")
    occ = words_from_occupancy(body.occupancy, sup.grid)
    res = planner.plan(rm, s, g, occ, body.cost, body.algorithm, sup.planner_settings)
    steps = None
    clouds = []
    if res.found:
        limit = sup.settings.max_path_steps
        if len(res.edge_ids) > limit:
            raise ValueError(f"path: the path found has {len(res.edge_ids)} steps, more than "
                             f"the limit {limit}")
        verify(rm, res.path, res.edge_ids, occ)
        steps = planner.path_steps(rm, res.edge_ids, q_start)
        rows = res.path.tolist()
        # Each edge's stored cloud, decoded and sorted once per edge (Supervisor cache).
        clouds = [sup.edge_cloud(conn, e, Row(rows[k]), Row(rows[k + 1]))
                  for k, e in enumerate(res.edge_ids.tolist())]
    return path_view(res, index, steps, clouds, body.units, body.algorithm, body.cost,
                     (time.perf_counter() - t0) * 1e3, verified=res.found)


def plan(sup: Supervisor, body: PathIn) -> PathOut:
    """:func:`plan_json` as a :class:`PathOut` model (for callers in Python)."""
    return PathOut.model_validate(plan_json(sup, body))


@router.post("/path", response_model=PathOut)
async def path(body: PathIn, sup: SupervisorDep) -> Response:
    """A collision-free path of milestones from ``start`` to ``goal`` in ``occupancy``."""
    if body.algorithm == "astar":
        return json_response(plan_json(sup, body))
    return json_response(await run_in_threadpool(plan_json, sup, body))
