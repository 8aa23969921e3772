"""Occupancy objects of the API -> bitsets over the database's grid (via roombots.model.grid):
parsed and checked once here, the core takes the bitset. ``occupied_boxes_of`` is the core's
:func:`roombots.planning.checks.occupied_boxes`."""

from __future__ import annotations

from roombots.model.grid import U64, Grid
from roombots.planning.checks import occupied_boxes as occupied_boxes_of
from server.schemas import Occupancy

__all__ = ["occupied_boxes_of", "words_from_occupancy"]


def words_from_occupancy(occupancy: Occupancy, grid: Grid, name: str = "occupancy") -> U64:
    """Bitset (n_words,) uint64 of an occupancy: a box outside the grid, a bitset of the
    wrong length or a non-hex digit is a ``ValueError`` naming the field."""
    if occupancy.bits is not None:
        return grid.words_from_hex(occupancy.bits.strip().lower(), f"{name}.bits")
    # The model's boxes are lists of three ints: summed into the bitset in plain Python.
    return grid.words_from_box_list(occupancy.boxes or [], f"{name}.boxes")
