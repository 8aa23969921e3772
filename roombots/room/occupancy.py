"""The room seen from a foothold: its solid boxes in the frame of the stored clouds.

For a foothold, :func:`roombots.room.footholds.cloud2world` places the cloud frame (the root
frame with C0X held; the reversed chain's frame with C3X held) in the room by a cube rotation
``R`` and a whole-box shift ``s``. A cloud box ``b`` is the room box ``R b + s``; so the
occupancy the planner takes (a bitset over the database grid, DESIGN.md layout) has bit ``b``
set exactly when room box ``R b + s`` is solid, everything outside the room counting as solid.
Then, for any cloud ``C`` inside the grid, ``C & occupancy != 0`` iff the mapped cloud meets a
solid box of the room (tested).

All vectorised: one gather per placement, batched over many placements.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import numpy.typing as npt

from roombots.model.constants import BoolArray, IntArray
from roombots.model.grid import U64, Grid
from roombots.room.footholds import Foothold, cloud2world
from roombots.room.placement import CUBE_ROTATIONS, Placement
from roombots.room.room import Room


@lru_cache(maxsize=16)
def _grid_boxes(grid: Grid) -> IntArray:
    """Every box of ``grid`` in bit order, shape (n_bits, 3)."""
    boxes = grid.boxes_from_index(np.arange(grid.n_bits))
    boxes.setflags(write=False)
    return boxes


def room_boxes_in(room: Room, placement: Placement) -> IntArray:
    """The room's solid boxes in the placed frame (``placement`` maps that frame into the
    room), shape (M, 3); not cut to any grid."""
    return placement.apply_inverse(room.solid_boxes())


@lru_cache(maxsize=16)
def _rotated_offsets(grid: Grid, strides: tuple[int, int, int]) -> IntArray:
    """Linear offsets of every grid box (bit order) under each cube rotation, for an array
    with ``strides`` (elements along i, j, k), shape (24, n_bits)."""
    b = _grid_boxes(grid)
    rotated = np.einsum("rab,nb->rna", CUBE_ROTATIONS, b)
    out = rotated @ np.asarray(strides, dtype=np.int64)
    out.setflags(write=False)
    return out


@lru_cache(maxsize=8)
def _padded_solid(room: Room, margin: int) -> tuple[BoolArray, tuple[int, int, int]]:
    """The room's solid mask padded by ``margin`` solid boxes on every side, flattened
    (i fastest), and its strides."""
    nx, ny, nz = (n + 2 * margin for n in room.shape)
    pad = np.ones((nx, ny, nz), dtype=np.bool_)
    pad[margin:-margin or None, margin:-margin or None, margin:-margin or None] = room.solid
    flat = pad.ravel(order="F")
    flat.setflags(write=False)
    return flat, (1, nx, nx * ny)


def solid_mask_many(room: Room, rotation_indices: npt.ArrayLike, shifts: npt.ArrayLike,
                    grid: Grid) -> BoolArray:
    """Whether each box of ``grid`` (bit order) is solid in the room, for P placements
    (rotation indices (P,), shifts (P, 3)), shape (P, n_bits).

    One gather per placement into the room padded by the grid's reach (placements whose
    shift lies in the room); others take the general path."""
    ri = np.asarray(rotation_indices, dtype=np.int64).reshape(-1)
    sh = np.asarray(shifts, dtype=np.int64).reshape(-1, 3)
    if len(ri) != len(sh):
        raise ValueError(f"shifts: expected one per rotation ({len(ri)}), got {len(sh)}")
    if ((ri < 0) | (ri >= 24)).any():
        raise ValueError(f"rotation_indices: expected 0..23, got {ri.tolist()}")
    margin = int(max(max(abs(v) for v in grid.lo), max(abs(v) for v in grid.hi))) + 1
    flat, strides = _padded_solid(room, margin)
    offsets = _rotated_offsets(grid, strides)
    shape = np.asarray(room.shape)
    near = ((sh >= 0) & (sh < shape)).all(axis=1)
    out = np.empty((len(ri), grid.n_bits), dtype=np.bool_)
    if near.any():
        base = (sh[near] + margin) @ np.asarray(strides, dtype=np.int64)
        out[near] = flat[base[:, None] + offsets[ri[near]]]
    if not near.all():
        far = ~near
        b = _grid_boxes(grid)
        world = np.einsum("pab,nb->pna", CUBE_ROTATIONS[ri[far]], b) + sh[far][:, None, :]
        inside = ((world >= 0) & (world < shape)).all(axis=2)
        idx = (world[..., 2] * shape[1] + world[..., 1]) * shape[0] + world[..., 0]
        sub = np.ones(inside.shape, dtype=np.bool_)
        sub[inside] = room.solid.ravel(order="F")[idx[inside]]
        out[far] = sub
    return out


def occupancy_words_many(room: Room, placements: list[Placement], grid: Grid) -> U64:
    """Occupancy bitsets over ``grid`` for P placements, shape (P, n_words) uint64."""
    ri = np.array([p.rotation_index for p in placements], dtype=np.int64)
    sh = np.array([p.shift for p in placements], dtype=np.int64).reshape(-1, 3)
    mask = solid_mask_many(room, ri, sh, grid)
    pad = grid.n_words * 64 - grid.n_bits
    if pad:
        mask = np.concatenate([mask, np.zeros((len(mask), pad), dtype=np.bool_)], axis=1)
    return np.packbits(mask, axis=1, bitorder="little").view(np.uint64).reshape(
        len(placements), grid.n_words)


def occupancy_words(room: Room, placement: Placement, grid: Grid) -> U64:
    """The occupancy bitset (n_words,) over ``grid`` of the frame ``placement`` maps into the
    room: a grid box is occupied when its room box is solid or outside the room."""
    return occupancy_words_many(room, [placement], grid)[0]


def foothold_occupancy(room: Room, foothold: Foothold, grid: Grid) -> U64:
    """The occupancy bitset over the cloud database ``grid`` for a foothold: the room in the
    frame of the clouds that serve it (:func:`roombots.room.footholds.cloud2world`)."""
    return occupancy_words(room, cloud2world(foothold), grid)
