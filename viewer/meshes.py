"""Triangle meshes the viewer draws: submodule halves, boxes, the end-connector marker.

A submodule is ball (r = 0.064) ∩ cube (side 0.11) cut by the plane through the
element centre perpendicular to the diagonal ``n = (1,1,1)/√3`` (ROOMBOTS_MODEL.md,
"Parts"); the lower half is ``n·p < 0``. When the model package provides its own
solids (``roombots/model/solids.py``) they are used; otherwise the halves are built here
with manifold3d.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from roombots import model
from roombots.model.constants import FloatArray, IntArray


@dataclass(frozen=True)
class MeshSettings:
    """Resolution of the drawn solids."""

    sphere_segments: int = 48
    """Segments along the ball's circumference (rounded up to a multiple of 4)."""


@dataclass(frozen=True)
class TriMesh:
    """A triangle mesh in its local frame.

    Attributes:
        vertices: shape (V, 3), float32, metres.
        faces: shape (F, 3), uint32 vertex indices.
        source: where it came from (``"roombots.model.solids"`` or ``"viewer.meshes"``).
    """

    vertices: FloatArray
    faces: IntArray
    source: str

    @property
    def volume(self) -> float:
        """Enclosed volume (m³) by the divergence theorem (the mesh is closed)."""
        v = self.vertices.astype(np.float64)[self.faces]
        return float(np.einsum("ij,ij->i", v[:, 0], np.cross(v[:, 1], v[:, 2])).sum() / 6.0)


def _from_solids(upper: bool) -> TriMesh | None:
    """The model package's submodule solid (``roombots.model.solids.submodule_mesh``)."""
    try:
        from roombots.model.solids import submodule_mesh as solid_mesh
    except ImportError:  # an older model package: build it here
        return None
    mesh = solid_mesh(upper)
    vertices = np.asarray(mesh.vertices, dtype=np.float32)
    faces = np.asarray(mesh.faces, dtype=np.uint32)
    return TriMesh(vertices, faces, "roombots.model.solids")


@lru_cache(maxsize=4)
def submodule_mesh(upper: bool, settings: MeshSettings = MeshSettings()) -> TriMesh:
    """Watertight mesh of one submodule in its element's local frame.

    ``upper`` selects the ``n·p > 0`` half, else the ``n·p < 0`` half.
    """
    found = _from_solids(upper)
    if found is not None:
        return found
    import manifold3d

    ball = manifold3d.Manifold.sphere(model.BALL_RADIUS, settings.sphere_segments)
    cube = manifold3d.Manifold.cube((model.CUBE, model.CUBE, model.CUBE), True)
    n = model.DIAGONAL if upper else -model.DIAGONAL
    half = (ball ^ cube).trim_by_plane(tuple(float(x) for x in n), 0.0)
    mesh = half.to_mesh()
    vertices = np.asarray(mesh.vert_properties, dtype=np.float32)[:, :3]
    faces = np.asarray(mesh.tri_verts, dtype=np.uint32)
    return TriMesh(vertices, faces, "viewer.meshes")


def box_mesh(half_extents: tuple[float, float, float] = (0.5, 0.5, 0.5)) -> TriMesh:
    """Axis-aligned box centred on the origin (12 triangles, outward winding)."""
    hx, hy, hz = half_extents
    corners = np.array(
        [[x, y, z] for x in (-hx, hx) for y in (-hy, hy) for z in (-hz, hz)], dtype=np.float32
    )
    faces = np.array(
        [
            [0, 1, 3], [0, 3, 2],  # -x
            [4, 6, 7], [4, 7, 5],  # +x
            [0, 4, 5], [0, 5, 1],  # -y
            [2, 3, 7], [2, 7, 6],  # +y
            [0, 2, 6], [0, 6, 4],  # -z
            [1, 5, 7], [1, 7, 3],  # +z
        ],
        dtype=np.uint32,
    )
    return TriMesh(corners, faces, "viewer.meshes")


def disc_mesh(radius: float, thickness: float, segments: int = 32) -> TriMesh:
    """Closed disc (a short cylinder) whose axis is local +x, from x=0 to x=thickness."""
    a = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)
    ring = np.stack([np.zeros_like(a), radius * np.cos(a), radius * np.sin(a)], axis=1)
    bottom = ring
    top = ring + np.array([thickness, 0.0, 0.0])
    vertices = np.concatenate(
        [bottom, top, [[0.0, 0.0, 0.0], [thickness, 0.0, 0.0]]]
    ).astype(np.float32)
    cb, ct = 2 * segments, 2 * segments + 1
    faces = []
    for i in range(segments):
        j = (i + 1) % segments
        faces += [[i, j, j + segments], [i, j + segments, i + segments]]
        faces += [[cb, j, i], [ct, i + segments, j + segments]]
    return TriMesh(vertices, np.asarray(faces, dtype=np.uint32), "viewer.meshes")
