"""The JSON view of a fallback answer (``POST /v1/path`` answered by the fine level): the
fields of :func:`roombots.planning.views.path_view`, with ``null`` ids for lattice nodes that
are not milestones."""

from __future__ import annotations

import math
from typing import Any

from roombots.model.views import joints_view
from roombots.planning.fallback import FallbackResult
from roombots.planning.lookup import MilestoneIndex, joint_pattern
from roombots.planning.roadmap import Row


def fallback_view(result: FallbackResult, index: MilestoneIndex, units: str, algorithm: str,
                  cost_kind: str, elapsed_ms: float) -> dict[str, Any]:
    """A fallback search's outcome as the body of ``PathOut`` (without ``resolution``,
    ``level`` and ``searched``, which the caller adds)."""
    path: list[list[float]] = []
    ids: list[int | None] = []
    names: list[str] = []
    steps: list[dict[str, Any]] = []
    duration = 0.0
    if result.found:
        path = joints_view(result.q_path, units)
        for row, q in zip(result.rows.tolist(), result.q_path, strict=True):
            if row >= 0:
                ids.append(int(index.id_of(Row(row))))
                names.append(index.names[row])
            else:
                ids.append(None)
                names.append(f"fine/{joint_pattern(q)}")
        for k, (boxes, d) in enumerate(zip(result.clouds, result.durations.tolist(),
                                           strict=True)):
            duration += d
            steps.append({"from": path[k], "to": path[k + 1], "from_id": ids[k],
                          "to_id": ids[k + 1], "cloud": sorted(boxes.tolist()),
                          "duration_s": d})
    return {
        "status": result.status.value, "algorithm": algorithm, "cost_kind": cost_kind,
        "path": path, "milestone_ids": ids, "milestone_names": names, "steps": steps,
        "cost": float(result.cost) if math.isfinite(result.cost) else None,
        "optimal": bool(result.optimal and result.found), "duration_s": duration,
        "edges_checked": int(result.edges_checked), "elapsed_ms": elapsed_ms,
        "verified": bool(result.verified),
    }


__all__ = ["fallback_view"]
