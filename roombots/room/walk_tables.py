"""What the walk planner precomputes (:mod:`roombots.room.walk`): per roadmap, the CSR edges,
reversals and free-connector site keys (:func:`tables`); per room, the relaxed foothold graph
(:func:`prepare_room`); and the lower bounds of the time left (:func:`walk_heuristic`, the
graph bound)."""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass
from functools import lru_cache
from typing import Final

import numba
import numpy as np
import numpy.typing as npt

from roombots import model
from roombots.model.constants import BOX, BoolArray, FloatArray, IntArray
from roombots.model.ik import target_from_reach
from roombots.planning.heap import heap_pop, heap_push
from roombots.planning.lookup import default_index
from roombots.planning.roadmap import Roadmap
from roombots.room.footholds import (
    ROOT_TARGET,
    Fixed,
    Foothold,
    cloud2world,
    cloud_q,
    connector2world,
)
from roombots.room.placement import CUBE_ROTATIONS
from roombots.room.room import SIDES, Room
from roombots.room.walk_types import (
    FREE_CONNECTOR,
    WalkGoal,
)

# --- Per-roadmap tables -------------------------------------------------------------------


def _side_index(side: npt.ArrayLike) -> int:
    s = np.asarray(side, dtype=np.int64)
    hit = np.nonzero((SIDES == s[None]).all(axis=1))[0]
    if not len(hit):
        raise ValueError(f"side: expected a unit axis, got {s.tolist()}")
    return int(hit[0])


def _site_rotations() -> FloatArray:
    """Rotation of the frame of ``site 0 0 0 side r`` for each side (6) and roll (4),
    shape (6, 4, 3, 3)."""
    out = np.zeros((6, 4, 3, 3))
    for s, side in enumerate(SIDES):
        for r in range(4):
            out[s, r] = target_from_reach(np.array([0, 0, 0, *side.tolist(), r], float))[:3, :3]
    return out


_SITE_ROT: Final = _site_rotations()


def _rotation_tables() -> tuple[IntArray, IntArray]:
    """For each cube rotation R (24), side s (6) and roll r (4): the side and roll of the
    frame ``R · frame(s, r)``: shapes (24, 6) and (24, 6, 4)."""
    side_t = np.zeros((24, 6), dtype=np.int64)
    roll_t = np.zeros((24, 6, 4), dtype=np.int64)
    for ri, rot in enumerate(CUBE_ROTATIONS):
        for s in range(6):
            s2 = _side_index(rot @ SIDES[s])
            side_t[ri, s] = s2
            for r in range(4):
                m = rot @ _SITE_ROT[s, r]
                err = np.abs(_SITE_ROT[s2] - m[None]).max(axis=(1, 2))
                r2 = int(np.argmin(err))
                assert err[r2] < 1e-9
                roll_t[ri, s, r] = r2
    return side_t, roll_t


_ROT_SIDE, _ROT_ROLL = _rotation_tables()


def frame_site_keys(frames: FloatArray, atol: float = 1e-6) -> tuple[IntArray, IntArray,
                                                                       IntArray, BoolArray]:
    """Integer site keys of connector frames (N, 4, 4): box (N, 3), side index (N,) into
    :data:`~roombots.room.room.SIDES`, roll (N,), and whether the frame is a site frame of
    its grid at all (N,) (on a box side's centre, a site rotation)."""
    f = np.asarray(frames, dtype=np.float64).reshape(-1, 4, 4)
    n = len(f)
    normal = f[:, :3, 0]
    side_v = np.rint(normal).astype(np.int64)
    ok = (np.abs(normal - side_v).max(axis=1) < atol) & (np.abs(side_v).sum(axis=1) == 1)
    side = np.zeros(n, dtype=np.int64)
    roll = np.zeros(n, dtype=np.int64)
    box = np.zeros((n, 3), dtype=np.int64)
    for i in np.nonzero(ok)[0]:
        s = _side_index(side_v[i])
        err = np.abs(_SITE_ROT[s] - f[i, :3, :3][None]).max(axis=(1, 2))
        r = int(np.argmin(err))
        b = f[i, :3, 3] / BOX - 0.5 * side_v[i]
        bi = np.rint(b)
        if err[r] > atol or np.abs(b - bi).max() * BOX > atol:
            ok[i] = False
            continue
        side[i], roll[i], box[i] = s, r, bi.astype(np.int64)
    return box, side, roll, ok


