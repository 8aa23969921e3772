"""The report's cloud optimisers (chapter 4): smaller clouds through intermediate positions.

A move from ``q_initial`` to ``q_final`` may pass through ``n_inter`` intermediate joint
vectors; its cloud is the union of the clouds of its legs. Three searches:

- :func:`brute_force` (4.1): every intermediate position with joint angles on the grid
  ``k·2π/n_angle`` (the last servo fixed, see below), ``n_angle**5`` of them, all
  ``n_pos**n_inter`` paths; either the cloud of every path (the smallest wins) or, with the
  EETL pre-filter (3.5), the EETL of every path and the cloud of the shortest only.
- :func:`incremental` (4.2): coordinate descent from the U shape: one joint of one
  intermediate at a time takes the best of ``value + k·delta``, ``k = -n_angle..n_angle``;
  ``delta`` starts at ``π/n_angle`` and is halved after each sweep over all joints.
- :func:`alternative` (4.4): among the brute-force candidates, the one farthest from the
  best by cloud distance (4.4.1) or, with EETL, by trajectory distance (4.4.2).

Conventions (where the report is vague): each leg turns every joint by the difference
wrapped to (-π, π] (the planner's convention, ROOMBOTS_MODEL.md "Motion"), so the
metamodule ends in a position equivalent to ``q_final``; the geometry is 2π-periodic in
every joint, so a leg's cloud depends only on its start (mod 2π) and its turn, which is
what the leg cache keys on. The last servo of every intermediate position stays at its
final value (it turns during the first leg). The clouds come from a batched cloud
function with the signature of :func:`roombots.clouds.api.compute_clouds` (the product by
default, or a baseline of :mod:`roombots.clouds.baselines`).
"""

from __future__ import annotations

import enum
import itertools
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from roombots.clouds.algebra import cloud_distances, size, union_all
from roombots.clouds.api import DEFAULT_CLOUD, Cloud, CloudSettings, compute_clouds
from roombots.clouds.eetl import eetl, trajectory_distance, trajectory_list
from roombots.model.constants import Connection, FloatArray, IntArray, wrap_angle
from roombots.model.grid import U64, Grid
from roombots.model.kinematics import as_joint_batch
from roombots.model.shapes import shape_table

CloudFunction = Callable[[FloatArray, FloatArray, Connection], list[Cloud]]
"""Batched clouds of moves (N, 6) -> (N, 6), like ``compute_clouds``."""

SEARCH_GRID = Grid.centred((8, 8, 8))
"""Bitset grid of the searches (wider than any cloud: the metamodule reaches < 4.2 boxes)."""


def product_clouds(settings: CloudSettings = DEFAULT_CLOUD) -> CloudFunction:
    """The product's :func:`~roombots.clouds.api.compute_clouds` as a cloud function."""

    def fn(a: FloatArray, b: FloatArray, conn: Connection) -> list[Cloud]:
        return compute_clouds(a, b, conn, settings)

    return fn


