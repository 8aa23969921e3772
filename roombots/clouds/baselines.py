"""The report's two cloud methods, re-implemented as baselines for comparison.

Neither is the product (:func:`roombots.clouds.api.compute_clouds`): both only look at the
poses sampled every ``dt`` by the motion law, so neither is conservative between
samples, and the {sphere + cube} test is approximate even at a sample.

- **Mesh** (report 3.2.2, Laprade): about 1000 points on the surface of each moving
  submodule; at each sampled pose every point adds the box it lies in. The points are
  pulled 1 µm inside the solid so that a flat face lying on a box face does not add the
  neighbour box by rounding.
- **{sphere + cube}** (report 3.4): at each sampled pose, for each element and each
  nearby box: the box is hit if it meets the element's inscribed sphere (condition 1);
  else, if it meets the element's sphere (the sphere-box cases of 3.4.3), it is hit when a
  corner or edge midpoint of one of the element's two half cubes lies in the box, or a
  corner of the box lies in one of the half cubes (3.4.4).

Same inputs and outputs as :func:`~roombots.clouds.api.compute_clouds` (no self-collision
check: ``self_collision`` is always ``None``).
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from roombots import model
from roombots.clouds.api import Cloud
from roombots.model.constants import BALL_RADIUS, BOX, HALF_CUBE, Connection, FloatArray, IntArray
from roombots.model.kinematics import as_joint_batch, submodule_poses
from roombots.model.motion import DEFAULT_MOTION, MotionSettings, simulate_moves

_OFFSETS = np.array(list(itertools.product((-1, 0, 1), repeat=3)), dtype=np.int64)


@dataclass(frozen=True)
class BaselineSettings:
    """Parameters of the baselines (report defaults)."""

    motion: MotionSettings = field(default_factory=lambda: DEFAULT_MOTION)
    mesh_points: int = 1000
    """Approximate number of mesh points per submodule."""
    batch_samples: int = 4096
    """Poses evaluated at once (memory bound)."""

    def __post_init__(self) -> None:
        if self.mesh_points < 20:
            raise ValueError(f"mesh_points: expected >= 20, got {self.mesh_points}")


DEFAULT_BASELINE = BaselineSettings()


@dataclass(frozen=True)
class BaselineTiming:
    """Clouds of a batch with the wall time and the number of poses evaluated."""

    clouds: list[Cloud]
    elapsed_s: float
    n_poses: int


# --- the mesh --------------------------------------------------------------------------

def mesh_points(n: int = 1000) -> FloatArray:
    """About ``n`` points on the surface of the lower half submodule (local frame),
    shape (P, 3); the upper half is ``-p``. Points are 1 µm inside the solid."""
    planes = model.LOWER_HALF_PLANES
    # area shares: spherical part ~40%, three face discs ~26%, cut disc ~34%
    n_sphere = max(8, round(0.48 * n / 0.5))  # half of the Fibonacci sphere is kept
    i = np.arange(n_sphere) + 0.5
    z = 1.0 - 2.0 * i / n_sphere
    phi = math.pi * (1.0 + math.sqrt(5.0)) * i
    r = np.sqrt(1.0 - z * z)
    sphere = BALL_RADIUS * np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)
    keep = np.all(sphere @ planes[:, :3].T <= planes[:, 3], axis=1)
    parts = [sphere[keep]]
    discs = [(pl[:3] * HALF_CUBE, pl[:3], model.FACE_DISC_RADIUS, 0.105 * n) for pl in planes[:3]]
    discs.append((np.zeros(3), planes[3, :3], BALL_RADIUS, 0.41 * n))
    golden = math.pi * (3.0 - math.sqrt(5.0))
    for centre, normal, radius, count in discs:
        m = max(4, round(count))
        helper = np.array([1.0, 0.0, 0.0]) if abs(normal[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        u = np.cross(normal, helper)
        u /= np.linalg.norm(u)
        v = np.cross(normal, u)
        k = np.arange(m) + 0.5
        rr = radius * np.sqrt(k / m)  # sunflower disc
        t = golden * k
        pts = centre + rr[:, None] * (np.cos(t)[:, None] * u + np.sin(t)[:, None] * v)
        parts.append(pts[np.all(pts @ planes[:, :3].T <= planes[:, 3] + 1e-12, axis=1)])
    pts = np.concatenate(parts)
    # pull 1 µm towards the inside (towards an interior point of the half)
    inner = -0.03 * model.DIAGONAL
    d = inner - pts
    return pts + 1e-6 * d / np.linalg.norm(d, axis=1, keepdims=True)


# --- the half cubes ---------------------------------------------------------------------

def half_cube_points() -> FloatArray:
    """Corners and edge midpoints of the lower half cube (local frame), shape (25, 3).

    The cube [-h, h]³ cut by the plane n·p = 0: 4 cube corners, the 6 vertices of the
    hexagonal cut (midpoints of 6 cube edges), and the midpoints of its 15 edges.
    """
    n = model.DIAGONAL
    h = HALF_CUBE
    corners = np.array(list(itertools.product((-h, h), repeat=3)))
    below = corners @ n < -1e-12
    verts = [c for c in corners[below]]
    edges = []
    for a, b in itertools.combinations(range(8), 2):
        if np.count_nonzero(corners[a] != corners[b]) != 1:
            continue
        pa, pb = corners[a], corners[b]
        sa, sb = pa @ n, pb @ n
        if sa > 0 and sb > 0:
            continue
        if sa < 0 and sb < 0:
            edges.append((pa, pb))
        else:
            cut = pa + (pb - pa) * (sa / (sa - sb))
            inside = pa if sa < 0 else pb
            edges.append((inside, cut))
    hexagon = [
        np.array(p, dtype=float) * h
        for p in ((1, -1, 0), (1, 0, -1), (0, 1, -1), (-1, 1, 0), (-1, 0, 1), (0, -1, 1))
    ]
    verts += hexagon
    edges += [(hexagon[i], hexagon[(i + 1) % 6]) for i in range(6)]
    mids = [(a + b) / 2 for a, b in edges]
    return np.array(verts + mids)


_HALF_CUBE_POINTS = half_cube_points()
_BOX_CORNERS = np.array(list(itertools.product((-0.5, 0.5), repeat=3))) * BOX


# --- shared driver ----------------------------------------------------------------------

def _poses(
    q_from: npt.ArrayLike, q_to: npt.ArrayLike, settings: BaselineSettings
) -> tuple[FloatArray, IntArray, FloatArray]:
    """Sampled joint vectors of all moves (S, 6), their move index (S,), durations (N,)."""
    a = as_joint_batch(q_from, "q_from")
    b = as_joint_batch(q_to, "q_to")
    if a.shape != b.shape:
        raise ValueError(f"q_from and q_to: expected the same shape, got {a.shape} and {b.shape}")
    traj = simulate_moves(a, b, settings.motion)
    n = traj.n_samples
    mask = np.arange(traj.q.shape[1])[None, :] < n[:, None]
    return traj.q[mask], np.repeat(np.arange(len(a)), n), traj.durations


_HALF = 8  # boxes -8..8 along each axis (the metamodule reaches < 4.2 boxes)
_KEY = 2 * _HALF + 1


def _encode(b: IntArray) -> IntArray:
    """Index of boxes (..., 3) in the (17, 17, 17) marking grid."""
    if np.abs(b).max(initial=0) > _HALF:
        raise ValueError(f"boxes: expected within ±{_HALF} of the root box")
    return ((b[..., 0] + _HALF) * _KEY + (b[..., 1] + _HALF)) * _KEY + (b[..., 2] + _HALF)


def _clouds_from_marks(marks: npt.NDArray[np.bool_], durations: FloatArray) -> list[Cloud]:
    """Clouds from a marking grid (N, 17³) (boxes come out sorted lexicographically)."""
    out = []
    for i in range(len(marks)):
        k = np.nonzero(marks[i])[0]
        boxes = np.stack([k // (_KEY * _KEY), (k // _KEY) % _KEY, k % _KEY], axis=1) - _HALF
        out.append(Cloud(boxes=boxes, duration_s=float(durations[i])))
    return out


# --- mesh method ---------------------------------------------------------------------------

def mesh_clouds_timed(
    q_from: npt.ArrayLike, q_to: npt.ArrayLike, connection: Connection | str,
    settings: BaselineSettings = DEFAULT_BASELINE,
) -> BaselineTiming:
    """Mesh-method clouds of N moves, with timing."""
    t0 = time.perf_counter()
    conn = Connection.parse(connection)
    qs, owner, durations = _poses(q_from, q_to, settings)
    pts = mesh_points(settings.mesh_points)
    sign = np.where(model.SUBMODULE_IS_UPPER, -1.0, 1.0)
    n = len(durations)
    marks = np.zeros((n, _KEY**3), dtype=np.bool_)
    marks[:, _encode(np.zeros(3, np.int64))] = True  # the root submodule's box
    for s in range(0, len(qs), settings.batch_samples // 8 + 1):
        sl = slice(s, s + settings.batch_samples // 8 + 1)
        rot, centre = submodule_poses(qs[sl], conn)
        # submodules 1..7 (the root submodule does not move)
        in_root = centre[:, 1:, None, :] + sign[None, 1:, None, None] * np.einsum(
            "skab,pb->skpa", rot[:, 1:], pts)
        boxes = np.rint(in_root / BOX).astype(np.int64)
        k = _encode(boxes).reshape(len(boxes), -1)
        marks[owner[sl][:, None], k] = True
    clouds = _clouds_from_marks(marks, durations)
    return BaselineTiming(clouds, time.perf_counter() - t0, len(qs))


def mesh_clouds(
    q_from: npt.ArrayLike, q_to: npt.ArrayLike, connection: Connection | str,
    settings: BaselineSettings = DEFAULT_BASELINE,
) -> list[Cloud]:
    """Mesh-method clouds of N moves from ``q_from`` to ``q_to`` (rad), shape (N, 6) each."""
    return mesh_clouds_timed(q_from, q_to, connection, settings).clouds


# --- {sphere + cube} method ------------------------------------------------------------------

def sphere_cube_clouds_timed(
    q_from: npt.ArrayLike, q_to: npt.ArrayLike, connection: Connection | str,
    settings: BaselineSettings = DEFAULT_BASELINE,
) -> BaselineTiming:
    """{sphere + cube}-method clouds of N moves, with timing."""
    t0 = time.perf_counter()
    conn = Connection.parse(connection)
    qs, owner, durations = _poses(q_from, q_to, settings)
    half = BOX / 2
    marks = np.zeros((len(durations), _KEY**3), dtype=np.bool_)
    sign = np.array([1.0, -1.0])  # lower, upper half of each element
    for s in range(0, len(qs), settings.batch_samples // 4 + 1):
        sl = slice(s, s + settings.batch_samples // 4 + 1)
        rot, centre = submodule_poses(qs[sl], conn)
        ns = len(rot)
        c = centre[:, ::2]  # element centres (S, 4, 3)
        rots = rot.reshape(ns, 4, 2, 3, 3)  # (S, element, half, 3, 3)
        cand = np.rint(c / BOX).astype(np.int64)[:, :, None, :] + _OFFSETS  # (S, 4, 27, 3)
        rel = cand * BOX - c[:, :, None, :]  # box centre relative to element centre
        arel = np.abs(rel)
        cond2 = (arel <= half + BALL_RADIUS).all(axis=-1)
        cond1 = np.linalg.norm(rel, axis=-1) < half + HALF_CUBE - 1e-9  # report: centres
        gap = np.maximum(arel - half, 0.0)
        sphere_hit = cond2 & (np.linalg.norm(gap, axis=-1) < BALL_RADIUS - 1e-9)
        todo = sphere_hit & ~cond1
        si, ei, bi = np.nonzero(todo)
        r = rots[si, ei]  # (M, 2, 3, 3)
        brel = rel[si, ei, bi]  # (M, 3) box centre rel. element centre, root frame
        # half-cube points in the root frame, relative to the box centre
        hp = sign[None, :, None, None] * np.einsum("mhab,pb->mhpa", r, _HALF_CUBE_POINTS)
        inside_box = (np.abs(hp - brel[:, None, None, :]) < half - 1e-9).all(axis=-1)
        hit_a = inside_box.any(axis=(1, 2))
        # box corners in each half cube's local frame (lower-half convention with sign)
        corners = brel[:, None, :] + _BOX_CORNERS[None]  # (M, 8, 3) rel. element centre
        local = sign[None, :, None, None] * np.einsum("mhba,mcb->mhca", r, corners)
        in_cube = (np.abs(local) < HALF_CUBE - 1e-9).all(axis=-1) & (local @ model.DIAGONAL < 0)
        hit_b = in_cube.any(axis=(1, 2))
        hit = cond1 & cond2
        hit[si, ei, bi] |= hit_a | hit_b
        hs, he, hb = np.nonzero(hit)
        marks[owner[sl][hs], _encode(cand[hs, he, hb])] = True
    clouds = _clouds_from_marks(marks, durations)
    return BaselineTiming(clouds, time.perf_counter() - t0, len(qs))


def sphere_cube_clouds(
    q_from: npt.ArrayLike, q_to: npt.ArrayLike, connection: Connection | str,
    settings: BaselineSettings = DEFAULT_BASELINE,
) -> list[Cloud]:
    """{sphere + cube} clouds of N moves from ``q_from`` to ``q_to`` (rad), shape (N, 6) each."""
    return sphere_cube_clouds_timed(q_from, q_to, connection, settings).clouds


def _path_cloud(method, q_path: npt.ArrayLike, connection: Connection | str,  # type: ignore[no-untyped-def]
                settings: BaselineSettings) -> Cloud:
    path = as_joint_batch(q_path, "q_path")
    if len(path) < 2:
        raise ValueError(f"q_path: expected at least 2 joint vectors, got {len(path)}")
    legs = method(path[:-1], path[1:], connection, settings)
    boxes = np.unique(np.concatenate([c.boxes for c in legs]), axis=0)
    return Cloud(boxes=boxes, duration_s=float(sum(c.duration_s for c in legs)))


def mesh_cloud(q_path: npt.ArrayLike, connection: Connection | str,
               settings: BaselineSettings = DEFAULT_BASELINE) -> Cloud:
    """Mesh-method cloud of a path through waypoints (K, 6) (rad)."""
    return _path_cloud(mesh_clouds, q_path, connection, settings)


def sphere_cube_cloud(q_path: npt.ArrayLike, connection: Connection | str,
                      settings: BaselineSettings = DEFAULT_BASELINE) -> Cloud:
    """{sphere + cube} cloud of a path through waypoints (K, 6) (rad)."""
    return _path_cloud(sphere_cube_clouds, q_path, connection, settings)
