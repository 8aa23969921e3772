"""The value types of the cloud API: settings, attachments, self-collisions, clouds.

Re-exported by :mod:`roombots.clouds.api`; a module of their own so that the sweep kernel
(:mod:`roombots.clouds.sweep`) and the API both import them without an import circle.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from roombots import model
from roombots.model.constants import IntArray
from roombots.model.grid import U64, Grid
from roombots.model.motion import DEFAULT_MOTION, MotionSettings

KERNEL_VERSION = 3
"""Version of the sweep kernel's results (:mod:`roombots.clouds.sweep`): bumped whenever they
may change; part of :meth:`CloudSettings.key`, hence of the database hash."""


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
