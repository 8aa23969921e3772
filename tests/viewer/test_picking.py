"""Which box a click ray points at."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from roombots.model.constants import BOX
from viewer.client import GridInfo
from viewer.obstacles import floor_boxes
from viewer.picking import pick_box

GRID = GridInfo((-4, -4, -1), (9, 9, 6))
FLOOR = [tuple(b) for b in floor_boxes(GRID).tolist()]


def test_click_down_on_the_floor_stacks_a_box_on_it() -> None:
    p = pick_box([0.22, 0.11, 1.0], [0, 0, -1], FLOOR, GRID.lo, GRID.hi)
    assert p.hit == (2, 1, -1)
    assert p.place == (2, 1, 0)
    assert p.distance == pytest.approx(1.0 + 0.5 * BOX)


def test_click_on_the_side_of_a_wall_places_in_front_of_it() -> None:
    occupied = [*FLOOR, (2, 0, 0), (2, 0, 1)]
    p = pick_box([-0.3, 0.0, 0.11], [1, 0, 0], occupied, GRID.lo, GRID.hi)
    assert p.hit == (2, 0, 1)
    assert p.place == (1, 0, 1)


def test_without_obstacles_the_floor_surface_takes_the_box() -> None:
    p = pick_box([0.0, 0.0, 1.0], [1.0, 0.0, -1.0], [], GRID.lo, GRID.hi)
    assert p.hit is None
    # Meets z = -0.055 at x = 1.055 -> box i = 10 is outside the grid: nothing.
    assert p.place is None
    p = pick_box([0.0, 0.0, 0.3], [1.0, 0.0, -1.0], [], GRID.lo, GRID.hi)
    assert p.place == (3, 0, 0)


def test_a_ray_to_the_sky_points_at_nothing() -> None:
    p = pick_box([0.0, 0.0, 0.2], [0.1, 0.2, 1.0], FLOOR, GRID.lo, GRID.hi)
    assert p.hit is None and p.place is None


def test_a_bad_ray_is_refused() -> None:
    with pytest.raises(ValueError, match="ray"):
        pick_box([0, 0, 0], [0, 0, 0], FLOOR, GRID.lo, GRID.hi)


@settings(max_examples=60, deadline=None)
@given(
    st.tuples(st.integers(-4, 4), st.integers(-4, 4), st.integers(0, 4)),
    st.tuples(st.floats(-0.9, 0.9), st.floats(-0.9, 0.9), st.floats(0.2, 1.0)),
)
def test_a_ray_aimed_at_a_lone_box_hits_it(box: tuple[int, int, int],
                                           direction: tuple[float, float, float]) -> None:
    d = np.asarray(direction)
    d /= np.linalg.norm(d)
    centre = np.asarray(box) * BOX
    origin = centre + 3.0 * d  # outside the box, looking back at its centre
    p = pick_box(origin, -d, [box], GRID.lo, GRID.hi)
    assert p.hit == box
    if p.place is not None:  # the free box the ray crossed just before
        assert np.abs(np.subtract(p.place, box)).sum() == 1
