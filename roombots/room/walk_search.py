"""The walk planner's search (:mod:`roombots.room.walk`): per foothold, its edge mask and docking
milestones (cached per room with what does not depend on the goal), the compiled local
Dijkstra (its docking distances cached per (foothold, milestone)), extra solid boxes over a
base room, and the A* over (foothold, arrival milestone) states."""

from __future__ import annotations

import heapq
import math
import time
from collections import OrderedDict
from collections.abc import Iterable
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Final

import numba
import numpy as np
import numpy.typing as npt

from roombots import model
from roombots.model.constants import BOX, BoolArray, FloatArray, IntArray
from roombots.planning.heap import heap_pop, heap_push
from roombots.planning.planner import valid_milestones
from roombots.planning.roadmap import Roadmap
from roombots.room.footholds import (
    Fixed,
    Foothold,
    Site,
    cloud2world,
)
from roombots.room.occupancy import foothold_occupancy
from roombots.room.placement import Placement
from roombots.room.room import SIDES, Room
from roombots.room.walk_tables import (
    _ROT_ROLL,
    _ROT_SIDE,
    _end_index,
    _graph_bound,
    _room_graph,
    _side_index,
    _site_position,
    goal_footholds,
    heuristic_many,
    lookahead_bound,
    swap_move_bound,
    tables,
)
from roombots.room.walk_types import (
    WalkGoal,
    WalkResult,
    WalkStart,
    WalkStatus,
)

# --- The local search -------------------------------------------------------------------


@numba.njit(cache=True, nogil=True)
def _free_kernel(words_t: npt.NDArray[np.uint64], base_free: BoolArray, occ_idx: IntArray,
                 occ_vals: npt.NDArray[np.uint64]) -> BoolArray:
    """Whether each CSR edge is usable at a foothold, shape (E,): it does not self-collide
    and its cloud (``words_t`` (n_words, E)) misses the occupancy (its nonzero words
    ``occ_idx`` with values ``occ_vals``): one contiguous pass per occupied word."""
    out = base_free.copy()
    for k in range(occ_idx.shape[0]):
        row = words_t[occ_idx[k]]
        v = occ_vals[k]
        for e in range(row.shape[0]):
            if (row[e] & v) != 0:
                out[e] = False
    return out


@numba.njit(cache=True, nogil=True)
def _dijkstra_kernel(offsets: IntArray, dst: IntArray, cost: FloatArray, free: BoolArray,
                     valid: BoolArray, source: int, cutoff: float, targets: IntArray,
                     keys: FloatArray, nodes: IntArray
                     ) -> tuple[FloatArray, IntArray, int]:
    """Shortest times from ``source`` to every milestone over the free CSR edges into valid
    milestones, up to ``cutoff`` (beyond it: inf); returns (dist (M,), predecessor CSR
    position (M,), milestones settled). With ``targets`` (T,) non-empty it stops once each
    of those milestones is settled (the others not settled by then: inf; the targets'
    distances are exact). ``keys`` / ``nodes``: the heap's work space, at least
    ``len(dst) + 1`` long (reused across calls of one query)."""
    m = offsets.shape[0] - 1
    dist = np.full(m, np.inf)
    pred = np.full(m, -1, dtype=np.int64)
    done = np.zeros(m, dtype=np.bool_)
    want = np.zeros(m, dtype=np.bool_)
    left_t = 0
    for i in range(targets.shape[0]):
        if not want[targets[i]]:
            want[targets[i]] = True
            left_t += 1
    early = left_t > 0
    size = 1
    keys[0] = 0.0
    nodes[0] = source
    dist[source] = 0.0
    settled = 0
    while size > 0:
        k = keys[0]
        n = nodes[0]
        size = heap_pop(keys, nodes, size)
        if done[n] or k > dist[n]:
            continue
        if k > cutoff:
            break
        done[n] = True
        settled += 1
        if early and want[n]:
            left_t -= 1
            if left_t == 0:
                break
        for p in range(offsets[n], offsets[n + 1]):
            if not free[p]:
                continue
            v = dst[p]
            if not valid[v] or done[v]:
                continue
            nd = k + cost[p]
            if nd < dist[v]:
                dist[v] = nd
                pred[v] = p
                size = heap_push(keys, nodes, size, nd, v)
    for i in range(m):
        if not done[i]:
            dist[i] = np.inf
    return dist, pred, settled


