"""Passive plates (report 2.5): their geometry, the boxes they occupy and sweep.

A plate is a square slab ``PLATE_SIZE`` = 0.22 × 0.22 × 0.0016 m with one connector at
the centre of its top face. **Plate frame** (``plate2world``, (4, 4)): origin at that
connector, x = the connector's outward normal (up for a plate lying on the floor),
y and z along the plate's edges; the slab is ``-t <= x <= 0``, ``|y|, |z| <= a/2``.

- A plate **lying** on the floor is an obstacle: :func:`plate_boxes` gives the boxes whose
  interior it enters by more than the tolerance (the exact separating-axis test of a
  box against a box).
- A plate **held** by a connector is part of the moving body: it is locked face to face
  with the connector, so its frame is the connector frame turned by π about the
  connector's third axis (:data:`PLATE2CONNECTOR`); the slab lies in front of the
  connector, ``0 <= x <= t`` in the connector frame. :func:`swept_plate_boxes` gives the
  boxes it sweeps during a move, conservatively (the motion between samples is
  bounded: every sample's slab is inflated by half the largest displacement of a plate
  point to the next sample, and the samples are subdivided until that is below the
  accuracy).

The hand-over of 2.5 (:func:`roombots.programs.handover.handover_program`) uses these.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from roombots import model
from roombots.model.backward import backward_kinematics
from roombots.model.constants import BOX, HALF_CUBE, Connection, FloatArray, IntArray
from roombots.model.ik import IKSettings
from roombots.model.kinematics import Kinematics, as_joint_batch, forward_kinematics
from roombots.model.motion import DEFAULT_MOTION, MotionSettings, simulate_moves

PLATE_SIDE: float = model.PLATE_SIZE[0]
"""Side of the square plate (m)."""
PLATE_THICKNESS: float = model.PLATE_SIZE[2]
"""Thickness of the plate (m)."""

PLATE_IK = IKSettings(position_tolerance=1e-5, orientation_tolerance=1e-5)
"""IK settings for plate poses: a plate lies flush on the floor, so the end connector must
sit on it to well under the cloud's contact margin (0.1 mm)."""

PLATE2CONNECTOR = np.diag([-1.0, -1.0, 1.0, 1.0])
"""Pose of a held plate's frame in the holding connector's frame, (4, 4): a half turn
about the connector's third axis (normals opposite, face to face)."""


@dataclass(frozen=True)
class PlateSettings:
    """Parameters of plate handling (defaults beside them)."""

    side: float = PLATE_SIDE
    thickness: float = PLATE_THICKNESS
    grab_distance: float = 0.006
    """``grab`` needs a plate connector within this distance of the free end (m)."""
    grab_angle: float = 0.1
    """... and the two normals opposite within this angle (rad)."""
    contact_distance: float = 0.02
    """A lying plate is not an obstacle for a move that starts or ends with the free end
    connector this close to its connector, facing it (docking onto it, leaving it) (m)."""
    tolerance: float = 0.0
    """A box counts when the plate enters it by more than this (m)."""
    accuracy: float = 0.002
    """Swept boxes: a box is only added if the plate comes within about this of it (m)."""
    contact_margin: float = 1e-4
    """Contact that enters a box by less than this (m) on top of ``tolerance`` does not count
    (a plate lying flush on the floor is not in the floor's boxes), as in
    :class:`roombots.clouds.api.CloudSettings`."""

    def __post_init__(self) -> None:
        for name in ("side", "thickness", "grab_distance", "grab_angle", "accuracy",
                     "contact_distance"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name}: expected a finite number > 0, got {value!r}")
        if not self.tolerance >= 0:
            raise ValueError(f"tolerance: expected >= 0 m, got {self.tolerance}")
        if not 0 <= self.contact_margin <= self.accuracy / 2:
            raise ValueError(f"contact_margin: expected 0..accuracy/2 m, got "
                             f"{self.contact_margin}")

    @property
    def box_tolerance(self) -> float:
        """What a box is shrunk by before the overlap test (m)."""
        return self.tolerance + self.contact_margin

    @property
    def half_extents(self) -> FloatArray:
        """Half extents of the slab along the plate frame's axes, shape (3,)."""
        return np.array([self.thickness / 2, self.side / 2, self.side / 2])


DEFAULT_PLATES = PlateSettings()


