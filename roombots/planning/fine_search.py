"""The indexed search of the stored fine level: the whole occupancy decided at once, then a
compiled best-first search over the 82,944-node lattice plus the roadmap's edges.

When a database's fine level is loaded (:meth:`roombots.planning.fallback.FineClouds.load`),
a :class:`FineIndex` is built once per connection type:

- **a bitset of fine keys per canonical box**: ``box_bits[b]`` (one bit per stored key,
  shape (C³, ⌈K/64⌉) uint64 over the cube of boxes the canonical clouds reach) says which
  stored clouds contain box ``b``. The clouds of a query's occupancy (10..60 boxes) are the
  OR of the rows of its occupied boxes, once per turn of joint 0 (a key's cloud turned ``u``
  times meets box ``o`` when the canonical cloud holds ``rotate_boxes(o, -u)``), plus the
  self-colliding keys: (3, ⌈K/64⌉) uint64 per query, about a millisecond;
- the **key of every move** (``keypos``, shape (9216 · 72,) int32: the row of the stored key
  of start class × move, -1 when the level lacks it);
- the **element boxes of every node** (shape (82,944, 4, 3) int8, root frame): a node with
  an element centre in an occupied box is never entered (as in the lazy search).

The search (:func:`indexed_search`), compiled with numba, decides every edge by one bit test
and runs in two steps: a depth-first flood fill from the start over the free edges (no heap,
no costs: 2-3 times cheaper per node than A*), whose exhausting the start's component without
reaching the goal is the ``no_path`` proof over the lattice (unless the level lacks a key
that the component needs: ``unknown`` says so and the caller goes on with the lazy search,
which computes the missing clouds); then, the goal being reachable, A* from the start (an
indexed heap; f = g + weight · h with the heuristic of :mod:`roombots.planning.fallback`:
weight 1 is A* with a consistent heuristic, optimal). (A first chunk of A* before the flood
fill, for goals close by, was measured: no gain.) Each step runs in chunks of
``chunk`` expansions so that the caller checks its time budget between them.
"""

from __future__ import annotations

import math
import time
import weakref
from dataclasses import dataclass

import numba
import numpy as np
import numpy.typing as npt

from roombots import model
from roombots._jit import NO_NRT
from roombots.model.constants import Connection, FloatArray, IntArray
from roombots.model.kinematics import forward_kinematics
from roombots.planning import fine
from roombots.planning.milestones import rotate_boxes
from roombots.planning.roadmap import Roadmap

N_CLASSES = 9216
"""Start classes of the fine keys: (s0 mod 2, s1, s2, s3, s4, s5 mod 2)."""
_CLASS_RADIX = np.array([2, fine.PERIOD[1], fine.PERIOD[2], fine.PERIOD[3], fine.PERIOD[4], 2],
                        dtype=np.int64)
assert int(np.prod(_CLASS_RADIX)) == N_CLASSES

_RUNNING, _FOUND, _EXHAUSTED = 0, 1, 2


def _class_starts() -> IntArray:
    """The start (steps, turn 0) of each class in class order, shape (9216, 6)."""
    idx = np.indices(tuple(int(v) for v in _CLASS_RADIX)).reshape(6, -1).T
    return np.ascontiguousarray(idx, dtype=np.int64)


@numba.njit(cache=True, nogil=True, **NO_NRT)
def _fill_bits(offsets: np.ndarray, boxes: np.ndarray, lo: int, side: int,
               bitpos: np.ndarray, bits: np.ndarray) -> None:
    """bits[cube id of boxes[j], b >> 6] |= 1 << (b & 63) for every box j of stored key i
    with bit b = bitpos[i] (none when b < 0)."""
    for i in range(offsets.shape[0] - 1):
        b = bitpos[i]
        if b < 0:
            continue
        w = b >> 6
        m = np.uint64(1) << np.uint64(b & 63)
        for j in range(offsets[i], offsets[i + 1]):
            c = ((int(boxes[j, 0]) - lo) * side + (int(boxes[j, 1]) - lo)) * side + (
                int(boxes[j, 2]) - lo)
            bits[c, w] |= m


@numba.njit(cache=True, nogil=True, **NO_NRT)
def _or_rows(bits: np.ndarray, ids: np.ndarray, out: np.ndarray) -> None:
    """out |= bits[i] for every i of ids (no temporary)."""
    for i in ids:
        for w in range(out.shape[0]):
            out[w] |= bits[i, w]