_NO_TARGETS: Final = np.zeros(0, dtype=np.int64)


@dataclass(frozen=True, eq=False)
class _FootholdBase:
    """What a foothold gives whatever the goal (cached per room, :class:`_RoomCache`)."""

    placement: Placement
    free_bits: npt.NDArray[np.uint8]  # (ceil(E / 8),) free CSR edges, packed (little)
    valid: BoolArray  # (M,)
    dock_rows: IntArray  # (D,) docking milestones (cloud-frame rows)
    dock_sites: IntArray  # (D, 7) the room site each one's free connector is on
    dock_fid: IntArray  # (D,) the foothold id (relaxed graph) after lock + unlock
    dock_site_keys: list[Site]  # (D,) the docking sites as tuples, and ...
    dock_rev: list[int]  # (D,) ... the milestone after lock + unlock: the state after it is
    # (fixed.other, site, rev), made when pushed (integers only here: no objects for the
    # garbage collector to scan in the long-lived cache)
    dock_pos: FloatArray  # (D, 3) the docking sites' origins (m)


@dataclass(frozen=True, eq=False)
class _FootholdData:
    """One foothold prepared for a query: its placement, free edges, and docking
    milestones with the goal-dependent parts."""

    foothold: Foothold
    placement: Placement
    free: BoolArray  # (E,) CSR order
    valid: BoolArray  # (M,)
    dock_rows: IntArray  # (D,) docking milestones (cloud-frame rows)
    dock_sites: IntArray  # (D, 7) the room site each one's free connector is on
    dock_site_keys: list[Site]  # (D,) the same as tuples
    dock_rev: list[int]  # (D,) the milestone after lock + unlock (the state: (fixed.other,
    # site, rev))
    dock_h: FloatArray  # (D,) heuristic of each of those states
    dock_goal: BoolArray  # (D,) locking there reaches the goal
    key: tuple[Foothold, tuple[int, ...]]  # the foothold and the added boxes in its reach


def _site_lookup(room: Room) -> BoolArray:
    """Whether (box, side) is a site of the room, shape (nx, ny, nz, 6)."""
    out = np.zeros((*room.shape, 6), dtype=np.bool_)
    s = room.sites()
    if len(s):
        si = (SIDES[None] == s[:, None, 3:6]).all(axis=2).argmax(axis=1)
        out[s[:, 0], s[:, 1], s[:, 2], si] = True
    return out


FootholdKey = tuple[Foothold, tuple[int, ...]]
"""A foothold and the extra solid boxes in its reach (flat room keys, sorted; ``()``: none,
the base room's data)."""


class _RoomCache:
    """Per room and roadmap, kept across queries: the site lookup, each foothold's
    goal-independent data (LRU, :data:`FOOTHOLD_CACHE`) and each (foothold, milestone)'s
    local Dijkstra distances to its docking milestones (LRU, :data:`DIJKSTRA_CACHE`); and
    the same for footholds that extra solid boxes reach, keyed by the boxes in their reach
    (``local_*``, :data:`LOCAL_CACHE`): a robot that stays where it is gives the footholds
    around it the same data in every query of the others."""

    def __init__(self, room: Room) -> None:
        self.sites = _site_lookup(room)
        self.footholds: OrderedDict[FootholdKey, _FootholdBase] = OrderedDict()
        self.dist: OrderedDict[tuple[FootholdKey, int], tuple[float, FloatArray]] = \
            OrderedDict()
        self.local_footholds: OrderedDict[FootholdKey, _FootholdBase] = OrderedDict()
        self.local_dist: OrderedDict[tuple[FootholdKey, int], tuple[float, FloatArray]] = \
            OrderedDict()

    def lru(self, key: FootholdKey) -> tuple[OrderedDict[FootholdKey, _FootholdBase],
                                             OrderedDict[tuple[FootholdKey, int],
                                                         tuple[float, FloatArray]], int, int]:
        """The foothold and distance caches for ``key`` with their sizes."""
        if key[1]:
            return self.local_footholds, self.local_dist, LOCAL_CACHE, 10 * LOCAL_CACHE
        return self.footholds, self.dist, FOOTHOLD_CACHE, DIJKSTRA_CACHE


