"""The bitset wire format against fixed vectors (tests/data/bitset.json, computed by hand-written
big-integer code independent of the product): boxes -> hex and hex -> boxes through the product's
:class:`roombots.model.grid.Grid`, and through the server's occupancy parser."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from roombots.model.grid import Grid
from server.occupancy import words_from_occupancy
from server.schemas import Occupancy

VECTORS = json.loads((Path(__file__).parents[2] / "data" / "bitset.json").read_text())
CASES: list[dict[str, Any]] = VECTORS["cases"]
IDS = [f"{c['grid']['shape']}:{len(c['boxes'])}boxes:{i}" for i, c in enumerate(CASES)]


def _grid(case: dict[str, Any]) -> Grid:
    lo, shape = case["grid"]["lo"], case["grid"]["shape"]
    return Grid((int(lo[0]), int(lo[1]), int(lo[2])), (int(shape[0]), int(shape[1]),
                                                       int(shape[2])))


def _in_bit_order(grid: Grid, boxes: list[list[int]]) -> list[list[int]]:
    """The vector's boxes sorted by the DESIGN.md bit index, computed here."""
    (imin, jmin, kmin), (nx, ny, _) = grid.lo, grid.shape
    return sorted(boxes, key=lambda b: ((b[2] - kmin) * ny + (b[1] - jmin)) * nx + (b[0] - imin))


def test_the_vectors_are_the_nine_cases() -> None:
    assert len(CASES) == 9
    for c in CASES:
        n_bits = int(np.prod(c["grid"]["shape"]))
        assert len(c["hex"]) == 2 * ((n_bits + 7) // 8)


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_grid_boxes_to_hex(case: dict[str, Any]) -> None:
    grid = _grid(case)
    assert grid.n_hex == len(case["hex"])
    words = grid.words_from_boxes(np.array(case["boxes"], dtype=np.int64).reshape(-1, 3))
    assert grid.hex_from_words(words) == case["hex"]


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_grid_hex_to_boxes(case: dict[str, Any]) -> None:
    grid = _grid(case)
    boxes = grid.boxes_from_words(grid.words_from_hex(case["hex"]))
    assert boxes.shape == (len(case["boxes"]), 3)
    assert boxes.tolist() == _in_bit_order(grid, case["boxes"])


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_server_parser_gives_the_same_bitset_from_either_form(case: dict[str, Any]) -> None:
    grid = _grid(case)
    # the request body as the server's model validates it
    from_hex = words_from_occupancy(Occupancy.model_validate({"bits": case["hex"]}), grid)
    upper = Occupancy.model_validate({"bits": case["hex"].upper()})
    from_hex_upper = words_from_occupancy(upper, grid)
    from_boxes = words_from_occupancy(Occupancy.model_validate({"boxes": case["boxes"]}), grid)
    assert from_hex.dtype == np.uint64 and len(from_hex) == grid.n_words
    np.testing.assert_array_equal(from_hex, from_boxes)
    np.testing.assert_array_equal(from_hex_upper, from_boxes)
    # and those words are the vector's values: the hex digits back, the boxes back
    assert grid.hex_from_words(from_boxes) == case["hex"]
    assert grid.boxes_from_words(from_hex).tolist() == _in_bit_order(grid, case["boxes"])
    # the big integer of the vector's hex (little-endian bytes) is the bitset's integer
    value = int.from_bytes(bytes.fromhex(case["hex"]), "little")
    assert value == sum(int(w) << (64 * i) for i, w in enumerate(from_boxes.tolist()))
