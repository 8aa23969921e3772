"""Reservations of moving clouds in a room shared by several metamodules (issue 15). Pure.

A **reservation** is the set of room boxes that a robot will sweep over the next steps of a
walk (:mod:`roombots.room.walk`): the union of the clouds of its ``move`` steps (each cloud
holds the move's start and end poses), plus the robot's boxes where it stands. ``lock`` and
``unlock`` steps sweep nothing new: the robot holds still.

The **safety invariant** of a room (:func:`violations`):

1. no two robots hold active reservations that share a box;
2. no robot's active reservation meets another robot's current boxes (the boxes of its
   four elements where it stands), nor a box of a lying plate.

Deadlock (:func:`find_cycle`): robot ``a`` *waits for* ``b`` when ``a``'s walk could only pass
through boxes ``b`` holds. A cycle of that graph is a deadlock; :func:`choose_victim` picks
the robot that gives way (the one that closed the cycle, else the youngest).

Boxes are integer triples ``(i, j, k)`` of the room; sets of them are kept as Python sets of
flat keys ``(k * ny + j) * nx + i`` (:func:`box_keys`), which is what the world database and
the checkers compare.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from roombots.model.constants import IntArray
from roombots.room.walk import LockStep, MoveStep, UnlockStep, WalkStep


def box_keys(boxes: npt.ArrayLike, shape: Sequence[int]) -> set[int]:
    """Flat keys ``(k*ny + j)*nx + i`` of room boxes (M, 3); a box outside the room
    ``shape`` is a ``ValueError`` (a reservation never leaves the room)."""
    b = np.asarray(boxes, dtype=np.int64).reshape(-1, 3)
    nx, ny, nz = (int(v) for v in shape)
    if len(b):
        bad = (b < 0).any(axis=1) | (b[:, 0] >= nx) | (b[:, 1] >= ny) | (b[:, 2] >= nz)
        if bad.any():
            raise ValueError(f"boxes: expected boxes inside the room [0, 0, 0]..[{nx - 1}, "
                             f"{ny - 1}, {nz - 1}], got {b[bad][0].tolist()}")
    return set(((b[:, 2] * ny + b[:, 1]) * nx + b[:, 0]).tolist())


def boxes_of_keys(keys: Iterable[int], shape: Sequence[int]) -> IntArray:
    """The boxes (M, 3) of flat keys, sorted by key."""
    nx, ny, _ = (int(v) for v in shape)
    k = np.array(sorted(keys), dtype=np.int64)
    return np.stack([k % nx, (k // nx) % ny, k // (nx * ny)], axis=1).reshape(-1, 3)


def step_boxes(step: WalkStep) -> IntArray:
    """The room boxes one walk step sweeps, shape (M, 3): a move's cloud; nothing for a lock
    or an unlock (the robot holds still: its boxes are those of the move before)."""
    if isinstance(step, MoveStep):
        return np.asarray(step.cloud, dtype=np.int64).reshape(-1, 3)
    if isinstance(step, LockStep | UnlockStep):
        return np.zeros((0, 3), dtype=np.int64)
    raise ValueError(f"step: expected a walk step, got {type(step).__name__}")


def reservation_boxes(steps: Sequence[WalkStep], current: npt.ArrayLike,
                      horizon: int | None = None) -> IntArray:
    """The boxes to reserve for the first ``horizon`` steps (all of them if ``None``) from a
    robot standing in ``current`` (M, 3): their clouds and the current boxes, sorted unique,
    shape (R, 3)."""
    if horizon is not None and (isinstance(horizon, bool) or not isinstance(horizon, int)
                                or horizon < 1):
        raise ValueError(f"horizon: expected an integer >= 1, got {horizon!r}")
    chosen = steps if horizon is None else steps[:horizon]
    parts: list[Any] = [np.asarray(current, dtype=np.int64).reshape(-1, 3)]
    parts += [step_boxes(s) for s in chosen]
    out: IntArray = np.unique(np.concatenate(parts), axis=0).reshape(-1, 3)
    return out


@dataclass(frozen=True)
class Holding:
    """What one robot holds in a room: its current boxes and its active reservation (empty
    when it holds none), both as flat keys."""

    robot: int
    current: frozenset[int]
    reserved: frozenset[int] = field(default_factory=frozenset)


@dataclass(frozen=True)
class Violation:
    """A breach of the safety invariant: ``kind`` is ``reservations_overlap`` (robots ``a``
    and ``b`` both reserve ``boxes``), ``reservation_meets_robot`` (``a``'s reservation meets
    ``b``'s current boxes) or ``reservation_meets_plate`` (``b`` is the plate id)."""

    kind: str
    a: int
    b: int
    boxes: tuple[int, ...]


def violations(holdings: Sequence[Holding],
               plates: Mapping[int, frozenset[int]] | None = None) -> list[Violation]:
    """Every breach of the safety invariant among ``holdings`` (one per robot) and lying
    ``plates`` (plate id -> flat keys); empty when the room is safe."""
    out: list[Violation] = []
    ids = [h.robot for h in holdings]
    if len(set(ids)) != len(ids):
        raise ValueError(f"holdings: expected one per robot, got robots {ids}")
    for x, ha in enumerate(holdings):
        for hb in holdings[x + 1:]:
            both = ha.reserved & hb.reserved
            if both:
                out.append(Violation("reservations_overlap", ha.robot, hb.robot,
                                     tuple(sorted(both))))
        for hb in holdings:
            if hb.robot == ha.robot:
                continue
            meet = ha.reserved & hb.current
            if meet:
                out.append(Violation("reservation_meets_robot", ha.robot, hb.robot,
                                     tuple(sorted(meet))))
        for pid, pk in (plates or {}).items():
            meet = ha.reserved & pk
            if meet:
                out.append(Violation("reservation_meets_plate", ha.robot, pid,
                                     tuple(sorted(meet))))
    return out


def conflicts(wanted: set[int] | frozenset[int], robot: int, holdings: Sequence[Holding],
              plates: Mapping[int, frozenset[int]] | None = None) -> dict[str, list[int]]:
    """Who stands in the way of ``robot`` reserving ``wanted``: ``reserved`` (robots whose
    active reservation shares a box), ``current`` (robots standing in a wanted box),
    ``plates`` (plates lying in one). Empty lists: the grant is safe."""
    res: list[int] = []
    cur: list[int] = []
    for h in holdings:
        if h.robot == robot:
            continue
        if wanted & h.reserved:
            res.append(h.robot)
        if wanted & h.current:
            cur.append(h.robot)
    pl = [pid for pid, pk in (plates or {}).items() if wanted & pk]
    return {"reserved": sorted(res), "current": sorted(cur), "plates": sorted(pl)}


def find_cycle(waits_for: Mapping[int, Iterable[int]], start: int | None = None
               ) -> list[int] | None:
    """A cycle of the wait-for graph (robot -> robots it waits for), as the robots along it
    (``[a, b, ...]``: a waits for b, ..., the last waits for a), or ``None``. With ``start``
    only a cycle through ``start`` (the robot that just started waiting) is looked for."""
    graph = {int(k): sorted({int(v) for v in vs}) for k, vs in waits_for.items()}
    roots = [start] if start is not None else sorted(graph)
    done: set[int] = set()
    for root in roots:
        if root in done:
            continue
        path: list[int] = [root]
        on_path = {root}
        stack = [iter(graph.get(root, []))]
        while stack:
            nxt = next(stack[-1], None)
            if nxt is None:
                stack.pop()
                node = path.pop()
                on_path.discard(node)
                if start is None:
                    done.add(node)
                continue
            if nxt in on_path:
                if start is None or nxt == start:
                    return path[path.index(nxt):]
                continue
            if nxt in done:
                continue
            path.append(nxt)
            on_path.add(nxt)
            stack.append(iter(graph.get(nxt, [])))
        done.add(root)
    return None


def choose_victim(cycle: Sequence[int], closer: int | None = None) -> int:
    """The robot of a deadlock ``cycle`` that gives way: ``closer`` (the robot whose request
    closed the cycle) if it is on it, else the youngest (largest id)."""
    if not cycle:
        raise ValueError("cycle: expected at least one robot, got none")
    if closer is not None and closer in cycle:
        return closer
    return max(cycle)


def replay_events(events: Iterable[Mapping[str, Any]]) -> list[str]:
    """An independent check of a world event log (``db.world``: every change of robots'
    boxes, reservations and plates is an event carrying the new sets): replays it and
    returns each moment the safety invariant was broken (empty: never). Reads only the
    events' ``robot_boxes``, ``reservation`` / ``boxes`` / ``state`` and ``plate`` /
    ``plate_boxes`` / ``carrier`` fields."""
    robots: dict[tuple[str, int], set[int]] = {}
    res: dict[tuple[str, int], tuple[int, set[int]]] = {}
    plates: dict[tuple[str, int], tuple[int | None, set[int]]] = {}
    problems: list[str] = []
    for ev in events:
        room = str(ev.get("room", ""))
        data = ev.get("data", {})
        for rid, keys in (data.get("robot_boxes") or {}).items():
            robots[(room, int(rid))] = set(keys)
        if ev.get("kind") == "reservation":
            key = (room, int(data["reservation"]))
            if data.get("state") == "released" or not data.get("boxes"):
                res.pop(key, None)
            else:
                res[key] = (int(data["robot"]), set(data["boxes"]))
        if ev.get("kind") == "plate":
            plates[(room, int(data["plate"]))] = (data.get("carrier"),
                                                  set(data.get("plate_boxes") or ()))
        touched = [(k, v) for k, v in res.items() if k[0] == room]
        for x, ((_, ra), (a, ka)) in enumerate(touched):
            for (_, rb), (b, kb) in touched[x + 1:]:
                if a != b and ka & kb:
                    problems.append(f"event {ev.get('seq')}: reservations {ra} (robot {a}) "
                                    f"and {rb} (robot {b}) share {sorted(ka & kb)[:5]}")
            for (rroom, rid), cur in robots.items():
                if rroom == room and rid != a and ka & cur:
                    problems.append(f"event {ev.get('seq')}: reservation {ra} of robot {a} "
                                    f"meets robot {rid}'s boxes {sorted(ka & cur)[:5]}")
            for (proom, pid), (carrier, pk) in plates.items():
                if proom == room and carrier != a and ka & pk:
                    problems.append(f"event {ev.get('seq')}: reservation {ra} of robot {a} "
                                    f"meets plate {pid} {sorted(ka & pk)[:5]}")
    return problems


__all__ = [
    "Holding",
    "Violation",
    "box_keys",
    "boxes_of_keys",
    "choose_victim",
    "conflicts",
    "find_cycle",
    "replay_events",
    "reservation_boxes",
    "step_boxes",
    "violations",
]