FOOTHOLD_CACHE: Final = 2048
"""Footholds kept per room (about 30 kB each with the default database: the packed edge mask
and the docking milestones with their successor states; every foothold of the peer-sized
rooms fits)."""
DIJKSTRA_CACHE: Final = 20_000
"""(foothold, milestone) local searches kept per room (their docking distances, about 1 kB
each)."""
LOCAL_CACHE: Final = 1024
"""Footholds reached by extra solid boxes kept per room (by the boxes in their reach), and
ten times as many of their local searches."""


@lru_cache(maxsize=4)
def _room_cache(room: Room, roadmap: Roadmap) -> _RoomCache:
    return _RoomCache(room)


def clear_room_caches() -> None:
    """Forget every room's cached footholds and local searches (and relaxed graphs): the
    next query of a room starts cold (benchmarks measure both)."""
    _room_cache.cache_clear()
    _room_graph.cache_clear()
    _GOAL_TABLES.clear()


_GOAL_TABLES: OrderedDict[tuple[Any, ...], tuple[FloatArray, BoolArray, Any]] = OrderedDict()
GOAL_TABLES: Final = 64
"""Relaxed-graph bounds kept (per room graph, goal and removed sites; 136 kB each in the
32 x 32 x 16 room): a robot asking again for the same goal, or the fleet's two searches
around the same robots, reuse them."""


def _goal_tables(graph: Any, goal: WalkGoal, min_move_s: float, removed: BoolArray | None
                 ) -> tuple[FloatArray, BoolArray]:
    """The relaxed graph's bound to ``goal`` per foothold and which footholds are at the goal
    (:func:`_graph_bound`, :func:`goal_footholds`), cached (LRU, :data:`GOAL_TABLES`)."""
    key = (id(graph), tuple(goal.site), goal.fixed, min_move_s,
           None if removed is None else np.packbits(removed).tobytes())
    hit = _GOAL_TABLES.get(key)
    if hit is not None and hit[2] is graph:
        _GOAL_TABLES.move_to_end(key)
        return hit[0], hit[1]
    out = (_graph_bound(graph, goal, min_move_s, removed),
           goal_footholds(graph, goal, removed))
    out[0].setflags(write=False)
    out[1].setflags(write=False)
    _GOAL_TABLES[key] = (*out, graph)
    if len(_GOAL_TABLES) > GOAL_TABLES:
        _GOAL_TABLES.popitem(last=False)
    return out


