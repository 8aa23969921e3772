"""The JSON view of a path result (``POST /v1/path``): one pure function, result -> dict."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, Protocol

import numpy as np

from roombots.model.constants import FloatArray, IntArray
from roombots.model.views import joints_view
from roombots.planning.lookup import MilestoneIndex
from roombots.planning.planner import PathResult


class StepCloud(Protocol):
    """What the view needs of each step's cloud."""

    @property
    def boxes(self) -> IntArray: ...  # (M, 3)

    @property
    def duration_s(self) -> float: ...


def path_view(result: PathResult, index: MilestoneIndex, steps_rad: FloatArray | None,
              clouds: Sequence[StepCloud], units: str, algorithm: str, cost_kind: str,
              elapsed_ms: float, verified: bool) -> dict[str, Any]:
    """A path query's outcome.

    Args:
        result: the planner's result (rows, edges, cost, status).
        index: ids and names of the roadmap's rows (the view shows ids, never rows).
        steps_rad: the path's joint vectors (K, 6) rad
            (:func:`roombots.planning.planner.path_steps`), ``None`` unless found.
        clouds: the cloud of each edge of the path (K - 1).
        units: units of the joint vectors shown.
        algorithm, cost_kind: echoed.
        elapsed_ms: time of the whole query.
        verified: whether every step was re-checked against the occupancy.
    """
    path: list[list[float]] = []
    ids: list[int] = []
    names: list[str] = []
    steps: list[dict[str, Any]] = []
    duration = 0.0
    if result.found and steps_rad is not None:
        path = joints_view(steps_rad, units)
        rows = np.asarray(result.path, dtype=np.int64)
        ids = [int(v) for v in index.ids_of(rows)]
        names = [index.names[r] for r in rows.tolist()]
        for k, c in enumerate(clouds):
            duration += c.duration_s
            steps.append({
                "from": path[k], "to": path[k + 1], "from_id": ids[k], "to_id": ids[k + 1],
                "cloud": c.boxes.tolist(), "duration_s": c.duration_s,
            })
    return {
        "status": result.status.value, "algorithm": algorithm, "cost_kind": cost_kind,
        "path": path, "milestone_ids": ids, "milestone_names": names, "steps": steps,
        "cost": float(result.cost) if math.isfinite(result.cost) else None,
        "optimal": bool(result.optimal and result.found),
        "duration_s": duration, "edges_checked": int(result.edges_checked),
        "elapsed_ms": elapsed_ms, "verified": verified,
    }


__all__ = ["StepCloud", "path_view"]
