"""Compiled kernels of the cooperative lift (numba): the per-arm Newton projection and the
continuation along the plate's path, one sample at a time without numpy's per-call overhead.

The arithmetic is the one of :func:`roombots.room.lift.newton` (a numpy version, kept as
the reference the tests compare against): the free connector's frame is the end connector
of a forward chain placed in the room (``base · end2root(chain q) · m``, the chain's joints
reversed when the robot holds C3X), the residual is the position difference and the
rotation vector of ``target · frameᵀ`` (room frame), the step is the damped least-squares
``Jᵀ (J Jᵀ + 1e-10 I)⁻¹ e`` of the geometric Jacobian, scaled so that no joint turns by
more than 0.5 rad per iteration. The forward kinematics follows
:func:`roombots.model.kinematics.submodule_poses` term by term.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from roombots import model
from roombots.model.constants import BOX, HALF_CUBE, FloatArray
from roombots.model.kinematics import CONNECTOR2SUB

_DIAG = np.ascontiguousarray(model.DIAGONAL, dtype=np.float64)
_N = _DIAG
_KN = np.array([[0.0, -_N[2], _N[1]], [_N[2], 0.0, -_N[0]], [-_N[1], _N[0], 0.0]])
_KN2 = _KN @ _KN
_ROOT = np.ascontiguousarray(model.ROOT_ELEMENT2ROOT, dtype=np.float64)
_END2SUB = np.ascontiguousarray(CONNECTOR2SUB[model.END_CONNECTOR_INDEX], dtype=np.float64)


@numba.njit(cache=True, nogil=True)
def _mat3_into(a: FloatArray, b: FloatArray, out: FloatArray) -> None:  # pragma: no cover
    for i in range(3):
        a0, a1, a2 = a[i, 0], a[i, 1], a[i, 2]
        for j in range(3):
            out[i, j] = a0 * b[0, j] + a1 * b[1, j] + a2 * b[2, j]


@numba.njit(cache=True, nogil=True)
def _rot_diag_into(theta: float, kn: FloatArray, kn2: FloatArray, out: FloatArray
                   ) -> None:  # pragma: no cover - compiled
    s = math.sin(theta)
    c = 1.0 - math.cos(theta)
    for i in range(3):
        for j in range(3):
            out[i, j] = (1.0 if i == j else 0.0) + s * kn[i, j] + c * kn2[i, j]


@numba.njit(cache=True, nogil=True)
def _rot_x_into(theta: float, out: FloatArray) -> None:  # pragma: no cover - compiled
    c, s = math.cos(theta), math.sin(theta)
    out[:] = 0.0
    out[0, 0] = 1.0
    out[1, 1] = c
    out[1, 2] = -s
    out[2, 1] = s
    out[2, 2] = c


@numba.njit(cache=True, nogil=True)
def _rotvec(r: FloatArray) -> FloatArray:  # pragma: no cover - compiled
    """Rotation vector (3,) of a rotation (3, 3) (robust near π: Shepperd's quaternion)."""
    tr = r[0, 0] + r[1, 1] + r[2, 2]
    cos = min(1.0, max(-1.0, (tr - 1.0) / 2.0))
    angle = math.acos(cos)
    out = np.empty(3)
    ax, ay, az = r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]
    if angle < 1e-6:
        out[0], out[1], out[2] = ax / 2.0, ay / 2.0, az / 2.0
        return out
    if angle <= math.pi - 1e-3:
        f = angle / (2.0 * math.sin(angle))
        out[0], out[1], out[2] = ax * f, ay * f, az * f
        return out
    # near π: quaternion from the largest diagonal term
    i = 0
    if r[1, 1] > r[i, i]:
        i = 1
    if r[2, 2] > r[i, i]:
        i = 2
    j, k = (i + 1) % 3, (i + 2) % 3
    t = math.sqrt(max(0.0, 1.0 + r[i, i] - r[j, j] - r[k, k]))
    qv = np.empty(3)
    qv[i] = 0.5 * t
    qv[j] = (r[j, i] + r[i, j]) / (2.0 * t)
    qv[k] = (r[k, i] + r[i, k]) / (2.0 * t)
    w = (r[k, j] - r[j, k]) / (2.0 * t)
    if w < 0.0:
        w = -w
        qv = -qv
    norm = math.sqrt(qv[0] ** 2 + qv[1] ** 2 + qv[2] ** 2)
    a = 2.0 * math.atan2(norm, w)
    for c in range(3):
        out[c] = qv[c] / norm * a
    return out


