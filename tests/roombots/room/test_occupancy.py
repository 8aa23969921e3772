"""The room in a foothold's cloud frame: a cloud meets the mapped occupancy iff the cloud,
mapped into the room, meets a solid box (or leaves the room)."""

from __future__ import annotations

import numpy as np

from roombots import model
from roombots.clouds.api import compute_cloud
from roombots.model.grid import Grid
from roombots.room import builders
from roombots.room.footholds import Foothold, cloud2world, cloud_q
from roombots.room.occupancy import (
    foothold_occupancy,
    occupancy_words,
    occupancy_words_many,
    room_boxes_in,
)
from roombots.room.placement import Placement
from roombots.room.room import Room

GRID = Grid.centred((4, 4, 4))  # the shape of the database grid


def _random_room(rng: np.random.Generator, shape: tuple[int, int, int]) -> Room:
    solid = rng.random(shape) < 0.08
    return Room(shape, solid, solid & (rng.random(shape) < 0.5))


def test_mapped_occupancy_meets_a_cloud_iff_the_room_box_is_solid() -> None:
    rng = np.random.default_rng(11)
    grid_boxes = GRID.boxes_from_index(np.arange(GRID.n_bits))
    for trial in range(60):
        room = _random_room(rng, (12, 10, 8))
        p = Placement(int(rng.integers(24)),
                      tuple(int(v) for v in rng.integers([0, 0, 0], [12, 10, 8])))
        occ = occupancy_words(room, p, GRID)
        # the occupancy, box by box, against a plain loop
        expect = [room.is_solid(p.apply(b))[0] for b in grid_boxes]
        got = np.isin(np.arange(GRID.n_bits),
                      GRID.bit_index(GRID.boxes_from_words(occ)))
        assert got.tolist() == expect, trial
        for _ in range(20):
            n = int(rng.integers(1, 30))
            cloud = grid_boxes[rng.choice(GRID.n_bits, n, replace=False)]
            meets = bool((GRID.words_from_boxes(cloud) & occ).any())
            assert meets == bool(room.is_solid(p.apply(cloud)).any())


def test_room_boxes_in_the_root_frame_are_the_inverse_mapping() -> None:
    room = builders.preset("furniture-8x8x4")
    p = Placement(7, (3, 2, 1))
    root = room_boxes_in(room, p)
    assert {tuple(b) for b in p.apply(root).tolist()} == {
        tuple(b) for b in room.solid_boxes().tolist()}
    occ_boxes = {tuple(b) for b in GRID.boxes_from_words(occupancy_words(room, p, GRID))}
    in_grid = {tuple(b) for b in root.tolist() if GRID.contains(b)[0]}
    assert in_grid <= occ_boxes
    # the rest of the occupancy is what lies outside the room
    outside = occ_boxes - in_grid
    assert not room.contains(p.apply(np.array(sorted(outside)))).any()


def test_batched_occupancy_equals_one_at_a_time() -> None:
    rng = np.random.default_rng(2)
    room = _random_room(rng, (9, 9, 6))
    ps = [Placement(int(rng.integers(24)), tuple(int(v) for v in rng.integers(0, 9, 3)))
          for _ in range(30)]
    many = occupancy_words_many(room, ps, GRID)
    for p, words in zip(ps, many, strict=True):
        assert (words == occupancy_words(room, p, GRID)).all()


def test_real_clouds_from_footholds_on_the_floor() -> None:
    """A U-shape move from a floor site meets the mapped occupancy iff its room cloud meets
    a solid box, for both ends held, on every roll."""
    room = builders.step(builders.preset("bridge-8x6x4"), (2, 2, 1), (2, 2, 1))
    q_path = model.rad_from_move([[0, 0, 0, 0, 0, 0], [0, 0, 1, 1, 0, 0]])
    hits = {True: 0, False: 0}
    for fixed in ("C0X", "C3X"):
        clouds = {}
        for site in room.sites():
            for r in range(4):
                f = Foothold(fixed, (*site.tolist(), r))  # type: ignore[arg-type]
                key = fixed
                if key not in clouds:
                    clouds[key] = compute_cloud(cloud_q(f, q_path), "SRS")
                cloud = clouds[key]
                occ = foothold_occupancy(room, f, GRID)
                meets = bool((cloud.words(GRID) & occ).any())
                in_room = cloud2world(f).apply(cloud.boxes)
                assert meets == bool(room.is_solid(in_room).any())
                hits[meets] += 1
    assert hits[True] > 0 and hits[False] > 0