@dataclass(frozen=True, eq=False)
class FineIndex:
    """The inverted index of a stored fine level (see the module docstring).

    Attributes:
        connection: the connection type.
        n_keys: stored keys K.
        complete: the level holds every one of the 663,552 fine keys.
        keypos: the bit of each (class, move), shape (9216 · 72,) int32: its rank among the
            stored keys that do not self-collide; -2 for a self-colliding move (never free),
            -1 for a key the level lacks.
        rows: the stored row (in the level's sorted keys) of each bit, shape (B,) int32.
        box_lo: lowest box coordinate of the cube the canonical clouds reach.
        side: side of that cube (boxes).
        box_bits: the bits whose canonical cloud holds each cube box, shape (side³, W)
            uint64, W = ⌈B/64⌉ (self-colliding keys have no bit: 40 % of SRS's level).
        sizes: cloud size of each bit's key, shape (B,) int32.
        node_boxes: element box of each element of each lattice node (root frame), shape
            (82,944, 4, 3) int8.
        node_lo, node_side: the cube of boxes that ``node_boxes`` reach.
    """

    connection: Connection
    n_keys: int
    complete: bool
    keypos: npt.NDArray[np.int32]
    rows: npt.NDArray[np.int32]
    box_lo: int
    side: int
    box_bits: npt.NDArray[np.uint64]
    sizes: npt.NDArray[np.int32]
    node_boxes: npt.NDArray[np.int8]
    node_lo: int = 0
    node_side: int = 1

    @classmethod
    def build(cls, connection: Connection | str, codes: IntArray, offsets: IntArray,
              boxes: npt.NDArray[np.integer], self_collides: npt.NDArray[np.bool_]) -> FineIndex:
        """The index of a stored level: sorted packed keys (K,), CSR offsets (K + 1,), the
        canonical boxes (N, 3) and the self-collision flags (K,) (as
        :meth:`FineClouds.load` takes them)."""
        conn = Connection.parse(connection)
        k = len(codes)
        starts = _class_starts()
        n_moves = len(fine.FINE_MOVES)
        want = np.empty(N_CLASSES * n_moves, dtype=np.int64)
        for i in range(0, N_CLASSES, 1024):  # in blocks: bounded temporaries
            block = starts[i:i + 1024]
            keys = np.empty((len(block) * n_moves, 12), dtype=np.int64)
            keys[:, :6] = np.repeat(block, n_moves, axis=0)
            keys[:, 6:] = np.tile(fine.FINE_MOVES, (len(block), 1))
            want[i * n_moves:(i + len(block)) * n_moves] = fine.pack_keys(keys)
        pos = np.searchsorted(codes, want)
        pos_c = np.minimum(pos, max(k - 1, 0))
        hit = (pos < k) & (codes[pos_c] == want) if k else np.zeros(len(want), dtype=bool)
        free = ~np.asarray(self_collides, dtype=bool)
        rows = np.flatnonzero(free).astype(np.int32)
        bitpos = np.full(k, -2, dtype=np.int64)
        bitpos[rows] = np.arange(len(rows))
        keypos = np.where(hit, bitpos[pos_c] if k else -1, -1).astype(np.int32)
        b = np.asarray(boxes).reshape(-1, 3)
        lo = int(b.min()) if len(b) else 0
        hi = int(b.max()) if len(b) else 0
        side = hi - lo + 1
        n_words = max(1, (len(rows) + 63) // 64)
        bits = np.zeros((side ** 3, n_words), dtype=np.uint64)
        if len(b):
            _fill_bits(np.asarray(offsets, dtype=np.int64), np.ascontiguousarray(b), lo, side,
                       bitpos, bits)
        sizes = np.diff(np.asarray(offsets, dtype=np.int64))[rows].astype(np.int32)
        nodes = np.indices(tuple(int(p) for p in fine.PERIOD)).reshape(6, -1).T
        assert np.array_equal(fine.node_code(nodes), np.arange(fine.N_NODES))
        node_boxes = np.empty((len(nodes), 4, 3), dtype=np.int8)
        for i in range(0, len(nodes), 8192):  # in blocks: bounded temporaries
            centres = forward_kinematics(fine.rad_from_steps(nodes[i:i + 8192]),
                                         conn).element_centres_root
            node_boxes[i:i + 8192] = np.rint(centres / model.BOX).astype(np.int8)
        n_lo, n_hi = int(node_boxes.min()), int(node_boxes.max())
        return cls(conn, k, bool(hit.all()), keypos, rows, lo, side, bits, sizes, node_boxes,
                   n_lo, n_hi - n_lo + 1)

    @property
    def nbytes(self) -> int:
        """Bytes of the index's arrays."""
        return int(self.keypos.nbytes + self.rows.nbytes + self.box_bits.nbytes
                   + self.sizes.nbytes + self.node_boxes.nbytes)

    def blocked_bits(self, occupied: IntArray) -> npt.NDArray[np.uint64]:
        """The bits (stored keys that do not self-collide) whose move is not free in the
        occupancy of boxes ``occupied`` (K, 3) root frame, per turn of joint 0: shape (3, W)
        uint64 (bit i of row u: bit i's cloud turned u times meets the occupancy)."""
        occ = np.asarray(occupied, dtype=np.int64).reshape(-1, 3)
        out = np.empty((3, self.box_bits.shape[1]), dtype=np.uint64)
        for u in range(3):
            row = np.zeros(self.box_bits.shape[1], dtype=np.uint64)
            if len(occ):
                c = rotate_boxes(occ, (3 - u) % 3) - self.box_lo
                keep = ((c >= 0) & (c < self.side)).all(axis=1)
                c = c[keep]
                if len(c):
                    ids = np.unique((c[:, 0] * self.side + c[:, 1]) * self.side + c[:, 2])
                    _or_rows(self.box_bits, ids, row)
            out[u] = row
        return out


@dataclass(frozen=True, eq=False)
class _Adjacency:
    """The roadmap's edges between lattice nodes, in CSR order by source node code."""

    offsets: IntArray  # (N_NODES + 1,)
    edge: npt.NDArray[np.int32]  # roadmap edge id
    dst: npt.NDArray[np.int32]  # destination node code


_ADJ: weakref.WeakKeyDictionary[Roadmap, _Adjacency] = weakref.WeakKeyDictionary()


def roadmap_adjacency(roadmap: Roadmap) -> _Adjacency:
    """The roadmap's edges whose both ends are lattice nodes, by source node (cached per
    roadmap)."""
    hit = _ADJ.get(roadmap)
    if hit is not None:
        return hit
    code = np.full(roadmap.n_milestones, -1, dtype=np.int64)
    for r, q in enumerate(roadmap.q_rad):
        st = fine.steps_from_rad(q)
        if st is not None:
            code[r] = int(fine.node_code(st))
    src = code[np.asarray(roadmap.src, dtype=np.int64)]
    dst = code[np.asarray(roadmap.dst, dtype=np.int64)]
    ok = np.flatnonzero((src >= 0) & (dst >= 0))
    order = ok[np.argsort(src[ok], kind="stable")]
    counts = np.bincount(src[order], minlength=fine.N_NODES)
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    hit = _Adjacency(offsets, order.astype(np.int32), dst[order].astype(np.int32))
    _ADJ[roadmap] = hit
    return hit


@dataclass
class IndexedOutcome:
    """What :func:`indexed_search` ended with.

    Attributes:
        status: ``"found"``, ``"exhausted"`` (every node reachable over decided edges was
            expanded) or ``"limit"`` (budget or expansion cap).
        chain: the path from the start (excluded) to the goal: (node code, move index or -1
            for a roadmap edge, roadmap edge id or -1) per step (found only).
        cost: the goal's cost (found only, else ``inf``).
        expanded: nodes expanded.
        checked: edges decided (bit tests and roadmap edge ANDs).
        unknown: the search met a move whose key the level lacks into a node it did not
            expand (an exhausted search then proves nothing).
    """

    status: str
    chain: list[tuple[int, int, int]]
    cost: float
    expanded: int
    checked: int
    unknown: bool


@numba.njit(cache=True, nogil=True, **NO_NRT)
def _sift_up(hkey: np.ndarray, hnode: np.ndarray, hpos: np.ndarray, i: int) -> None:
    key = hkey[i]
    node = hnode[i]
    while i > 0:
        p = (i - 1) >> 1
        if hkey[p] <= key:
            break
        hkey[i] = hkey[p]
        hnode[i] = hnode[p]
        hpos[hnode[i]] = i
        i = p
    hkey[i] = key
    hnode[i] = node
    hpos[node] = i


@numba.njit(cache=True, nogil=True, **NO_NRT)
def _sift_down(hkey: np.ndarray, hnode: np.ndarray, hpos: np.ndarray, size: int,
               i: int) -> None:
    key = hkey[i]
    node = hnode[i]
    while True:
        c = 2 * i + 1
        if c >= size:
            break
        if c + 1 < size and hkey[c + 1] < hkey[c]:
            c += 1
        if hkey[c] >= key:
            break
        hkey[i] = hkey[c]
        hnode[i] = hnode[c]
        hpos[hnode[i]] = i
        i = c
    hkey[i] = key
    hnode[i] = node
    hpos[node] = i


@numba.njit(cache=True, nogil=True, inline="always", **NO_NRT)
def _decode_node(node: int, period: np.ndarray, class_radix: np.ndarray,
                 steps: np.ndarray) -> tuple[int, int]:
    """Write lattice node ``node``'s six joint steps into ``steps`` (shape (6,)) and return
    its start class (the key table's row) and the turn of joint 0 (0..2)."""
    c = node
    for j in range(5, -1, -1):
        steps[j] = c % period[j]
        c //= period[j]
    cls = 0
    for j in range(6):
        v = steps[j] % 2 if (j == 0 or j == 5) else steps[j]
        cls = cls * class_radix[j] + v
    return cls, (steps[0] // 2) % 3


@numba.njit(cache=True, nogil=True, inline="always", **NO_NRT)
def _successor(steps: np.ndarray, moves: np.ndarray, k: int, period: np.ndarray,
               succ: np.ndarray) -> int:
    """The node reached from ``steps`` by move ``k`` (joint steps wrapped by ``period``);
    its steps are written into ``succ`` (shape (6,))."""
    code = 0
    for j in range(6):
        s = steps[j] + moves[k, j]
        if s < 0:
            s += period[j]
        elif s >= period[j]:
            s -= period[j]
        succ[j] = s
        code = code * period[j] + s
    return code


@numba.njit(cache=True, nogil=True, inline="always", **NO_NRT)
def _node_blocked(code: int, node_state: np.ndarray, node_boxes: np.ndarray,
                  occ_cube: np.ndarray, cube_lo: int, cube_side: int) -> bool:
    """Whether lattice node ``code`` has an element centre in an occupied box, memoised in
    ``node_state`` (0 unknown, 1 free, 2 blocked); ``node_boxes`` shape (N, E, 3), the box
    of each of a node's E element centres; the occupancy a cube of side ``cube_side`` from
    ``cube_lo``, flattened x-major."""
    st = node_state[code]
    if st == 0:
        st = 1
        for e in range(node_boxes.shape[1]):
            x = node_boxes[code, e, 0] - cube_lo
            y = node_boxes[code, e, 1] - cube_lo
            z = node_boxes[code, e, 2] - cube_lo
            if (0 <= x < cube_side and 0 <= y < cube_side and 0 <= z < cube_side
                    and occ_cube[(x * cube_side + y) * cube_side + z]):
                st = 2
                break
        node_state[code] = st
    return st == 2


@numba.njit(cache=True, nogil=True, **NO_NRT)
def _search_chunk(
    period: np.ndarray, moves: np.ndarray, class_radix: np.ndarray, keypos: np.ndarray,
    blocked: np.ndarray, sizes: np.ndarray, node_boxes: np.ndarray, occ_cube: np.ndarray,
    cube_lo: int, cube_side: int, move_cost: np.ndarray, use_size: bool,
    rm_off: np.ndarray, rm_edge: np.ndarray, rm_dst: np.ndarray, rm_words: np.ndarray,
    rm_self: np.ndarray, rm_cost: np.ndarray, occ_idx: np.ndarray, occ_vals: np.ndarray,
    use_roadmap: bool, goal_steps: np.ndarray, h_scale: np.ndarray, weight: float,
    goal: int, g: np.ndarray, parent: np.ndarray, pkind: np.ndarray, pedge: np.ndarray,
    closed: np.ndarray, node_state: np.ndarray, unknown_to: np.ndarray, hkey: np.ndarray,
    hnode: np.ndarray, hpos: np.ndarray, counters: np.ndarray, steps: np.ndarray,
    succ: np.ndarray, chunk: int,
) -> int:
    """Up to ``chunk`` expansions of the best-first search; the state lives in the arrays
    (counters: heap size, expanded, checked). Returns 0 (go on), 1 (goal expanded) or 2
    (heap empty). ``steps`` and ``succ`` are work arrays (6,) int64."""
    n_moves = moves.shape[0]
    done = 0
    while done < chunk:
        size = counters[0]
        if size == 0:
            return 2
        node = hnode[0]
        size -= 1
        hpos[node] = -1
        if size > 0:
            hkey[0] = hkey[size]
            hnode[0] = hnode[size]
            hpos[hnode[0]] = 0
            _sift_down(hkey, hnode, hpos, size, 0)
        counters[0] = size
        closed[node] = True
        counters[1] += 1
        done += 1
        if node == goal:
            return 1
        gn = g[node]
        cls, turn = _decode_node(node, period, class_radix, steps)
        for k in range(n_moves):
            code = _successor(steps, moves, k, period, succ)
            if closed[code]:
                continue
            if _node_blocked(code, node_state, node_boxes, occ_cube, cube_lo, cube_side):
                continue
            pos = keypos[cls * n_moves + k]
            if pos < 0:
                if pos == -1:
                    unknown_to[code] = True
                continue
            ng = gn + (float(sizes[pos]) if use_size else move_cost[k])
            if ng >= g[code]:
                continue
            counters[2] += 1
            if (blocked[turn, pos >> 6] >> np.uint64(pos & 63)) & np.uint64(1):
                continue
            g[code] = ng
            parent[code] = node
            pkind[code] = k
            pedge[code] = -1
            h = 0.0
            for j in range(6):
                d = goal_steps[j] - succ[j]
                half = period[j] // 2
                d = (d + half - 1) % period[j] - (half - 1)
                v = abs(d) * h_scale[j]
                h = max(h, v) if weight == 1.0 else h + v
            f = ng + (h if weight == 1.0 else weight * h)
            i = hpos[code]
            if i < 0:
                i = counters[0]
                counters[0] = i + 1
            hkey[i] = f
            hnode[i] = code
            hpos[code] = i
            _sift_up(hkey, hnode, hpos, i)
        if use_roadmap:
            for t in range(rm_off[node], rm_off[node + 1]):
                e = rm_edge[t]
                code = rm_dst[t]
                if closed[code]:
                    continue
                counters[2] += 1
                if rm_self[e]:
                    continue
                hit = False
                for w in range(occ_idx.shape[0]):
                    if rm_words[e, occ_idx[w]] & occ_vals[w]:
                        hit = True
                        break
                if hit:
                    continue
                ng = gn + rm_cost[e]
                if ng < g[code]:
                    g[code] = ng
                    parent[code] = node
                    pkind[code] = -1
                    pedge[code] = e
                    c = code
                    for j in range(5, -1, -1):
                        succ[j] = c % period[j]
                        c //= period[j]
                    h = 0.0
                    for j in range(6):
                        d = goal_steps[j] - succ[j]
                        half = period[j] // 2
                        d = (d + half - 1) % period[j] - (half - 1)
                        v = abs(d) * h_scale[j]
                        h = max(h, v) if weight == 1.0 else h + v
                    f = ng + (h if weight == 1.0 else weight * h)
                    i = hpos[code]
                    if i < 0:
                        i = counters[0]
                        counters[0] = i + 1
                    hkey[i] = f
                    hnode[i] = code
                    hpos[code] = i
                    _sift_up(hkey, hnode, hpos, i)
    return 0


@numba.njit(cache=True, nogil=True, **NO_NRT)
def _flood_chunk(
    period: np.ndarray, moves: np.ndarray, class_radix: np.ndarray, keypos: np.ndarray,
    blocked: np.ndarray, node_boxes: np.ndarray, occ_cube: np.ndarray, cube_lo: int,
    cube_side: int, rm_off: np.ndarray, rm_edge: np.ndarray, rm_dst: np.ndarray,
    rm_words: np.ndarray, rm_self: np.ndarray, occ_idx: np.ndarray, occ_vals: np.ndarray,
    use_roadmap: bool, goal: int, seen: np.ndarray, node_state: np.ndarray,
    unknown_to: np.ndarray, stack: np.ndarray, counters: np.ndarray, steps: np.ndarray,
    succ: np.ndarray, chunk: int,
) -> int:
    """Up to ``chunk`` nodes of a depth-first flood fill over the free edges (the same edges
    as :func:`_search_chunk`, no costs, no heap); counters: stack size, nodes taken, edges
    decided. Returns 0 (go on), 1 (the goal was reached) or 2 (the component is
    exhausted)."""
    n_moves = moves.shape[0]
    done = 0
    while done < chunk:
        size = counters[0]
        if size == 0:
            return 2
        size -= 1
        node = stack[size]
        counters[0] = size
        counters[1] += 1
        done += 1
        cls, turn = _decode_node(node, period, class_radix, steps)
        for k in range(n_moves):
            code = _successor(steps, moves, k, period, succ)
            if seen[code]:
                continue
            if _node_blocked(code, node_state, node_boxes, occ_cube, cube_lo, cube_side):
                continue
            pos = keypos[cls * n_moves + k]
            if pos < 0:
                if pos == -1:
                    unknown_to[code] = True
                continue
            counters[2] += 1
            if (blocked[turn, pos >> 6] >> np.uint64(pos & 63)) & np.uint64(1):
                continue
            seen[code] = True
            stack[counters[0]] = code
            counters[0] += 1
            if code == goal:
                return 1
        if use_roadmap:
            for t in range(rm_off[node], rm_off[node + 1]):
                e = rm_edge[t]
                code = rm_dst[t]
                if seen[code]:
                    continue
                counters[2] += 1
                if rm_self[e]:
                    continue
                hit = False
                for w in range(occ_idx.shape[0]):
                    if rm_words[e, occ_idx[w]] & occ_vals[w]:
                        hit = True
                        break
                if hit:
                    continue
                seen[code] = True
                stack[counters[0]] = code
                counters[0] += 1
                if code == goal:
                    return 1
    return 0


def indexed_search(
    index: FineIndex,
    roadmap: Roadmap,
    s_steps: IntArray,
    g_steps: IntArray,
    occ_boxes: IntArray,
    occ_words: npt.NDArray[np.uint64],
    move_cost: FloatArray,
    rm_cost: FloatArray,
    use_size: bool,
    h_scale: FloatArray,
    weight: float,
    use_roadmap_edges: bool,
    deadline: float,
    max_expansions: int,
    chunk: int,
) -> IndexedOutcome:
    """The best-first search from node ``s_steps`` (6,) to ``g_steps`` (6,) in the occupancy
    of boxes ``occ_boxes`` (K, 3) (and its words (W,) over ``roadmap.grid``).

    Costs: ``move_cost`` (72,) per fine move (or each key's cloud size when ``use_size``),
    ``rm_cost`` (E,) per roadmap edge; heuristic ``h_scale`` (6,) per joint step, ``weight``
    as in :class:`roombots.planning.fallback.FallbackSettings`. Stops at the goal, when the
    component is exhausted, past ``deadline`` (``time.perf_counter()``, checked between chunks
    of ``chunk`` expansions) or at ``max_expansions``.
    """
    if index.connection is not roadmap.connection:
        raise ValueError(f"index: expected the fine index of {roadmap.connection.value}, got "
                         f"{index.connection.value}")
    n = fine.N_NODES
    blocked = index.blocked_bits(occ_boxes)
    nb = index.node_boxes
    lo, side = index.node_lo, index.node_side
    occ_cube = np.zeros(side ** 3, dtype=np.bool_)
    ob = np.asarray(occ_boxes, dtype=np.int64).reshape(-1, 3) - lo
    ob = ob[((ob >= 0) & (ob < side)).all(axis=1)]
    occ_cube[(ob[:, 0] * side + ob[:, 1]) * side + ob[:, 2]] = True
    adj = roadmap_adjacency(roadmap)
    words = np.ascontiguousarray(roadmap.words)
    rm_self = (np.zeros(roadmap.n_edges, dtype=np.bool_) if roadmap.self_collides is None
               else np.asarray(roadmap.self_collides, dtype=np.bool_))
    occ_idx = np.flatnonzero(occ_words).astype(np.int64)
    occ_vals = np.asarray(occ_words, dtype=np.uint64)[occ_idx]

    s_code = int(fine.node_code(s_steps))
    goal = int(fine.node_code(g_steps))
    node_state = np.zeros(n, dtype=np.int8)
    unknown_to = np.zeros(n, dtype=np.bool_)
    node_state[s_code] = 1
    work = np.zeros((2, 6), dtype=np.int64)
    # 1. flood fill from the start: the goal unreachable over the free edges is the no_path
    # proof (when every edge the component met was decided), without a heap
    seen = np.zeros(n, dtype=np.bool_)
    stack = np.empty(n, dtype=np.int64)
    seen[s_code] = True
    stack[0] = s_code
    fc = np.array([1, 0, 0], dtype=np.int64)  # stack size, nodes taken, edges decided
    reached = s_code == goal
    while not reached:
        if int(fc[1]) >= max_expansions or time.perf_counter() > deadline:
            return IndexedOutcome("limit", [], math.inf, int(fc[1]), int(fc[2]), False)
        r = _flood_chunk(fine.PERIOD, fine.FINE_MOVES, _CLASS_RADIX, index.keypos, blocked,
                         nb, occ_cube, lo, side, adj.offsets, adj.edge, adj.dst, words, rm_self,
                         occ_idx, occ_vals, use_roadmap_edges, goal, seen, node_state,
                         unknown_to, stack, fc, work[0], work[1],
                         max(1, min(8 * chunk, max_expansions - int(fc[1]))))
        if r == _FOUND:
            reached = True
        elif r == _EXHAUSTED:
            unknown = bool((unknown_to & ~seen).any())
            return IndexedOutcome("exhausted", [], math.inf, int(fc[1]), int(fc[2]), unknown)
    # 2. the goal is reachable: A* (weight 1: the least cost) from the start
    unknown_to[:] = False
    g = np.full(n, np.inf)
    parent = np.full(n, -1, dtype=np.int64)
    pkind = np.full(n, -1, dtype=np.int64)
    pedge = np.full(n, -1, dtype=np.int64)
    closed = np.zeros(n, dtype=np.bool_)
    hkey = np.empty(n, dtype=np.float64)
    hnode = np.empty(n, dtype=np.int64)
    hpos = np.full(n, -1, dtype=np.int64)
    g[s_code] = 0.0
    hkey[0] = 0.0
    hnode[0] = s_code
    hpos[s_code] = 0
    counters = np.array([1, 0, fc[2]], dtype=np.int64)  # heap size, expanded, checked
    mc = np.ascontiguousarray(move_cost, dtype=np.float64)
    rc = np.ascontiguousarray(rm_cost, dtype=np.float64)
    hs = np.ascontiguousarray(h_scale, dtype=np.float64)
    gs = np.ascontiguousarray(g_steps, dtype=np.int64)
    status = "limit"
    while True:
        if int(counters[1]) >= max_expansions or time.perf_counter() > deadline:
            break
        step = max(1, min(chunk, max_expansions - int(counters[1])))
        r = _search_chunk(fine.PERIOD, fine.FINE_MOVES, _CLASS_RADIX, index.keypos, blocked,
                          index.sizes, nb, occ_cube, lo, side, mc, use_size, adj.offsets,
                          adj.edge, adj.dst, words, rm_self, rc, occ_idx, occ_vals,
                          use_roadmap_edges, gs, hs, float(weight), goal, g, parent, pkind,
                          pedge, closed, node_state, unknown_to, hkey, hnode, hpos, counters,
                          work[0], work[1], step)
        if r == _FOUND:
            status = "found"
            break
        if r == _EXHAUSTED:
            status = "exhausted"
            break
    chain: list[tuple[int, int, int]] = []
    cost = math.inf
    if status == "found":
        cost = float(g[goal])
        c = goal
        while c != s_code:
            chain.append((c, int(pkind[c]), int(pedge[c])))
            c = int(parent[c])
        chain.reverse()
    unknown = bool((unknown_to & ~closed).any())
    return IndexedOutcome(status, chain, cost, int(counters[1]), int(counters[2]), unknown)


__all__ = ["N_CLASSES", "FineIndex", "IndexedOutcome", "indexed_search", "roadmap_adjacency"]
