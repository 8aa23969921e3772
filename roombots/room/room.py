"""A room: a grid of boxes, which are solid, and which solid boxes carry sites.

ROOMBOTS_MODEL.md, "Room, sites and footholds": the room (world frame, z up) is the grid of
boxes (i, j, k), 0 <= i < nx, 0 <= j < ny, 0 <= k < nz; everything outside it is solid (and
carries no site). A solid box may carry **sites** (passive connector plates) on its faces: a
site is on the face of a site-carrying solid box that a free box of the room touches, named
``(i, j, k, sx, sy, sz)`` by the free box and the side pointing at the solid box.

Two encodings (the same as the HTTP contract): box lists ``[[i, j, k], ...]``, or bitsets as
hex over the room grid with the layout of DESIGN.md (lo = (0, 0, 0), bit index
``(k*ny + j)*nx + i``, least significant bit first). :meth:`Room.to_json` /
:meth:`Room.from_json` are the JSON file format (docs/room.md)::

    {"format": "roombots.room", "version": 1, "name": "...", "shape": [nx, ny, nz],
     "solid": [[i, j, k], ...] | "hex", "sites": [[i, j, k], ...] | "hex"}

Sizes are checked before any grid is allocated: a room has at most :data:`MAX_ROOM_BOXES`
boxes (64 × 64 × 64) and at most :data:`MAX_ROOM_SIDE` boxes along an axis.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, Final

import numpy as np
import numpy.typing as npt

from roombots.model.constants import BoolArray, IntArray
from roombots.model.grid import U64, Grid

MAX_ROOM_SIDE: Final = 256
"""Largest number of boxes along one axis of a room."""
MAX_ROOM_BOXES: Final = 64 * 64 * 64
"""Largest number of boxes of a room (the issue asks for at least 64 × 64 × 32)."""
ROOM_FORMAT: Final = "roombots.room"
ROOM_VERSION: Final = 1

SIDES: Final = np.array(
    [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.int64
)
"""The six sides of a box (outward unit normals), shape (6, 3)."""

_JSON_KEYS: Final = frozenset({"format", "version", "name", "shape", "solid", "sites"})


def check_shape(shape: object, name: str = "shape") -> tuple[int, int, int]:
    """A room shape (nx, ny, nz) of positive integers within the limits; else ``ValueError``.

    Nothing is allocated before this check passes."""
    if not isinstance(shape, list | tuple | np.ndarray) or len(shape) != 3:
        raise ValueError(f"{name}: expected [nx, ny, nz], got {shape!r}")
    out = []
    for v in shape:
        if isinstance(v, bool) or not isinstance(v, int | np.integer):
            raise ValueError(f"{name}: expected 3 integers, got {list(shape)!r}")
        out.append(int(v))
    if min(out) < 1 or max(out) > MAX_ROOM_SIDE:
        raise ValueError(f"{name}: expected 1..{MAX_ROOM_SIDE} boxes along each axis, got {out}")
    n = out[0] * out[1] * out[2]
    if n > MAX_ROOM_BOXES:
        raise ValueError(
            f"{name}: expected at most {MAX_ROOM_BOXES} boxes (64 × 64 × 64), got "
            f"{out[0]} × {out[1]} × {out[2]} = {n}"
        )
    return out[0], out[1], out[2]


def _frozen(a: npt.NDArray[Any]) -> npt.NDArray[Any]:
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


def _box_array(boxes: object, name: str) -> IntArray:
    """Boxes as an (M, 3) int64 array; anything else is a ``ValueError`` naming ``name``."""
    if isinstance(boxes, np.ndarray):
        arr = boxes
    else:
        if not isinstance(boxes, list | tuple):
            raise ValueError(f"{name}: expected a list of [i, j, k] boxes, got "
                             f"{type(boxes).__name__}")
        for n, b in enumerate(boxes):
            if (not isinstance(b, list | tuple | np.ndarray) or len(b) != 3
                    or any(isinstance(v, bool) or not isinstance(v, int | np.integer)
                           for v in b)):
                raise ValueError(f"{name}[{n}]: expected [i, j, k] integers, got {b!r}")
        arr = np.asarray(boxes, dtype=np.int64).reshape(-1, 3)
    if arr.size == 0:
        return np.zeros((0, 3), dtype=np.int64)
    if arr.ndim != 2 or arr.shape[1] != 3 or not np.issubdtype(arr.dtype, np.integer):
        raise ValueError(f"{name}: expected integer boxes of shape (M, 3), got {arr.shape} "
                         f"{arr.dtype}")
    return arr.astype(np.int64, copy=False)


@dataclass(frozen=True, eq=False)
class Room:
    """A room: its shape, solid boxes and site-carrying boxes.

    Attributes:
        shape: (nx, ny, nz) boxes.
        solid: whether each box is solid, shape (nx, ny, nz) bool, read-only.
        site_carrying: whether each box is a solid box with sites on its faces, shape
            (nx, ny, nz) bool, read-only (a subset of ``solid``).
        name: a label (free text).

    Build one with :meth:`from_boxes`, :meth:`from_bits`, :meth:`from_json` or the helpers of
    :mod:`roombots.room.builders`; the constructor checks the arrays.
    """

    shape: tuple[int, int, int]
    solid: BoolArray
    site_carrying: BoolArray
    name: str = field(default="")

    def __post_init__(self) -> None:
        shape = check_shape(self.shape)
        for attr in ("solid", "site_carrying"):
            a = getattr(self, attr)
            if not isinstance(a, np.ndarray) or a.dtype != np.bool_ or a.shape != shape:
                got = (a.shape, a.dtype) if isinstance(a, np.ndarray) else type(a).__name__
                raise ValueError(f"{attr}: expected a bool array of shape {shape}, got {got}")
        if (self.site_carrying & ~self.solid).any():
            bad = np.argwhere(self.site_carrying & ~self.solid)[0].tolist()
            raise ValueError(f"sites: box {bad} carries sites but is not solid")
        object.__setattr__(self, "shape", shape)
        object.__setattr__(self, "solid", _frozen(self.solid))
        object.__setattr__(self, "site_carrying", _frozen(self.site_carrying))

    # --- constructors ---------------------------------------------------------------

    @classmethod
    def empty(cls, shape: object, name: str = "") -> Room:
        """A room with no solid box."""
        s = check_shape(shape)
        z = np.zeros(s, dtype=np.bool_)
        return cls(s, z, z.copy(), name)

    @classmethod
    def from_boxes(cls, shape: object, solid: object, sites: object = (),
                   name: str = "") -> Room:
        """A room from lists of boxes: ``solid`` (M, 3) and the site-carrying ``sites`` (S, 3)
        (each must be solid). A box outside the room is a ``ValueError`` naming the field."""
        s = check_shape(shape)
        grid = Grid((0, 0, 0), s)
        a = _array_from_boxes(grid, _box_array(solid, "solid"), "solid")
        sites_b = _box_array(sites, "sites")
        c = _array_from_boxes(grid, sites_b, "sites")
        not_solid = ~a[sites_b[:, 0], sites_b[:, 1], sites_b[:, 2]]
        if not_solid.any():
            n = int(np.nonzero(not_solid)[0][0])
            raise ValueError(f"sites[{n}]: box {sites_b[n].tolist()} carries sites but is not "
                             f"in solid")
        return cls(s, a, c, name)

    @classmethod
    def from_bits(cls, shape: object, solid_bits: str, sites_bits: str | None = None,
                  name: str = "") -> Room:
        """A room from hex bitsets over the room grid (DESIGN.md layout, lo = (0, 0, 0));
        ``sites_bits`` None means no site."""
        s = check_shape(shape)
        grid = Grid((0, 0, 0), s)
        solid = _array_from_words(grid, grid.words_from_hex(solid_bits, "solid"))
        if sites_bits is None:
            carrying = np.zeros(s, dtype=np.bool_)
        else:
            carrying = _array_from_words(grid, grid.words_from_hex(sites_bits, "sites"))
        return cls(s, solid, carrying, name)

    @classmethod
    def from_json(cls, data: object) -> Room:
        """A room from its JSON object (the file format, or the HTTP ``room`` object).

        ``solid`` and ``sites`` are each a box list or a hex bitset; ``sites`` may be left
        out (no site). Errors name the field."""
        if not isinstance(data, Mapping):
            raise ValueError(f"room: expected a JSON object, got {type(data).__name__}")
        extra = sorted(set(data) - _JSON_KEYS)
        if extra:
            raise ValueError(f"room: unknown fields {extra}; expected {sorted(_JSON_KEYS)}")
        if "format" in data and data["format"] != ROOM_FORMAT:
            raise ValueError(f"format: expected {ROOM_FORMAT!r}, got {data['format']!r}")
        if "version" in data and data["version"] != ROOM_VERSION:
            raise ValueError(f"version: expected {ROOM_VERSION}, got {data['version']!r}")
        name = data.get("name", "")
        if not isinstance(name, str):
            raise ValueError(f"name: expected a string, got {type(name).__name__}")
        if "shape" not in data:
            raise ValueError("shape: missing; expected [nx, ny, nz]")
        if "solid" not in data:
            raise ValueError("solid: missing; expected a list of [i, j, k] boxes or a hex "
                             "bitset")
        s = check_shape(data["shape"])
        grid = Grid((0, 0, 0), s)
        arrays = []
        for key in ("solid", "sites"):
            value = data.get(key, [])
            if isinstance(value, str):
                arrays.append(_array_from_words(grid, grid.words_from_hex(value, key)))
            else:
                arrays.append(_array_from_boxes(grid, _box_array(value, key), key))
        solid, carrying = arrays
        if (carrying & ~solid).any():
            bad = np.argwhere(carrying & ~solid)[0].tolist()
            raise ValueError(f"sites: box {bad} carries sites but is not in solid")
        return cls(s, solid, carrying, name)

    def to_json(self, bits: bool = False) -> dict[str, Any]:
        """The JSON object of the file format (box lists, or hex bitsets with ``bits``)."""
        out: dict[str, Any] = {"format": ROOM_FORMAT, "version": ROOM_VERSION,
                               "name": self.name, "shape": list(self.shape)}
        if bits:
            out["solid"] = self.grid.hex_from_words(self.solid_words())
            out["sites"] = self.grid.hex_from_words(self.site_words())
        else:
            out["solid"] = self.solid_boxes().tolist()
            out["sites"] = self.site_carrying_boxes().tolist()
        return out

    # --- queries -------------------------------------------------------------------

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Room):
            return NotImplemented
        return (self.shape == other.shape and self.name == other.name
                and bool(np.array_equal(self.solid, other.solid))
                and bool(np.array_equal(self.site_carrying, other.site_carrying)))

    def __hash__(self) -> int:
        return self._hash

    @cached_property
    def _hash(self) -> int:
        return hash((self.shape, self.name, self.solid.tobytes(), self.site_carrying.tobytes()))

    @property
    def grid(self) -> Grid:
        """The room grid (lo = (0, 0, 0)) for bitsets."""
        return Grid((0, 0, 0), self.shape)

    @property
    def n_boxes(self) -> int:
        """Number of boxes of the room."""
        return self.shape[0] * self.shape[1] * self.shape[2]

    def contains(self, boxes: npt.ArrayLike) -> BoolArray:
        """Whether each box (M, 3) lies in the room, shape (M,)."""
        b = np.asarray(boxes, dtype=np.int64).reshape(-1, 3)
        return np.asarray(((b >= 0) & (b < np.asarray(self.shape))).all(axis=1), dtype=np.bool_)

    def is_solid(self, boxes: npt.ArrayLike) -> BoolArray:
        """Whether each box (M, 3) is solid, shape (M,); every box outside the room is."""
        b = np.asarray(boxes, dtype=np.int64).reshape(-1, 3)
        inside = self.contains(b)
        out = np.ones(len(b), dtype=np.bool_)
        bi = b[inside]
        out[inside] = self.solid[bi[:, 0], bi[:, 1], bi[:, 2]]
        return out

    def carries_sites(self, boxes: npt.ArrayLike) -> BoolArray:
        """Whether each box (M, 3) is a site-carrying solid box, shape (M,); boxes outside
        the room carry none."""
        b = np.asarray(boxes, dtype=np.int64).reshape(-1, 3)
        inside = self.contains(b)
        out = np.zeros(len(b), dtype=np.bool_)
        bi = b[inside]
        out[inside] = self.site_carrying[bi[:, 0], bi[:, 1], bi[:, 2]]
        return out

    def solid_boxes(self) -> IntArray:
        """The solid boxes, shape (M, 3), in bit order (i fastest)."""
        return _boxes_in_bit_order(self.solid)

    def site_carrying_boxes(self) -> IntArray:
        """The site-carrying solid boxes, shape (S, 3), in bit order."""
        return _boxes_in_bit_order(self.site_carrying)

    def free_boxes(self) -> IntArray:
        """The free boxes, shape (F, 3), in bit order."""
        return _boxes_in_bit_order(~self.solid)

    def solid_words(self) -> U64:
        """The solid boxes as a bitset over the room grid, shape (n_words,) uint64."""
        return _words_from_array(self.grid, self.solid)

    def site_words(self) -> U64:
        """The site-carrying boxes as a bitset over the room grid."""
        return _words_from_array(self.grid, self.site_carrying)

    @cached_property
    def _site_array(self) -> IntArray:
        free = ~self.solid
        padded = np.zeros(tuple(n + 2 for n in self.shape), dtype=np.bool_)
        padded[1:-1, 1:-1, 1:-1] = self.site_carrying
        nx, ny, nz = self.shape
        parts = []
        for side in SIDES:
            dx, dy, dz = (int(v) for v in side)
            neighbour = padded[1 + dx:1 + dx + nx, 1 + dy:1 + dy + ny, 1 + dz:1 + dz + nz]
            b = np.argwhere(free & neighbour)
            parts.append(np.concatenate([b, np.broadcast_to(side, b.shape)], axis=1))
        s = np.concatenate(parts).astype(np.int64)
        order = np.lexsort(s.T[::-1])
        return _frozen(s[order])

    def sites(self) -> IntArray:
        """Every site as (i, j, k, sx, sy, sz), shape (S, 6), sorted: the free box (i, j, k)
        and the side (sx, sy, sz) pointing at a site-carrying solid box."""
        return self._site_array

    @property
    def n_sites(self) -> int:
        """Number of sites (faces with a plate next to a free box)."""
        return len(self._site_array)

    def is_site(self, site: npt.ArrayLike) -> bool:
        """Whether ``(i, j, k, sx, sy, sz[, r])`` is a site of the room (any roll)."""
        s = np.asarray(site)
        if s.shape not in ((6,), (7,)) or not np.all(np.isfinite(s.astype(np.float64))):
            return False
        if not np.array_equal(s, np.rint(s)):
            return False
        v = s.astype(np.int64)
        side = v[3:6]
        if np.abs(side).sum() != 1:
            return False
        box, solid_box = v[:3], v[:3] + side
        return bool(self.contains(box)[0] and not self.is_solid(box)[0]
                    and self.carries_sites(solid_box)[0])

    def describe(self) -> dict[str, Any]:
        """A summary: shape, boxes, solid, free, site-carrying boxes and sites."""
        return {"name": self.name, "shape": list(self.shape), "boxes": self.n_boxes,
                "solid": int(self.solid.sum()), "free": int((~self.solid).sum()),
                "site_carrying": int(self.site_carrying.sum()), "sites": self.n_sites}


def _boxes_in_bit_order(mask: BoolArray) -> IntArray:
    flat = np.nonzero(mask.ravel(order="F"))[0]
    nx, ny, _ = mask.shape
    return np.stack([flat % nx, (flat // nx) % ny, flat // (nx * ny)], axis=1).astype(np.int64)


def _array_from_words(grid: Grid, words: U64) -> BoolArray:
    bits = np.unpackbits(np.ascontiguousarray(words).view(np.uint8), bitorder="little")
    return bits[: grid.n_bits].astype(np.bool_).reshape(grid.shape, order="F")


def _array_from_boxes(grid: Grid, boxes: IntArray, name: str) -> BoolArray:
    inside = grid.contains(boxes)
    if not inside.all():
        n = int(np.nonzero(~inside)[0][0])
        raise ValueError(f"{name}[{n}]: box {boxes[n].tolist()} is outside the room "
                         f"[0, 0, 0]..{list(grid.hi)}")
    a = np.zeros(grid.shape, dtype=np.bool_)
    a[boxes[:, 0], boxes[:, 1], boxes[:, 2]] = True
    return a


def _words_from_array(grid: Grid, mask: BoolArray) -> U64:
    bits = np.zeros(grid.n_words * 64, dtype=np.uint8)
    bits[: grid.n_bits] = mask.ravel(order="F")
    return np.packbits(bits, bitorder="little").view(np.uint64).copy()
