"""``GET /v1/milestones?connection=SRS``: the milestones of a connection type."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query

from roombots import model
from server.deps import SupervisorDep
from server.schemas import ERROR_RESPONSES, MilestoneOut, MilestonesOut
from server.units import units_from_rad

router = APIRouter(prefix="/v1", tags=["database"], responses=ERROR_RESPONSES)


@router.get("/milestones", response_model=MilestonesOut)
async def milestones(
    sup: SupervisorDep,
    connection: Annotated[model.Connection, Query()] = model.DEFAULT_CONNECTION,
) -> MilestonesOut:
    """Every milestone: id, joint vector (move units and radians), unique name (kind/joint
    vector in move units, also accepted by ``POST /v1/path``), shape family name, kind and
    element boxes, in roadmap order."""
    data = sup.connection(connection)
    rm, ms = data.roadmap, data.milestones
    q_move: list[list[float]] = units_from_rad(rm.q_rad, "move")  # type: ignore[assignment]
    q_rad: list[list[float]] = units_from_rad(rm.q_rad, "rad")  # type: ignore[assignment]
    index = data.index
    boxes = rm.element_boxes.tolist()
    ids = index.ids.tolist()
    rows = [
        MilestoneOut(id=ids[r], q_move=q_move[r], q_rad=q_rad[r], name=index.names[r],
                     shape=str(ms.names[r]), kind=str(ms.kinds[r]), element_boxes=boxes[r])
        for r in range(rm.n_milestones)
    ]
    return MilestonesOut(connection=connection.value, count=len(rows), milestones=rows)