@dataclass(frozen=True, eq=False)
class _Tables:
    """What the walk planner precomputes once per roadmap."""

    offsets: IntArray  # (M + 1,) CSR by source
    order: IntArray  # (E,) edge id at each CSR position
    dst: IntArray  # (E,) CSR order
    words_t: npt.NDArray[np.uint64]  # (n_words, E) edge clouds, CSR order
    base_free: BoolArray  # (E,) CSR order: the move does not self-collide
    duration: FloatArray  # (E,) CSR order
    rev_row: IntArray  # (M,) row of q[::-1]
    move: IntArray  # (M, 6) milestone joints in move units (integers)
    # free connector site keys in the cloud frame, per fixed end (0: C0X, 1: C3X)
    dock_box: tuple[IntArray, IntArray]
    dock_side: tuple[IntArray, IntArray]
    dock_roll: tuple[IntArray, IntArray]
    dock_ok: tuple[BoolArray, BoolArray]
    reach: float  # L: largest distance between the two end connectors (m)
    min_duration: float  # shortest edge duration (s)
    end_speed: float  # v*: largest free-connector displacement per second of any edge (m/s)


_TABLES: weakref.WeakKeyDictionary[Roadmap, _Tables] = weakref.WeakKeyDictionary()


def _end_index(fixed: Fixed) -> int:
    return 0 if fixed is Fixed.C0X else 1


def tables(roadmap: Roadmap) -> _Tables:
    """The per-roadmap tables (built once per roadmap)."""
    t = _TABLES.get(roadmap)
    if t is None:
        t = _build_tables(roadmap)
        _TABLES[roadmap] = t
    return t


def _build_tables(rm: Roadmap) -> _Tables:
    order = rm.out_edges
    move = np.rint(model.move_from_rad(rm.q_rad)).astype(np.int64)
    if np.abs(model.rad_from_move(move) - rm.q_rad).max() > 1e-9:
        raise ValueError("roadmap: the walk planner expects milestones at shape positions "
                         "(whole move units)")
    index = default_index(rm)
    rev = np.empty(rm.n_milestones, dtype=np.int64)
    for r in range(rm.n_milestones):
        row = index.row_of_q(rm.q_rad[r, ::-1].copy())
        if row is None:
            raise ValueError("roadmap: the milestones are not closed under reversal")
        rev[r] = row
    boxes, sides, rolls, oks = [], [], [], []
    reach = 0.0
    ref = ROOT_TARGET
    for fixed in (Fixed.C0X, Fixed.C3X):
        f = Foothold(fixed, ref)
        q_held = cloud_q(f, rm.q_rad)  # cloud_q is its own inverse
        free = connector2world(f, q_held, rm.connection, FREE_CONNECTOR[fixed])
        held = connector2world(f, q_held[:1], rm.connection,
                               FREE_CONNECTOR[fixed.other])[0]
        to_cloud = cloud2world(f).inverse().matrix()
        kb, ks, kr, ok = frame_site_keys(to_cloud[None] @ free)
        boxes.append(kb)
        sides.append(ks)
        rolls.append(kr)
        oks.append(ok)
        reach = max(reach, float(np.linalg.norm(free[:, :3, 3] - held[None, :3, 3],
                                                axis=1).max()))
    return _Tables(
        offsets=rm.out_offsets, order=order,
        dst=np.ascontiguousarray(rm.dst[order]),
        words_t=np.ascontiguousarray(np.asarray(rm.words)[order].T),
        base_free=np.ascontiguousarray(~np.asarray(rm.self_collides, dtype=np.bool_)[order])
        if rm.self_collides is not None else np.ones(len(order), dtype=np.bool_),
        duration=np.ascontiguousarray(np.asarray(rm.duration, dtype=np.float64)[order]),
        rev_row=rev, move=move,
        dock_box=(boxes[0], boxes[1]), dock_side=(sides[0], sides[1]),
        dock_roll=(rolls[0], rolls[1]), dock_ok=(oks[0], oks[1]),
        reach=reach * (1 + 1e-9) + 1e-12,
        min_duration=float(np.min(rm.duration)) if rm.n_edges else 0.0,
        end_speed=float(np.max(np.linalg.norm(rm.end_position[rm.dst] - rm.end_position[
            rm.src], axis=1) / np.asarray(rm.duration))) * (1 + 1e-9) + 1e-12
        if rm.n_edges else math.inf,
    )




