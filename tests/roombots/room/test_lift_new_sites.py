"""Lift in legs on NEW sites (issue 16, round 4): walks next to the lying plate with its slab
checked exactly, a leg gripped from sites the robots walked to."""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
import pytest

from roombots import model
from roombots.planning.roadmap import Roadmap
from roombots.room import builders
from roombots.room.footholds import Fixed, Foothold
from roombots.room.lift_chain import Arm
from roombots.room.lift_connect import _subdivided, plate_gaps, roadmap_moves
from roombots.room.lift_plate import LargePlate, turn_about_z
from roombots.room.lift_regrip import (
    DEFAULT_REGRIP,
    RegripResult,
    RegripSettings,
    _undock_link,
    leg_poses,
    plan_regrip_lift,
    plan_walk_near_plate,
    plate_at_pose,
    split_task,
    walk_plate_gap,
)
from roombots.room.lift_view import regrip_result_to_dict
from roombots.room.room import Room
from roombots.room.walk import LockStep, WalkGoal, WalkStart, plan_walk

from .test_lift import PLATE, ROOM, robots

NO_BOXES = np.zeros((0, 3), dtype=np.int64)


@pytest.fixture(scope="module")
def roadmap(tmp_path_factory: pytest.TempPathFactory) -> Roadmap:
    from db.store import open_store

    from .test_walk import full_srs_db

    return open_store(full_srs_db(tmp_path_factory)).roadmap("SRS")


def test_a_walk_next_to_the_lying_plate_checked_exactly(roadmap: Roadmap) -> None:
    """From the working set-up's site (the I shape), one box along, at the roll that takes
    three locks: with the plate's boxes solid there is no walk; without the plate the
    quickest walk lays an element in the slab; the exact walk is clear of it."""
    plate = plate_at_pose(PLATE, turn_about_z(PLATE.rest2world(), math.radians(15)))
    start = WalkStart(Fixed.C0X, (3, 3, 1, 0, 0, -1, 1), np.zeros(6))
    goal = WalkGoal((3, 2, 1, 0, 0, -1, 1), Fixed.C3X)
    boxes = plan_walk(ROOM, start, goal, roadmap, extra_solid=plate.boxes())
    assert not boxes.found and boxes.status.value == "no_path"
    plain = plan_walk(ROOM, start, goal, roadmap)
    assert plain.found
    gap, met = walk_plate_gap(plain, plate, DEFAULT_REGRIP.lift)
    assert gap < -1e-3 and met  # through the 1.6 mm slab, in plate boxes
    assert met <= {tuple(b) for b in plate.boxes().tolist()}
    only_boxes, n = plan_walk_near_plate(ROOM, start, goal, roadmap, plate, NO_BOXES,
                                         RegripSettings(exact_plate_walks=0))
    assert not only_boxes.found and n == 1
    walk, n = plan_walk_near_plate(ROOM, start, goal, roadmap, plate, NO_BOXES,
                                   DEFAULT_REGRIP)
    assert walk.found and walk.verified and n >= 2
    assert walk_plate_gap(walk, plate, DEFAULT_REGRIP.lift)[0] > 0
    locks = [st for st in walk.steps if isinstance(st, LockStep)]
    assert locks[-1].site == goal.site and len(locks) == 3
    # the other robot stays solid: a robot body over the goal's box blocks the walk
    blocked, _n = plan_walk_near_plate(ROOM, start, goal, roadmap, plate,
                                       np.array([[3, 2, 1], [3, 2, 2]]), DEFAULT_REGRIP)
    assert not blocked.found


@lru_cache(maxsize=1)
def turn_30(roadmap: Roadmap) -> RegripResult:
    return plan_regrip_lift(ROOM, PLATE, robots(), 0.1, (0.0, 0.0), math.radians(30), roadmap,
                            RegripSettings(max_stances=24))


