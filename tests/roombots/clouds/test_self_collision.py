"""Self-collision of the product's cloud kernel against an independent volume-sampling check.

The product (``roombots/clouds/self_collision.py``) reports a move as self-colliding when the
solids of two submodules of elements two or more apart, each eroded by ``(tolerance +
contact_margin) / 2``, meet at some time; it never checks submodules of one element or of
adjacent elements (the joint plane between them keeps them apart).

The reference here is different and slow: the *volume* of each solid is sampled on a
grid in its own frame; the depth of a point inside a solid (ball minus four caps, a
convex intersection) is the smallest slack of its five constraints, exact and
1-Lipschitz; time is sub-sampled so that no point moves more than ``MAX_STEP`` between
sub-samples. For a pair at a time, ``overlap = max over grid points of min(depth in A,
depth in B)``: the eroded solids meet iff the true maximum is >= the erosion, and the
grid maximum is within ``H·√3/2`` of it.

- conservative: a sampled real point deeper than the erosion in both solids at a real
  time means the move self-collides; the product must say so;
- tight: when the product reports a pair and a time, the two solids must (nearly) meet
  then: overlap >= erosion - sampling error at a sub-sample within one servo step;
- first: no sampled collision well before the reported time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
import pytest

from roombots import model
from roombots.clouds.api import DEFAULT_CLOUD, Cloud, compute_clouds
from roombots.clouds.self_collision import self_collision_pairs
from roombots.model.constants import BALL_RADIUS, HALF_CUBE
from roombots.model.kinematics import submodule_poses
from roombots.model.motion import simulate_moves
from roombots.model.shapes import shape_table
from tests.roombots.clouds.reference_cloud import _LEVER, surface_samples

H = 0.0025
"""Fine volume grid spacing (m)."""
MAX_STEP = 0.0015
"""Largest motion of any point between two time sub-samples (m)."""
ERO = 0.5 * (DEFAULT_CLOUD.tolerance + DEFAULT_CLOUD.contact_margin)
ERROR = H * math.sqrt(3.0) / 2 + MAX_STEP
"""Bound on how far the fine sampled overlap can fall below the true one (m)."""


def _depth(p_local: np.ndarray) -> np.ndarray:
    """Depth (m) of local points (..., 3) inside the lower half solid; < 0 outside."""
    planes = model.LOWER_HALF_PLANES
    slack = planes[:, 3] - p_local @ planes[:, :3].T
    ball = BALL_RADIUS - np.linalg.norm(p_local, axis=-1)
    return np.minimum(ball, slack.min(axis=-1))


def _grid(h: float) -> tuple[np.ndarray, np.ndarray]:
    """Grid points (P, 3) at spacing h of the lower half solid and its surroundings
    (depth > -h), and their depth (P,)."""
    k = math.ceil(BALL_RADIUS / h) + 1
    a = np.arange(-k, k + 1) * h
    g = np.stack(np.meshgrid(a, a, a, indexing="ij"), axis=-1).reshape(-1, 3)
    d = _depth(g)
    keep = d > -h
    return g[keep], d[keep]


N_MOVES = 100
CONN = model.Connection.SRS
def _sorted_grid() -> tuple[np.ndarray, np.ndarray]:
    g, d = _grid(H)
    order = np.argsort(-d)
    return np.ascontiguousarray(g[order]), np.ascontiguousarray(d[order])


GRID, GRID_DEPTH = _sorted_grid()
SIGN = np.where(model.SUBMODULE_IS_UPPER, -1.0, 1.0)
PAIRS = self_collision_pairs()


@numba.njit(cache=True)
def _overlap_kernel(ra: np.ndarray, ca: np.ndarray, sa: np.ndarray, rb: np.ndarray,
                    cb: np.ndarray, sb: np.ndarray, grid: np.ndarray, depth: np.ndarray,
                    planes: np.ndarray, out: np.ndarray) -> None:  # pragma: no cover
    """out[i] = max over grid points p of min(depth[p], depth in B of p placed in A).
    The grid is sorted by depth, descending: stop once depth[p] <= the best so far."""
    for i in range(ra.shape[0]):
        best = -1.0
        for p in range(grid.shape[0]):
            if depth[p] <= best:
                break
            lx = sa[i] * grid[p, 0]
            ly = sa[i] * grid[p, 1]
            lz = sa[i] * grid[p, 2]
            w0 = ca[i, 0] + ra[i, 0, 0] * lx + ra[i, 0, 1] * ly + ra[i, 0, 2] * lz - cb[i, 0]
            w1 = ca[i, 1] + ra[i, 1, 0] * lx + ra[i, 1, 1] * ly + ra[i, 1, 2] * lz - cb[i, 1]
            w2 = ca[i, 2] + ra[i, 2, 0] * lx + ra[i, 2, 1] * ly + ra[i, 2, 2] * lz - cb[i, 2]
            x = sb[i] * (rb[i, 0, 0] * w0 + rb[i, 1, 0] * w1 + rb[i, 2, 0] * w2)
            y = sb[i] * (rb[i, 0, 1] * w0 + rb[i, 1, 1] * w1 + rb[i, 2, 1] * w2)
            z = sb[i] * (rb[i, 0, 2] * w0 + rb[i, 1, 2] * w1 + rb[i, 2, 2] * w2)
            d = BALL_RADIUS - math.sqrt(x * x + y * y + z * z)
            for k in range(4):
                d = min(d, planes[k, 3] - (planes[k, 0] * x + planes[k, 1] * y
                                           + planes[k, 2] * z))
            best = max(best, min(depth[p], d))
        out[i] = best


def _overlaps(rot: np.ndarray, cen: np.ndarray, ka: np.ndarray, kb: np.ndarray) -> np.ndarray:
    """Sampled overlap (m) of submodules ka[i] and kb[i] at poses rot[i] (8,3,3),
    cen[i] (8,3); shape (N,). At most H·√3/2 below the truth, never above it."""
    n = np.arange(len(ka))
    out = np.empty(len(ka))
    _overlap_kernel(np.ascontiguousarray(rot[n, ka]), np.ascontiguousarray(cen[n, ka]),
                    SIGN[ka], np.ascontiguousarray(rot[n, kb]),
                    np.ascontiguousarray(cen[n, kb]), SIGN[kb], GRID, GRID_DEPTH,
                    model.LOWER_HALF_PLANES, out)
    return out


def _reference(q: np.ndarray, conn: model.Connection) -> tuple[np.ndarray, np.ndarray]:
    """Close (time, pair) samples of a move with joint samples q (T, 6): times in samples
    (K,) and rows (ka, kb, sampled overlap) (K, 3)."""
    dq = np.diff(q, axis=0)
    n = np.maximum(1, np.ceil((np.abs(dq) @ _LEVER).max(axis=1) / MAX_STEP)).astype(np.int64)
    step = np.repeat(np.arange(len(dq)), n + 1)
    frac = np.concatenate([np.arange(k + 1) / k for k in n])
    rot, cen = submodule_poses(q[step] + frac[:, None] * dq[step], conn)
    dist = np.linalg.norm(cen[:, PAIRS[:, 0]] - cen[:, PAIRS[:, 1]], axis=-1)
    s, p = np.nonzero(dist < 2 * BALL_RADIUS)
    ka, kb = PAIRS[p, 0], PAIRS[p, 1]
    ov = _overlaps(rot[s], cen[s], ka, kb)
    return step[s] + frac[s], np.stack([ka, kb, ov], axis=1).astype(np.float64)


def _moves(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    a = rng.uniform(-math.pi, math.pi, (n, 6))
    return a, a + rng.uniform(-0.8, 0.8, (n, 6))


def _fine_near(q: np.ndarray, conn: model.Connection, ka: int, kb: int, t: float) -> float:
    """Largest fine overlap of ka and kb at sub-samples within one servo step of t."""
    ts = np.linspace(max(0.0, t - 1.0), min(len(q) - 1.0, t + 1.0), 41)
    i = np.minimum(np.floor(ts).astype(np.int64), len(q) - 2)
    qs = q[i] + (ts - i)[:, None] * (q[i + 1] - q[i])
    rot, cen = submodule_poses(qs, conn)
    k = np.full(len(ts), ka)
    return float(_overlaps(rot, cen, k, np.full(len(ts), kb)).max())


@dataclass
class Compared:
    q: list[np.ndarray]
    clouds: list[Cloud]
    times: list[np.ndarray]
    rows: list[np.ndarray]


@pytest.fixture(scope="module")
def compared() -> Compared:
    a, b = _moves(N_MOVES, 11)
    clouds = compute_clouds(a, b, CONN)
    traj = simulate_moves(a, b, DEFAULT_CLOUD.motion)
    out = Compared([], clouds, [], [])
    for i in range(len(a)):
        q = traj.single(i)[1]
        t, rows = _reference(q, CONN)
        out.q.append(q)
        out.times.append(t)
        out.rows.append(rows)
    return out


def test_both_outcomes_are_exercised(compared: Compared) -> None:
    n_self = sum(c.self_collision is not None for c in compared.clouds)
    assert 5 <= n_self <= len(compared.clouds) - 5, n_self


def test_self_collision_is_conservative(compared: Compared) -> None:
    """A sampled point deeper than the erosion in both solids: the product must report."""
    for i, cloud in enumerate(compared.clouds):
        deepest = compared.rows[i][:, 2].max(initial=-1.0)
        if deepest > ERO + 1e-6:
            assert cloud.self_collision is not None, (i, deepest)


def test_reported_pair_and_time_are_a_contact(compared: Compared) -> None:
    """The reported pair (non-adjacent elements) nearly meets at the reported time, and no
    pair surely meets more than one servo step before it."""
    dt = DEFAULT_CLOUD.motion.dt
    checked = 0
    for i, cloud in enumerate(compared.clouds):
        sc = cloud.self_collision
        if sc is None:
            continue
        t = sc.time_s / dt
        ka, kb = sc.submodules
        assert abs(int(model.SUBMODULE_ELEMENT[ka]) - int(model.SUBMODULE_ELEMENT[kb])) >= 2
        near = _fine_near(compared.q[i], CONN, ka, kb, t)
        assert near >= ERO - ERROR, (i, sc, near)
        before = compared.times[i] < t - 1.0
        earlier = compared.rows[i][before, 2].max(initial=-1.0)
        assert earlier <= ERO + 1e-6, (i, sc, earlier)
        checked += 1
    assert checked >= 5


def test_adjacent_elements_never_interpenetrate() -> None:
    """Submodules of one element or of adjacent elements never interpenetrate whatever the
    joints (a plane separates them: the cut plane inside an element, the shared face
    between elements), which is why the kernel skips those pairs: no surface sample of
    one lies inside the other. The two halves of one element touch along their cut, and
    face-connected halves along their face; the other adjacent pairs keep
    HALF_CUBE - BALL_RADIUS·sqrt(2/3) = 2.7 mm apart."""
    pts, _ = surface_samples(0.003)
    rng = np.random.default_rng(5)
    q = rng.uniform(-math.pi, math.pi, (200, 6))
    rot, cen = submodule_poses(q, CONN)
    clearance = HALF_CUBE - BALL_RADIUS * math.sqrt(2.0 / 3.0)
    for k in range(8):
        for m in range(k + 1, 8):
            steps = abs(int(model.SUBMODULE_ELEMENT[k]) - int(model.SUBMODULE_ELEMENT[m]))
            if steps > 1:
                continue
            world = cen[:, k, None] + SIGN[k] * np.einsum("tij,pj->tpi", rot[:, k], pts)
            local = SIGN[m] * np.einsum("tpi,tij->tpj", world - cen[:, m, None], rot[:, m])
            worst = float(_depth(local).max())
            assert worst <= 1e-9, (k, m, worst)
            if steps == 1 and worst < -1e-6:
                # not touching at all: then by the full clearance (up to the sampling)
                assert worst <= -clearance + 0.0035, (k, m, worst)


def test_shape_positions_never_self_collide() -> None:
    for conn in model.Connection:
        q = shape_table(conn).q_rad
        clouds = compute_clouds(q, q, conn)
        assert all(c.self_collision is None for c in clouds)
