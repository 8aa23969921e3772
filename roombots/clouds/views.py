"""The JSON view of a cloud: one pure function, used by ``roombots cloud --json`` and by
``GET /v1/cloud`` (which adds what only the database knows: milestone ids, the bitset over
its grid and the cloud's source), so the two cannot disagree."""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from roombots.clouds.api import SelfCollision
from roombots.model.constants import Connection
from roombots.model.views import joints_view


def self_collision_view(sc: SelfCollision | tuple[int, int, float] | None
                        ) -> dict[str, Any] | Literal[False]:
    """``False``, or the two submodules and the time (s) of the first self-collision
    (a :class:`SelfCollision` or a ``(submodule a, submodule b, time_s)`` tuple)."""
    if sc is None:
        return False
    if isinstance(sc, SelfCollision):
        a, b = sc.submodules
        t = sc.time_s
    else:
        a, b, t = sc
    return {"submodules": [int(a), int(b)], "time_s": float(t)}


def cloud_view(connection: Connection, units: str, q_from_rad: npt.ArrayLike,
               q_to_rad: npt.ArrayLike, boxes: npt.ArrayLike, duration_s: float,
               self_collision: SelfCollision | tuple[int, int, float] | None
               ) -> dict[str, Any]:
    """The cloud of the move ``q_from_rad`` -> ``q_to_rad`` ((6,) rad each, shown in
    ``units``): its boxes (M, 3) in the root frame, size, duration (s) and self-collision."""
    b = np.asarray(boxes, dtype=np.int64).reshape(-1, 3)
    return {
        "connection": connection.value,
        "units": units,
        "from": joints_view(q_from_rad, units),
        "to": joints_view(q_to_rad, units),
        "boxes": b.tolist(),
        "size": len(b),
        "duration_s": float(duration_s),
        "self_collision": self_collision_view(self_collision),
    }


__all__ = ["cloud_view", "self_collision_view"]
