"""The sweep kernel's own kinematics: numba forward kinematics of one joint vector.

The same chain as :func:`roombots.model.kinematics.forward_kinematics` (submodule frames in the
metamodule's root frame), written as scalar code that allocates nothing, for the poses the
interval search needs between the samples (fractional sample indices). Checked against the
model by tests/roombots/clouds/test_kernel_kinematics.py.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from roombots import model
from roombots._jit import NO_NRT
from roombots.model.constants import BOX

# Element whose centre joint j's axis passes through (the first element it moves or its own).
_JOINT_AXIS_ELEMENT = np.array([0, 1, 1, 2, 3, 3])
_JOINT_AXIS_ELEMENT_NB = _JOINT_AXIS_ELEMENT.copy()
# First submodule moved by joint j.
_JOINT_FIRST_SUB = np.array([1, 2, 3, 5, 6, 7])
_N = model.DIAGONAL.copy()
_KN = np.array([[0.0, -_N[2], _N[1]], [_N[2], 0.0, -_N[0]], [-_N[1], _N[0], 0.0]])
_KN2 = _KN @ _KN
_ROOT = model.ROOT_ELEMENT2ROOT.copy()
_ZERO3 = np.zeros((3, 3))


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
