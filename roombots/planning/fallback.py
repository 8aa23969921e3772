"""The online fallback planner over the fine lattice when the roadmap has no path.

The search space is the fine lattice of :mod:`roombots.planning.fine` (S every π/3, M every
π/4; from every node its 72 one- and two-joint moves) **plus the roadmap's stored edges** out
of every node that is a roadmap milestone. :func:`fallback_search` searches it in one of two
ways:

- when the :class:`FineClouds` hold a stored level (a database built with ``--resolution
  fine``), the **indexed search** of :mod:`roombots.planning.fine_search`: every stored move
  decided at once by bitsets, a compiled flood fill (the ``no_path`` proof) and A*; if the
  level lacks moves the query needs, the lazy search below goes on with what is left of the
  budget;
- otherwise the **lazy search** described here.

In the lazy search, edges are evaluated lazily (lazy weighted A*):

- a successor is pushed with its cost (the move's duration, known from its increments) and
  its cloud is only looked at when the entry reaches the top of the open list;
- clouds come, in this order, from the roadmap (stored edges: one AND with the occupancy
  bitset), from a :class:`FineClouds` store (a database's fine level, or the clouds computed
  by earlier queries: a bounded cache keyed by fine key, so the symmetries of
  :mod:`roombots.planning.fine` are shared), or are computed now with the batched kernel
  (:func:`roombots.clouds.api.compute_clouds` on the next ``batch`` unknown entries of the
  open list at once);
- a node with an element centre in an occupied box is never entered (its element fills part
  of that box), so such moves need no cloud at all.

Outcomes (:class:`FallbackResult`) say what was proved: ``found`` (optimal over the lattice
for the cost when the search ran to the end), ``no_path`` (every node reachable from the
start in this occupancy was expanded: the lattice named in ``resolution`` holds no path),
``limit_reached`` (the time budget or the expansion cap ran out: nothing proved). Every path
is re-verified with a whole-path sweep (every leg computed again by the kernel, not read from
a cache) before it is returned; a failure is a bug (``AssertionError``).
"""

from __future__ import annotations

import heapq
import math
import threading
import time
import weakref
from collections import OrderedDict
from dataclasses import dataclass, field, replace

import numpy as np
import numpy.typing as npt

from roombots import model
from roombots.clouds.api import CloudSettings, compute_clouds
from roombots.clouds.types import DEFAULT_CLOUD
from roombots.model.constants import Connection, FloatArray, IntArray
from roombots.model.grid import U64
from roombots.model.kinematics import forward_kinematics
from roombots.planning import fine
from roombots.planning.fine_search import FineIndex, indexed_search
from roombots.planning.milestones import rotate_boxes
from roombots.planning.planner import Cost, PathStatus, check_occupancy
from roombots.planning.roadmap import Roadmap, Row

ROADMAP_NAME = "roadmap (shape positions and their stored neighbour edges)"
FALLBACK_RESOLUTION = f"{fine.RESOLUTION_NAME} plus the roadmap's stored edges"


