"""A lift in legs with regrips (issue 16): splitting, plates put down between legs, refusals."""

from __future__ import annotations

import math

import numpy as np
import pytest

from roombots.room.lift import LiftStatus
from roombots.room.lift_plate import LargePlate, turn_about_z
from roombots.room.lift_regrip import (
    DEFAULT_REGRIP,
    RegripSettings,
    leg_poses,
    leg_program,
    plan_regrip_lift,
    plate_at_pose,
    split_task,
)
from roombots.room.lift_view import regrip_result_to_dict

from .test_lift import PLATE, ROOM, robots


def test_split_task_turns_first_then_carries_within_the_leg_limits() -> None:
    shares = split_task((0.3, 0.0), math.pi / 2, DEFAULT_REGRIP)
    turns = [t for _c, t in shares if t]
    carries = [c for c, t in shares if not t]
    assert len(turns) == 6 and all(abs(t - math.radians(15)) < 1e-12 for t in turns)
    assert len(carries) == 6 and all(np.allclose(c, [0.05, 0.0]) for c in carries)
    assert [bool(t) for _c, t in shares] == [True] * 6 + [False] * 6  # the turn comes first
    rest = PLATE.rest2world()
    poses = leg_poses(rest, shares)
    goal = turn_about_z(rest, math.pi / 2)
    goal[:2, 3] += [0.3, 0.0]
    assert len(poses) == 13 and np.abs(poses[-1] - goal).max() < 1e-12
    assert split_task((0.0, 0.0), 0.0, DEFAULT_REGRIP)[0][1] == 0.0  # one leg, lift only
    with pytest.raises(ValueError, match="max_legs"):
        split_task((0.3, 0.0), math.pi / 2, RegripSettings(max_legs=5))
    assert leg_program(0.2, np.array([0.0, 0.03]), math.radians(-8)) == \
        "lift 0.2\ncarry 0 0.03\nturn -8\nput\n"


def test_a_plate_put_down_between_legs_lies_where_the_leg_left_it() -> None:
    rest = PLATE.rest2world()
    pose = turn_about_z(rest, math.radians(37.0))
    pose[:2, 3] += [0.071, -0.023]
    moved = plate_at_pose(PLATE, pose)
    assert np.abs(moved.rest2world() - pose).max() < 1e-12
    assert moved.describe()["yaw"] == pytest.approx(math.radians(37.0))
    with pytest.raises(ValueError, match=r"plate\.yaw"):
        LargePlate(PLATE.size, PLATE.at, 0, 4.0)


def test_one_leg_when_the_footholds_reach_and_a_refusal_without_a_roadmap() -> None:
    one = plan_regrip_lift(ROOM, PLATE, robots(), 0.1, (0.0, 0.03), 0.0, None,
                           RegripSettings(max_carry_per_leg=0.05))
    assert one.ok and len(one.legs) == 1 and one.regrips == ()
    assert one.legs[0].robots[0].foothold == robots()[0].foothold
    assert one.max_position_error <= 1e-3 and one.max_angle_error <= math.radians(0.5)
    # a -16° turn in legs of at most 8° is two: the second needs a regrip, so walks, so a
    # roadmap
    two = plan_regrip_lift(ROOM, PLATE, robots(), 0.1, (0.0, 0.0), math.radians(-16), None,
                           RegripSettings(max_turn_per_leg=math.radians(8), heights=()))
    assert two.status is LiftStatus.OUT_OF_REACH
    assert "leg 2" in two.reason and "no roadmap" in two.reason
    assert len(two.legs) == 1 and two.legs[0].lift.ok  # the first leg is planned
    # its JSON view: every leg with its plate and footholds, the largest error over the legs
    view = regrip_result_to_dict(two, "rad", include_clouds=False)
    assert view["status"] == "out_of_reach" and view["regrip"] is True
    assert view["regrips"] == [] and len(view["legs"]) == 1  # type: ignore[arg-type]
    leg = view["legs"][0]  # type: ignore[index]
    assert leg["status"] == "ok" and leg["program"] == "lift 0.1\nturn -8\nput\n"
    assert leg["robots"][0]["site"] == [3, 3, 1, 0, 0, -1, 1]
    assert np.asarray(leg["trajectory"]["q"]).shape[1:] == (2, 6)
    assert view["max_constraint_error"]["position_m"] == two.max_position_error  # type: ignore[index]
