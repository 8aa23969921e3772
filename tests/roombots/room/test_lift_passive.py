"""Cooperative lift with a passive roll joint under each plate connector (issue 16,
``LargePlate(passive_roll=True)``): the 5-D grip constraint in the Newton kernel, the
constraint along the motion on the constrained components, the passive joints' angles, the
plate's swept boxes, and the rigid grip unchanged."""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from roombots.room.footholds import connector2world
from roombots.room.lift import (
    GOAL_ANGLE_ERROR,
    GOAL_POSITION_ERROR,
    Arm,
    LiftResult,
    LiftRobot,
    LiftSettings,
    LiftStatus,
    lift_result_to_dict,
    newton,
    plan_lift,
)
from roombots.room.lift_plate import LargePlate, grip2connector
from tests.roombots.room.test_lift import FEET, ROOM

PASSIVE = LargePlate((0.44, 0.22, 0.0016), (6.0, 3, 1), passive_roll=True)


@lru_cache(maxsize=1)
def passive_grip() -> tuple[LiftRobot, LiftRobot]:
    r = plan_lift(ROOM, PASSIVE, (LiftRobot(FEET[0], (0.0,) * 6),
                                  LiftRobot(FEET[1], (0.0,) * 6)),
                  "lift 0.2\nput\n", LiftSettings(clouds=False))
    assert r.ok, r.reason
    lock = next(p for p in r.phases if p.name == "lock")
    return (LiftRobot(FEET[0], tuple(r.q[lock.start, 0])),
            LiftRobot(FEET[1], tuple(r.q[lock.start, 1])))


@lru_cache(maxsize=2)
def passive_lift(program: str) -> LiftResult:
    return plan_lift(ROOM, PASSIVE, passive_grip(), program, LiftSettings())


def test_passive_newton_meets_position_and_normal_but_leaves_the_roll_free() -> None:
    rng = np.random.default_rng(3)
    arm = Arm(FEET[0], LiftSettings().connection)
    q_true = rng.uniform(-1.0, 1.0, (12, 6))
    targets = arm.frames(q_true)[0]
    # turn each target about its own normal (x): a rigid grip would have to follow the roll
    spin = np.repeat(np.eye(4)[None], len(q_true), axis=0)
    for k, a in enumerate(rng.uniform(-1.2, 1.2, len(q_true))):
        c, s = math.cos(a), math.sin(a)
        spin[k][1:3, 1:3] = [[c, -s], [s, c]]
    spun = targets @ spin
    q0 = q_true + rng.normal(0, 0.05, q_true.shape)
    q, pe, ae = newton(arm, spun, q0, LiftSettings(), passive=True)
    frames = connector2world(FEET[0], q, "SRS", 17)
    assert np.linalg.norm(frames[:, :3, 3] - spun[:, :3, 3], axis=1).max() < 1e-8
    normal = np.einsum("ni,ni->n", frames[:, :3, 0], spun[:, :3, 0])
    assert np.arccos(np.clip(normal, -1, 1)).max() < 1e-6
    assert pe.max() < 1e-8 and ae.max() < 1e-6
    # the roll is not forced onto the spun target: the minimum-norm steps stay near q0
    assert np.abs(q - q0).max() < 0.5
    # ... so the full frames differ (by up to the spin), which a rigid grip would refuse
    rel = np.einsum("nji,njk->nik", frames[:, :3, :3], spun[:, :3, :3])
    full = np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1))
    assert full.max() > 0.3


