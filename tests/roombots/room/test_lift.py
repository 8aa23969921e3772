"""Cooperative lift (issue 16): the closed chain along the motion, refusals, clouds."""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
import pytest

from roombots.model.motion import MotionSettings
from roombots.programs.instructions import ProgramError
from roombots.room import builders
from roombots.room.footholds import Foothold
from roombots.room.lift import (
    GOAL_ANGLE_ERROR,
    GOAL_POSITION_ERROR,
    LiftResult,
    LiftRobot,
    LiftSettings,
    LiftStatus,
    frame_errors,
    plan_lift,
    servo_goals,
    track_goals,
)
from roombots.room.lift_plate import LargePlate, grip2connector
from roombots.room.lift_program import parse_lift_program
from roombots.room.room import Room

ROOM = builders.floor(Room.empty((13, 7, 6)))
PLATE = LargePlate((0.44, 0.22, 0.0016), (6.0, 3, 1))
FEET = (Foothold.on(ROOM, "C0X", (3, 3, 1, 0, 0, -1, 1)),
        Foothold.on(ROOM, "C0X", (9, 3, 1, 0, 0, -1, 3)))


@lru_cache(maxsize=1)
def grip_q() -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Both robots' joints holding the plate (found once from the I shape, clouds off)."""
    r = plan_lift(ROOM, PLATE, (LiftRobot(FEET[0], (0.0,) * 6), LiftRobot(FEET[1], (0.0,) * 6)),
                  "lift 0.2\nput\n", LiftSettings(clouds=False))
    lock = next(p for p in r.phases if p.name == "lock")
    return tuple(r.q[lock.start, 0]), tuple(r.q[lock.start, 1])


def robots() -> tuple[LiftRobot, LiftRobot]:
    a, b = grip_q()
    return LiftRobot(FEET[0], a), LiftRobot(FEET[1], b)


@lru_cache(maxsize=4)
def lift(program: str, clouds: bool = True) -> LiftResult:
    return plan_lift(ROOM, PLATE, robots(), program, LiftSettings(clouds=clouds))


def test_plate_connectors_are_one_and_a_half_boxes_from_the_centre() -> None:
    c = PLATE.connectors_world()
    assert set(c) == {"y-", "y+"}
    assert np.allclose(c["y-"][:3, 3], [4.5 * 0.11, 0.33, 0.055 + 0.0016])
    assert np.allclose(c["y+"][:3, 3], [7.5 * 0.11, 0.33, 0.055 + 0.0016])
    square = LargePlate((0.44, 0.44, 0.0016), (6.0, 3, 1))
    assert square.connector_names == ("y-", "y+", "z-", "z+")
    assert np.allclose(square.connectors_world()["z+"][:3, 3], [0.66, 0.33 + 0.165, 0.0566])
    # lying plate: the bottom 1.6 mm of its boxes, none of the floor
    boxes = PLATE.boxes()
    assert set(boxes[:, 2].tolist()) == {1}


def test_constraint_holds_at_every_servo_step() -> None:
    r = lift("lift 0.1\ncarry 0 0.03\nput\n")
    assert r.status is LiftStatus.OK, r.reason
    assert r.max_position_error <= GOAL_POSITION_ERROR
    assert r.max_angle_error <= GOAL_ANGLE_ERROR
    # independent re-check from the returned samples: forward kinematics of each robot
    from roombots.room.footholds import connector2world
    assert r.grip is not None
    held = (r.times >= r.grip[0]) & (r.times <= r.grip[1])
    for i in range(2):
        frames = connector2world(FEET[i], r.q[held, i], "SRS", 17)
        target = (r.plate_poses[held] @ PLATE.connector2plate(r.connectors[i])
                  @ grip2connector(r.grip_rolls[i]))
        pe, ae = frame_errors(frames, target)
        assert pe.max() <= 1e-3 and ae.max() <= GOAL_ANGLE_ERROR
    # the plate really went up by 10 cm, 3 cm along y and back down; a turn of -10°
    z = r.plate_poses[:, 2, 3]
    assert z.max() == pytest.approx(z[0] + 0.1, abs=1e-9)
    assert z[-1] == pytest.approx(z[0], abs=1e-9)
    assert r.plate_poses[-1, 1, 3] - r.plate_poses[0, 1, 3] == pytest.approx(0.03, abs=1e-9)
    turned = lift("lift 0.1\nturn -10\nput\n", clouds=False)
    assert turned.status is LiftStatus.OK, turned.reason
    p = turned.plate_poses[-1]
    assert math.degrees(math.atan2(p[1, 1], p[0, 1])) == pytest.approx(-10.0, abs=1e-6)
    assert turned.max_position_error <= GOAL_POSITION_ERROR
    # the servo speeds are respected at every step
    from roombots import model
    dq = np.abs(np.diff(r.q, axis=0)) / model.DT
    assert (dq <= model.MAX_SPEED + 1e-9).all()


