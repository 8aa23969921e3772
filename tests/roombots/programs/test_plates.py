"""Plates: the boxes a lying plate occupies, the boxes a carried plate sweeps, the hand-over."""

from __future__ import annotations

import math

import numpy as np

from roombots import model
from roombots.clouds.api import compute_clouds
from roombots.model.constants import BOX
from roombots.programs import plates
from roombots.programs.docking import simulate_path
from roombots.programs.instructions import parse_program
from roombots.programs.runner import ProgramSettings, plate_attachment, run_program

U_SHAPE = model.rad_from_move([0, 0, 1, 1, 0, 0])
I_SHAPE = np.zeros(6)


def _set(boxes: np.ndarray) -> set[tuple[int, ...]]:
    return {tuple(b) for b in np.asarray(boxes).tolist()}


def test_plate_on_the_floor_occupies_its_boxes_not_the_floor() -> None:
    centred = plates.plate_boxes(plates.plate_on_floor([2, 0, 0]))
    assert _set(centred) == {(i, j, 0) for i in (1, 2, 3) for j in (-1, 0, 1)}
    corner = plates.plate_boxes(plates.plate_on_floor([2.5, 0.5, 0]))
    assert _set(corner) == {(i, j, 0) for i in (2, 3) for j in (0, 1)}
    turned = plates.plate_boxes(plates.plate_on_floor([2.5, 0.5, 0], roll=0.5))
    assert (turned[:, 2] == 0).all() and len(turned) > len(corner)


def _sample_points(plate2world: np.ndarray, n: int = 9) -> np.ndarray:
    a, t = plates.PLATE_SIDE / 2, plates.PLATE_THICKNESS
    g = np.linspace(-a, a, n)
    y, z = np.meshgrid(g, g, indexing="ij")
    pts = []
    for x in (-t, -t / 2, 0.0):
        local = np.stack([np.full(y.size, x), y.ravel(), z.ravel(), np.ones(y.size)], axis=1)
        pts.append(local @ plate2world.T)
    return np.concatenate(pts)[:, :3]


def _entered_boxes(points: np.ndarray, margin: float = 5e-4) -> set[tuple[int, ...]]:
    """Boxes that points are inside of by more than ``margin`` on every axis."""
    b = np.rint(points / BOX)
    inside = (np.abs(points - b * BOX) < BOX / 2 - margin).all(axis=1)
    return _set(b[inside].astype(int))


def test_obb_test_against_sampled_points() -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):
        rot = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        if np.linalg.det(rot) < 0:
            rot[:, 0] *= -1
        t = np.eye(4)
        t[:3, :3] = rot
        t[:3, 3] = rng.uniform(-0.2, 0.2, 3)
        found = _set(plates.plate_boxes(t))
        assert _entered_boxes(_sample_points(t, 15)) <= found
        # Tight: every box found is within 2 mm of the plate (its centre box or a neighbour).
        centre = t[:3, 3] - rot[:, 0] * plates.PLATE_THICKNESS / 2
        for b in found:
            gap = np.maximum(np.abs(np.array(b) * BOX - centre) - BOX / 2, 0)
            assert np.linalg.norm(gap) <= plates.PLATE_SIDE / 2 * math.sqrt(2) + 0.002


def test_swept_plate_boxes_are_in_the_cloud_and_conservative() -> None:
    path = np.stack([U_SHAPE, I_SHAPE])
    att = plate_attachment(model.END_CONNECTOR_INDEX, backward=False)
    with_plate = compute_clouds(path[:1], path[1:], "SRS", attachments=(att,))[0]
    without = compute_clouds(path[:1], path[1:], "SRS")[0]
    ours = plates.swept_plate_boxes(path, "SRS", model.END_CONNECTOR_INDEX)
    # The plate sweeps boxes the metamodule does not: the cloud grows by them.
    extra = _set(with_plate.boxes) - _set(without.boxes)
    assert extra and extra <= _set(ours)
    # Both contain every box that densely sampled plate poses enter.
    _, q = simulate_path(path)
    f = np.linspace(0, 1, 6)[None, :, None]
    fine = (q[:-1, None] + f * (q[1:] - q[:-1])[:, None]).reshape(-1, 6)
    kin = plates.chain_kinematics(fine, "SRS", False)
    poses = plates.connector_transforms(kin, model.END_CONNECTOR_INDEX) @ plates.PLATE2CONNECTOR
    entered: set[tuple[int, ...]] = set()
    for p in poses[::4]:
        entered |= _entered_boxes(_sample_points(p, 7))
    assert entered <= _set(ours)
    assert entered <= _set(with_plate.boxes)


def test_program_cloud_includes_the_carried_plate() -> None:
    text = "plate 1.5 0 0\nreachPlate 1.5 0 0 0 0 -1 0\ngrab\nmove 0 0 0 0 0 0\nrelease\n"
    r = run_program(parse_program(text), "SRS", ProgramSettings(plate_boxes=True))
    assert not [i for i in r.issues if i.kind in ("no_plate", "ik_unreachable")]
    carry = r.moves[-1]
    assert carry.plate == 0 and carry.cloud is not None
    assert len(carry.plate_boxes) > 0
    bare = compute_clouds(carry.q_from[None], carry.q_to[None], "SRS")[0]
    assert carry.cloud.size > bare.size
    # The plate ends on the end connector at the I shape: on top of it, horizontal.
    (plate,) = r.plates
    assert plate.held_by is None
    np.testing.assert_allclose(plate.plate2world[:3, 3], [0, 0, 3.5 * BOX], atol=1e-6)
    np.testing.assert_allclose(plate.plate2world[:3, 0], [0, 0, -1], atol=1e-6)
    events = [(e.action, e.line) for e in r.plate_events]
    assert events == [("place", 1), ("grab", 3), ("release", 5)]


def test_lying_plate_is_an_obstacle_but_not_for_its_own_docking() -> None:
    # U shape docks on the floor at box (1, 0, -1): a plate lying under box (1, 0, 0) is in
    # the way of a plain move, not of a plate approach onto it.
    plain = run_program(parse_program("plate 1 0 0\nmove 0 0 1 1 0 0\n"), "SRS")
    assert plain.moves[0].free is False
    assert [1, 0, 0] in plain.moves[0].colliding_boxes.tolist()
    dock = run_program(parse_program("plate 1 0 0\nmovePlate 0 0 1 1 0 0\ngrab\n"), "SRS")
    assert all(m.free for m in dock.moves)
    assert not [i for i in dock.issues if i.kind == "no_plate"]