@dataclass(frozen=True)
class FallbackSettings:
    """Bounds of one fallback search (defaults beside them)."""

    budget_s: float = 0.2
    """Wall-time budget of the search (s); past it the answer is ``limit_reached``."""
    batch: int = 16
    """Unknown clouds computed per kernel call (the next entries of the open list)."""
    max_expansions: int = 200_000
    """Bound on nodes expanded (a safety net: the lattice has 82,944 nodes)."""
    use_roadmap_edges: bool = True
    """Also follow the roadmap's stored edges out of milestone nodes."""
    method: str = "auto"
    """``"auto"``: the indexed search (:mod:`roombots.planning.fine_search`) when the clouds
    hold a stored level (then the lazy search, with what is left of the budget, only if that
    level lacks keys the query needs), else the lazy search; ``"lazy"``: the lazy search
    only."""
    chunk: int = 2048
    """Expansions of the indexed search between two looks at the clock."""
    weight: float | None = None
    """1: A* with a consistent heuristic (the per-joint max of the joint distances to the
    goal, as a lower bound of the cost): the path found is optimal. > 1: weighted best-first
    search, f = g + weight · (the sum over the joints of that lower bound): it dives towards
    the goal and finds paths with far fewer expansions, not optimal (``optimal`` false). A
    ``no_path`` is exhaustive either way. ``None`` (default): 1 for the indexed search
    (every edge is one bit test: optimal A* decides the benchmark's queries in about 10 ms
    p50), 2 for the lazy search (with 200 ms it finds 12 of the 13 paths the reference
    finds where weight 1 finds 1; ``docs/results/completeness.md``)."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.budget_s) and self.budget_s > 0):
            raise ValueError(f"budget_s: expected a positive number of seconds, got "
                             f"{self.budget_s}")
        if not 1 <= self.batch <= 4096:
            raise ValueError(f"batch: expected 1..4096, got {self.batch}")
        if not self.max_expansions >= 1:
            raise ValueError(f"max_expansions: expected >= 1, got {self.max_expansions}")
        if self.method not in ("auto", "lazy"):
            raise ValueError(f"method: expected 'auto' or 'lazy', got {self.method!r}")
        if not 1 <= self.chunk <= 1 << 20:
            raise ValueError(f"chunk: expected 1..{1 << 20}, got {self.chunk}")
        if self.weight is not None and not (math.isfinite(self.weight) and self.weight >= 1.0):
            raise ValueError(f"weight: expected a number >= 1, got {self.weight}")


DEFAULT_FALLBACK = FallbackSettings()
INDEXED_WEIGHT = 1.0
"""The weight of the indexed search when :attr:`FallbackSettings.weight` is ``None``."""
LAZY_WEIGHT = 2.0
"""The weight of the lazy search when :attr:`FallbackSettings.weight` is ``None``."""


@dataclass(frozen=True)
class FineCloud:
    """The cloud of a fine key (canonical move), in the canonical frame.

    Attributes:
        boxes: boxes of the cloud, shape (M, 3) int64.
        self_collides: whether the move self-collides (such an edge is never used).
    """

    boxes: IntArray
    self_collides: bool


class FineClouds:
    """Clouds by packed fine key: a fixed part (a database's fine level, read-only arrays)
    and a bounded LRU cache of the clouds computed online. Thread-safe.

    Args:
        connection: the connection type.
        cloud_settings: the settings computed clouds use (the database's).
        cache_size: most computed clouds kept.
    """

    def __init__(self, connection: Connection | str, cloud_settings: CloudSettings = DEFAULT_CLOUD,
                 cache_size: int = 200_000) -> None:
        if cache_size < 0:
            raise ValueError(f"cache_size: expected >= 0, got {cache_size}")
        self.connection = Connection.parse(connection)
        self.cloud_settings = cloud_settings
        self.cache_size = cache_size
        self._cache: OrderedDict[int, FineCloud] = OrderedDict()
        self._lock = threading.Lock()
        self._codes: IntArray = np.zeros(0, dtype=np.int64)
        self._offsets: IntArray = np.zeros(1, dtype=np.int64)
        self._boxes: npt.NDArray[np.integer] = np.zeros((0, 3), dtype=np.int8)
        self._self: npt.NDArray[np.bool_] = np.zeros(0, dtype=bool)
        self.computed = 0
        self.index: FineIndex | None = None
        """The inverted index of the stored level (``None`` until :meth:`load`)."""

    def load(self, codes: npt.ArrayLike, offsets: npt.ArrayLike, boxes: npt.ArrayLike,
             self_collides: npt.ArrayLike, index: bool = True) -> None:
        """Use stored clouds: sorted packed keys (K,), CSR offsets (K + 1,) into ``boxes``
        (N, 3) (canonical frame; any integer dtype, kept as given: int8 from the store), and
        whether each move self-collides (K,). ``index``: also build the
        :class:`~roombots.planning.fine_search.FineIndex` that the indexed search uses
        (about 47 MB and 1 s for a full level)."""
        c = np.asarray(codes, dtype=np.int64)
        o = np.asarray(offsets, dtype=np.int64)
        b = np.asarray(boxes).reshape(-1, 3)
        if not np.issubdtype(b.dtype, np.integer):
            raise ValueError(f"fine level: expected integer boxes, got dtype {b.dtype}")
        s = np.asarray(self_collides, dtype=bool)
        if o.shape != (len(c) + 1,) or s.shape != (len(c),) or (len(o) and o[-1] != len(b)):
            raise ValueError("fine level: expected codes (K,), offsets (K+1,) ending at the "
                             "number of boxes, self_collides (K,)")
        if len(c) > 1 and not (np.diff(c) > 0).all():
            raise ValueError("fine level: expected strictly increasing key codes")
        self._codes, self._offsets, self._boxes, self._self = c, o, b, s
        self.index = FineIndex.build(self.connection, c, o, b, s) if index else None

    def cached_level(self) -> tuple[IntArray, IntArray, npt.NDArray[np.int8],
                                    npt.NDArray[np.bool_]]:
        """The clouds computed online so far as a level :meth:`load` takes (sorted packed
        keys (K,), CSR offsets (K + 1,), boxes (N, 3) int8, self-collision flags (K,))."""
        with self._lock:
            items = sorted(self._cache.items())
        codes = np.array([k for k, _ in items], dtype=np.int64)
        sizes = np.array([len(v.boxes) for _, v in items], dtype=np.int64)
        offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        boxes = (np.concatenate([v.boxes for _, v in items]).astype(np.int8) if items
                 else np.zeros((0, 3), dtype=np.int8))
        return codes, offsets, boxes.reshape(-1, 3), np.array(
            [v.self_collides for _, v in items], dtype=bool)

    @property
    def stored(self) -> int:
        """Number of stored (database) clouds."""
        return len(self._codes)

    def __len__(self) -> int:
        return self.stored + len(self._cache)

    def get(self, code: int) -> FineCloud | None:
        """The cloud of a packed key, or ``None`` if neither stored nor cached."""
        if len(self._codes):
            i = int(np.searchsorted(self._codes, code))
            if i < len(self._codes) and int(self._codes[i]) == code:
                lo, hi = int(self._offsets[i]), int(self._offsets[i + 1])
                return FineCloud(self._boxes[lo:hi].astype(np.int64), bool(self._self[i]))
        with self._lock:
            hit = self._cache.get(code)
            if hit is not None:
                self._cache.move_to_end(code)
            return hit

    def compute(self, codes: npt.ArrayLike) -> list[FineCloud]:
        """Compute (one batched kernel call) and cache the clouds of packed keys (N,)."""
        c = np.asarray(codes, dtype=np.int64).reshape(-1)
        if not len(c):
            return []
        q_from, q_to = fine.moves_from_fine_keys(fine.unpack_keys(c))
        clouds = compute_clouds(q_from, q_to, self.connection, self.cloud_settings)
        out = [FineCloud(np.asarray(x.boxes, dtype=np.int64), x.self_collision is not None)
               for x in clouds]
        with self._lock:
            self.computed += len(out)
            if self.cache_size:
                for k, v in zip(c.tolist(), out, strict=True):
                    self._cache[k] = v
                    self._cache.move_to_end(k)
                while len(self._cache) > self.cache_size:
                    self._cache.popitem(last=False)
        return out


@dataclass(frozen=True)
class FallbackResult:
    """The outcome of one fallback search.

    Attributes:
        status: ``FOUND``, ``NO_PATH`` (the lattice of ``resolution`` was exhausted) or
            ``LIMIT_REACHED`` (budget or expansion cap; nothing proved).
        resolution: the search space searched (see :data:`FALLBACK_RESOLUTION`).
        q_path: the path's joint vectors (rad), shape (K + 1, 6), from the start as given
            (empty unless found).
        rows: roadmap row of each path node, or -1 for a lattice node that is not a
            milestone, shape (K + 1,).
        clouds: the cloud of each step in the root frame, K arrays of shape (M, 3).
        durations: duration of each step (s), shape (K,).
        stored_steps: whether each step is a stored roadmap edge, shape (K,).
        cost: the path's cost in the query's cost (``inf`` unless found).
        optimal: the cost is the least over the search space (the search finished).
        expanded: nodes expanded.
        clouds_computed: clouds computed by the kernel during this search.
        clouds_reused: fine clouds found stored or cached.
        edges_checked: clouds tested against the occupancy (stored, cached or computed).
        elapsed_s: wall time (s), re-verification included.
        verified: the whole path was swept again and found free.
    """

    status: PathStatus
    resolution: str
    q_path: FloatArray
    rows: IntArray
    clouds: tuple[IntArray, ...]
    durations: FloatArray
    stored_steps: npt.NDArray[np.bool_]
    cost: float
    optimal: bool
    expanded: int
    clouds_computed: int
    clouds_reused: int
    edges_checked: int
    elapsed_s: float
    verified: bool = False

    @property
    def found(self) -> bool:
        return self.status is PathStatus.FOUND


# --- occupancy in the canonical frames ------------------------------------------------


@dataclass(frozen=True)
class _Occupied:
    """The occupied boxes as dense boolean grids, one per turn of joint 0: ``turned[u][b]``
    says whether ``rotate_boxes(b, u)`` is occupied (so a canonical cloud turned ``u`` times
    is tested without turning it). Coordinates are offset by ``pad``; boxes beyond the grid
    are never occupied."""

    boxes: IntArray  # (K, 3)
    pad: int
    turned: tuple[npt.NDArray[np.bool_], ...] = field(repr=False)
    plain: set[tuple[int, int, int]] = field(repr=False)

    @classmethod
    def of(cls, boxes: IntArray, pad: int) -> _Occupied:
        n = 2 * pad + 3
        turned = []
        for u in range(3):
            a = np.zeros((n, n, n), dtype=bool)
            if len(boxes):
                b = rotate_boxes(boxes, (3 - u) % 3) + pad + 1
                a[b[:, 0], b[:, 1], b[:, 2]] = True
            turned.append(a)
        return cls(boxes, pad, tuple(turned), {tuple(b) for b in boxes.tolist()})

    def hits(self, boxes: IntArray, turns: int) -> bool:
        """Whether a canonical cloud (M, 3), turned ``turns`` times, meets the occupancy."""
        if not len(boxes):
            return False
        b = boxes + (self.pad + 1)
        if int(b.min()) < 0 or int(b.max()) > 2 * self.pad + 2:  # beyond: never occupied
            b = np.clip(b, 0, 2 * self.pad + 2)
        return bool(self.turned[turns][b[:, 0], b[:, 1], b[:, 2]].any())

    def hits_many(self, boxes: IntArray) -> npt.NDArray[np.bool_]:
        """Whether each of N sets of boxes (N, K, 3) (root frame) meets the occupancy, (N,)."""
        b = boxes + (self.pad + 1)
        if int(b.min()) < 0 or int(b.max()) > 2 * self.pad + 2:
            b = np.clip(b, 0, 2 * self.pad + 2)
        return np.asarray(self.turned[0][b[..., 0], b[..., 1], b[..., 2]].any(axis=-1))

    def hits_root(self, boxes: IntArray) -> IntArray:
        """The occupied boxes of a root-frame cloud (M, 3), shape (K, 3)."""
        keep = [i for i, b in enumerate(np.asarray(boxes).tolist()) if tuple(b) in self.plain]
        return np.asarray(boxes, dtype=np.int64).reshape(-1, 3)[keep]


# --- the search -----------------------------------------------------------------------


_ROADMAP = -1  # edge kind of a stored roadmap edge in an open-list entry


@dataclass
class _Ctx:
    roadmap: Roadmap
    occ_words: U64
    occ: _Occupied
    clouds: FineClouds
    cost: Cost
    durations: FloatArray
    row_of_code: dict[int, int]
    goal_steps: IntArray
    goal_code: int
    h_scale: FloatArray  # (6,) per-joint weight of the heuristic
    weight: float = 1.0  # 1: max over joints (consistent); > 1: weight * sum over joints
    checked: int = 0
    computed: int = 0
    reused: int = 0


def _wrap_steps(d: IntArray) -> IntArray:
    """Step differences (..., 6) wrapped to (-P/2, P/2] per joint."""
    p = fine.PERIOD
    return np.mod(d + p // 2 - 1, p) - (p // 2 - 1)


def _heuristic(ctx: _Ctx, steps: IntArray) -> float:
    return float(_heuristics(ctx, steps[None, :])[0])


def _heuristics(ctx: _Ctx, steps: IntArray) -> FloatArray:
    """The heuristic of nodes (N, 6), shape (N,)."""
    d = np.abs(_wrap_steps(ctx.goal_steps[None, :] - steps)) * ctx.h_scale[None, :]
    if ctx.weight == 1.0:
        return np.asarray(d.max(axis=1), dtype=np.float64)
    return np.asarray(ctx.weight * d.sum(axis=1), dtype=np.float64)


class _NodeBoxes:
    """The element boxes (box of each element centre) of the lattice's nodes of one
    connection type, computed by forward kinematics on first need and kept (shared by every
    query): shape (82,944, 4, 3) int8 and a known mask."""

    def __init__(self, connection: Connection) -> None:
        self.connection = connection
        self.boxes = np.zeros((fine.N_NODES, 4, 3), dtype=np.int8)
        self.known = np.zeros(fine.N_NODES, dtype=bool)

    def of(self, codes: IntArray, steps: IntArray) -> IntArray:
        """Element boxes of nodes ``codes`` (N,) with steps (N, 6), shape (N, 4, 3) int64."""
        todo = ~self.known[codes]
        if todo.any():
            centres = forward_kinematics(fine.rad_from_steps(steps[todo]),
                                         self.connection).element_centres_root
            self.boxes[codes[todo]] = np.rint(centres / model.BOX).astype(np.int8)
            self.known[codes[todo]] = True
        return self.boxes[codes].astype(np.int64)


_NODE_BOXES: dict[Connection, _NodeBoxes] = {}
_NODE_LOCK = threading.Lock()


def _node_boxes(connection: Connection) -> _NodeBoxes:
    with _NODE_LOCK:
        nb = _NODE_BOXES.get(connection)
        if nb is None:
            nb = _NodeBoxes(connection)
            _NODE_BOXES[connection] = nb
        return nb


def _nodes_blocked(ctx: _Ctx, steps: IntArray, codes: IntArray) -> npt.NDArray[np.bool_]:
    """Whether each node (N, 6) (codes (N,)) has an element centre in an occupied box."""
    if not len(ctx.occ.boxes):
        return np.zeros(len(codes), dtype=bool)
    boxes = _node_boxes(ctx.roadmap.connection).of(codes, steps)  # (N, 4, 3)
    return ctx.occ.hits_many(boxes)


def fallback_search(
    roadmap: Roadmap,
    start: Row,
    goal: Row,
    occupancy_words: npt.ArrayLike,
    clouds: FineClouds,
    cost: Cost = "time",
    settings: FallbackSettings = DEFAULT_FALLBACK,
    q_start: npt.ArrayLike | None = None,
) -> FallbackResult:
    """Lazy A* over the fine lattice plus the roadmap's edges, from roadmap row ``start`` to
    ``goal`` in the occupancy (W,) over ``roadmap.grid``.

    The caller has checked that both ends are valid milestones (clear of the occupancy);
    ``q_start`` (6,) rad is the start as given (any multiple of 2π away from its milestone;
    default the milestone's joint vector). ``cost`` ``"time"`` or ``"hops"`` are known before
    an edge is evaluated; ``"volume"`` is the cloud size (an edge is pushed with 1 box and
    pushed again with its size once evaluated).
    """
    t0 = time.perf_counter()
    if cost not in ("time", "volume", "hops"):
        raise ValueError(f"cost: expected one of ['time', 'volume', 'hops'], got {cost!r}")
    if clouds.connection is not roadmap.connection:
        raise ValueError(f"clouds: expected the clouds of {roadmap.connection.value}, got "
                         f"{clouds.connection.value}")
    m = roadmap.n_milestones
    for name, v in (("start", start), ("goal", goal)):
        if isinstance(v, bool) or not isinstance(v, int | np.integer) or not 0 <= int(v) < m:
            raise ValueError(f"{name}: expected a roadmap row in 0..{m - 1}, got {v!r}")
    occ_words = check_occupancy(roadmap, occupancy_words)
    occ_boxes = roadmap.grid.boxes_from_words(occ_words)
    pad = int(max(roadmap.grid.shape)) + 2
    occ = _Occupied.of(np.asarray(occ_boxes, dtype=np.int64).reshape(-1, 3), pad)
    q0 = (np.asarray(roadmap.q_rad[start], dtype=np.float64) if q_start is None
          else np.asarray(q_start, dtype=np.float64).reshape(6))

    lattice_rows, row_of_code = _lattice_of(roadmap)
    s_steps = lattice_rows[int(start)]
    g_steps = lattice_rows[int(goal)]
    if s_steps is None or g_steps is None:
        raise ValueError("start, goal: expected milestones on the fine lattice")

    durations = fine.move_durations()
    if cost == "time":
        move_cost = durations
        rm_cost = np.asarray(roadmap.duration, dtype=np.float64)
        # a lower bound of any edge's duration per step of each joint
        per_step = fine.STEP / model.MAX_SPEED
        alpha = min(fine.time_lower_bound_factor(), _roadmap_bounds(roadmap)[0])
        h_scale: FloatArray = np.asarray(alpha * per_step, dtype=np.float64)
    elif cost == "hops":
        move_cost = np.ones(len(durations))
        rm_cost = np.ones(roadmap.n_edges)
        h_scale = np.asarray(1.0 / _roadmap_bounds(roadmap)[1], dtype=np.float64)
    else:
        move_cost = np.ones(len(durations))
        rm_cost = np.ones(roadmap.n_edges)  # pushed with the least possible volume
        h_scale = np.zeros(6)
    ctx = _Ctx(roadmap, occ_words, occ, clouds, cost, durations, row_of_code, g_steps,
               int(fine.node_code(g_steps)), np.asarray(h_scale, dtype=np.float64),
               float(settings.weight if settings.weight is not None else LAZY_WEIGHT))
    if settings.method == "auto" and clouds.index is not None:
        ctx.weight = float(settings.weight if settings.weight is not None else INDEXED_WEIGHT)
        res = _indexed(ctx, settings, s_steps, q0, move_cost, rm_cost, t0)
        if res is not None:
            return res
        ctx.weight = float(settings.weight if settings.weight is not None else LAZY_WEIGHT)
        # the stored level lacks keys this query needs: the lazy search, with what is left
        # (it computes the missing clouds)
        left = settings.budget_s - (time.perf_counter() - t0)
        if left <= 0:
            return _not_found(ctx, PathStatus.LIMIT_REACHED, 0, t0)
        settings = replace(settings, budget_s=left)

    # Open-list entry: (f, tie, g, code, parent code, kind, index, evaluated)
    # kind >= 0: fine move FINE_MOVES[kind]; kind == _ROADMAP: roadmap edge `index`.
    Entry = tuple[float, int, float, int, int, int, int, bool]
    heap: list[Entry] = []
    tie = 0
    closed: dict[int, tuple[int, int, int, float]] = {}  # code -> (parent, kind, index, g)
    steps_of: dict[int, IntArray] = {}
    s_code = int(fine.node_code(s_steps))
    steps_of[s_code] = s_steps
    heapq.heappush(heap, (_heuristic(ctx, s_steps), tie, 0.0, s_code, -1, 0, -1, True))
    expanded = 0
    status: PathStatus | None = None
    deadline = t0 + settings.budget_s

    best_eval: dict[int, float] = {s_code: 0.0}

    def push(g: float, code: int, parent: int, kind: int, index: int, evaluated: bool) -> None:
        nonlocal tie
        if code in closed or g >= best_eval.get(code, math.inf):
            return
        if evaluated:
            best_eval[code] = g
        # An unevaluated entry is never pruned by another unevaluated one: that one's edge
        # (another parent) may turn out blocked.
        tie += 1
        heapq.heappush(heap, (g + _heuristic(ctx, steps_of[code]), tie, g, code, parent, kind,
                              index, evaluated))

    while heap:
        if time.perf_counter() > deadline:
            status = PathStatus.LIMIT_REACHED
            break
        top = heapq.heappop(heap)
        _, _, g, code, parent, kind, index, evaluated = top
        if code in closed:
            continue
        if not evaluated:
            batch = [top]
            while heap and len(batch) < settings.batch:
                nxt = heap[0]
                if nxt[3] in closed:
                    heapq.heappop(heap)
                    continue
                if nxt[7]:
                    break
                batch.append(heapq.heappop(heap))
            for ent, (free, size) in zip(batch, _evaluate(ctx, steps_of, batch), strict=True):
                if free:
                    eg = ent[2] - 1.0 + size if cost == "volume" else ent[2]
                    push(eg, ent[3], ent[4], ent[5], ent[6], True)
            continue
        # evaluated: g is the node's cost (consistent heuristic)
        closed[code] = (parent, kind, index, g)
        expanded += 1
        if code == ctx.goal_code:
            status = PathStatus.FOUND
            break
        if expanded >= settings.max_expansions:
            status = PathStatus.LIMIT_REACHED
            break
        here = steps_of[code]
        succ = np.mod(here[None, :] + fine.FINE_MOVES, fine.PERIOD)
        succ_arr = fine.node_code(succ)
        blocked = _nodes_blocked(ctx, succ, succ_arr).tolist()
        succ_codes = succ_arr.tolist()
        hs = _heuristics(ctx, succ).tolist()
        for k in range(len(fine.FINE_MOVES)):
            c = succ_codes[k]
            if blocked[k] or c in closed:
                continue
            ng = g + float(move_cost[k])
            if ng >= best_eval.get(c, math.inf):
                continue
            if c not in steps_of:
                steps_of[c] = succ[k]
            tie += 1
            heapq.heappush(heap, (ng + hs[k], tie, ng, c, code, k, -1, False))
        row = row_of_code.get(code)
        if settings.use_roadmap_edges and row is not None:
            lo, hi = int(roadmap.out_offsets[row]), int(roadmap.out_offsets[row + 1])
            eids = roadmap.out_edges[lo:hi]
            if len(eids):
                ok = ~(roadmap.words[eids] & occ_words[None, :]).any(axis=1)
                if roadmap.self_collides is not None:
                    ok &= ~np.asarray(roadmap.self_collides, dtype=bool)[eids]
                ctx.checked += len(eids)
                for e in eids[ok].tolist():
                    dst_steps = lattice_rows[int(roadmap.dst[e])]
                    if dst_steps is None:
                        continue
                    c = int(fine.node_code(dst_steps))
                    if c in closed:
                        continue
                    steps_of.setdefault(c, dst_steps)
                    ec = float(rm_cost[e]) if cost != "volume" else float(
                        roadmap.cloud_size[e])
                    push(g + ec, c, code, _ROADMAP, int(e), True)
    if status is None:
        status = PathStatus.NO_PATH
    if status is not PathStatus.FOUND:
        return _not_found(ctx, status, expanded, t0)
    return _finish(ctx, closed, s_code, q0, steps_of, expanded, t0)


def _not_found(ctx: _Ctx, status: PathStatus, expanded: int, t0: float) -> FallbackResult:
    return FallbackResult(status, FALLBACK_RESOLUTION, np.zeros((0, 6)),
                          np.zeros(0, dtype=np.int64), (), np.zeros(0),
                          np.zeros(0, dtype=bool), math.inf, False, expanded, ctx.computed,
                          ctx.reused, ctx.checked, time.perf_counter() - t0)


def _indexed(ctx: _Ctx, settings: FallbackSettings, s_steps: IntArray, q0: FloatArray,
             move_cost: FloatArray, rm_cost: FloatArray, t0: float) -> FallbackResult | None:
    """The indexed search over the stored level; ``None`` when it proved nothing because the
    level lacks a key the query needs (the caller goes on with the lazy search)."""
    index = ctx.clouds.index
    assert index is not None
    rm = ctx.roadmap
    if ctx.cost == "volume":  # a roadmap edge costs its cloud's size (a move: its key's)
        rm_cost = np.asarray(rm.cloud_size, dtype=np.float64)
    out = indexed_search(index, rm, s_steps, ctx.goal_steps, ctx.occ.boxes, ctx.occ_words,
                         move_cost, rm_cost, ctx.cost == "volume", ctx.h_scale, ctx.weight,
                         settings.use_roadmap_edges, t0 + settings.budget_s,
                         settings.max_expansions, settings.chunk)
    ctx.checked += out.checked
    if out.status == "found":
        s_code = int(fine.node_code(s_steps))
        closed: dict[int, tuple[int, int, int, float]] = {}
        steps_of: dict[int, IntArray] = {s_code: s_steps}
        prev = s_code
        for code, kind, edge in out.chain:
            closed[code] = (prev, _ROADMAP if kind < 0 else kind, edge, out.cost)
            steps_of[code] = _steps_of_code(code)
            prev = code
        res = _finish(ctx, closed, s_code, q0, steps_of, out.expanded, t0)
        # optimal only for plain A* over a level that decided every edge it met
        return replace(res, optimal=res.optimal and not out.unknown)
    if out.status == "exhausted":
        if out.unknown:
            return None
        return _not_found(ctx, PathStatus.NO_PATH, out.expanded, t0)
    return _not_found(ctx, PathStatus.LIMIT_REACHED, out.expanded, t0)


def _steps_of_code(code: int) -> IntArray:
    """The lattice steps (6,) of a node code (inverse of :func:`fine.node_code`)."""
    out = np.empty(6, dtype=np.int64)
    for j in range(5, -1, -1):
        out[j] = code % int(fine.PERIOD[j])
        code //= int(fine.PERIOD[j])
    return out


_LATTICE: weakref.WeakKeyDictionary[Roadmap, tuple[list[IntArray | None], dict[int, int]]] = (
    weakref.WeakKeyDictionary())


def _lattice_of(roadmap: Roadmap) -> tuple[list[IntArray | None], dict[int, int]]:
    """Each roadmap row's lattice node (or ``None``) and the row of each node code (cached
    per roadmap)."""
    hit = _LATTICE.get(roadmap)
    if hit is None:
        rows = [fine.steps_from_rad(q) for q in roadmap.q_rad]
        row_of_code: dict[int, int] = {}
        for r, st in enumerate(rows):
            if st is not None:
                row_of_code.setdefault(int(fine.node_code(st)), r)
        hit = (rows, row_of_code)
        _LATTICE[roadmap] = hit
    return hit


_ALPHA: weakref.WeakKeyDictionary[Roadmap, tuple[float, FloatArray]] = (
    weakref.WeakKeyDictionary())


def _roadmap_bounds(roadmap: Roadmap) -> tuple[float, FloatArray]:
    """(:func:`_roadmap_alpha`, :func:`_max_steps_per_hop`) of a roadmap, computed once."""
    hit = _ALPHA.get(roadmap)
    if hit is None:
        hit = (_roadmap_alpha(roadmap), _max_steps_per_hop(roadmap))
        _ALPHA[roadmap] = hit
    return hit


def _roadmap_alpha(roadmap: Roadmap) -> float:
    """min over the roadmap's edges of duration / max_j(|Δq_j| / vmax_j) (<= 1)."""
    if roadmap.n_edges == 0:
        return 1.0
    span = np.abs(model.wrap_angle(roadmap.q_rad[roadmap.dst] - roadmap.q_rad[roadmap.src]))
    bound = (span / model.MAX_SPEED).max(axis=1)
    pos = bound > 1e-12
    if not pos.any():
        return 1.0
    return float(min(1.0, np.min(np.asarray(roadmap.duration)[pos] / bound[pos])))


def _max_steps_per_hop(roadmap: Roadmap) -> FloatArray:
    """Largest change of each joint (in fine steps) of one edge, shape (6,)."""
    out = np.ones(6)
    if roadmap.n_edges:
        span = np.abs(model.wrap_angle(roadmap.q_rad[roadmap.dst] - roadmap.q_rad[roadmap.src]))
        out = np.maximum(out, span.max(axis=0) / fine.STEP)
    return out


def _evaluate(ctx: _Ctx, steps_of: dict[int, IntArray],
              batch: list[tuple[float, int, float, int, int, int, int, bool]]
              ) -> list[tuple[bool, int]]:
    """(free, cloud size) of each unevaluated fine move of ``batch``; unknown clouds are
    computed in one kernel call."""
    starts = np.array([steps_of[e[4]] for e in batch], dtype=np.int64)
    incs = fine.FINE_MOVES[[e[5] for e in batch]]
    keys, turns = fine.fine_keys(starts, incs)
    codes = fine.pack_keys(keys).tolist()
    found: dict[int, FineCloud] = {}
    missing: list[int] = []
    for c in codes:
        if c in found or c in missing:
            continue
        hit = ctx.clouds.get(c)
        if hit is None:
            missing.append(c)
        else:
            found[c] = hit
            ctx.reused += 1
    if missing:
        for c, cl in zip(missing, ctx.clouds.compute(missing), strict=True):
            found[c] = cl
        ctx.computed += len(missing)
    out = []
    for c, u in zip(codes, turns.tolist(), strict=True):
        cl = found[c]
        ctx.checked += 1
        free = not cl.self_collides and not ctx.occ.hits(cl.boxes, u)
        out.append((free, len(cl.boxes)))
    return out


def _finish(ctx: _Ctx, closed: dict[int, tuple[int, int, int, float]], s_code: int,
            q0: FloatArray, steps_of: dict[int, IntArray], expanded: int,
            t0: float) -> FallbackResult:
    rm = ctx.roadmap
    chain: list[tuple[int, int, int]] = []  # (code, kind, index) from the goal back
    code = ctx.goal_code
    total = closed[code][3]
    while code != s_code:
        parent, kind, index, _ = closed[code]
        chain.append((code, kind, index))
        code = parent
    chain.reverse()
    q = [np.asarray(q0, dtype=np.float64)]
    rows = [ctx.row_of_code.get(s_code, -1)]
    clouds: list[IntArray] = []
    durations: list[float] = []
    stored: list[bool] = []
    prev = s_code
    for code, kind, index in chain:
        if kind == _ROADMAP:
            dq = model.wrap_angle(rm.q_rad[rm.dst[index]] - rm.q_rad[rm.src[index]])
            clouds.append(rm.grid.boxes_from_words(rm.words[index]))
            durations.append(float(rm.duration[index]))
            stored.append(True)
        else:
            dq = fine.rad_from_steps(fine.FINE_MOVES[kind])
            keys, turns = fine.fine_keys(steps_of[prev][None], fine.FINE_MOVES[kind][None])
            key = int(fine.pack_keys(keys)[0])
            cl = ctx.clouds.get(key)
            if cl is None:  # evicted from a small cache since it was evaluated
                cl = ctx.clouds.compute([key])[0]
            clouds.append(rotate_boxes(cl.boxes, int(turns[0])))
            durations.append(float(ctx.durations[kind]))
            stored.append(False)
        q.append(q[-1] + dq)
        rows.append(ctx.row_of_code.get(code, -1))
        prev = code
    q_path = np.array(q)
    verified = verify_sweep(q_path, rm.connection, ctx.occ_words, rm, ctx.clouds.cloud_settings)
    if not verified:
        raise AssertionError("fallback invariant broken: the path found fails its whole-path "
                             "sweep against the occupancy")
    return FallbackResult(PathStatus.FOUND, FALLBACK_RESOLUTION, q_path,
                          np.array(rows, dtype=np.int64), tuple(clouds),
                          np.array(durations), np.array(stored, dtype=bool), float(total),
                          ctx.weight == 1.0, expanded, ctx.computed, ctx.reused, ctx.checked,
                          time.perf_counter() - t0, True)


def warm_up(roadmap: Roadmap, clouds: FineClouds) -> None:
    """One tiny search (one expansion, no occupancy) so that a server's first query does not
    pay the compiled search's load and the per-roadmap tables."""
    if roadmap.n_milestones < 2 or clouds.connection is not roadmap.connection:
        return
    occ = np.zeros(roadmap.grid.n_words, dtype=np.uint64)
    lattice_rows, _ = _lattice_of(roadmap)
    rows = [r for r, st in enumerate(lattice_rows) if st is not None][:2]
    if len(rows) == 2:
        fallback_search(roadmap, Row(rows[0]), Row(rows[1]), occ, clouds, "time",
                        FallbackSettings(budget_s=10.0, max_expansions=1))


def verify_sweep(q_path: npt.ArrayLike, connection: Connection | str,
                 occupancy_words: npt.ArrayLike, roadmap: Roadmap,
                 cloud_settings: CloudSettings = DEFAULT_CLOUD) -> bool:
    """The whole-path sweep: every leg of ``q_path`` (K + 1, 6) rad computed again by the
    kernel (one batched call, no cache), and none may self-collide or meet the occupancy (W,)
    over ``roadmap.grid``."""
    q = np.asarray(q_path, dtype=np.float64).reshape(-1, 6)
    if len(q) < 2:
        return True
    occ = check_occupancy(roadmap, occupancy_words)
    legs = compute_clouds(q[:-1], q[1:], connection, cloud_settings)
    occupied = {tuple(b) for b in roadmap.grid.boxes_from_words(occ).tolist()}
    for c in legs:
        if c.self_collision is not None:
            return False
        if any(tuple(b) in occupied for b in np.asarray(c.boxes).tolist()):
            return False
    return True


__all__ = [
    "DEFAULT_FALLBACK",
    "FALLBACK_RESOLUTION",
    "INDEXED_WEIGHT",
    "LAZY_WEIGHT",
    "ROADMAP_NAME",
    "FallbackResult",
    "FallbackSettings",
    "FineCloud",
    "FineClouds",
    "fallback_search",
    "verify_sweep",
    "warm_up",
]
