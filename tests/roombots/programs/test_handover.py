"""The plate hand-over of report 2.5 (roombots.programs.handover): A's program runs clean
against the floor and B, and B takes the plate over by running the same program."""

from __future__ import annotations

import math

import numpy as np
import pytest

from roombots import model
from roombots.model.constants import BOX
from roombots.programs import handover, plates
from roombots.programs.instructions import parse_program
from roombots.programs.runner import ProgramResult, ProgramSettings, run_program


def _set(boxes: np.ndarray) -> set[tuple[int, ...]]:
    return {tuple(b) for b in np.asarray(boxes).tolist()}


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
    h = handover.handover_program()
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
