"""Walking a room: locomotion plans of moves, locks and unlocks over sites (issue 14).

A metamodule stands on a **foothold** (one end locked on a site, :mod:`roombots.room.footholds`)
at a milestone. A walk is a sequence of steps:

- ``move``: a collision-free path in the roadmap of the current foothold (the room mapped into
  the foothold's cloud frame, :func:`roombots.room.occupancy.foothold_occupancy`), ending, when
  a lock follows, with the free end's connector frame equal to a site frame; the last move
  before a lock is the docking approach of report 2.3 (``moveVC`` / ``movebwVC``: the rule of
  2.4, direct under 0.05 rad of docking angle, else the virtual connector), checked in the room
  too;
- ``lock``: the free end connector locks on the site it is on (any of its four rolls);
- ``unlock``: the fixed end unlocks while the other end is locked: the fixed end swaps, the new
  foothold is (the other connector, that site), the joints unchanged.

Cost = total time: each move under the motion law (the roadmap's edge durations) plus
``model.LOCK_S`` per lock and per unlock.

**Search.** A* over states (foothold, arrival milestone). Expanding a state runs *one*
multi-goal Dijkstra in the local roadmap (edges masked by one vectorised AND of the foothold's
occupancy with every edge cloud, :func:`roombots.planning.planner.free_edges`, once per
foothold) to every milestone; each reachable **docking milestone** (its free connector frame
on a site of the room, precomputed per roadmap as integer site keys in the cloud frame and
placed per foothold by the foothold's :class:`~roombots.room.placement.Placement`) gives a
successor: lock there, unlock the fixed end, stand on the new foothold at the same joints.
The heuristic is a consistent lower bound from the distance of the fixed connector to the
goal site: every foothold swap moves the fixed connector by at most ``L`` (the largest
distance between the two end connectors over the milestones), so at least
``k = ceil(d / L)`` locks, ``k - 1`` unlocks and ``k`` moves of at least the shortest edge
duration remain (one move fewer from the start, which may lock at once). The search stops at
``max_expansions`` states or ``max_ms`` (``limit_reached``, never ``no_path`` then); a walk
found is optimal for this cost (``optimal``). The approach segments of the docking moves
replace the last edge of those moves after the search (``duration_s`` is the executed time;
``cost_s`` the search cost of the walk).

Every step is re-verified in the room before the result is returned (:func:`verify_walk`):
each move's clouds mapped into room boxes vs the solid boxes (everything outside the room is
solid), each lock's connector frame vs its site frame within the docking tolerances (3 mm,
0.05 rad), each unlock only while the other end is locked.

**Program.** The walk as a program of the instruction language (:attr:`WalkResult.program`),
runnable by :func:`roombots.programs.runner.run_program` from the start joints with the room's
solid boxes (and a shell of boxes around the room) as its occupancy in the program frame:
the start root frame (:func:`walk_occupancy`). The runner always starts rooted at C0X: a walk
that starts held at C3X begins with ``lock 1 C3X`` / ``unlock 0 C0X`` (no-ops for the robot,
which is already held at C3X; they make the runner's root C3X in the same frame).
"""

from __future__ import annotations

import enum
import heapq
import math
import time
import weakref
from collections import OrderedDict
from collections.abc import Iterable
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Final

import numba
import numpy as np
import numpy.typing as npt

from roombots import model
from roombots.clouds.api import DEFAULT_CLOUD, CloudSettings, compute_clouds
from roombots.model.constants import BOX, BoolArray, Connection, FloatArray, IntArray
from roombots.model.ik import target_from_reach
from roombots.planning.lookup import default_index
from roombots.planning.planner import valid_milestones
from roombots.planning.roadmap import Roadmap
from roombots.programs.docking import (
    DEFAULT_DOCKING,
    ApproachMethod,
    ApproachStatus,
    Chain,
    Goal,
    docking_angle,
    plan_approach,
)
from roombots.room.footholds import (
    ROOT_TARGET,
    Fixed,
    Foothold,
    Site,
    c3x_root2world,
    check_site,
    cloud2world,
    cloud_q,
    connector2world,
    site2world,
    site_placement,
)
from roombots.room.occupancy import foothold_occupancy
from roombots.room.placement import CUBE_ROTATIONS, Placement
from roombots.room.room import SIDES, Room

POSITION_TOLERANCE: Final = 0.003
"""A lock's connector origin within this of its site origin (m): the docking tolerance."""
ANGLE_TOLERANCE: Final = 0.05
"""... and its frame within this angle of the site frame (rad)."""
FREE_CONNECTOR: Final = {Fixed.C0X: model.END_CONNECTOR_INDEX,
                         Fixed.C3X: model.ROOT_CONNECTOR_INDEX}
"""Index (0..19) of the free connector for each fixed end."""
_MODULE_OF: Final = {Fixed.C0X: 0, Fixed.C3X: 1}


class WalkStatus(enum.StrEnum):
    """Outcome of a walk query."""

    FOUND = "found"
    NO_PATH = "no_path"
    INVALID_START = "invalid_start"
    """The start is not a foothold of the room at a free milestone (``reason`` says why)."""
    INVALID_GOAL = "invalid_goal"
    LIMIT_REACHED = "limit_reached"
    """``max_expansions`` or ``max_ms`` stopped the search before it could decide."""


@dataclass(frozen=True)
class WalkSettings:
    """Parameters of the walk planner (defaults beside them)."""

    max_expansions: int = 100_000
    """Bound on (foothold, milestone) states expanded."""
    max_ms: float = 10_000.0
    """Bound on the wall time of the search (ms)."""
    approach: bool = True
    """Dock with the approach of report 2.3 (``moveVC``) where it is free in the room."""
    verify: bool = True
    """Re-verify every step in the room before returning (a failure is a bug: it raises)."""
    weights: tuple[float, ...] = (1.0, 3.0, 8.0)
    """The search runs in phases: A* with these heuristic weights in turn (key g + w·h; 1.0
    is optimal, w > 1 finds a walk within w times the least cost, ``optimal`` False), each
    started afresh (the prepared footholds are kept) when the one before stops at its ..."""
    phase_expansions: tuple[int, ...] = (50, 3_000)
    """... budget of states; the last phase has what is left of ``max_expansions``."""

    def __post_init__(self) -> None:
        if not (isinstance(self.max_expansions, int) and self.max_expansions >= 1):
            raise ValueError(f"max_expansions: expected an integer >= 1, got "
                             f"{self.max_expansions!r}")
        if not (math.isfinite(self.max_ms) and self.max_ms > 0):
            raise ValueError(f"max_ms: expected a finite number > 0, got {self.max_ms!r}")
        if not self.weights or not all(math.isfinite(w) and w >= 1.0 for w in self.weights):
            raise ValueError(f"weights: expected finite numbers >= 1, got {self.weights!r}")
        if len(self.phase_expansions) < len(self.weights) - 1 or any(
                n < 1 for n in self.phase_expansions):
            raise ValueError(f"phase_expansions: expected {len(self.weights) - 1} budgets "
                             f">= 1, got {self.phase_expansions!r}")


