"""Between a grip and the roadmap (issue 16, round 3): the planned departure and approach, the
exact plate clearance, the milestone planner around a lying plate, a regrip that uses them."""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
import pytest

from roombots import model
from roombots.planning.lookup import default_index
from roombots.planning.planner import astar
from roombots.planning.roadmap import Roadmap
from roombots.room.footholds import Fixed, cloud_q
from roombots.room.lift import LiftResult, LiftSettings, plan_lift
from roombots.room.lift_chain import Arm
from roombots.room.lift_connect import (
    APPROACH,
    DEPART,
    ConnectSettings,
    GripConnection,
    _occupancy,
    _subdivided,
    connect_grip,
    grip_roll,
    move_samples,
    plate_gaps,
    roadmap_moves,
)
from roombots.room.lift_plate import LargePlate, grip2connector
from roombots.room.lift_regrip import (
    RegripSettings,
    body_boxes,
    is_milestone,
    leg_poses,
    plan_regrip_lift,
    plate_at_pose,
    split_task,
    stance_end,
)
from roombots.room.lift_view import regrip_result_to_dict

from .test_lift import PLATE, ROOM, robots

SETTINGS = LiftSettings()


@pytest.fixture(scope="module")
def roadmap(tmp_path_factory: pytest.TempPathFactory) -> Roadmap:
    from db.store import open_store

    from .test_walk import full_srs_db

    return open_store(full_srs_db(tmp_path_factory)).roadmap("SRS")


@lru_cache(maxsize=1)
def leg_one() -> tuple[LiftResult, LargePlate]:
    """``lift 0.1 / turn -8 / put`` from the working set-up, and the plate where it lies then."""
    r = plan_lift(ROOM, PLATE, robots(), "lift 0.1\nturn -8\nput\n", SETTINGS)
    assert r.ok, r.reason
    shares = split_task((0.0, 0.0), math.radians(-8), RegripSettings())
    return r, plate_at_pose(PLATE, leg_poses(PLATE.rest2world(), shares)[1])


def _grip_end(r: LiftResult, i: int) -> np.ndarray:
    unlock = next(p for p in r.phases if p.name == "unlock")
    return np.asarray(r.q[unlock.start, i])


def _check_connection(c: GripConnection, i: int, plate: LargePlate, q_grip: np.ndarray,
                      other: np.ndarray, roadmap: Roadmap) -> None:
    foot = robots()[i].foothold
    arm = Arm(foot, SETTINGS.connection)
    above = c.path[0] if c.direction == DEPART else c.path[-1]
    milestone = c.path[-1] if c.direction == DEPART else c.path[0]
    # it starts (ends) approach_height above the grip, the end connector's frame kept
    roll = grip_roll(plate, arm, q_grip, robots()[i].connector or ("y-", "y+")[i])
    grip = plate.rest2world() @ plate.connector2plate(("y-", "y+")[i]) @ grip2connector(roll)
    f = arm.frames(above[None])[0][0]
    assert np.allclose(f[:3, 3] - grip[:3, 3], [0, 0, SETTINGS.approach_height], atol=1e-7)
    assert np.allclose(f[:3, :3], grip[:3, :3], atol=1e-7)
    # it ends (starts) on a roadmap milestone, the one it names
    assert is_milestone(roadmap, foot, milestone)
    assert np.allclose(milestone, c.milestone)
    # the servo samples run through the waypoints; the cloud meets neither the room's solid
    # boxes nor the other robot; the plate's exact clearance is positive on every sample
    assert np.allclose(c.samples[0], c.path[0]) and np.allclose(c.samples[-1], c.path[-1])
    assert not ROOM.is_solid(c.cloud).any() and ROOM.contains(c.cloud).all()
    taken = {tuple(b) for b in other.tolist()}
    assert not any(tuple(b) in taken for b in c.cloud.tolist())
    dense = _subdivided(c.samples, 0.002)
    assert plate_gaps(plate, arm, dense).min() > 0
    assert c.min_plate_gap > 0


