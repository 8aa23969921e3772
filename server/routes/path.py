"""``POST /v1/path``: a collision-free path of milestones between two milestones.

``astar`` masks every edge whose cloud meets the occupancy and runs A* on the rest
(:func:`roombots.planning.planner.astar`); ``report`` is the report's greedy depth-first search
(:func:`roombots.planning.planner.greedy_report`), kept for comparison. Every path found is
re-verified against the occupancy (its edges chained, each cloud AND the occupancy zero,
the start's boxes free) before it is sent.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from fastapi import APIRouter, Response
from starlette.concurrency import run_in_threadpool

from roombots import model
from roombots.planning import planner
from server.deps import SupervisorDep
from server.occupancy import words_from_occupancy
from server.responses import json_response
from server.schemas import ERROR_RESPONSES, PathIn, PathOut
from server.state import Supervisor
from server.units import rad_from_units, units_from_rad

router = APIRouter(prefix="/v1", tags=["planning"], responses=ERROR_RESPONSES)


class UnsafePath(RuntimeError):
    """A planner returned a path that is not free: a bug, never sent to a client."""


def plan_json(sup: Supervisor, body: PathIn) -> dict[str, Any]:
    """Run the query (sync: the greedy search may take a while); the body of
    :class:`PathOut` as plain JSON (built once, see :mod:`server.responses`)."""
    t0 = time.perf_counter()
    conn = body.connection
    q_start = rad_from_units(body.start, body.units, "start")
    q_goal = rad_from_units(body.goal, body.units, "goal")
    data = sup.connection(conn)
    rm = data.roadmap
    s = sup.milestone_row(conn, q_start)
    if s is None:
        raise ValueError(f"start: {body.start} ({body.units}) is not a milestone of "
                         f"{conn.value}; see GET /v1/milestones?connection={conn.value}")
    g = sup.milestone_row(conn, q_goal)
    if g is None:
        raise ValueError(f"goal: {body.goal} ({body.units}) is not a milestone of "
                         f"{conn.value}; see GET /v1/milestones?connection={conn.value}")
    occ = words_from_occupancy(body.occupancy, sup.grid)
    if body.algorithm == "astar":
        res = planner.astar(rm, s, g, occ, body.cost, sup.planner_settings)
    else:
        res = planner.greedy_report(rm, s, g, occ, body.cost, sup.planner_settings)
    steps: list[dict[str, Any]] = []
    path_out: list[list[float]] = []
    ids: list[int] = []
    duration = 0.0
    if res.found:
        edges = np.asarray(res.edge_ids, dtype=np.int64)
        if len(edges) > sup.settings.max_path_steps:
            raise ValueError(f"path: the path found has {len(edges)} steps, more than the "
                             f"limit {sup.settings.max_path_steps}")
        rows = np.asarray(res.path, dtype=np.int64)
        verify(sup, conn, rows, edges, occ)
        # The path starts at the start as given; each step turns by its edge's wrapped
        # difference, so consecutive absolute moves sweep exactly the edge clouds.
        edge_list = edges.tolist()
        turns = model.wrap_angle(rm.q_rad[rm.dst[edges]] - rm.q_rad[rm.src[edges]])
        qs = [q_start]
        for t in turns:
            qs.append(qs[-1] + t)
        q_arr = np.asarray(qs)
        path_out = units_from_rad(q_arr, body.units)  # type: ignore[assignment]
        row_list = rows.tolist()
        ids = data.external_ids[rows].tolist()
        for k, e in enumerate(edge_list):
            # The edge's stored cloud, decoded and sorted once per edge (Supervisor cache).
            c = sup.edge_cloud(conn, e, row_list[k], row_list[k + 1])
            duration += c.duration_s
            steps.append({
                "from": path_out[k], "to": path_out[k + 1], "from_id": ids[k],
                "to_id": ids[k + 1], "cloud": c.boxes.tolist(),
                "duration_s": c.duration_s,
            })
    return {
        "status": res.status.value, "algorithm": body.algorithm, "cost_kind": body.cost,
        "path": path_out, "milestone_ids": ids, "steps": steps,
        "cost": float(res.cost) if np.isfinite(res.cost) else None, "duration_s": duration,
        "edges_checked": int(res.edges_checked), "elapsed_ms": (time.perf_counter() - t0) * 1e3,
        "verified": res.found,
    }


def plan(sup: Supervisor, body: PathIn) -> PathOut:
    """:func:`plan_json` as a :class:`PathOut` model (for callers in Python)."""
    return PathOut.model_validate(plan_json(sup, body))


def verify(sup: Supervisor, conn: model.Connection, path: np.ndarray, edges: np.ndarray,
           occ: np.ndarray) -> None:
    """Independent re-check of a path before it is sent (the planner checks its own too):
    the edges chain from start to goal along ``path``, no edge self-collides, every edge
    cloud AND the occupancy is zero, and no milestone on it is occupied. A failure is a
    planner bug: the path is not sent."""
    rm = sup.connection(conn).roadmap
    ok = len(path) == len(edges) + 1 and len(path) > 0
    if ok and len(edges):
        ok = (bool(np.array_equal(rm.src[edges], path[:-1]))
              and bool(np.array_equal(rm.dst[edges], path[1:]))
              and not bool((rm.words[edges] & occ[None, :]).any())
              and not (rm.self_collides is not None and bool(rm.self_collides[edges].any())))
    if ok:
        ok = not bool((rm.element_words[path] & occ[None, :]).any())
    if not ok:
        raise UnsafePath("path: the planner returned a path that fails re-verification "
                         "against the occupancy; not sent")


@router.post("/path", response_model=PathOut)
async def path(body: PathIn, sup: SupervisorDep) -> Response:
    """A collision-free path of milestones from ``start`` to ``goal`` in ``occupancy``."""
    if body.algorithm == "astar":
        return json_response(plan_json(sup, body))
    return json_response(await run_in_threadpool(plan_json, sup, body))