DEFAULT_WALK = WalkSettings()
OPTIMAL_FIRST: Final = WalkSettings(phase_expansions=(400, 3_000))
"""Optimal A* for 400 states before the weighted phases (the default budget is 50: the
weighted phase finds most walks in a few dozen states, where proving the least cost of a long
walk takes hundreds): more walks proved optimal, slower."""


@dataclass(frozen=True)
class WalkStart:
    """Where a walk starts: ``fixed`` locked on ``site`` (7 integers) at joints ``q_rad`` (6,)
    (a milestone, forward servo order)."""

    fixed: Fixed
    site: Site
    q_rad: FloatArray

    def __post_init__(self) -> None:
        object.__setattr__(self, "fixed", Fixed.parse(self.fixed, "start.fixed"))
        object.__setattr__(self, "site", check_site(self.site, "start.site"))
        q = np.asarray(self.q_rad, dtype=np.float64)
        if q.shape != (6,) or not np.isfinite(q).all():
            raise ValueError(f"start.q: expected 6 finite numbers, got {q.tolist()}")
        object.__setattr__(self, "q_rad", q)

    @property
    def foothold(self) -> Foothold:
        return Foothold(self.fixed, self.site)


@dataclass(frozen=True)
class WalkGoal:
    """Where a walk ends: a connector locked on ``site`` (6 integers: any roll; 7: that roll);
    ``fixed``: which end (``None``: either); ``q_rad``: the final joint vector (6,), or
    ``None`` (any)."""

    site: tuple[int, ...]
    fixed: Fixed | None = None
    q_rad: FloatArray | None = None

    def __post_init__(self) -> None:
        s = self.site
        n = len(s) if isinstance(s, list | tuple | np.ndarray) else 0
        object.__setattr__(self, "site", check_site(s, "goal.site", roll=n == 7))
        if self.fixed is not None:
            object.__setattr__(self, "fixed", Fixed.parse(self.fixed, "goal.fixed"))
        if self.q_rad is not None:
            q = np.asarray(self.q_rad, dtype=np.float64)
            if q.shape != (6,) or not np.isfinite(q).all():
                raise ValueError(f"goal.q: expected 6 finite numbers, got {q.tolist()}")
            object.__setattr__(self, "q_rad", q)

    def matches_site(self, site: tuple[int, ...]) -> bool:
        """Whether a site (7) is the goal site (roll ignored unless the goal gives one)."""
        return tuple(site[:len(self.site)]) == tuple(self.site)


@dataclass(frozen=True)
class MoveStep:
    """A move with ``fixed`` held on ``site``.

    Attributes:
        q_path: joint vectors (rad, forward servo order), shape (K, 6): the current joints
            first, then one roadmap edge (or approach segment) apart.
        q_move: the same in move units, shape (K, 6).
        cloud: the room boxes it sweeps, shape (C, 3), sorted.
        duration_s: its time under the motion law.
        approach: ``none`` (no lock follows), ``vc`` / ``direct`` (the approach of report
            2.3 by the rule of 2.4), or ``direct_fallback`` (the approach would not be free
            in the room or could not be planned: the roadmap's direct last edge).
        edge_ids: the roadmap edges (cloud frame) of its direct part.
    """

    fixed: Fixed
    site: Site
    q_path: FloatArray
    q_move: FloatArray
    cloud: IntArray
    duration_s: float
    approach: str
    edge_ids: IntArray
    kind: str = "move"


@dataclass(frozen=True)
class LockStep:
    """The free end ``connector`` locks on ``site`` (7)."""

    connector: Fixed
    site: Site
    kind: str = "lock"


@dataclass(frozen=True)
class UnlockStep:
    """``connector`` unlocks (the other end is locked): it becomes the free end."""

    connector: Fixed
    kind: str = "unlock"


WalkStep = MoveStep | LockStep | UnlockStep


@dataclass(frozen=True)
class WalkResult:
    """The outcome of one walk query (VAMP-style: a value, never an exception).

    Attributes:
        status: what happened; ``reason``: why (invalid start/goal, limits).
        steps: the walk (empty unless found).
        program: the walk in the instruction language ("" unless found).
        duration_s: executed time of the walk (moves with their approaches, locks, unlocks).
        cost_s: the search cost of the walk (edge durations + LOCK_S per lock/unlock).
        footholds_expanded: (foothold, milestone) states expanded.
        footholds_prepared: distinct footholds whose occupancy was masked.
        clouds_checked: edge clouds ANDed with a foothold occupancy, plus approach clouds.
        elapsed_ms: wall time of the query.
        optimal: ``cost_s`` is proved least (A* with a consistent heuristic).
        verified: every step re-verified in the room.
        start: the start; ``program2world``: the program frame (the start root frame)
            placed in the room.
        final_q_rad: the joints at the end (6,), or ``None``.
    """

    status: WalkStatus
    steps: tuple[WalkStep, ...]
    program: str
    duration_s: float
    cost_s: float
    footholds_expanded: int
    footholds_prepared: int
    clouds_checked: int
    elapsed_ms: float
    optimal: bool
    verified: bool
    reason: str = ""
    start: WalkStart | None = None
    program2world: Placement | None = None
    final_q_rad: FloatArray | None = None
    q_start_rad: FloatArray | None = None
    """The start joints as the program starts from them (whole move units, the walk's
    path[0]): pass it to the runner as ``q_start``."""

    @property
    def found(self) -> bool:
        return self.status is WalkStatus.FOUND

    @property
    def n_locks(self) -> int:
        return sum(isinstance(s, LockStep) for s in self.steps)

    @property
    def n_unlocks(self) -> int:
        return sum(isinstance(s, UnlockStep) for s in self.steps)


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
                     valid: BoolArray, source: int, cutoff: float
                     ) -> tuple[FloatArray, IntArray, int]:
    """Shortest times from ``source`` to every milestone over the free CSR edges into valid
    milestones, up to ``cutoff`` (beyond it: inf); returns (dist (M,), predecessor CSR
    position (M,), milestones settled)."""
    m = offsets.shape[0] - 1
    dist = np.full(m, np.inf)
    pred = np.full(m, -1, dtype=np.int64)
    done = np.zeros(m, dtype=np.bool_)
    cap = dst.shape[0] + 1
    keys = np.empty(cap)
    nodes = np.empty(cap, dtype=np.int64)
    size = 1
    keys[0] = 0.0
    nodes[0] = source
    dist[source] = 0.0
    settled = 0
    while size > 0:
        k = keys[0]
        n = nodes[0]
        size -= 1
        keys[0] = keys[size]
        nodes[0] = nodes[size]
        i = 0
        while True:
            left = 2 * i + 1
            if left >= size:
                break
            child = left
            if left + 1 < size and keys[left + 1] < keys[left]:
                child = left + 1
            if keys[i] <= keys[child]:
                break
            keys[child], keys[i] = keys[i], keys[child]
            nodes[child], nodes[i] = nodes[i], nodes[child]
            i = child
        if done[n] or k > dist[n]:
            continue
        if k > cutoff:
            break
        done[n] = True
        settled += 1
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
                j = size
                keys[j] = nd
                nodes[j] = v
                size += 1
                while j > 0:
                    parent = (j - 1) >> 1
                    if keys[parent] <= keys[j]:
                        break
                    keys[parent], keys[j] = keys[j], keys[parent]
                    nodes[parent], nodes[j] = nodes[j], nodes[parent]
                    j = parent
    for i in range(m):
        if not done[i]:
            dist[i] = np.inf
    return dist, pred, settled


