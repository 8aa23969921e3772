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

import numpy as np
import numpy.typing as npt

from roombots import model
from roombots.clouds import sweep
from roombots.clouds.types import (
    DEFAULT_CLOUD,
    KERNEL_VERSION,
    Attachment,
    Cloud,
    CloudSettings,
    SelfCollision,
)
from roombots.model.constants import Connection
from roombots.model.kinematics import as_joint_batch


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
    a = as_joint_batch(q_from, "q_from")
    b = as_joint_batch(q_to, "q_to")
    if a.shape != b.shape:
        raise ValueError(f"q_from and q_to: expected the same shape, got {a.shape} and {b.shape}")
    return sweep.sweep_clouds(a, b, Connection.parse(connection), settings, tuple(attachments))


__all__ = [
    "DEFAULT_CLOUD",
    "KERNEL_VERSION",
    "Attachment",
    "Cloud",
    "CloudSettings",
    "SelfCollision",
    "compute_cloud",
    "compute_clouds",
    "model",
]
