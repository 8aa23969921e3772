"""Milestones and their neighbour relation (report 4.5.3), and the symmetries of their moves.

Milestones are the valid shape positions of a connection type (rows of
:func:`roombots.model.shapes.shape_table` whose elements do not overlap). Two milestones
``i`` and ``j`` are **neighbours** when

- every joint changes by at most ``max_joint_change``, measured on the difference
  wrapped to (-π, π] (the move between them turns each joint by that wrapped
  difference), and
- the end connector moves by at most ``max_end_displacement`` between the two
  positions (straight-line distance of the end connector positions).

The relation is symmetric; each direction is its own move (its own edge).

Symmetries of a move's cloud, used by the database builder to compute each distinct
cloud once (proved in ``tests/roombots/planning/test_milestones.py`` against
:func:`roombots.clouds.api.compute_clouds`):

- **joint 0**: turning joint 0 by +2π/3 turns everything after the root's lower half
  about the root-frame diagonal (1, 1, 1) through the origin, and that half is itself
  symmetric under the turn; the rotation maps box (i, j, k) to (k, i, j). So the cloud of
  a move that starts at joint 0 = u·2π/3 is the cloud of the same move started at
  joint 0 = 0 with every box mapped ``u`` times (:func:`rotate_boxes`).
- **joint 5, start value**: joint 5 turns module 1's last half-element about its own
  diagonal, and a half-element is symmetric under turns of 2π/3 about it: the start
  value of joint 5 (a multiple of 2π/3) does not change the swept solid. Its
  *increment* does: the half-element is not a solid of revolution, and while it turns
  its three rounded caps sweep into the boxes beyond its faces. So the canonical key
  keeps the joint-5 increment.

- **mirror**: the reflection ``Q`` of an element's frame that swaps its local Y and Z
  axes maps every half-element onto itself, keeps the diagonal and the long axis, and
  reverses every rotation about them. Conjugating the whole chain by it negates every
  joint and the connection roll, so connection ``SRS`` with joints ``q`` and ``SRZ`` with
  ``-q`` are mirror images (``PAR`` and ``PER`` are their own mirrors), through the root frame
  reflection that swaps x and y: box (i, j, k) -> (j, i, k) (:func:`mirror_boxes`). The
  servo law is odd, so the mirrored move is the move with negated start and increments.

The canonical key of a move from a shape position with increments ``dq`` (move units)
is ``(q1, q2, q3, q4, dq0, dq1, dq2, dq3, dq4, dq5)`` in move units.
:func:`representative_keys` picks one of a key and its mirror to compute.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from roombots import model
from roombots.model.constants import BoolArray, Connection, FloatArray, IntArray
from roombots.model.shapes import ShapeTable


@dataclass(frozen=True)
class NeighbourSettings:
    """Thresholds of the neighbour relation.

    The report (4.5.3) used 120° and 16 cm. With 16 cm, every neighbour move out of (and
    into) 12 U positions of SRS and SRZ and 24 of PER self-collides (the end element lies
    flush against the root element and any motion sweeps a rounded cap into it), so they
    are isolated once self-colliding moves are dropped; their nearest free moves displace
    the end connector by 17.4 cm. The default 18 cm keeps every roadmap connected
    (docs/database.md, "Neighbours")."""

    max_joint_change: float = 2.0 * math.pi / 3.0
    """Largest change of any joint (rad), on the difference wrapped to (-π, π]."""
    max_end_displacement: float = 0.18
    """Largest displacement of the end connector between the two positions (m)."""
    slack: float = 1e-9
    """Rounding allowance added to both thresholds (rad, m)."""

    def __post_init__(self) -> None:
        if not 0.0 < self.max_joint_change <= math.pi:
            raise ValueError(
                f"max_joint_change: expected 0 < value <= π rad, got {self.max_joint_change}"
            )
        if not self.max_end_displacement >= 0.0:
            raise ValueError(
                f"max_end_displacement: expected >= 0 m, got {self.max_end_displacement}"
            )
        if not self.slack >= 0.0:
            raise ValueError(f"slack: expected >= 0, got {self.slack}")

    def key(self) -> dict[str, float]:
        """The thresholds as a JSON-able dict (for the database's meta)."""
        return {"max_joint_change": self.max_joint_change,
                "max_end_displacement": self.max_end_displacement, "slack": self.slack}


DEFAULT_NEIGHBOURS = NeighbourSettings()


def milestone_ids(table: ShapeTable) -> IntArray:
    """Rows of the shape table that are valid milestones (no two elements in one box), (M,)."""
    return np.nonzero(~np.asarray(table.overlapping, dtype=bool))[0].astype(np.int64)


def wrapped_increments(q_from: npt.ArrayLike, q_to: npt.ArrayLike) -> FloatArray:
    """Joint increments of the moves q_from -> q_to wrapped to (-π, π], shape (N, 6) rad."""
    a = np.asarray(q_from, dtype=np.float64)
    b = np.asarray(q_to, dtype=np.float64)
    return model.wrap_angle(b - a)


def neighbour_pairs(
    table: ShapeTable,
    settings: NeighbourSettings = DEFAULT_NEIGHBOURS,
    sources: npt.ArrayLike | None = None,
) -> tuple[IntArray, IntArray]:
    """Directed neighbour pairs among the valid shape positions of ``table``.

    Args:
        table: the shape positions of one connection type.
        settings: the thresholds.
        sources: optional subset of source rows (shape table indices); default all valid.

    Returns:
        ``(src, dst)``, each shape (E,) int64 of shape-table rows, sorted by (src, dst);
        both directions of every pair are present (when both ends are sources), never
        ``i -> i``.
    """
    valid = milestone_ids(table)
    if sources is None:
        src_rows = valid
    else:
        src_rows = np.unique(np.asarray(sources, dtype=np.int64))
        if len(src_rows) and (src_rows.min() < 0 or src_rows.max() >= len(table)):
            raise ValueError(f"sources: expected shape-table rows in 0..{len(table) - 1}")
        src_rows = np.intersect1d(src_rows, valid)
    q = np.asarray(table.q_rad, dtype=np.float64)
    end = np.asarray(table.end_position, dtype=np.float64)
    out_src: list[IntArray] = []
    out_dst: list[IntArray] = []
    block = 256
    for lo in range(0, len(src_rows), block):
        rows = src_rows[lo: lo + block]
        dq = np.abs(model.wrap_angle(q[valid][None, :, :] - q[rows][:, None, :])).max(axis=2)
        de = np.linalg.norm(end[valid][None, :, :] - end[rows][:, None, :], axis=2)
        ok = (dq <= settings.max_joint_change + settings.slack) & (
            de <= settings.max_end_displacement + settings.slack
        )
        ok &= valid[None, :] != rows[:, None]
        r, c = np.nonzero(ok)
        out_src.append(rows[r])
        out_dst.append(valid[c])
    if not out_src:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    return np.concatenate(out_src), np.concatenate(out_dst)


def neighbour_counts(
    table: ShapeTable, settings: NeighbourSettings = DEFAULT_NEIGHBOURS
) -> IntArray:
    """Number of neighbours of every shape position, shape (1296,) (0 for invalid rows)."""
    src, _ = neighbour_pairs(table, settings)
    return np.bincount(src, minlength=len(table)).astype(np.int64)


# --- symmetries of move clouds -------------------------------------------------------------

def rotate_boxes(boxes: npt.ArrayLike, turns: int) -> IntArray:
    """Boxes (M, 3) turned ``turns`` times by +2π/3 about the root-frame diagonal (1, 1, 1).

    One turn maps box (i, j, k) to (k, i, j): the effect on a cloud of adding 2π/3 to
    joint 0 at both ends of a move.
    """
    b = np.asarray(boxes, dtype=np.int64).reshape(-1, 3)
    t = int(turns) % 3
    if t == 0:
        return b.copy()
    if t == 1:
        return b[:, [2, 0, 1]]
    return b[:, [1, 2, 0]]


MIRROR_CONNECTION: dict[Connection, Connection] = {
    Connection.SRS: Connection.SRZ, Connection.SRZ: Connection.SRS,
    Connection.PAR: Connection.PAR, Connection.PER: Connection.PER,
}
"""The connection type whose moves are the mirror images of a type's moves."""


def mirror_boxes(boxes: npt.ArrayLike) -> IntArray:
    """Boxes (M, 3) reflected through the plane x = y: (i, j, k) -> (j, i, k)."""
    b = np.asarray(boxes, dtype=np.int64).reshape(-1, 3)
    return b[:, [1, 0, 2]]


def mirror_keys(keys: npt.ArrayLike) -> IntArray:
    """Keys (K, 10) of the mirrored moves: start and increments negated, M starts kept in
    -1..2 (a start of -2 M units is the same pose as +2)."""
    k = -np.asarray(keys, dtype=np.int64).reshape(-1, 10)
    for col in (0, 3):  # start joints 1 and 4 are M joints
        k[:, col] = np.where(k[:, col] == -2, 2, k[:, col])
    return k


def representative_keys(
    connection: Connection | str, keys: npt.ArrayLike
) -> tuple[Connection, IntArray, BoolArray]:
    """The move whose cloud is computed for each key (K, 10) of ``connection``.

    ``SRS`` keys are their own representatives; ``SRZ`` keys are represented by their
    mirrors in ``SRS``; for ``PAR`` and ``PER`` the lexicographically smaller of a key and
    its mirror. Returns the connection of the representatives, their keys (K, 10) and
    whether each is the mirror (K,): then the cloud is ``mirror_boxes`` of its cloud."""
    conn = Connection.parse(connection)
    k = np.asarray(keys, dtype=np.int64).reshape(-1, 10)
    m = mirror_keys(k)
    if conn is Connection.SRS:
        return conn, k.copy(), np.zeros(len(k), dtype=bool)
    if conn is Connection.SRZ:
        return Connection.SRS, m, np.ones(len(k), dtype=bool)
    # PAR, PER: first differing column decides which of k and m is smaller.
    diff = m != k
    first = np.argmax(diff, axis=1)
    rows = np.arange(len(k))
    use_mirror = diff.any(axis=1) & (m[rows, first] < k[rows, first])
    return conn, np.where(use_mirror[:, None], m, k), use_mirror


def move_increments_units(table: ShapeTable, src: npt.ArrayLike, dst: npt.ArrayLike) -> IntArray:
    """Wrapped increments of the moves src -> dst in move units, shape (E, 6) int64."""
    s = np.asarray(src, dtype=np.int64)
    d = np.asarray(dst, dtype=np.int64)
    dq = wrapped_increments(table.q_rad[s], table.q_rad[d])
    units = model.move_from_rad(dq)
    out = np.rint(units).astype(np.int64)
    if len(out) and np.abs(units - out).max() > 1e-6:
        raise ValueError("src, dst: expected shape positions (whole move units)")
    return out


def canonical_keys(
    table: ShapeTable, src: npt.ArrayLike, dst: npt.ArrayLike
) -> tuple[IntArray, IntArray]:
    """Canonical cloud keys of the moves src -> dst and the turns that map them back.

    Returns:
        ``keys`` shape (E, 10) int64: joints 1..4 of the start and the wrapped increments
        of joints 0..5, in move units; and ``turns`` shape (E,): joint 0 of the start in
        move units (-1, 0, 1). The cloud of edge e is
        ``rotate_boxes(cloud(move_from_key(keys[e])), turns[e])``.
    """
    s = np.asarray(src, dtype=np.int64)
    start = np.asarray(table.q_move, dtype=np.int64)[s]
    dq = move_increments_units(table, s, dst)
    keys = np.concatenate([start[:, 1:5], dq], axis=1)
    return keys, start[:, 0].copy()


def moves_from_keys(keys: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
    """The canonical moves of keys (K, 10): start and target joint vectors (rad), (K, 6) each.

    The canonical start has joints 0 and 5 at 0; the target is start + increments.
    """
    k = np.asarray(keys, dtype=np.int64).reshape(-1, 10)
    start = np.zeros((len(k), 6), dtype=np.float64)
    start[:, 1:5] = k[:, :4]
    q_from = model.rad_from_move(start)
    q_to = q_from + model.rad_from_move(k[:, 4:].astype(np.float64))
    return q_from, q_to


__all__ = [
    "DEFAULT_NEIGHBOURS",
    "MIRROR_CONNECTION",
    "NeighbourSettings",
    "canonical_keys",
    "milestone_ids",
    "mirror_boxes",
    "mirror_keys",
    "move_increments_units",
    "moves_from_keys",
    "neighbour_counts",
    "neighbour_pairs",
    "representative_keys",
    "rotate_boxes",
    "wrapped_increments",
]
