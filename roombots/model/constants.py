"""Constants and conventions of the Roombots metamodule model.

This module is the single owner of the numbers and frame conventions of
``ROOMBOTS_MODEL.md``. Every other part of the project (kinematics, clouds,
database, supervisor, viewer) imports them from here.

Units: metres and radians. "Move units" (S joints in 2π/3, M joints in π/2)
appear only at the instruction and API edges, through :func:`rad_from_move`
and :func:`move_from_rad`.
"""

from __future__ import annotations

import enum
import hashlib
import json
import math
from typing import Any, Final

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.floating[Any]]
"""An array of floats (shapes are given in docstrings)."""
IntArray = npt.NDArray[np.integer[Any]]
"""An array of integers."""
BoolArray = npt.NDArray[np.bool_]
"""An array of booleans."""

# --- Sizes -----------------------------------------------------------------
CUBE: Final = 0.11
"""Side of the cube of an element (m)."""
SPHERE: Final = 0.128
"""Diameter of the ball of an element (m)."""
BALL_RADIUS: Final = SPHERE / 2.0
HALF_CUBE: Final = CUBE / 2.0
BOX: Final = 0.11
"""Side of a grid box, and distance between the centres of two elements (m)."""
FACE_DISC_RADIUS: Final = math.sqrt(BALL_RADIUS**2 - HALF_CUBE**2)
"""Radius of the flat disc of a cube face (m): sqrt(0.064² - 0.055²) ≈ 0.0327."""

DIAGONAL: Final = np.full(3, 1.0 / math.sqrt(3.0))
"""Body diagonal ``n`` of an element in its local frame; S joints turn about it."""
LONG_AXIS: Final = np.array([1.0, 0.0, 0.0])
"""Local X axis of a module (A -> B); M joints turn about it."""

