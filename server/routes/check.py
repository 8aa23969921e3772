"""``POST /v1/check``: is a move (or a path of moves) free in an occupancy?

Each segment's cloud comes from the database when the segment is a roadmap edge (or a
stored direct pair), else it is computed (and cached); the check is then one bitwise AND
with the occupancy, and the colliding boxes are returned.
"""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Response
from starlette.concurrency import run_in_threadpool

from roombots.clouds.views import self_collision_view
from roombots.planning.checks import check_move
from server.deps import SupervisorDep
from server.occupancy import words_from_occupancy
from server.responses import json_response
from server.schemas import ERROR_RESPONSES, CheckIn, CheckOut
from server.state import ServedCloud
from server.units import rad_from_units, units_from_rad

router = APIRouter(prefix="/v1", tags=["clouds"], responses=ERROR_RESPONSES)


@router.post("/check", response_model=CheckOut)
async def check(body: CheckIn, sup: SupervisorDep) -> Response:
    """``free`` when no segment's cloud meets the occupancy and no segment self-collides."""
    conn = body.connection
    name = "path" if body.path is not None else "to"
    q = rad_from_units(body.joint_path(), body.units, name)
    n_seg = len(q) - 1
    limit = sup.settings.max_segments
    if n_seg > limit:
        raise ValueError(f"path: expected at most {limit + 1} joint vectors, got {len(q)}")
    occ = words_from_occupancy(body.occupancy, sup.grid)

    clouds: list[ServedCloud | None] = [sup.lookup(conn, q[k], q[k + 1]) for k in range(n_seg)]
    missing = [k for k, c in enumerate(clouds) if c is None]
    if missing:
        budget = sup.settings.max_computed_segments
        if len(missing) > budget:
            raise ValueError(f"{name}: at most {budget} segments per request may be moves that "
                             f"are not in the database, got {len(missing)}")
        for k in missing:
            sup.check_computable(q[k], q[k + 1], f"{name}[{k + 1}]" if body.path else name)

        def compute_missing() -> None:
            for k in missing:
                clouds[k] = sup.compute(conn, q[k], q[k + 1])

        await run_in_threadpool(compute_missing)

    segments: list[dict[str, Any]] = []
    all_free = True
    shown = units_from_rad(q, body.units)  # every joint vector at once (elementwise)
    for k, c in enumerate(clouds):
        assert c is not None
        res = check_move(c.boxes, c.words, c.self_collision is not None, occ, sup.grid)
        all_free &= res.free
        segments.append({
            "from": shown[k], "to": shown[k + 1],
            "free": res.free, "colliding_boxes": res.colliding_boxes.tolist(), "size": c.size,
            "duration_s": c.duration_s, "self_collision": self_collision_view(c.self_collision),
            "source": c.source,
        })
    # The body of CheckOut, serialised once (see server.responses).
    return json_response({"free": all_free, "segments": segments})
