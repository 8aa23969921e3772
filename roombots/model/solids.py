"""The submodule solid: ball ∩ cube ∩ half-space, exactly, and as a triangle mesh.

A submodule (half element) in its local frame is the ball of radius
``BALL_RADIUS`` minus four flat caps: three cube faces and the cut plane through
the centre perpendicular to the diagonal ``n``. The planes are
:data:`roombots.model.constants.LOWER_HALF_PLANES` (the ``n·p < 0`` half) and
:data:`roombots.model.constants.UPPER_HALF_PLANES` (rows ``m_x, m_y, m_z, a``: inside
when ``m·p <= a``). The caps never meet inside the ball, which makes the exact
signed distance simple:

- inside (every constraint holds): ``max(|p| - r, max_i(m_i·p - a_i))``;
- outside the ball, if the radial projection ``r·p/|p|`` satisfies every
  plane: ``|p| - r``;
- otherwise ``p`` is over cap ``i``: the distance to the flat disc ``i`` (``p``
  projected on plane ``i`` and clamped to the disc of radius
  ``sqrt(r² - a_i²)`` centred at ``a_i·m_i``).

Meshes come from manifold3d (geodesic sphere ∩ cube, trimmed by the cut plane)
as watertight :class:`trimesh.Trimesh`, cached.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import numpy.typing as npt
import trimesh

from roombots import model
from roombots.model.constants import BALL_RADIUS, CUBE, BoolArray, Connection, FloatArray


@dataclass(frozen=True)
class MeshSettings:
    """Tessellation of the meshes."""

    sphere_segments: int = 96
    """Segments along a diameter of the geodesic sphere (rounded up to a multiple of 4)."""

    def __post_init__(self) -> None:
        if self.sphere_segments < 8:
            raise ValueError(f"sphere_segments: expected >= 8, got {self.sphere_segments}")


DEFAULT_MESH = MeshSettings()


def planes(upper: bool) -> FloatArray:
    """The four planes (m_x, m_y, m_z, a) of a half, shape (4, 4)."""
    return model.UPPER_HALF_PLANES if upper else model.LOWER_HALF_PLANES


def _as_points(points: npt.ArrayLike) -> FloatArray:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points: expected shape (N, 3), got {p.shape}")
    return p


def contains_local(points: npt.ArrayLike, upper: bool) -> BoolArray:
    """Whether each point (local frame of its submodule) is in the solid, shape (N, 3) -> (N,).

    Closed set: points on the surface count as inside.
    """
    p = _as_points(points)
    pl = planes(upper)
    inside_planes = (p @ pl[:, :3].T <= pl[:, 3]).all(axis=1)
    return inside_planes & ((p * p).sum(axis=1) <= BALL_RADIUS**2)


def signed_distance_local(points: npt.ArrayLike, upper: bool) -> FloatArray:
    """Exact signed distance (m) to the solid (negative inside), shape (N, 3) -> (N,)."""
    p = _as_points(points)
    pl = planes(upper)
    m, a = pl[:, :3], pl[:, 3]
    r = BALL_RADIUS
    norm = np.linalg.norm(p, axis=1)
    v = p @ m.T - a  # (N, 4)
    inside = (v.max(axis=1) <= 0.0) & (norm <= r)
    out = np.maximum(norm - r, v.max(axis=1))
    # Outside: radial projection on the sphere (or the point itself inside the ball).
    scale = np.where(norm > r, r / np.maximum(norm, 1e-300), 1.0)
    proj = p * scale[:, None]
    w = proj @ m.T - a
    over_cap = ~inside & (w.max(axis=1) > 0.0)
    sphere = ~inside & ~over_cap
    out[sphere] = norm[sphere] - r
    if over_cap.any():
        idx = np.nonzero(over_cap)[0]
        cap = np.argmax(w[idx], axis=1)
        mi, ai = m[cap], a[cap]
        pi = p[idx]
        rho = np.sqrt(r * r - ai * ai)
        centre = ai[:, None] * mi
        in_plane = pi - ((pi * mi).sum(axis=1) - ai)[:, None] * mi - centre
        radial = np.linalg.norm(in_plane, axis=1)
        shrink = np.where(radial > rho, rho / np.maximum(radial, 1e-300), 1.0)
        nearest = centre + in_plane * shrink[:, None]
        out[idx] = np.linalg.norm(pi - nearest, axis=1)
    return out


def _root_to_local(
    points: npt.ArrayLike, sub2root: npt.ArrayLike, centres_root: npt.ArrayLike
) -> FloatArray:
    """Points (N, 3) in the frames of M submodules, shape (M, N, 3)."""
    p = _as_points(points)
    rot = np.asarray(sub2root, dtype=np.float64)
    c = np.asarray(centres_root, dtype=np.float64)
    if rot.shape == (3, 3):
        rot = rot[None]
    if c.shape == (3,):
        c = c[None]
    if rot.ndim != 3 or rot.shape[1:] != (3, 3) or c.shape != (len(rot), 3):
        raise ValueError(
            f"sub2root, centres_root: expected shapes (M, 3, 3) and (M, 3), "
            f"got {rot.shape} and {c.shape}"
        )
    # local = R^T (p - c); row form: (p - c) @ R
    return (p[None] - c[:, None]) @ rot


def _upper_flags(upper: bool | npt.ArrayLike, m: int) -> BoolArray:
    flags = np.broadcast_to(np.asarray(upper, dtype=bool), (m,))
    return np.asarray(flags)


def contains_root(
    points: npt.ArrayLike, sub2root: npt.ArrayLike, centres_root: npt.ArrayLike,
    upper: bool | npt.ArrayLike,
) -> BoolArray:
    """Whether root-frame points (N, 3) are in each of M placed submodules, shape (M, N).

    ``sub2root`` (M, 3, 3) or (3, 3), ``centres_root`` (M, 3) or (3,) (the
    element centre), ``upper`` a bool or (M,) bools (the ``n·p > 0`` half).
    """
    local = _root_to_local(points, sub2root, centres_root)
    flags = _upper_flags(upper, len(local))
    return np.stack([contains_local(lp, bool(u)) for lp, u in zip(local, flags, strict=True)])


def signed_distance_root(
    points: npt.ArrayLike, sub2root: npt.ArrayLike, centres_root: npt.ArrayLike,
    upper: bool | npt.ArrayLike,
) -> FloatArray:
    """Signed distances (m) of root-frame points (N, 3) to each of M placed submodules, (M, N)."""
    local = _root_to_local(points, sub2root, centres_root)
    flags = _upper_flags(upper, len(local))
    return np.stack(
        [signed_distance_local(lp, bool(u)) for lp, u in zip(local, flags, strict=True)]
    )


# --- Meshes ----------------------------------------------------------------------


def _trimesh_from_manifold(solid: object) -> trimesh.Trimesh:
    mesh = solid.to_mesh()  # type: ignore[attr-defined]
    out = trimesh.Trimesh(
        vertices=np.asarray(mesh.vert_properties, dtype=np.float64)[:, :3],
        faces=np.asarray(mesh.tri_verts, dtype=np.int64),
        process=True,
    )
    return out


def _element_manifold(settings: MeshSettings) -> object:
    import manifold3d

    ball = manifold3d.Manifold.sphere(BALL_RADIUS, settings.sphere_segments)
    cube = manifold3d.Manifold.cube((CUBE, CUBE, CUBE), True)
    return ball ^ cube


@lru_cache(maxsize=8)
def _element_mesh_cached(settings: MeshSettings) -> trimesh.Trimesh:
    return _trimesh_from_manifold(_element_manifold(settings))


@lru_cache(maxsize=16)
def _submodule_mesh_cached(upper: bool, settings: MeshSettings) -> trimesh.Trimesh:
    n = model.DIAGONAL
    normal = n if upper else -n
    solid = _element_manifold(settings).trim_by_plane(  # type: ignore[attr-defined]
        tuple(float(x) for x in normal), 0.0
    )
    return _trimesh_from_manifold(solid)


def element_mesh(settings: MeshSettings = DEFAULT_MESH) -> trimesh.Trimesh:
    """Watertight mesh of an element (ball ∩ cube), local frame (a fresh copy)."""
    return _element_mesh_cached(settings).copy()


def submodule_mesh(upper: bool, settings: MeshSettings = DEFAULT_MESH) -> trimesh.Trimesh:
    """Watertight mesh of a submodule (the ``n·p > 0`` half if ``upper``), local frame (copy)."""
    return _submodule_mesh_cached(bool(upper), settings).copy()


def metamodule_meshes(
    q: npt.ArrayLike,
    connection: Connection | str = model.DEFAULT_CONNECTION,
    settings: MeshSettings = DEFAULT_MESH,
) -> list[trimesh.Trimesh]:
    """The 8 submodule meshes of joint vector ``q`` (6,) (rad), placed by FK in the root frame."""
    from roombots.model.kinematics import forward_kinematics

    qa = np.asarray(q, dtype=np.float64)
    if qa.shape != (6,):
        raise ValueError(f"q: expected shape (6,), got {qa.shape}")
    fk = forward_kinematics(qa, connection)
    meshes = []
    for k in range(model.N_SUBMODULES):
        t = np.eye(4)
        t[:3, :3] = fk.sub2root[0, k]
        t[:3, 3] = fk.sub_centres_root[0, k]
        mesh = submodule_mesh(bool(model.SUBMODULE_IS_UPPER[k]), settings)
        mesh.apply_transform(t)
        meshes.append(mesh)
    return meshes