# --- Frames ------------------------------------------------------------------
ROOT_ELEMENT2ROOT: Final = np.array(
    [[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]
)
"""Rotation of the root element's local axes in the root frame, shape (3, 3).

Local X -> root +z, Y -> +x, Z -> +y (columns (0,0,1), (1,0,0), (0,1,0))."""

# --- Joints ------------------------------------------------------------------
N_JOINTS: Final = 6
N_SUBMODULES: Final = 8
N_ELEMENTS: Final = 4
JOINT_NAMES: Final = ("S1_0", "M_0", "S2_0", "S1_1", "M_1", "S2_1")
S_JOINTS: Final = (0, 2, 3, 5)
M_JOINTS: Final = (1, 4)
IS_S_JOINT: Final = np.array([True, False, True, True, False, True])

S_STEP: Final = 2.0 * math.pi / 3.0
"""One move unit of an S joint (rad)."""
M_STEP: Final = math.pi / 2.0
"""One move unit of an M joint (rad)."""
MOVE_UNIT: Final = np.where(IS_S_JOINT, S_STEP, M_STEP)
"""Radians per move unit of each joint, shape (6,)."""

S_MAX_SPEED: Final = 2.0 * math.pi / 3.0
"""S servos: 2π rad per 3 s (rad/s)."""
M_MAX_SPEED: Final = 2.0 * math.pi / 2.0
"""M servos: 2π rad per 2 s (rad/s)."""
MAX_SPEED: Final = np.where(IS_S_JOINT, S_MAX_SPEED, M_MAX_SPEED)
"""Maximum speed of each joint's servo (rad/s), shape (6,)."""

DT: Final = 0.016
"""Webots basic time step (s)."""
SERVO_P: Final = 10.0
"""Default proportional gain of the position servo law."""

S_SHAPE_STEPS: Final = (-1, 0, 1)
M_SHAPE_STEPS: Final = (-1, 0, 1, 2)


class Connection(enum.StrEnum):
    """How module 1 is connected to module 0: the roll about the connection axis X."""

    PAR = "PAR"
    SRZ = "SRZ"
    PER = "PER"
    SRS = "SRS"

    @property
    def roll(self) -> float:
        """Roll between module 0's sub3 and module 1's sub0 about X (rad)."""
        return _ROLL[self]

    @classmethod
    def parse(cls, value: str | Connection) -> Connection:
        """Connection from its name, with an error saying what was expected."""
        if isinstance(value, Connection):
            return value
        try:
            return cls(str(value).upper())
        except ValueError:
            raise ValueError(
                f"connection: expected one of {[c.value for c in cls]}, got {value!r}"
            ) from None


_ROLL: Final = {
    Connection.PAR: 0.0,
    Connection.SRZ: math.pi / 2.0,
    Connection.PER: math.pi,
    Connection.SRS: -math.pi / 2.0,
}
DEFAULT_CONNECTION: Final = Connection.SRS

# --- Connectors --------------------------------------------------------------
# name -> (submodule index within its module, local face axis 0..2, sign)
CONNECTOR_FACES: Final = {
    "C0X": (0, 0, -1),
    "C0Y": (0, 1, -1),
    "C0Z": (0, 2, -1),
    "C1Y": (1, 1, +1),
    "C1Z": (1, 2, +1),
    "C2Y": (2, 1, -1),
    "C2Z": (2, 2, -1),
    "C3X": (3, 0, +1),
    "C3Y": (3, 1, +1),
    "C3Z": (3, 2, +1),
}
CONNECTOR_NAMES: Final = tuple(CONNECTOR_FACES)
"""The ten connectors of a module, in order; connector index = module*10 + position."""
END_CONNECTOR: Final = (1, "C3X")
"""The end connector: module 1's C3X."""
END_CONNECTOR_INDEX: Final = 10 + CONNECTOR_NAMES.index("C3X")
ROOT_CONNECTOR_INDEX: Final = CONNECTOR_NAMES.index("C0X")

# --- Submodule solids ----------------------------------------------------------
# A submodule is the ball of its element minus four flat caps: three cube faces
# and the cut plane through the centre perpendicular to the diagonal. The caps
# never meet inside the ball (the solid has no straight edge), which the cloud
# code relies on. Planes as (outward normal m, offset a): m·p <= a, local frame.
_n = DIAGONAL
LOWER_HALF_PLANES: Final = np.array(
    [[-1.0, 0.0, 0.0, HALF_CUBE], [0.0, -1.0, 0.0, HALF_CUBE],
     [0.0, 0.0, -1.0, HALF_CUBE], [_n[0], _n[1], _n[2], 0.0]]
)
"""Planes (m_x, m_y, m_z, a) of the ``n·p < 0`` half: m·p <= a, shape (4, 4)."""
UPPER_HALF_PLANES: Final = np.array(
    [[1.0, 0.0, 0.0, HALF_CUBE], [0.0, 1.0, 0.0, HALF_CUBE],
     [0.0, 0.0, 1.0, HALF_CUBE], [-_n[0], -_n[1], -_n[2], 0.0]]
)
"""Planes of the ``n·p > 0`` half, shape (4, 4)."""
SUBMODULE_IS_UPPER: Final = np.array([False, True, False, True] * 2)
"""Whether submodule k (0..7) is the ``n·p > 0`` half of its element."""
SUBMODULE_ELEMENT: Final = np.array([0, 0, 1, 1, 2, 2, 3, 3])
"""Element index (0..3) of each submodule."""

ELEMENT_VOLUME: Final = (4.0 / 3.0) * math.pi * BALL_RADIUS**3 - 6.0 * (
    math.pi * (BALL_RADIUS - HALF_CUBE) ** 2 * (3 * BALL_RADIUS - (BALL_RADIUS - HALF_CUBE)) / 3.0
)
"""Volume of ball ∩ cube (the six face caps are disjoint) (m³)."""
SUBMODULE_VOLUME: Final = ELEMENT_VOLUME / 2.0

LOCK_S: Final = 1.0
"""Time to lock or to unlock a connector (s), ROOMBOTS_MODEL.md "Locomotion"."""

PLATE_SIZE: Final = (0.22, 0.22, 0.0016)
"""Passive plate of report 2.5: 0.22 × 0.22 × 0.0016 m."""


def rad_from_move(q_move: npt.ArrayLike) -> FloatArray:
    """Joint vectors in radians from move units, shape (..., 6)."""
    q = np.asarray(q_move, dtype=np.float64)
    check_joint_shape(q, "q_move")
    return q * MOVE_UNIT


def move_from_rad(q_rad: npt.ArrayLike) -> FloatArray:
    """Joint vectors in move units from radians, shape (..., 6)."""
    q = np.asarray(q_rad, dtype=np.float64)
    check_joint_shape(q, "q_rad")
    return q / MOVE_UNIT


def check_joint_shape(q: FloatArray, name: str = "q") -> None:
    """Raise ``ValueError`` unless ``q`` has shape (..., 6) of finite numbers."""
    if q.ndim == 0 or q.shape[-1] != N_JOINTS:
        raise ValueError(f"{name}: expected shape (..., 6), got {q.shape}")
    if not np.all(np.isfinite(q)):
        raise ValueError(f"{name}: expected finite joint values, got {q.tolist()}")


def wrap_angle(theta: npt.ArrayLike) -> FloatArray:
    """Angles wrapped to (-π, π]."""
    t = np.asarray(theta, dtype=np.float64)
    w = np.mod(t + math.pi, 2.0 * math.pi) - math.pi
    return np.where(w <= -math.pi + 1e-12, w + 2.0 * math.pi, w)


def model_hash() -> str:
    """Hash of every constant of the model; a database built on another model differs."""
    payload = {
        "CUBE": CUBE, "SPHERE": SPHERE, "BOX": BOX,
        # the key keeps its old name so that the hash (and every database) stays the same
        "ROOT2WORLD": ROOT_ELEMENT2ROOT.tolist(),
        "ROLL": {c.value: r for c, r in _ROLL.items()},
        "MAX_SPEED": MAX_SPEED.tolist(), "DT": DT, "SERVO_P": SERVO_P,
        "CONNECTORS": CONNECTOR_FACES,
        "LOWER": LOWER_HALF_PLANES.tolist(), "UPPER": UPPER_HALF_PLANES.tolist(),
    }
    blob = json.dumps(payload, sort_keys=True).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


__all__ = [
    "BALL_RADIUS",
    "BOX",
    "CONNECTOR_FACES",
    "CONNECTOR_NAMES",
    "CUBE",
    "DEFAULT_CONNECTION",
    "DIAGONAL",
    "DT",
    "ELEMENT_VOLUME",
    "END_CONNECTOR",
    "END_CONNECTOR_INDEX",
    "FACE_DISC_RADIUS",
    "HALF_CUBE",
    "IS_S_JOINT",
    "JOINT_NAMES",
    "LOCK_S",
    "LONG_AXIS",
    "LOWER_HALF_PLANES",
    "MAX_SPEED",
    "MOVE_UNIT",
    "M_JOINTS",
    "M_MAX_SPEED",
    "M_SHAPE_STEPS",
    "M_STEP",
    "N_ELEMENTS",
    "N_JOINTS",
    "N_SUBMODULES",
    "PLATE_SIZE",
    "ROOT_CONNECTOR_INDEX",
    "ROOT_ELEMENT2ROOT",
    "SERVO_P",
    "SPHERE",
    "SUBMODULE_ELEMENT",
    "SUBMODULE_IS_UPPER",
    "SUBMODULE_VOLUME",
    "S_JOINTS",
    "S_MAX_SPEED",
    "S_SHAPE_STEPS",
    "S_STEP",
    "UPPER_HALF_PLANES",
    "BoolArray",
    "Connection",
    "FloatArray",
    "IntArray",
    "check_joint_shape",
    "model_hash",
    "move_from_rad",
    "rad_from_move",
    "wrap_angle",
]
