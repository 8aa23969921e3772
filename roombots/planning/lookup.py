"""Milestone ids, rows and names, and looking a milestone up by joint vector, id or name.

A roadmap counts its milestones by :data:`~roombots.planning.roadmap.Row`; the database and
the HTTP API name them by :data:`~roombots.planning.roadmap.MilestoneId`. A
:class:`MilestoneIndex` holds both for one roadmap (the id of each row, in any order: a
roadmap over a subset or a reordering of the milestones has ids that are not its rows) and
answers every lookup the planners and the server need, each hashed once when the index is
built:

- by joint vector (:meth:`MilestoneIndex.row_of_q`): equal modulo 2π to ``MATCH_TOLERANCE``;
- by id (:meth:`MilestoneIndex.row_of_id`);
- by name (:meth:`MilestoneIndex.row_of_name`): every milestone has a **unique name**, its
  basic shape kind and its joint vector in move units, ``"U/0,0,1,1,0,0"``; its shape family
  name (``"U (0,0,0) (0,0,1) (1,0,1) (1,0,0)"``, the pattern of element boxes, shared by many
  milestones) is kept apart and names a milestone only when exactly one has it.
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from roombots import model
from roombots.model.constants import FloatArray, IntArray
from roombots.planning.roadmap import MilestoneId, Roadmap, Row

MATCH_TOLERANCE = 1e-6
"""Two joint vectors name the same milestone when they agree to this (rad) modulo 2π."""

MEMO_SIZE = 1 << 16
"""Joint vectors whose :meth:`MilestoneIndex.row_of_q` answer an index keeps (then it
starts again): bounds the memory that clients' vectors can take (~10 MB)."""

KEY_STEP = 1e-4
"""Quantum (rad) of :func:`angle_key`."""
_KEY_PERIOD = round(2 * np.pi / KEY_STEP)
_TWO_PI = 2 * math.pi


def angle_key(q_rad: FloatArray) -> tuple[int, ...]:
    """A hashable key of a joint vector (6,) modulo 2π: equal positions (to well below
    ``KEY_STEP``) get equal keys, except for values within rounding of a bin edge, which
    :meth:`MilestoneIndex.row_of_q` catches with its exact fallback."""
    k = np.rint(np.mod(q_rad, 2 * np.pi) / KEY_STEP).astype(np.int64) % _KEY_PERIOD
    return tuple(k.tolist())


def joint_pattern(q_rad: FloatArray) -> str:
    """A joint vector (6,) in move units as ``"0,0,1,1,0,0"`` (6 significant digits)."""
    mv = model.move_from_rad(np.asarray(q_rad, dtype=np.float64))
    return ",".join(f"{round(float(v), 6) + 0.0:g}" for v in mv)


def unique_names(q_rad: FloatArray, kinds: Sequence[str], ids: IntArray) -> tuple[str, ...]:
    """The unique name of each milestone, ``kind/joint pattern`` (M,); should two milestones
    ever share one (not with shape positions), each of them gets ``#id`` appended."""
    base = [f"{k}/{joint_pattern(q)}" for k, q in zip(kinds, q_rad, strict=True)]
    seen: dict[str, int] = {}
    for b in base:
        seen[b] = seen.get(b, 0) + 1
    return tuple(b if seen[b] == 1 else f"{b}#{int(i)}"
                 for b, i in zip(base, ids.tolist(), strict=True))


