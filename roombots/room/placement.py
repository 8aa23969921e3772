"""Grid placements: one of the 24 rotations of the cube and a whole-box shift.

A :class:`Placement` maps the boxes of one grid frame (a metamodule's root frame, or the
frame its stored clouds live in) box to box onto another (the room): box ``b`` goes to
``rotation @ b + shift``. Everything is integer, so a mapped cloud is exact.

The 24 rotations are numbered by :data:`CUBE_ROTATIONS` (the signed permutation matrices of
determinant +1, in lexicographic order of their flattened entries); index 0 is not the
identity (see :data:`IDENTITY_INDEX`).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Final

import numpy as np
import numpy.typing as npt

from roombots.model.constants import BOX, FloatArray, IntArray


def _cube_rotations() -> IntArray:
    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((-1, 1), repeat=3):
            m = np.zeros((3, 3), dtype=np.int64)
            for row, col in enumerate(perm):
                m[row, col] = signs[row]
            if round(np.linalg.det(m)) == 1:
                out.append(m)
    out.sort(key=lambda m: tuple(m.ravel().tolist()))
    arr = np.stack(out)
    arr.setflags(write=False)
    return arr


CUBE_ROTATIONS: Final = _cube_rotations()
"""The 24 rotations of the cube as integer matrices, shape (24, 3, 3)."""
IDENTITY_INDEX: Final = int(
    np.nonzero((CUBE_ROTATIONS == np.eye(3, dtype=np.int64)).all(axis=(1, 2)))[0][0]
)
"""Index of the identity in :data:`CUBE_ROTATIONS`."""


def rotation_index(rotation: npt.ArrayLike, atol: float = 1e-9) -> int:
    """Index in :data:`CUBE_ROTATIONS` of a (3, 3) rotation; ``ValueError`` if it is none."""
    r = np.asarray(rotation, dtype=np.float64)
    if r.shape != (3, 3):
        raise ValueError(f"rotation: expected shape (3, 3), got {r.shape}")
    err = np.abs(CUBE_ROTATIONS - r[None]).max(axis=(1, 2))
    i = int(np.argmin(err))
    if err[i] > atol:
        raise ValueError(
            f"rotation: expected one of the 24 rotations of the cube, got {r.round(6).tolist()}"
        )
    return i


@dataclass(frozen=True)
class Placement:
    """Box-to-box rigid motion ``b -> R b + shift`` between two grid frames.

    Attributes:
        rotation_index: index of ``R`` in :data:`CUBE_ROTATIONS`.
        shift: integer translation in boxes, (dx, dy, dz).
    """

    rotation_index: int
    shift: tuple[int, int, int]

    def __post_init__(self) -> None:
        if not 0 <= int(self.rotation_index) < 24:
            raise ValueError(f"rotation_index: expected 0..23, got {self.rotation_index}")
        if len(self.shift) != 3:
            raise ValueError(f"shift: expected 3 integers, got {self.shift}")

    @classmethod
    def from_matrix(cls, transform: npt.ArrayLike, atol: float = 1e-9) -> Placement:
        """The placement of a (4, 4) rigid transform in metres; ``ValueError`` unless its
        rotation is a cube rotation and its translation a whole number of boxes."""
        t = np.asarray(transform, dtype=np.float64)
        if t.shape != (4, 4):
            raise ValueError(f"transform: expected shape (4, 4), got {t.shape}")
        idx = rotation_index(t[:3, :3], atol)
        boxes = t[:3, 3] / BOX
        shift = np.rint(boxes)
        if np.abs(boxes - shift).max() * BOX > atol:
            raise ValueError(
                f"transform: expected a translation by whole boxes of {BOX} m, "
                f"got {t[:3, 3].tolist()}"
            )
        return cls(idx, (int(shift[0]), int(shift[1]), int(shift[2])))

    @property
    def rotation(self) -> IntArray:
        """``R`` as an integer matrix, shape (3, 3)."""
        return CUBE_ROTATIONS[self.rotation_index]

    @property
    def shift_array(self) -> IntArray:
        """The shift, shape (3,) int64."""
        return np.asarray(self.shift, dtype=np.int64)

    def matrix(self) -> FloatArray:
        """The rigid motion as a (4, 4) transform in metres."""
        t = np.eye(4)
        t[:3, :3] = self.rotation
        t[:3, 3] = self.shift_array * BOX
        return t

    def apply(self, boxes: npt.ArrayLike) -> IntArray:
        """Boxes (M, 3) of the source frame, mapped into the target frame, shape (M, 3)."""
        b = np.asarray(boxes, dtype=np.int64).reshape(-1, 3)
        return b @ self.rotation.T + self.shift_array

    def apply_inverse(self, boxes: npt.ArrayLike) -> IntArray:
        """Boxes (M, 3) of the target frame, mapped back into the source frame."""
        b = np.asarray(boxes, dtype=np.int64).reshape(-1, 3)
        return (b - self.shift_array) @ self.rotation

    def inverse(self) -> Placement:
        """The inverse placement."""
        r_inv = self.rotation.T
        s = -(r_inv @ self.shift_array)
        return Placement(rotation_index(r_inv), (int(s[0]), int(s[1]), int(s[2])))

    def compose(self, inner: Placement) -> Placement:
        """``self ∘ inner``: first ``inner``, then ``self``."""
        r = self.rotation @ inner.rotation
        s = self.rotation @ inner.shift_array + self.shift_array
        return Placement(rotation_index(r), (int(s[0]), int(s[1]), int(s[2])))