class _Search:
    """One walk query (mutable state owned by :func:`plan_walk`)."""

    def __init__(self, room: Room, roadmap: Roadmap, goal: WalkGoal,
                 goal_rows: dict[Fixed, int], base: Room | None = None,
                 removed: BoolArray | None = None) -> None:
        self.room = room
        self.rm = roadmap
        self.t = tables(roadmap)
        base = base if base is not None else room
        self.shared = _room_cache(base, roadmap)
        # Boxes solid here and not in the base room: a foothold whose grid reaches none of
        # them has the base room's data (the occupancy it masks is the same).
        self.added = np.argwhere(room.solid & ~base.solid) if base is not room else None
        nx, ny, _ = room.shape
        self.added_keys = (None if self.added is None else
                           (self.added[:, 2] * ny + self.added[:, 1]) * nx + self.added[:, 0])
        self.sites = self.shared.sites if self.added is None else _site_lookup(room)
        self.cache: dict[Foothold, _FootholdData] = {}
        self.clouds_checked = 0
        self.goal = goal
        self.goal_rows = goal_rows
        self.goal_pos = _site_position(goal.site)
        # The relaxed graph of the base room (cached per room), its sites ``removed`` by the
        # extra solid boxes masked out: the graph of ``room`` itself, numbered as the base's.
        self.graph = _room_graph(base, roadmap)
        self.graph_h, self.at_goal = _goal_tables(self.graph, goal, self.t.min_duration,
                                                  removed)
        self.swap = swap_move_bound(roadmap)
        g = roadmap.grid
        self.grid_lo = np.asarray(g.lo, dtype=np.int64)
        self.grid_hi = self.grid_lo + np.asarray(g.shape, dtype=np.int64) - 1
        # The local Dijkstra's heap work space (one per query: queries may run in threads).
        self._heap_keys = np.empty(len(self.t.dst) + 1)
        self._heap_nodes = np.empty(len(self.t.dst) + 1, dtype=np.int64)

    def _added_in_reach(self, p: Placement) -> tuple[int, ...]:
        """The added solid boxes in the foothold grid placed by ``p`` (flat keys, sorted):
        everything of the query's room that the foothold's data depends on beyond the base
        room (its occupancy, and the sites whose free box they take)."""
        if self.added is None or self.added_keys is None or not len(self.added):
            return ()
        a = p.rotation @ self.grid_lo
        b = p.rotation @ self.grid_hi
        lo = np.minimum(a, b) + p.shift_array
        hi = np.maximum(a, b) + p.shift_array
        inside = ((self.added >= lo) & (self.added <= hi)).all(axis=1)
        return tuple(np.sort(self.added_keys[inside]).tolist())

    def _base(self, f: Foothold, p: Placement, room: Room, sites: BoolArray) -> _FootholdBase:
        t, rm = self.t, self.rm
        occ = foothold_occupancy(room, f, rm.grid)
        valid = valid_milestones(rm, occ)
        idx = np.flatnonzero(occ)
        free = _free_kernel(t.words_t, t.base_free, idx, occ[idx])
        e = _end_index(f.fixed)
        ok = t.dock_ok[e] & valid
        rows = np.nonzero(ok)[0]
        box = t.dock_box[e][rows] @ p.rotation.T + p.shift_array
        side = _ROT_SIDE[p.rotation_index][t.dock_side[e][rows]]
        roll = _ROT_ROLL[p.rotation_index, t.dock_side[e][rows], t.dock_roll[e][rows]]
        inside = room.contains(box)
        hit = np.zeros(len(rows), dtype=np.bool_)
        bi = box[inside]
        hit[inside] = sites[bi[:, 0], bi[:, 1], bi[:, 2], side[inside]]
        fixed_side = _side_index(f.site[3:6])
        same = (box == np.asarray(f.site[:3])[None]).all(axis=1) & (side == fixed_side)
        hit &= ~same
        dock_sites = np.ascontiguousarray(
            np.concatenate([box, SIDES[side], roll[:, None]], axis=1)[hit])
        rows = rows[hit]
        fid = (self.graph.site_id[dock_sites[:, 0], dock_sites[:, 1], dock_sites[:, 2],
                                  side[hit]] * 4 + dock_sites[:, 6]) * 2 + (1 - e)
        keys = [tuple(v) for v in dock_sites.tolist()]
        pos = (dock_sites[:, :3] + 0.5 * dock_sites[:, 3:6]) * BOX
        return _FootholdBase(p, np.packbits(free, bitorder="little"), valid, rows,
                             dock_sites, fid, keys,  # type: ignore[arg-type]
                             t.rev_row[rows].tolist(), pos)

    def prepare(self, f: Foothold) -> _FootholdData:
        fd = self.cache.get(f)
        if fd is not None:
            return fd
        t, rm = self.t, self.rm
        p = cloud2world(f)
        self.clouds_checked += rm.n_edges
        key = (f, self._added_in_reach(p))
        cache, _, size, _ = self.shared.lru(key)
        fb = cache.get(key)
        if fb is None:
            fb = self._base(f, p, self.room, self.sites)
            cache[key] = fb
            if len(cache) > size:
                cache.popitem(last=False)
        else:
            cache.move_to_end(key)
        free = np.unpackbits(fb.free_bits, count=len(t.order), bitorder="little").view(
            np.bool_)
        other = f.fixed.other
        dock_h = np.maximum(heuristic_many(fb.dock_pos, _site_position(f.site), self.goal_pos,
                                           t.reach, t.min_duration, t.end_speed, False),
                            lookahead_bound(self.graph, self.swap, self.graph_h,
                                            self.at_goal, fb.dock_fid,
                                            t.rev_row[fb.dock_rows]))
        goal = self.goal
        n = len(goal.site)
        dock_goal = (fb.dock_sites[:, :n] == np.asarray(goal.site)[None]).all(axis=1)
        if goal.fixed is not None and goal.fixed is not other:
            dock_goal[:] = False
        if goal.q_rad is not None:
            dock_goal &= fb.dock_rows == self.goal_rows[f.fixed]
        fd = _FootholdData(f, p, free, fb.valid, fb.dock_rows, fb.dock_sites,
                           fb.dock_site_keys, fb.dock_rev, dock_h, dock_goal, key)
        self.cache[f] = fd
        return fd

    def dock_dist(self, fd: _FootholdData, source: int, cutoff: float) -> FloatArray:
        """The local Dijkstra's times from ``source`` to each docking milestone of ``fd``
        (D,), inf beyond ``cutoff``: from the room's cache when a search from there went as
        far (distances of settled milestones do not depend on the cutoff)."""
        if not len(fd.dock_rows):
            return np.zeros(0)
        key = (fd.key, source)
        _, cache, _, size = self.shared.lru(fd.key)
        hit = cache.get(key)
        if hit is not None and hit[0] >= cutoff:
            cache.move_to_end(key)
            dd = hit[1]
            return dd if hit[0] == cutoff else np.where(dd <= cutoff, dd, np.inf)
        dist, _ = self.local(fd, source, cutoff, fd.dock_rows)
        dd = dist[fd.dock_rows]
        cache[key] = (cutoff, dd)
        if len(cache) > size:
            cache.popitem(last=False)
        return dd

    def local(self, fd: _FootholdData, source: int, cutoff: float = math.inf,
              targets: IntArray | None = None) -> tuple[FloatArray, IntArray]:
        """The local Dijkstra from ``source`` (dist (M,), pred (M,)); with ``targets`` (T,)
        (non-empty) only their distances are exact (the search stops once they are
        settled; the others may be inf)."""
        tg = _NO_TARGETS if targets is None or not len(targets) else targets
        dist, pred, _ = _dijkstra_kernel(self.t.offsets, self.t.dst, self.t.duration,
                                         fd.free, fd.valid, source, cutoff, tg,
                                         self._heap_keys, self._heap_nodes)
        return dist, pred

    def free_position(self, f: Foothold, row: int) -> FloatArray:
        """The free connector's origin in the room at cloud-frame milestone ``row`` (m)."""
        e = _end_index(f.fixed)
        p = cloud2world(f)
        local = (self.t.dock_box[e][row] + 0.5 * SIDES[self.t.dock_side[e][row]]) * BOX
        out: FloatArray = p.rotation @ local + p.shift_array * BOX
        return out

    def edges_to(self, pred: IntArray, source: int, target: int) -> IntArray:
        """Edge ids of the shortest path source -> target (from ``pred``)."""
        out: list[int] = []
        n = target
        while n != source:
            p = int(pred[n])
            assert p >= 0
            e = int(self.t.order[p])
            out.append(e)
            n = int(self.rm.src[e])
        return np.array(out[::-1], dtype=np.int64)




