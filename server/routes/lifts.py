"""``POST /v1/lifts``: two metamodules lift one large plate (issue 16, a closed 12-DOF chain).

Parses nothing itself: :func:`roombots.room.lift_view.plan_lift_json` reads the body (the
object ``roombots lift --json`` reads) and returns the one JSON view; a bad field is a 422
naming it, an impossible lift a ``status`` (out_of_reach, no_consistent_ik, collision,
violation_over_tolerance) with its ``reason``. ``target.allow_regrip: true`` lets the planner
do a task the footholds cannot reach in legs with walks (``regrip``, ``legs``, ``regrips``).
"""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from roombots.room.lift_view import plan_lift_json
from server.deps import SupervisorDep
from server.schemas import ERROR_RESPONSES, LiftIn, LiftOut

router = APIRouter(prefix="/v1", tags=["lifts"], responses=ERROR_RESPONSES)


@router.post("/lifts", response_model=LiftOut, response_model_exclude_unset=True)
def lifts(body: LiftIn, sup: SupervisorDep) -> dict[str, Any]:
    """Plan, time and check a cooperative lift; both servo vectors at every 16 ms step.
    With ``target.allow_regrip``, a task the footholds cannot do is planned in legs with
    walks between them (the connection's roadmap serves the walks)."""
    return plan_lift_json(body.model_dump(exclude_none=True), sup.cloud_settings,
                          sup.settings.max_program_seconds,
                          lambda conn: sup.connection(conn.value).roadmap)