@numba.njit(cache=True, nogil=True)
def _frame_and_jacobian(qc: FloatArray, base: FloatArray, m: FloatArray, roll: float,
                        root: FloatArray, end2sub: FloatArray, kn: FloatArray,
                        kn2: FloatArray, diag: FloatArray, rots: FloatArray, cens: FloatArray,
                        tmp: FloatArray, r_w: FloatArray, p_w: FloatArray, jac: FloatArray
                        ) -> None:  # pragma: no cover - compiled
    """Into ``r_w`` (3, 3), ``p_w`` (3,): the free connector's rotation and position in the
    room; into ``jac`` (6, 6): the geometric Jacobian in the room (columns in chain order) of
    chain joints ``qc`` (6,). ``rots`` (8, 3, 3), ``cens`` (8, 3), ``tmp`` (3, 3, 3): work."""
    r = tmp[0]
    rot = tmp[1]
    r[:, :] = root
    c0 = c1 = c2 = 0.0
    for mod in range(2):
        k = 4 * mod
        rots[k] = r
        cens[k, 0], cens[k, 1], cens[k, 2] = c0, c1, c2
        _rot_diag_into(qc[3 * mod], kn, kn2, rot)
        _mat3_into(r, rot, rots[k + 1])
        cens[k + 1] = cens[k]
        c0 += BOX * rots[k + 1, 0, 0]
        c1 += BOX * rots[k + 1, 1, 0]
        c2 += BOX * rots[k + 1, 2, 0]
        _rot_x_into(qc[3 * mod + 1], rot)
        _mat3_into(rots[k + 1], rot, rots[k + 2])
        cens[k + 2, 0], cens[k + 2, 1], cens[k + 2, 2] = c0, c1, c2
        _rot_diag_into(qc[3 * mod + 2], kn, kn2, rot)
        _mat3_into(rots[k + 2], rot, rots[k + 3])
        cens[k + 3] = cens[k + 2]
        if mod == 0:
            c0 += BOX * rots[3, 0, 0]
            c1 += BOX * rots[3, 1, 0]
            c2 += BOX * rots[3, 2, 0]
            _rot_x_into(roll, rot)
            _mat3_into(rots[3], rot, r)
    r_end = tmp[2]
    _mat3_into(rots[7], end2sub, r_end)
    pe0 = cens[7, 0] + HALF_CUBE * r_end[0, 0]
    pe1 = cens[7, 1] + HALF_CUBE * r_end[1, 0]
    pe2 = cens[7, 2] + HALF_CUBE * r_end[2, 0]
    _mat3_into(base, r_end, r)  # base[:3, :3] · r_end (base is (4, 4): rows 0..2 used)
    _mat3_into(r, m, r_w)
    for a in range(3):
        p_w[a] = base[a, 0] * pe0 + base[a, 1] * pe1 + base[a, 2] * pe2 + base[a, 3]
    for col in range(6):
        s = (0, 1, 2, 4, 5, 6)[col]
        pt = (0, 2, 2, 4, 6, 6)[col]
        if col == 1 or col == 4:
            x0, x1, x2 = rots[s, 0, 0], rots[s, 1, 0], rots[s, 2, 0]
        else:
            x0 = rots[s, 0, 0] * diag[0] + rots[s, 0, 1] * diag[1] + rots[s, 0, 2] * diag[2]
            x1 = rots[s, 1, 0] * diag[0] + rots[s, 1, 1] * diag[1] + rots[s, 1, 2] * diag[2]
            x2 = rots[s, 2, 0] * diag[0] + rots[s, 2, 1] * diag[1] + rots[s, 2, 2] * diag[2]
        d0, d1, d2 = pe0 - cens[pt, 0], pe1 - cens[pt, 1], pe2 - cens[pt, 2]
        l0 = x1 * d2 - x2 * d1
        l1 = x2 * d0 - x0 * d2
        l2 = x0 * d1 - x1 * d0
        for a in range(3):
            jac[a, col] = base[a, 0] * l0 + base[a, 1] * l1 + base[a, 2] * l2
            jac[3 + a, col] = base[a, 0] * x0 + base[a, 1] * x1 + base[a, 2] * x2


