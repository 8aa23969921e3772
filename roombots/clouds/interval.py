"""The interval search of the sweep kernel: motion bounds and the time bisection per box.

Between two poses the joints move linearly (the servo law is piecewise linear in joint space),
so the path of any point of body ``k`` over a time interval is at most
``δ = Σ_j |Δq_j| · L[j, k]`` long, where ``L`` bounds the distance from joint ``j``'s axis
(:func:`lever_arms`, :func:`_interval_levers`); inside one servo step the body's twist gives a
tighter bound (:func:`_twist_parts`), and a per-axis bound (a joint contributes nothing along
its own axis) certifies faces that slide in their own plane (:func:`_axis_bound`).
:func:`_decide_run` bisects a run of samples in time for one body and one box: entered at a
sample -> in the cloud; both ends farther than ``δ/2`` (or a certificate) -> not touched in
that interval; otherwise split. An interval still undecided when ``δ/2`` is below a quarter of
the contact margin is added (conservative).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from roombots import model
from roombots._jit import NO_NRT
from roombots.clouds.distance import _box_distance, _gjk, _support
from roombots.clouds.kernel_fk import (
    _JOINT_AXIS_ELEMENT,
    _JOINT_AXIS_ELEMENT_NB,
    _JOINT_FIRST_SUB,
    _copy_mats,
    _copy_rows,
    _joint_axes,
    _pose_body,
)
from roombots.model.constants import BOX, FloatArray

MAX_DEPTH = 40
"""Deepest bisection of an interval (of a box run or a submodule pair); deeper is a hit."""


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
