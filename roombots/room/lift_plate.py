"""Large plates for cooperative lifts (issue 16): geometry, connectors, the plate's path.

A **large plate** is a slab ``lx × ly × t`` (e.g. 0.44 × 0.22 or 0.44 × 0.44 m, thickness as
the report's plate, 1.6 mm) lying on the floor of the room under box ``at = (x, y, z)``
like the ``plate`` instruction (:func:`roombots.programs.plates.plate_on_floor`): its top
face is ``t`` above the bottom side of that box, its centre above the box's centre, its long
side (``lx``) along the room's x axis turned by ``roll`` (π/2 units) about +z.

**Plate frame** (``plate2world``, (4, 4)), as for the small plate: origin at the centre of
the top face, x = the top face's outward normal (up when lying), y along the long side
(``lx``), z = x × y along ``ly``; the slab is ``-t <= x <= 0``, ``|y| <= lx/2``,
``|z| <= ly/2``.

**Connectors**: on the top face, ``1.5·BOX`` = 0.165 m either side of the centre along the
long axis (``(0, ±0.165, 0)`` in the plate frame, named ``"y-"`` and ``"y+"``); a plate
whose short side is also at least :data:`MIN_CONNECTOR_SIDE` gets two more at
``(0, 0, ±0.165)`` (``"z-"``, ``"z+"``). Each connector frame is the plate frame moved to
the connector (x = up). For a 0.44 m plate centred on a box boundary the connectors are over
the centres of its end boxes, so a metamodule standing on the floor one box beyond each end
grips one from above. A connector gripped at roll ``r`` holds the end connector at
``connector2world · Rx(r·π/2) · PLATE2CONNECTOR`` (face to face, see
:data:`roombots.programs.plates.PLATE2CONNECTOR`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.spatial.transform import Rotation, Slerp

from roombots.model.constants import BOX, FloatArray, IntArray
from roombots.programs.plates import (
    PLATE2CONNECTOR,
    PLATE_THICKNESS,
    PlateSettings,
    obb_boxes,
    plate_on_floor,
)

CONNECTOR_OFFSET: float = 1.5 * BOX
"""Distance of the plate connectors from the plate's centre (m)."""
MIN_CONNECTOR_SIDE: float = 2 * CONNECTOR_OFFSET + 0.03
"""A side must be at least this long (m) to carry connectors at ±1.5 boxes (the connector's
disc, 3 cm across, inside the plate)."""
MAX_PLATE_SIDE: float = 1.0
"""Largest side of a large plate (m)."""
MAX_PLATE_THICKNESS: float = 0.02
"""Largest thickness of a large plate (m)."""
CONNECTOR_NAMES: tuple[str, ...] = ("y-", "y+", "z-", "z+")


def rx(angle: float) -> FloatArray:
    """(4, 4) rotation by ``angle`` about x."""
    c, s = math.cos(angle), math.sin(angle)
    t = np.eye(4)
    t[1:3, 1:3] = [[c, -s], [s, c]]
    return t


def grip2connector(roll: int) -> FloatArray:
    """Pose (4, 4) of a gripping end connector in the plate connector's frame at roll ``roll``
    (π/2 units about the connector's normal)."""
    out: FloatArray = rx(roll * math.pi / 2) @ PLATE2CONNECTOR
    return out