@numba.njit(cache=True, nogil=True)
def _solve_spd6(a: FloatArray, b: FloatArray, x: FloatArray) -> None:  # pragma: no cover
    """``x = a⁻¹ b`` for a symmetric positive definite (6, 6) ``a`` (Cholesky, in place on
    ``a``)."""
    n = 6
    for j in range(n):
        s = a[j, j]
        for k in range(j):
            s -= a[j, k] * a[j, k]
        d = math.sqrt(max(s, 1e-300))
        a[j, j] = d
        for i in range(j + 1, n):
            t = a[i, j]
            for k in range(j):
                t -= a[i, k] * a[j, k]
            a[i, j] = t / d
    for i in range(n):
        t = b[i]
        for k in range(i):
            t -= a[i, k] * x[k]
        x[i] = t / a[i, i]
    for i in range(n - 1, -1, -1):
        t = x[i]
        for k in range(i + 1, n):
            t -= a[k, i] * x[k]
        x[i] = t / a[i, i]


@numba.njit(cache=True, nogil=True)
def _newton_one(qc: FloatArray, target: FloatArray, base: FloatArray, m: FloatArray,
                roll: float, root: FloatArray, end2sub: FloatArray, kn: FloatArray,
                kn2: FloatArray, diag: FloatArray, tol: float, iterations: int,
                work: FloatArray, passive: bool = False
                ) -> tuple[float, float]:  # pragma: no cover - compiled
    """Damped Newton on chain joints ``qc`` (6,) in place; returns the residuals.
    ``work``: a buffer of :data:`WORK` floats.

    ``passive``: the plate connector turns freely about its normal (a passive revolute
    joint, :attr:`roombots.room.lift_plate.LargePlate.passive_roll`): the constraint is 5-D,
    the position (3) and the normal (2: ``c = x × n`` on the target's y and z axes, ``x``
    the free connector's normal, ``n`` the target's); the third rotation row is zero, so the
    damped least-squares step is the minimum-norm one (the redundant joint stays where the
    seed, i.e. the previous joints, put it). The angle residual is the angle between the
    normals."""
    rots = work[:72].reshape(8, 3, 3)
    cens = work[72:96].reshape(8, 3)
    tmp = work[96:123].reshape(3, 3, 3)
    r_w = work[123:132].reshape(3, 3)
    p_w = work[132:135]
    jac = work[135:171].reshape(6, 6)
    jjt = work[171:207].reshape(6, 6)
    e = work[207:213]
    y = work[213:219]
    rel = work[219:228].reshape(3, 3)
    pe = ae = np.inf
    for _ in range(iterations + 1):
        _frame_and_jacobian(qc, base, m, roll, root, end2sub, kn, kn2, diag, rots, cens, tmp,
                            r_w, p_w, jac)
        for i in range(3):
            for j in range(3):
                rel[i, j] = (target[i, 0] * r_w[j, 0] + target[i, 1] * r_w[j, 1]
                             + target[i, 2] * r_w[j, 2])
        if passive:
            cx = r_w[1, 0] * target[2, 0] - r_w[2, 0] * target[1, 0]
            cy = r_w[2, 0] * target[0, 0] - r_w[0, 0] * target[2, 0]
            cz = r_w[0, 0] * target[1, 0] - r_w[1, 0] * target[0, 0]
            for a in range(3):
                e[a] = target[a, 3] - p_w[a]
            e[3] = cx * target[0, 1] + cy * target[1, 1] + cz * target[2, 1]
            e[4] = cx * target[0, 2] + cy * target[1, 2] + cz * target[2, 2]
            e[5] = 0.0
            for col in range(6):
                w0, w1, w2 = jac[3, col], jac[4, col], jac[5, col]
                jac[3, col] = w0 * target[0, 1] + w1 * target[1, 1] + w2 * target[2, 1]
                jac[4, col] = w0 * target[0, 2] + w1 * target[1, 2] + w2 * target[2, 2]
                jac[5, col] = 0.0
            pe = math.sqrt(e[0] ** 2 + e[1] ** 2 + e[2] ** 2)
            dot = (r_w[0, 0] * target[0, 0] + r_w[1, 0] * target[1, 0]
                   + r_w[2, 0] * target[2, 0])
            ae = math.atan2(math.sqrt(cx * cx + cy * cy + cz * cz), dot)
        else:
            e_rot = _rotvec(rel)
            for a in range(3):
                e[a] = target[a, 3] - p_w[a]
                e[3 + a] = e_rot[a]
            pe = math.sqrt(e[0] ** 2 + e[1] ** 2 + e[2] ** 2)
            ae = math.sqrt(e[3] ** 2 + e[4] ** 2 + e[5] ** 2)
        if pe <= tol and ae <= tol:
            break
        for i in range(6):
            for j in range(6):
                t = 0.0
                for k in range(6):
                    t += jac[i, k] * jac[j, k]
                jjt[i, j] = t + (1e-10 if i == j else 0.0)
        _solve_spd6(jjt, e, y)
        norm = 0.0
        for a in range(6):
            t = 0.0
            for k in range(6):
                t += jac[k, a] * y[k]
            rel_a = t
            jjt[0, a] = rel_a  # the step, kept in jjt's first row
            norm = max(norm, abs(rel_a))
        scale = min(1.0, 0.5 / max(norm, 1e-300))
        for a in range(6):
            qc[a] += jjt[0, a] * scale
    return pe, ae


