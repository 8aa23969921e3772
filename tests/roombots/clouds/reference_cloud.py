"""An independent, slow reference for collision clouds (used only by the tests).

Method (different from the product's kernel): dense sampling of the submodule
*surfaces* in space and of the motion in time.

- Space: each submodule solid is the ball r = 0.064 minus four flat caps (planes of
  ``model.LOWER_HALF_PLANES`` / ``UPPER_HALF_PLANES``). It is convex, and no box can lie
  inside it, so a box meets the solid only if it meets its surface: sampling the
  surface suffices. The surface (spherical part, three cube-face discs, the cut disc
  and their rims) is sampled at ``spacing``; the covering radius (the farthest any
  surface point is from a sample) is measured with a k-d tree on random surface
  points and inflated by a margin.
- Time: between two 16 ms samples of the servo law the joints move linearly. Every
  point of submodule k moves by at most ``Σ_j |Δq_j| · lever(j, k)``, where
  ``lever(j, k)`` bounds its distance from joint j's axis (element steps along the
  chain × BOX + ball radius). Each interval is cut, per submodule, so that no point
  moves more than ``max_step`` between two sub-samples: a point at any intermediate
  time is within ``max_step / 2`` of a sampled position.

Two sets per move:

- ``surely``: boxes that some sampled surface point enters by more than ``deep``
  (these points are on the real solid at a real time, so a conservative cloud
  contains every such box);
- ``maybe``: boxes that some sampled point comes within ``accuracy + error`` of, with
  ``error`` = covering radius + ``max_step / 2`` (every point of the swept solid is
  within ``error`` of a sample, so every box the solid comes within ``accuracy`` of
  is here: a tight cloud is a subset).

The forward kinematics is the shared model's (``kinematics.submodule_poses``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numba
import numpy as np
from scipy.spatial import cKDTree

from roombots import model
from roombots.model.constants import BALL_RADIUS, BOX, FACE_DISC_RADIUS, HALF_CUBE, Connection
from roombots.model.kinematics import as_joint_batch, submodule_poses
from roombots.model.motion import DEFAULT_MOTION, MotionSettings, simulate_moves

GRID_HALF = 7
"""Boxes -7..7 along each axis (the metamodule reaches < 4.2 boxes from the root)."""


@dataclass(frozen=True)
class ReferenceSettings:
    """Resolution of the reference."""

    spacing: float = 0.004
    """Surface sample spacing (m)."""
    max_step: float = 0.002
    """Largest motion of any point between two time sub-samples (m)."""
    deep: float = 0.001
    """``surely`` needs a sample point this deep inside the box (m)."""
    accuracy: float = 0.002
    """The product's accuracy (m); ``maybe`` = within accuracy + error."""


@dataclass(frozen=True)
class ReferenceCloud:
    """Reference sets of one move."""

    surely: np.ndarray
    """Boxes (S, 3) entered by more than ``deep`` by a sampled point."""
    maybe: np.ndarray
    """Boxes (M, 3) within ``accuracy + error`` of a sampled point."""
    entered: np.ndarray
    """Boxes (E, 3) whose interior some sampled point is in: the ideal exact cloud at
    tolerance 0, up to the sampling (a slight under-estimate)."""
    entered_depth: np.ndarray
    """Deepest sampled point inside each box of ``entered`` (m), shape (E,)."""
    error: float
    """Sampling error bound (m): covering radius + max_step / 2."""
    n_poses: int
    """Number of (time sub-sample, submodule) poses evaluated."""


