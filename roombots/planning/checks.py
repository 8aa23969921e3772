"""Checking one move against an occupancy: its cloud AND the occupancy bitset, and the
colliding boxes that explain a failure."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from roombots.model.constants import IntArray
from roombots.model.grid import U64, Grid


@dataclass(frozen=True)
class MoveCheck:
    """The outcome of :func:`check_move`.

    Attributes:
        free: no box of the cloud is occupied and the move does not self-collide.
        colliding_boxes: the occupied boxes of the cloud, shape (K, 3) (sorted as the cloud).
    """

    free: bool
    colliding_boxes: IntArray


def occupied_boxes(boxes: IntArray, occupancy_words: U64, grid: Grid) -> IntArray:
    """The boxes of ``boxes`` (M, 3) that are occupied, shape (K, 3); boxes outside the grid
    are never occupied (an occupancy lies inside the grid)."""
    b, idx = grid.inside_index(boxes)
    if len(b) == 0:
        return b
    # the occupancy's bits as bytes 0/1, picked at the boxes' indices
    bits = np.unpackbits(np.ascontiguousarray(occupancy_words, dtype=np.uint64).view(np.uint8),
                         bitorder="little")
    return b[bits[idx].view(np.bool_)]


_NO_BOXES: IntArray = np.zeros((0, 3), dtype=np.int64)


def check_move(boxes: IntArray, words: U64 | None, self_collides: bool, occupancy_words: U64,
               grid: Grid) -> MoveCheck:
    """Whether a move is free in an occupancy (W,) over ``grid``: its cloud ``boxes`` (M, 3)
    (and, when the cloud lies inside the grid, the same cloud as a bitset ``words`` (W,): one
    AND, the boxes are only searched when it meets the occupancy) meets no occupied box, and
    the move does not self-collide."""
    hits: IntArray
    if words is not None and not bool(np.bitwise_and(words, occupancy_words).any()):
        hits = _NO_BOXES
    else:
        hits = occupied_boxes(boxes, occupancy_words, grid)
    return MoveCheck(len(hits) == 0 and not self_collides, hits)


def check_mask(cloud_mask: int, self_collides: bool, occupancy_mask: int,
               grid: Grid) -> tuple[bool, list[list[int]]]:
    """:func:`check_move` of a cloud that lies inside ``grid`` and whose boxes are sorted
    lexicographically (a roadmap edge's stored cloud), on bitsets as Python ints (see
    :meth:`Grid.mask_from_words`): (free, the occupied boxes of the cloud as ``[i, j, k]``
    lists, sorted as the cloud). The same answer as :func:`check_move`, one AND of two ints."""
    hit = cloud_mask & occupancy_mask
    if not hit:
        return not self_collides, []
    boxes = grid.box_list_from_mask(hit)
    boxes.sort()
    return False, boxes


__all__ = ["MoveCheck", "check_mask", "check_move", "occupied_boxes"]