@dataclass(frozen=True, eq=False)
class _FootholdBase:
    """What a foothold gives whatever the goal (cached per room, :class:`_RoomCache`)."""

    placement: Placement
    free_bits: npt.NDArray[np.uint8]  # (ceil(E / 8),) free CSR edges, packed (little)
    valid: BoolArray  # (M,)
    dock_rows: IntArray  # (D,) docking milestones (cloud-frame rows)
    dock_sites: IntArray  # (D, 7) the room site each one's free connector is on
    dock_fid: IntArray  # (D,) the foothold id (relaxed graph) after lock + unlock
    dock_states: list[tuple[Fixed, Site, int]]  # (D,) the state after lock + unlock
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
    dock_states: list[tuple[Fixed, Site, int]]  # (D,) the state after lock + unlock
    dock_h: FloatArray  # (D,) heuristic of each of those states
    dock_goal: BoolArray  # (D,) locking there reaches the goal
    shared: bool  # its base data is the base room's (no extra solid box in its reach)


def _site_lookup(room: Room) -> BoolArray:
    """Whether (box, side) is a site of the room, shape (nx, ny, nz, 6)."""
    out = np.zeros((*room.shape, 6), dtype=np.bool_)
    s = room.sites()
    if len(s):
        si = (SIDES[None] == s[:, None, 3:6]).all(axis=2).argmax(axis=1)
        out[s[:, 0], s[:, 1], s[:, 2], si] = True
    return out


class _RoomCache:
    """Per room and roadmap, kept across queries: the site lookup, each foothold's
    goal-independent data (LRU, :data:`FOOTHOLD_CACHE`) and each (foothold, milestone)'s
    local Dijkstra distances to its docking milestones (LRU, :data:`DIJKSTRA_CACHE`)."""

    def __init__(self, room: Room) -> None:
        self.sites = _site_lookup(room)
        self.footholds: OrderedDict[Foothold, _FootholdBase] = OrderedDict()
        self.dist: OrderedDict[tuple[Foothold, int], tuple[float, FloatArray]] = OrderedDict()


FOOTHOLD_CACHE: Final = 4096
"""Footholds kept per room (about 11 kB each with the default database)."""
DIJKSTRA_CACHE: Final = 100_000
"""(foothold, milestone) local searches kept per room (their docking distances)."""


@lru_cache(maxsize=8)
def _room_cache(room: Room, roadmap: Roadmap) -> _RoomCache:
    return _RoomCache(room)


