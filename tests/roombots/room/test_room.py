"""Rooms: limits, constructors, queries, sites, the JSON format, helpers and presets."""

from __future__ import annotations

import json

import numpy as np
import pytest

from roombots.room import builders
from roombots.room.room import MAX_ROOM_BOXES, Room, check_shape


def _small() -> Room:
    # 3 x 3 x 2: a floor of 9 boxes, only the centre one carries sites
    return Room.from_boxes((3, 3, 2), [[i, j, 0] for i in range(3) for j in range(3)],
                           [[1, 1, 0]], name="small")


def test_rooms_up_to_64x64x32_and_beyond_the_limit_refused_before_allocating() -> None:
    r = Room.empty((64, 64, 32))
    assert r.n_boxes == 64 * 64 * 32
    with pytest.raises(ValueError, match=r"at most 262144 boxes.*256 × 256 × 200"):
        # a 1.3e7-box grid would need 13 MB per array: the check runs first
        Room.empty((256, 256, 200))
    with pytest.raises(ValueError, match=r"1\.\.256 boxes along each axis"):
        check_shape((1, 1, 100_000))
    with pytest.raises(ValueError, match="shape: expected 3 integers"):
        check_shape((2, 2.5, 2))
    with pytest.raises(ValueError, match=r"shape: expected \[nx, ny, nz\]"):
        check_shape((2, 2))
    assert MAX_ROOM_BOXES >= 64 * 64 * 32


def test_is_solid_counts_everything_outside_the_room() -> None:
    r = _small()
    got = r.is_solid([[0, 0, 0], [0, 0, 1], [-1, 0, 1], [3, 0, 1], [0, 0, 2], [1, 1, -1]])
    assert got.tolist() == [True, False, True, True, True, True]
    assert r.carries_sites([[1, 1, 0], [0, 0, 0], [1, 1, -1]]).tolist() == [True, False, False]
    assert len(r.free_boxes()) == 9
    assert (r.free_boxes()[:, 2] == 1).all()


def test_sites_are_free_boxes_next_to_site_carrying_solid_boxes() -> None:
    r = _small()
    assert r.sites().tolist() == [[1, 1, 1, 0, 0, -1]]
    assert r.is_site([1, 1, 1, 0, 0, -1]) and r.is_site([1, 1, 1, 0, 0, -1, 3])
    assert not r.is_site([0, 1, 1, 0, 0, -1])  # floor without plate
    assert not r.is_site([1, 1, 0, 0, 0, 1])  # on a solid box
    assert not r.is_site([1, 1, 1, 0, 0, 1])  # faces the (plateless) outside
    # a step with plates: its top and its four sides next to free boxes
    step = builders.step(Room.empty((3, 3, 3)), (1, 1, 1), (1, 1, 1))
    got = {tuple(s) for s in step.sites().tolist()}
    assert got == {(1, 1, 2, 0, 0, -1), (1, 1, 0, 0, 0, 1), (0, 1, 1, 1, 0, 0),
                   (2, 1, 1, -1, 0, 0), (1, 0, 1, 0, 1, 0), (1, 2, 1, 0, -1, 0)}


def test_sites_against_a_plain_loop() -> None:
    rng = np.random.default_rng(4)
    solid = rng.random((5, 4, 3)) < 0.4
    carrying = solid & (rng.random((5, 4, 3)) < 0.6)
    r = Room((5, 4, 3), solid, carrying)
    expect = set()
    for i, j, k in np.argwhere(~solid):
        for d in ((1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)):
            n = (i + d[0], j + d[1], k + d[2])
            if all(0 <= n[a] < (5, 4, 3)[a] for a in range(3)) and carrying[n]:
                expect.add((int(i), int(j), int(k), *d))
    assert {tuple(s) for s in r.sites().tolist()} == expect
    assert r.n_sites == len(expect)


def test_json_round_trip_as_boxes_and_as_bits() -> None:
    r = builders.preset("furniture-8x8x4")
    text = json.dumps(r.to_json())
    assert Room.from_json(json.loads(text)) == r
    bits = r.to_json(bits=True)
    assert isinstance(bits["solid"], str)
    assert Room.from_json(bits) == r
    # the HTTP room object (no format, version or name) reads the same
    http = {"shape": list(r.shape), "solid": r.solid_boxes().tolist(),
            "sites": bits["sites"]}
    got = Room.from_json(http)
    assert np.array_equal(got.solid, r.solid) and np.array_equal(got.site_carrying,
                                                                 r.site_carrying)


