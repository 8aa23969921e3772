"""End-effector trajectory length (EETL, report 3.5) and the trajectory distance (4.4.2).

The end effector is a point on the rim of the end connector disc (module 1's C3X):
the face centre plus ``FACE_DISC_RADIUS`` along the connector's reference direction,
so that a roll about the connector axis also counts. Its trajectory during a move
under the motion law is sampled every ``dt`` (the joints move linearly between the
samples); the EETL is the length of that polyline. Everything is batched: one call of
:func:`~roombots.model.motion.simulate_moves` for all moves and one compiled pass over all
samples (numba), without building the full forward kinematics.

Example::

    >>> import numpy as np
    >>> from roombots import model
    >>> from roombots.clouds.eetl import eetl
    >>> a = model.rad_from_move([[0, 0, 0, 0, 0, 0]])
    >>> b = model.rad_from_move([[0, 0, 0, 0, 1, 0]])
    >>> round(float(eetl(a, b, "SRS")[0]), 4)   # the rim turns by π/2 about the end axis
    0.0514
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numba
import numpy as np
import numpy.typing as npt

from roombots import model
from roombots._jit import NO_NRT
from roombots.model.constants import (
    BOX,
    FACE_DISC_RADIUS,
    HALF_CUBE,
    Connection,
    FloatArray,
    IntArray,
)
from roombots.model.kinematics import as_joint_batch
from roombots.model.motion import DEFAULT_MOTION, MotionSettings, Trajectories, simulate_moves


@dataclass(frozen=True)
class TrajectorySettings:
    """Parameters of the stored trajectory (report 4.4.2)."""

    min_step: float = 0.001
    """A sample is stored when it is more than this (m) from the last stored point."""
    n_resample: int = 100
    """Number of points of a resampled trajectory for the trajectory distance."""

    def __post_init__(self) -> None:
        if not self.min_step >= 0:
            raise ValueError(f"min_step: expected >= 0 m, got {self.min_step}")
        if self.n_resample < 2:
            raise ValueError(f"n_resample: expected >= 2, got {self.n_resample}")


DEFAULT_TRAJECTORY = TrajectorySettings()


@dataclass(frozen=True)
class EETLResult:
    """EETL of N moves with their timing.

    Attributes:
        length: trajectory length of the rim point (m), shape (N,).
        duration_s: duration of each move (s), shape (N,).
        n_samples: number of time samples of each move, shape (N,).
        elapsed_s: wall time of the whole batch (s).
    """

    length: FloatArray
    duration_s: FloatArray
    n_samples: IntArray
    elapsed_s: float


@numba.njit(cache=True, **NO_NRT)
def _rim_point(q: FloatArray, roll: float, out: FloatArray) -> None:  # pragma: no cover
    """Rim point of the end connector for one joint vector (6,), written to ``out`` (3,).

    The chain of ROOMBOTS_MODEL.md ("Frames"), with Rodrigues' formula inline.
    """
    s3 = 1.0 / math.sqrt(3.0)
    # R = ROOT_ELEMENT2ROOT (columns (0,0,1), (1,0,0), (0,1,0))
    r00, r01, r02 = 0.0, 1.0, 0.0
    r10, r11, r12 = 0.0, 0.0, 1.0
    r20, r21, r22 = 1.0, 0.0, 0.0
    cx, cy, cz = 0.0, 0.0, 0.0
    for m in range(2):
        for step in range(4):
            if step == 0 or step == 2:
                # rotation about the diagonal n by S1 (step 0) or S2 (step 2)
                th = q[3 * m] if step == 0 else q[3 * m + 2]
                s = math.sin(th)
                c1 = 1.0 - math.cos(th)
                # K = skew(n) with n = s3*(1,1,1); K² = n nᵀ - I
                k01, k02, k12 = -s3, s3, -s3
                k10, k20, k21 = s3, -s3, s3
                a = 1.0 / 3.0
                m00 = 1.0 + c1 * (a - 1.0)
                m11 = m00
                m22 = m00
                m01 = s * k01 + c1 * a
                m02 = s * k02 + c1 * a
                m10 = s * k10 + c1 * a
                m12 = s * k12 + c1 * a
                m20 = s * k20 + c1 * a
                m21 = s * k21 + c1 * a
            elif step == 1 or step == 3:
                if step == 1:
                    # translate to element B, then rotate about X by M
                    cx += BOX * r00
                    cy += BOX * r10
                    cz += BOX * r20
                    th = q[3 * m + 1]
                else:
                    if m == 1:
                        break
                    cx += BOX * r00
                    cy += BOX * r10
                    cz += BOX * r20
                    th = roll
                c = math.cos(th)
                s = math.sin(th)
                m00, m01, m02 = 1.0, 0.0, 0.0
                m10, m11, m12 = 0.0, c, -s
                m20, m21, m22 = 0.0, s, c
            n00 = r00 * m00 + r01 * m10 + r02 * m20
            n01 = r00 * m01 + r01 * m11 + r02 * m21
            n02 = r00 * m02 + r01 * m12 + r02 * m22
            n10 = r10 * m00 + r11 * m10 + r12 * m20
            n11 = r10 * m01 + r11 * m11 + r12 * m21
            n12 = r10 * m02 + r11 * m12 + r12 * m22
            n20 = r20 * m00 + r21 * m10 + r22 * m20
            n21 = r20 * m01 + r21 * m11 + r22 * m21
            n22 = r20 * m02 + r21 * m12 + r22 * m22
            r00, r01, r02 = n00, n01, n02
            r10, r11, r12 = n10, n11, n12
            r20, r21, r22 = n20, n21, n22
    # end connector C3X: face centre at +HALF_CUBE·X, reference direction +Y
    out[0] = cx + HALF_CUBE * r00 + FACE_DISC_RADIUS * r01
    out[1] = cy + HALF_CUBE * r10 + FACE_DISC_RADIUS * r11
    out[2] = cz + HALF_CUBE * r20 + FACE_DISC_RADIUS * r21


@numba.njit(cache=True)
def _rim_points(q: FloatArray, roll: float) -> FloatArray:  # pragma: no cover
    """Rim points of joint vectors (M, 6), shape (M, 3)."""
    out = np.empty((q.shape[0], 3))
    for i in range(q.shape[0]):
        _rim_point(q[i], roll, out[i])
    return out


@numba.njit(cache=True)
def _lengths(q: FloatArray, n_samples: IntArray, roll: float) -> FloatArray:  # pragma: no cover
    """Polyline length of the rim point of each trajectory, q (N, T, 6) -> (N,)."""
    n = q.shape[0]
    out = np.zeros(n)
    prev = np.empty(3)
    cur = np.empty(3)
    for i in range(n):
        _rim_point(q[i, 0], roll, prev)
        total = 0.0
        for t in range(1, n_samples[i]):
            _rim_point(q[i, t], roll, cur)
            dx = cur[0] - prev[0]
            dy = cur[1] - prev[1]
            dz = cur[2] - prev[2]
            total += math.sqrt(dx * dx + dy * dy + dz * dz)
            prev[0], prev[1], prev[2] = cur[0], cur[1], cur[2]
        out[i] = total
    return out


def rim_points(q: npt.ArrayLike, connection: Connection | str) -> FloatArray:
    """Root-frame position of the end-connector rim point of joint vectors (N, 6) (rad), (N, 3)."""
    qb = np.ascontiguousarray(as_joint_batch(q))
    return _rim_points(qb, Connection.parse(connection).roll)


def eetl_of_trajectories(traj: Trajectories, connection: Connection | str) -> FloatArray:
    """EETL (m) of already simulated trajectories, shape (N,)."""
    q = np.ascontiguousarray(traj.q, dtype=np.float64)
    return _lengths(q, traj.n_samples.astype(np.int64), Connection.parse(connection).roll)


def eetl(
    q_from: npt.ArrayLike,
    q_to: npt.ArrayLike,
    connection: Connection | str,
    motion: MotionSettings = DEFAULT_MOTION,
) -> FloatArray:
    """End-effector trajectory length (m) of N moves from ``q_from`` to ``q_to`` (rad),
    shape (N, 6) each -> (N,)."""
    return eetl_timed(q_from, q_to, connection, motion).length


def eetl_timed(
    q_from: npt.ArrayLike,
    q_to: npt.ArrayLike,
    connection: Connection | str,
    motion: MotionSettings = DEFAULT_MOTION,
) -> EETLResult:
    """Like :func:`eetl`, with the durations, sample counts and the wall time."""
    t0 = time.perf_counter()
    traj = simulate_moves(q_from, q_to, motion)
    length = eetl_of_trajectories(traj, connection)
    return EETLResult(length, traj.durations, traj.n_samples, time.perf_counter() - t0)


def path_eetl(
    q_path: npt.ArrayLike,
    connection: Connection | str,
    motion: MotionSettings = DEFAULT_MOTION,
) -> float:
    """EETL (m) of a path through waypoints (K, 6), K >= 2: the sum over its legs."""
    path = as_joint_batch(q_path, "q_path")
    if len(path) < 2:
        raise ValueError(f"q_path: expected at least 2 joint vectors, got {len(path)}")
    return float(eetl(path[:-1], path[1:], connection, motion).sum())


def trajectory_list(
    q_path: npt.ArrayLike,
    connection: Connection | str,
    motion: MotionSettings = DEFAULT_MOTION,
    settings: TrajectorySettings = DEFAULT_TRAJECTORY,
) -> FloatArray:
    """The report's trajectoryList of a path through waypoints (K, 6): rim points (P, 3).

    The first sample is stored, then every sample more than ``settings.min_step``
    from the last stored point; the final point is always stored.
    """
    path = as_joint_batch(q_path, "q_path")
    if len(path) < 2:
        raise ValueError(f"q_path: expected at least 2 joint vectors, got {len(path)}")
    traj = simulate_moves(path[:-1], path[1:], motion)
    qs = np.concatenate([traj.single(i)[1] for i in range(len(path) - 1)])
    pts = rim_points(qs, connection)
    kept = [pts[0]]
    last = pts[0]
    for p in pts[1:]:
        if np.linalg.norm(p - last) > settings.min_step:
            kept.append(p)
            last = p
    if not np.array_equal(kept[-1], pts[-1]):
        kept.append(pts[-1])
    return np.array(kept)


def resample_polyline(points: npt.ArrayLike, n: int) -> FloatArray:
    """``n`` points equally spaced by arc length along a polyline (P, 3), shape (n, 3)."""
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or len(p) < 1:
        raise ValueError(f"points: expected shape (P, 3) with P >= 1, got {p.shape}")
    if len(p) == 1:
        return np.repeat(p, n, axis=0)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
    if s[-1] == 0.0:
        return np.repeat(p[:1], n, axis=0)
    u = np.linspace(0.0, s[-1], n)
    return np.stack([np.interp(u, s, p[:, a]) for a in range(3)], axis=1)


def trajectory_distance(
    a: npt.ArrayLike, b: npt.ArrayLike, n_resample: int = DEFAULT_TRAJECTORY.n_resample
) -> float:
    """Trajectory distance of report 4.4.2 (m): both trajectoryLists (P, 3) and (Q, 3)
    resampled to ``n_resample`` points (by arc length), then the sum of the distances
    between corresponding points."""
    ra = resample_polyline(a, n_resample)
    rb = resample_polyline(b, n_resample)
    return float(np.linalg.norm(ra - rb, axis=1).sum())


__all__ = [
    "DEFAULT_TRAJECTORY",
    "EETLResult",
    "TrajectorySettings",
    "eetl",
    "eetl_of_trajectories",
    "eetl_timed",
    "model",
    "path_eetl",
    "resample_polyline",
    "rim_points",
    "trajectory_distance",
    "trajectory_list",
]