def dock_keys(t: _Tables, e: int) -> tuple[IntArray, IntArray]:
    """The distinct free-connector keys ``(box (3), side, roll)`` of end ``e``'s docking
    milestones in the cloud frame, shape (K, 5), and each milestone's key index (M,) (-1:
    not a docking milestone)."""
    keys = np.concatenate([t.dock_box[e], t.dock_side[e][:, None], t.dock_roll[e][:, None]],
                          axis=1)
    ok = t.dock_ok[e]
    uk, inv = np.unique(keys[ok], axis=0, return_inverse=True)
    idx = np.full(len(keys), -1, dtype=np.int64)
    idx[ok] = inv.reshape(-1)
    return uk, idx


_SWAP: weakref.WeakKeyDictionary[Roadmap, tuple[FloatArray, FloatArray]] = (
    weakref.WeakKeyDictionary())


def swap_move_bound(roadmap: Roadmap) -> tuple[FloatArray, FloatArray]:
    """Per end held (0: C0X, 1: C3X): the least move time (s) from each milestone ``m`` to a
    docking milestone ``d != m`` of each free-connector key ``k`` (:func:`dock_keys`), shape
    (M, K), inf where none is reachable: shortest paths over the roadmap's edges that do not
    self-collide, ignoring every obstacle and milestone validity (a relaxation: a lower
    bound of the move before any lock from a state at ``m``; the walk never re-locks at
    the milestone it arrived at). Computed once per roadmap (all-pairs Dijkstra)."""
    out = _SWAP.get(roadmap)
    if out is not None:
        return out
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import dijkstra

    t = tables(roadmap)
    m = len(t.offsets) - 1
    src = np.repeat(np.arange(m), np.diff(t.offsets))
    ok = t.base_free
    g = csr_matrix((t.duration[ok], (src[ok], t.dst[ok])), shape=(m, m))
    d0 = np.asarray(dijkstra(g, directed=True))  # (M, M); inf unreachable
    np.fill_diagonal(d0, np.inf)  # d != m
    res = []
    for e in (0, 1):
        uk, idx = dock_keys(t, e)
        rows = np.nonzero(idx >= 0)[0]
        rows = rows[np.argsort(idx[rows], kind="stable")]
        starts = np.searchsorted(idx[rows], np.arange(len(uk)))
        res.append(np.ascontiguousarray(np.minimum.reduceat(d0[:, rows], starts, axis=1)
                                        if len(rows) else np.zeros((m, 0))))
    out = (res[0], res[1])
    _SWAP[roadmap] = out
    return out


@numba.njit(cache=True, nogil=True)
def _lookahead_kernel(fwd_offsets: IntArray, fwd_dst: IntArray, fwd_key: IntArray,
                      swap0: FloatArray, swap1: FloatArray, h_at: FloatArray,
                      at_goal: BoolArray, fid: IntArray, row: IntArray) -> FloatArray:
    """For states (foothold ``fid[i]``, milestone ``row[i]``) (N,): 0 at a goal foothold,
    else the least over the foothold's relaxed swaps ``p`` of the move bound
    ``swap[row, key[p]]`` plus ``h_at[dst[p]]`` (the lock(s) and the graph bound from
    there), shape (N,)."""
    out = np.empty(fid.shape[0])
    for i in range(fid.shape[0]):
        f = fid[i]
        if at_goal[f]:
            out[i] = 0.0
            continue
        sw = swap0 if f % 2 == 0 else swap1
        best = np.inf
        r = row[i]
        for p in range(fwd_offsets[f], fwd_offsets[f + 1]):
            c = sw[r, fwd_key[p]] + h_at[fwd_dst[p]]
            if c < best:
                best = c
        out[i] = best
    return out


def _site_position(site: tuple[int, ...]) -> FloatArray:
    return (np.asarray(site[:3], dtype=np.float64) + 0.5 * np.asarray(site[3:6])) * BOX


