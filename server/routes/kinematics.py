"""``POST /v1/fk`` and ``POST /v1/ik``: forward and inverse kinematics of the metamodule."""

from __future__ import annotations

from typing import Any

import numpy as np
from fastapi import APIRouter

from roombots import model
from roombots.model.kinematics import forward_kinematics
from server.schemas import ERROR_RESPONSES, FKIn, IKIn, IKOut, PoseTarget
from server.units import rad_from_units, units_from_rad

router = APIRouter(prefix="/v1", tags=["kinematics"], responses=ERROR_RESPONSES)


def _r(a: Any) -> Any:
    """Array as nested lists with tiny noise (< 1e-12) removed (as ``roombots fk --json``)."""
    return (np.round(np.asarray(a, dtype=np.float64), 12) + 0.0).tolist()


def fk_object(q_rad: np.ndarray, connection: model.Connection) -> dict[str, Any]:
    """Forward kinematics of one joint vector: the object ``roombots fk --json`` prints."""
    fk = forward_kinematics(q_rad, connection)
    connectors = {}
    for i in range(20):
        name = f"{i // 10}:{model.CONNECTOR_NAMES[i % 10]}"
        connectors[name] = {"position": _r(fk.connector_positions_root[0, i]),
                            "rotation": _r(fk.connector2root[0, i])}
    return {
        "connection": fk.connection.value,
        "q_rad": _r(fk.q[0]),
        "q_move": _r(model.move_from_rad(fk.q[0])),
        "element_boxes": fk.element_boxes[0].tolist(),
        "element_centres": _r(fk.element_centres_root[0]),
        "end_connector": {"position": _r(fk.end_position_root[0]),
                          "normal": _r(fk.end_normal_root[0]),
                          "rotation": _r(fk.end2root[0])},
        "submodules": [{"centre": _r(fk.sub_centres_root[0, k]),
                        "rotation": _r(fk.sub2root[0, k])} for k in range(8)],
        "connectors": connectors,
    }


@router.post("/fk")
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
    return IKOut(
        status=res.status.value, q=units_from_rad(res.q, body.units),
        position_error=float(res.position_error), orientation_error=float(res.orientation_error),
        iterations=int(res.iterations), from_shape=bool(res.from_shape), reason=res.reason,
        elapsed_ms=float(res.elapsed_s) * 1e3,
    )
