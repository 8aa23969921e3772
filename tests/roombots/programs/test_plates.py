"""Plates: the boxes a lying plate occupies, the boxes a carried plate sweeps, the hand-over."""

from __future__ import annotations

import math

import numpy as np
import pytest

from roombots import model
from roombots.clouds.api import compute_clouds
from roombots.model.constants import BOX
from roombots.programs import plates
from roombots.programs.docking import simulate_path
from roombots.programs.instructions import parse_program
from roombots.programs.runner import ProgramResult, ProgramSettings, plate_attachment, run_program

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


def _lying_plate(run: ProgramResult, t: float) -> np.ndarray | None:
    """The one plate's world pose at time ``t`` if it lies on the floor then, else ``None``."""
    lying: np.ndarray | None = None
    for e in run.plate_events:
        if e.time_s <= t + 1e-9:
            lying = None if e.action == "grab" else e.plate2world
    return lying


def _docking_moves(run: ProgramResult, text: str) -> set[int]:
    """Indices of the moves that dock onto the lying plate or leave it (its boxes entered by
    design, docs/instructions.md): the legs of a ``movePlate`` onto it, and the moves that
    start or end with the free end connector within ``contact_distance`` of its connector."""
    lines = text.splitlines()
    near = plates.DEFAULT_PLATES.contact_distance
    out = set()
    for k, m in enumerate(run.moves):
        lying = _lying_plate(run, m.t_start)
        if lying is None:
            continue
        if lines[m.line - 1].startswith("movePlate"):
            out.add(k)
        kin = plates.chain_kinematics(np.stack([m.q_from, m.q_to]), "SRS", False)
        ends = m.root2world @ plates.connector_transforms(kin, model.END_CONNECTOR_INDEX)
        if (np.linalg.norm(ends[:, :3, 3] - lying[:3, 3], axis=1) <= near).any():
            out.add(k)
    return out


def _assert_free(run: ProgramResult, text: str, occupancy: np.ndarray) -> int:
    """Every move's cloud misses ``occupancy`` and, but for the docking moves, the boxes of
    the plate lying on the floor at that time; returns how many docking moves there were."""
    docking = _docking_moves(run, text)
    occ = _set(occupancy)
    for k, m in enumerate(run.moves):
        assert m.cloud is not None and m.cloud.self_collision is None, (m.line, m.instruction)
        assert np.allclose(m.root2world, np.eye(4))
        blocked = set(occ)
        lying = _lying_plate(run, m.t_start)
        if lying is not None and k not in docking:
            blocked |= _set(plates.plate_boxes(lying))
        hit = _set(m.cloud.boxes) & blocked
        assert not hit, (m.line, m.phase, m.instruction, sorted(hit))
    return len(docking)


@pytest.mark.slow
def test_handover_program() -> None:
    h = plates.handover_program()
    assert h.issues == ()
    settings = ProgramSettings()
    a = run_program(parse_program(h.program), "SRS", settings, occupancy=h.occupancy_a)
    assert a.ok and not a.issues and a.free
    floor = {(i, j, -1) for i in range(-5, 6) for j in range(-5, 6)}
    assert floor <= _set(h.occupancy_a) and floor <= _set(h.occupancy_b)
    # A's moves miss the floor, B waiting and the plate lying on the floor (before the pick-up
    # and after the put-down), but for docking onto it (3 legs of movePlate) and leaving it
    # after release (the retreat and the lift straight up to the carry pose).
    n_docking = _assert_free(a, h.program, h.occupancy_a)
    assert 3 < n_docking < len(a.moves) - 1
    # After release, A goes back straight up to the carry pose above the plate: its body is out
    # of the plate's boxes there, so the last move home is checked against them (not docking).
    assert np.allclose(a.moves[-1].q_to, 0) and len(a.moves) - 1 not in _docking_moves(
        a, h.program)
    # The plate ends where B will find it, lying flat on the floor.
    (plate,) = a.plates
    want = plates.plate_on_floor(h.put_box)
    assert plate.held_by is None
    assert np.linalg.norm(plate.plate2world[:3, 3] - want[:3, 3]) < 1e-4
    assert plate.plate2world[2, 0] > math.cos(math.radians(0.1))
    assert [e.action for e in a.plate_events] == ["place", "grab", "release"]
    # Approaches dock almost parallel.
    assert all(x.docking_angle is not None and x.docking_angle < math.radians(0.5)
               for x in a.approaches)
    # B, in its own frame, runs the pick-up part of the same program from where it waits: it
    # finds the plate (A left it at B's pick-up spot), takes it and ends holding it, lifted.
    assert h.program.startswith(h.pickup_program)
    b = run_program(parse_program(h.pickup_program), "SRS", settings,
                    occupancy=h.occupancy_b, q_start=h.joints["b_wait"])
    assert b.ok and not b.issues and b.free
    assert _assert_free(b, h.pickup_program, h.occupancy_b) == 3  # the movePlate legs
    (held,) = b.plates
    assert held.held_by == model.END_CONNECTOR_INDEX
    assert [e.action for e in b.plate_events] == ["place", "grab"]
    assert b.moves[-1].plate == 0
    assert held.plate2world[2, 3] > b.plate_events[0].plate2world[2, 3] + 0.9 * BOX
    # In the world, B's plate starts exactly where A's ended.
    b_start = h.b_root2world @ b.plate_events[0].plate2world
    np.testing.assert_allclose(b_start, plate.plate2world, atol=1e-4)
    # The whole program runs for B too (it would hand the plate on in the same way).
    b_all = run_program(parse_program(h.program), "SRS", settings, occupancy=h.occupancy_b,
                        q_start=h.joints["b_wait"])
    assert b_all.ok and not b_all.issues
    _assert_free(b_all, h.program, h.occupancy_b)