@dataclass(frozen=True, eq=False)
class MilestoneIndex:
    """Ids, names and joint vectors of a roadmap's rows, with the lookups between them.

    Attributes:
        q_rad: joint vector of each row (rad), shape (M, 6).
        ids: milestone id of each row, shape (M,) int64, all different.
        names: unique name of each row (see the module docstring), M of them.
        shapes: shape family name of each row (may repeat), M of them.
        kinds: basic shape kind of each row (I, L, S, 3dS, U, or ``"?"``), M of them.
    """

    q_rad: FloatArray
    ids: IntArray
    names: tuple[str, ...]
    shapes: tuple[str, ...]
    kinds: tuple[str, ...]
    _row_of_id: dict[int, int] = field(repr=False)
    _row_of_key: dict[tuple[int, ...], int] = field(repr=False)
    _row_of_name: dict[str, int] = field(repr=False)
    _rows_of_shape: dict[str, list[int]] = field(repr=False)
    _row_of_bytes: dict[bytes, Row | None] = field(default_factory=dict, repr=False)
    """Answers of :meth:`row_of_q` by the exact bytes of the float64 (6,) vector asked
    (a request's joint vector is asked again and again); at most ``MEMO_SIZE``."""

    @classmethod
    def build(cls, q_rad: npt.ArrayLike, ids: npt.ArrayLike | None = None,
              shapes: Sequence[str] | None = None,
              kinds: Sequence[str] | None = None) -> MilestoneIndex:
        """The index of milestones ``q_rad`` (M, 6) rad with ids ``ids`` (M,) (default: the
        rows), shape family names and kinds (default ``"?"``)."""
        q = np.ascontiguousarray(np.asarray(q_rad, dtype=np.float64))
        if q.ndim != 2 or q.shape[1] != 6:
            raise ValueError(f"q_rad: expected shape (M, 6), got {q.shape}")
        m = len(q)
        mids = np.arange(m, dtype=np.int64) if ids is None else np.asarray(ids, dtype=np.int64)
        if mids.shape != (m,):
            raise ValueError(f"ids: expected shape ({m},), got {mids.shape}")
        if len(np.unique(mids)) != m:
            raise ValueError("ids: expected distinct milestone ids")
        sh = tuple(shapes) if shapes is not None else ("?",) * m
        kd = tuple(kinds) if kinds is not None else ("?",) * m
        for name, got in (("shapes", sh), ("kinds", kd)):
            if len(got) != m:
                raise ValueError(f"{name}: expected {m} names, got {len(got)}")
        names = unique_names(q, kd, mids)
        keys: dict[tuple[int, ...], int] = {}
        for r in range(m):
            keys.setdefault(angle_key(q[r]), r)
        by_shape: dict[str, list[int]] = {}
        for r, s in enumerate(sh):
            by_shape.setdefault(s, []).append(r)
        return cls(q, mids, names, sh, kd, {int(v): r for r, v in enumerate(mids.tolist())},
                   keys, {n: r for r, n in enumerate(names)}, by_shape)

    def __len__(self) -> int:
        return len(self.ids)

    # --- lookups -----------------------------------------------------------------------

    def row_of_q(self, q_rad: FloatArray) -> Row | None:
        """Row of the milestone at ``q_rad`` (6,) (equal modulo 2π), or ``None``."""
        if q_rad.dtype == np.float64 and q_rad.shape == (6,):
            key = q_rad.tobytes()
            memo = self._row_of_bytes
            try:
                return memo[key]
            except KeyError:
                pass
            row = self._row_of_q(q_rad)
            if len(memo) >= MEMO_SIZE:
                memo.clear()
            memo[key] = row
            return row
        return self._row_of_q(q_rad)

    def _row_of_q(self, q_rad: FloatArray) -> Row | None:
        q = q_rad.tolist()
        if len(q) != 6:
            raise ValueError(f"q_rad: expected shape (6,), got {np.shape(q_rad)}")
        # Fast path on Python floats (six values: cheaper than numpy's per-call overhead);
        # the same key as angle_key (float % and round are numpy's mod and rint).
        row = self._row_of_key.get(
            tuple(round((v % _TWO_PI) / KEY_STEP) % _KEY_PERIOD for v in q))
        if row is not None:
            ref = self.q_rad[row].tolist()
            d0 = max(abs((a - b + math.pi) % _TWO_PI - math.pi)
                     for a, b in zip(ref, q, strict=True))
            if d0 <= MATCH_TOLERANCE:
                return Row(row)
        d = np.abs(model.wrap_angle(self.q_rad - np.asarray(q_rad)[None, :])).max(axis=1)
        hits = np.nonzero(d <= MATCH_TOLERANCE)[0]
        return Row(int(hits[0])) if len(hits) else None

    def row_of_id(self, milestone_id: MilestoneId | int) -> Row | None:
        """Row of a milestone id, or ``None``."""
        row = self._row_of_id.get(int(milestone_id))
        return None if row is None else Row(row)

    def id_of(self, row: Row) -> MilestoneId:
        """Milestone id of a row."""
        return MilestoneId(int(self.ids[row]))

    def ids_of(self, rows: npt.ArrayLike) -> list[MilestoneId]:
        """Milestone ids of rows (K,)."""
        return [MilestoneId(v) for v in self.ids[np.asarray(rows, dtype=np.int64)].tolist()]

    def row_of_name(self, name: str, what: str = "name") -> Row | None:
        """Row of a unique milestone name, or of a shape family name that exactly one
        milestone has; ``None`` for an unknown name; a family name that several milestones
        share is a ``ValueError`` naming ``what``."""
        row = self._row_of_name.get(name)
        if row is not None:
            return Row(row)
        rows = self._rows_of_shape.get(name)
        if rows is None:
            return None
        if len(rows) > 1:
            examples = ", ".join(repr(self.names[r]) for r in rows[:3])
            raise ValueError(f"{what}: shape {name!r} is the shape of {len(rows)} milestones; "
                             f"expected a unique milestone name such as {examples}")
        return Row(rows[0])

    def resolve(self, spec: FloatArray | MilestoneId | int | str, what: str,
                shown: str | None = None) -> Row:
        """Row of a milestone given by joint vector (6,) rad, id or name; one that names no
        milestone is a ``ValueError`` naming ``what`` (``shown``: how to print ``spec``)."""
        text = shown if shown is not None else repr(spec)
        row: Row | None
        if isinstance(spec, str):
            row = self.row_of_name(spec, what)
            kind = "milestone name"
        elif isinstance(spec, int | np.integer) and not isinstance(spec, bool):
            row = self.row_of_id(int(spec))
            kind = "milestone id"
        else:
            row = self.row_of_q(np.asarray(spec, dtype=np.float64).reshape(-1))
            kind = "joint vector"
        if row is None:
            lo, hi = (int(self.ids.min()), int(self.ids.max())) if len(self) else (0, -1)
            raise ValueError(f"{what}: the {kind} {text} is not a milestone (ids {lo}..{hi}, "
                             f"names like {self.names[0] if len(self) else '-'!r})")
        return row


_DEFAULT: weakref.WeakKeyDictionary[Roadmap, MilestoneIndex] = weakref.WeakKeyDictionary()


def default_index(roadmap: Roadmap) -> MilestoneIndex:
    """The index of a roadmap whose ids are its rows (built once per roadmap)."""
    idx = _DEFAULT.get(roadmap)
    if idx is None:
        idx = MilestoneIndex.build(roadmap.q_rad)
        _DEFAULT[roadmap] = idx
    return idx


def find_milestone(roadmap: Roadmap, q_rad: npt.ArrayLike) -> Row | None:
    """Row of the milestone at joint vector ``q_rad`` (6,) (equal modulo 2π), or ``None``."""
    q = np.asarray(q_rad, dtype=np.float64)
    if q.shape != (6,):
        raise ValueError(f"q_rad: expected shape (6,), got {q.shape}")
    return default_index(roadmap).row_of_q(q)


__all__ = [
    "KEY_STEP",
    "MATCH_TOLERANCE",
    "MilestoneIndex",
    "angle_key",
    "default_index",
    "find_milestone",
    "joint_pattern",
    "unique_names",
]