@dataclass(frozen=True)
class LargePlate:
    """A large plate lying on the floor (see the module docstring).

    Attributes:
        size: (lx, ly, t) in metres, lx the long side.
        at: the box (x, y, z) it lies under (room box units, may be half-integers).
        roll: turn about +z in π/2 units (0..3).
        yaw: a further turn about the vertical through the plate's centre (rad, |yaw| <= π):
            where a lift in legs put it down (:mod:`roombots.room.lift_regrip`).
        passive_roll: a hardware proposal (docs/lift.md, "Passive joints in the loop"): each
            plate connector sits on a turntable, a passive revolute joint about its normal,
            so a grip constrains the end connector's position and normal only (5-D) and its
            roll follows the arm. Off (default): the rigid grip (6-D).
    """

    size: tuple[float, float, float] = (0.44, 0.22, PLATE_THICKNESS)
    at: tuple[float, float, float] = (0.0, 0.0, 1.0)
    roll: int = 0
    yaw: float = 0.0
    passive_roll: bool = False

    def __post_init__(self) -> None:
        size = tuple(float(v) for v in np.asarray(self.size, dtype=np.float64).ravel())
        if len(size) != 3 or not all(math.isfinite(v) for v in size):
            raise ValueError(f"plate.size: expected 3 finite numbers [lx, ly, t], got "
                             f"{list(size)}")
        lx, ly, t = size
        if not MIN_CONNECTOR_SIDE <= lx <= MAX_PLATE_SIDE:
            raise ValueError(f"plate.size: expected lx in {MIN_CONNECTOR_SIDE:.3f}.."
                             f"{MAX_PLATE_SIDE} m (connectors at ±{CONNECTOR_OFFSET} m), got "
                             f"{lx}")
        if not 0.05 <= ly <= lx:
            raise ValueError(f"plate.size: expected ly in 0.05..lx = {lx} m, got {ly}")
        if not 0 < t <= MAX_PLATE_THICKNESS:
            raise ValueError(f"plate.size: expected t in (0, {MAX_PLATE_THICKNESS}] m, got {t}")
        at = tuple(float(v) for v in np.asarray(self.at, dtype=np.float64).ravel())
        if len(at) != 3 or not all(math.isfinite(v) and abs(v) <= 1e4 for v in at):
            raise ValueError(f"plate.at: expected 3 finite box coordinates, got {list(at)}")
        if isinstance(self.roll, bool) or not float(self.roll).is_integer():
            raise ValueError(f"plate.roll: expected an integer (π/2 units), got {self.roll!r}")
        object.__setattr__(self, "size", size)
        object.__setattr__(self, "at", at)
        object.__setattr__(self, "roll", int(self.roll) % 4)
        yaw = float(self.yaw)
        if not (math.isfinite(yaw) and abs(yaw) <= math.pi + 1e-9):
            raise ValueError(f"plate.yaw: expected a finite angle in [-π, π] rad, got "
                             f"{self.yaw!r}")
        object.__setattr__(self, "yaw", yaw)
        if not isinstance(self.passive_roll, bool):
            raise ValueError(f"plate.passive_roll: expected true or false, got "
                             f"{self.passive_roll!r}")

    @property
    def thickness(self) -> float:
        return self.size[2]

    @property
    def half_extents(self) -> FloatArray:
        """Half extents along the plate frame's axes (x = normal), shape (3,)."""
        return np.array([self.size[2] / 2, self.size[0] / 2, self.size[1] / 2])

    @property
    def connector_names(self) -> tuple[str, ...]:
        four = self.size[1] >= MIN_CONNECTOR_SIDE
        return CONNECTOR_NAMES if four else CONNECTOR_NAMES[:2]

    def connector2plate(self, name: str) -> FloatArray:
        """Frame (4, 4) of connector ``name`` in the plate frame."""
        if name not in self.connector_names:
            raise ValueError(f"connector: expected one of {list(self.connector_names)}, got "
                             f"{name!r}")
        t = np.eye(4)
        axis = 1 if name[0] == "y" else 2
        t[axis, 3] = CONNECTOR_OFFSET * (1 if name[1] == "+" else -1)
        return t

    def rest2world(self) -> FloatArray:
        """``plate2world`` (4, 4) of the plate lying where it is."""
        out = plate_on_floor(self.at, self.roll, PlateSettings(thickness=self.thickness))
        return turn_about_z(out, self.yaw) if self.yaw else out

    def connectors_world(self, plate2world: npt.ArrayLike | None = None) -> dict[str, FloatArray]:
        """Every connector's frame (4, 4) in the room for a plate pose (default: lying)."""
        p = self.rest2world() if plate2world is None else np.asarray(plate2world, float)
        return {n: p @ self.connector2plate(n) for n in self.connector_names}

    def pieces(self) -> tuple[FloatArray, FloatArray]:
        """The slab cut into pieces no longer than ``BOX`` along y and z: centres (P, 3) and
        half extents (P, 3) in the plate frame (the union is the slab)."""
        lx, ly, t = self.size
        ny, nz = max(1, math.ceil(lx / BOX - 1e-9)), max(1, math.ceil(ly / BOX - 1e-9))
        ys = (np.arange(ny) + 0.5) / ny * lx - lx / 2
        zs = (np.arange(nz) + 0.5) / nz * ly - ly / 2
        yy, zz = np.meshgrid(ys, zs, indexing="ij")
        centres = np.stack([np.full(yy.size, -t / 2), yy.ravel(), zz.ravel()], axis=1)
        half = np.tile([t / 2, lx / ny / 2, ly / nz / 2], (len(centres), 1))
        return centres, half

    def boxes(self, plate2world: npt.ArrayLike | None = None, tolerance: float = 1e-4,
              inflate: float = 0.0) -> IntArray:
        """Room boxes (M, 3) the plate enters by more than ``tolerance`` at a pose (default:
        lying), each half extent grown by ``inflate`` (m)."""
        p = self.rest2world() if plate2world is None else np.asarray(plate2world, float)
        c, h = self.pieces()
        centre = c @ p[:3, :3].T + p[:3, 3]
        rot = np.repeat(p[None, :3, :3], len(c), axis=0)
        return obb_boxes(centre, rot, h + inflate, tolerance)

    def describe(self) -> dict[str, object]:
        """JSON view: size, at, roll, the connectors' positions in the room (lying)."""
        return {"size": list(self.size), "at": list(self.at), "roll": self.roll,
                **({"yaw": self.yaw} if self.yaw else {}),
                **({"passive_roll": True} if self.passive_roll else {}),
                "connectors": {n: np.round(t[:3, 3], 9).tolist()
                               for n, t in self.connectors_world().items()}}


