"""Self-collision in the sweep kernel: the time bisection on pairs of submodules.

Pairs of submodules of elements two or more apart are checked, the solids eroded by
``(tolerance + contact_margin)/2``, with the relative motion of the pair (only the joints
between them count). Pairs of submodules of one element or of two adjacent elements are never
checked: whatever the joint angles a plane separates them (the cut plane inside an element, the
shared face plane between elements), so they touch at most; the adjacent pairs that do not share
that face keep ``HALF_CUBE - BALL_RADIUS·sqrt(2/3)`` = 2.7 mm apart
(tests/roombots/clouds/test_self_collision.py checks both, and the self-collision result against
a volume-sampling reference).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from roombots import model
from roombots._jit import NO_NRT
from roombots.clouds.distance import _gjk
from roombots.clouds.interval import MAX_DEPTH, _delta
from roombots.clouds.kernel_fk import _pose_body
from roombots.model.constants import BALL_RADIUS


def self_collision_pairs() -> np.ndarray:
    """Pairs of submodules checked for self-collision: those of elements two or more apart,
    shape (12, 2)."""
    pairs = [
        (k, m)
        for k in range(8)
        for m in range(k + 1, 8)
        if abs(int(model.SUBMODULE_ELEMENT[k]) - int(model.SUBMODULE_ELEMENT[m])) >= 2
    ]
    return np.array(pairs, dtype=np.int64)


@nb.njit(cache=True, **NO_NRT)
def _pair_delta(cum: np.ndarray, lint: np.ndarray, lever: np.ndarray, ka: int, kb: int,
                ta: float, tb: float, trav: np.ndarray) -> float:
    """Bound on the relative motion of two bodies (ka proximal): only the joints that move
    kb and not ka count."""
    _delta(cum, lint, kb, ta, tb, trav)
    n_int = lint.shape[1]
    i0 = min(math.floor(ta), n_int - 1)
    i1 = max(i0, min(math.ceil(tb) - 1, n_int - 1))
    span = i1 - i0 + 1
    level = 0
    while (2 << level) <= span:
        level += 1
    i1b = i1 - (1 << level) + 1
    out = 0.0
    for j in range(6):
        if lever[j, kb] > 0.0 and lever[j, ka] <= 0.0 and trav[j] > 0.0:
            out += trav[j] * max(lint[level, i0, j, kb], lint[level, i1b, j, kb])
    return out


@nb.njit(cache=True, **NO_NRT)
def _pair_distance(
    ka: int, kb: int, body_type: np.ndarray, rot: np.ndarray, cen: np.ndarray,
    ero: float, far: float, half: np.ndarray, wk: np.ndarray, keep: np.ndarray,
) -> float:
    """Lower bound on the distance between two eroded bodies; 0 when they intersect."""
    dx = cen[ka, 0] - cen[kb, 0]
    dy = cen[ka, 1] - cen[kb, 1]
    dz = cen[ka, 2] - cen[kb, 2]
    ball = math.sqrt(dx * dx + dy * dy + dz * dz) - 2.0 * (BALL_RADIUS - ero)
    if ball > far:
        return ball
    lower, upper = _gjk(body_type[ka], rot[ka], cen[ka], half, ero, False, half, half,
                        body_type[kb], rot[kb], cen[kb], half, ero, far, wk, keep)
    if upper <= 0.0:
        return 0.0
    return max(lower, ball, 1e-300)


@nb.njit(cache=True, **NO_NRT)
def _self_collision(
    q: np.ndarray, cum: np.ndarray, roll: float, brot: np.ndarray, bcen: np.ndarray,
    body_type: np.ndarray, body_sub: np.ndarray, body_rot: np.ndarray, body_off: np.ndarray,
    body_half: np.ndarray, lever: np.ndarray, lint: np.ndarray, ero: float, margin: float,
    pairs: np.ndarray,
    trav: np.ndarray, qtmp: np.ndarray, srot: np.ndarray, scen: np.ndarray, ws: np.ndarray,
    rot_a: np.ndarray, cen_a: np.ndarray, lo: np.ndarray, hi: np.ndarray, lo2: np.ndarray,
    hi2: np.ndarray, dax: np.ndarray, wk: np.ndarray, keep: np.ndarray, dist: np.ndarray,
    stack_a: np.ndarray, stack_b: np.ndarray, stack_da: np.ndarray, stack_db: np.ndarray,
    stack_d: np.ndarray,
) -> tuple[int, int, float, int]:
    """First pair of submodules whose eroded solids meet during the move, and when
    (in samples); (-1, -1, 0, n) when none."""
    t_count = q.shape[0]
    half = body_half[0]
    n_eval = 0
    best_t = 1e300
    best_a = -1
    best_b = -1
    last = t_count - 1
    for p in range(pairs.shape[0]):
        ka = pairs[p, 0]
        kb = pairs[p, 1]
        delta = _pair_delta(cum, lint, lever, ka, kb, 0.0, float(last), trav)
        wk[7, 0] = 0.0
        wk[7, 1] = 0.0
        wk[7, 2] = 0.0
        da = _pair_distance(ka, kb, body_type, brot[0], bcen[0], ero, delta, half, wk, keep)
        n_eval += 1
        if da <= 0.0:
            best_t = 0.0
            best_a = ka
            best_b = kb
            break
        if delta <= 0.0:
            continue
        db = _pair_distance(ka, kb, body_type, brot[last], bcen[last], ero, delta, half, wk,
                            keep)
        n_eval += 1
        hit_t = -1.0
        top = 0
        stack_a[0] = 0.0
        stack_b[0] = float(last)
        stack_da[0] = da
        stack_db[0] = db
        stack_d[0] = 0
        if db <= 0.0:
            # collides at the end; find the first time below
            stack_db[0] = 0.0
        while top >= 0:
            ta = stack_a[top]
            tb = stack_b[top]
            da = stack_da[top]
            db = stack_db[top]
            depth = stack_d[top]
            top -= 1
            if ta >= best_t:
                continue
            delta = _pair_delta(cum, lint, lever, ka, kb, ta, tb, trav)
            if da + db > delta:
                continue
            if delta < 0.5 * margin or depth >= MAX_DEPTH:
                hit_t = ta
                break
            if tb - ta > 1.0:
                tm = math.floor(0.5 * (ta + tb))
                it = int(tm)
                dm = _pair_distance(ka, kb, body_type, brot[it], bcen[it], ero, delta, half,
                                    wk, keep)
            else:
                tm = 0.5 * (ta + tb)
                _pose_body(q, tm, roll, brot, bcen, body_sub, body_rot, body_off, qtmp,
                           srot, scen, ws, rot_a, cen_a)
                dm = _pair_distance(ka, kb, body_type, rot_a, cen_a, ero, delta, half, wk,
                                    keep)
            n_eval += 1
            if dm <= 0.0:
                # a collision at tm: look for an earlier one in [ta, tm] only
                best_here = tm
                if tm < best_t:
                    best_t = tm
                    best_a = ka
                    best_b = kb
                top += 1
                stack_a[top] = ta
                stack_b[top] = tm
                stack_da[top] = da
                stack_db[top] = 0.0
                stack_d[top] = depth + 1
                _ = best_here
                if tm - ta <= 1.0 and delta < 4.0 * margin:
                    break
                continue
            top += 1
            stack_a[top] = tm
            stack_b[top] = tb
            stack_da[top] = dm
            stack_db[top] = db
            stack_d[top] = depth + 1
            top += 1
            stack_a[top] = ta
            stack_b[top] = tm
            stack_da[top] = da
            stack_db[top] = dm
            stack_d[top] = depth + 1
        if hit_t >= 0.0 and hit_t < best_t:
            best_t = hit_t
            best_a = ka
            best_b = kb
    if best_a < 0:
        return -1, -1, 0.0, n_eval
    return best_a, best_b, best_t, n_eval