class LegCache:
    """Clouds (as bitsets over :data:`SEARCH_GRID`) and EETLs of legs, computed in batches
    and cached; share one between searches of the same connection and cloud function."""

    def __init__(
        self,
        connection: Connection | str,
        cloud_fn: CloudFunction | None = None,
        grid: Grid = SEARCH_GRID,
    ) -> None:
        self.connection = Connection.parse(connection)
        self.cloud_fn = cloud_fn or product_clouds()
        self.grid = grid
        self._words: dict[bytes, U64] = {}
        self._eetl: dict[bytes, float] = {}
        self.clouds_computed = 0
        self.eetls_computed = 0
        self.cloud_s = 0.0
        self.eetl_s = 0.0

    @staticmethod
    def normalise(q_from: FloatArray, q_to: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Start (mod 2π) and wrapped turn of legs (N, 6) -> (N, 6), (N, 6)."""
        return wrap_angle(q_from), wrap_angle(q_to - q_from)

    @staticmethod
    def _keys(start: FloatArray, turn: FloatArray) -> list[bytes]:
        both = np.round(np.concatenate([start, turn], axis=1), 9) + 0.0
        return [row.tobytes() for row in both]

    def words(self, q_from: npt.ArrayLike, q_to: npt.ArrayLike) -> U64:
        """Bitsets (N, W) of the legs from ``q_from`` to ``q_to`` (N, 6) (wrapped turns)."""
        a, b = as_joint_batch(q_from, "q_from"), as_joint_batch(q_to, "q_to")
        start, turn = self.normalise(a, b)
        keys = self._keys(start, turn)
        todo = [i for i, k in enumerate(keys) if k not in self._words]
        if todo:
            # de-duplicate within the batch
            first: dict[bytes, int] = {}
            for i in todo:
                first.setdefault(keys[i], i)
            idx = np.array(list(first.values()))
            t0 = time.perf_counter()
            clouds = self.cloud_fn(start[idx], start[idx] + turn[idx], self.connection)
            self.cloud_s += time.perf_counter() - t0
            self.clouds_computed += len(idx)
            for i, c in zip(idx, clouds, strict=True):
                self._words[keys[i]] = c.words(self.grid)
        return np.stack([self._words[k] for k in keys]) if keys else np.zeros(
            (0, self.grid.n_words), np.uint64)

    def eetl(self, q_from: npt.ArrayLike, q_to: npt.ArrayLike) -> FloatArray:
        """EETL (m) of the legs (N, 6) -> (N, 6) (wrapped turns), shape (N,)."""
        a, b = as_joint_batch(q_from, "q_from"), as_joint_batch(q_to, "q_to")
        start, turn = self.normalise(a, b)
        keys = self._keys(start, turn)
        todo = [i for i, k in enumerate(keys) if k not in self._eetl]
        if todo:
            idx = np.array(todo)
            t0 = time.perf_counter()
            lengths = eetl(start[idx], start[idx] + turn[idx], self.connection)
            self.eetl_s += time.perf_counter() - t0
            self.eetls_computed += len(idx)
            for i, v in zip(idx, lengths, strict=True):
                self._eetl[keys[i]] = float(v)
        return np.array([self._eetl[k] for k in keys])


def unwrapped_path(waypoints: npt.ArrayLike) -> FloatArray:
    """Joint vectors (K, 6) actually reached when each leg turns by the wrapped difference."""
    w = as_joint_batch(waypoints, "waypoints")
    out = w.copy()
    for i in range(1, len(w)):
        out[i] = out[i - 1] + wrap_angle(w[i] - out[i - 1])
    return out


class SearchStatus(enum.StrEnum):
    """Outcome of a search."""

    IMPROVED = "improved"
    """A path through intermediate positions has a smaller cloud than the direct move."""
    DIRECT_BEST = "direct_best"
    """The direct move's cloud is no larger than the one found (the path found is still
    returned, so that the methods can be compared as in the report)."""


@dataclass(frozen=True)
class SearchResult:
    """Outcome of one optimisation.

    Attributes:
        status: whether a candidate beat the direct move.
        path: joint vectors (K, 6) (rad) from initial to final, as reached (unwrapped).
        size: number of boxes of the path's cloud.
        direct_size: number of boxes of the direct move's cloud.
        words: the cloud as a bitset over :data:`SEARCH_GRID`, shape (W,).
        eetl_m: EETL of the path (m).
        paths_evaluated: candidate paths whose cloud (or EETL) was compared.
        clouds_computed: leg clouds computed (not found in the cache).
        eetls_computed: leg EETLs computed.
        elapsed_s: wall time (s).
    """

    status: SearchStatus
    path: FloatArray
    size: int
    direct_size: int
    words: U64
    eetl_m: float
    paths_evaluated: int
    clouds_computed: int
    eetls_computed: int
    elapsed_s: float

    def boxes(self, grid: Grid = SEARCH_GRID) -> IntArray:
        """Boxes (M, 3) of the path's cloud."""
        return grid.boxes_from_words(self.words)


@dataclass(frozen=True)
class BruteForceSettings:
    """Brute force of report 4.1 (defaults: table 2, column B)."""

    n_inter: int = 1
    n_angle: int = 4
    use_eetl: bool = True
    """Pre-filter by EETL: compute the cloud of the shortest path only."""
    keep_candidates: bool = False
    """Keep every candidate's cloud (no EETL) for :func:`alternative`."""

    def __post_init__(self) -> None:
        if self.n_inter not in (1, 2):
            raise ValueError(f"n_inter: expected 1 or 2, got {self.n_inter}")
        if not 2 <= self.n_angle <= 12:
            raise ValueError(f"n_angle: expected 2..12, got {self.n_angle}")


