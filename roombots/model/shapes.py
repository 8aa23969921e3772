"""Shape positions: every S joint at k·2π/3, every M joint at k·π/2.

3^4 · 4^2 = 1296 joint vectors per connection type, each named by the kind of
its pattern of element boxes (I, L, S, 3dS, U) and the boxes themselves.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from roombots import model
from roombots.model.constants import BoolArray, Connection, FloatArray, IntArray
from roombots.model.kinematics import forward_kinematics

SHAPE_KINDS = ("I", "L", "S", "3dS", "U")


def shape_positions_move() -> IntArray:
    """The 1296 shape positions in move units, shape (1296, 6), in a fixed order."""
    axes = [model.S_SHAPE_STEPS if s else model.M_SHAPE_STEPS for s in model.IS_S_JOINT]
    return np.array(list(itertools.product(*axes)), dtype=np.int64)


def kind_from_element_boxes(boxes: IntArray) -> str:
    """Basic shape kind of four element boxes, shape (4, 3).

    Returns one of I, L, S, 3dS, U, or ``"overlap"`` when two elements share a
    box (or two consecutive elements are not face neighbours).
    """
    b = np.asarray(boxes, dtype=np.int64)
    if len({tuple(x) for x in b.tolist()}) < 4:
        return "overlap"
    d = np.diff(b, axis=0)
    if not np.all(np.abs(d).sum(axis=1) == 1):
        return "overlap"
    d1, d2, d3 = (tuple(x) for x in d.tolist())
    if d1 == d2 == d3:
        return "I"
    if d1 == d2 or d2 == d3:
        return "L"
    if d3 == d1:
        return "S"
    if d3 == tuple(-x for x in d1):
        return "U"
    return "3dS"


def shape_name(kind: str, boxes: IntArray) -> str:
    """Name of a shape: its kind and the boxes of its four elements, e.g. ``U (0,0,0) ...``."""
    cells = " ".join("({},{},{})".format(*map(int, box)) for box in boxes)
    return f"{kind} {cells}"


@dataclass(frozen=True)
class ShapeTable:
    """The shape positions of one connection type.

    Attributes:
        connection: the connection type.
        q_move: joint vectors in move units, shape (1296, 6).
        q_rad: joint vectors in radians, shape (1296, 6).
        element_boxes: box of each element, shape (1296, 4, 3).
        end_position: end connector position (m), shape (1296, 3).
        kinds: basic shape kind of each position (``"overlap"`` if invalid).
        names: kind followed by the element boxes.
        overlapping: whether two elements share a box, shape (1296,).
    """

    connection: Connection
    q_move: IntArray
    q_rad: FloatArray
    element_boxes: IntArray
    end_position: FloatArray
    kinds: tuple[str, ...]
    names: tuple[str, ...]
    overlapping: BoolArray

    def __len__(self) -> int:
        return len(self.q_move)

    def index_of(self, q_move: object) -> int | None:
        """Index of the shape position with these move units, or ``None``.

        Equivalent joint values (S at k and k±3, M at k and k±4) are the same
        position.
        """
        arr = np.asarray(q_move, dtype=np.float64)
        if arr.shape != (6,):
            raise ValueError(f"q_move: expected shape (6,), got {arr.shape}")
        k = np.rint(arr)
        if np.abs(arr - k).max() > 1e-6:
            return None
        period = np.where(model.IS_S_JOINT, 3, 4)
        low = np.where(model.IS_S_JOINT, -1, -1)
        canon = (k - low) % period + low
        hits = np.nonzero((self.q_move == canon).all(axis=1))[0]
        return int(hits[0]) if len(hits) else None


@lru_cache(maxsize=8)
def shape_table(connection: Connection | str) -> ShapeTable:
    """All 1296 shape positions of a connection type (cached)."""
    conn = Connection.parse(connection)
    q_move = shape_positions_move()
    q_rad = model.rad_from_move(q_move)
    fk = forward_kinematics(q_rad, conn)
    boxes = fk.element_boxes
    kinds = tuple(kind_from_element_boxes(b) for b in boxes)
    names = tuple(shape_name(k, b) for k, b in zip(kinds, boxes, strict=True))
    overlapping = np.array([k == "overlap" for k in kinds])
    return ShapeTable(
        connection=conn,
        q_move=q_move,
        q_rad=q_rad,
        element_boxes=boxes,
        end_position=fk.end_position_root,
        kinds=kinds,
        names=names,
        overlapping=overlapping,
    )