def clear_room_caches() -> None:
    """Forget every room's cached footholds and local searches (and relaxed graphs): the
    next query of a room starts cold (benchmarks measure both)."""
    _room_cache.cache_clear()
    _room_graph.cache_clear()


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
        self.sites = self.shared.sites if self.added is None else _site_lookup(room)
        self.cache: dict[Foothold, _FootholdData] = {}
        self.own_dist: dict[tuple[Foothold, int], tuple[float, FloatArray]] = {}
        self.clouds_checked = 0
        self.goal = goal
        self.goal_rows = goal_rows
        self.goal_pos = _site_position(goal.site)
        # The relaxed graph of the base room (cached per room), its sites ``removed`` by the
        # extra solid boxes masked out: the graph of ``room`` itself, numbered as the base's.
        self.graph = _room_graph(base, roadmap)
        self.graph_h = _graph_bound(self.graph, goal, self.t.min_duration, removed)
        g = roadmap.grid
        self.grid_lo = np.asarray(g.lo, dtype=np.int64)
        self.grid_hi = self.grid_lo + np.asarray(g.shape, dtype=np.int64) - 1

    def _reaches_added(self, p: Placement) -> bool:
        """Whether the foothold grid placed by ``p`` holds an added solid box."""
        if self.added is None or not len(self.added):
            return False
        a = p.rotation @ self.grid_lo
        b = p.rotation @ self.grid_hi
        lo = np.minimum(a, b) + p.shift_array
        hi = np.maximum(a, b) + p.shift_array
        return bool(((self.added >= lo) & (self.added <= hi)).all(axis=1).any())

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
        other = f.fixed.other
        states = [(other, tuple(v), r) for v, r in
                  zip(dock_sites.tolist(), t.rev_row[rows].tolist(), strict=True)]
        pos = (dock_sites[:, :3] + 0.5 * dock_sites[:, 3:6]) * BOX
        return _FootholdBase(p, np.packbits(free, bitorder="little"), valid, rows,
                             dock_sites, fid, states, pos)  # type: ignore[arg-type]

    def prepare(self, f: Foothold) -> _FootholdData:
        fd = self.cache.get(f)
        if fd is not None:
            return fd
        t, rm = self.t, self.rm
        p = cloud2world(f)
        self.clouds_checked += rm.n_edges
        shared = not self._reaches_added(p)
        if shared:
            cache = self.shared.footholds
            fb = cache.get(f)
            if fb is None:
                fb = self._base(f, p, self.room, self.sites)
                cache[f] = fb
                if len(cache) > FOOTHOLD_CACHE:
                    cache.popitem(last=False)
            else:
                cache.move_to_end(f)
        else:
            fb = self._base(f, p, self.room, self.sites)
        free = np.unpackbits(fb.free_bits, count=len(t.order), bitorder="little").view(
            np.bool_)
        other = f.fixed.other
        dock_h = np.maximum(heuristic_many(fb.dock_pos, _site_position(f.site), self.goal_pos,
                                           t.reach, t.min_duration, t.end_speed, False),
                            self.graph_h[fb.dock_fid])
        goal = self.goal
        n = len(goal.site)
        dock_goal = (fb.dock_sites[:, :n] == np.asarray(goal.site)[None]).all(axis=1)
        if goal.fixed is not None and goal.fixed is not other:
            dock_goal[:] = False
        if goal.q_rad is not None:
            dock_goal &= fb.dock_rows == self.goal_rows[f.fixed]
        fd = _FootholdData(f, p, free, fb.valid, fb.dock_rows, fb.dock_sites,
                           fb.dock_states, dock_h, dock_goal, shared)
        self.cache[f] = fd
        return fd

    def dock_dist(self, fd: _FootholdData, source: int, cutoff: float) -> FloatArray:
        """The local Dijkstra's times from ``source`` to each docking milestone of ``fd``
        (D,), inf beyond ``cutoff``: from the room's cache when a search from there went as
        far (distances of settled milestones do not depend on the cutoff)."""
        key = (fd.foothold, source)
        cache = self.shared.dist if fd.shared else self.own_dist
        hit = cache.get(key)
        if hit is not None and hit[0] >= cutoff:
            if fd.shared:
                self.shared.dist.move_to_end(key)
            dd = hit[1]
            return dd if hit[0] == cutoff else np.where(dd <= cutoff, dd, np.inf)
        dist, _ = self.local(fd, source, cutoff)
        dd = dist[fd.dock_rows]
        cache[key] = (cutoff, dd)
        if fd.shared and len(self.shared.dist) > DIJKSTRA_CACHE:
            self.shared.dist.popitem(last=False)
        return dd

    def local(self, fd: _FootholdData, source: int, cutoff: float = math.inf
              ) -> tuple[FloatArray, IntArray]:
        dist, pred, _ = _dijkstra_kernel(self.t.offsets, self.t.dst, self.t.duration,
                                         fd.free, fd.valid, source, cutoff)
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
    for e in (0, 1):
        keys = np.unique(np.concatenate(
            [t.dock_box[e], t.dock_side[e][:, None], t.dock_roll[e][:, None]],
            axis=1)[t.dock_ok[e]], axis=0)  # (K, 5) distinct free-connector keys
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
    src = np.concatenate([np.zeros(0, dtype=np.int64), *srcs])
    dst = np.concatenate([np.zeros(0, dtype=np.int64), *dsts])
    pairs = np.unique(src * max(n_f, 1) + dst)
    return _RoomGraph(sites, site_id, pairs // max(n_f, 1), pairs % max(n_f, 1))


def prepare_room(room: Room, roadmap: Roadmap) -> int:
    """Build (and cache, per room and roadmap) the relaxed foothold graph now, instead of on
    the room's first query; returns its number of footholds."""
    tables(roadmap)
    return _room_graph(room, roadmap).n_footholds


def _graph_bound(graph: _RoomGraph, goal: WalkGoal, min_move_s: float,
                 removed: BoolArray | None = None) -> FloatArray:
    """For every foothold id, a lower bound of the time to the goal (inf: unreachable even
    in the relaxed graph), shape (n_footholds,): a reversed Dijkstra from the footholds
    that hold the goal site; a swap costs at least ``2 LOCK_S`` and one move, the last lock
    ``LOCK_S`` and one move. ``removed`` (S,): sites of the graph that are no sites of the
    room planned in (their free box made solid): their footholds and swaps are left out."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import dijkstra

    n = graph.n_footholds
    fid = np.arange(n)
    site = graph.sites[fid // 8]
    roll = (fid // 2) % 4
    full = np.concatenate([site, roll[:, None]], axis=1)
    k = len(goal.site)
    is_goal = (full[:, :k] == np.asarray(goal.site)[None]).all(axis=1)
    if goal.fixed is not None:
        is_goal &= (fid % 2) == _end_index(goal.fixed)
    src, dst = graph.src, graph.dst
    if removed is not None:
        is_goal &= ~removed[fid // 8]
        keep = ~(removed[src // 8] | removed[dst // 8])
        src, dst = src[keep], dst[keep]
    if not is_goal.any():
        return np.full(n, np.inf)
    lock_s = model.LOCK_S
    w = np.where(is_goal[dst], lock_s + min_move_s, 2 * lock_s + min_move_s)
    # reversed edges plus a virtual source n joined to every goal foothold at cost 0
    gi = np.nonzero(is_goal)[0]
    rows = np.concatenate([dst, np.full(len(gi), n)])
    cols = np.concatenate([src, gi])
    data = np.concatenate([w, np.full(len(gi), 1e-300)])
    mat = csr_matrix((data, (rows, cols)), shape=(n + 1, n + 1))
    dist = dijkstra(mat, directed=True, indices=n, min_only=False)
    out: FloatArray = np.maximum(0.0, np.asarray(dist[:n]) - 1e-300) * (1 - 1e-9)
    return out


# --- The planner --------------------------------------------------------------------------


State = tuple[Fixed, Site, int]
"""(fixed end, site, cloud-frame milestone row)."""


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


def plan_walk(
    room: Room,
    start: WalkStart,
    goal: WalkGoal,
    roadmap: Roadmap,
    settings: WalkSettings = DEFAULT_WALK,
    cloud_settings: CloudSettings = DEFAULT_CLOUD,
    extra_solid: npt.ArrayLike | Iterable[int] | None = None,
) -> WalkResult:
    """The cheapest walk (total time) from ``start`` to ``goal`` in ``room`` over the
    roadmap of one connection type (see the module docstring).

    ``cloud_settings`` are the database's (the approach clouds are computed with them).
    ``extra_solid``: boxes solid *as well* for this query (other robots, reservations,
    plates), as flat room keys ``(k*ny + j)*nx + i`` (K,) or boxes (K, 3): the same answer
    as planning in the room with those boxes solid (a site whose free box they take is no
    site then), but the base room's cached tables (its relaxed foothold graph) serve it.
    Returns a :class:`WalkResult`; raises ``ValueError`` only for malformed arguments."""
    t0 = time.perf_counter()
    if not isinstance(room, Room):
        raise ValueError(f"room: expected a Room, got {type(room).__name__}")
    base = room
    room, removed = _with_extra_solid(base, extra_solid)
    if not room.is_site(start.site):
        try:
            Foothold.on(room, start.fixed, start.site)
            reason = "start.site: not a site of the room"
        except ValueError as exc:
            reason = str(exc).replace("site:", "start.site:", 1)
        return _result(WalkStatus.INVALID_START, t0, reason, start=start)
    if not room.is_site(goal.site):
        try:
            Foothold.on(room, Fixed.C0X, (*goal.site[:6], 0))
            reason = "goal.site: not a site of the room"
        except ValueError as exc:
            reason = str(exc).replace("site:", "goal.site:", 1)
        return _result(WalkStatus.INVALID_GOAL, t0, reason, start=start)
    index = default_index(roadmap)
    f0 = start.foothold
    row0 = index.row_of_q(cloud_q(f0, start.q_rad))
    if row0 is None:
        return _result(WalkStatus.INVALID_START, t0, f"start.q: the joint vector "
                       f"{np.round(model.move_from_rad(start.q_rad), 6).tolist()} (move) is "
                       f"not a milestone", start=start)
    goal_rows: dict[Fixed, int] = {}
    if goal.q_rad is not None:
        for fixed in (Fixed.C0X, Fixed.C3X):
            r = index.row_of_q(cloud_q(fixed, goal.q_rad))
            if r is None:
                return _result(WalkStatus.INVALID_GOAL, t0, f"goal.q: the joint vector "
                               f"{np.round(model.move_from_rad(goal.q_rad), 6).tolist()} "
                               f"(move) is not a milestone", start=start)
            goal_rows[fixed] = r
    search = _Search(room, roadmap, goal, goal_rows, base, removed)
    t = search.t
    fd0 = search.prepare(f0)
    if not fd0.valid[row0]:
        boxes = fd0.placement.apply(roadmap.element_boxes[row0])
        bad = boxes[room.is_solid(boxes)]
        return _result(WalkStatus.INVALID_START, t0, f"start.q: the start pose meets solid "
                       f"room boxes {bad.tolist()}", 1, 1, search.clouds_checked, start)
    h0 = max(walk_heuristic(_site_position(f0.site), search.free_position(f0, int(row0)),
                            search.goal_pos, t.reach, t.min_duration, t.end_speed, True),
             float(search.graph_h[search.graph.fid(f0)]) - t.min_duration)
    if not math.isfinite(h0):
        return _result(WalkStatus.NO_PATH, t0, "no walk reaches the goal: no chain of "
                       "footholds joins the start to the goal site, even ignoring collisions",
                       0, 1, search.clouds_checked, start)

    def at_goal_foothold(f: Foothold) -> bool:
        return goal.matches_site(f.site) and (goal.fixed is None or goal.fixed is f.fixed)

    s0: State = (f0.fixed, f0.site, int(row0))
    deadline = t0 + settings.max_ms / 1e3
    budget = settings.max_expansions
    expanded = 0
    for n, weight in enumerate(settings.weights):
        last = n == len(settings.weights) - 1
        cap = budget - expanded if last else min(settings.phase_expansions[n],
                                                 budget - expanded)
        out = _astar(search, s0, h0, weight, cap, deadline)
        expanded += out.expanded
        if not out.limited or time.perf_counter() > deadline or expanded >= budget:
            break
    prepared = len(search.cache)
    if out.limited or out.record is None:
        status = WalkStatus.LIMIT_REACHED if out.limited else WalkStatus.NO_PATH
        reason = (f"stopped after {expanded} states and "
                  f"{(time.perf_counter() - t0) * 1e3:.0f} ms (max_expansions="
                  f"{settings.max_expansions}, max_ms={settings.max_ms:g})"
                  if out.limited else "no walk reaches the goal")
        return _result(status, t0, reason, expanded, prepared, search.clouds_checked, start)
    return _build(search, start, goal, out.record, out.cost, out.parent, settings,
                  cloud_settings, t0, expanded, weight == 1.0)


@dataclass
class _Outcome:
    record: tuple[State, int, str] | None  # (state, row, "lock" | "move" | "here")
    cost: float
    parent: dict[State, tuple[State, int] | None]
    expanded: int
    limited: bool


def _astar(search: _Search, s0: State, h0: float, weight: float, max_expansions: int,
           deadline: float) -> _Outcome:
    """A* (``weight`` 1: optimal; > 1: weighted, the cost within ``weight`` times the least)
    over (foothold, arrival milestone) states from ``s0``."""
    goal, goal_rows = search.goal, search.goal_rows
    lock_s = model.LOCK_S

    def at_goal_foothold(f: Foothold) -> bool:
        return goal.matches_site(f.site) and (goal.fixed is None or goal.fixed is f.fixed)

    g_cost: dict[State, float] = {s0: 0.0}
    parent: dict[State, tuple[State, int] | None] = {s0: None}
    closed: set[State] = set()
    counter = 0
    heap: list[tuple[float, int, int, Any]] = [(weight * h0, 0, counter, s0)]
    goal_best = math.inf
    goal_record: tuple[State, int, str] | None = None
    expanded = 0
    limited = False
    while heap:
        _, is_goal, _, item = heapq.heappop(heap)
        if is_goal:
            break  # the cheapest goal entry: every open state costs at least as much
        s: State = item
        if s in closed:
            continue
        if expanded >= max_expansions or time.perf_counter() > deadline:
            limited = True
            break
        closed.add(s)
        expanded += 1
        fixed, site, m = s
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
        for i in np.nonzero(reach_ok & (f2s < goal_best))[0].tolist():
            s2 = fd.dock_states[i]
            c2 = float(c2s[i])
            if c2 < g_cost.get(s2, math.inf):
                g_cost[s2] = c2
                parent[s2] = (s, int(fd.dock_rows[i]))
                closed.discard(s2)  # reopened: the heuristic is admissible, not consistent
                counter += 1
                heapq.heappush(heap, (float(keys[i]), 0, counter, s2))
    return _Outcome(goal_record, goal_best, parent, expanded, limited)


# --- Turning the search into steps, a program, and checking it ---------------------------


_APPROACH_CACHE: dict[tuple[Any, ...], tuple[str, FloatArray, list[Any]]] = {}
_APPROACH_CACHE_MAX: Final = 4096


def _approach(conn: Connection, backward: bool, a_move: IntArray, b_move: IntArray,
              cloud_settings: CloudSettings) -> tuple[str, FloatArray, list[Any]]:
    """The runner's ``moveVC`` / ``movebwVC`` from ``a`` to ``b`` (move units, forward
    order): (method used, waypoints (K, 6) rad with ``a`` first, clouds of the segments in
    the cloud frame of the foothold), or ("fallback", ...) when it cannot be planned.
    Computed exactly as the runner will (same inputs), cached."""
    key = (conn, backward, tuple(a_move.tolist()), tuple(b_move.tolist()),
           cloud_settings)
    hit = _APPROACH_CACHE.get(key)
    if hit is not None:
        return hit
    q0 = model.rad_from_move(a_move.astype(np.float64))
    qf = model.rad_from_move(b_move.astype(np.float64))
    chain = Chain(conn, backward)
    # The rule of 2.4 first, as plan_approach decides it (the direct move's docking angle onto
    # the final frame): under the threshold the runner goes direct, the roadmap's own edge.
    direct = docking_angle(np.stack([q0, qf]), chain.free_frames(qf)[0], chain,
                           DEFAULT_DOCKING, cloud_settings.motion)
    if direct.angle < DEFAULT_DOCKING.vc_threshold:
        out: tuple[str, FloatArray, list[Any]] = ("direct", np.stack([q0, qf]), [])
        _APPROACH_CACHE[key] = out
        return out
    plan = plan_approach(q0, Goal(q_final=qf), ApproachMethod.VC_RULE,
                         chain, DEFAULT_DOCKING, cloud_settings.motion, measure=False)
    if plan.status is not ApproachStatus.OK:
        out = ("fallback", plan.waypoints, [])
    else:
        wp = plan.waypoints
        cq = wp[:, ::-1].copy() if backward else wp
        clouds = compute_clouds(cq[:-1], cq[1:], conn, cloud_settings)
        out = (plan.used.value, wp, list(clouds))
    if len(_APPROACH_CACHE) >= _APPROACH_CACHE_MAX:
        _APPROACH_CACHE.clear()
    _APPROACH_CACHE[key] = out
    return out


def _fmt(v: float) -> str:
    return f"{v:g}" if v == round(v, 9) else repr(float(v))


def _move_line(keyword: str, q_move: npt.ArrayLike) -> str:
    return keyword + " " + " ".join(_fmt(float(v)) for v in np.asarray(q_move).tolist())


def _build(search: _Search, start: WalkStart, goal: WalkGoal,
           record: tuple[State, int, str], cost: float,
           parent: dict[State, tuple[State, int] | None], settings: WalkSettings,
           cloud_settings: CloudSettings, t0: float, expanded: int,
           optimal: bool) -> WalkResult:
    rm, t, room = search.rm, search.t, search.room
    conn = rm.connection
    final_state, final_row, how = record
    # The chain of (state, docking row) segments from the start.
    segments: list[tuple[State, int, str]] = [(final_state, final_row, how)]
    s = final_state
    while parent[s] is not None:
        prev = parent[s]
        assert prev is not None
        segments.append((prev[0], prev[1], "swap"))
        s = prev[0]
    segments.reverse()
    # Joint vectors in move units, held (forward) order, exact integers.
    f0 = start.foothold
    row0 = segments[0][0][2]
    q_cur = np.rint(model.move_from_rad(start.q_rad)).astype(np.int64)
    if np.abs(model.rad_from_move(q_cur.astype(float)) - start.q_rad).max() > 1e-6:
        q_cur = t.move[row0] if f0.fixed is Fixed.C0X else t.move[row0][::-1].copy()
    q_start_move = q_cur.copy()
    steps: list[WalkStep] = []
    lines: list[str] = [
        f"# walk ({conn.value}): start {f0.fixed.value} on site "
        f"{' '.join(str(v) for v in f0.site)}; the program frame is the start root frame",
    ]
    if f0.fixed is Fixed.C3X:
        lines += ["# the robot is held at C3X: make the runner's root C3X (no-ops for it)",
                  "lock 1 C3X", "unlock 0 C0X"]
    duration = 0.0
    for state, row, kind in segments:
        fixed, site, m = state
        f = Foothold(fixed, site)
        fd = search.prepare(f)
        p = fd.placement
        if kind == "here":
            continue
        _, pred = search.local(fd, m)
        edges = search.edges_to(pred, m, row)
        lock_follows = kind in ("swap", "lock")
        backward = fixed is Fixed.C3X
        path = [q_cur.copy()]
        turns = model.wrap_angle(rm.q_rad[rm.dst[edges]] - rm.q_rad[rm.src[edges]])
        turns_move = np.rint(model.move_from_rad(turns)).astype(np.int64)
        for tm in turns_move:
            step = tm[::-1] if backward else tm
            path.append(path[-1] + step)
        q_path_move = np.array(path, dtype=np.float64)
        clouds: list[IntArray] = [p.apply(rm.grid.boxes_from_words(rm.words[e]))
                                  for e in edges.tolist()]
        dur = float(np.asarray(rm.duration)[edges].sum()) if len(edges) else 0.0
        approach = "none"
        move_lines = [_move_line("move", q) for q in q_path_move[1:]]
        if lock_follows and len(edges):
            approach = "direct_fallback"
            if settings.approach:
                used, wp, acl = _approach(conn, backward, np.rint(q_path_move[-2]).astype(
                    np.int64), np.rint(q_path_move[-1]).astype(np.int64), cloud_settings)
                search.clouds_checked += len(acl)
                if used == "direct":  # the rule goes direct: the roadmap's edge, checked
                    approach = used
                    b = q_path_move[-1]
                    move_lines[-1] = (_move_line("movebwVC", b[::-1]) if backward
                                      else _move_line("moveVC", b))
                elif used != "fallback":
                    boxes = [p.apply(c.boxes) for c in acl]
                    free = all(not room.is_solid(b).any() for b in boxes) and all(
                        c.self_collision is None for c in acl)
                    if free:
                        approach = used
                        clouds = clouds[:-1] + boxes
                        dur += sum(c.duration_s for c in acl) - float(
                            np.asarray(rm.duration)[edges[-1]])
                        mv = model.move_from_rad(wp[1:])
                        q_path_move = np.concatenate([q_path_move[:-1], mv])
                        q_path_move[-1] = np.rint(q_path_move[-1])
                        b = q_path_move[-1]
                        move_lines[-1] = (_move_line("movebwVC", b[::-1]) if backward
                                          else _move_line("moveVC", b))
        if len(edges):
            cloud = np.unique(np.concatenate(clouds), axis=0) if clouds else np.zeros(
                (0, 3), dtype=np.int64)
            q_path_rad = model.rad_from_move(q_path_move)
            steps.append(MoveStep(fixed, site, q_path_rad, q_path_move, cloud, dur,
                                  approach, edges))
            lines += move_lines
            duration += dur
        q_cur = np.rint(q_path_move[-1]).astype(np.int64)
        if lock_follows:
            fd_sites = {int(r): tuple(v) for r, v in zip(fd.dock_rows.tolist(),
                                                         fd.dock_sites.tolist(), strict=True)}
            new_site: Site = fd_sites[row]  # type: ignore[assignment]
            free_name = fixed.other
            steps.append(LockStep(free_name, new_site))
            lines.append(f"lock {_MODULE_OF[free_name]} {free_name.value}")
            duration += model.LOCK_S
            if kind == "swap":
                steps.append(UnlockStep(fixed))
                lines.append(f"unlock {_MODULE_OF[fixed]} {fixed.value}")
                duration += model.LOCK_S
    program2world = _program2world(start, conn)
    result = WalkResult(
        WalkStatus.FOUND, tuple(steps), "\n".join(lines) + "\n", duration, cost, expanded,
        len(search.cache), search.clouds_checked, 0.0, optimal, False, "", start,
        program2world, model.rad_from_move(q_cur.astype(np.float64)),
        model.rad_from_move(q_start_move.astype(np.float64)))
    if settings.verify:
        problems = verify_walk(room, result, rm)
        if problems:
            raise AssertionError("walk planner invariant broken: " + "; ".join(problems))
    return WalkResult(**{**result.__dict__, "verified": settings.verify,
                         "elapsed_ms": (time.perf_counter() - t0) * 1e3})


def _program2world(start: WalkStart, conn: Connection) -> Placement:
    """The program frame (the runner's world: the forward root frame at the start joints)
    placed in the room."""
    if start.fixed is Fixed.C0X:
        return site_placement(start.site)
    return Placement.from_matrix(c3x_root2world(start.site, start.q_rad, conn)[0], atol=1e-6)


def verify_walk(room: Room, result: WalkResult, roadmap: Roadmap) -> list[str]:
    """Re-check a walk in the room; the problems found (empty: it is sound).

    Each move: it starts where the last one ended, its fixed end is where the walk stands,
    its roadmap edges' clouds and its cloud (room boxes) meet no solid box (everything
    outside the room is solid), recomputed from the stored clouds through the foothold's
    placement. Each lock: the free connector's frame at the joints then vs the site frame
    within :data:`POSITION_TOLERANCE` and :data:`ANGLE_TOLERANCE`. Each unlock: the other
    end is locked."""
    problems: list[str] = []
    if result.start is None:
        return ["no start"]
    fixed, site = result.start.fixed, result.start.site
    q = result.start.q_rad
    locked = {fixed: site}
    conn = roadmap.connection
    for n, st in enumerate(result.steps):
        if isinstance(st, MoveStep):
            if st.fixed is not fixed or tuple(st.site) != tuple(site):
                problems.append(f"step {n}: moves held at {st.fixed.value} {st.site}, the "
                                f"walk stands at {fixed.value} {site}")
            if len(locked) != 1:
                problems.append(f"step {n}: moves with both ends locked")
            if np.abs(model.wrap_angle(st.q_path[0] - q)).max() > 1e-9:
                problems.append(f"step {n}: does not start at the current joints")
            f = Foothold(fixed, site)
            p = cloud2world(f)
            for e in st.edge_ids.tolist():
                boxes = p.apply(roadmap.grid.boxes_from_words(roadmap.words[e]))
                if room.is_solid(boxes).any():
                    problems.append(f"step {n}: edge {e} sweeps solid room boxes")
                if roadmap.self_collides is not None and roadmap.self_collides[e]:
                    problems.append(f"step {n}: edge {e} self-collides")
            if room.is_solid(st.cloud).any():
                problems.append(f"step {n}: the move's cloud meets solid room boxes "
                                f"{st.cloud[room.is_solid(st.cloud)][:3].tolist()}")
            q = st.q_path[-1]
        elif isinstance(st, LockStep):
            if st.connector is not fixed.other or st.connector in locked:
                problems.append(f"step {n}: locks {st.connector.value}, not the free end")
            if not room.is_site(st.site):
                problems.append(f"step {n}: {st.site} is not a site of the room")
            frame = connector2world(Foothold(fixed, site), q, conn, FREE_CONNECTOR[fixed])[0]
            target = site2world(st.site)
            pos = float(np.linalg.norm(frame[:3, 3] - target[:3, 3]))
            rel = frame[:3, :3].T @ target[:3, :3]
            ang = math.acos(max(-1.0, min(1.0, (float(np.trace(rel)) - 1) / 2)))
            if pos > POSITION_TOLERANCE or ang > ANGLE_TOLERANCE:
                problems.append(f"step {n}: lock {st.connector.value} on {st.site}: "
                                f"{pos * 1000:.2f} mm, {ang:.4f} rad from the site frame")
            locked[st.connector] = st.site
        else:
            if st.connector not in locked or len(locked) != 2:
                problems.append(f"step {n}: unlocks {st.connector.value} while the other end "
                                f"is not locked")
                continue
            del locked[st.connector]
            fixed = st.connector.other
            site = locked[fixed]
    return problems


# --- Running the program in the room ------------------------------------------------------


def shell_boxes(room: Room) -> IntArray:
    """The boxes just outside the room (every box at Chebyshev distance 1), shape (B, 3):
    a swept solid that leaves the room enters one of them."""
    nx, ny, nz = room.shape
    g = np.stack(np.meshgrid(np.arange(-1, nx + 1), np.arange(-1, ny + 1),
                             np.arange(-1, nz + 1), indexing="ij"), axis=-1).reshape(-1, 3)
    return g[~room.contains(g)]


def walk_occupancy(room: Room, result: WalkResult) -> IntArray:
    """The room's solid boxes and its shell (:func:`shell_boxes`) in the program frame,
    shape (M, 3): the occupancy to run :attr:`WalkResult.program` with."""
    if result.program2world is None:
        raise ValueError("result: expected a found walk")
    world = np.concatenate([room.solid_boxes(), shell_boxes(room)])
    return result.program2world.apply_inverse(world)


def run_walk_program(room: Room, result: WalkResult, connection: Connection | str,
                     cloud_settings: CloudSettings = DEFAULT_CLOUD) -> tuple[Any, list[str]]:
    """Run the walk's program with :func:`roombots.programs.runner.run_program` in the room
    (:func:`walk_occupancy`, from the start joints) and check it: no issue, no collision,
    and every lock of the walk within the docking tolerances of its site (the free connector
    at the lock's time, through the runner's root frame and :attr:`WalkResult.program2world`).
    Returns (the run's result, the problems found)."""
    from roombots.programs.instructions import parse_program
    from roombots.programs.plates import chain_kinematics
    from roombots.programs.runner import ProgramSettings, run_program

    if result.start is None or result.program2world is None:
        raise ValueError("result: expected a found walk")
    program = parse_program(result.program)
    settings = ProgramSettings(cloud=cloud_settings)
    q0 = result.q_start_rad if result.q_start_rad is not None else result.start.q_rad
    run = run_program(program, connection, settings, walk_occupancy(room, result), q0)
    problems = [f"line {i.line}: {i.kind}: {i.message}" for i in run.issues]
    problems += [f"line {m.line}: move not free" for m in run.moves if m.free is not True]
    locks = [e for e in run.locks if e.locked]
    if result.start.fixed is Fixed.C3X:
        locks = locks[1:]  # the prefix `lock 1 C3X`
    planned = [s for s in result.steps if isinstance(s, LockStep)]
    if len(locks) != len(planned):
        problems.append(f"the run locks {len(locks)} times, the walk {len(planned)}")
    p2w = result.program2world.matrix()
    for ev, st in zip(locks, planned, strict=False):
        k = round(ev.time_s / cloud_settings.motion.dt)
        q = run.q[min(k, len(run.q) - 1)]
        before = [m for m in run.moves if m.t_start <= ev.time_s + 1e-9]
        root2world = before[-1].root2world if before else np.eye(4)
        backward = bool(before[-1].root.backward) if before else False
        kin = chain_kinematics(q[None], connection, backward)
        idx = model.END_CONNECTOR_INDEX if ev.module == 1 else model.ROOT_CONNECTOR_INDEX
        c = np.eye(4)
        c[:3, :3] = kin.connector2root[0, idx]
        c[:3, 3] = kin.connector_positions_root[0, idx]
        frame = p2w @ root2world @ c
        target = site2world(st.site)
        pos = float(np.linalg.norm(frame[:3, 3] - target[:3, 3]))
        cosang = float(frame[:3, 0] @ target[:3, 0])
        ang = math.acos(max(-1.0, min(1.0, cosang)))
        if pos > POSITION_TOLERANCE or ang > ANGLE_TOLERANCE:
            problems.append(f"line {ev.line}: lock {ev.connector} {pos * 1000:.2f} mm, "
                            f"{ang:.4f} rad from site {st.site}")
    return run, problems


# --- The JSON view ---------------------------------------------------------------------------


def _joints(q_rad: FloatArray, units: str) -> list[Any]:
    q = model.move_from_rad(q_rad) if units == "move" else np.asarray(q_rad)
    out: list[Any] = (np.round(np.asarray(q, dtype=np.float64), 12) + 0.0).tolist()
    return out


def walk_view(result: WalkResult, units: str = "move") -> dict[str, Any]:
    """The one JSON view of a walk result (``POST /v1/walk`` answers it, ``roombots walk
    --json`` prints it); joint vectors in ``units`` (``move`` or ``rad``)."""
    if units not in ("move", "rad"):
        raise ValueError(f"units: expected 'move' or 'rad', got {units!r}")
    steps: list[dict[str, Any]] = []
    for s in result.steps:
        if isinstance(s, MoveStep):
            path = (np.round(s.q_move, 12) + 0.0).tolist() if units == "move" else _joints(
                s.q_path, units)
            steps.append({"kind": "move", "fixed": s.fixed.value, "site": list(s.site),
                          "path": path, "cloud": s.cloud.tolist(),
                          "duration_s": float(s.duration_s), "approach": s.approach})
        elif isinstance(s, LockStep):
            steps.append({"kind": "lock", "connector": s.connector.value,
                          "site": list(s.site)})
        else:
            steps.append({"kind": "unlock", "connector": s.connector.value})
    return {
        "status": result.status.value,
        "reason": result.reason,
        "steps": steps,
        "program": result.program,
        "duration_s": float(result.duration_s),
        "cost_s": float(result.cost_s) if math.isfinite(result.cost_s) else None,
        "locks": result.n_locks,
        "unlocks": result.n_unlocks,
        "footholds_expanded": int(result.footholds_expanded),
        "footholds_prepared": int(result.footholds_prepared),
        "clouds_checked": int(result.clouds_checked),
        "elapsed_ms": float(result.elapsed_ms),
        "optimal": bool(result.optimal),
        "verified": bool(result.verified),
        "final_q": None if result.final_q_rad is None else _joints(result.final_q_rad, units),
        "program_frame": None if result.program2world is None else {
            "rotation": result.program2world.rotation.tolist(),
            "shift": list(result.program2world.shift)},
        "units": units,
    }


__all__ = [
    "ANGLE_TOLERANCE",
    "DEFAULT_WALK",
    "OPTIMAL_FIRST",
    "POSITION_TOLERANCE",
    "LockStep",
    "MoveStep",
    "UnlockStep",
    "WalkGoal",
    "WalkResult",
    "WalkSettings",
    "WalkStart",
    "WalkStatus",
    "clear_room_caches",
    "extra_solid_mask",
    "frame_site_keys",
    "plan_walk",
    "prepare_room",
    "run_walk_program",
    "shell_boxes",
    "tables",
    "verify_walk",
    "walk_occupancy",
    "walk_view",
]
