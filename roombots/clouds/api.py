"""Collision clouds: the grid boxes the metamodule sweeps during a move.

Definition (ROOMBOTS_MODEL.md, "Collision cloud"): the set of boxes that the
8 submodules touch while the metamodule moves from one joint vector to another
under the motion law; a box is touched when the swept solid enters its interior
by more than ``tolerance``. Guarantees of :func:`compute_clouds`:

- conservative: no box that the swept solid enters by more than the tolerance
  is missing, between time samples too (the motion between samples is bounded,
  not just the poses sampled);
- tight: a box is in the cloud only if the solid comes within ``accuracy`` of
  entering it.

Example::

    >>> import numpy as np
    >>> from roombots import model
    >>> from roombots.clouds.api import compute_cloud
    >>> c = compute_cloud(model.rad_from_move([[0, 0, 0, 0, 0, 0], [0, 0, 1, 1, 0, 0]]), "SRS")
    >>> [0, 0, 0] in c.boxes.tolist()
    True
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from roombots import model
from roombots.model.constants import Connection, IntArray
from roombots.model.grid import U64, Grid
from roombots.model.kinematics import as_joint_batch
from roombots.model.motion import DEFAULT_MOTION, MotionSettings


@dataclass(frozen=True)
class CloudSettings:
    """Parameters of a cloud computation (defaults from ROOMBOTS_MODEL.md)."""

    tolerance: float = 0.0
    """A box counts when the solid enters it by more than this (m)."""
    accuracy: float = 0.002
    """A box is only added if the solid comes within this of entering it (m)."""
    motion: MotionSettings = field(default_factory=lambda: DEFAULT_MOTION)
    self_collision: bool = True
    """Whether to check the move for self-collision."""
    contact_margin: float = 1e-4
    """Contact that enters a box by less than this (m) on top of ``tolerance`` does not
    count: a face lying flush on a box face (a module standing on the floor) is not in
    the box. Must be below ``accuracy``; the cloud is exact to this margin."""

    def __post_init__(self) -> None:
        if not self.tolerance >= 0:
            raise ValueError(f"tolerance: expected >= 0 m, got {self.tolerance}")
        if not 0.0002 <= self.accuracy <= 0.02:
            raise ValueError(f"accuracy: expected 0.0002..0.02 m, got {self.accuracy}")
        if not 1e-6 <= self.contact_margin <= self.accuracy / 2:
            raise ValueError(
                f"contact_margin: expected 1e-6..accuracy/2 = {self.accuracy / 2} m, "
                f"got {self.contact_margin}"
            )

    def key(self) -> dict[str, object]:
        """Parameters as a JSON-able dict (for the database hash)."""
        from roombots.clouds.sweep import KERNEL_VERSION

        return {"kernel": KERNEL_VERSION, "tolerance": self.tolerance,
                "accuracy": self.accuracy, "contact_margin": self.contact_margin,
                "motion": self.motion.key(), "self_collision": self.self_collision}


DEFAULT_CLOUD = CloudSettings()


@dataclass(frozen=True)
class Attachment:
    """A rigid box carried in a connector frame (e.g. a plate), swept with the metamodule.

    Attributes:
        connector: connector index 0..19 (module*10 + position in CONNECTOR_NAMES).
        half_extents: half sizes of the box along the connector frame's axes (x = the
            connector's outward normal), shape (3,).
        offset: centre of the box in the connector frame, shape (3,).
    """

    connector: int
    half_extents: tuple[float, float, float]
    offset: tuple[float, float, float]

    def __post_init__(self) -> None:
        if not 0 <= int(self.connector) < 20:
            raise ValueError(f"connector: expected 0..19, got {self.connector}")
        if len(self.half_extents) != 3 or min(self.half_extents) <= 0:
            raise ValueError(f"half_extents: expected 3 positive sizes, got {self.half_extents}")
        if len(self.offset) != 3:
            raise ValueError(f"offset: expected 3 numbers, got {self.offset}")

    @classmethod
    def plate_on_end_connector(cls) -> Attachment:
        """The report's plate (0.22 × 0.22 × 0.0016 m) held flat on the end connector."""
        sx, sy, sz = model.PLATE_SIZE
        return cls(
            connector=model.END_CONNECTOR_INDEX,
            half_extents=(sz / 2, sx / 2, sy / 2),
            offset=(sz / 2, 0.0, 0.0),
        )


@dataclass(frozen=True)
class SelfCollision:
    """Two non-adjacent submodules interpenetrate during a move."""

    submodules: tuple[int, int]
    """Submodule indices 0..7 (module*4 + sub)."""
    time_s: float
    """First time (s from the start of the move) at which it happens."""


@dataclass(frozen=True)
class Cloud:
    """The cloud of one move.

    Attributes:
        boxes: the boxes touched, shape (M, 3), sorted lexicographically.
        duration_s: duration of the move (s).
        self_collision: ``None``, or the first self-collision found.
    """

    boxes: IntArray
    duration_s: float
    self_collision: SelfCollision | None = None

    @property
    def size(self) -> int:
        """Number of boxes."""
        return len(self.boxes)

    def words(self, grid: Grid) -> U64:
        """The cloud as a bitset over ``grid``; a box outside it is a ``ValueError``
        (a cloud is never clipped)."""
        return grid.words_from_boxes(self.boxes, "cloud")


def compute_cloud(
    q_path: npt.ArrayLike,
    connection: Connection | str,
    settings: CloudSettings = DEFAULT_CLOUD,
    attachments: tuple[Attachment, ...] = (),
) -> Cloud:
    """Cloud of a move through the joint vectors ``q_path`` (rad), shape (K, 6), K >= 2.

    The metamodule moves from each waypoint to the next under the motion law;
    the cloud is the union over the legs, the duration their sum.
    """
    path = as_joint_batch(q_path, "q_path")
    if len(path) < 2:
        raise ValueError(f"q_path: expected at least 2 joint vectors, got {len(path)}")
    legs = compute_clouds(path[:-1], path[1:], connection, settings, attachments)
    boxes = np.unique(np.concatenate([c.boxes for c in legs]), axis=0)
    t0 = 0.0
    first: SelfCollision | None = None
    for c in legs:
        if first is None and c.self_collision is not None:
            first = SelfCollision(c.self_collision.submodules, t0 + c.self_collision.time_s)
        t0 += c.duration_s
    return Cloud(boxes=boxes, duration_s=t0, self_collision=first)


def compute_clouds(
    q_from: npt.ArrayLike,
    q_to: npt.ArrayLike,
    connection: Connection | str,
    settings: CloudSettings = DEFAULT_CLOUD,
    attachments: tuple[Attachment, ...] = (),
) -> list[Cloud]:
    """Clouds of N moves from ``q_from`` to ``q_to`` (rad), shape (N, 6) each."""
    from roombots.clouds import sweep

    a = as_joint_batch(q_from, "q_from")
    b = as_joint_batch(q_to, "q_to")
    if a.shape != b.shape:
        raise ValueError(f"q_from and q_to: expected the same shape, got {a.shape} and {b.shape}")
    return sweep.sweep_clouds(a, b, Connection.parse(connection), settings, tuple(attachments))


__all__ = [
    "DEFAULT_CLOUD",
    "Attachment",
    "Cloud",
    "CloudSettings",
    "SelfCollision",
    "compute_cloud",
    "compute_clouds",
    "model",
]