# --- The plate's path ---------------------------------------------------------------------


@dataclass(frozen=True)
class PlateSegment:
    """One leg of the plate's path: from pose ``a`` to pose ``b`` (4, 4), straight line
    for the origin and the shortest rotation between the frames."""

    name: str
    a: FloatArray
    b: FloatArray

    def poses(self, s: npt.ArrayLike) -> FloatArray:
        """Poses (N, 4, 4) at path parameters ``s`` in [0, 1], shape (N,)."""
        u = np.clip(np.asarray(s, dtype=np.float64).ravel(), 0.0, 1.0)
        rots = Rotation.from_matrix(np.stack([self.a[:3, :3], self.b[:3, :3]]))
        slerp = Slerp([0.0, 1.0], rots)
        out = np.zeros((len(u), 4, 4))
        out[:, :3, :3] = slerp(u).as_matrix()
        out[:, :3, 3] = self.a[:3, 3] + u[:, None] * (self.b[:3, 3] - self.a[:3, 3])
        out[:, 3, 3] = 1.0
        return out

    def extent(self, radius: float) -> float:
        """Largest displacement of a plate point within ``radius`` of the origin (m)."""
        rel = self.a[:3, :3].T @ self.b[:3, :3]
        angle = float(Rotation.from_matrix(rel).magnitude())
        return float(np.linalg.norm(self.b[:3, 3] - self.a[:3, 3])) + angle * radius


def turn_about_z(pose: FloatArray, angle: float) -> FloatArray:
    """``pose`` (4, 4) turned by ``angle`` about the vertical through its origin."""
    c, s = math.cos(angle), math.sin(angle)
    r = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    out = pose.copy()
    out[:3, :3] = r @ pose[:3, :3]
    return out


def task_segments(rest: FloatArray, lift: float, carry: tuple[float, float] = (0.0, 0.0),
                  turn: float = 0.0) -> list[PlateSegment]:
    """The legs of ``{lift, carry, turn}``: lift by ``lift`` (m), carry by ``carry`` (m,
    room x and y), turn by ``turn`` (rad) about the vertical through the plate's centre, put
    down (lower by ``lift``); legs of zero length are left out."""
    up = np.array([0.0, 0.0, lift])
    p1 = rest.copy()
    p1[:3, 3] += up
    p2 = p1.copy()
    p2[:2, 3] += np.asarray(carry, dtype=np.float64)
    p3 = turn_about_z(p2, turn)
    p4 = p3.copy()
    p4[:3, 3] -= up
    legs = [PlateSegment("lift", rest, p1), PlateSegment("carry", p1, p2),
            PlateSegment("turn", p2, p3), PlateSegment("put", p3, p4)]
    return [g for g in legs if g.extent(0.3) > 1e-12]


def pose_segments(rest: FloatArray, poses: FloatArray) -> list[PlateSegment]:
    """Legs from the lying pose through the given plate poses (K, 4, 4) in order."""
    out = []
    prev = rest
    for i, p in enumerate(poses):
        out.append(PlateSegment(f"pose {i}", prev, p))
        prev = p
    return [g for g in out if g.extent(0.3) > 1e-12]


def check_pose(pose: npt.ArrayLike, name: str) -> FloatArray:
    """A (4, 4) rigid transform, or ``ValueError`` naming ``name``."""
    t = np.asarray(pose, dtype=np.float64)
    if t.shape != (4, 4) or not np.all(np.isfinite(t)):
        raise ValueError(f"{name}: expected a finite 4x4 matrix, got shape {t.shape}")
    r = t[:3, :3]
    if (np.abs(r.T @ r - np.eye(3)).max() > 1e-6 or np.linalg.det(r) < 0
            or np.abs(t[3] - [0, 0, 0, 1]).max() > 1e-9):
        raise ValueError(f"{name}: expected a rigid transform (rotation with det +1, last row "
                         f"0 0 0 1), got {np.round(t, 6).tolist()}")
    return t