def test_a_leg_gripped_from_new_sites_after_walks(roadmap: Roadmap) -> None:
    """+30° in legs of 15°: leg 2 is gripped from sites two boxes off the robots' line,
    reached by walks of several locks next to the plate lying at +15°."""
    res = turn_30(roadmap)
    assert res.ok, res.reason
    assert len(res.legs) == 2 and len(res.regrips) == 2  # before leg 1 too (rolls change)
    assert res.max_position_error <= 1e-3 and res.max_angle_error <= math.radians(0.5)
    start = robots()
    second = res.legs[1]
    for i in range(2):
        assert second.robots[i].foothold.site[:3] != start[i].foothold.site[:3]  # new box
    for leg, regrip in zip(res.legs, res.regrips, strict=True):
        for w in regrip:
            # every walk step is clear of the room, the other robot and the plate's slab
            assert w.walk.found and w.walk.verified
            assert walk_plate_gap(w.walk, leg.plate, DEFAULT_REGRIP.lift)[0] > 0
            locks = [st for st in w.walk.steps if isinstance(st, LockStep)]
            assert locks and locks[-1].site == w.foothold.site
            assert w.foothold == leg.robots[w.robot].foothold
            assert np.allclose(w.q, np.asarray(leg.robots[w.robot].q))
    view = regrip_result_to_dict(res, "rad", include_clouds=False)
    assert view["status"] == "ok" and len(view["legs"]) == 2  # type: ignore[arg-type]
    assert view["legs"][1]["robots"][0]["site"] == list(second.robots[0].foothold.site)  # type: ignore[index]
    assert "walks" in res.program and "# leg 2\n" in res.program


def test_out_of_a_walks_docking_pose_beside_the_plate(roadmap: Roadmap) -> None:
    """A one-lock walk along the long edge of a plate turned 90° ends as a U with both ends
    on the floor: every roadmap edge out of it takes the floor box under the end just
    released (conservative clouds, flush contact), so the milestone planner reaches nothing;
    with that box exempt on the first edge it goes on to the I shape, clear of the slab."""
    room = builders.floor(Room.empty((15, 11, 6)))
    plate = LargePlate((0.44, 0.22, 0.0016), (8.0, 5, 1), 0, math.pi / 2)
    walk, _n = plan_walk_near_plate(room, WalkStart(Fixed.C0X, (7, 2, 1, 0, 0, -1, 3),
                                                    np.zeros(6)),
                                    WalkGoal((8, 2, 1, 0, 0, -1, 1), Fixed.C3X), roadmap,
                                    plate, NO_BOXES, DEFAULT_REGRIP)
    assert walk.found and walk.final_q_rad is not None
    foot = Foothold(Fixed.C3X, (8, 2, 1, 0, 0, -1, 1))
    docked = np.asarray(walk.final_q_rad)
    for exact in (False, True):
        why = roadmap_moves(room, roadmap, foot, docked, [np.zeros(6)], NO_BOXES,
                            DEFAULT_REGRIP.lift, plate, DEFAULT_REGRIP.connect,
                            exact_milestones=exact)
        assert isinstance(why, str) and "1 milestones reached" in why
    got = _undock_link(room, roadmap, foot, docked, [np.zeros(6)], plate, NO_BOXES,
                       DEFAULT_REGRIP)
    assert got is not None
    samples, cloud, j = got
    assert j == 0 and np.allclose(samples[0], docked)
    assert np.abs(model.wrap_angle(samples[-1])).max() < 1e-9  # the I shape
    # its cloud (the released end's floor box left out) takes no solid box
    assert len(cloud) and not (room.is_solid(cloud) | ~room.contains(cloud)).any()
    gaps = plate_gaps(plate, Arm(foot, DEFAULT_REGRIP.lift.connection),
                      _subdivided(samples, DEFAULT_REGRIP.connect.clearance_step))
    assert gaps.min() > 0


def test_carry_legs_of_a_fixed_length_and_the_new_settings_checked() -> None:
    half = RegripSettings(carry_step=0.055, max_carry_per_leg=0.055)
    shares = split_task((0.3, 0.0), 0.0, half)
    assert [round(float(c[0]), 6) for c, _t in shares] == [0.055] * 5 + [0.025]
    poses = leg_poses(PLATE.rest2world(), shares)
    assert poses[2][0, 3] - poses[0][0, 3] == pytest.approx(0.11)  # a whole box per 2 legs
    assert len(split_task((0.3, 0.0), 0.0, DEFAULT_REGRIP)) == 6  # equal legs: unchanged
    for bad, field in [({"carry_step": 0.06}, "carry_step"), ({"backtrack": -1}, "backtrack"),
                       ({"max_ok_stances": 0}, "max_ok_stances"),
                       ({"exact_plate_walks": 65}, "exact_plate_walks")]:
        with pytest.raises(ValueError, match=field):
            RegripSettings(**bad)  # type: ignore[arg-type]