def _fibonacci_sphere(n: int) -> np.ndarray:
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    phi = math.pi * (1.0 + math.sqrt(5.0)) * i
    r = np.sqrt(1.0 - z * z)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def _plane_basis(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    helper = np.array([1.0, 0.0, 0.0]) if abs(normal[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(normal, helper)
    u /= np.linalg.norm(u)
    return u, np.cross(normal, u)


def _disc(centre: np.ndarray, normal: np.ndarray, radius: float, h: float) -> np.ndarray:
    """Grid points of a disc plus its rim, at spacing h, shape (P, 3)."""
    u, v = _plane_basis(normal)
    k = math.ceil(radius / h)
    a, b = np.meshgrid(np.arange(-k, k + 1) * h, np.arange(-k, k + 1) * h)
    keep = a**2 + b**2 <= radius**2
    inner = centre + a[keep, None] * u + b[keep, None] * v
    n_rim = math.ceil(2 * math.pi * radius / h)
    t = np.arange(n_rim) * 2 * math.pi / n_rim
    rim = centre + radius * (np.cos(t)[:, None] * u + np.sin(t)[:, None] * v)
    return np.concatenate([inner, rim])


def _inside(p: np.ndarray, planes: np.ndarray, slack: float = 1e-12) -> np.ndarray:
    return np.all(p @ planes[:, :3].T <= planes[:, 3] + slack, axis=1) & (
        np.linalg.norm(p, axis=1) <= BALL_RADIUS + slack
    )


def _surface_parts(h: float, random: np.random.Generator | None) -> list[np.ndarray]:
    """Samples of the lower-half surface parts (regular at spacing h, or uniform random)."""
    planes = model.LOWER_HALF_PLANES
    parts = []
    if random is None:
        n_sphere = math.ceil(4 * math.pi * BALL_RADIUS**2 / h**2)
        sphere = BALL_RADIUS * _fibonacci_sphere(n_sphere)
    else:
        g = random.normal(size=(400_000, 3))
        sphere = BALL_RADIUS * g / np.linalg.norm(g, axis=1, keepdims=True)
    parts.append(sphere[_inside(sphere, planes)])
    discs = [
        (np.array(pl[:3]) * HALF_CUBE, np.array(pl[:3]), FACE_DISC_RADIUS) for pl in planes[:3]
    ]
    discs.append((np.zeros(3), model.DIAGONAL.copy(), BALL_RADIUS))
    for centre, normal, radius in discs:
        if random is None:
            pts = _disc(centre, normal, radius, h)
        else:
            u, v = _plane_basis(normal)
            rr = radius * np.sqrt(random.uniform(size=100_000))
            t = random.uniform(0, 2 * math.pi, size=100_000)
            pts = centre + rr[:, None] * (np.cos(t)[:, None] * u + np.sin(t)[:, None] * v)
        parts.append(pts[_inside(pts, planes)])
    return parts


@lru_cache(maxsize=4)
def surface_samples(spacing: float) -> tuple[np.ndarray, float]:
    """Lower-half surface samples (P, 3) (local frame) and their covering radius (m).

    The upper half is the point reflection ``p -> -p`` of the lower half.
    """
    pts = np.concatenate(_surface_parts(spacing, None))
    probes = np.concatenate(_surface_parts(spacing, np.random.default_rng(12345)))
    dist, _ = cKDTree(pts).query(probes)
    return pts, float(dist.max()) * 1.1 + 1e-5


def lever_bound() -> np.ndarray:
    """Upper bound (m) of the distance of any point of submodule k from joint j's axis,
    shape (6, 8); 0 where joint j does not move submodule k."""
    axis_elements = [(0,), (0, 1), (1,), (2,), (2, 3), (3,)]
    first_moved = [1, 2, 3, 5, 6, 7]
    out = np.zeros((6, 8))
    for j in range(6):
        for k in range(first_moved[j], 8):
            e = k // 2
            out[j, k] = min(abs(e - a) for a in axis_elements[j]) * BOX + BALL_RADIUS
    return out


_LEVER = lever_bound()


@numba.njit(cache=True)
def _near(frac: float, reach: float) -> tuple[int, float]:  # pragma: no cover
    """Offset (-1, 0, +1) of the neighbour box within ``reach`` along one axis, and the gap."""
    if frac < reach:
        return -1, frac
    if BOX - frac < reach:
        return 1, BOX - frac
    return 0, 0.0


@numba.njit(cache=True)
def _mark(rot, centre, sign, pts, deep, reach, surely, maybe, entered, depths):  # type: ignore[no-untyped-def]
    """Mark the boxes of every sampled point of every pose (rot (M,3,3), centre (M,3),
    sign (M,) = +1 lower / -1 upper); returns False if a point leaves the grid."""
    g = GRID_HALF
    r2 = reach * reach
    for m in range(rot.shape[0]):
        s = sign[m]
        r00, r01, r02 = s * rot[m, 0, 0], s * rot[m, 0, 1], s * rot[m, 0, 2]
        r10, r11, r12 = s * rot[m, 1, 0], s * rot[m, 1, 1], s * rot[m, 1, 2]
        r20, r21, r22 = s * rot[m, 2, 0], s * rot[m, 2, 1], s * rot[m, 2, 2]
        cx, cy, cz = centre[m, 0] / BOX + 0.5, centre[m, 1] / BOX + 0.5, centre[m, 2] / BOX + 0.5
        for p in range(pts.shape[0]):
            px, py, pz = pts[p, 0] / BOX, pts[p, 1] / BOX, pts[p, 2] / BOX
            ux = cx + r00 * px + r01 * py + r02 * pz
            uy = cy + r10 * px + r11 * py + r12 * pz
            uz = cz + r20 * px + r21 * py + r22 * pz
            ix, iy, iz = math.floor(ux), math.floor(uy), math.floor(uz)
            if abs(ix) >= g or abs(iy) >= g or abs(iz) >= g:
                return False
            fx, fy, fz = (ux - ix) * BOX, (uy - iy) * BOX, (uz - iz) * BOX
            bx, by, bz = ix + g, iy + g, iz + g
            maybe[bx, by, bz] = True
            depth = min(fx, BOX - fx, fy, BOX - fy, fz, BOX - fz)
            if depth > deep:
                surely[bx, by, bz] = True
            if depth > 1e-7:
                entered[bx, by, bz] = True
            if depth > depths[bx, by, bz]:
                depths[bx, by, bz] = depth
            if depth >= reach:
                continue
            ox, dx = _near(fx, reach)
            oy, dy = _near(fy, reach)
            oz, dz = _near(fz, reach)
            for mask in range(1, 8):
                sx = mask & 1 != 0
                sy = mask & 2 != 0
                sz = mask & 4 != 0
                if (sx and ox == 0) or (sy and oy == 0) or (sz and oz == 0):
                    continue
                d2 = (dx * dx if sx else 0.0) + (dy * dy if sy else 0.0) + (dz * dz if sz else 0.0)
                if d2 < r2:
                    nx = bx + (ox if sx else 0)
                    ny = by + (oy if sy else 0)
                    maybe[nx, ny, bz + (oz if sz else 0)] = True
    return True


def _boxes(mask: np.ndarray) -> np.ndarray:
    return np.argwhere(mask) - GRID_HALF


def _subsampled(q: np.ndarray, k: int, max_step: float) -> np.ndarray:
    """Joint vectors (S, 6) at which submodule k is evaluated along trajectory q (T, 6)."""
    if len(q) < 2 or k == 0:
        return q[:1]
    dq = np.diff(q, axis=0)
    motion = np.abs(dq) @ _LEVER[:, k]
    n = np.maximum(1, np.ceil(motion / max_step)).astype(np.int64)
    idx = np.repeat(np.arange(len(dq)), n)
    starts = np.cumsum(n) - n
    i = np.arange(len(idx)) - np.repeat(starts, n)
    f = (i + 1) / n[idx]
    return np.concatenate([q[:1], q[idx] + f[:, None] * dq[idx]])


def reference_clouds(
    q_from: np.ndarray,
    q_to: np.ndarray,
    connection: Connection | str,
    settings: ReferenceSettings = ReferenceSettings(),
    motion: MotionSettings = DEFAULT_MOTION,
) -> list[ReferenceCloud]:
    """Reference ``surely`` / ``maybe`` sets of N moves (rad), shape (N, 6) each."""
    conn = Connection.parse(connection)
    a = as_joint_batch(q_from, "q_from")
    b = as_joint_batch(q_to, "q_to")
    traj = simulate_moves(a, b, motion)
    pts, cover = surface_samples(settings.spacing)
    error = cover + settings.max_step / 2
    out = []
    for i in range(len(a)):
        _, q = traj.single(i)
        rots, centres, signs = [], [], []
        for k in range(8):
            qs = _subsampled(q, k, settings.max_step)
            r, c = submodule_poses(qs, conn)
            rots.append(r[:, k])
            centres.append(c[:, k])
            signs.append(np.full(len(qs), -1.0 if model.SUBMODULE_IS_UPPER[k] else 1.0))
        rot = np.ascontiguousarray(np.concatenate(rots))
        centre = np.ascontiguousarray(np.concatenate(centres))
        size = 2 * GRID_HALF + 1
        surely = np.zeros((size, size, size), dtype=np.bool_)
        maybe = np.zeros((size, size, size), dtype=np.bool_)
        entered = np.zeros((size, size, size), dtype=np.bool_)
        depths = np.zeros((size, size, size))
        ok = _mark(rot, centre, np.concatenate(signs), pts, settings.deep,
                   settings.accuracy + error, surely, maybe, entered, depths)
        if not ok:
            raise ValueError(f"move {i}: a point left the reference grid ±{GRID_HALF}")
        out.append(ReferenceCloud(_boxes(surely), _boxes(maybe), _boxes(entered),
                                  depths[entered], error, len(rot)))
    return out
