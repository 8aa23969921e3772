"""Distances of the sweep kernel: support functions of the exact solids, GJK, and the
distance from a body to a grid box.

A submodule is the ball of its element minus four disjoint flat caps (three cube faces and the
diagonal cut), so its support function is closed form; a carried attachment is an oriented box.
Distances between a body and a grid box (or another body) are computed with GJK on those support
functions, to 10 µm, with a lower bound (the support-plane bound) and an upper bound.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from roombots import model
from roombots._jit import NO_NRT
from roombots.model.constants import BALL_RADIUS

GJK_EPS = 1e-5
"""Distance accuracy of GJK (m)."""
GJK_REL = 0.05
"""Relative accuracy of GJK: a lower bound within 5 % of the distance is enough to prune."""
# Half-element planes for body types 0 (lower) and 1 (upper): (2, 4, 4), rows (m, a).
_PLANES = np.stack([model.LOWER_HALF_PLANES, model.UPPER_HALF_PLANES])
_INNER = 0.03
"""Distance along ∓n of a point surely inside a half element (m)."""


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
