"""Exact swept-volume voxelisation: the kernel behind :func:`roombots.clouds.api.compute_clouds`.

Method (documented in docs/clouds.md):

1. Each submodule is the ball of its element minus four disjoint flat caps
   (three cube faces and the diagonal cut), so its support function is closed
   form; a carried attachment is an oriented box. Distances between a body and
   a grid box are computed with GJK on those support functions, to 10 µm, with
   a lower bound (the support-plane bound) and an upper bound.
2. Between two poses the joints move linearly (the servo law is piecewise
   linear in joint space), so the path of any point of body ``k`` over a time
   interval is at most ``δ = Σ_j |Δq_j| · L[j, k]`` long, where ``L`` bounds the
   distance from joint ``j``'s axis. Every point swept during the interval is
   then within ``δ/2`` of the body at one of the two ends. A second,
   per-axis bound (a joint contributes nothing along its own axis) certifies
   faces that slide in their own plane.
3. For every box near the body's path, a time bisection decides: entered at a
   sample (GJK finds an intersection) -> in the cloud; both ends farther than
   ``δ/2`` (or the per-axis certificate) -> not touched in that interval;
   otherwise split the interval. An interval still undecided when ``δ/2`` is
   below a quarter of the contact margin is added (conservative).

A box counts as entered when the solid enters it by more than
``tolerance + contact_margin`` (the margin, 0.1 mm by default, is what makes a
face lying flush on a box face — a module on the floor — not count as entering
it). So the cloud contains every box entered by more than ``tolerance +
contact_margin`` and only boxes the solid comes within ``contact_margin`` of
entering, well inside the 2 mm accuracy.

Self-collision uses the same bisection on pairs of submodules of non-adjacent
elements, the solids eroded by ``(tolerance + contact_margin)/2``. Pairs of
submodules of one element or of two adjacent elements are never checked: whatever
the joint angles a plane separates them (the cut plane inside an element, the
shared face plane between elements), so they touch at most; the adjacent pairs
that do not share that face keep ``HALF_CUBE - BALL_RADIUS·sqrt(2/3)`` = 2.7 mm
apart (tests/roombots/clouds/test_self_collision.py checks both, and the self-collision
result against a volume-sampling reference).

The kernels that allocate nothing are compiled without numba's reference counting
(``roombots._jit.NO_NRT``); only :func:`_sweep_one` and the table builders allocate.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numba as nb
import numpy as np

from roombots import model
from roombots._jit import NO_NRT
from roombots.model.constants import BALL_RADIUS, BOX, HALF_CUBE, Connection, FloatArray
from roombots.model.kinematics import CONNECTOR2SUB, CONNECTOR_SUBMODULE, submodule_poses
from roombots.model.motion import simulate_moves

if TYPE_CHECKING:
    from roombots.clouds.api import Attachment, Cloud, CloudSettings

# Element whose centre joint j's axis passes through (the first element it moves or its own).
_JOINT_AXIS_ELEMENT = np.array([0, 1, 1, 2, 3, 3])
_JOINT_AXIS_ELEMENT_NB = _JOINT_AXIS_ELEMENT.copy()
# First submodule moved by joint j.
_JOINT_FIRST_SUB = np.array([1, 2, 3, 5, 6, 7])
GRID_HALF = 8
"""Half size of the scratch grid of the kernel (boxes); a cloud beyond it is an error."""
GJK_EPS = 1e-5
"""Distance accuracy of GJK (m)."""
GJK_REL = 0.05
"""Relative accuracy of GJK: a lower bound within 5 % of the distance is enough to prune."""
MAX_DEPTH = 40
KERNEL_VERSION = 3
"""Bumped whenever the kernel's results may change: part of the database hash."""


def lever_arms(body_sub: np.ndarray, body_radius: np.ndarray) -> FloatArray:
    """Upper bound (m) on the distance of any point of each body from joint j's axis.

    Args:
        body_sub: submodule (0..7) each body is fixed to, shape (B,).
        body_radius: radius of each body about its submodule's element centre, shape (B,).

    Returns:
        shape (6, B); 0 where joint j does not move the body.
    """
    out = np.zeros((6, len(body_sub)))
    for j in range(6):
        for b, sub in enumerate(body_sub):
            if sub >= _JOINT_FIRST_SUB[j]:
                steps = abs(int(model.SUBMODULE_ELEMENT[sub]) - int(_JOINT_AXIS_ELEMENT[j]))
                out[j, b] = steps * BOX + body_radius[b]
    return out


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


# ---------------------------------------------------------------------------------------------
# numba kernels (scalar code: no temporary arrays in the hot loops)
# ---------------------------------------------------------------------------------------------

_N = model.DIAGONAL.copy()
_KN = np.array([[0.0, -_N[2], _N[1]], [_N[2], 0.0, -_N[0]], [-_N[1], _N[0], 0.0]])
_KN2 = _KN @ _KN
_ROOT = model.ROOT_ELEMENT2ROOT.copy()
_ZERO3 = np.zeros((3, 3))
# Half-element planes for body types 0 (lower) and 1 (upper): (2, 4, 4), rows (m, a).
_PLANES = np.stack([model.LOWER_HALF_PLANES, model.UPPER_HALF_PLANES])
_INNER = 0.03
"""Distance along ∓n of a point surely inside a half element (m)."""


@nb.njit(cache=True, **NO_NRT, inline="always")
def _copy_rows(src: np.ndarray, dst: np.ndarray) -> None:
    """dst[:, :] = src[:, :] for arrays of shape (n, 3), without a temporary."""
    for i in range(src.shape[0]):
        for c in range(3):
            dst[i, c] = src[i, c]


@nb.njit(cache=True, **NO_NRT, inline="always")
def _copy_mats(src: np.ndarray, dst: np.ndarray) -> None:
    """dst[:, :, :] = src[:, :, :] for arrays of shape (n, 3, 3), without a temporary."""
    for i in range(src.shape[0]):
        for r in range(3):
            for c in range(3):
                dst[i, r, c] = src[i, r, c]


@nb.njit(cache=True, **NO_NRT)
def _rot_diag(theta: float, out: np.ndarray) -> None:
    s = math.sin(theta)
    c = 1.0 - math.cos(theta)
    for i in range(3):
        for j in range(3):
            out[i, j] = (1.0 if i == j else 0.0) + s * _KN[i, j] + c * _KN2[i, j]


@nb.njit(cache=True, **NO_NRT)
def _rot_x(theta: float, out: np.ndarray) -> None:
    c = math.cos(theta)
    s = math.sin(theta)
    _copy_rows(_ZERO3, out)
    out[0, 0] = 1.0
    out[1, 1] = c
    out[1, 2] = -s
    out[2, 1] = s
    out[2, 2] = c


