"""Collision-free paths of milestones over a roadmap of precomputed clouds (report 4.5).

OMPL-style separation:

- validity checker: a milestone is valid in an occupancy when its element boxes
  (its rest cloud: an element fills its own box and enters no other) meet no
  occupied box (:func:`valid_milestones`);
- motion validator: an edge is free when its cloud bitset AND the occupancy bitset
  is zero, and its move does not self-collide (:func:`free_edges`, one vectorised
  AND over all edges: words (E, W) & occ (W,) -> any over W);
- planners: :func:`astar` (optimal for the chosen cost: ``time``, ``volume`` or
  ``hops``) and :func:`greedy_report`, the report's greedy depth-first ``findPath``
  kept for comparison.

A* runs in a compiled kernel (numba) over the roadmap's CSR structure with a
consistent (hence admissible) heuristic built from the roadmap itself (see
:func:`heuristic`). How it learns which edges are free is a setting:
``edge_check="mask"`` masks every edge first (the vectorised AND above), ``"lazy"``
tests an edge's cloud only when the search would relax it (same result, fewer
clouds tested). Both give the same optimal cost; ``benchmarks/planning.py``
measures them and scipy's Dijkstra on the masked graph (``docs/results/planning.md``).

Planners return a :class:`PathResult` whose status says what happened (as OMPL's planner
statuses: a search stopped by its expansion limit is ``LIMIT_REACHED``, never ``NO_PATH``)
and whether its cost is proved optimal (A* and Dijkstra: yes; the greedy search: no); they
raise ``ValueError`` only for malformed arguments. Every path found is re-verified with
:func:`verify_path` (the one path check, which the server runs again before sending a path)
before it is returned. Start, goal and paths are roadmap rows (:data:`Row`), never milestone
ids; :class:`roombots.planning.lookup.MilestoneIndex` converts.
"""

from __future__ import annotations

import enum
import itertools
import math
import time
import weakref
from dataclasses import dataclass
from functools import cached_property
from typing import Literal

import numba
import numpy as np
import numpy.typing as npt

from roombots import model
from roombots._jit import NO_NRT
from roombots.model.constants import BoolArray, FloatArray, IntArray
from roombots.model.grid import U64
from roombots.planning.heap import heap_pop, heap_push
from roombots.planning.roadmap import Roadmap, Row

Cost = Literal["time", "volume", "hops"]
COSTS: tuple[Cost, ...] = ("time", "volume", "hops")
EdgeCheck = Literal["mask", "lazy"]
Algorithm = Literal["astar", "report"]
ALGORITHMS: tuple[Algorithm, ...] = ("astar", "report")


class PathStatus(enum.StrEnum):
    """Outcome of a path query."""

    FOUND = "found"
    NO_PATH = "no_path"
    INVALID_START = "invalid_start"
    """The start is not a milestone of the roadmap."""
    INVALID_GOAL = "invalid_goal"
    START_BLOCKED = "start_blocked"
    """The start milestone's element boxes meet the occupancy."""
    GOAL_BLOCKED = "goal_blocked"
    LIMIT_REACHED = "limit_reached"
    """The search stopped at ``PlannerSettings.max_expansions`` before it could decide (a
    path may exist)."""


@dataclass(frozen=True)
class PlannerSettings:
    """Parameters of the planners (defaults beside them)."""

    edge_check: EdgeCheck = "lazy"
    """A*: ``"lazy"`` tests an edge's cloud when it would be relaxed; ``"mask"`` masks
    every edge first with one vectorised AND. Same paths and costs."""
    angle_weight: float = 1e-3
    """Greedy: coefficient of the sum of |wrapped angular differences| (rad) in the
    path-finding distance (report 4.5.3: "a very small coefficient"), added to the
    end-effector distance (m)."""
    max_expansions: int = 1_000_000
    """Bound on milestones expanded per query (a safety net, not a tuning knob)."""
    verify: bool = True
    """Re-check every path found against the occupancy before returning it."""

    def __post_init__(self) -> None:
        if self.edge_check not in ("mask", "lazy"):
            raise ValueError(f"edge_check: expected 'mask' or 'lazy', got {self.edge_check!r}")
        if not self.angle_weight >= 0:
            raise ValueError(f"angle_weight: expected >= 0, got {self.angle_weight}")
        if not self.max_expansions >= 1:
            raise ValueError(f"max_expansions: expected >= 1, got {self.max_expansions}")


DEFAULT_PLANNER = PlannerSettings()