def test_bits_use_the_design_layout_over_the_room_grid() -> None:
    # bit index (k*ny + j)*nx + i, least significant bit first
    r = Room.from_boxes((3, 2, 2), [[1, 0, 0], [2, 1, 1]])
    words = r.solid_words()
    idx = [1, (1 * 2 + 1) * 3 + 2]
    assert int(words[0]) == sum(1 << i for i in idx)
    assert Room.from_bits((3, 2, 2), r.grid.hex_from_words(words)) == r


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ([], "room: expected a JSON object"),
        ({"shape": [2, 2, 2]}, "solid: missing"),
        ({"solid": []}, "shape: missing"),
        ({"shape": [2, 2, 2], "solid": [], "extra": 1}, r"unknown fields \['extra'\]"),
        ({"shape": [2, 2, 2], "solid": [[0, 0, 2]]}, r"solid\[0\]: box \[0, 0, 2\] is outside"),
        ({"shape": [2, 2, 2], "solid": [[0, 0]]}, r"solid\[0\]: expected \[i, j, k\]"),
        ({"shape": [2, 2, 2], "solid": [[0, 0, 0.5]]}, r"solid\[0\]: expected \[i, j, k\]"),
        ({"shape": [2, 2, 2], "solid": [], "sites": [[0, 0, 0]]},
         "sites: box .* not in solid"),
        ({"shape": [2, 2, 2], "solid": "ff0"}, "solid: expected 2 hex digits"),
        ({"shape": [2, 2, 2], "solid": [], "sites": "zz"}, "sites: expected only hex digits"),
        ({"shape": [2, 2, 2], "solid": 5}, "solid: expected a list"),
        ({"shape": [2, 2, 2], "solid": [], "format": "x"}, "format: expected 'roombots.room'"),
        ({"shape": [2, 2, 2], "solid": [], "version": 9}, "version: expected 1"),
        ({"shape": [0, 2, 2], "solid": []}, "shape: expected 1..256"),
        ({"shape": [300, 300, 300], "solid": []}, "shape: expected 1..256"),
    ],
)
def test_malformed_json_names_the_field(data: object, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        Room.from_json(data)


def test_room_arrays_are_read_only_and_checked() -> None:
    r = _small()
    with pytest.raises(ValueError):
        r.solid[0, 0, 0] = False
    with pytest.raises(ValueError, match="solid: expected a bool array of shape"):
        Room((2, 2, 2), np.zeros((2, 2, 3), dtype=bool), np.zeros((2, 2, 2), dtype=bool))
    with pytest.raises(ValueError, match="carries sites but is not solid"):
        Room((1, 1, 1), np.zeros((1, 1, 1), dtype=bool), np.ones((1, 1, 1), dtype=bool))


def test_helpers_build_floor_walls_table_step_gap() -> None:
    r = builders.floor(Room.empty((6, 5, 4)))
    assert r.solid[:, :, 0].all() and not r.solid[:, :, 1:].any()
    assert r.site_carrying[:, :, 0].all()
    r = builders.wall(r, "y+")
    assert r.solid[:, 4, :].all()
    r = builders.table(r, (1, 1), (2, 2), height=2)
    assert r.solid[1:3, 1:3, 2].all()  # top
    assert r.solid[1, 1, 1] and r.solid[2, 2, 1] and not r.site_carrying[1, 1, 2]
    r = builders.gap(r, (4, 0, 0), (5, 1, 0))
    assert not r.solid[4:6, 0:2, 0].any()
    # the floor next to the gap carries sites on its sides now
    assert r.is_site([4, 1, 0, -1, 0, 0])
    with pytest.raises(ValueError, match=r"step: block .* outside the room"):
        builders.step(r, (5, 0, 1), (6, 0, 1))
    with pytest.raises(ValueError, match="side: expected one of"):
        builders.wall(r, "z+")
    with pytest.raises(ValueError, match="preset: expected one of"):
        builders.preset("nope")


@pytest.mark.parametrize("name", list(builders.PRESETS))
def test_presets_have_the_peer_free_space_and_sites(name: str) -> None:
    r = builders.preset(name)
    assert r.name == name
    free_size = name.split("-")[1]
    nx, ny, nz = (int(v) for v in free_size.split("x"))
    free = r.free_boxes()
    free = free[free[:, 2] >= 1]  # above the floor (a gap may open it)
    span = free.max(axis=0) - free.min(axis=0) + 1
    assert span.tolist() == [nx, ny, nz]
    assert r.n_sites > 0
    assert Room.from_json(r.to_json()) == r


def test_wall_preset_goes_floor_to_ceiling_via_the_wall() -> None:
    r = builders.preset("wall-5x5x4")
    normals = {tuple(s[3:]) for s in r.sites().tolist()}
    assert {(0, 0, -1), (0, 0, 1), (-1, 0, 0)} <= normals
    bridge = builders.preset("bridge-8x6x4")
    assert not bridge.solid[3:5, :, 0].any() and bridge.solid[:3, :, 0].all()