@nb.njit(cache=True, **NO_NRT)
def _matmul(a: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    for i in range(3):
        for j in range(3):
            out[i, j] = a[i, 0] * b[0, j] + a[i, 1] * b[1, j] + a[i, 2] * b[2, j]


@nb.njit(cache=True, **NO_NRT)
def _fk(q: np.ndarray, roll: float, rot: np.ndarray, cen: np.ndarray, ws: np.ndarray) -> None:
    """Submodule rotations (8,3,3) and centres (8,3) of one joint vector (the model chain).

    ``ws`` is a (3, 3, 3) workspace."""
    r = ws[0]
    tmp = ws[1]
    step = ws[2]
    _copy_rows(_ROOT, r)
    c0 = 0.0
    c1 = 0.0
    c2 = 0.0
    for m in range(2):
        k = 4 * m
        _copy_rows(r, rot[k])
        cen[k, 0] = c0
        cen[k, 1] = c1
        cen[k, 2] = c2
        _rot_diag(q[3 * m], step)
        _matmul(r, step, tmp)
        _copy_rows(tmp, r)
        _copy_rows(r, rot[k + 1])
        cen[k + 1, 0] = c0
        cen[k + 1, 1] = c1
        cen[k + 1, 2] = c2
        c0 += BOX * r[0, 0]
        c1 += BOX * r[1, 0]
        c2 += BOX * r[2, 0]
        _rot_x(q[3 * m + 1], step)
        _matmul(r, step, tmp)
        _copy_rows(tmp, r)
        _copy_rows(r, rot[k + 2])
        cen[k + 2, 0] = c0
        cen[k + 2, 1] = c1
        cen[k + 2, 2] = c2
        _rot_diag(q[3 * m + 2], step)
        _matmul(r, step, tmp)
        _copy_rows(tmp, r)
        _copy_rows(r, rot[k + 3])
        cen[k + 3, 0] = c0
        cen[k + 3, 1] = c1
        cen[k + 3, 2] = c2
        if m == 0:
            c0 += BOX * r[0, 0]
            c1 += BOX * r[1, 0]
            c2 += BOX * r[2, 0]
            _rot_x(roll, step)
            _matmul(r, step, tmp)
            _copy_rows(tmp, r)


@nb.njit(cache=True, **NO_NRT)
def _body_pose(
    sub_rot: np.ndarray, sub_cen: np.ndarray, body_sub: np.ndarray, body_rot: np.ndarray,
    body_off: np.ndarray, rot_out: np.ndarray, cen_out: np.ndarray,
) -> None:
    """Poses of all bodies (B,3,3), (B,3) from the submodule poses (8,3,3), (8,3)."""
    for b in range(body_sub.shape[0]):
        s = body_sub[b]
        _matmul(sub_rot[s], body_rot[b], rot_out[b])
        for i in range(3):
            cen_out[b, i] = sub_cen[s, i] + (sub_rot[s, i, 0] * body_off[b, 0]
                                             + sub_rot[s, i, 1] * body_off[b, 1]
                                             + sub_rot[s, i, 2] * body_off[b, 2])


@nb.njit(cache=True, inline="always")
def _support(
    btype: int, rot: np.ndarray, cen: np.ndarray, half: np.ndarray, ero: float,
    dx: float, dy: float, dz: float,
) -> tuple[float, float, float]:
    """Support point of a body in root-frame direction d (the point maximising d·p).

    btype 0/1: lower/upper half element (ball minus 4 disjoint caps) eroded by ``ero``;
    btype 2: oriented box of half extents ``half``."""
    l0 = rot[0, 0] * dx + rot[1, 0] * dy + rot[2, 0] * dz
    l1 = rot[0, 1] * dx + rot[1, 1] * dy + rot[2, 1] * dz
    l2 = rot[0, 2] * dx + rot[1, 2] * dy + rot[2, 2] * dz
    p0 = 0.0
    p1 = 0.0
    p2 = 0.0
    if btype == 2:
        p0 = half[0] if l0 >= 0.0 else -half[0]
        p1 = half[1] if l1 >= 0.0 else -half[1]
        p2 = half[2] if l2 >= 0.0 else -half[2]
    else:
        nrm = math.sqrt(l0 * l0 + l1 * l1 + l2 * l2)
        if nrm > 0.0:
            u0 = l0 / nrm
            u1 = l1 / nrm
            u2 = l2 / nrm
            r = BALL_RADIUS - ero
            p0 = r * u0
            p1 = r * u1
            p2 = r * u2
            for i in range(4):
                m0 = _PLANES[btype, i, 0]
                m1 = _PLANES[btype, i, 1]
                m2 = _PLANES[btype, i, 2]
                a = _PLANES[btype, i, 3] - ero
                mu = m0 * u0 + m1 * u1 + m2 * u2
                if r * mu > a:
                    w0 = u0 - mu * m0
                    w1 = u1 - mu * m1
                    w2 = u2 - mu * m2
                    wn = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
                    p0 = a * m0
                    p1 = a * m1
                    p2 = a * m2
                    if wn > 1e-12:
                        rho = math.sqrt(max(r * r - a * a, 0.0)) / wn
                        p0 += rho * w0
                        p1 += rho * w1
                        p2 += rho * w2
                    break
    return (cen[0] + rot[0, 0] * p0 + rot[0, 1] * p1 + rot[0, 2] * p2,
            cen[1] + rot[1, 0] * p0 + rot[1, 1] * p1 + rot[1, 2] * p2,
            cen[2] + rot[2, 0] * p0 + rot[2, 1] * p1 + rot[2, 2] * p2)


@nb.njit(cache=True, inline="always")
def _closest_triangle(
    ax: float, ay: float, az: float, bx: float, by: float, bz: float,
    cx: float, cy: float, cz: float,
) -> tuple[int, float, float, float]:
    """Closest point of triangle abc to the origin and the mask of the vertices kept
    (Ericson, Real-Time Collision Detection, 5.1.5)."""
    abx = bx - ax
    aby = by - ay
    abz = bz - az
    acx = cx - ax
    acy = cy - ay
    acz = cz - az
    d1 = -(abx * ax + aby * ay + abz * az)
    d2 = -(acx * ax + acy * ay + acz * az)
    if d1 <= 0.0 and d2 <= 0.0:
        return 1, ax, ay, az
    d3 = -(abx * bx + aby * by + abz * bz)
    d4 = -(acx * bx + acy * by + acz * bz)
    if d3 >= 0.0 and d4 <= d3:
        return 2, bx, by, bz
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        v = d1 / (d1 - d3)
        return 3, ax + v * abx, ay + v * aby, az + v * abz
    d5 = -(abx * cx + aby * cy + abz * cz)
    d6 = -(acx * cx + acy * cy + acz * cz)
    if d6 >= 0.0 and d5 <= d6:
        return 4, cx, cy, cz
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        w = d2 / (d2 - d6)
        return 5, ax + w * acx, ay + w * acy, az + w * acz
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return 6, bx + w * (cx - bx), by + w * (cy - by), bz + w * (cz - bz)
    denom = 1.0 / (va + vb + vc)
    v = vb * denom
    w = vc * denom
    return 7, ax + abx * v + acx * w, ay + aby * v + acy * w, az + abz * v + acz * w


@nb.njit(cache=True, inline="always")
def _outside(wk: np.ndarray, i0: int, i1: int, i2: int, i3: int) -> bool:
    """Whether the origin lies beyond face (i0, i1, i2) of the tetrahedron, away from i3."""
    ax, ay, az = wk[i0, 0], wk[i0, 1], wk[i0, 2]
    ux, uy, uz = wk[i1, 0] - ax, wk[i1, 1] - ay, wk[i1, 2] - az
    vx, vy, vz = wk[i2, 0] - ax, wk[i2, 1] - ay, wk[i2, 2] - az
    nx = uy * vz - uz * vy
    ny = uz * vx - ux * vz
    nz = ux * vy - uy * vx
    sp = -(nx * ax + ny * ay + nz * az)
    sd = nx * (wk[i3, 0] - ax) + ny * (wk[i3, 1] - ay) + nz * (wk[i3, 2] - az)
    if abs(sd) < 1e-20:
        return True
    return sp * sd < 0.0


@nb.njit(cache=True, **NO_NRT)
def _reduce(wk: np.ndarray, n: int, keep: np.ndarray) -> tuple[int, float, float, float]:
    """Closest point of conv(wk[:n]) to the origin; compacts wk to the vertices needed.

    Returns (new count, v); count 0 means the origin is inside the tetrahedron."""
    if n == 1:
        return 1, wk[0, 0], wk[0, 1], wk[0, 2]
    if n == 2:
        ax, ay, az = wk[0, 0], wk[0, 1], wk[0, 2]
        abx, aby, abz = wk[1, 0] - ax, wk[1, 1] - ay, wk[1, 2] - az
        den = abx * abx + aby * aby + abz * abz
        t = -(ax * abx + ay * aby + az * abz) / den if den > 0.0 else 0.0
        if t <= 0.0:
            return 1, ax, ay, az
        if t >= 1.0:
            wk[0, 0] = wk[1, 0]
            wk[0, 1] = wk[1, 1]
            wk[0, 2] = wk[1, 2]
            return 1, wk[0, 0], wk[0, 1], wk[0, 2]
        return 2, ax + t * abx, ay + t * aby, az + t * abz
    if n == 3:
        mask, vx, vy, vz = _closest_triangle(
            wk[0, 0], wk[0, 1], wk[0, 2], wk[1, 0], wk[1, 1], wk[1, 2],
            wk[2, 0], wk[2, 1], wk[2, 2])
        k = 0
        for i in range(3):
            if mask & (1 << i):
                keep[k] = i
                k += 1
        for i in range(k):
            for c in range(3):
                wk[4 + i, c] = wk[keep[i], c]
        for i in range(k):
            for c in range(3):
                wk[i, c] = wk[4 + i, c]
        return k, vx, vy, vz
    best = 1e300
    best_mask = 0
    bf = -1
    bx = 0.0
    by = 0.0
    bz = 0.0
    for f in range(4):
        if f == 0:
            i0, i1, i2, i3 = 0, 1, 2, 3
        elif f == 1:
            i0, i1, i2, i3 = 0, 2, 3, 1
        elif f == 2:
            i0, i1, i2, i3 = 0, 3, 1, 2
        else:
            i0, i1, i2, i3 = 1, 3, 2, 0
        if _outside(wk, i0, i1, i2, i3):
            mask, vx, vy, vz = _closest_triangle(
                wk[i0, 0], wk[i0, 1], wk[i0, 2], wk[i1, 0], wk[i1, 1], wk[i1, 2],
                wk[i2, 0], wk[i2, 1], wk[i2, 2])
            dd = vx * vx + vy * vy + vz * vz
            if dd < best:
                best = dd
                best_mask = mask
                bf = f
                bx, by, bz = vx, vy, vz
    if bf < 0:
        return 0, 0.0, 0.0, 0.0
    if bf == 0:
        i0, i1, i2 = 0, 1, 2
    elif bf == 1:
        i0, i1, i2 = 0, 2, 3
    elif bf == 2:
        i0, i1, i2 = 0, 3, 1
    else:
        i0, i1, i2 = 1, 3, 2
    k = 0
    for i in range(3):
        if best_mask & (1 << i):
            keep[k] = i0 if i == 0 else (i1 if i == 1 else i2)
            k += 1
    for i in range(k):
        for c in range(3):
            wk[4 + i, c] = wk[keep[i], c]
    for i in range(k):
        for c in range(3):
            wk[i, c] = wk[4 + i, c]
    return k, bx, by, bz


@nb.njit(cache=True, **NO_NRT)
def _gjk(
    type_a: int, rot_a: np.ndarray, cen_a: np.ndarray, half_a: np.ndarray, ero_a: float,
    box_b: bool, lo: np.ndarray, hi: np.ndarray,
    type_b: int, rot_b: np.ndarray, cen_b: np.ndarray, half_b: np.ndarray, ero_b: float,
    far: float, wk: np.ndarray, keep: np.ndarray,
) -> tuple[float, float]:
    """Distance bounds (lower, upper) between body a and either the AABB [lo, hi] (``box_b``)
    or body b; stops once the lower bound exceeds ``far``. (0, 0): they intersect.

    ``wk`` is a (8, 3) and ``keep`` a (4,) integer workspace."""
    # warm start: wk[7] holds the separating direction of the previous call on the same
    # pair (a neighbouring time), zero for none
    dx = wk[7, 0]
    dy = wk[7, 1]
    dz = wk[7, 2]
    if dx * dx + dy * dy + dz * dz < 1e-24:
        if box_b:
            dx = 0.5 * (lo[0] + hi[0]) - cen_a[0]
            dy = 0.5 * (lo[1] + hi[1]) - cen_a[1]
            dz = 0.5 * (lo[2] + hi[2]) - cen_a[2]
        else:
            dx = cen_b[0] - cen_a[0]
            dy = cen_b[1] - cen_a[1]
            dz = cen_b[2] - cen_a[2]
    if dx * dx + dy * dy + dz * dz < 1e-24:
        dx = 1.0
    ax, ay, az = _support(type_a, rot_a, cen_a, half_a, ero_a, dx, dy, dz)
    if box_b:
        bx = hi[0] if -dx >= 0.0 else lo[0]
        by = hi[1] if -dy >= 0.0 else lo[1]
        bz = hi[2] if -dz >= 0.0 else lo[2]
    else:
        bx, by, bz = _support(type_b, rot_b, cen_b, half_b, ero_b, -dx, -dy, -dz)
    vx = ax - bx
    vy = ay - by
    vz = az - bz
    n = 0
    lower = 0.0
    for _ in range(64):
        vv = vx * vx + vy * vy + vz * vz
        if vv < 1e-24:
            return 0.0, 0.0
        vn = math.sqrt(vv)
        ax, ay, az = _support(type_a, rot_a, cen_a, half_a, ero_a, -vx, -vy, -vz)
        if box_b:
            bx = hi[0] if vx >= 0.0 else lo[0]
            by = hi[1] if vy >= 0.0 else lo[1]
            bz = hi[2] if vz >= 0.0 else lo[2]
        else:
            bx, by, bz = _support(type_b, rot_b, cen_b, half_b, ero_b, vx, vy, vz)
        wx = ax - bx
        wy = ay - by
        wz = az - bz
        lb = (vx * wx + vy * wy + vz * wz) / vn
        if lb > lower:
            lower = lb
        if lower > far or vn - lower <= max(GJK_EPS, GJK_REL * vn):
            wk[7, 0] = -vx
            wk[7, 1] = -vy
            wk[7, 2] = -vz
            return lower, vn
        for i in range(n):
            if abs(wk[i, 0] - wx) + abs(wk[i, 1] - wy) + abs(wk[i, 2] - wz) < 1e-15:
                wk[7, 0] = -vx
                wk[7, 1] = -vy
                wk[7, 2] = -vz
                return lower, vn
        wk[n, 0] = wx
        wk[n, 1] = wy
        wk[n, 2] = wz
        n, vx, vy, vz = _reduce(wk, n + 1, keep)
        if n == 0:
            return 0.0, 0.0
    wk[7, 0] = -vx
    wk[7, 1] = -vy
    wk[7, 2] = -vz
    return lower, math.sqrt(vx * vx + vy * vy + vz * vz)


@nb.njit(cache=True, **NO_NRT)
def _interp(q: np.ndarray, tau: float, out: np.ndarray) -> None:
    """Joint vector at fractional sample index tau (linear between samples)."""
    i = math.floor(tau)
    last = q.shape[0] - 1
    if i >= last:
        for j in range(6):
            out[j] = q[last, j]
        return
    f = tau - i
    for j in range(6):
        out[j] = q[i, j] + f * (q[i + 1, j] - q[i, j])


@nb.njit(cache=True, **NO_NRT)
def _delta(cum: np.ndarray, lint: np.ndarray, b: int, ta: float, tb: float,
           trav: np.ndarray) -> float:
    """Bound on the path length of any point of body b between fractional sample indices.

    ``cum`` is the cumulative absolute joint travel (T, 6) and ``lint`` (levels, T-1, 6, B)
    a sparse table of the maxima over 2^level unit intervals of the bound on the distance
    of body b from each joint axis. Fills ``trav`` with the joint travel."""
    last = cum.shape[0] - 1
    ia = min(math.floor(ta), last)
    ib = min(math.floor(tb), last)
    n_int = lint.shape[1]
    i0 = min(ia, n_int - 1)
    i1 = max(i0, min(math.ceil(tb) - 1, n_int - 1))
    span = i1 - i0 + 1
    level = 0
    while (2 << level) <= span:
        level += 1
    i1b = i1 - (1 << level) + 1
    out = 0.0
    for j in range(6):
        ca = cum[ia, j]
        if ia < last:
            ca += (ta - ia) * (cum[ia + 1, j] - cum[ia, j])
        cb = cum[ib, j]
        if ib < last:
            cb += (tb - ib) * (cum[ib + 1, j] - cum[ib, j])
        trav[j] = cb - ca
        if trav[j] > 0.0:
            out += trav[j] * max(lint[level, i0, j, b], lint[level, i1b, j, b])
    return out


@nb.njit(cache=True, **NO_NRT)
def _lever_range(lint: np.ndarray, ta: float, tb: float, out: np.ndarray) -> None:
    """Maxima (6, B) of the interval lever bounds over the unit intervals of [ta, tb]."""
    n_int = lint.shape[1]
    i0 = min(math.floor(ta), n_int - 1)
    i1 = max(i0, min(math.ceil(tb) - 1, n_int - 1))
    span = i1 - i0 + 1
    level = 0
    while (2 << level) <= span:
        level += 1
    i1b = i1 - (1 << level) + 1
    for j in range(out.shape[0]):
        for b in range(out.shape[1]):
            out[j, b] = max(lint[level, i0, j, b], lint[level, i1b, j, b])


@nb.njit(cache=True)
def _interval_levers(
    q: np.ndarray, srot_s: np.ndarray, scen_s: np.ndarray, body_sub: np.ndarray,
    lever: np.ndarray,
) -> np.ndarray:
    """Distance bounds of each body from each joint axis over each unit interval, as a sparse
    table (levels, T-1, 6, B) of maxima over 2^level intervals (level 0: single intervals).

    At a sample: distance of the body's element centre from the axis line plus the body's
    radius; over an interval the distance changes by at most the body's motion relative
    to the joint (joints after it), so the bound is the mean of the two ends plus half of
    that motion, and never more than the worst case ``lever``."""
    t_count = q.shape[0]
    n_bodies = body_sub.shape[0]
    n_int = max(t_count - 1, 1)
    lt = np.zeros((t_count, 6, n_bodies))
    axis = np.empty((6, 3))
    for t in range(t_count):
        _joint_axes(srot_s[t], axis)
        for j in range(6):
            e = _JOINT_AXIS_ELEMENT_NB[j]
            ax0 = scen_s[t, 2 * e, 0]
            ax1 = scen_s[t, 2 * e, 1]
            ax2 = scen_s[t, 2 * e, 2]
            for b in range(n_bodies):
                if lever[j, b] <= 0.0:
                    continue
                s = body_sub[b]
                d0 = scen_s[t, s, 0] - ax0
                d1 = scen_s[t, s, 1] - ax1
                d2 = scen_s[t, s, 2] - ax2
                c0 = d1 * axis[j, 2] - d2 * axis[j, 1]
                c1 = d2 * axis[j, 0] - d0 * axis[j, 2]
                c2 = d0 * axis[j, 1] - d1 * axis[j, 0]
                lt[t, j, b] = math.sqrt(c0 * c0 + c1 * c1 + c2 * c2) + lever[6, b]
    lint = np.empty((n_int, 6, n_bodies))
    for i in range(n_int):
        i2 = min(i + 1, t_count - 1)
        for b in range(n_bodies):
            for j in range(6):
                if lever[j, b] <= 0.0:
                    lint[i, j, b] = 0.0
                    continue
                rel = 0.0
                for jj in range(j + 1, 6):
                    if lever[jj, b] > 0.0:
                        rel += abs(q[i2, jj] - q[i, jj]) * lever[jj, b]
                lint[i, j, b] = min(lever[j, b], 0.5 * (lt[i, j, b] + lt[i2, j, b] + rel))
    levels = 1
    while (1 << levels) <= n_int:
        levels += 1
    table = np.zeros((levels, n_int, 6, n_bodies))
    table[0] = lint
    for lv in range(1, levels):
        w = 1 << (lv - 1)
        for i in range(n_int):
            i2 = min(i + w, n_int - 1)
            for j in range(6):
                for b in range(n_bodies):
                    table[lv, i, j, b] = max(table[lv - 1, i, j, b], table[lv - 1, i2, j, b])
    return table


@nb.njit(cache=True, **NO_NRT)
def _joint_axes(rot: np.ndarray, axis: np.ndarray) -> None:
    """Root-frame unit axes (6, 3) of the joints from the submodule rotations (8, 3, 3)."""
    inv = 1.0 / math.sqrt(3.0)
    for a in range(3):
        axis[0, a] = (rot[0, a, 0] + rot[0, a, 1] + rot[0, a, 2]) * inv
        axis[1, a] = rot[1, a, 0]
        axis[2, a] = (rot[2, a, 0] + rot[2, a, 1] + rot[2, a, 2]) * inv
        axis[3, a] = (rot[4, a, 0] + rot[4, a, 1] + rot[4, a, 2]) * inv
        axis[4, a] = rot[5, a, 0]
        axis[5, a] = (rot[6, a, 0] + rot[6, a, 1] + rot[6, a, 2]) * inv


@nb.njit(cache=True, **NO_NRT)
def _pose_body(
    q: np.ndarray, tau: float, roll: float, brot: np.ndarray, bcen: np.ndarray,
    body_sub: np.ndarray, body_rot: np.ndarray, body_off: np.ndarray,
    qtmp: np.ndarray, srot: np.ndarray, scen: np.ndarray, ws: np.ndarray,
    rot_out: np.ndarray, cen_out: np.ndarray,
) -> None:
    """Poses of all bodies at fractional sample index tau (cached at integer samples)."""
    i = math.floor(tau)
    if tau == i:
        _copy_mats(brot[i], rot_out)
        _copy_rows(bcen[i], cen_out)
        return
    _interp(q, tau, qtmp)
    _fk(qtmp, roll, srot, scen, ws)
    _body_pose(srot, scen, body_sub, body_rot, body_off, rot_out, cen_out)


@nb.njit(cache=True, **NO_NRT)
def _box_distance(
    b: int, btype: int, rot: np.ndarray, cen: np.ndarray, sub_centre_x: float,
    sub_centre_y: float, sub_centre_z: float, radius: float, half: np.ndarray,
    lo: np.ndarray, hi: np.ndarray, far: float, wk: np.ndarray, keep: np.ndarray,
) -> float:
    """Lower bound on the distance from body b (pose rot (3,3), cen (3,)) to box [lo, hi];
    0 when the body enters it. Cheap tests first: the bounding ball about the element
    centre, then a point surely inside the body."""
    ex = max(lo[0] - sub_centre_x, 0.0, sub_centre_x - hi[0])
    ey = max(lo[1] - sub_centre_y, 0.0, sub_centre_y - hi[1])
    ez = max(lo[2] - sub_centre_z, 0.0, sub_centre_z - hi[2])
    ball = math.sqrt(ex * ex + ey * ey + ez * ez) - radius
    if ball > far:
        return ball
    if btype == 2:
        px, py, pz = cen[0], cen[1], cen[2]
    else:
        s = -_INNER if btype == 0 else _INNER
        k = s / math.sqrt(3.0)
        px = cen[0] + k * (rot[0, 0] + rot[0, 1] + rot[0, 2])
        py = cen[1] + k * (rot[1, 0] + rot[1, 1] + rot[1, 2])
        pz = cen[2] + k * (rot[2, 0] + rot[2, 1] + rot[2, 2])
    if lo[0] < px < hi[0] and lo[1] < py < hi[1] and lo[2] < pz < hi[2]:
        return 0.0
    if btype != 2:
        # the body lies inside each of its four cap planes: a box wholly beyond one is
        # at least that far away
        best = ball
        for i in range(4):
            m0 = _PLANES[btype, i, 0]
            m1 = _PLANES[btype, i, 1]
            m2 = _PLANES[btype, i, 2]
            n0 = rot[0, 0] * m0 + rot[0, 1] * m1 + rot[0, 2] * m2
            n1 = rot[1, 0] * m0 + rot[1, 1] * m1 + rot[1, 2] * m2
            n2 = rot[2, 0] * m0 + rot[2, 1] * m1 + rot[2, 2] * m2
            off = _PLANES[btype, i, 3] + n0 * cen[0] + n1 * cen[1] + n2 * cen[2]
            near = (min(n0 * lo[0], n0 * hi[0]) + min(n1 * lo[1], n1 * hi[1])
                    + min(n2 * lo[2], n2 * hi[2]))
            if near - off > best:
                best = near - off
        if best > 0.5 * far:
            # enough to clear an interval whose other end is as far (the caller's test is
            # d(start) + d(end) > δ, and ``far`` is about δ)
            return best
        # exact shortcuts through the point q of the box nearest the element centre: if q
        # is in the solid, the solid meets the box; if the ball's point nearest the box
        # lies in the solid, the solid's distance is the ball's
        dxq = min(max(cen[0], lo[0]), hi[0]) - cen[0]
        dyq = min(max(cen[1], lo[1]), hi[1]) - cen[1]
        dzq = min(max(cen[2], lo[2]), hi[2]) - cen[2]
        dq = math.sqrt(dxq * dxq + dyq * dyq + dzq * dzq)
        f = BALL_RADIUS / dq if dq > BALL_RADIUS else 1.0
        px = f * dxq
        py = f * dyq
        pz = f * dzq
        in_solid = True
        for i in range(4):
            m0 = _PLANES[btype, i, 0]
            m1 = _PLANES[btype, i, 1]
            m2 = _PLANES[btype, i, 2]
            n0 = rot[0, 0] * m0 + rot[0, 1] * m1 + rot[0, 2] * m2
            n1 = rot[1, 0] * m0 + rot[1, 1] * m1 + rot[1, 2] * m2
            n2 = rot[2, 0] * m0 + rot[2, 1] * m1 + rot[2, 2] * m2
            if n0 * px + n1 * py + n2 * pz > _PLANES[btype, i, 3] - 1e-12:
                in_solid = False
                break
        if in_solid:
            return dq - BALL_RADIUS if dq > BALL_RADIUS else 0.0
    lower, upper = _gjk(btype, rot, cen, half, 0.0, True, lo, hi, 0, rot, cen, half, 0.0,
                        far, wk, keep)
    if upper <= 0.0:
        return 0.0
    return max(lower, ball, 0.0) if lower > 0.0 else max(ball, 1e-300)


@nb.njit(cache=True, **NO_NRT)
def _axis_bound(
    rot_sub: np.ndarray, trav: np.ndarray, lever: np.ndarray, b: int, dax: np.ndarray,
) -> None:
    """Per-axis (root frame) bound on the motion of body b over an interval (a joint moves nothing
    along its own axis; the axis itself turns by at most the proximal joints' travel)."""
    inv = 1.0 / math.sqrt(3.0)
    dax[0] = 0.0
    dax[1] = 0.0
    dax[2] = 0.0
    prox = 0.0
    for j in range(6):
        if lever[j, b] > 0.0 and trav[j] > 0.0:
            for a in range(3):
                if j == 0:
                    u = (rot_sub[0, a, 0] + rot_sub[0, a, 1] + rot_sub[0, a, 2]) * inv
                elif j == 1:
                    u = rot_sub[1, a, 0]
                elif j == 2:
                    u = (rot_sub[2, a, 0] + rot_sub[2, a, 1] + rot_sub[2, a, 2]) * inv
                elif j == 3:
                    u = (rot_sub[4, a, 0] + rot_sub[4, a, 1] + rot_sub[4, a, 2]) * inv
                elif j == 4:
                    u = rot_sub[5, a, 0]
                else:
                    u = (rot_sub[6, a, 0] + rot_sub[6, a, 1] + rot_sub[6, a, 2]) * inv
                sn = math.sqrt(max(0.0, 1.0 - u * u)) + prox
                dax[a] += trav[j] * lever[j, b] * min(1.0, sn)
        prox += trav[j]


@nb.njit(cache=True, **NO_NRT)
def _twist_parts(
    q: np.ndarray, ta: float, tb: float, srot: np.ndarray, scen: np.ndarray, b: int,
    sub: int, lev: np.ndarray, wk: np.ndarray,
) -> tuple[float, float, float, float, float, float, float]:
    """Body b's motion over [ta, tb] inside one servo step, to first order at the pose
    (srot, scen) of one end: displacement of its element centre V (3) and rotation
    vector W (3) over the whole interval, and a bound ``second`` on how far any point's
    displacement departs from V + W × ρ (the twist changes as the axes turn — proximal
    travel times the lever — and as the lever arms change — travel of the joints in
    between). ``lev`` (6, B) bounds the distance of the body from each joint axis; ``wk``
    (8, 3) is scratch for the axes."""
    i = min(math.floor(ta), q.shape[0] - 2)
    if i < 0:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    f = tb - ta
    _joint_axes(srot, wk)
    cx = scen[sub, 0]
    cy = scen[sub, 1]
    cz = scen[sub, 2]
    wx = 0.0
    wy = 0.0
    wz = 0.0
    vx = 0.0
    vy = 0.0
    vz = 0.0
    second = 0.0
    prox = 0.0
    for j in range(6):
        dq = (q[i + 1, j] - q[i, j]) * f
        if lev[j, b] > 0.0 and dq != 0.0:
            e = _JOINT_AXIS_ELEMENT_NB[j]
            rx = cx - scen[2 * e, 0]
            ry = cy - scen[2 * e, 1]
            rz = cz - scen[2 * e, 2]
            ux = wk[j, 0]
            uy = wk[j, 1]
            uz = wk[j, 2]
            wx += dq * ux
            wy += dq * uy
            wz += dq * uz
            vx += dq * (uy * rz - uz * ry)
            vy += dq * (uz * rx - ux * rz)
            vz += dq * (ux * ry - uy * rx)
            tail = 0.0
            for jj in range(j, 6):
                if lev[jj, b] > 0.0:
                    tail += abs((q[i + 1, jj] - q[i, jj]) * f) * lev[jj, b]
            second += abs(dq) * (2.0 * prox * lev[j, b] + tail)
        prox += abs(dq)
    return vx, vy, vz, wx, wy, wz, second


@nb.njit(cache=True, **NO_NRT)
def _delta_twist(
    q: np.ndarray, ta: float, tb: float, srot: np.ndarray, scen: np.ndarray, b: int,
    sub: int, radius: float, lev: np.ndarray, wk: np.ndarray,
) -> float:
    """Bound on the path length of any point of body b over [ta, tb] inside one servo step:
    |V| + |W|·radius + second (see :func:`_twist_parts`)."""
    vx, vy, vz, wx, wy, wz, second = _twist_parts(q, ta, tb, srot, scen, b, sub, lev, wk)
    return (math.sqrt(vx * vx + vy * vy + vz * vz)
            + math.sqrt(wx * wx + wy * wy + wz * wz) * radius + second)


@nb.njit(cache=True, **NO_NRT)
def _delta_fast(dcum: np.ndarray, b: int, ta: float, tb: float) -> float:
    """Bound on the path length of any point of body b between fractional sample indices,
    from the cumulative per-step bounds ``dcum`` (T, B) (linear inside a step: the twist
    bound of a part of a step is at most that fraction of the step's)."""
    last = dcum.shape[0] - 1
    ia = min(math.floor(ta), last)
    ib = min(math.floor(tb), last)
    va = dcum[ia, b]
    if ia < last:
        va += (ta - ia) * (dcum[ia + 1, b] - dcum[ia, b])
    vb = dcum[ib, b]
    if ib < last:
        vb += (tb - ib) * (dcum[ib + 1, b] - dcum[ib, b])
    return vb - va


@nb.njit(cache=True)
def _step_bounds(
    q: np.ndarray, cum: np.ndarray, lint: np.ndarray, srot_s: np.ndarray, scen_s: np.ndarray,
    body_sub: np.ndarray, lever: np.ndarray,
) -> np.ndarray:
    """Cumulative bounds (T, B) on the path length of each body: per servo step the smaller
    of the lever bound and the twist bound at the step's start."""
    t_count = q.shape[0]
    n_bodies = body_sub.shape[0]
    out = np.zeros((t_count, n_bodies))
    trav = np.empty(6)
    wk = np.empty((8, 3))
    for i in range(t_count - 1):
        for b in range(n_bodies):
            crude = _delta(cum, lint, b, float(i), float(i + 1), trav)
            tight = _delta_twist(q, float(i), float(i + 1), srot_s[i], scen_s[i], b,
                                 body_sub[b], lever[6, b], lint[0, i], wk)
            out[i + 1, b] = out[i, b] + min(crude, tight)
    return out


@nb.njit(cache=True, **NO_NRT)
def _decide_run(
    q: np.ndarray, cum: np.ndarray, roll: float, brot: np.ndarray, bcen: np.ndarray,
    srot_s: np.ndarray, scen_s: np.ndarray,
    b: int, body_type: np.ndarray, body_sub: np.ndarray, body_rot: np.ndarray,
    body_off: np.ndarray, body_half: np.ndarray, lever: np.ndarray, lint: np.ndarray,
    dcum: np.ndarray, t_start: int, t_end: int, bi: int, bj: int, bk: int, shrink: float,
    margin: float,
    trav: np.ndarray, qtmp: np.ndarray, srot: np.ndarray, scen: np.ndarray, ws: np.ndarray,
    rot_a: np.ndarray, cen_a: np.ndarray, lo: np.ndarray, hi: np.ndarray, lo2: np.ndarray,
    hi2: np.ndarray, dax: np.ndarray, wk: np.ndarray, keep: np.ndarray, dist: np.ndarray,
    stack_a: np.ndarray, stack_b: np.ndarray, stack_da: np.ndarray, stack_db: np.ndarray,
    stack_d: np.ndarray, st_srot: np.ndarray, st_scen: np.ndarray, st_brot: np.ndarray,
    st_bcen: np.ndarray,
) -> tuple[bool, int]:
    """Whether body b enters box (bi, bj, bk) (shrunk by ``shrink``) during samples
    [t_start, t_end], by bisection in time; also returns the number of distance
    evaluations. An interval [ta, tb] is cleared when d(ta) + d(tb) > δ(ta, tb)."""
    btype = body_type[b]
    sub = body_sub[b]
    radius = lever[6, b]
    half = body_half[b]
    hb = 0.5 * BOX - shrink
    lo[0] = bi * BOX - hb
    lo[1] = bj * BOX - hb
    lo[2] = bk * BOX - hb
    hi[0] = bi * BOX + hb
    hi[1] = bj * BOX + hb
    hi[2] = bk * BOX + hb
    wk[7, 0] = 0.0
    wk[7, 1] = 0.0
    wk[7, 2] = 0.0
    delta = _delta_fast(dcum, b, float(t_start), float(t_end))
    da = _box_distance(b, btype, brot[t_start, b], bcen[t_start, b], scen_s[t_start, sub, 0],
                       scen_s[t_start, sub, 1], scen_s[t_start, sub, 2], radius, half, lo,
                       hi, delta, wk, keep)
    if da <= 0.0:
        return True, 1
    if t_end == t_start or delta <= 0.0:
        return False, 1
    db = _box_distance(b, btype, brot[t_end, b], bcen[t_end, b], scen_s[t_end, sub, 0],
                       scen_s[t_end, sub, 1], scen_s[t_end, sub, 2], radius, half, lo, hi,
                       delta, wk, keep)
    if db <= 0.0:
        return True, 2
    n_eval = 2
    top = 0
    stack_a[0] = float(t_start)
    stack_b[0] = float(t_end)
    stack_da[0] = da
    stack_db[0] = db
    stack_d[0] = 0
    while top >= 0:
        ta = stack_a[top]
        tb = stack_b[top]
        da = stack_da[top]
        db = stack_db[top]
        depth = stack_d[top] >> 1
        side = stack_d[top] & 1
        popped = top
        top -= 1
        delta = _delta_fast(dcum, b, ta, tb)
        if da + db > delta:
            continue
        if tb - ta > 1.0:
            tm = math.floor(0.5 * (ta + tb))
        else:
            _delta(cum, lint, b, ta, tb, trav)
            # a pose at one end of the node: cached at samples, else kept on the stack
            ref_end = not (ta == math.floor(ta)) and (tb == math.floor(tb) or side == 1)
            if ta == math.floor(ta) or tb == math.floor(tb):
                it = int(ta) if ta == math.floor(ta) else int(tb)
                _copy_mats(srot_s[it], srot)
                _copy_rows(scen_s[it], scen)
                _copy_mats(brot[it], rot_a)
                _copy_rows(bcen[it], cen_a)
            else:
                _copy_mats(st_srot[popped], srot)
                _copy_rows(st_scen[popped], scen)
                _copy_mats(st_brot[popped], rot_a)
                _copy_rows(st_bcen[popped], cen_a)
            # within one servo step the joints move linearly: bound the motion by the
            # body's twist at that end plus a second-order term
            row = lint[0, min(math.floor(ta), lint.shape[1] - 1)]
            vx, vy, vz, wx, wy, wz, second = _twist_parts(q, ta, tb, srot, scen, b, sub,
                                                          row, wk)
            tight = (math.sqrt(vx * vx + vy * vy + vz * vz)
                     + math.sqrt(wx * wx + wy * wy + wz * wz) * radius + second)
            if tight < delta:
                delta = tight
                if da + db > delta:
                    continue
            # directional certificate: along any unit direction u the body can close its
            # gap to the box by at most max_p Δp·u <= V·u + r|u×W| (+ second order); the
            # exact separation along u at this end must exceed it. u: the last separating
            # direction GJK found for this box (a nearby time), kept in wk[7]
            ux = wk[7, 0]
            uy = wk[7, 1]
            uz = wk[7, 2]
            un = math.sqrt(ux * ux + uy * uy + uz * uz)
            if un > 0.0:
                ux /= un
                uy /= un
                uz /= un
                sx, sy, sz = _support(btype, rot_a[b], cen_a[b], half, 0.0, ux, uy, uz)
                box_near = ((lo[0] if ux > 0.0 else hi[0]) * ux
                            + (lo[1] if uy > 0.0 else hi[1]) * uy
                            + (lo[2] if uz > 0.0 else hi[2]) * uz)
                sep = box_near - (sx * ux + sy * uy + sz * uz)
                lin = vx * ux + vy * uy + vz * uz
                if ref_end:
                    lin = -lin
                cx_ = uy * wz - uz * wy
                cy_ = uz * wx - ux * wz
                cz_ = ux * wy - uy * wx
                close = max(0.0, lin + radius * math.sqrt(cx_ * cx_ + cy_ * cy_ + cz_ * cz_))
                if sep > close + second:
                    continue
            # per-axis certificate (a joint moves nothing along its own axis)
            _axis_bound(srot, trav, row, b, dax)
            if min(dax[0], dax[1], dax[2]) < 0.5 * delta:
                for a in range(3):
                    lo2[a] = lo[a] - dax[a]
                    hi2[a] = hi[a] + dax[a]
                lx, _ux = _gjk(btype, rot_a[b], cen_a[b], half, 0.0, True, lo2, hi2, 0,
                               rot_a[b], cen_a[b], half, 0.0, 0.0, wk, keep)
                n_eval += 1
                if lx > 0.0:
                    continue
            if delta < 0.5 * margin or depth >= MAX_DEPTH:
                return True, n_eval
            tm = 0.5 * (ta + tb)
        fractional = tm != math.floor(tm)
        if not fractional:
            it = int(tm)
            dm = _box_distance(b, btype, brot[it, b], bcen[it, b], scen_s[it, sub, 0],
                               scen_s[it, sub, 1], scen_s[it, sub, 2], radius, half, lo, hi,
                               delta, wk, keep)
        else:
            _pose_body(q, tm, roll, brot, bcen, body_sub, body_rot, body_off, qtmp, srot,
                       scen, ws, rot_a, cen_a)
            dm = _box_distance(b, btype, rot_a[b], cen_a[b], scen[sub, 0], scen[sub, 1],
                               scen[sub, 2], radius, half, lo, hi, delta, wk, keep)
        n_eval += 1
        if dm <= 0.0:
            return True, n_eval
        # push [tm, tb] then [ta, tm] (processed first); both keep the pose at tm
        for child in range(2):
            top += 1
            stack_a[top] = tm if child == 0 else ta
            stack_b[top] = tb if child == 0 else tm
            stack_da[top] = dm if child == 0 else da
            stack_db[top] = db if child == 0 else dm
            stack_d[top] = ((depth + 1) << 1) | child
            if fractional:
                _copy_mats(srot, st_srot[top])
                _copy_rows(scen, st_scen[top])
                _copy_mats(rot_a, st_brot[top])
                _copy_rows(cen_a, st_bcen[top])
    return False, n_eval


@nb.njit(cache=True)
def _sweep_one(
    q: np.ndarray, srot_s: np.ndarray, scen_s: np.ndarray, roll: float,
    body_type: np.ndarray, body_sub: np.ndarray, body_rot: np.ndarray, body_off: np.ndarray,
    body_half: np.ndarray, lever: np.ndarray, shrink: float, margin: float,
    check_self: bool, pairs: np.ndarray,
) -> tuple[np.ndarray, int, int, int, float, int]:
    """Cloud of one move whose joint samples are q (T, 6), with the submodule poses at the
    samples srot_s (T, 8, 3, 3), scen_s (T, 8, 3).

    Returns (boxes (M, 3), evaluations, self_a, self_b, self_time_samples, error); self_a < 0
    means no self-collision, error != 0 that the cloud left the scratch grid."""
    t_count = q.shape[0]
    n_bodies = body_type.shape[0]
    g = GRID_HALF
    size = 2 * g + 1
    # body poses at the samples
    brot = np.empty((t_count, n_bodies, 3, 3))
    bcen = np.empty((t_count, n_bodies, 3))
    for t in range(t_count):
        _body_pose(srot_s[t], scen_s[t], body_sub, body_rot, body_off, brot[t], bcen[t])
    cum = np.zeros((t_count, 6))
    for t in range(1, t_count):
        for j in range(6):
            cum[t, j] = cum[t - 1, j] + abs(q[t, j] - q[t - 1, j])
    lint = _interval_levers(q, srot_s, scen_s, body_sub, lever)
    dcum = _step_bounds(q, cum, lint, srot_s, scen_s, body_sub, lever)
    trav = np.empty(6)
    qtmp = np.empty(6)
    srot = np.empty((8, 3, 3))
    scen = np.empty((8, 3))
    ws = np.empty((3, 3, 3))
    rot_a = np.empty((n_bodies, 3, 3))
    cen_a = np.empty((n_bodies, 3))
    lo = np.empty(3)
    hi = np.empty(3)
    lo2 = np.empty(3)
    hi2 = np.empty(3)
    dax = np.empty(3)
    wk = np.empty((8, 3))
    keep = np.zeros(4, dtype=np.int64)
    dist = np.empty(t_count)
    stack_a = np.empty(MAX_DEPTH + 4)
    stack_b = np.empty(MAX_DEPTH + 4)
    stack_da = np.empty(MAX_DEPTH + 4)
    stack_db = np.empty(MAX_DEPTH + 4)
    stack_d = np.empty(MAX_DEPTH + 4, dtype=np.int64)
    st_srot = np.empty((MAX_DEPTH + 4, 8, 3, 3))
    st_scen = np.empty((MAX_DEPTH + 4, 8, 3))
    st_brot = np.empty((MAX_DEPTH + 4, n_bodies, 3, 3))
    st_bcen = np.empty((MAX_DEPTH + 4, n_bodies, 3))
    inside = np.zeros((size, size, size), dtype=np.bool_)
    run_end = np.full((size, size, size), -2, dtype=np.int64)
    run_start = np.zeros((size, size, size), dtype=np.int64)
    touched = np.empty((size * size * size, 3), dtype=np.int64)
    out = np.empty((size * size * size, 3), dtype=np.int64)
    n_out = 0
    n_eval = 0
    error = 0
    intervals = max(t_count - 1, 1)
    for b in range(n_bodies):
        s = body_sub[b]
        rad = lever[6, b]
        n_touched = 0
        for t in range(intervals):
            ta = t
            tb = min(t + 1, t_count - 1)
            reach = rad + 0.5 * (dcum[tb, b] - dcum[ta, b])
            for e in range(2):
                ts = ta if e == 0 else tb
                i0 = math.floor((scen_s[ts, s, 0] - reach) / BOX + 0.5)
                i1 = math.floor((scen_s[ts, s, 0] + reach) / BOX + 0.5)
                j0 = math.floor((scen_s[ts, s, 1] - reach) / BOX + 0.5)
                j1 = math.floor((scen_s[ts, s, 1] + reach) / BOX + 0.5)
                k0 = math.floor((scen_s[ts, s, 2] - reach) / BOX + 0.5)
                k1 = math.floor((scen_s[ts, s, 2] + reach) / BOX + 0.5)
                if min(i0, j0, k0) < -g or max(i1, j1, k1) > g:
                    error = 1
                    continue
                cx = scen_s[ts, s, 0]
                cy = scen_s[ts, s, 1]
                cz = scen_s[ts, s, 2]
                for bi in range(i0, i1 + 1):
                    ex = max(abs(cx - bi * BOX) - 0.5 * BOX, 0.0)
                    for bj in range(j0, j1 + 1):
                        ey = max(abs(cy - bj * BOX) - 0.5 * BOX, 0.0)
                        for bk in range(k0, k1 + 1):
                            gi = bi + g
                            gj = bj + g
                            gk = bk + g
                            if inside[gi, gj, gk]:
                                continue
                            ez = max(abs(cz - bk * BOX) - 0.5 * BOX, 0.0)
                            if ex * ex + ey * ey + ez * ez > reach * reach:
                                continue
                            re = run_end[gi, gj, gk]
                            if re == t or re == t - 1:
                                run_end[gi, gj, gk] = t
                                continue
                            if re >= 0:
                                hit, ne = _decide_run(
                                    q, cum, roll, brot, bcen, srot_s, scen_s, b, body_type,
                                    body_sub, body_rot, body_off, body_half, lever, lint, dcum,
                                    run_start[gi, gj, gk], min(re + 1, t_count - 1),
                                    bi, bj, bk, shrink, margin,
                                    trav, qtmp, srot, scen, ws, rot_a, cen_a, lo, hi, lo2, hi2,
                                    dax, wk, keep, dist,
        stack_a, stack_b, stack_da, stack_db, stack_d, st_srot, st_scen, st_brot,
        st_bcen)
                                n_eval += ne
                                if hit:
                                    inside[gi, gj, gk] = True
                                    out[n_out, 0] = bi
                                    out[n_out, 1] = bj
                                    out[n_out, 2] = bk
                                    n_out += 1
                                    run_end[gi, gj, gk] = -2
                                    continue
                            else:
                                touched[n_touched, 0] = gi
                                touched[n_touched, 1] = gj
                                touched[n_touched, 2] = gk
                                n_touched += 1
                            run_start[gi, gj, gk] = t
                            run_end[gi, gj, gk] = t
        for c in range(n_touched):
            gi = touched[c, 0]
            gj = touched[c, 1]
            gk = touched[c, 2]
            re = run_end[gi, gj, gk]
            if re >= 0 and not inside[gi, gj, gk]:
                hit, ne = _decide_run(
                    q, cum, roll, brot, bcen, srot_s, scen_s, b, body_type, body_sub,
                    body_rot, body_off, body_half, lever, lint, dcum, run_start[gi, gj, gk],
                    min(re + 1, t_count - 1), gi - g, gj - g, gk - g, shrink, margin,
                        trav, qtmp, srot, scen, ws, rot_a, cen_a, lo, hi, lo2, hi2, dax,
                        wk, keep, dist,
        stack_a, stack_b, stack_da, stack_db, stack_d, st_srot, st_scen, st_brot,
        st_bcen)
                n_eval += ne
                if hit:
                    inside[gi, gj, gk] = True
                    out[n_out, 0] = gi - g
                    out[n_out, 1] = gj - g
                    out[n_out, 2] = gk - g
                    n_out += 1
            run_end[gi, gj, gk] = -2

    self_a = -1
    self_b = -1
    self_t = 0.0
    if check_self and t_count > 1:
        self_a, self_b, self_t, ne = _self_collision(
            q, cum, roll, brot, bcen, body_type, body_sub, body_rot, body_off, body_half,
            lever, lint, 0.5 * shrink, margin, pairs,
                trav, qtmp, srot, scen, ws, rot_a, cen_a, lo, hi, lo2, hi2, dax, wk, keep, dist,
        stack_a, stack_b, stack_da, stack_db, stack_d)
        n_eval += ne
    return out[:n_out].copy(), n_eval, self_a, self_b, self_t, error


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


# ---------------------------------------------------------------------------------------------
# Python driver
# ---------------------------------------------------------------------------------------------


def _bodies(
    attachments: tuple[Attachment, ...],
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Arrays describing the 8 submodules plus any attachments: type, submodule, rotation
    and offset in the submodule frame, half extents, radius about the element centre."""
    n = 8 + len(attachments)
    btype = np.zeros(n, dtype=np.int64)
    bsub = np.zeros(n, dtype=np.int64)
    brot = np.repeat(np.eye(3)[None], n, axis=0)
    boff = np.zeros((n, 3))
    bhalf = np.zeros((n, 3))
    brad = np.zeros(n)
    for k in range(8):
        btype[k] = 1 if model.SUBMODULE_IS_UPPER[k] else 0
        bsub[k] = k
        brad[k] = BALL_RADIUS
    for i, att in enumerate(attachments):
        b = 8 + i
        btype[b] = 2
        bsub[b] = int(CONNECTOR_SUBMODULE[att.connector])
        c2s = CONNECTOR2SUB[att.connector]
        brot[b] = c2s
        boff[b] = HALF_CUBE * c2s[:, 0] + c2s @ np.asarray(att.offset, dtype=np.float64)
        bhalf[b] = np.asarray(att.half_extents, dtype=np.float64)
        brad[b] = float(np.linalg.norm(boff[b]) + np.linalg.norm(bhalf[b]))
    return btype, bsub, brot, boff, bhalf, brad


def sweep_clouds(
    q_from: FloatArray,
    q_to: FloatArray,
    conn: Connection,
    settings: CloudSettings,
    attachments: tuple[Attachment, ...] = (),
) -> list[Cloud]:
    """Clouds of N moves (rad, shape (N, 6) each) under ``settings.motion``."""
    from roombots.clouds.api import Cloud, SelfCollision

    traj = simulate_moves(q_from, q_to, settings.motion)
    btype, bsub, brot, boff, bhalf, brad = _bodies(attachments)
    lever = np.zeros((7, len(btype)))
    lever[:6] = lever_arms(bsub, brad)
    lever[6] = brad
    shrink = settings.tolerance + settings.contact_margin
    pairs = self_collision_pairs()
    out: list[Cloud] = []
    # poses of every sample of every move in one batched FK call
    counts = traj.n_samples
    flat = np.concatenate([traj.q[i, : counts[i]] for i in range(len(counts))]) if len(
        counts) else np.zeros((0, 6))
    rot_all, cen_all = submodule_poses(np.ascontiguousarray(flat), conn)
    starts = np.concatenate([[0], np.cumsum(counts)])
    for i in range(len(q_from)):
        a, b = int(starts[i]), int(starts[i + 1])
        q = flat[a:b]
        boxes, _n_eval, sa, sb, st, err = _sweep_one(
            q, rot_all[a:b], cen_all[a:b], conn.roll,
            btype, bsub, brot, boff, bhalf, lever, shrink, settings.contact_margin,
            settings.self_collision, pairs,
        )
        if err:
            raise ValueError(
                f"move {i}: the cloud leaves the kernel's {2 * GRID_HALF + 1}³ scratch grid"
            )
        order = np.lexsort((boxes[:, 2], boxes[:, 1], boxes[:, 0]))
        collision = None
        if sa >= 0:
            collision = SelfCollision((int(sa), int(sb)), float(st) * settings.motion.dt)
        out.append(Cloud(boxes=boxes[order], duration_s=float(traj.durations[i]),
                         self_collision=collision))
    return out
