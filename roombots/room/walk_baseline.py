"""An independent baseline of the walk planner: one plain Dijkstra over (foothold, milestone).

The same question as :func:`roombots.room.walk.plan_walk` (the same roadmap, clouds and cost:
edge durations + ``LOCK_S`` per lock and unlock), answered without its tables and tricks:

- one level: every state is (fixed end, site, milestone row) and its successors are the free
  roadmap edges of its foothold (cost: the edge duration) and, where the free connector is on
  a site of the room, lock + unlock (cost ``2 LOCK_S``; the new state's row is looked up from
  the reversed joints), or lock on the goal (cost ``LOCK_S``);
- no heuristic, and no rule against re-locking where the walk just unlocked;
- edge masks by a plain numpy AND of every edge's words with the occupancy; milestone
  validity by mapping element boxes into the room; docking by the free connector's frame
  computed in the room (forward kinematics through the foothold) and compared with the site
  frames of the room.

Slow (Python), with a time cap: for benchmarks and tests, never for serving.
"""

from __future__ import annotations

import heapq
import math
import time
from dataclasses import dataclass
from typing import cast

import numpy as np

from roombots import model
from roombots.model.constants import BOX, BoolArray, FloatArray, IntArray
from roombots.planning.lookup import default_index
from roombots.planning.roadmap import Roadmap
from roombots.room.footholds import (
    Fixed,
    Foothold,
    cloud2world,
    cloud_q,
    connector2world,
    site2world,
)
from roombots.room.occupancy import foothold_occupancy
from roombots.room.room import Room
from roombots.room.walk import FREE_CONNECTOR, WalkGoal, WalkStart


@dataclass(frozen=True)
class BaselineResult:
    """``status``: ``found``, ``no_path``, ``invalid_start``, ``invalid_goal`` or
    ``limit_reached`` (the time cap); ``cost_s``: the least walk time; ``states``: states
    settled; ``elapsed_s``."""

    status: str
    cost_s: float
    states: int
    elapsed_s: float


@dataclass(frozen=True, eq=False)
class _Local:
    free_out: list[IntArray]  # per row: destination rows of the free edges
    cost_out: list[FloatArray]
    valid: BoolArray
    docks: dict[int, tuple[int, ...]]  # row -> the site (7) its free connector is on


def _docks(room: Room, f: Foothold, rm: Roadmap, valid: BoolArray) -> dict[int, tuple[int, ...]]:
    q_held = cloud_q(f, rm.q_rad)
    frames = connector2world(f, q_held, rm.connection, FREE_CONNECTOR[f.fixed])
    out: dict[int, tuple[int, ...]] = {}
    normal = frames[:, :3, 0]
    side = np.rint(normal).astype(np.int64)
    axis_ok = (np.abs(normal - side).max(axis=1) < 1e-6) & (np.abs(side).sum(axis=1) == 1)
    for row in np.nonzero(axis_ok & valid)[0].tolist():
        p = frames[row, :3, 3] / BOX - 0.5 * side[row]
        box = np.rint(p)
        if np.abs(p - box).max() > 1e-6:
            continue
        cand = (*box.astype(np.int64).tolist(), *side[row].tolist())
        if not room.is_site(cand):
            continue
        if tuple(cand) == tuple(f.site[:6]):
            continue
        for r in range(4):
            s = (*cand, r)
            if np.abs(site2world(s)[:3, :3] - frames[row, :3, :3]).max() < 1e-6:
                out[row] = tuple(int(v) for v in s)
                break
    return out


def _local(room: Room, f: Foothold, rm: Roadmap) -> _Local:
    occ = foothold_occupancy(room, f, rm.grid)
    blocked = (rm.words & occ[None, :]).any(axis=1)
    if rm.self_collides is not None:
        blocked |= rm.self_collides
    p = cloud2world(f)
    world = p.apply(rm.element_boxes.reshape(-1, 3)).reshape(-1, 4, 3)
    valid: BoolArray = np.asarray(
        ~room.is_solid(world.reshape(-1, 3)).reshape(-1, 4).any(axis=1), dtype=np.bool_)
    ok = ~blocked & valid[rm.dst]
    dst, dur = rm.dst[ok], np.asarray(rm.duration)[ok]
    src = rm.src[ok]
    order = np.argsort(src, kind="stable")
    src, dst, dur = src[order], dst[order], dur[order]
    cuts = np.searchsorted(src, np.arange(rm.n_milestones + 1))
    free_out = [dst[cuts[i]:cuts[i + 1]] for i in range(rm.n_milestones)]
    cost_out = [dur[cuts[i]:cuts[i + 1]] for i in range(rm.n_milestones)]
    return _Local(free_out, cost_out, valid, _docks(room, f, rm, valid))