def plate_on_floor(
    box: npt.ArrayLike, roll: float = 0.0, settings: PlateSettings = DEFAULT_PLATES
) -> FloatArray:
    """``plate2world`` (4, 4) of a plate lying on the floor under box ``(x, y, z)``.

    The floor under a box is its bottom side, at height ``(z - 1/2)·BOX``; the plate's
    connector is at the centre of its top face, ``thickness`` above it; ``roll`` (π/2
    units) turns the plate about +z.
    """
    b = np.asarray(box, dtype=np.float64)
    if b.shape != (3,) or not np.all(np.isfinite(b)):
        raise ValueError(f"box: expected 3 finite numbers, got {np.asarray(box).tolist()}")
    if not math.isfinite(roll):
        raise ValueError(f"roll: expected a finite number, got {roll}")
    r = roll * math.pi / 2
    c, s = math.cos(r), math.sin(r)
    t = np.eye(4)
    t[:3, :3] = np.array([[0.0, c, -s], [0.0, s, c], [1.0, 0.0, 0.0]])
    t[:3, 3] = [b[0] * BOX, b[1] * BOX, (b[2] - 0.5) * BOX + settings.thickness]
    return t


def slab_obb(plate2world: FloatArray, settings: PlateSettings = DEFAULT_PLATES
             ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Centres (K, 3), rotations (K, 3, 3) and half extents (3,) of plates (K, 4, 4) or (4, 4)."""
    t = np.asarray(plate2world, dtype=np.float64).reshape(-1, 4, 4)
    rot = t[:, :3, :3]
    centre = t[:, :3, 3] - rot[:, :, 0] * (settings.thickness / 2)
    return centre, rot, settings.half_extents


def obb_box_overlap(
    centre: FloatArray, rot: FloatArray, half: FloatArray, boxes: IntArray, tolerance: float
) -> npt.NDArray[np.bool_]:
    """Whether each oriented box enters grid box ``boxes`` by more than ``tolerance``.

    ``centre`` (K, 3), ``rot`` (K, 3, 3) (columns = the box's axes), ``half`` (K, 3),
    ``boxes`` (K, 3) integer grid boxes; exact separating-axis test (15 axes) of the
    oriented box against the grid box shrunk by ``tolerance``. Returns (K,).
    """
    e = BOX / 2 - tolerance
    d = centre - boxes * BOX
    axes_a = np.broadcast_to(np.eye(3), rot.shape)  # grid axes as rows
    axes_b = rot.swapaxes(1, 2)  # OBB axes as rows
    cross = np.cross(axes_a[:, :, None, :], axes_b[:, None, :, :]).reshape(len(d), 9, 3)
    axes = np.concatenate([axes_a, axes_b, cross], axis=1)  # (K, 15, 3)
    norm = np.linalg.norm(axes, axis=2)
    valid = norm > 1e-9
    axes = axes / np.where(valid, norm, 1.0)[:, :, None]
    dist = np.abs(np.einsum("kad,kd->ka", axes, d))
    r_grid = e * np.abs(axes).sum(axis=2)
    r_obb = np.einsum("kab,kb->ka", np.abs(axes @ rot), half)
    separated = valid & (dist >= r_grid + r_obb - 1e-12)
    return ~separated.any(axis=1)


_OFFSETS = np.array(np.meshgrid(*[np.arange(-3, 4)] * 3, indexing="ij")).reshape(3, -1).T


def obb_boxes(
    centre: FloatArray, rot: FloatArray, half: FloatArray, tolerance: float = 0.0
) -> IntArray:
    """Grid boxes entered (by more than ``tolerance``) by any of K oriented boxes.

    ``centre`` (K, 3), ``rot`` (K, 3, 3), ``half`` (K, 3) or (3,) (each half extent below
    ``1.5·BOX``). Returns the boxes (M, 3), sorted, without duplicates.
    """
    c = np.asarray(centre, dtype=np.float64).reshape(-1, 3)
    r = np.asarray(rot, dtype=np.float64).reshape(-1, 3, 3)
    h = np.broadcast_to(np.asarray(half, dtype=np.float64), c.shape)
    if np.any(h >= 1.5 * BOX):
        raise ValueError(f"half: expected half extents below {1.5 * BOX} m, got {h.max()}")
    # Axis-aligned bounds first (cheap), then the exact test on what is left.
    reach = np.einsum("kij,kj->ki", np.abs(r), h)
    base = np.rint(c / BOX).astype(np.int64)
    cand = base[:, None, :] + _OFFSETS[None]
    lo = (c - reach)[:, None, :]
    hi = (c + reach)[:, None, :]
    e = BOX / 2 - tolerance
    aabb = ((cand * BOX + e > lo) & (cand * BOX - e < hi)).all(axis=2)
    k_idx, o_idx = np.nonzero(aabb)
    if len(k_idx) == 0:
        return np.zeros((0, 3), dtype=np.int64)
    boxes = cand[k_idx, o_idx]
    hit = obb_box_overlap(c[k_idx], r[k_idx], h[k_idx], boxes, tolerance)
    out = boxes[hit]
    if len(out) == 0:
        return np.zeros((0, 3), dtype=np.int64)
    return np.unique(out, axis=0)


def plate_boxes(plate2world: npt.ArrayLike, settings: PlateSettings = DEFAULT_PLATES) -> IntArray:
    """Boxes (M, 3) whose interior a plate at ``plate2world`` (4, 4) enters."""
    centre, rot, half = slab_obb(np.asarray(plate2world, dtype=np.float64), settings)
    return obb_boxes(centre, rot, half, settings.box_tolerance)


# --- Held plates ------------------------------------------------------------------


def chain_kinematics(q: FloatArray, connection: Connection | str, backward: bool) -> Kinematics:
    """Kinematics of ``q`` (N, 6) in the forward or the backward root frame."""
    return backward_kinematics(q, connection) if backward else forward_kinematics(q, connection)


def connector_transforms(kin: Kinematics, connector: int) -> FloatArray:
    """Poses ``connector2root`` (N, 4, 4) of connector ``connector`` (0..19)."""
    t = np.zeros((len(kin.q), 4, 4))
    t[:, :3, :3] = kin.connector2root[:, connector]
    t[:, :3, 3] = kin.connector_positions_root[:, connector]
    t[:, 3, 3] = 1.0
    return t


# Upper bound of the distance from joint j's axis to the free end connector: the
# axis passes through the centre of element _AXIS_ELEMENT[chain][j].
_AXIS_ELEMENT = {False: np.array([0, 1, 1, 2, 3, 3]), True: np.array([0, 0, 1, 2, 2, 3])}


def lever_arms(backward: bool, settings: PlateSettings = DEFAULT_PLATES) -> FloatArray:
    """Upper bound (m) on the distance of any point of a plate held by the free end
    connector from each joint's axis, shape (6,)."""
    free_element = 0 if backward else 3
    steps = np.abs(_AXIS_ELEMENT[backward] - free_element)
    radius = math.hypot(settings.side / 2 * math.sqrt(2.0), settings.thickness)
    return steps * BOX + HALF_CUBE + radius


def subdivide(q: FloatArray, lever: FloatArray, step: float) -> tuple[FloatArray, FloatArray]:
    """Joint samples (T, 6) subdivided linearly so that no point moves more than ``step``
    between consecutive samples; returns the samples (S, 6) and the bound of the
    displacement of each sample to its neighbours (S,)."""
    if len(q) < 2:
        return q.copy(), np.zeros(len(q))
    dq = np.abs(np.diff(q, axis=0))
    bound = dq @ lever
    n_sub = np.maximum(1, np.ceil(bound / step)).astype(np.int64)
    parts = [q[:1]]
    seg_bound = [np.zeros(1)]
    for t in range(len(dq)):
        f = (np.arange(1, n_sub[t] + 1) / n_sub[t])[:, None]
        parts.append(q[t] + f * (q[t + 1] - q[t]))
        seg_bound.append(np.full(n_sub[t], bound[t] / n_sub[t]))
    samples = np.concatenate(parts)
    d = np.concatenate(seg_bound)  # d[i]: bound on the interval (i-1, i)
    near = np.maximum(d, np.append(d[1:], 0.0))
    return samples, near


def swept_plate_boxes(
    q_path: npt.ArrayLike,
    connection: Connection | str,
    connector: int,
    backward: bool = False,
    settings: PlateSettings = DEFAULT_PLATES,
    motion: MotionSettings = DEFAULT_MOTION,
) -> IntArray:
    """Boxes (M, 3) a plate held by ``connector`` sweeps while the metamodule moves
    through the joint vectors ``q_path`` (rad), shape (K, 6), under the motion law.

    In the forward root frame, or the backward one when ``backward``; conservative
    (see the module docstring), tight to about ``settings.accuracy``.
    """
    path = as_joint_batch(q_path, "q_path")
    samples = [path[:1]]
    if len(path) >= 2:
        traj = simulate_moves(path[:-1], path[1:], motion)
        for i in range(len(path) - 1):
            samples.append(traj.single(i)[1][1:])
    q = np.concatenate(samples)
    q_fine, near = subdivide(q, lever_arms(backward, settings), settings.accuracy)
    kin = chain_kinematics(q_fine, connection, backward)
    plate2root = connector_transforms(kin, connector) @ PLATE2CONNECTOR
    centre, rot, half = slab_obb(plate2root, settings)
    inflated = half[None, :] + near[:, None] / 2
    return obb_boxes(centre, rot, inflated, settings.box_tolerance)


def held_plate_pose(
    q: npt.ArrayLike, connection: Connection | str, connector: int, backward: bool = False
) -> FloatArray:
    """``plate2root`` (4, 4) of a plate held by ``connector`` at joint vector ``q`` (6,)."""
    kin = chain_kinematics(as_joint_batch(q), connection, backward)
    result: FloatArray = connector_transforms(kin, connector)[0] @ PLATE2CONNECTOR
    return result
