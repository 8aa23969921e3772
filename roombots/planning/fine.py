"""The fine lattice of milestones (report 4.5.3, "more intermediate positions allow to find
narrow passages"), its neighbour moves and the symmetries of their clouds.

**Lattice.** Every S joint takes the values ``k·π/3`` (6 per turn) and every M joint
``k·π/4`` (8 per turn): 6^4 · 8^2 = 82,944 joint vectors per connection type. A node is its
joint vector in **fine steps** (S: π/3, M: π/4), each joint taken modulo its steps per turn
(shape (6,) int). The shape positions (S ∈ k·2π/3, M ∈ k·π/2) are the nodes whose steps are
all even, so every roadmap milestone is a lattice node (:func:`steps_from_rad`).

**Neighbour moves.** From every node: one joint by ±1 step (12 moves) or two joints by ±1
step each (60 moves): :data:`FINE_MOVES`, shape (72, 6). Each move starts together under the
servo law like any other; its cloud is the kernel's (:func:`roombots.clouds.api.compute_clouds`).

**Symmetries** (the ones of :mod:`roombots.planning.milestones`, on the fine lattice; proved
by ``tests/roombots/planning/test_fallback.py`` against ``compute_clouds``):

- joint 0: a start ``s0 = r0 + 2u`` (r0 ∈ {0, 1}) has the cloud of the same move started at
  ``r0``, turned ``u`` times about (1, 1, 1) (:func:`roombots.planning.milestones.rotate_boxes`);
- joint 5, start value: only ``s5 mod 2`` (the start modulo 2π/3) matters.

So a move's cloud is decided by its **fine key** (:func:`fine_keys`):
``(r0, s1, s2, s3, s4, r5, d0..d5)`` with the increments ``d`` in steps; 2·8·6·6·8·2 = 9,216
start classes × 72 moves = 663,552 keys per connection type (vs 5,971,968 moves), packed
into one int64 (:func:`pack_keys`). The duration of a move depends on its increments only
(:func:`move_durations`).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import numpy.typing as npt

from roombots import model
from roombots.model.constants import FloatArray, IntArray

S_DIV = 6
"""Fine steps per turn of an S joint (step π/3)."""
M_DIV = 8
"""Fine steps per turn of an M joint (step π/4)."""
PERIOD: IntArray = np.where(model.IS_S_JOINT, S_DIV, M_DIV).astype(np.int64)
"""Steps per turn of each joint, shape (6,)."""
STEP: FloatArray = 2.0 * np.pi / PERIOD
"""One fine step of each joint (rad), shape (6,)."""


def _fine_moves() -> IntArray:
    out: list[list[int]] = []
    for j in range(6):
        for s in (-1, 1):
            d = [0] * 6
            d[j] = s
            out.append(d)
    for a, b in itertools.combinations(range(6), 2):
        for sa, sb in itertools.product((-1, 1), repeat=2):
            d = [0] * 6
            d[a], d[b] = sa, sb
            out.append(d)
    return np.array(out, dtype=np.int64)


FINE_MOVES: IntArray = _fine_moves()
"""The neighbour moves of every node in fine steps, shape (72, 6): 12 one-joint, 60 two-joint."""

RESOLUTION_NAME = "fine (S every π/3, M every π/4; one- and two-joint moves)"
"""How answers and docs name this lattice."""

# Key layout: r0 (2), s1 (8), s2 (6), s3 (6), s4 (8), r5 (2), d0..d5 (3 each, offset +1).
_RADIX: IntArray = np.array([2, M_DIV, S_DIV, S_DIV, M_DIV, 2, 3, 3, 3, 3, 3, 3], dtype=np.int64)
N_KEYS_MAX = int(np.prod(_RADIX))
"""Size of the packed key space (a bound; 663,552 of them are fine moves)."""


def steps_from_rad(q_rad: npt.ArrayLike, tolerance: float = 1e-6) -> IntArray | None:
    """A joint vector (6,) rad as a lattice node (6,) (steps modulo a turn), or ``None`` when
    it is not on the lattice (to ``tolerance`` rad)."""
    q = np.asarray(q_rad, dtype=np.float64).reshape(6)
    s = q / STEP
    r = np.rint(s)
    if np.abs(s - r).max() * float(STEP.max()) > tolerance:
        return None
    return np.mod(r.astype(np.int64), PERIOD)


def rad_from_steps(steps: npt.ArrayLike) -> FloatArray:
    """Lattice steps (..., 6) as joint vectors (rad), same shape (no wrapping)."""
    return np.asarray(steps, dtype=np.float64) * STEP


def node_code(steps: npt.ArrayLike) -> IntArray:
    """One int per node (..., 6) -> (...,): mixed radix of the steps modulo a turn."""
    s = np.mod(np.asarray(steps, dtype=np.int64), PERIOD)
    code = np.zeros(s.shape[:-1], dtype=np.int64)
    for j in range(6):
        code = code * PERIOD[j] + s[..., j]
    return code


N_NODES = int(np.prod(PERIOD))
"""Nodes per connection type (82,944)."""


def fine_keys(start_steps: npt.ArrayLike, increments: npt.ArrayLike) -> tuple[IntArray, IntArray]:
    """Fine keys of the moves ``start_steps`` (N, 6) -> + ``increments`` (N, 6) (steps, each
    increment in -1..1) and the turns that map the key's cloud back.

    Returns ``keys`` (N, 12) int64 ``(r0, s1, s2, s3, s4, r5, d0..d5)`` and ``turns`` (N,)
    in 0..2: the move's cloud is ``rotate_boxes(cloud(moves_from_fine_keys(keys)), turns)``.
    """
    s = np.mod(np.asarray(start_steps, dtype=np.int64).reshape(-1, 6), PERIOD)
    d = np.asarray(increments, dtype=np.int64).reshape(-1, 6)
    if len(d) != len(s):
        raise ValueError(f"increments: expected {len(s)} rows, got {len(d)}")
    if len(d) and np.abs(d).max() > 1:
        raise ValueError("increments: expected fine moves (-1, 0 or 1 step per joint)")
    keys = np.empty((len(s), 12), dtype=np.int64)
    keys[:, 0] = s[:, 0] % 2
    keys[:, 1:5] = s[:, 1:5]
    keys[:, 5] = s[:, 5] % 2
    keys[:, 6:] = d
    turns = (s[:, 0] // 2) % 3
    return keys, turns


def pack_keys(keys: npt.ArrayLike) -> IntArray:
    """Fine keys (N, 12) packed into one int64 each, shape (N,)."""
    k = np.asarray(keys, dtype=np.int64).reshape(-1, 12).copy()
    k[:, 6:] += 1
    code = np.zeros(len(k), dtype=np.int64)
    for c in range(12):
        code = code * _RADIX[c] + k[:, c]
    return code


def unpack_keys(codes: npt.ArrayLike) -> IntArray:
    """Inverse of :func:`pack_keys`: codes (N,) -> keys (N, 12)."""
    c = np.asarray(codes, dtype=np.int64).reshape(-1).copy()
    out = np.empty((len(c), 12), dtype=np.int64)
    for col in range(11, -1, -1):
        out[:, col] = c % _RADIX[col]
        c //= _RADIX[col]
    out[:, 6:] -= 1
    return out


def moves_from_fine_keys(keys: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
    """The canonical moves of fine keys (N, 12): start and target (rad), (N, 6) each."""
    k = np.asarray(keys, dtype=np.int64).reshape(-1, 12)
    q_from = rad_from_steps(k[:, :6])
    return q_from, q_from + rad_from_steps(k[:, 6:])


def all_fine_keys() -> IntArray:
    """Every fine key of the lattice, packed and sorted, shape (663552,)."""
    starts = np.array(list(itertools.product(range(2), range(M_DIV), range(S_DIV), range(S_DIV),
                                             range(M_DIV), range(2))), dtype=np.int64)
    keys = np.empty((len(starts) * len(FINE_MOVES), 12), dtype=np.int64)
    keys[:, :6] = np.repeat(starts, len(FINE_MOVES), axis=0)
    keys[:, 6:] = np.tile(FINE_MOVES, (len(starts), 1))
    return np.sort(pack_keys(keys))


@lru_cache(maxsize=4)
def _durations(law_key: str) -> tuple[float, ...]:
    from roombots.model.motion import simulate_move_by

    del law_key
    tr = simulate_move_by(np.zeros((len(FINE_MOVES), 6)), rad_from_steps(FINE_MOVES))
    return tuple(float(v) for v in tr.durations)


def move_durations() -> FloatArray:
    """Duration (s) of each of :data:`FINE_MOVES` under the default servo law, shape (72,)
    (a move's duration depends on its increments only)."""
    return np.array(_durations("default"), dtype=np.float64)


@dataclass(frozen=True)
class FineBuildCounts:
    """What a full fine level holds per connection type (for docs and ``/v1/info``)."""

    nodes: int = N_NODES
    moves: int = N_NODES * len(FINE_MOVES)
    keys: int = 9216 * len(FINE_MOVES)


def time_lower_bound_factor() -> float:
    """min over the fine moves of duration / max_j(|d_j| / vmax_j) (<= 1): the factor that
    makes ``alpha · max_j |Δq_j| / vmax_j`` a lower bound of a fine move's duration."""
    d = move_durations()
    bound = (np.abs(rad_from_steps(FINE_MOVES)) / model.MAX_SPEED).max(axis=1)
    return float(min(1.0, np.min(d / bound)))


__all__ = [
    "FINE_MOVES",
    "M_DIV",
    "N_KEYS_MAX",
    "N_NODES",
    "PERIOD",
    "RESOLUTION_NAME",
    "STEP",
    "S_DIV",
    "FineBuildCounts",
    "all_fine_keys",
    "fine_keys",
    "move_durations",
    "moves_from_fine_keys",
    "node_code",
    "pack_keys",
    "rad_from_steps",
    "steps_from_rad",
    "time_lower_bound_factor",
    "unpack_keys",
]