def test_servo_goals_make_the_law_land_on_the_samples() -> None:
    rng = np.random.default_rng(1)
    q = np.cumsum(rng.uniform(-0.02, 0.02, size=(50, 2, 6)), axis=0)
    out = track_goals(q[0], servo_goals(q))
    assert np.abs(out - q).max() < 1e-12
    # with an acceleration limit the law lags: the check sees it
    slow = MotionSettings(acceleration=0.5)
    lag = track_goals(q[0], servo_goals(q, slow), slow)
    assert np.abs(lag - q).max() > 1e-3


def test_violation_over_the_grip_tolerance_is_refused() -> None:
    settings = LiftSettings(clouds=False, motion=MotionSettings(acceleration=2.0))
    r = plan_lift(ROOM, PLATE, robots(), "lift 0.1\nput\n", settings)
    assert r.status is LiftStatus.VIOLATION
    assert r.max_position_error > settings.grip_position_tolerance or \
        r.max_angle_error > settings.grip_angle_tolerance
    assert "refused" in r.reason


def test_out_of_reach_and_no_consistent_ik() -> None:
    r = plan_lift(ROOM, PLATE, robots(), "lift 0.6\nput\n", LiftSettings(clouds=False))
    assert r.status is LiftStatus.OUT_OF_REACH
    assert "robot" in r.reason and len(r.q) == 0


def test_clouds_of_both_robots_and_the_plate() -> None:
    r = lift("lift 0.1\ncarry 0 0.03\nput\n")
    assert r.clouds
    held = [c for c in r.clouds if r.grip is not None
            and r.grip[0] <= c.start * 0.016 and c.end * 0.016 <= r.grip[1]]
    assert held
    # conservative: the plate's boxes at every servo step of a chunk are in that chunk's
    # plate cloud (or in robot 0's body cloud, which carries it)
    for c in held:
        swept = {tuple(b) for b in c.plate.tolist()} | {tuple(b) for b in c.robots[0].tolist()}
        for k in range(c.start, c.end + 1):
            at = {tuple(b) for b in PLATE.boxes(r.plate_poses[k]).tolist()}
            assert at <= swept
    assert any(len(c.plate) for c in held)
    for c in r.clouds:
        for boxes in c.robots:
            assert not ROOM.is_solid(boxes).any()
        a = {tuple(b) for b in c.robots[0].tolist()}
        assert not a & {tuple(b) for b in c.robots[1].tolist()}
    # both roots are in their robot's clouds
    assert [3, 3, 1] in r.clouds[0].robots[0].tolist()
    assert [9, 3, 1] in r.clouds[0].robots[1].tolist()


def test_collision_with_the_room_is_reported() -> None:
    blocked = builders.add_block(ROOM, (5, 2, 3), (7, 4, 3), sites=False)
    r = plan_lift(blocked, PLATE, robots(), "lift 0.2\nput\n", LiftSettings())
    assert r.status is LiftStatus.COLLISION
    assert "solid box" in r.reason or "meets" in r.reason


