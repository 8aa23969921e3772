"""Obstacle presets of the viewer: the floor, a wall, a table, a narrow passage.

Every preset lies on the floor (row k = -1 of the grid, whose top is z = -0.055) and is
clipped to the grid, so the supervisor never sees a box outside it. Boxes (N, 3) in
the root frame, as the occupancy of ``/v1/path``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

import numpy as np

from roombots.model.constants import IntArray
from viewer.client import GridInfo


def _cuboid(
    i: Iterable[int], j: Iterable[int], k: Iterable[int]
) -> list[tuple[int, int, int]]:
    return [(a, b, c) for a in i for b in j for c in k]


def floor_boxes(grid: GridInfo) -> IntArray:
    """The floor: every box of row k = -1 of the grid, shape (nx·ny, 3)."""
    (i0, j0, _), (i1, j1, _) = grid.lo, grid.hi
    return np.array(_cuboid(range(i0, i1 + 1), range(j0, j1 + 1), range(-1, 0)), dtype=np.int64)


def _wall() -> list[tuple[int, int, int]]:
    """A wall across +x two boxes from the root, four boxes high."""
    return _cuboid(range(2, 3), range(-2, 3), range(0, 4))


def _table() -> list[tuple[int, int, int]]:
    """A table beside the root: a top at k = 2 over i 1..2, j -1..1, on four legs."""
    top = _cuboid(range(1, 3), range(-1, 2), range(2, 3))
    legs = _cuboid(range(1, 3), (-1, 1), range(0, 2))
    return top + legs


def _narrow_passage() -> list[tuple[int, int, int]]:
    """Two walls along +x at j = ±1 with a one-box-wide passage between them."""
    return _cuboid(range(1, 4), (-1, 1), range(0, 3))


PRESETS: dict[str, Callable[[], list[tuple[int, int, int]]]] = {
    "floor only": list,
    "a wall": _wall,
    "a table": _table,
    "a narrow passage": _narrow_passage,
}
"""Name -> the boxes above the floor (the floor is added to every preset)."""


def preset_boxes(name: str, grid: GridInfo) -> IntArray:
    """The floor and the boxes of preset ``name``, inside the grid, shape (N, 3)."""
    if name not in PRESETS:
        raise ValueError(f"preset: expected one of {list(PRESETS)}, got {name!r}")
    above = np.array(PRESETS[name](), dtype=np.int64).reshape(-1, 3)
    boxes = np.concatenate([floor_boxes(grid), above]) if len(above) else floor_boxes(grid)
    boxes = boxes[grid.contains(boxes)]
    return np.unique(boxes, axis=0)