def baseline_walk(room: Room, start: WalkStart, goal: WalkGoal, roadmap: Roadmap,
                  max_s: float = 60.0) -> BaselineResult:
    """The least walk time from ``start`` to ``goal`` by plain Dijkstra (see the module
    docstring); ``limit_reached`` after ``max_s`` seconds."""
    t0 = time.perf_counter()
    index = default_index(roadmap)
    if not room.is_site(start.site):
        return BaselineResult("invalid_start", math.inf, 0, time.perf_counter() - t0)
    if not room.is_site(goal.site):
        return BaselineResult("invalid_goal", math.inf, 0, time.perf_counter() - t0)
    f0 = Foothold(start.fixed, start.site)
    r0 = index.row_of_q(cloud_q(f0, start.q_rad))
    if r0 is None:
        return BaselineResult("invalid_start", math.inf, 0, time.perf_counter() - t0)
    goal_q_rows: dict[Fixed, int | None] = {Fixed.C0X: None, Fixed.C3X: None}
    if goal.q_rad is not None:
        for fx in (Fixed.C0X, Fixed.C3X):
            goal_q_rows[fx] = index.row_of_q(cloud_q(fx, goal.q_rad))
            if goal_q_rows[fx] is None:
                return BaselineResult("invalid_goal", math.inf, 0, time.perf_counter() - t0)
    locals_: dict[Foothold, _Local] = {}

    def local(f: Foothold) -> _Local:
        if f not in locals_:
            locals_[f] = _local(room, f, roadmap)
        return locals_[f]

    if not local(f0).valid[r0]:
        return BaselineResult("invalid_start", math.inf, 0, time.perf_counter() - t0)

    def site_ok(site: tuple[int, ...]) -> bool:
        return tuple(site[:len(goal.site)]) == tuple(goal.site)

    GOAL = ("goal",)
    dist: dict[object, float] = {(f0, int(r0)): 0.0}
    heap: list[tuple[float, int, object]] = [(0.0, 0, (f0, int(r0)))]
    done: set[object] = set()
    n = 0
    settled = 0
    while heap:
        d, _, state = heapq.heappop(heap)
        if state in done:
            continue
        if state == GOAL:
            return BaselineResult("found", d, settled, time.perf_counter() - t0)
        done.add(state)
        settled += 1
        if time.perf_counter() - t0 > max_s:
            return BaselineResult("limit_reached", math.inf, settled, time.perf_counter() - t0)
        f, row = cast(tuple[Foothold, int], state)
        loc = local(f)
        succ: list[tuple[float, object]] = []
        # the goal: held on it (and at its joints)
        if site_ok(f.site) and goal.fixed in (None, f.fixed) and (
                goal.q_rad is None or goal_q_rows[f.fixed] == row):
            succ.append((d, GOAL))
        for v, c in zip(loc.free_out[row].tolist(), loc.cost_out[row].tolist(), strict=True):
            succ.append((d + c, (f, v)))
        if row in loc.docks:
            site = loc.docks[row]
            other = f.fixed.other
            if site_ok(site) and goal.fixed in (None, other) and (
                    goal.q_rad is None or goal_q_rows[f.fixed] == row):
                succ.append((d + model.LOCK_S, GOAL))
            f2 = Foothold(other, site)  # type: ignore[arg-type]
            q_held = cloud_q(f, roadmap.q_rad[row])
            r2 = index.row_of_q(cloud_q(f2, q_held))
            assert r2 is not None
            succ.append((d + 2 * model.LOCK_S, (f2, int(r2))))
        for c, s2 in succ:
            if s2 in done:
                continue
            if c < dist.get(s2, math.inf):
                dist[s2] = c
                n += 1
                heapq.heappush(heap, (c, n, s2))
    return BaselineResult("no_path", math.inf, settled, time.perf_counter() - t0)


__all__ = ["BaselineResult", "baseline_walk"]
