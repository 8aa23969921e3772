"""Exact swept-volume voxelisation: the kernel behind :func:`roombots.clouds.api.compute_clouds`.

Method (documented in docs/clouds.md), split by job:

1. :mod:`.kernel_fk`: the kernel's own forward kinematics (poses between the samples).
2. :mod:`.distance`: each submodule is the ball of its element minus four disjoint flat caps
   (three cube faces and the diagonal cut), so its support function is closed form; a carried
   attachment is an oriented box. Distances between a body and a grid box are computed with
   GJK on those support functions, to 10 µm, with a lower bound (the support-plane bound) and
   an upper bound.
3. :mod:`.interval`: between two poses the joints move linearly (the servo law is piecewise
   linear in joint space), so the path of any point of body ``k`` over a time interval is at
   most ``δ = Σ_j |Δq_j| · L[j, k]`` long, where ``L`` bounds the distance from joint ``j``'s
   axis. Every point swept during the interval is then within ``δ/2`` of the body at one of
   the two ends. A second, per-axis bound (a joint contributes nothing along its own axis)
   certifies faces that slide in their own plane. For every box near the body's path, a time
   bisection decides: entered at a sample (GJK finds an intersection) -> in the cloud; both
   ends farther than ``δ/2`` (or the per-axis certificate) -> not touched in that interval;
   otherwise split the interval. An interval still undecided when ``δ/2`` is below a quarter
   of the contact margin is added (conservative).
4. :mod:`.self_collision`: the same bisection on pairs of submodules of non-adjacent elements.
5. This module: :func:`_sweep_one` (one move: the tables of motion bounds, the boxes near each
   body's path, the runs handed to the interval search, then self-collision) and the Python
   entry :func:`sweep_clouds`.

A box counts as entered when the solid enters it by more than
``tolerance + contact_margin`` (the margin, 0.1 mm by default, is what makes a
face lying flush on a box face — a module on the floor — not count as entering
it). So the cloud contains every box entered by more than ``tolerance +
contact_margin`` and only boxes the solid comes within ``contact_margin`` of
entering, well inside the 2 mm accuracy.

The kernels that allocate nothing are compiled without numba's reference counting
(``roombots._jit.NO_NRT``); only :func:`_sweep_one` and the table builders allocate.

numba's on-disk cache (``cache=True``) is invalidated when a function's own file changes, not
when a kernel it calls in another of these modules does: after editing one of them, delete
``roombots/clouds/__pycache__/*.nbi`` (and ``*.nbc``) or the callers keep the old code. Bump
:data:`KERNEL_VERSION` (in :mod:`.types`) whenever the results may change.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from roombots import model
from roombots.clouds.interval import (
    MAX_DEPTH,
    _decide_run,
    _interval_levers,
    _step_bounds,
    lever_arms,
)
from roombots.clouds.kernel_fk import _body_pose
from roombots.clouds.self_collision import _self_collision, self_collision_pairs
from roombots.clouds.types import KERNEL_VERSION, Attachment, Cloud, CloudSettings, SelfCollision
from roombots.model.constants import BALL_RADIUS, BOX, HALF_CUBE, Connection, FloatArray
from roombots.model.kinematics import CONNECTOR2SUB, CONNECTOR_SUBMODULE, submodule_poses
from roombots.model.motion import simulate_moves

GRID_HALF = 8
"""Half size of the scratch grid of the kernel (boxes); a cloud beyond it is an error."""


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


__all__ = ["GRID_HALF", "KERNEL_VERSION", "lever_arms", "self_collision_pairs", "sweep_clouds"]
