"""The milestone roadmap: milestones, directed neighbour edges and their clouds as bitsets.

This is the input of the path planners (:mod:`roombots.planning.planner`). The database's
read side (``db/store.py``, ``Store.roadmap(connection)``) builds one from the
stored edges; tests and benchmarks can build one from :func:`roombots.clouds.api.compute_clouds`
with :func:`roadmap_from_clouds`.

Milestones are numbered 0..M-1 by their row in the milestone arrays; an edge
``e`` is the move from milestone ``src[e]`` to ``dst[e]`` (directed: the cloud of
i -> j need not equal the cloud of j -> i under the servo law, so a two-way
neighbour relation stores two edges).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING, NewType

import numpy as np
import numpy.typing as npt

from roombots.model.constants import BoolArray, Connection, FloatArray, IntArray
from roombots.model.grid import U64, Grid

if TYPE_CHECKING:
    from roombots.clouds.api import Cloud

Row = NewType("Row", int)
"""A row of a :class:`Roadmap` (0..M-1): where a milestone sits in *this* roadmap's arrays.
Planners, ``src``/``dst`` and :class:`~roombots.planning.planner.PathResult` paths count rows."""

MilestoneId = NewType("MilestoneId", int)
"""A milestone's id in the database: stable across rebuilds of the same parameters, and what
the HTTP API shows. It equals the row only by accident (a roadmap over a subset or a
reordering of the milestones has other rows); :class:`~roombots.planning.lookup.MilestoneIndex`
converts between the two."""


@dataclass(frozen=True, eq=False)
class Roadmap:
    """Milestones and directed edges of one connection type.

    Attributes:
        connection: the connection type.
        grid: the grid the bitsets are over.
        q_rad: milestone joint vectors (rad), shape (M, 6).
        end_position: end connector position of each milestone (m), shape (M, 3).
        element_boxes: grid box of each element of each milestone, shape (M, 4, 3).
        src: first milestone of each edge, shape (E,) int64.
        dst: second milestone of each edge, shape (E,) int64.
        duration: duration of each edge's move (s), shape (E,).
        cloud_size: number of boxes of each edge's cloud, shape (E,).
        words: each edge's cloud as a bitset over ``grid``, shape (E, W) uint64,
            ``W = grid.n_words``.
        eetl: end-effector trajectory length of each edge (m), shape (E,), or ``None``.
        self_collides: whether each edge's move self-collides, shape (E,), or ``None``
            (none does); the planners never use such an edge.
    """

    connection: Connection
    grid: Grid
    q_rad: FloatArray
    end_position: FloatArray
    element_boxes: IntArray
    src: IntArray
    dst: IntArray
    duration: FloatArray
    cloud_size: IntArray
    words: U64
    eetl: FloatArray | None = None
    self_collides: BoolArray | None = None

    def __post_init__(self) -> None:
        m = len(self.q_rad)
        e = len(self.src)
        checks: list[tuple[str, tuple[int, ...], tuple[int, ...]]] = [
            ("q_rad", (m, 6), np.shape(self.q_rad)),
            ("end_position", (m, 3), np.shape(self.end_position)),
            ("element_boxes", (m, 4, 3), np.shape(self.element_boxes)),
            ("src", (e,), np.shape(self.src)),
            ("dst", (e,), np.shape(self.dst)),
            ("duration", (e,), np.shape(self.duration)),
            ("cloud_size", (e,), np.shape(self.cloud_size)),
            ("words", (e, self.grid.n_words), np.shape(self.words)),
        ]
        if self.eetl is not None:
            checks.append(("eetl", (e,), np.shape(self.eetl)))
        if self.self_collides is not None:
            checks.append(("self_collides", (e,), np.shape(self.self_collides)))
        for name, expected, got in checks:
            if tuple(got) != expected:
                raise ValueError(f"{name}: expected shape {expected}, got {tuple(got)}")
        if np.asarray(self.words).dtype != np.uint64:
            raise ValueError(f"words: expected dtype uint64, got {np.asarray(self.words).dtype}")
        if e and (min(int(np.min(self.src)), int(np.min(self.dst))) < 0
                  or max(int(np.max(self.src)), int(np.max(self.dst))) >= m):
            raise ValueError(f"src, dst: expected milestone ids in 0..{m - 1}")

    @property
    def n_milestones(self) -> int:
        """Number of milestones M."""
        return len(self.q_rad)

    @property
    def n_edges(self) -> int:
        """Number of directed edges E."""
        return len(self.src)

    @cached_property
    def out_offsets(self) -> IntArray:
        """CSR row offsets of the edges by source, shape (M + 1,): the edges leaving
        milestone i are ``out_edges[out_offsets[i]:out_offsets[i + 1]]``."""
        counts = np.bincount(self.src, minlength=self.n_milestones)
        return np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)

    @cached_property
    def out_edges(self) -> IntArray:
        """Edge ids sorted by source (stable), shape (E,)."""
        return np.argsort(self.src, kind="stable").astype(np.int64)

    @cached_property
    def element_words(self) -> U64:
        """Each milestone's element boxes as a bitset over ``grid``, shape (M, W).

        A box outside the grid cannot meet an occupancy over the grid and is left out."""
        out = np.zeros((self.n_milestones, self.grid.n_words), dtype=np.uint64)
        boxes = np.asarray(self.element_boxes, dtype=np.int64).reshape(-1, 3)
        inside = self.grid.contains(boxes)
        rows = np.repeat(np.arange(self.n_milestones), 4)[inside]
        idx = self.grid.bit_index(boxes[inside])
        bits = np.left_shift(np.uint64(1), (idx % 64).astype(np.uint64))
        np.bitwise_or.at(out, (rows, idx // 64), bits)
        return out

    def edge_between(self, i: int, j: int) -> int | None:
        """Id of the edge i -> j, or ``None``."""
        lo, hi = int(self.out_offsets[i]), int(self.out_offsets[i + 1])
        cand = self.out_edges[lo:hi]
        hit = cand[self.dst[cand] == j]
        return int(hit[0]) if len(hit) else None


def roadmap_from_clouds(
    connection: Connection | str,
    grid: Grid,
    q_rad: npt.ArrayLike,
    src: npt.ArrayLike,
    dst: npt.ArrayLike,
    clouds: Sequence[Cloud],
    element_boxes: npt.ArrayLike | None = None,
    end_position: npt.ArrayLike | None = None,
) -> Roadmap:
    """A roadmap from milestones (M, 6) rad, edges (E,) and each edge's cloud (E clouds).

    ``element_boxes`` (M, 4, 3) and ``end_position`` (M, 3) are computed by forward
    kinematics when not given."""
    from roombots.model.kinematics import forward_kinematics

    conn = Connection.parse(connection)
    q = np.asarray(q_rad, dtype=np.float64)
    if element_boxes is None or end_position is None:
        fk = forward_kinematics(q, conn)
        element_boxes = fk.element_boxes if element_boxes is None else element_boxes
        end_position = fk.end_position_root if end_position is None else end_position
    s = np.asarray(src, dtype=np.int64)
    if len(clouds) != len(s):
        raise ValueError(f"clouds: expected one per edge ({len(s)}), got {len(clouds)}")
    words = np.zeros((len(s), grid.n_words), dtype=np.uint64)
    for k, c in enumerate(clouds):
        words[k] = c.words(grid)
    return Roadmap(
        connection=conn,
        grid=grid,
        q_rad=q,
        end_position=np.asarray(end_position, dtype=np.float64),
        element_boxes=np.asarray(element_boxes, dtype=np.int64),
        src=s,
        dst=np.asarray(dst, dtype=np.int64),
        duration=np.array([c.duration_s for c in clouds], dtype=np.float64),
        cloud_size=np.array([c.size for c in clouds], dtype=np.int64),
        words=words,
        self_collides=np.array([c.self_collision is not None for c in clouds], dtype=bool),
    )


__all__ = ["MilestoneId", "Roadmap", "Row", "roadmap_from_clouds"]
