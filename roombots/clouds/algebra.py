"""Cloud algebra on bitsets: union, intersection, size, collision tests, cloud distance.

Clouds and occupancy grids are bitsets of uint64 words over one :class:`~roombots.model.grid.Grid`
(DESIGN.md, "Occupancy and cloud encoding"): a single cloud has shape (W,), a batch
of E clouds (E, W). Every operation is one vectorised numpy expression over the batch,
which is what the supervisor's path query relies on (one AND over all edges).

The report's cloud distance (4.4.1) works on box coordinates; the trajectory distance
(4.4.2) lives in :mod:`roombots.clouds.eetl` and is re-exported here.

Example::

    >>> import numpy as np
    >>> from roombots.model.grid import Grid
    >>> from roombots.clouds.algebra import collides, colliding_boxes, size
    >>> g = Grid.centred((2, 2, 2))
    >>> cloud = g.words_from_boxes([[0, 0, 0], [0, 0, 1]])
    >>> occ = g.words_from_boxes([[0, 0, 1], [2, 2, 2]])
    >>> bool(collides(cloud, occ)), colliding_boxes(cloud, occ, g).tolist(), int(size(cloud))
    (True, [[0, 0, 1]], 2)
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from roombots.clouds.eetl import trajectory_distance
from roombots.model.constants import BoolArray, FloatArray, IntArray
from roombots.model.grid import U64, Grid


def _words(a: npt.ArrayLike, name: str) -> U64:
    w = np.asarray(a)
    if w.dtype != np.uint64:
        raise ValueError(f"{name}: expected uint64 words, got dtype {w.dtype}")
    if w.ndim not in (1, 2):
        raise ValueError(f"{name}: expected shape (W,) or (E, W), got {w.shape}")
    return w


def _pair(a: npt.ArrayLike, b: npt.ArrayLike, na: str, nb: str) -> tuple[U64, U64]:
    wa, wb = _words(a, na), _words(b, nb)
    if wa.shape[-1] != wb.shape[-1]:
        raise ValueError(
            f"{na} and {nb}: expected the same number of words, got {wa.shape[-1]} and "
            f"{wb.shape[-1]}"
        )
    return wa, wb


def union(a: npt.ArrayLike, b: npt.ArrayLike) -> U64:
    """Element-wise union of bitsets (W,) or (E, W) (broadcast)."""
    wa, wb = _pair(a, b, "a", "b")
    return np.bitwise_or(wa, wb)


def intersection(a: npt.ArrayLike, b: npt.ArrayLike) -> U64:
    """Element-wise intersection of bitsets (W,) or (E, W) (broadcast)."""
    wa, wb = _pair(a, b, "a", "b")
    return np.bitwise_and(wa, wb)


def difference(a: npt.ArrayLike, b: npt.ArrayLike) -> U64:
    """Boxes of ``a`` not in ``b``, bitsets (W,) or (E, W) (broadcast)."""
    wa, wb = _pair(a, b, "a", "b")
    return np.bitwise_and(wa, np.bitwise_not(wb))


def union_all(words: npt.ArrayLike) -> U64:
    """Union of a batch of clouds (E, W) -> (W,)."""
    w = _words(words, "words")
    if w.ndim == 1:
        return w.copy()
    return np.bitwise_or.reduce(w, axis=0) if len(w) else np.zeros(w.shape[1], np.uint64)


def intersection_all(words: npt.ArrayLike) -> U64:
    """Intersection of a batch of clouds (E, W) -> (W,); E must be >= 1."""
    w = _words(words, "words")
    if w.ndim == 1:
        return w.copy()
    if not len(w):
        raise ValueError("words: expected at least one cloud, got 0")
    return np.bitwise_and.reduce(w, axis=0)


def size(words: npt.ArrayLike) -> IntArray:
    """Number of boxes of each cloud: (W,) -> () or (E, W) -> (E,)."""
    w = _words(words, "words")
    return np.bitwise_count(w).sum(axis=-1, dtype=np.int64)


def collides(cloud_words: npt.ArrayLike, occupancy_words: npt.ArrayLike) -> BoolArray:
    """Whether each cloud meets the occupancy: cloud (W,) -> () or (E, W) -> (E,)."""
    c, o = _pair(cloud_words, occupancy_words, "cloud_words", "occupancy_words")
    if o.ndim != 1:
        raise ValueError(f"occupancy_words: expected shape (W,), got {o.shape}")
    return np.asarray(np.bitwise_and(c, o).any(axis=-1))


def colliding_boxes(
    cloud_words: npt.ArrayLike, occupancy_words: npt.ArrayLike, grid: Grid
) -> IntArray:
    """The boxes (M, 3) of one cloud (W,) that are occupied, in bit order."""
    c, o = _pair(cloud_words, occupancy_words, "cloud_words", "occupancy_words")
    if c.ndim != 1 or o.ndim != 1:
        raise ValueError(
            f"expected one cloud (W,) and one occupancy (W,), got {c.shape}, {o.shape}"
        )
    if c.shape[0] != grid.n_words:
        raise ValueError(
            f"cloud_words: expected {grid.n_words} words for the grid, got {c.shape[0]}"
        )
    return grid.boxes_from_words(np.bitwise_and(c, o))


def _boxes(a: npt.ArrayLike, name: str) -> FloatArray:
    b = np.asarray(a, dtype=np.float64)
    if b.ndim != 2 or b.shape[1] != 3:
        raise ValueError(f"{name}: expected boxes of shape (M, 3), got {b.shape}")
    return b


def cloud_distance(a_boxes: npt.ArrayLike, b_boxes: npt.ArrayLike) -> float:
    """Cloud distance d(A, B) of report 4.4.1, in boxes: the mean over the boxes of A of
    the Euclidean distance (between box centres, in box units) to the nearest box of B.

    Not symmetric: ``d(A, B) != d(B, A)`` in general; 0 when A ⊆ B. Both clouds must
    have at least one box.
    """
    a = _boxes(a_boxes, "a_boxes")
    b = _boxes(b_boxes, "b_boxes")
    if not len(a) or not len(b):
        raise ValueError(f"clouds: expected at least one box each, got {len(a)} and {len(b)}")
    d2 = ((a[:, None, :] - b[None, :, :]) ** 2).sum(axis=2)
    return float(np.sqrt(d2.min(axis=1)).mean())


def cloud_distances(a_words: npt.ArrayLike, b_words: npt.ArrayLike, grid: Grid) -> FloatArray:
    """Cloud distances d(A_e, B) of a batch of clouds (E, W) to one cloud B (W,), shape (E,).

    Computed with a distance transform of B over the grid, so that the cost is one
    pass over the grid plus one gather per box of the batch.
    """
    from scipy.ndimage import distance_transform_edt

    a, b = _pair(a_words, b_words, "a_words", "b_words")
    if a.ndim != 2 or b.ndim != 1:
        raise ValueError(f"expected clouds (E, W) and one cloud (W,), got {a.shape}, {b.shape}")
    nx, ny, nz = grid.shape
    bits_b = np.unpackbits(b.view(np.uint8), bitorder="little")[: grid.n_bits]
    if not bits_b.any():
        raise ValueError("b_words: expected at least one box, got an empty cloud")
    # grid index order: bit = (k*ny + j)*nx + i  -> array [k, j, i]
    dist = distance_transform_edt(~bits_b.reshape(nz, ny, nx).astype(bool)).ravel()
    bits_a = np.unpackbits(np.ascontiguousarray(a).view(np.uint8), axis=1,
                           bitorder="little")[:, : grid.n_bits]
    counts = bits_a.sum(axis=1)
    if (counts == 0).any():
        raise ValueError("a_words: expected at least one box in every cloud")
    return (bits_a @ dist) / counts


__all__ = [
    "cloud_distance",
    "cloud_distances",
    "collides",
    "colliding_boxes",
    "difference",
    "intersection",
    "intersection_all",
    "size",
    "trajectory_distance",
    "union",
    "union_all",
]
