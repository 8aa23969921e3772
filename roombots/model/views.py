"""JSON views of the model's results: one pure function per result type, result -> a dict of
JSON-able values. The command line (``roombots fk --json``, ``roombots ik --json``) and the
HTTP API (``POST /v1/fk``, ``POST /v1/ik``) both print these, so they cannot disagree."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import numpy.typing as npt

from roombots.model.constants import CONNECTOR_NAMES, move_from_rad

if TYPE_CHECKING:
    from roombots.model.ik import IKResult
    from roombots.model.kinematics import Kinematics

Units = Literal["move", "rad"]
UNITS: tuple[Units, ...] = ("move", "rad")


def rounded(a: npt.ArrayLike, digits: int = 12) -> Any:
    """Array as (nested) lists of floats with rounding noise (< 1e-12) removed."""
    return (np.round(np.asarray(a, dtype=np.float64), digits) + 0.0).tolist()


def joints_view(q_rad: npt.ArrayLike, units: str) -> Any:
    """Joint vector(s) (6,) or (K, 6) rad in ``units`` (``move`` or ``rad``) as (nested)
    lists, rounding noise removed."""
    if units not in UNITS:
        raise ValueError(f"units: expected one of {list(UNITS)}, got {units!r}")
    q = np.asarray(q_rad, dtype=np.float64)
    return rounded(move_from_rad(q) if units == "move" else q)


def fk_view(fk: Kinematics, k: int = 0) -> dict[str, Any]:
    """Forward kinematics of joint vector ``k`` of a batch: element boxes and centres,
    submodule and connector frames, the end connector frame (root frame)."""
    connectors = {}
    for i in range(20):
        name = f"{i // 10}:{CONNECTOR_NAMES[i % 10]}"
        connectors[name] = {"position": rounded(fk.connector_positions_root[k, i]),
                            "rotation": rounded(fk.connector2root[k, i])}
    return {
        "connection": fk.connection.value,
        "q_rad": rounded(fk.q[k]),
        "q_move": rounded(move_from_rad(fk.q[k])),
        "element_boxes": fk.element_boxes[k].tolist(),
        "element_centres": rounded(fk.element_centres_root[k]),
        "end_connector": {"position": rounded(fk.end_position_root[k]),
                          "normal": rounded(fk.end_normal_root[k]),
                          "rotation": rounded(fk.end2root[k])},
        "submodules": [{"centre": rounded(fk.sub_centres_root[k, j]),
                        "rotation": rounded(fk.sub2root[k, j])} for j in range(8)],
        "connectors": connectors,
    }


def ik_view(result: IKResult, units: str, target: npt.ArrayLike) -> dict[str, Any]:
    """An IK outcome: status, ``q`` in ``units`` (and in both units), residuals, iterations,
    whether it is a shape position (and which), the reason, the time and the target frame
    (4, 4) it was solved for."""
    return {
        "status": result.status.value,
        "q": joints_view(result.q, units),
        "q_rad": rounded(result.q),
        "q_move": rounded(move_from_rad(result.q)),
        "position_error": float(result.position_error),
        "orientation_error": float(result.orientation_error),
        "iterations": int(result.iterations),
        "from_shape": bool(result.from_shape),
        "shape_index": None if result.shape_index is None else int(result.shape_index),
        "reason": result.reason,
        "elapsed_ms": float(result.elapsed_s) * 1e3,
        "target": rounded(target),
    }


__all__ = ["UNITS", "Units", "fk_view", "ik_view", "joints_view", "rounded"]