# --- The planner --------------------------------------------------------------------------


State = tuple[str, Site, int]
"""(fixed end's name ``"C0X"`` | ``"C3X"``, site, cloud-frame milestone row): strings and
integers only, so that the cyclic garbage collector untracks a search's states (a long
search makes hundreds of thousands; with the :class:`Fixed` member in them every full
collection scanned each one: pauses of 50-100 ms)."""

FIXED_OF: Final = {f.value: f for f in Fixed}
"""A state's fixed-end name -> the :class:`Fixed` member."""


def _result(status: WalkStatus, t0: float, reason: str = "", expanded: int = 0,
            prepared: int = 0, checked: int = 0, start: WalkStart | None = None
            ) -> WalkResult:
    return WalkResult(status, (), "", 0.0, math.inf, expanded, prepared, checked,
                      (time.perf_counter() - t0) * 1e3, False, False, reason, start)


def extra_solid_mask(room: Room, extra: npt.ArrayLike | Iterable[int] | None) -> BoolArray:
    """Extra solid boxes as a mask over the room, shape (nx, ny, nz): flat keys (K,) or
    boxes (K, 3), each inside the room (else ``ValueError`` naming ``extra_solid``)."""
    mask = np.zeros(room.shape, dtype=np.bool_)
    if extra is None:
        return mask
    if isinstance(extra, np.ndarray):
        a = extra
    elif isinstance(extra, list | tuple):
        a = np.asarray(extra)
    else:
        a = np.fromiter(extra, dtype=np.int64)  # type: ignore[arg-type]
    if a.size == 0:
        return mask
    if not np.issubdtype(a.dtype, np.integer):
        raise ValueError(f"extra_solid: expected integer keys or boxes, got {a.dtype}")
    nx, ny, nz = room.shape
    if a.ndim == 2 and a.shape[1] == 3:
        b = a.astype(np.int64)
        bad = ~room.contains(b)
        if bad.any():
            raise ValueError(f"extra_solid: expected boxes inside the room "
                             f"{[0, 0, 0]}..{[nx - 1, ny - 1, nz - 1]}, got "
                             f"{b[bad][0].tolist()}")
        mask[b[:, 0], b[:, 1], b[:, 2]] = True
        return mask
    if a.ndim != 1:
        raise ValueError(f"extra_solid: expected flat keys (K,) or boxes (K, 3), got shape "
                         f"{a.shape}")
    k = a.astype(np.int64)
    bad = (k < 0) | (k >= nx * ny * nz)
    if bad.any():
        raise ValueError(f"extra_solid: expected flat keys in 0..{nx * ny * nz - 1}, got "
                         f"{int(k[bad][0])}")
    mask[k % nx, (k // nx) % ny, k // (nx * ny)] = True
    return mask


def _with_extra_solid(room: Room, extra: npt.ArrayLike | Iterable[int] | None
                      ) -> tuple[Room, BoolArray | None]:
    """The room with the extra solid boxes, and which of ``room.sites()`` they remove (S,)
    (``None``: no box added)."""
    if extra is None:
        return room, None
    add = extra_solid_mask(room, extra) & ~room.solid
    if not add.any():
        return room, None
    sites = room.sites()
    removed = add[sites[:, 0], sites[:, 1], sites[:, 2]]
    return Room(room.shape, room.solid | add, room.site_carrying, room.name), removed




@dataclass
class _Outcome:
    record: tuple[State, int, str] | None  # (state, row, "lock" | "move" | "here")
    cost: float
    parent: dict[State, tuple[State, int] | None]
    expanded: int
    limited: bool
    frontier: _Frontier | None = None  # where a limited search stopped (to go on from)


@dataclass
class _Frontier:
    """A search stopped by its phase's budget: every state reached with its cost, parent
    and lower bound, the expanded ones, the goal entries; the next phase goes on from it
    with its own weight (the open states re-keyed) instead of starting again."""

    g_cost: dict[State, float]
    parent: dict[State, tuple[State, int] | None]
    h: dict[State, float]
    closed: set[State]
    goal_best: float
    goal_record: tuple[State, int, str] | None
    heap: list[tuple[float, int, int, Any]] | None = None
    """The open list as it was (the state popped last pushed back), for going on with the
    same weight (a search run in slices of time: exactly the search run at once)."""
    counter: int = 0
    weight: float = math.nan


def _astar(search: _Search, s0: State, h0: float, weight: float, max_expansions: int,
           deadline: float, max_cost: float = math.inf, resume: _Frontier | None = None
           ) -> _Outcome:
    """A* (``weight`` 1: optimal; > 1: weighted, the cost within ``weight`` times the least)
    over (foothold, arrival milestone) states from ``s0``; only walks cheaper than
    ``max_cost`` (the goal bound starts there: a state whose g + h reaches it is pruned).
    ``resume``: go on from where an earlier phase stopped (its open states keyed
    ``g + weight·h`` now; its expanded states stay expanded unless a cheaper path reopens
    them: the walk found is within ``weight`` of the least cost all the same)."""
    goal, goal_rows = search.goal, search.goal_rows
    lock_s = model.LOCK_S

    def at_goal_foothold(f: Foothold) -> bool:
        return goal.matches_site(f.site) and (goal.fixed is None or goal.fixed is f.fixed)

    counter = 0
    heap: list[tuple[float, int, int, Any]]
    if resume is None:
        g_cost: dict[State, float] = {s0: 0.0}
        parent: dict[State, tuple[State, int] | None] = {s0: None}
        h_of: dict[State, float] = {s0: h0}
        closed: set[State] = set()
        heap = [(weight * h0, 0, counter, s0)]
        goal_best = max_cost
        goal_record: tuple[State, int, str] | None = None
    elif resume.heap is not None and resume.weight == weight:  # the same phase, going on
        g_cost, parent, h_of, closed = resume.g_cost, resume.parent, resume.h, resume.closed
        goal_best, goal_record = resume.goal_best, resume.goal_record
        heap, counter = resume.heap, resume.counter
    else:
        g_cost, parent, h_of, closed = resume.g_cost, resume.parent, resume.h, resume.closed
        goal_best, goal_record = resume.goal_best, resume.goal_record
        heap = []
        for st, gv in g_cost.items():
            if st not in closed and gv + h_of[st] < goal_best:
                counter += 1
                heap.append((gv + weight * h_of[st], 0, counter, st))
        if goal_record is not None:
            counter += 1
            heap.append((goal_best, 1, counter, None))
        heapq.heapify(heap)
    expanded = 0
    limited = False
    while heap:
        entry = heapq.heappop(heap)
        _, is_goal, _, item = entry
        if is_goal:
            break  # the cheapest goal entry: every open state costs at least as much
        s: State = item
        if s in closed:
            continue
        if expanded >= max_expansions or time.perf_counter() > deadline:
            limited = True
            heapq.heappush(heap, entry)  # not expanded: open for whoever goes on
            break
        closed.add(s)
        expanded += 1
        fixed_name, site, m = s
        fixed = FIXED_OF[fixed_name]
        f = Foothold(fixed, site)
        g = g_cost[s]
        first = s == s0
        if at_goal_foothold(f) and goal.q_rad is None:
            if g < goal_best:
                goal_best, goal_record = g, (s, m, "here")
                counter += 1
                heapq.heappush(heap, (g, 1, counter, None))
            continue
        fd = search.prepare(f)
        if at_goal_foothold(f) and goal.q_rad is not None:
            dist, _ = search.local(fd, m, goal_best - g)
            gr = goal_rows[fixed]
            c = g + float(dist[gr])
            if c < goal_best:
                goal_best, goal_record = c, (s, gr, "move")
                counter += 1
                heapq.heappush(heap, (c, 1, counter, None))
            dd = dist[fd.dock_rows]
        else:
            dd = search.dock_dist(fd, m, goal_best - g)
        reach_ok = np.isfinite(dd)
        if not first:
            reach_ok &= fd.dock_rows != m  # never re-lock where the walk just unlocked
        gsel = np.nonzero(reach_ok & fd.dock_goal)[0]
        if len(gsel):
            i = int(gsel[np.argmin(dd[gsel])])
            c = g + float(dd[i]) + lock_s
            if c < goal_best:
                goal_best, goal_record = c, (s, int(fd.dock_rows[i]), "lock")
                counter += 1
                heapq.heappush(heap, (c, 1, counter, None))
        c2s = g + dd + 2 * lock_s
        f2s = c2s + fd.dock_h
        keys = c2s + weight * fd.dock_h
        other = fixed.other.value
        for i in np.nonzero(reach_ok & (f2s < goal_best))[0].tolist():
            s2 = (other, fd.dock_site_keys[i], fd.dock_rev[i])
            c2 = float(c2s[i])
            if c2 < g_cost.get(s2, math.inf):
                g_cost[s2] = c2
                parent[s2] = (s, int(fd.dock_rows[i]))
                h_of[s2] = float(fd.dock_h[i])
                closed.discard(s2)  # reopened: the heuristic is admissible, not consistent
                counter += 1
                heapq.heappush(heap, (float(keys[i]), 0, counter, s2))
    if limited:  # the state popped last was not expanded: it is open for the next phase
        return _Outcome(goal_record, goal_best, parent, expanded, limited,
                        _Frontier(g_cost, parent, h_of, closed, goal_best, goal_record,
                                  heap, counter, weight))
    return _Outcome(goal_record, goal_best, parent, expanded, limited)