def test_the_plate_clearance_is_exact_at_the_grip_and_above_it() -> None:
    r, plate = leg_one()
    arm = Arm(robots()[0].foothold, SETTINGS.connection)
    grip = _grip_end(r, 0)
    # on the grip the gripping half (submodule 7, C3X's) lies flush on the plate: gap 0
    at_grip = plate_gaps(plate, arm, grip[None], per_submodule=True)[0]
    assert abs(at_grip[7]) < 1e-6 and at_grip[:6].min() > 0
    # the lift's departure ends 2 cm straight above it: 2 cm under submodule 7, and every
    # submodule clear of the slab
    above = plate_gaps(plate, arm, r.q[-1:, 0], per_submodule=True)[0]
    assert above[7] == pytest.approx(SETTINGS.approach_height, abs=1e-6)
    assert above.min() > 0.01 and plate_gaps(plate, arm, r.q[-1:, 0])[0] == above.min()
    # the plate's boxes contain the robot's end element there: a box test would refuse it
    lying = {tuple(b) for b in plate.boxes().tolist()}
    boxes = body_boxes(robots()[0].foothold, r.q[-1, 0], SETTINGS)
    assert any(tuple(b) in lying for b in boxes.tolist())


def test_departure_and_approach_are_clean_paths_between_the_grip_and_a_milestone(
        roadmap: Roadmap) -> None:
    r, plate = leg_one()
    for i in range(2):
        other = body_boxes(robots()[1 - i].foothold, r.q[-1, 1 - i], SETTINGS)
        q_grip = _grip_end(r, i)
        dep = connect_grip(ROOM, roadmap, robots()[i].foothold, q_grip, plate,
                           ("y-", "y+")[i], other, DEPART, SETTINGS)
        assert isinstance(dep, GripConnection), dep
        assert np.allclose(dep.path[0], r.q[-1, i], atol=1e-6)  # where the lift left it
        _check_connection(dep, i, plate, q_grip, other, roadmap)
        app = connect_grip(ROOM, roadmap, robots()[i].foothold, q_grip, plate,
                           ("y-", "y+")[i], other, APPROACH, SETTINGS)
        assert isinstance(app, GripConnection), app
        _check_connection(app, i, plate, q_grip, other, roadmap)
    with pytest.raises(ValueError, match="direction"):
        connect_grip(ROOM, roadmap, robots()[0].foothold, _grip_end(r, 0), plate, "y-",
                     np.zeros((0, 3), dtype=np.int64), "sideways", SETTINGS)


def test_a_blocked_connection_says_why(roadmap: Roadmap) -> None:
    r, plate = leg_one()
    q_grip = _grip_end(r, 0)
    one = ConnectSettings(heights=(0.0,), n_milestones=1)
    free = connect_grip(ROOM, roadmap, robots()[0].foothold, q_grip, plate, "y-",
                        np.zeros((0, 3), dtype=np.int64), DEPART, SETTINGS, one)
    assert isinstance(free, GripConnection)
    # the same move with its swept boxes taken by someone else (all but the robot's root box)
    root = tuple(robots()[0].foothold.site[:3])
    block = np.array([b for b in free.cloud.tolist() if tuple(b) != root])
    why = connect_grip(ROOM, roadmap, robots()[0].foothold, q_grip, plate, "y-", block,
                       DEPART, SETTINGS, one)
    assert isinstance(why, str)
    assert "1 moves tried" in why and "1 meet the room or the other robot" in why
    with pytest.raises(ValueError, match="heights"):
        ConnectSettings(heights=())