WORK: int = 228
"""Floats of the kernels' work buffer."""


@numba.njit(cache=True, nogil=True)
def newton_batch(qc0: FloatArray, targets: FloatArray, base: FloatArray, m: FloatArray,
                 roll: float, root: FloatArray, end2sub: FloatArray, kn: FloatArray,
                 kn2: FloatArray, diag: FloatArray, tol: float, iterations: int,
                 passive: bool = False
                 ) -> tuple[FloatArray, FloatArray, FloatArray]:  # pragma: no cover
    """Each sample independently: chain joints (N, 6), residuals (N,) and (N,)
    (``passive``: the 5-D constraint of :func:`_newton_one`)."""
    n = qc0.shape[0]
    q = qc0.copy()
    pe = np.empty(n)
    ae = np.empty(n)
    work = np.empty(WORK)
    for i in range(n):
        pe[i], ae[i] = _newton_one(q[i], targets[i], base, m, roll, root, end2sub, kn, kn2,
                                   diag, tol, iterations, work, passive)
    return q, pe, ae


@numba.njit(cache=True, nogil=True)
def continue_path(qc_start: FloatArray, targets: FloatArray, base: FloatArray,
                  m: FloatArray, roll: float, root: FloatArray, end2sub: FloatArray,
                  kn: FloatArray, kn2: FloatArray, diag: FloatArray, tol: float,
                  iterations: int, limit: float, max_jump: float, passive: bool = False
                  ) -> tuple[bool, FloatArray]:  # pragma: no cover - compiled
    """Continuation one sample at a time (seed: the linear predictor from the previous two
    solutions); ``False`` at the first sample that does not converge to ``limit`` or turns a
    joint by more than ``max_jump``."""
    k_n = targets.shape[0]
    out = np.empty((k_n, 6))
    prev = qc_start.copy()
    prev2 = qc_start.copy()
    have2 = False
    work = np.empty(WORK)
    for k in range(k_n):
        seed = prev.copy() if not have2 else 2.0 * prev - prev2
        pe, ae = _newton_one(seed, targets[k], base, m, roll, root, end2sub, kn, kn2, diag,
                             tol, iterations, work, passive)
        if pe > limit or ae > limit or np.abs(seed - prev).max() > max_jump:
            return False, out
        out[k] = seed
        prev2 = prev
        prev = seed
        have2 = True
    return True, out


def arm_constants(roll: float) -> tuple[float, FloatArray, FloatArray, FloatArray, FloatArray,
                                        FloatArray]:
    """The constant arguments after ``m`` of the kernels for a connection roll."""
    return float(roll), _ROOT, _END2SUB, _KN, _KN2, _DIAG


@numba.njit(cache=True, nogil=True)
def track_goals_kernel(q0: FloatArray, goals: FloatArray, vmax: FloatArray, p_gain: float,
                       dt: float, arrival: float, acceleration: float
                       ) -> FloatArray:  # pragma: no cover - compiled
    """:func:`roombots.room.lift.track_goals` on ``q0`` (R, 6) and ``goals`` (T, R, 6);
    ``acceleration`` < 0 means no limit. Same operations, per servo."""
    t_n, r_n = goals.shape[0], goals.shape[1]
    out = np.empty((t_n, r_n, 6))
    cur = q0.copy()
    v = np.zeros((r_n, 6))
    out[0] = cur
    has_acc = acceleration >= 0.0
    dv = acceleration * dt
    for k in range(t_n - 1):
        for r in range(r_n):
            for j in range(6):
                g = goals[k, r, j]
                c = cur[r, j]
                if abs(g - c) < arrival:
                    v[r, j] = 0.0
                    c = g
                else:
                    vn = min(max(p_gain * (g - c), -vmax[j]), vmax[j])
                    if has_acc:
                        vn = min(max(vn, v[r, j] - dv), v[r, j] + dv)
                    v[r, j] = vn
                    c = c + vn * dt
                near = abs(g - c) < arrival
                if has_acc:
                    near = near and abs(v[r, j]) <= dv + 1e-12
                if near:
                    c = g
                cur[r, j] = c
                out[k + 1, r, j] = c
    return out
