"""Running programs: trajectories end on targets, locks and root swaps, clouds, free checks."""

from __future__ import annotations

import json

import numpy as np
import pytest

from roombots import model
from roombots.model.backward import backward_kinematics
from roombots.model.grid import Grid
from roombots.model.ik import target_from_reach
from roombots.model.kinematics import forward_kinematics
from roombots.programs.instructions import parse_program
from roombots.programs.runner import (
    Occupancy,
    ProgramSettings,
    Root,
    program_result_to_dict,
    run_program,
)

WALK = """\
move 0 0 1 1 0 0   # U shape, end connector on the floor in front
lock 1 C3X
unlock 0 C0X       # C3X is the root now
movebw 0 0 0 0 0 0 # stand up on C3X
"""


def test_trajectory_ends_on_targets_and_is_timed() -> None:
    r = run_program(parse_program("move 0 0 1 1 0 0\nstep 5\nreach 0 0 3 0 0 1 0\n"), "SRS")
    assert not r.issues
    dt = model.DT
    np.testing.assert_allclose(np.diff(r.times), dt)
    assert len(r.moves) == 2
    first, second = r.moves
    np.testing.assert_array_equal(first.q_to, model.rad_from_move([0, 0, 1, 1, 0, 0]))
    # The step holds the pose for 5 samples between the moves.
    assert second.t_start == pytest.approx(first.t_start + first.duration_s + 5 * dt)
    end = forward_kinematics(r.q[-1], "SRS")
    np.testing.assert_allclose(end.end_transform()[0], target_from_reach([0, 0, 3, 0, 0, 1, 0]),
                               atol=1e-6)
    assert r.duration_s == pytest.approx(second.t_start + second.duration_s)
    i_end = round((first.t_start + first.duration_s) / dt)
    np.testing.assert_allclose(r.q[i_end], first.q_to)


def test_lock_events_and_root_swap() -> None:
    r = run_program(parse_program(WALK), "SRS")
    assert not r.issues
    assert [(e.module, e.connector, e.locked, e.root) for e in r.locks] == [
        (1, "C3X", True, Root.C0X), (0, "C0X", False, Root.C3X)]
    assert r.locks[0].time_s == pytest.approx(r.moves[0].duration_s)
    assert r.final_root is Root.C3X
    assert [m.root for m in r.moves] == [Root.C0X, Root.C3X]
    # The new root frame puts the metamodule where it was: backward FK through root2world
    # equals forward FK at the swap.
    q_swap = model.rad_from_move([0, 0, 1, 1, 0, 0])
    fwd = forward_kinematics(q_swap, "SRS").element_centres_root[0]
    bw = backward_kinematics(q_swap, "SRS").element_centres_root[0]
    t = r.final_root2world
    np.testing.assert_allclose(bw @ t[:3, :3].T + t[:3, 3], fwd, atol=1e-12)
    np.testing.assert_allclose(t[:3, 3], [model.BOX, 0, 0], atol=1e-12)
    # Standing up on C3X: C0X ends on top, 3.5 boxes above the new root.
    c0x = backward_kinematics(r.q[-1], "SRS").connector_positions_root[0, 0]
    np.testing.assert_allclose(c0x, [0, 0, 3.5 * model.BOX], atol=1e-12)
    assert set(r.roots.tolist()) == {0, 1}


def test_unlocking_the_root_without_the_other_end_is_an_issue() -> None:
    r = run_program(parse_program("unlock 0 C0X\nmove 0 0 1 1 0 0\n"), "SRS")
    assert [i.kind for i in r.issues] == ["unsupported"]
    assert r.issues[0].line == 1
    assert r.final_root is Root.C0X


def test_clouds_present_and_contain_the_poses() -> None:
    r = run_program(parse_program(WALK), "SRS")
    for m in r.moves:
        assert m.cloud is not None
        boxes = {tuple(b) for b in m.cloud.boxes.tolist()}
        assert (0, 0, 0) in boxes
        kin = (backward_kinematics if m.root is Root.C3X else forward_kinematics)
        for q in (m.q_from, m.q_to):
            for b in kin(q, "SRS").element_boxes[0].tolist():
                assert tuple(b) in boxes
    # No cloud asked: none computed.
    r2 = run_program(parse_program(WALK), "SRS", ProgramSettings(clouds=False))
    assert all(m.cloud is None and m.free is None for m in r2.moves)