@dataclass(frozen=True)
class IncrementalSettings:
    """Incremental method of report 4.2 (defaults: table 4, column C)."""

    n_inter: int = 1
    n_angle: int = 8
    max_iteration: int = 50
    n_servo: int = 5
    """Joints optimised per intermediate (5: the last servo stays at its final value)."""
    start: str = "U"
    """Initial intermediate positions: ``"U"`` (the report's choice) or ``"midpoint"``."""

    def __post_init__(self) -> None:
        if self.n_inter < 1:
            raise ValueError(f"n_inter: expected >= 1, got {self.n_inter}")
        if not 1 <= self.n_angle <= 16:
            raise ValueError(f"n_angle: expected 1..16, got {self.n_angle}")
        if self.n_servo not in (5, 6):
            raise ValueError(f"n_servo: expected 5 or 6, got {self.n_servo}")
        if self.start not in ("U", "midpoint"):
            raise ValueError(f"start: expected 'U' or 'midpoint', got {self.start!r}")
        if self.max_iteration < 1:
            raise ValueError(f"max_iteration: expected >= 1, got {self.max_iteration}")


@dataclass(frozen=True)
class BruteForceCandidates:
    """All candidates of a brute force without EETL (for :func:`alternative`)."""

    inter: FloatArray
    """Intermediate positions of each candidate, shape (C, n_inter, 6)."""
    words: U64
    """Clouds, shape (C, W)."""
    best: int


def grid_positions(n_angle: int, last: float) -> FloatArray:
    """Intermediate positions on the angle grid, last servo at ``last``, (n_angle**5, 6)."""
    steps = np.arange(n_angle) * (2.0 * math.pi / n_angle)
    grid = np.array(list(itertools.product(steps, repeat=5)))
    return np.concatenate([grid, np.full((len(grid), 1), last)], axis=1)


