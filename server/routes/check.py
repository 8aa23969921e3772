"""``POST /v1/check``: is a move (or a path of moves) free in an occupancy?

Each segment's cloud comes from the database when the segment is a roadmap edge (or a
stored direct pair), else it is computed (and cached); the check is then one bitwise AND
with the occupancy, and the colliding boxes are returned.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

from fastapi import APIRouter, Response
from starlette.concurrency import run_in_threadpool

from roombots.clouds.views import self_collision_view
from roombots.model.constants import FloatArray
from roombots.model.grid import Grid
from roombots.planning.checks import check_mask, check_move
from server.deps import SupervisorDep
from server.responses import json_response
from server.schemas import ERROR_RESPONSES, CheckIn, CheckOut, Occupancy
from server.state import ServedCloud
from server.units import rad_from_units, units_from_rad

router = APIRouter(prefix="/v1", tags=["clouds"], responses=ERROR_RESPONSES)


@router.post("/check", response_model=CheckOut)
async def check(body: CheckIn, sup: SupervisorDep) -> Response:
    """``free`` when no segment's cloud meets the occupancy and no segment self-collides."""
    conn = body.connection
    name = "path" if body.path is not None else "to"
    q, shown = _joints(body.joint_path(), body.units, name)
    n_seg = len(q) - 1
    limit = sup.settings.max_segments
    if n_seg > limit:
        raise ValueError(f"path: expected at most {limit + 1} joint vectors, got {len(q)}")
    occ_mask = occupancy_mask(body.occupancy, sup.grid)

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
    occ = None  # the occupancy as numpy words, only for a cloud without a mask
    for k, c in enumerate(clouds):
        assert c is not None
        free: bool
        if c.mask is not None:  # a roadmap edge: one AND of two Python ints
            free, hits = check_mask(c.mask, c.self_collision is not None, occ_mask, sup.grid)
        else:
            if occ is None:
                occ = sup.grid.words_from_mask(occ_mask)
            res = check_move(c.boxes, c.words, c.self_collision is not None, occ, sup.grid)
            free, hits = res.free, res.colliding_boxes.tolist()
        all_free &= free
        segments.append({
            "from": shown[k], "to": shown[k + 1],
            "free": free, "colliding_boxes": hits, "size": c.size,
            "duration_s": c.duration_s, "self_collision": self_collision_view(c.self_collision),
            "source": c.source,
        })
    # The body of CheckOut, serialised once (see server.responses).
    return json_response({"free": all_free, "segments": segments})


def occupancy_mask(occupancy: Occupancy, grid: Grid, name: str = "occupancy") -> int:
    """:func:`server.occupancy.words_from_occupancy` as one Python int (the same errors). A
    hex bitset is decoded once per distinct string (firmware posts its occupancy every step,
    often unchanged): a small LRU keyed by the string and the grid."""
    if occupancy.bits is not None:
        return _mask_from_hex(occupancy.bits.strip().lower(), grid, f"{name}.bits")
    return grid.mask_from_box_list(occupancy.boxes or [], f"{name}.boxes")


@lru_cache(maxsize=256)
def _mask_from_hex(text: str, grid: Grid, name: str) -> int:
    return grid.mask_from_hex(text, name)  # an error is raised each time (not cached)


def _joints(values: list[list[float]], units: str,
            name: str) -> tuple[FloatArray, list[Any]]:
    """The joint vectors in rad (K, 6) and as the answer shows them (the request's units):
    a single move (firmware posts the same moves again and again) from a small LRU, keyed by
    its values (equal values give equal arrays and answers), a path computed each time."""
    if len(values) == 2:
        try:
            key = (tuple(values[0]), tuple(values[1]), units)
        except TypeError:
            key = None
        if key is not None:
            return _move_joints(key, name)
    return _joints_of(values, units, name)


def _joints_of(values: list[list[float]], units: str,
               name: str) -> tuple[FloatArray, list[Any]]:
    q = rad_from_units(values, units, name)
    return q, units_from_rad(q, units)  # every joint vector at once (elementwise)


@lru_cache(maxsize=1024)
def _move_joints(key: tuple[tuple[float, ...], tuple[float, ...], str],
                 name: str) -> tuple[FloatArray, list[Any]]:
    q, shown = _joints_of([list(key[0]), list(key[1])], key[2], name)
    q.flags.writeable = False  # shared by the requests of this move
    return q, shown  # an error is raised each time (not cached)
