"""Which grid box a click in the scene points at (a voxel walk along the click's ray).

Box (i, j, k) spans ``[(i - ½)·BOX, (i + ½)·BOX]`` on each axis (ROOMBOTS_MODEL.md,
"Parts"). The walk (Amanatides & Woo) visits the boxes the ray crosses, in order, and
stops at the first occupied one; the box visited just before it is where a new
obstacle goes (it is stacked on the face that was clicked). A ray that meets no
obstacle in the grid but reaches the floor surface ``z = -BOX/2`` puts the new box on
the floor, in row ``k = 0``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from roombots.model.constants import BOX

Box = tuple[int, int, int]


@dataclass(frozen=True)
class PickSettings:
    """Limits of the walk."""

    max_distance: float = 20.0
    """Ignore anything farther along the ray than this (m)."""


@dataclass(frozen=True)
class Pick:
    """Outcome of a click.

    Attributes:
        hit: the first occupied box on the ray, or ``None``.
        place: the free box where a new obstacle would go (before ``hit``, or on the
            floor), or ``None`` when the ray points at nothing.
        distance: distance along the ray to where it enters ``hit`` or ``place`` (m).
    """

    hit: Box | None
    place: Box | None
    distance: float


def pick_box(
    ray_origin: npt.ArrayLike,
    ray_direction: npt.ArrayLike,
    occupied: Iterable[Box],
    lo: Box,
    hi: Box,
    settings: PickSettings = PickSettings(),
) -> Pick:
    """The box a ray points at among the occupied boxes of the grid ``lo .. hi`` (inclusive)."""
    o = np.asarray(ray_origin, dtype=np.float64).reshape(3)
    d = np.asarray(ray_direction, dtype=np.float64).reshape(3)
    norm = float(np.linalg.norm(d))
    if not norm > 0 or not np.all(np.isfinite(o)) or not np.all(np.isfinite(d)):
        raise ValueError(f"ray: expected a finite origin and a non-zero direction, got {o}, {d}")
    d = d / norm
    d = np.where(np.abs(d) < 1e-12, 0.0, d)  # axis-parallel within rounding
    occ = set(occupied)
    lo_m = (np.asarray(lo, dtype=np.float64) - 0.5) * BOX
    hi_m = (np.asarray(hi, dtype=np.float64) + 0.5) * BOX

    # Where the ray enters and leaves the grid's bounding box (slab method).
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        t1 = (lo_m - o) / d
        t2 = (hi_m - o) / d
    t_near = np.where(d == 0, -np.inf, np.minimum(t1, t2))
    t_far = np.where(d == 0, np.inf, np.maximum(t1, t2))
    inside = (d != 0) | ((o >= lo_m) & (o <= hi_m))
    t_enter = max(0.0, float(t_near.max()))
    t_exit = min(settings.max_distance, float(t_far.min()))
    floor = _floor_place(o, d, lo, hi, settings)
    if not inside.all() or t_enter > t_exit:
        return floor

    p = o + d * (t_enter + 1e-9)
    cell = [math.floor(p[a] / BOX + 0.5) for a in range(3)]
    cell = [min(max(cell[a], lo[a]), hi[a]) for a in range(3)]
    step = [1 if d[a] > 0 else -1 for a in range(3)]
    t_max = []
    t_delta = []
    for a in range(3):
        if d[a] == 0:
            t_max.append(math.inf)
            t_delta.append(math.inf)
        else:
            boundary = (cell[a] + 0.5 * step[a]) * BOX
            t_max.append((boundary - o[a]) / d[a])
            t_delta.append(BOX / abs(d[a]))
    previous: Box | None = None
    t_cell = t_enter
    while t_cell <= t_exit:
        box = (cell[0], cell[1], cell[2])
        if box in occ:
            return Pick(hit=box, place=previous, distance=t_cell)
        if floor.place is not None and t_cell >= floor.distance - 1e-9:
            return floor
        previous = box
        a = int(np.argmin(t_max))
        t_cell = t_max[a]
        cell[a] += step[a]
        t_max[a] += t_delta[a]
        if not lo[a] <= cell[a] <= hi[a]:
            break
    return floor


def _floor_place(
    o: npt.NDArray[np.float64], d: npt.NDArray[np.float64], lo: Box, hi: Box,
    settings: PickSettings,
) -> Pick:
    """Box of row k = 0 above the point where the ray meets the floor surface z = -BOX/2."""
    z = -0.5 * BOX
    if d[2] >= 0 or o[2] <= z:
        return Pick(None, None, math.inf)
    t = (z - o[2]) / d[2]
    if t > settings.max_distance:
        return Pick(None, None, math.inf)
    p = o + t * d
    i, j = math.floor(p[0] / BOX + 0.5), math.floor(p[1] / BOX + 0.5)
    if not (lo[0] <= i <= hi[0] and lo[1] <= j <= hi[1] and lo[2] <= 0 <= hi[2]):
        return Pick(None, None, math.inf)
    return Pick(None, (i, j, 0), float(t))