def _check_ends(q_initial: npt.ArrayLike, q_final: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
    a = np.asarray(q_initial, dtype=np.float64)
    b = np.asarray(q_final, dtype=np.float64)
    if a.shape != (6,) or b.shape != (6,):
        raise ValueError(f"q_initial, q_final: expected shape (6,), got {a.shape}, {b.shape}")
    return a, b


def _path_cost(cache: LegCache, waypoints: FloatArray) -> tuple[U64, int]:
    """Cloud bitset (W,) and size of a path through waypoints (K, 6)."""
    w = union_all(cache.words(waypoints[:-1], waypoints[1:]))
    return w, int(size(w))


def _result(cache: LegCache, waypoints: FloatArray, direct: tuple[U64, int],
            evaluated: int, counts: tuple[int, int], t0: float) -> SearchResult:
    words, n = _path_cost(cache, waypoints)
    status = SearchStatus.IMPROVED if n < direct[1] else SearchStatus.DIRECT_BEST
    path = unwrapped_path(waypoints)
    leg_eetl = float(cache.eetl(waypoints[:-1], waypoints[1:]).sum())
    return SearchResult(
        status=status, path=path, size=n, direct_size=direct[1], words=words,
        eetl_m=leg_eetl, paths_evaluated=evaluated,
        clouds_computed=cache.clouds_computed - counts[0],
        eetls_computed=cache.eetls_computed - counts[1],
        elapsed_s=time.perf_counter() - t0,
    )


def direct(q_initial: npt.ArrayLike, q_final: npt.ArrayLike, cache: LegCache) -> SearchResult:
    """The direct move (no intermediate position), as a search result."""
    t0 = time.perf_counter()
    a, b = _check_ends(q_initial, q_final)
    counts = (cache.clouds_computed, cache.eetls_computed)
    wp = np.stack([a, b])
    d = _path_cost(cache, wp)
    return _result(cache, wp, d, 1, counts, t0)


def brute_force(
    q_initial: npt.ArrayLike,
    q_final: npt.ArrayLike,
    cache: LegCache,
    settings: BruteForceSettings = BruteForceSettings(),
) -> tuple[SearchResult, BruteForceCandidates | None]:
    """Best path through ``n_inter`` grid positions (report 4.1).

    Returns the result and, without EETL and with ``keep_candidates``, every candidate.
    """
    t0 = time.perf_counter()
    a, b = _check_ends(q_initial, q_final)
    counts = (cache.clouds_computed, cache.eetls_computed)
    d = _path_cost(cache, np.stack([a, b]))
    pos = grid_positions(settings.n_angle, float(b[5]))
    k = len(pos)
    n_init = np.repeat(a[None], k, axis=0)
    n_fin = np.repeat(b[None], k, axis=0)
    candidates: BruteForceCandidates | None = None
    if settings.n_inter == 1:
        if settings.use_eetl:
            cost = cache.eetl(n_init, pos) + cache.eetl(pos, n_fin)
            best = int(np.argmin(cost))
        else:
            words = cache.words(n_init, pos) | cache.words(pos, n_fin)
            sizes = size(words)
            best = int(np.argmin(sizes))
            if settings.keep_candidates:
                candidates = BruteForceCandidates(pos[:, None, :], words, best)
        wp = np.stack([a, pos[best], b])
        evaluated = k
    else:
        ia = np.repeat(np.arange(k), k)
        ib = np.tile(np.arange(k), k)
        if settings.use_eetl:
            cost = (cache.eetl(n_init, pos)[ia] + cache.eetl(pos[ia], pos[ib])
                    + cache.eetl(pos, n_fin)[ib])
            best = int(np.argmin(cost))
        else:
            first = cache.words(n_init, pos)
            last = cache.words(pos, n_fin)
            words = first[ia] | cache.words(pos[ia], pos[ib]) | last[ib]
            best = int(np.argmin(size(words)))
            if settings.keep_candidates:
                candidates = BruteForceCandidates(
                    np.stack([pos[ia], pos[ib]], axis=1), words, best)
        wp = np.stack([a, pos[ia[best]], pos[ib[best]], b])
        evaluated = k * k
    return _result(cache, wp, d, evaluated, counts, t0), candidates


def u_shape(connection: Connection | str, q_initial: FloatArray, q_final: FloatArray) -> FloatArray:
    """The U shape position (6,) (rad) nearest to both ends (wrapped joint distance)."""
    t = shape_table(connection)
    u = np.array([k == "U" for k in t.kinds])
    if not u.any():
        # PAR has no U: fall back on the most compact shape (smallest end distance to root)
        u = np.linalg.norm(t.end_position, axis=1) == np.linalg.norm(t.end_position, axis=1).min()
    q = t.q_rad[u]
    cost = np.abs(wrap_angle(q - q_initial)).sum(axis=1) + np.abs(wrap_angle(q - q_final)).sum(
        axis=1)
    return q[int(np.argmin(cost))]


def incremental(
    q_initial: npt.ArrayLike,
    q_final: npt.ArrayLike,
    cache: LegCache,
    settings: IncrementalSettings = IncrementalSettings(),
) -> SearchResult:
    """Coordinate descent over the intermediate positions (report 4.2)."""
    t0 = time.perf_counter()
    a, b = _check_ends(q_initial, q_final)
    counts = (cache.clouds_computed, cache.eetls_computed)
    d = _path_cost(cache, np.stack([a, b]))
    if settings.start == "U":
        start = u_shape(cache.connection, a, b)
    else:
        start = a + wrap_angle(b - a) / 2
    inter = np.repeat(start[None], settings.n_inter, axis=0)
    if settings.n_servo == 5:
        inter[:, 5] = b[5]
    coords = [(i, j) for i in range(settings.n_inter) for j in range(settings.n_servo)]
    delta = math.pi / settings.n_angle
    steps = np.arange(-settings.n_angle, settings.n_angle + 1)
    evaluated = 0
    for it in range(settings.max_iteration):
        if it and it % len(coords) == 0:
            delta /= 2
        i, j = coords[it % len(coords)]
        values = inter[i, j] + steps * delta
        cand = np.repeat(np.concatenate([a[None], inter, b[None]])[None], len(values), axis=0)
        cand[:, i + 1, j] = values
        k = len(cand)
        n_legs = cand.shape[1] - 1
        words = cache.words(cand[:, :-1].reshape(-1, 6), cand[:, 1:].reshape(-1, 6))
        words = np.bitwise_or.reduce(words.reshape(k, n_legs, -1), axis=1)
        sizes = size(words)
        evaluated += k - 1
        best = int(np.argmin(np.where(steps == 0, sizes - 0.5, sizes)))  # keep on ties
        inter[i, j] = values[best]
    wp = np.concatenate([a[None], inter, b[None]])
    return _result(cache, wp, d, evaluated, counts, t0)


@dataclass(frozen=True)
class AlternativeSettings:
    """Alternative cloud of report 4.4."""

    by: str = "cloud"
    """``"cloud"``: farthest by cloud distance among all candidate clouds (brute force
    without EETL); ``"trajectory"``: farthest by trajectory distance among the ``pool``
    shortest-EETL candidates (n_inter = 1)."""
    pool: int = 50

    def __post_init__(self) -> None:
        if self.by not in ("cloud", "trajectory"):
            raise ValueError(f"by: expected 'cloud' or 'trajectory', got {self.by!r}")


@dataclass(frozen=True)
class AlternativeResult:
    """The alternative path, its cloud and its distance from the best."""

    path: FloatArray
    size: int
    words: U64
    distance: float
    """Cloud distance (boxes) or trajectory distance (m) from the best."""
    shared_boxes: int
    """Boxes in common with the best cloud."""
    elapsed_s: float


def alternative(
    q_initial: npt.ArrayLike,
    q_final: npt.ArrayLike,
    cache: LegCache,
    n_angle: int = 4,
    settings: AlternativeSettings = AlternativeSettings(),
) -> tuple[SearchResult, AlternativeResult]:
    """Best path (brute force, n_inter = 1) and the alternative farthest from it."""
    t0 = time.perf_counter()
    a, b = _check_ends(q_initial, q_final)
    if settings.by == "cloud":
        best, cands = brute_force(a, b, cache, BruteForceSettings(
            n_inter=1, n_angle=n_angle, use_eetl=False, keep_candidates=True))
        assert cands is not None
        dist = cloud_distances(cands.words, best.words, cache.grid)
        far = int(np.argmax(dist))
        wp = np.stack([a, cands.inter[far, 0], b])
        value = float(dist[far])
        words = cands.words[far]
    else:
        best, _ = brute_force(a, b, cache, BruteForceSettings(n_inter=1, n_angle=n_angle))
        pos = grid_positions(n_angle, float(b[5]))
        k = len(pos)
        cost = cache.eetl(np.repeat(a[None], k, 0), pos) + cache.eetl(pos, np.repeat(b[None], k, 0))
        pool = np.argsort(cost)[: settings.pool]
        ref = trajectory_list(unwrapped_path(best.path), cache.connection)
        dists = [trajectory_distance(ref, trajectory_list(
            unwrapped_path(np.stack([a, pos[p], b])), cache.connection)) for p in pool]
        far = int(pool[int(np.argmax(dists))])
        wp = np.stack([a, pos[far], b])
        value = float(max(dists))
        words = union_all(cache.words(wp[:-1], wp[1:]))
    alt = AlternativeResult(
        path=unwrapped_path(wp), size=int(size(words)), words=words, distance=value,
        shared_boxes=int(size(words & best.words)), elapsed_s=time.perf_counter() - t0)
    return best, alt


@dataclass(frozen=True)
class ExperimentPair:
    """One (initial, final) pair of the report's experiment."""

    initial: int
    final: int
    """Indices into the shape table."""


@dataclass
class MethodTally:
    """Sizes and times of one method over the experiment's pairs."""

    name: str
    sizes: list[int] = field(default_factory=list)
    seconds: list[float] = field(default_factory=list)
    clouds_computed: int = 0

    @property
    def mean(self) -> float:
        return float(np.mean(self.sizes)) if self.sizes else float("nan")

    @property
    def std(self) -> float:
        return float(np.std(self.sizes)) if self.sizes else float("nan")

    def add(self, r: SearchResult) -> None:
        self.sizes.append(r.size)
        self.seconds.append(r.elapsed_s)
        self.clouds_computed += r.clouds_computed


def experiment_pairs(indices: Sequence[int]) -> list[ExperimentPair]:
    """All (initial, final) pairs of the given shape positions, including i == j."""
    return [ExperimentPair(i, j) for i in indices for j in indices]


__all__ = [
    "SEARCH_GRID",
    "AlternativeResult",
    "AlternativeSettings",
    "BruteForceCandidates",
    "BruteForceSettings",
    "CloudFunction",
    "ExperimentPair",
    "IncrementalSettings",
    "LegCache",
    "MethodTally",
    "SearchResult",
    "SearchStatus",
    "alternative",
    "brute_force",
    "direct",
    "experiment_pairs",
    "grid_positions",
    "incremental",
    "product_clouds",
    "u_shape",
    "unwrapped_path",
]
