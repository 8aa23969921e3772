"""Helpers to build common rooms, and the presets of the issue's benchmark rooms.

Every helper takes a :class:`~roombots.room.room.Room` and returns a new one (rooms are
frozen). Blocks are given by inclusive corners ``lo``/``hi`` and must lie inside the room
(never clipped silently). Grid plates and grid walls carry sites; furniture does not unless
asked.

Presets (:data:`PRESETS`, :func:`preset`): rooms like the peer's test cases, made in our
model. The peer's grid sizes count the boxes a module may occupy, so each preset adds its
floor (and ceiling, wall) as solid layers inside our room: ``wall-5x5x4`` is a 6 × 5 × 6
room whose free space is 5 × 5 × 4 boxes between a floor, a ceiling and a wall, all of grid
plates.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Final

import numpy as np

from roombots.room.room import Room


def _corners(room: Room, lo: Sequence[int], hi: Sequence[int],
             name: str) -> tuple[slice, slice, slice]:
    if len(lo) != 3 or len(hi) != 3:
        raise ValueError(f"{name}: expected lo and hi as [i, j, k], got {list(lo)}, {list(hi)}")
    lo_ = [int(v) for v in lo]
    hi_ = [int(v) for v in hi]
    if any(a > b for a, b in zip(lo_, hi_, strict=True)):
        raise ValueError(f"{name}: expected lo <= hi on every axis, got {lo_}..{hi_}")
    if min(lo_) < 0 or any(b >= n for b, n in zip(hi_, room.shape, strict=True)):
        raise ValueError(f"{name}: block {lo_}..{hi_} is outside the room "
                         f"[0, 0, 0]..{[n - 1 for n in room.shape]}")
    return slice(lo_[0], hi_[0] + 1), slice(lo_[1], hi_[1] + 1), slice(lo_[2], hi_[2] + 1)


def add_block(room: Room, lo: Sequence[int], hi: Sequence[int], sites: bool,
              name: str = "block") -> Room:
    """The room with the boxes ``lo..hi`` (inclusive) solid; ``sites``: they carry sites
    (otherwise they carry none, even where they did)."""
    sl = _corners(room, lo, hi, name)
    solid = room.solid.copy()
    carrying = room.site_carrying.copy()
    solid[sl] = True
    carrying[sl] = sites
    return Room(room.shape, solid, carrying, room.name)


def remove_block(room: Room, lo: Sequence[int], hi: Sequence[int],
                 name: str = "gap") -> Room:
    """The room with the boxes ``lo..hi`` (inclusive) free."""
    sl = _corners(room, lo, hi, name)
    solid = room.solid.copy()
    carrying = room.site_carrying.copy()
    solid[sl] = False
    carrying[sl] = False
    return Room(room.shape, solid, carrying, room.name)


def floor(room: Room, sites: bool = True, k: int = 0) -> Room:
    """A floor of grid plates: the whole layer ``k`` solid."""
    nx, ny, _ = room.shape
    return add_block(room, (0, 0, k), (nx - 1, ny - 1, k), sites, "floor")


def ceiling(room: Room, sites: bool = True) -> Room:
    """A ceiling of grid plates: the top layer solid."""
    nx, ny, nz = room.shape
    return add_block(room, (0, 0, nz - 1), (nx - 1, ny - 1, nz - 1), sites, "ceiling")


WALL_SIDES: Final = ("x-", "x+", "y-", "y+")


def wall(room: Room, side: str, sites: bool = True) -> Room:
    """A grid wall: the whole layer at one side of the room (``x-``: i = 0, ``x+``:
    i = nx-1, ``y-``: j = 0, ``y+``: j = ny-1) solid."""
    nx, ny, nz = room.shape
    blocks = {
        "x-": ((0, 0, 0), (0, ny - 1, nz - 1)),
        "x+": ((nx - 1, 0, 0), (nx - 1, ny - 1, nz - 1)),
        "y-": ((0, 0, 0), (nx - 1, 0, nz - 1)),
        "y+": ((0, ny - 1, 0), (nx - 1, ny - 1, nz - 1)),
    }
    if side not in blocks:
        raise ValueError(f"side: expected one of {list(WALL_SIDES)}, got {side!r}")
    lo, hi = blocks[side]
    return add_block(room, lo, hi, sites, f"wall {side}")


def table(room: Room, corner: Sequence[int], size: Sequence[int], height: int,
          base: int = 1, sites: bool = False) -> Room:
    """A table: a top of ``size`` = (a, b) boxes at layer ``base + height - 1`` with its lower
    corner at ``corner`` = (i, j), on four legs (the corner columns) from layer ``base``."""
    if len(corner) != 2 or len(size) != 2:
        raise ValueError(f"table: expected corner (i, j) and size (a, b), got {corner}, {size}")
    i, j = int(corner[0]), int(corner[1])
    a, b = int(size[0]), int(size[1])
    if a < 1 or b < 1 or height < 1:
        raise ValueError(f"table: expected size >= 1 and height >= 1, got {size}, {height}")
    top = base + height - 1
    out = add_block(room, (i, j, top), (i + a - 1, j + b - 1, top), sites, "table top")
    if height > 1:
        for li, lj in {(i, j), (i + a - 1, j), (i, j + b - 1), (i + a - 1, j + b - 1)}:
            out = add_block(out, (li, lj, base), (li, lj, top - 1), sites, "table leg")
    return out


def step(room: Room, lo: Sequence[int], hi: Sequence[int], sites: bool = True) -> Room:
    """A step (a solid block, of grid plates by default)."""
    return add_block(room, lo, hi, sites, "step")


def gap(room: Room, lo: Sequence[int], hi: Sequence[int]) -> Room:
    """A gap: the boxes ``lo..hi`` made free (missing floor)."""
    return remove_block(room, lo, hi, "gap")


# --- presets ---------------------------------------------------------------------------


def wall_5x5x4() -> Room:
    """Floor to ceiling via a wall: 5 × 5 × 4 free boxes between a floor (k = 0), a ceiling
    (k = 5) and a wall (i = 0), all of grid plates; room 6 × 5 × 6."""
    r = Room.empty((6, 5, 6), "wall-5x5x4")
    return wall(ceiling(floor(r)), "x-")


def bridge_8x6x4() -> Room:
    """A bridge over a gap: 8 × 6 × 4 free boxes over a floor of grid plates with two
    missing rows (i = 3, 4); room 8 × 6 × 5."""
    r = floor(Room.empty((8, 6, 5), "bridge-8x6x4"))
    return gap(r, (3, 0, 0), (4, 5, 0))


def furniture_8x8x4() -> Room:
    """8 × 8 × 4 free boxes over a floor of grid plates with a table (no sites) and a step
    of grid plates; room 8 × 8 × 5."""
    r = floor(Room.empty((8, 8, 5), "furniture-8x8x4"))
    r = table(r, (4, 4), (3, 2), height=2)
    return step(r, (1, 5, 1), (2, 6, 1))


def furniture_10x10x10() -> Room:
    """10 × 10 × 10 free boxes over a floor, beside a grid wall (i = 0), with a table, a
    two-level step and a shelf; room 11 × 10 × 11."""
    r = wall(floor(Room.empty((11, 10, 11), "furniture-10x10x10")), "x-")
    r = table(r, (5, 5), (3, 3), height=3)
    r = step(r, (2, 1, 1), (4, 2, 1))
    r = step(r, (3, 1, 2), (4, 2, 2))
    return add_block(r, (1, 7, 5), (2, 9, 5), sites=True, name="shelf")


def furniture_32x32x16() -> Room:
    """32 × 32 × 16 free boxes over a floor, with two grid walls, tables, steps and a gap
    (a fixed, seeded layout); room 33 × 33 × 17."""
    r = floor(Room.empty((33, 33, 17), "furniture-32x32x16"))
    r = wall(wall(r, "x-"), "y-")
    rng = np.random.default_rng(32)
    for n in range(8):
        i, j = (int(v) for v in rng.integers(3, 27, 2))
        a, b = (int(v) for v in rng.integers(2, 5, 2))
        if n % 2:
            r = table(r, (i, j), (a, b), height=int(rng.integers(2, 5)))
        else:
            r = step(r, (i, j, 1), (i + a - 1, j + b - 1, int(rng.integers(1, 3))))
    return gap(r, (20, 2, 0), (21, 12, 0))


PRESETS: Final[dict[str, Callable[[], Room]]] = {
    "wall-5x5x4": wall_5x5x4,
    "bridge-8x6x4": bridge_8x6x4,
    "furniture-8x8x4": furniture_8x8x4,
    "furniture-10x10x10": furniture_10x10x10,
    "furniture-32x32x16": furniture_32x32x16,
}
"""The benchmark rooms by name."""


def preset(name: str) -> Room:
    """The preset room ``name``; ``ValueError`` listing the names otherwise."""
    if name not in PRESETS:
        raise ValueError(f"preset: expected one of {list(PRESETS)}, got {name!r}")
    return PRESETS[name]()