def test_the_milestone_planner_around_a_lying_plate(roadmap: Roadmap) -> None:
    r, plate = leg_one()
    foot = robots()[0].foothold
    dep = connect_grip(ROOM, roadmap, foot, _grip_end(r, 0), plate, "y-",
                       np.zeros((0, 3), dtype=np.int64), DEPART, SETTINGS)
    assert isinstance(dep, GripConnection)
    start = dep.milestone
    i_shape = start + model.wrap_angle(np.zeros(6) - start)
    # without the plate it is the roadmap's A* (the same path and cost)
    plain = roadmap_moves(ROOM, roadmap, foot, start, [i_shape],
                          np.zeros((0, 3), dtype=np.int64), SETTINGS)
    assert not isinstance(plain, str), plain
    path, j = plain
    index = default_index(roadmap)
    occ = _occupancy(ROOM, roadmap, foot, np.zeros((0, 3), dtype=np.int64))
    a, b = index.row_of_q(cloud_q(foot, start)), index.row_of_q(cloud_q(foot, i_shape))
    assert a is not None and b is not None
    ref = astar(roadmap, a, b, occ, "time")
    assert ref.found and j == 0 and len(path) == len(ref.path)
    # with the plate: a path whose every servo sample clears the slab exactly
    out = roadmap_moves(ROOM, roadmap, foot, start, [i_shape], np.zeros((0, 3), dtype=np.int64),
                        SETTINGS, plate)
    assert not isinstance(out, str), out
    steps, _j = out
    assert np.allclose(steps[0], start) and is_milestone(roadmap, foot, steps[-1])
    arm = Arm(foot, SETTINGS.connection)
    dense = _subdivided(move_samples(steps, SETTINGS), 0.002)
    assert plate_gaps(plate, arm, dense).min() > 0


def test_the_end_a_walk_can_lock_on_a_floor_site() -> None:
    # every lock swaps the held end and a floor step moves it an odd number of boxes
    assert stance_end(Fixed.C0X, (3, 3, 1), (3, 4, 1)) is Fixed.C3X
    assert stance_end(Fixed.C0X, (3, 3, 1), (4, 4, 1)) is Fixed.C0X
    assert stance_end(Fixed.C3X, (3, 3, 1), (3, 6, 1)) is Fixed.C0X


def test_two_legs_with_a_planned_departure_and_approach_between_them(roadmap: Roadmap) -> None:
    """-16° in legs of 8°: both robots depart from their grips (planned), stand at a
    milestone, approach again (planned) and the second leg is gripped from there. The
    departure of the previous round (a direct servo move to the 8 nearest milestones, the
    plate's boxes solid) refused this task."""
    res = plan_regrip_lift(ROOM, PLATE, robots(), 0.1, (0.0, 0.0), math.radians(-16), roadmap,
                           RegripSettings(max_turn_per_leg=math.radians(8), heights=()))
    assert res.ok, res.reason
    assert len(res.legs) == 2 and len(res.regrips) == 1
    assert res.max_position_error <= 1e-3 and res.max_angle_error <= math.radians(0.5)
    first, second = res.legs
    for w in res.regrips[0]:
        i = w.robot
        # the departure starts where leg 1 left the robot, the approach ends where leg 2
        # starts it, and both are clear of the room
        assert np.allclose(w.return_q[0], first.lift.q[-1, i])
        assert np.allclose(w.approach_q[-1], np.asarray(second.robots[i].q))
        assert np.allclose(w.q, np.asarray(second.robots[i].q))
        assert is_milestone(roadmap, w.foothold, w.approach_q[0])
        for cloud in (w.return_cloud, w.approach_cloud):
            assert not ROOM.is_solid(cloud).any()
        assert w.retreats[0] is not None and w.retreats[1] is not None
    # leg 2 descends onto its grip from the approach's end (not holding at its start)
    assert [p.name for p in second.lift.phases][:2] == ["approach", "descend"]
    # the program: the legs' lift programs, each regrip as comments between them
    assert res.program.startswith("# leg 1\nlift 0.1\nturn -8\nput\n# regrip before leg 2\n")
    assert "# robot 0: departs (" in res.program and "approaches its grip" in res.program
    assert res.program.endswith("# leg 2\nlift 0.1\nturn -8\nput\n")
    view = regrip_result_to_dict(res, "rad", include_clouds=False)
    robot = view["regrips"][0]["robots"][0]  # type: ignore[index]
    assert np.asarray(robot["approach"]["path"]).shape[1] == 6
    assert robot["back"]["retreat_m"] == res.regrips[0][0].retreats[0]
