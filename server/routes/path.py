"""``POST /v1/path``: a collision-free path of milestones between two milestones.

``astar`` masks every edge whose cloud meets the occupancy and runs A* on the rest
(:func:`roombots.planning.planner.astar`, optimal); ``report`` is the report's greedy
depth-first search (:func:`roombots.planning.planner.greedy_report`, not optimal), kept for
comparison. Start and goal are joint vectors, milestone ids or unique milestone names
(:meth:`roombots.planning.lookup.MilestoneIndex.resolve`). Every path found is re-verified
against the occupancy (:func:`roombots.planning.planner.verify_path`) before it is sent; the
body is :func:`roombots.planning.views.path_view`.

``resolution`` (default ``auto``): ``roadmap`` answers from the stored roadmap only; ``fine``
runs the online fallback (:func:`roombots.planning.fallback.fallback_search`: lazy A* over the
fine lattice plus the roadmap's edges, bounded by ``ROOMBOTS_FALLBACK_MS``); ``auto`` asks the
roadmap first and the fallback only when the roadmap proves it has no path. ``level`` says
which answered and ``searched`` which search space (for ``no_path``: the one exhausted). A
fallback path is swept again as a whole by the kernel before it is sent.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from fastapi import APIRouter, Response
from starlette.concurrency import run_in_threadpool

from roombots.model.constants import FloatArray
from roombots.planning import planner
from roombots.planning.fallback import FALLBACK_RESOLUTION, ROADMAP_NAME, fallback_search
from roombots.planning.fallback_views import fallback_view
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


_FALLBACK_FROM = (planner.PathStatus.NO_PATH,)
"""Roadmap outcomes after which ``auto`` runs the fallback (the roadmap proved no path)."""


def _roadmap_json(sup: Supervisor, body: PathIn,
                  t0: float) -> tuple[dict[str, Any], bool, tuple[Row, Row, FloatArray, Any]]:
    """The roadmap's answer, whether the fallback should run, and the resolved ends."""
    conn = body.connection
    data = sup.connection(conn)
    rm, index = data.roadmap, data.index
    s, q_start = endpoint(index, rm, body.start, body.units, "start")
    g, _ = endpoint(index, rm, body.goal, body.units, "goal")
    occ = words_from_occupancy(body.occupancy, sup.grid)
    if body.resolution == "fine":
        res = _endpoint_only(rm, s, g, occ)
    else:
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
    out = path_view(res, index, steps, clouds, body.units, body.algorithm, body.cost,
                    (time.perf_counter() - t0) * 1e3, verified=res.found)
    out.update(resolution=body.resolution, level="roadmap", searched=ROADMAP_NAME)
    run_fine = (body.resolution == "fine" and res.status is planner.PathStatus.NO_PATH) or (
        body.resolution == "auto" and res.status in _FALLBACK_FROM)
    return out, run_fine, (s, g, q_start, occ)


def _endpoint_only(rm: Roadmap, s: Row, g: Row, occ: np.ndarray) -> planner.PathResult:
    """For ``resolution=fine``: the roadmap's endpoint checks (blocked ends, start == goal)
    without its search; ``NO_PATH`` stands for "ask the fallback"."""
    t0 = time.perf_counter()
    status = planner.PathStatus.NO_PATH
    if not planner.milestone_valid(rm, s, occ):
        status = planner.PathStatus.START_BLOCKED
    elif not planner.milestone_valid(rm, g, occ):
        status = planner.PathStatus.GOAL_BLOCKED
    elif s == g:
        return planner.astar(rm, s, g, occ)
    empty = np.zeros(0, dtype=np.int64)
    return planner.PathResult(status, empty, empty, float("inf"), 0,
                              time.perf_counter() - t0, 0)


def _fine_json(sup: Supervisor, body: PathIn, ends: tuple[Row, Row, FloatArray, Any],
               t0: float) -> dict[str, Any]:
    """The fallback's answer (sync: it runs up to the budget)."""
    conn = body.connection
    data = sup.connection(conn)
    s, g, q_start, occ = ends
    res = fallback_search(data.roadmap, s, g, occ, sup.fine_clouds(conn), body.cost,
                          sup.fallback_settings, q_start)
    if res.found:
        limit = sup.settings.max_path_steps
        if len(res.durations) > limit:
            raise ValueError(f"path: the path found has {len(res.durations)} steps, more "
                             f"than the limit {limit}")
        if not res.verified:
            raise UnsafePath("path: the fallback returned a path that was not swept again; "
                             "not sent")
    out = fallback_view(res, data.index, body.units, body.algorithm, body.cost,
                        (time.perf_counter() - t0) * 1e3)
    out.update(resolution=body.resolution, level="fine", searched=FALLBACK_RESOLUTION)
    return out


def plan_json(sup: Supervisor, body: PathIn) -> dict[str, Any]:
    """Run the query (sync: the greedy search and the fallback may take a while); the body
    of :class:`PathOut` as plain JSON (built once, see :mod:`server.responses`)."""
    t0 = time.perf_counter()
    out, run_fine, ends = _roadmap_json(sup, body, t0)
    return _fine_json(sup, body, ends, t0) if run_fine else out


def plan(sup: Supervisor, body: PathIn) -> PathOut:
    """:func:`plan_json` as a :class:`PathOut` model (for callers in Python)."""
    return PathOut.model_validate(plan_json(sup, body))


@router.post("/path", response_model=PathOut)
async def path(body: PathIn, sup: SupervisorDep) -> Response:
    """A collision-free path of milestones from ``start`` to ``goal`` in ``occupancy``."""
    if body.algorithm != "astar":
        return json_response(await run_in_threadpool(plan_json, sup, body))
    t0 = time.perf_counter()
    out, run_fine, ends = _roadmap_json(sup, body, t0)
    if run_fine:
        out = await run_in_threadpool(_fine_json, sup, body, ends, t0)
    return json_response(out)