def walk_heuristic(fixed_pos: FloatArray, free_pos: FloatArray, goal_pos: FloatArray,
                   reach: float, min_move_s: float, end_speed: float, first: bool) -> float:
    """A lower bound of the time left from a state whose fixed connector is at
    ``fixed_pos`` and free connector at ``free_pos`` to a lock on (or a foothold at) the
    goal site at ``goal_pos`` (metres, room).

    - Locks: each swap moves the fixed connector by at most ``reach`` = L, so with
      ``d = |fixed - goal| > 0`` at least ``k = ceil(d / L)`` locks, ``k - 1`` unlocks and
      ``k`` moves (each of at least ``min_move_s``, but for the first from the start, which
      may lock at once) remain.
    - Travel: phase i moves the free end from b_i to the next dock a_(i+1), and after a swap
      the free end is the old fixed one (b_i = a_(i-1)); the docks a_1, a_3, ... chain from
      b_0 and a_0, a_2, ... from a_0; one chain ends at the goal, the other within L of it.
      So the free connector travels at least ``min(|b0 - g| + max(0, |a0 - g| - L),
      |a0 - g| + max(0, |b0 - g| - L))``, at most ``end_speed`` m per second of edge time
      (the largest displacement per second of any edge).

    Both terms count different parts of the cost (lock time, move time), so their sum is a
    lower bound; 0 when the fixed connector is on the goal site."""
    return float(heuristic_many(np.asarray(fixed_pos)[None], free_pos, goal_pos, reach,
                                min_move_s, end_speed, first)[0])


def heuristic_many(fixed_pos: FloatArray, free_pos: FloatArray, goal_pos: FloatArray,
                   reach: float, min_move_s: float, end_speed: float, first: bool
                   ) -> FloatArray:
    """:func:`walk_heuristic` of N states, fixed connectors at ``fixed_pos`` (N, 3), free
    connectors at ``free_pos`` (N, 3) or (3,), shape (N,)."""
    d_a = np.linalg.norm(fixed_pos - goal_pos[None], axis=1)
    d_b = np.linalg.norm(np.broadcast_to(free_pos, fixed_pos.shape) - goal_pos[None], axis=1)
    k = np.maximum(1, np.ceil(d_a / reach - 1e-9))
    locks = (2 * k - 1) * model.LOCK_S
    travel = np.minimum(d_b + np.maximum(0.0, d_a - reach),
                        d_a + np.maximum(0.0, d_b - reach)) / end_speed
    moves = np.maximum(k * min_move_s - (min_move_s if first else 0.0), travel)
    out: FloatArray = np.where(d_a <= 1e-9, 0.0, (locks + moves) * (1 - 1e-9))
    return out


# --- The relaxed foothold graph (a lower bound per foothold) -------------------------------


@dataclass(frozen=True, eq=False)
class _RoomGraph:
    """Every foothold of a room and the swaps between them that the geometry allows,
    ignoring collisions and the milestones' reachability (a relaxation of the walk).

    Foothold ids: ``(site index * 4 + roll) * 2 + end`` (end 0: C0X held, 1: C3X held) over
    ``room.sites()``. An edge ``u -> v``: some milestone held at ``u`` has its free connector
    on ``v``'s site with ``v``'s roll (``v`` holds the other end)."""

    sites: IntArray  # (S, 6)
    site_id: IntArray  # (nx, ny, nz, 6) index into sites, or -1
    src: IntArray  # (G,)
    dst: IntArray  # (G,)
    rev_offsets: IntArray  # (n_footholds + 1,) the reversed edges as CSR by ``dst`` ...
    rev_src: IntArray  # (G,) ... to their ``src``
    key: IntArray  # (G,) the edge's free-connector key (:func:`dock_keys` of src's end)
    fwd_offsets: IntArray  # (n_footholds + 1,) the edges as CSR by ``src`` (their order)

    @property
    def n_footholds(self) -> int:
        return len(self.sites) * 8

    def fid(self, f: Foothold) -> int:
        sid = int(self.site_id[(*f.site[:3], _side_index(f.site[3:6]))])
        return (sid * 4 + f.site[6]) * 2 + _end_index(f.fixed)