@dataclass(frozen=True)
class PathResult:
    """The outcome of one path query.

    Attributes:
        status: what happened.
        path: roadmap rows (not milestone ids) from start to goal, shape (K,) (empty unless
            found).
        edge_ids: the edges taken, shape (K - 1,).
        cost: total cost of the path in the query's cost (``inf`` unless found).
        edges_checked: number of edge clouds tested against the occupancy.
        elapsed_s: wall time of the query (s).
        expanded: number of milestones expanded (A*) or visited (greedy).
        optimal: whether ``cost`` is proved the least over every free path (A*, Dijkstra);
            ``False`` for the greedy search and whenever nothing was found.
    """

    status: PathStatus
    path: IntArray
    edge_ids: IntArray
    cost: float
    edges_checked: int
    elapsed_s: float
    expanded: int
    optimal: bool = False

    @property
    def found(self) -> bool:
        """Whether a path was found."""
        return self.status is PathStatus.FOUND


_EMPTY = np.zeros(0, dtype=np.int64)


def _result(status: PathStatus, t0: float, checked: int = 0, expanded: int = 0) -> PathResult:
    return PathResult(status, _EMPTY, _EMPTY, math.inf, checked, time.perf_counter() - t0,
                      expanded)


# --- Arguments ------------------------------------------------------------------


def check_occupancy(roadmap: Roadmap, occupancy_words: npt.ArrayLike) -> U64:
    """The occupancy as a bitset (W,) uint64 over the roadmap's grid; else ``ValueError``."""
    occ = np.asarray(occupancy_words)
    w = roadmap.grid.n_words
    if occ.shape != (w,):
        raise ValueError(f"occupancy_words: expected shape ({w},), got {occ.shape}")
    if occ.dtype != np.uint64:
        if not np.issubdtype(occ.dtype, np.integer) or (occ < 0).any():
            raise ValueError(f"occupancy_words: expected uint64 words, got dtype {occ.dtype}")
        occ = occ.astype(np.uint64)
    return np.ascontiguousarray(occ)


def _check_cost(cost: str) -> Cost:
    if cost not in COSTS:
        raise ValueError(f"cost: expected one of {list(COSTS)}, got {cost!r}")
    return cost  # type: ignore[return-value]