def test_passive_grip_holds_a_turn_the_rigid_grip_cannot_do() -> None:
    program = "lift 0.1\nturn 20\nput\n"
    r = passive_lift(program)
    assert r.status is LiftStatus.OK, r.reason
    assert r.max_position_error <= GOAL_POSITION_ERROR
    assert r.max_angle_error <= GOAL_ANGLE_ERROR
    # independent re-check at every held servo step: position and normal of each end connector
    assert r.grip is not None and r.passive_angle is not None
    held = (r.times >= r.grip[0]) & (r.times <= r.grip[1])
    for i in range(2):
        frames = connector2world(FEET[i], r.q[held, i], "SRS", 17)
        target = r.plate_poses[held] @ (PASSIVE.connector2plate(r.connectors[i])
                                        @ grip2connector(r.grip_rolls[i]))[None]
        assert np.linalg.norm(frames[:, :3, 3] - target[:, :3, 3], axis=1).max() <= 1e-3
        cos = np.einsum("ni,ni->n", frames[:, :3, 0], target[:, :3, 0])
        assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() <= 0.5
        # the passive joint turns during the lift (the plate turns under the grip)
        phi = r.passive_angle[held, i]
        assert np.ptp(phi) > math.radians(5)
    # the rigid grip of the same task from the rigid set-up is refused
    from tests.roombots.room.test_lift import lift as rigid_lift
    assert not rigid_lift(program).ok


def test_passive_plate_clouds_cover_every_held_pose_and_json_reports_the_joints() -> None:
    r = passive_lift("lift 0.1\nturn 20\nput\n")
    assert r.ok and r.grip is not None
    chunk_boxes = {tuple(b) for c in r.clouds for b in c.plate.tolist()}
    held = np.nonzero((r.times >= r.grip[0]) & (r.times <= r.grip[1]))[0]
    for k in held[::25]:
        assert {tuple(b) for b in PASSIVE.boxes(r.plate_poses[k]).tolist()} <= chunk_boxes
    # both robots' clouds present in every chunk, none of them in the floor
    assert all(len(c.robots[0]) and len(c.robots[1]) for c in r.clouds)
    out = lift_result_to_dict(r, "rad", include_clouds=False)
    pr = out["passive_roll"]
    assert isinstance(pr, dict)
    angles = np.asarray(pr["angles_rad"])
    assert angles.shape == (len(r.times), 2)
    lo_hi = np.asarray(pr["range_rad"])
    assert np.allclose(lo_hi[:, 0], angles.min(axis=0)) and np.all(lo_hi[:, 1] > lo_hi[:, 0])


def test_rigid_answers_have_no_passive_field() -> None:
    from tests.roombots.room.test_lift import lift as rigid_lift
    r = rigid_lift("lift 0.1\ncarry 0 0.03\nput\n")
    assert r.passive_angle is None
    assert "passive_roll" not in lift_result_to_dict(r, "rad", include_clouds=False)
    assert "passive_roll" not in LargePlate((0.44, 0.22, 0.0016), (6.0, 3, 1)).describe()
    assert PASSIVE.describe()["passive_roll"] is True


def test_passive_roll_must_be_a_bool() -> None:
    import pytest
    with pytest.raises(ValueError, match=r"plate\.passive_roll: expected true or false"):
        LargePlate((0.44, 0.22, 0.0016), (6.0, 3, 1), passive_roll=1)  # type: ignore[arg-type]


def test_a_fixed_passive_profile_keeps_the_end_connector_off_the_plate_turn() -> None:
    # follow = 1: the turntable takes the whole turn, the end connector does not turn about
    # the vertical while the plate turns under it
    r = plan_lift(ROOM, PASSIVE, passive_grip(), "lift 0.1\nturn 10\nput\n",
                  LiftSettings(clouds=False, passive_follow=(1.0,)))
    assert r.status is LiftStatus.OK, r.reason
    assert r.passive_follow == 1.0 and r.passive_angle is not None and r.grip is not None
    held = (r.times >= r.grip[0]) & (r.times <= r.grip[1])
    for i in range(2):
        y = connector2world(FEET[i], r.q[held, i], "SRS", 17)[:, :3, 1]
        yaw = np.unwrap(np.arctan2(y[:, 1], y[:, 0]))
        assert np.ptp(yaw) < 1e-3
        assert np.ptp(r.passive_angle[held, i]) > math.radians(9.5)
    import pytest
    with pytest.raises(ValueError, match="passive_follow"):
        LiftSettings(passive_follow=())
