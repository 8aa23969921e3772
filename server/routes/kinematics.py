"""``POST /v1/fk`` and ``POST /v1/ik``: forward and inverse kinematics of the metamodule.

The bodies are :func:`roombots.model.views.fk_view` and :func:`~roombots.model.views.ik_view`,
what ``roombots fk --json`` and ``roombots ik --json`` print."""

from __future__ import annotations

from typing import Any

import numpy as np
from fastapi import APIRouter

from roombots.model.kinematics import forward_kinematics
from roombots.model.views import fk_view, ik_view
from server.schemas import ERROR_RESPONSES, FKIn, FKOut, IKIn, IKOut, PoseTarget
from server.units import rad_from_units

router = APIRouter(prefix="/v1", tags=["kinematics"], responses=ERROR_RESPONSES)


def fk_object(q_rad: np.ndarray, connection: str) -> dict[str, Any]:
    """Forward kinematics of one joint vector (6,) rad as JSON (the FK view)."""
    return fk_view(forward_kinematics(q_rad, connection))


@router.post("/fk", response_model=FKOut)
async def fk(body: FKIn) -> dict[str, Any]:
    """Element boxes and centres, submodule and connector frames, end connector frame."""
    return fk_object(rad_from_units(body.q, body.units, "q"), body.connection)


@router.post("/ik", response_model=IKOut)
def ik(body: IKIn) -> IKOut:
    """A joint vector that puts the end connector on the target frame (``reach`` arguments
    or a position and rotation in the root frame); the status says whether it did."""
    from roombots.model.ik import DEFAULT_IK, IKSettings, solve_ik, target_from_reach

    target: np.ndarray
    if isinstance(body.target, PoseTarget):
        target = np.eye(4)
        target[:3, :3] = np.asarray(body.target.rotation, dtype=np.float64)
        target[:3, 3] = np.asarray(body.target.position, dtype=np.float64)
    else:
        target = target_from_reach(body.target.reach)
    settings = IKSettings(
        position_tolerance=body.position_tolerance or DEFAULT_IK.position_tolerance,
        orientation_tolerance=body.orientation_tolerance or DEFAULT_IK.orientation_tolerance,
    )
    seed = None if body.seed is None else rad_from_units(body.seed, body.units, "seed")
    try:
        res = solve_ik(target, body.connection, seed, settings)
    except ValueError as exc:
        msg = str(exc)
        if msg.startswith("target2root"):
            msg = "target.rotation" + msg[len("target2root"):]
        raise ValueError(msg) from None
    return IKOut.model_validate(ik_view(res, body.units, target))