def test_free_and_not_free_against_an_occupancy() -> None:
    text = "move 0 0 1 1 0 0\n"
    r = run_program(parse_program(text), "SRS")
    cloud = r.moves[0].cloud
    assert cloud is not None and r.moves[0].free is None
    inside = cloud.boxes[len(cloud.boxes) // 2]
    hit = run_program(parse_program(text), "SRS", occupancy=[inside.tolist(), [5, 5, 5]])
    assert hit.moves[0].free is False
    assert hit.moves[0].colliding_boxes.tolist() == [inside.tolist()]
    assert [i.kind for i in hit.issues] == ["collision"] and hit.issues[0].line == 1
    assert hit.free is False and not hit.ok
    miss = run_program(parse_program(text), "SRS", occupancy=[[5, 5, 5]])
    assert miss.moves[0].free is True and miss.free is True and miss.ok
    # The same through a bitset over a grid.
    grid = Grid.centred((5, 5, 5))
    occ = Occupancy.from_words(grid, grid.words_from_boxes([inside]))
    assert run_program(parse_program(text), "SRS", occupancy=occ).moves[0].free is False


def test_occupancy_is_in_the_world_frame_after_a_swap() -> None:
    r = run_program(parse_program(WALK), "SRS")
    last = r.moves[-1]
    assert last.cloud is not None
    # A root-frame cloud box of the last move, expressed in the world, is what collides.
    box = last.cloud.boxes[-1]
    t = last.root2world
    world = np.rint((box * model.BOX) @ t[:3, :3].T / model.BOX + t[:3, 3] / model.BOX)
    hit = run_program(parse_program(WALK), "SRS", occupancy=[world.astype(int).tolist()])
    assert hit.moves[-1].free is False
    assert hit.moves[-1].colliding_boxes.tolist() == [box.tolist()]


def test_ik_failure_is_a_value_with_its_line() -> None:
    r = run_program(parse_program("move 0 0 1 1 0 0\nreach 5 5 5 0 0 1 0\nstep 1\n"), "SRS")
    assert len(r.moves) == 1
    assert [(i.line, i.kind) for i in r.issues] == [(2, "ik_unreachable")]
    np.testing.assert_array_equal(r.q[-1], model.rad_from_move([0, 0, 1, 1, 0, 0]))


def test_vc_instruction_records_its_approach() -> None:
    r = run_program(parse_program("moveVC 0 0 1 1 0 0\n"), "SRS",
                    ProgramSettings(vc_method="vc"))  # type: ignore[arg-type]
    assert [m.phase for m in r.moves] == ["approach", "vc", "goal"]
    (a,) = r.approaches
    assert a.line == 1 and a.used == "vc" and a.docking_angle is not None
    np.testing.assert_array_equal(r.q[-1], model.rad_from_move([0, 0, 1, 1, 0, 0]))


def test_grab_without_a_plate_is_an_issue() -> None:
    r = run_program(parse_program("move 0 0 1 1 0 0\ngrab\nrelease\n"), "SRS")
    assert [(i.line, i.kind) for i in r.issues] == [(2, "no_plate"), (3, "not_holding")]


def test_result_dict_is_json() -> None:
    r = run_program(parse_program(WALK + "moveVC 0 0 1 1 0 0\n"), "SRS")
    d = program_result_to_dict(r, "move")
    text = json.dumps(d)
    back = json.loads(text)
    assert back["trajectory"]["q"][-1] == pytest.approx([0, 0, 1, 1, 0, 0])
    assert back["locks"][1]["root"] == "C3X"
    assert {"line", "instruction", "from", "to", "cloud", "free", "colliding_boxes"} <= set(
        back["moves"][0])
    assert len(back["trajectory"]["times"]) == len(back["trajectory"]["q"])
    with pytest.raises(ValueError, match="units"):
        program_result_to_dict(r, "deg")