def _row(value: object, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise ValueError(f"{name}: expected a roadmap row (int), got {type(value).__name__}")
    return int(value)


# --- Validity checker and motion validator --------------------------------------------


_BLOCKED: weakref.WeakKeyDictionary[Roadmap, U64] = weakref.WeakKeyDictionary()


def _blocked_by(roadmap: Roadmap) -> U64:
    """For each bit b of a bitset, the milestones whose element boxes hold b, as a bitset
    over the milestones (bit m: roadmap row m), shape (n_words * 64, ceil(M / 64)); built
    once per roadmap."""
    table = _BLOCKED.get(roadmap)
    if table is None:
        ew = np.ascontiguousarray(roadmap.element_words, dtype=np.uint64)
        bits = np.unpackbits(ew.view(np.uint8), axis=1, bitorder="little")  # (M, W*64)
        packed = np.packbits(bits.T, axis=1, bitorder="little")  # (W*64, ceil(M/8))
        pad = (-packed.shape[1]) % 8
        table = np.ascontiguousarray(np.pad(packed, ((0, 0), (0, pad)))).view(np.uint64)
        _BLOCKED[roadmap] = table
    return table


def valid_milestones(roadmap: Roadmap, occupancy_words: npt.ArrayLike) -> BoolArray:
    """Whether each milestone's element boxes are clear of the occupancy, shape (M,): the OR
    of the milestones each occupied bit blocks (a few dozen rows of a table by bit, instead
    of an AND over every milestone's words)."""
    occ = check_occupancy(roadmap, occupancy_words)
    occupied = np.flatnonzero(np.unpackbits(occ.view(np.uint8), bitorder="little"))
    blocked = np.bitwise_or.reduce(_blocked_by(roadmap)[occupied], axis=0)
    out: BoolArray = np.unpackbits(blocked.view(np.uint8), bitorder="little",
                                   count=roadmap.n_milestones) == 0
    return out


def milestone_valid(roadmap: Roadmap, milestone: int, occupancy_words: npt.ArrayLike) -> bool:
    """Whether one milestone's element boxes are clear of the occupancy."""
    occ = check_occupancy(roadmap, occupancy_words)
    return not bool((roadmap.element_words[milestone] & occ).any())


def free_edges(roadmap: Roadmap, occupancy_words: npt.ArrayLike) -> BoolArray:
    """Whether each edge is usable in the occupancy, shape (E,): its cloud meets no occupied
    box (one vectorised AND over all edges, restricted to the occupied words) and its move
    does not self-collide."""
    occ = check_occupancy(roadmap, occupancy_words)
    prep = _prepared(roadmap)
    return _free_in_order(prep, occ)[prep.position_of_edge]


def verify_path(roadmap: Roadmap, edge_ids: npt.ArrayLike, occupancy_words: npt.ArrayLike,
                path: npt.ArrayLike | None = None) -> bool:
    """Re-check a path (the one path check: the planners run it on every path they return,
    the server again before it sends one): its edges are chained (each starts where the last
    ended, and they follow the rows ``path`` (K,) when given), no edge self-collides, every
    edge's cloud AND the occupancy is zero, and every milestone of ``path`` is clear of it."""
    occ = check_occupancy(roadmap, occupancy_words)
    e = np.asarray(edge_ids, dtype=np.int64).reshape(-1)
    # The chain checks on Python lists (a path has a few edges: cheaper than numpy's calls)
    el = e.tolist()
    if el and (min(el) < 0 or max(el) >= roadmap.n_edges):
        return False
    src, dst = roadmap.src[e].tolist(), roadmap.dst[e].tolist()
    if len(el) > 1 and dst[:-1] != src[1:]:
        return False
    if path is not None:
        p = np.asarray(path, dtype=np.int64).reshape(-1)
        pl = p.tolist()
        if len(pl) != len(el) + 1 or len(pl) == 0:
            return False
        if min(pl) < 0 or max(pl) >= roadmap.n_milestones:
            return False
        if el and not (src == pl[:-1] and dst == pl[1:]):
            return False
        if bool((roadmap.element_words[p] & occ[None, :]).any()):
            return False
    if roadmap.self_collides is not None and roadmap.self_collides[e].any():
        return False
    return not bool((roadmap.words[e] & occ).any())


def path_steps(roadmap: Roadmap, edge_ids: npt.ArrayLike, q_start: FloatArray) -> FloatArray:
    """The joint vectors (rad) of a path of edges, shape (K + 1, 6): it starts at ``q_start``
    (6,) (the start as given, any multiple of 2π away from its milestone) and each step turns
    by its edge's wrapped difference, so consecutive moves sweep exactly the edge clouds."""
    e = np.asarray(edge_ids, dtype=np.int64).reshape(-1)
    turns = model.wrap_angle(roadmap.q_rad[roadmap.dst[e]] - roadmap.q_rad[roadmap.src[e]])
    out = np.empty((len(e) + 1, 6), dtype=np.float64)
    out[0] = q_start
    q = np.asarray(q_start, dtype=np.float64)
    for k, t in enumerate(turns):
        q = q + t  # step by step, as a client adds the turns
        out[k + 1] = q
    return out


# --- Per-roadmap precomputation ---------------------------------------------------------


@dataclass(frozen=True, eq=False)
class _Prepared:
    """What the planners precompute once per roadmap (edges in CSR order by source)."""

    offsets: IntArray  # (M + 1,)
    edge_of_position: IntArray  # (E,) edge id at each CSR position
    position_of_edge: IntArray  # (E,) inverse permutation
    dst: IntArray  # (E,) CSR order
    words: U64  # (E, W) CSR order, row-major (lazy checks)
    base_state: npt.NDArray[np.int8]  # (E,) 0 unknown, 2 self-colliding
    costs: dict[str, FloatArray]  # cost -> (E,) CSR order
    wrapped_span: FloatArray  # (E, 6) |wrapped joint change| of each edge, CSR order
    end_step: FloatArray  # (E,) end-effector displacement of each edge, CSR order
    time_alpha: float  # min over edges of duration / max_j(|dq_j| / vmax_j)
    max_joint_step: FloatArray  # (6,) largest |wrapped dq_j| over edges
    max_end_step: float
    min_cost: dict[str, float]

    @cached_property
    def words_t(self) -> U64:
        """(W, E) CSR order, word-major, for the vectorised mask (built on first use)."""
        return np.ascontiguousarray(self.words.T)

    @cached_property
    def heuristics(self) -> dict[tuple[int, str], FloatArray]:
        """Memo of :func:`heuristic` by (goal row, cost), at most
        :data:`HEURISTIC_MEMO_BYTES` of arrays (then it starts again)."""
        return {}


HEURISTIC_MEMO_BYTES = 32 * 2**20
"""Bound of a roadmap's memo of heuristic arrays (8 bytes per milestone each): the bound
depends only on the goal and the cost, and computing it over every milestone was ~40 µs of
a ~300 µs /v1/path on the default database (``benchmarks/server.py``)."""


_CACHE: weakref.WeakKeyDictionary[Roadmap, _Prepared] = weakref.WeakKeyDictionary()


def _prepared(roadmap: Roadmap) -> _Prepared:
    prep = _CACHE.get(roadmap)
    if prep is None:
        prep = _prepare(roadmap)
        _CACHE[roadmap] = prep
    return prep


def prepare(roadmap: Roadmap) -> None:
    """Precompute the planners' per-roadmap tables now (otherwise on the first query)."""
    _prepared(roadmap)
    warm_up()


def _prepare(rm: Roadmap) -> _Prepared:
    order = rm.out_edges
    inv = np.empty_like(order)
    inv[order] = np.arange(len(order))
    if np.array_equal(order, np.arange(len(order))):
        words = np.ascontiguousarray(rm.words)  # already by source (the store's order): no copy
    else:
        words = np.ascontiguousarray(rm.words[order])
    state = np.zeros(rm.n_edges, dtype=np.int8)
    if rm.self_collides is not None:
        state[np.asarray(rm.self_collides, dtype=bool)[order]] = 2
    src, dst = rm.src[order], rm.dst[order]
    span = np.abs(model.wrap_angle(rm.q_rad[dst] - rm.q_rad[src]))
    end_step = np.linalg.norm(rm.end_position[dst] - rm.end_position[src], axis=1)
    costs: dict[str, FloatArray] = {
        "time": np.asarray(rm.duration, dtype=np.float64)[order],
        "volume": np.asarray(rm.cloud_size, dtype=np.float64)[order],
        "hops": np.ones(rm.n_edges),
    }
    for name, c in costs.items():
        if len(c) and not (np.isfinite(c).all() and c.min() > 0):
            raise ValueError(f"roadmap: expected finite positive edge {name} costs")
    bound = (span / model.MAX_SPEED).max(axis=1) if len(span) else np.zeros(0)
    pos = bound > 1e-12
    alpha = float(np.min(costs["time"][pos] / bound[pos])) if pos.any() else 0.0
    return _Prepared(
        offsets=rm.out_offsets,
        edge_of_position=order,
        position_of_edge=inv,
        dst=np.ascontiguousarray(dst),
        words=words,
        base_state=state,
        costs=costs,
        wrapped_span=span,
        end_step=end_step,
        time_alpha=min(alpha, 1.0),
        max_joint_step=span.max(axis=0) if len(span) else np.zeros(6),
        max_end_step=float(end_step.max()) if len(end_step) else 0.0,
        min_cost={k: float(v.min()) if len(v) else 0.0 for k, v in costs.items()},
    )


def _free_in_order(prep: _Prepared, occ: U64) -> BoolArray:
    """Free edges in CSR order, shape (E,): see :func:`_state_in_order`."""
    return _state_in_order(prep, occ) == 1


def _state_in_order(prep: _Prepared, occ: U64) -> npt.NDArray[np.int8]:
    """Edge states in CSR order as the A* kernel takes them, shape (E,): 1 free, 2 blocked
    (self-colliding, or the cloud meets the occupancy). The AND of every edge's cloud with
    the occupancy, over the occupied words only, written in place (no temporaries)."""
    idx = np.flatnonzero(occ)
    out = np.empty(prep.words_t.shape[1], dtype=np.int8)
    _state_kernel(prep.words_t, idx, occ[idx], prep.base_state, out)
    return out


@numba.njit(cache=True, nogil=True, **NO_NRT)
def _state_kernel(words_t: np.ndarray, occ_idx: np.ndarray, occ_vals: np.ndarray,
                  base_state: np.ndarray, out: np.ndarray) -> None:
    """out[e] = 1 when edge e is not self-colliding and its cloud (words_t[:, e]) misses the
    occupancy (words occ_idx with values occ_vals), else 2; one contiguous pass per
    occupied word."""
    n_edges = words_t.shape[1]
    for e in range(n_edges):
        out[e] = 2 if base_state[e] == 2 else 1
    for k in range(occ_idx.shape[0]):
        row = words_t[occ_idx[k]]
        v = occ_vals[k]
        for e in range(n_edges):
            if (row[e] & v) != 0:
                out[e] = 2


def heuristic(roadmap: Roadmap, goal: int, cost: Cost) -> FloatArray:
    """A consistent lower bound on the cost from every milestone to ``goal``, shape (M,).

    Built from the roadmap's own edges, so it holds whatever the motion law:

    - hops: each edge changes joint j by at most ``D_j`` (largest |wrapped change| over
      the edges) and moves the end effector by at most ``D_end``, so a path needs at
      least ``H = max(max_j |wrap(q_goal - q)_j| / D_j, |p_goal - p| / D_end)`` edges;
    - time: ``max(alpha · max_j |wrap(q_goal - q)_j| / vmax_j, H · min duration)`` where
      ``alpha = min_e duration_e / max_j(|wrapped dq_e,j| / vmax_j)`` (<= 1): the joint
      changes of a path's edges sum to the goal difference modulo 2π;
    - volume: ``H · min cloud size``.

    Each term satisfies h(i) <= c(i, k) + h(k) over every edge (triangle inequality on
    the circle and in space), and so does their maximum.

    Computed once per (goal, cost) and roadmap (:data:`HEURISTIC_MEMO_BYTES`); each call
    returns its own copy.
    """
    prep = _prepared(roadmap)
    mode = {"hops": 0, "volume": 1, "time": 2}[cost]
    memo = prep.heuristics
    key = (int(goal), cost)
    h = memo.get(key)
    if h is None:
        h = _heuristic_kernel(roadmap.q_rad, roadmap.end_position, goal, prep.max_joint_step,
                              prep.max_end_step, model.MAX_SPEED, prep.time_alpha,
                              prep.min_cost[cost], mode)
        if (len(memo) + 1) * h.nbytes > HEURISTIC_MEMO_BYTES:
            memo.clear()
        memo[key] = h
    return h.copy()  # the caller's own array, as before the memo


@numba.njit(cache=True, nogil=True)
def _heuristic_kernel(q: FloatArray, end: FloatArray, goal: int, max_joint_step: FloatArray,
                      max_end_step: float, vmax: FloatArray, alpha: float, min_cost: float,
                      mode: int) -> FloatArray:
    """The bounds of :func:`heuristic`; mode 0 hops, 1 volume, 2 time. Shape (M,)."""
    m = q.shape[0]
    out = np.empty(m)
    two_pi = 2.0 * np.pi
    # Shave a relative 1e-9 so that rounding never makes the bound exceed a true cost.
    shave = 1.0 - 1e-9
    for i in range(m):
        hops = 0.0
        tmin = 0.0
        for j in range(6):
            d = q[goal, j] - q[i, j]
            d = abs(d - two_pi * np.floor(d / two_pi + 0.5))
            if max_joint_step[j] > 1e-12:
                hops = max(hops, d / max_joint_step[j])
            tmin = max(tmin, d / vmax[j])
        if max_end_step > 1e-12:
            dx = end[goal, 0] - end[i, 0]
            dy = end[goal, 1] - end[i, 1]
            dz = end[goal, 2] - end[i, 2]
            hops = max(hops, np.sqrt(dx * dx + dy * dy + dz * dz) / max_end_step)
        if mode == 0:
            out[i] = hops * shave
        elif mode == 1:
            out[i] = hops * min_cost * shave
        else:
            out[i] = max(alpha * tmin, hops * min_cost) * shave
    return out


# --- A* ---------------------------------------------------------------------------------


@numba.njit(cache=True, nogil=True)
def _astar_kernel(
    offsets: IntArray, dst: IntArray, cost: FloatArray, words: U64, occ_idx: IntArray,
    occ_val: U64, state: npt.NDArray[np.int8], h: FloatArray, blocked_node: BoolArray,
    start: int, goal: int, max_expansions: int,
) -> tuple[float, IntArray, int, int, bool]:
    """A* from start to goal over CSR edges. ``state`` (E,) per CSR position: 0 not yet
    tested (tested here against the occupied words ``occ_idx``/``occ_val``), 1 free,
    2 blocked. Returns (cost of goal or inf, predecessor CSR position per milestone,
    milestones expanded, clouds tested, whether the search stopped at ``max_expansions``
    before the goal was expanded)."""
    m = len(offsets) - 1
    g = np.full(m, np.inf)
    pred = np.full(m, -1, dtype=np.int64)
    closed = np.zeros(m, dtype=np.bool_)
    cap = len(dst) + 1
    keys = np.empty(cap, dtype=np.float64)
    nodes = np.empty(cap, dtype=np.int64)
    g[start] = 0.0
    size = heap_push(keys, nodes, 0, h[start], start)
    expanded = 0
    checked = 0
    n_occ = len(occ_idx)
    limited = False
    while size > 0:
        n = nodes[0]
        size = heap_pop(keys, nodes, size)
        if closed[n]:
            continue
        closed[n] = True
        expanded += 1
        if n == goal:
            break
        if expanded >= max_expansions:
            limited = True
            break
        gn = g[n]
        for p in range(offsets[n], offsets[n + 1]):
            v = dst[p]
            if closed[v] or blocked_node[v]:
                continue
            ng = gn + cost[p]
            if ng >= g[v]:
                continue
            s = state[p]
            if s == 0:
                checked += 1
                s = 1
                for t in range(n_occ):
                    if words[p, occ_idx[t]] & occ_val[t]:
                        s = 2
                        break
                state[p] = s
            if s == 2:
                continue
            g[v] = ng
            pred[v] = p
            size = heap_push(keys, nodes, size, ng + h[v], v)
    return g[goal], pred, expanded, checked, limited


_WARM = False


def warm_up() -> None:
    """Compile the A* kernel now (numba; cached on disk after the first run)."""
    global _WARM
    if _WARM:
        return
    offsets = np.array([0, 1, 1], dtype=np.int64)
    _astar_kernel(offsets, np.array([1], dtype=np.int64), np.ones(1),
                  np.zeros((1, 1), dtype=np.uint64), np.zeros(1, dtype=np.int64),
                  np.ones(1, dtype=np.uint64), np.zeros(1, dtype=np.int8), np.zeros(2),
                  np.zeros(2, dtype=np.bool_), 0, 1, 10)
    _WARM = True


def _endpoint_status(roadmap: Roadmap, start: object, goal: object, occ: U64,
                     t0: float) -> tuple[int, int, BoolArray | None, PathResult | None]:
    s = _row(start, "start")
    g = _row(goal, "goal")
    m = roadmap.n_milestones
    if not 0 <= s < m:
        return s, g, None, _result(PathStatus.INVALID_START, t0)
    if not 0 <= g < m:
        return s, g, None, _result(PathStatus.INVALID_GOAL, t0)
    valid = valid_milestones(roadmap, occ)
    if not valid[s]:
        return s, g, valid, _result(PathStatus.START_BLOCKED, t0)
    if not valid[g]:
        return s, g, valid, _result(PathStatus.GOAL_BLOCKED, t0)
    return s, g, valid, None


def _path_from_pred(prep: _Prepared, roadmap: Roadmap, pred: IntArray, start: int,
                    goal: int) -> tuple[IntArray, IntArray]:
    edges: list[int] = []
    n = goal
    while n != start:
        e = int(prep.edge_of_position[pred[n]])
        edges.append(e)
        n = int(roadmap.src[e])
    edge_ids = np.array(edges[::-1], dtype=np.int64)
    path = np.concatenate([[start], roadmap.dst[edge_ids]]).astype(np.int64)
    return path, edge_ids


def _found(roadmap: Roadmap, path: IntArray, edge_ids: IntArray, cost: float, occ: U64,
           settings: PlannerSettings, t0: float, checked: int, expanded: int,
           optimal: bool) -> PathResult:
    if settings.verify and not verify_path(roadmap, edge_ids, occ, path):
        raise AssertionError("planner invariant broken: a path found is not free")
    return PathResult(PathStatus.FOUND, path, edge_ids, cost, checked,
                      time.perf_counter() - t0, expanded, optimal)


def astar(
    roadmap: Roadmap,
    start: Row,
    goal: Row,
    occupancy_words: npt.ArrayLike,
    cost: Cost = "time",
    settings: PlannerSettings = DEFAULT_PLANNER,
) -> PathResult:
    """The cheapest collision-free path of milestones from ``start`` to ``goal``.

    Args:
        roadmap: the milestones and edge clouds.
        start, goal: roadmap rows (not milestone ids); one outside 0..M-1 gives
            ``INVALID_START`` / ``INVALID_GOAL``.
        occupancy_words: occupied boxes as a bitset over ``roadmap.grid``, shape (W,).
        cost: ``"time"`` (sum of move durations), ``"volume"`` (sum of cloud sizes) or
            ``"hops"`` (number of moves).
        settings: see :class:`PlannerSettings`.

    Returns:
        A :class:`PathResult` (``optimal`` when found); ``LIMIT_REACHED`` when
        ``settings.max_expansions`` milestones were expanded before the goal;
        ``edges_checked`` counts the clouds tested (all E with ``edge_check="mask"``, those
        the search relaxed with ``"lazy"``).
    """
    t0 = time.perf_counter()
    cost = _check_cost(cost)
    occ = check_occupancy(roadmap, occupancy_words)
    s, g, valid, early = _endpoint_status(roadmap, start, goal, occ, t0)
    if early is not None:
        return early
    assert valid is not None
    if s == g:
        single: IntArray = np.array([s], dtype=np.int64)
        return _found(roadmap, single, _EMPTY, 0.0, occ, settings, t0, 0, 0, True)
    prep = _prepared(roadmap)
    warm_up()
    h = heuristic(roadmap, g, cost)
    occ_idx = np.flatnonzero(occ).astype(np.int64)
    if settings.edge_check == "mask":
        state = _state_in_order(prep, occ)
        checked = roadmap.n_edges
    else:
        state = prep.base_state.copy()
        checked = 0
    total, pred, expanded, tested, limited = _astar_kernel(
        prep.offsets, prep.dst, prep.costs[cost], prep.words, occ_idx, occ[occ_idx],
        state, h, ~valid, s, g, settings.max_expansions)
    checked += int(tested)
    if limited:  # the goal was not expanded: its cost (if any) is not proved optimal
        return _result(PathStatus.LIMIT_REACHED, t0, checked, int(expanded))
    if not math.isfinite(total):
        return _result(PathStatus.NO_PATH, t0, checked, int(expanded))
    path, edge_ids = _path_from_pred(prep, roadmap, pred, s, g)
    return _found(roadmap, path, edge_ids, float(total), occ, settings, t0, checked,
                  int(expanded), True)


def dijkstra_csgraph(
    roadmap: Roadmap,
    start: Row,
    goal: Row,
    occupancy_words: npt.ArrayLike,
    cost: Cost = "time",
    settings: PlannerSettings = DEFAULT_PLANNER,
) -> PathResult:
    """The same query by scipy.sparse.csgraph's Dijkstra over the masked CSR graph (the
    baseline A* is measured against; blocked edges get an infinite weight)."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import dijkstra

    t0 = time.perf_counter()
    cost = _check_cost(cost)
    occ = check_occupancy(roadmap, occupancy_words)
    s, g, valid, early = _endpoint_status(roadmap, start, goal, occ, t0)
    if early is not None:
        return early
    assert valid is not None
    prep = _prepared(roadmap)
    free = _free_in_order(prep, occ) & valid[prep.dst]
    data = np.where(free, prep.costs[cost], np.inf)
    m = roadmap.n_milestones
    graph = csr_matrix((data, prep.dst, prep.offsets), shape=(m, m))
    dist, pred = dijkstra(graph, directed=True, indices=s, return_predecessors=True)
    total = float(dist[g])
    if not math.isfinite(total):
        return _result(PathStatus.NO_PATH, t0, roadmap.n_edges, m)
    nodes = [g]
    while nodes[-1] != s:
        nodes.append(int(pred[nodes[-1]]))
    path = np.array(nodes[::-1], dtype=np.int64)
    edge_ids = _cheapest_edges(roadmap, prep, path, free, cost)
    total = float(np.asarray(prep.costs[cost])[prep.position_of_edge[edge_ids]].sum())
    return _found(roadmap, path, edge_ids, total, occ, settings, t0, roadmap.n_edges, m, True)


def _cheapest_edges(roadmap: Roadmap, prep: _Prepared, path: IntArray, free: BoolArray,
                    cost: Cost) -> IntArray:
    out = []
    for a, b in itertools.pairwise(path.tolist()):
        lo, hi = int(prep.offsets[a]), int(prep.offsets[a + 1])
        cand = np.arange(lo, hi)[(prep.dst[lo:hi] == b) & free[lo:hi]]
        best = cand[np.argmin(prep.costs[cost][cand])]
        out.append(int(prep.edge_of_position[best]))
    return np.array(out, dtype=np.int64)


# --- The report's greedy depth-first search --------------------------------------------


def path_finding_distance(roadmap: Roadmap, goal: int, angle_weight: float) -> FloatArray:
    """Report 4.5.3: end-effector distance to the goal (m) plus ``angle_weight`` times the
    sum of |wrapped joint differences| (rad), for every milestone, shape (M,)."""
    dend = np.linalg.norm(roadmap.end_position - roadmap.end_position[goal], axis=1)
    dq = np.abs(model.wrap_angle(roadmap.q_rad - roadmap.q_rad[goal])).sum(axis=1)
    return dend + angle_weight * dq


def greedy_report(
    roadmap: Roadmap,
    start: Row,
    goal: Row,
    occupancy_words: npt.ArrayLike,
    cost: Cost = "time",
    settings: PlannerSettings = DEFAULT_PLANNER,
) -> PathResult:
    """The report's ``obstacleAvoidance``/``findPath`` (4.5.5): greedy depth-first search.

    From the current milestone, try the untested neighbours closest first by the
    path-finding distance to the goal; a neighbour's cloud is tested only when it is the
    one chosen (collision check delayed); a free one is marked tested and searched from,
    recursively; when all are exhausted, back up. Not optimal; ``cost`` only says how the
    returned path's cost is summed. ``edges_checked`` counts the clouds tested (the
    report's "cloud computations").
    """
    t0 = time.perf_counter()
    cost = _check_cost(cost)
    occ = check_occupancy(roadmap, occupancy_words)
    s, g, _, early = _endpoint_status(roadmap, start, goal, occ, t0)
    if early is not None:
        return early
    prep = _prepared(roadmap)
    dist = path_finding_distance(roadmap, g, settings.angle_weight)
    occ_idx = np.flatnonzero(occ)
    occ_words = [int(occ[w]) for w in occ_idx]
    words = prep.words
    tested = np.zeros(roadmap.n_milestones, dtype=bool)
    tested[s] = True
    checked = 0
    visited = 1

    def candidates(n: int) -> list[int]:
        lo, hi = int(prep.offsets[n]), int(prep.offsets[n + 1])
        pos = np.arange(lo, hi)
        return pos[np.argsort(dist[prep.dst[lo:hi]], kind="stable")].tolist()

    # Iterative form of the recursion: one (milestone, ordered candidates, next index)
    # frame per level, the CSR position taken to reach it in `taken`.
    stack: list[tuple[int, list[int], list[int]]] = [(s, candidates(s), [0])]
    taken: list[int] = []
    found = s == g
    limited = False
    while stack and not found:
        if visited >= settings.max_expansions:
            limited = True
            break
        _, cand, nxt = stack[-1]
        advanced = False
        while nxt[0] < len(cand):
            p = cand[nxt[0]]
            nxt[0] += 1
            v = int(prep.dst[p])
            if tested[v]:
                continue
            if prep.base_state[p] == 2:
                continue
            checked += 1
            row = words[p]
            if any(int(row[w]) & ow for w, ow in zip(occ_idx, occ_words, strict=True)):
                continue
            tested[v] = True
            visited += 1
            taken.append(p)
            if v == g:
                found = True
            else:
                stack.append((v, candidates(v), [0]))
            advanced = True
            break
        if not advanced:
            stack.pop()
            if taken:
                taken.pop()
    if not found:
        status = PathStatus.LIMIT_REACHED if limited else PathStatus.NO_PATH
        return _result(status, t0, checked, visited)
    edge_ids = prep.edge_of_position[np.array(taken, dtype=np.int64)].astype(np.int64)
    path = np.concatenate([[s], roadmap.dst[edge_ids]]).astype(np.int64)
    total = float(prep.costs[cost][np.array(taken, dtype=np.int64)].sum()) if taken else 0.0
    return _found(roadmap, path, edge_ids, total, occ, settings, t0, checked, visited, s == g)


def plan(
    roadmap: Roadmap,
    start: Row,
    goal: Row,
    occupancy_words: npt.ArrayLike,
    cost: Cost = "time",
    algorithm: Algorithm = "astar",
    settings: PlannerSettings = DEFAULT_PLANNER,
) -> PathResult:
    """The path query of ``algorithm``: ``"astar"`` (:func:`astar`, optimal) or ``"report"``
    (:func:`greedy_report`, not optimal); anything else is a ``ValueError``."""
    if algorithm == "astar":
        return astar(roadmap, start, goal, occupancy_words, cost, settings)
    if algorithm == "report":
        return greedy_report(roadmap, start, goal, occupancy_words, cost, settings)
    raise ValueError(f"algorithm: expected one of {list(ALGORITHMS)}, got {algorithm!r}")


__all__ = [
    "ALGORITHMS",
    "COSTS",
    "DEFAULT_PLANNER",
    "PathResult",
    "PathStatus",
    "PlannerSettings",
    "astar",
    "dijkstra_csgraph",
    "free_edges",
    "greedy_report",
    "heuristic",
    "milestone_valid",
    "path_finding_distance",
    "path_steps",
    "plan",
    "prepare",
    "valid_milestones",
    "verify_path",
    "warm_up",
]
