"""Obstacle presets."""

from __future__ import annotations

import numpy as np
import pytest

from viewer.client import GridInfo
from viewer.obstacles import PRESETS, floor_boxes, preset_boxes

GRID = GridInfo((-4, -4, -1), (9, 9, 6))


@pytest.mark.parametrize("name", list(PRESETS))
def test_presets_stand_on_the_floor_inside_the_grid(name: str) -> None:
    b = preset_boxes(name, GRID)
    assert GRID.contains(b).all()
    floor = {tuple(x) for x in floor_boxes(GRID).tolist()}
    assert floor <= {tuple(x) for x in b.tolist()}
    assert len(floor) == 81
    assert (0, 0, 0) not in {tuple(x) for x in b.tolist()}  # the root's box stays free


def test_narrow_passage_leaves_a_corridor() -> None:
    b = {tuple(x) for x in preset_boxes("a narrow passage", GRID).tolist()}
    assert all((i, 0, k) not in b for i in range(1, 4) for k in range(0, 3))
    assert (1, 1, 0) in b and (1, -1, 0) in b


def test_unknown_preset_is_refused() -> None:
    with pytest.raises(ValueError, match="preset"):
        preset_boxes("a castle", GRID)


def test_small_grid_clips_presets() -> None:
    small = GridInfo((-1, -1, -1), (3, 3, 3))
    b = preset_boxes("a wall", small)
    assert small.contains(b).all()
    assert np.array_equal(b, floor_boxes(small))