@lru_cache(maxsize=8)
def _room_graph(room: Room, roadmap: Roadmap) -> _RoomGraph:
    t = tables(roadmap)
    sites = room.sites()
    site_id = np.full((*room.shape, 6), -1, dtype=np.int64)
    if len(sites):
        si = (SIDES[None] == sites[:, None, 3:6]).all(axis=2).argmax(axis=1)
        site_id[sites[:, 0], sites[:, 1], sites[:, 2], si] = np.arange(len(sites))
    srcs: list[IntArray] = []
    dsts: list[IntArray] = []
    n_f = len(sites) * 8
    fid = np.arange(n_f)
    sid_of, roll_of, end_of = fid // 8, (fid // 2) % 4, fid % 2
    # A foothold's placement: the rotation depends on (end, side, roll) only, the shift is
    # the site's box (docs/room.md), so 48 reference placements give them all.
    rot_table = np.zeros((2, 6, 4), dtype=np.int64)
    for e, fixed in enumerate((Fixed.C0X, Fixed.C3X)):
        for si, side in enumerate(SIDES.tolist()):
            for r in range(4):
                p = cloud2world(Foothold(fixed, (0, 0, 0, *side, r)))
                assert p.shift == (0, 0, 0)
                rot_table[e, si, r] = p.rotation_index
    site_side = (SIDES[None] == sites[:, None, 3:6]).all(axis=2).argmax(axis=1)
    rot_of = rot_table[end_of, site_side[sid_of], roll_of]
    shift_of = sites[sid_of, :3]
    shape = np.asarray(room.shape)
    keys_out: list[IntArray] = []
    for e in (0, 1):
        keys, _ = dock_keys(t, e)  # (K, 5) distinct free-connector keys
        for ri in range(24):
            us = np.nonzero((end_of == e) & (rot_of == ri))[0]
            if not len(us):
                continue
            rot = CUBE_ROTATIONS[ri]
            box = (keys[:, :3] @ rot.T)[None] + shift_of[us][:, None, :]  # (U, K, 3)
            side = np.broadcast_to(_ROT_SIDE[ri][keys[:, 3]], box.shape[:2])
            r2 = np.broadcast_to(_ROT_ROLL[ri, keys[:, 3], keys[:, 4]], box.shape[:2])
            inside = ((box >= 0) & (box < shape)).all(axis=2)
            ui, ki = np.nonzero(inside)
            b = box[ui, ki]
            target = site_id[b[:, 0], b[:, 1], b[:, 2], side[ui, ki]]
            ok = (target >= 0) & (target != sid_of[us][ui])
            srcs.append(us[ui[ok]])
            dsts.append((target[ok] * 4 + r2[ui, ki][ok]) * 2 + (1 - e))
            keys_out.append(ki[ok])
    src = np.concatenate([np.zeros(0, dtype=np.int64), *srcs])
    dst = np.concatenate([np.zeros(0, dtype=np.int64), *dsts])
    key = np.concatenate([np.zeros(0, dtype=np.int64), *keys_out])
    pairs, first = np.unique(src * max(n_f, 1) + dst, return_index=True)
    src, dst, key = pairs // max(n_f, 1), pairs % max(n_f, 1), key[first]
    order = np.argsort(dst, kind="stable")
    rev_offsets = np.concatenate([[0], np.cumsum(np.bincount(dst, minlength=n_f))])
    fwd_offsets = np.concatenate([[0], np.cumsum(np.bincount(src, minlength=n_f))])
    return _RoomGraph(sites, site_id, src, dst, rev_offsets.astype(np.int64),
                      np.ascontiguousarray(src[order]), np.ascontiguousarray(key),
                      fwd_offsets.astype(np.int64))


def prepare_room(room: Room, roadmap: Roadmap) -> int:
    """Build (and cache, per room and roadmap) the relaxed foothold graph now, instead of on
    the room's first query; returns its number of footholds."""
    tables(roadmap)
    return _room_graph(room, roadmap).n_footholds


@numba.njit(cache=True, nogil=True)
def _bound_kernel(offsets: IntArray, targets: IntArray, is_goal: BoolArray, alive: BoolArray,
                  w_goal: float, w_other: float) -> FloatArray:
    """Multi-source Dijkstra over the reversed foothold graph (CSR ``offsets``, ``targets``)
    from every alive goal foothold (distance 0), through alive footholds only; an edge out of
    ``v`` costs ``w_goal`` when ``v`` holds the goal, else ``w_other``; shape (n,)."""
    n = offsets.shape[0] - 1
    dist = np.full(n, np.inf)
    done = np.zeros(n, dtype=np.bool_)
    cap = targets.shape[0] + n + 1
    keys = np.empty(cap)
    nodes = np.empty(cap, dtype=np.int64)
    size = 0
    for v in range(n):
        if is_goal[v] and alive[v]:
            dist[v] = 0.0
            keys[size] = 0.0
            nodes[size] = v
            size += 1
    while size > 0:
        k = keys[0]
        v = nodes[0]
        size = heap_pop(keys, nodes, size)
        if done[v] or k > dist[v]:
            continue
        done[v] = True
        w = w_goal if is_goal[v] else w_other
        for p in range(offsets[v], offsets[v + 1]):
            u = targets[p]
            if not alive[u] or done[u]:
                continue
            nd = k + w
            if nd < dist[u]:
                dist[u] = nd
                size = heap_push(keys, nodes, size, nd, u)
    return dist


