"""``GET /v1/info``: the database's model, grid, connection types, counts and build."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from roombots import model
from server.deps import SupervisorDep
from server.schemas import ERROR_RESPONSES, GridOut, InfoOut

router = APIRouter(prefix="/v1", tags=["database"], responses=ERROR_RESPONSES)


@router.get("/info", response_model=InfoOut)
async def info(sup: SupervisorDep) -> InfoOut:
    """What the database holds and how it was built."""
    raw = sup.info()
    g = sup.grid
    counts: dict[str, dict[str, int]] = {}
    for conn in sup.available:
        rm = sup.connection(conn).roadmap
        counts[conn.value] = {"milestones": rm.n_milestones, "edges": rm.n_edges}
    rec = raw.get("build")
    build: dict[str, Any] = rec if isinstance(rec, dict) else {
        k: v for k, v in raw.items() if k not in {"model_hash", "schema_version", "grid"}
    }
    return InfoOut(
        model_hash=str(raw.get("model_hash", model.model_hash())),
        schema_version=raw.get("schema_version", 0),
        box_size=model.BOX,
        grid=GridOut(lo=list(g.lo), shape=list(g.shape), n_bits=g.n_bits, n_hex=g.n_hex),
        connections=[c.value for c in sup.available],
        counts=counts,
        build=build,
        cloud_settings=sup.cloud_settings.key(),
        building=[c.value for c in sup.building],
        fallback=sup.fine_info(),
    )
