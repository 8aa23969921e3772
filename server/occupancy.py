"""Occupancy objects of the API -> bitsets over the database's grid (via roombots.model.grid)."""

from __future__ import annotations

import numpy as np

from roombots.model.grid import U64, Grid
from server.schemas import Occupancy


def words_from_occupancy(occupancy: Occupancy, grid: Grid, name: str = "occupancy") -> U64:
    """Bitset (n_words,) uint64 of an occupancy: a box outside the grid, a bitset of the
    wrong length or a non-hex digit is a ``ValueError`` naming the field."""
    if occupancy.bits is not None:
        return grid.words_from_hex(occupancy.bits.strip().lower(), f"{name}.bits")
    boxes = np.asarray(occupancy.boxes or [], dtype=np.int64).reshape(-1, 3)
    return grid.words_from_boxes(boxes, f"{name}.boxes")


def occupied_boxes_of(
    boxes: np.ndarray, occupancy_words: U64, grid: Grid
) -> np.ndarray:
    """The boxes of ``boxes`` (M, 3) that are occupied, shape (K, 3); boxes outside the grid
    are never occupied (an occupancy lies inside the grid)."""
    b = np.asarray(boxes, dtype=np.int64).reshape(-1, 3)
    if len(b) == 0:
        return b
    inside = grid.contains(b)
    b_in = b[inside]
    idx = grid.bit_index(b_in)
    word = occupancy_words[idx >> 6]
    hit = (word >> (idx & 63).astype(np.uint64)) & np.uint64(1)
    return b_in[hit.astype(bool)]