def test_bad_input_is_a_value_error() -> None:
    with pytest.raises(ProgramError, match="line 2: carry expects 2 numbers"):
        parse_lift_program("lift 0.1\ncarry 0.1\n")
    with pytest.raises(ProgramError, match="line 1: expected one of"):
        parse_lift_program("jump 3\n")
    with pytest.raises(ValueError, match=r"plate\.size"):
        LargePlate((0.2, 0.22, 0.0016))
    with pytest.raises(ValueError, match="plate: expected to lie in free boxes"):
        plan_lift(ROOM, LargePlate((0.44, 0.22, 0.0016), (6.0, 3, 0)), robots(), "lift 0.1\n")
    with pytest.raises(ValueError, match="max_duration_s"):
        plan_lift(ROOM, PLATE, robots(), "lift 0.1\nput\n",
                  LiftSettings(clouds=False, max_duration_s=0.5))


def test_half_way_poses_and_compiled_kernels_equal_the_numpy_versions() -> None:
    import roombots.room.lift as L
    from roombots import model
    from roombots.room.lift_plate import PlateSegment

    # half-way poses: the vectorised form equals the segment's own interpolation at s = 1/2
    rest = PLATE.rest2world()
    legs = L.program_segments(parse_lift_program("lift 0.1\ncarry 0.02 -0.01\nturn 30\nput\n"),
                              rest)
    poses = np.concatenate([seg.poses(np.linspace(0, 1, 7)) for _l, seg in legs])
    ref = np.stack([PlateSegment("", poses[k], poses[k + 1]).poses(np.array([0.5]))[0]
                    for k in range(len(poses) - 1)])
    assert np.abs(L._mid_poses(poses) - ref).max() < 1e-12
    # compiled continuation == the numpy one (same branch, to the Newton tolerance)
    arm = L.Arm(FEET[0], model.DEFAULT_CONNECTION)
    a, _b = grip_q()
    r = lift("lift 0.1\ncarry 0 0.03\nput\n", clouds=False)
    targets = L._grip_targets(PLATE, np.concatenate(
        [seg.poses(np.linspace(0, 1, 21)) for _l, seg in
         L.program_segments(parse_lift_program("lift 0.1\nput\n"), rest)]),
        r.connectors[0], r.grip_rolls[0])
    fast = L._continue(arm, targets, np.asarray(a), LiftSettings())
    slow = L.continue_reference(arm, targets, np.asarray(a), LiftSettings())
    assert fast is not None and slow is not None
    assert np.abs(fast - slow).max() < 1e-6
    pe, ae = frame_errors(arm.frames(fast)[0], targets)
    assert pe.max() < 1e-6 and ae.max() < 1e-6
    # a jump limit below the path's largest step refuses it in both
    tight = LiftSettings(max_joint_jump=float(np.abs(np.diff(fast, axis=0)).max()) * 0.5)
    assert L._continue(arm, targets, np.asarray(a), tight) is None
    assert L.continue_reference(arm, targets, np.asarray(a), tight) is None
    # compiled Newton == numpy Newton on random targets for both held ends (C3X reverses)
    rng = np.random.default_rng(3)
    for foot in (FEET[0], Foothold.on(ROOM, "C3X", (9, 3, 1, 0, 0, -1, 3))):
        arm = L.Arm(foot, model.DEFAULT_CONNECTION)
        q_true = rng.uniform(-2.5, 2.5, (50, 6))
        tg = arm.frames(q_true)[0]
        q0 = q_true + rng.normal(0.0, 0.03, q_true.shape)
        qa, pa, aa = L.newton(arm, tg, q0, LiftSettings())
        qb, pb, ab = L.newton_reference(arm, tg, q0, LiftSettings())
        assert np.abs(qa - qb).max() < 1e-6
        assert np.abs(pa - pb).max() < 1e-9 and np.abs(aa - ab).max() < 1e-9
        assert (pa < 1e-9).mean() > 0.9
    # compiled servo law == the numpy one, bit for bit, with and without acceleration limit
    q0 = rng.uniform(-1, 1, (2, 6))
    goals = np.cumsum(rng.normal(0, 0.05, (200, 2, 6)), axis=0) + q0
    for motion in (MotionSettings(), MotionSettings(acceleration=2.0)):
        assert np.array_equal(L.track_goals(q0, goals, motion),
                              L.track_goals_reference(q0, goals, motion))