def _graph_bound(graph: _RoomGraph, goal: WalkGoal, min_move_s: float,
                 removed: BoolArray | None = None) -> FloatArray:
    """For every foothold id, a lower bound of the time to the goal (inf: unreachable even
    in the relaxed graph), shape (n_footholds,): a reversed Dijkstra from the footholds
    that hold the goal site (compiled, over the graph's reversed CSR); a swap costs at least
    ``2 LOCK_S`` and one move, the last lock ``LOCK_S`` and one move. ``removed`` (S,): sites
    of the graph that are no sites of the room planned in (their free box made solid): their
    footholds and swaps are left out."""
    n = graph.n_footholds
    is_goal = _goal_mask(graph, goal)
    alive = (np.ones(n, dtype=np.bool_) if removed is None
             else ~removed[np.arange(n) // 8])
    if not (is_goal & alive).any():
        return np.full(n, np.inf)
    lock_s = model.LOCK_S
    dist = _bound_kernel(graph.rev_offsets, graph.rev_src, is_goal, alive,
                         lock_s + min_move_s, 2 * lock_s + min_move_s)
    out: FloatArray = dist * (1 - 1e-9)
    return out


def goal_footholds(graph: _RoomGraph, goal: WalkGoal, removed: BoolArray | None = None
                   ) -> BoolArray:
    """Which foothold ids hold the goal (and are alive), shape (n_footholds,)."""
    is_goal = _goal_mask(graph, goal)
    if removed is not None:
        is_goal &= ~removed[np.arange(graph.n_footholds) // 8]
    return is_goal


_FOOTHOLD_SITES: weakref.WeakKeyDictionary[_RoomGraph, IntArray] = weakref.WeakKeyDictionary()


def _foothold_sites(graph: _RoomGraph) -> IntArray:
    """Each foothold id's site with its roll, shape (n_footholds, 7) (once per graph)."""
    out = _FOOTHOLD_SITES.get(graph)
    if out is None:
        fid = np.arange(graph.n_footholds)
        out = np.ascontiguousarray(np.concatenate([graph.sites[fid // 8],
                                                   ((fid // 2) % 4)[:, None]], axis=1))
        out.setflags(write=False)
        _FOOTHOLD_SITES[graph] = out
    return out


def _goal_mask(graph: _RoomGraph, goal: WalkGoal) -> BoolArray:
    """Which foothold ids (site id * 8 + roll * 2 + end) hold the goal site (its roll and
    end when the goal names them), shape (n_footholds,)."""
    full = _foothold_sites(graph)
    k = len(goal.site)
    out: BoolArray = (full[:, :k] == np.asarray(goal.site)[None]).all(axis=1)
    if goal.fixed is not None:
        out &= (np.arange(graph.n_footholds) % 2) == _end_index(goal.fixed)
    return out


def lookahead_bound(graph: _RoomGraph, swap: tuple[FloatArray, FloatArray],
                    graph_h: FloatArray, at_goal: BoolArray, fid: IntArray, row: IntArray
                    ) -> FloatArray:
    """A lower bound of the time to the goal from states (foothold id ``fid``, arrival
    milestone ``row``) (N,) that may not re-lock at ``row``: the first swap's move bounded
    from the state's own milestone (:func:`swap_move_bound`) instead of by the shortest
    edge, then its lock (``LOCK_S``, and the unlock ``LOCK_S`` unless it holds the goal)
    and the graph bound ``graph_h`` after it; shape (N,). Never below
    ``graph_h[fid]`` (each swap's move is at least one edge)."""
    lock_s = model.LOCK_S
    h_at = np.where(at_goal, lock_s, 2 * lock_s) + graph_h / (1 - 1e-9)
    out: FloatArray = _lookahead_kernel(
        graph.fwd_offsets, graph.dst, graph.key, swap[0], swap[1], h_at, at_goal,
        np.ascontiguousarray(fid, dtype=np.int64), np.ascontiguousarray(row, dtype=np.int64)
    ) * (1 - 1e-9)
    return out
