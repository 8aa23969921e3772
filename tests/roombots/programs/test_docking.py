"""Docking angle on hand-made cases, the virtual connector's three steps, the rules, the line."""

from __future__ import annotations

import math

import numpy as np
import pytest

from roombots import model
from roombots.model.constants import rad_from_move
from roombots.model.ik import target_from_reach
from roombots.model.kinematics import forward_kinematics
from roombots.programs.docking import (
    ApproachMethod,
    ApproachStatus,
    DockingSettings,
    Goal,
    aligned_retreat,
    chain_of,
    docking_angle,
    docking_angle_of_frames,
    frame_moved_back,
    plan_approach,
)

SRS = chain_of("SRS")
I_SHAPE = rad_from_move([0, 0, 0, 0, 0, 0])
U_SHAPE = rad_from_move([0, 0, 1, 1, 0, 0])


def _frame(rot: np.ndarray, pos: np.ndarray) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = rot
    t[:3, 3] = pos
    return t


def _rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def test_pure_translation_along_the_normal_is_zero() -> None:
    goal = target_from_reach([1, 0, 0, 0, 0, -1, 0])
    frames = [frame_moved_back(goal, d) for d in np.linspace(0.05, 0.0, 200)]
    m = docking_angle_of_frames(frames, goal)
    assert m.angle == pytest.approx(0.0, abs=1e-12)
    assert m.n_close > 0 and m.min_distance == pytest.approx(0.0, abs=1e-12)


def test_tilted_arrival_measures_the_tilt_only_when_close() -> None:
    goal = target_from_reach([1, 0, 0, 0, 0, -1, 0])
    tilt = math.radians(3.0)
    rot = goal[:3, :3] @ _rot_y(tilt)
    # Tilted by 3° on the last 8 mm, tilted by 20° farther than 9 mm.
    near = [_frame(rot, goal[:3, 3] - d * goal[:3, 0]) for d in np.linspace(0.008, 0, 50)]
    far = [_frame(goal[:3, :3] @ _rot_y(math.radians(20)), goal[:3, 3] - d * goal[:3, 0])
           for d in np.linspace(0.05, 0.0095, 50)]
    m = docking_angle_of_frames(far + near, goal)
    assert m.angle == pytest.approx(tilt, rel=1e-9)
    assert docking_angle_of_frames(far, goal).angle == 0.0
    assert docking_angle_of_frames(far, goal).n_close == 0


def test_spinning_about_the_normal_is_zero() -> None:
    # M of module 1 turns the end element about its long axis, which is the end normal in
    # the I shape: the end connector spins in place.
    q_to = I_SHAPE.copy()
    q_to[4] = 1.0
    goal = SRS.free_frames(q_to)[0]
    m = docking_angle(np.stack([I_SHAPE, q_to]), goal, SRS)
    assert m.angle == pytest.approx(0.0, abs=1e-9)
    assert m.min_distance < 1e-12


def test_single_joint_rotation_matches_closed_form() -> None:
    # S1 of module 0 turns the whole arm about the root diagonal u: the end normal n makes
    # the angle phi(d) with its final direction when the arm is d (rad) from its goal, with
    # cos phi = cos d + (1 - cos d)(u.n)^2, and the end is 2 r sin(d/2) from its goal.
    q_from = U_SHAPE.copy()
    q_to = U_SHAPE.copy()
    q_to[0] += 0.6
    goal = SRS.free_frames(q_to)[0]
    u = model.ROOT_ELEMENT2ROOT @ model.DIAGONAL
    p = goal[:3, 3]
    r = float(np.linalg.norm(p - (p @ u) * u))
    un = float(u @ goal[:3, 0])
    d_max = 2 * math.asin(0.009 / (2 * r))
    expected = math.acos(math.cos(d_max) + (1 - math.cos(d_max)) * un**2)
    m = docking_angle(np.stack([q_from, q_to]), goal, SRS,
                      DockingSettings(subsample=64))
    assert expected > math.radians(0.5)
    assert m.angle == pytest.approx(expected, rel=0.01)
    assert m.angle <= expected + 1e-12


def test_measure_does_not_depend_on_the_subsampling() -> None:
    q_path = np.stack([I_SHAPE, U_SHAPE])
    goal = SRS.free_frames(U_SHAPE)[0]
    a8 = docking_angle(q_path, goal, SRS, DockingSettings(subsample=8)).angle
    a64 = docking_angle(q_path, goal, SRS, DockingSettings(subsample=64)).angle
    assert a8 > math.radians(0.5)
    assert abs(a8 - a64) < math.radians(0.02)


def test_vc_move_three_steps_keep_the_final_joint_vector() -> None:
    s = DockingSettings()
    direct = plan_approach(I_SHAPE, Goal(q_final=U_SHAPE), ApproachMethod.DIRECT, SRS)
    vc = plan_approach(I_SHAPE, Goal(q_final=U_SHAPE), ApproachMethod.VC, SRS)
    assert vc.status is ApproachStatus.OK and vc.used is ApproachMethod.VC
    assert vc.phases == ("approach", "vc", "goal")
    np.testing.assert_array_equal(vc.q_final, direct.q_final)
    np.testing.assert_allclose(vc.waypoints[1], I_SHAPE + 0.9 * (U_SHAPE - I_SHAPE))
    goal = SRS.free_frames(U_SHAPE)[0]
    at_vc = SRS.free_frames(vc.waypoints[2])[0]
    target = frame_moved_back(goal, s.vc_offset)
    assert np.linalg.norm(at_vc[:3, 3] - target[:3, 3]) <= s.ik.position_tolerance
    # The VC is 1 cm back, above the floor for this downward-facing goal.
    assert at_vc[2, 3] > goal[2, 3]
    assert vc.measure is not None and direct.measure is not None
    assert vc.measure.angle < direct.measure.angle


def test_vc_reach_keeps_the_direct_reach_solution() -> None:
    target = target_from_reach([1, 0, 0, 0, 0, -1, 0])
    start = rad_from_move([0, 0, 0.3, 0.2, 0, 0])
    direct = plan_approach(start, Goal(target2root=target), ApproachMethod.DIRECT, SRS)
    vc = plan_approach(start, Goal(target2root=target), ApproachMethod.VC, SRS)
    assert direct.status is ApproachStatus.OK and vc.status is ApproachStatus.OK
    np.testing.assert_array_equal(vc.q_final, direct.q_final)
    assert [what for what, _ in vc.ik] == ["goal", "approach", "vc"]
    # The coarse approach stops early, short of the goal.
    approach = vc.ik[1][1]
    assert approach.position_error > 0


def test_rule_of_2_4() -> None:
    low = DockingSettings(vc_threshold=0.0)
    high = DockingSettings(vc_threshold=1.0)
    goal = Goal(q_final=U_SHAPE)
    assert plan_approach(I_SHAPE, goal, ApproachMethod.VC_RULE, SRS, low).used is \
        ApproachMethod.VC
    plan = plan_approach(I_SHAPE, goal, ApproachMethod.VC_RULE, SRS, high)
    assert plan.used is ApproachMethod.DIRECT
    assert plan.direct_measure is not None and plan.measure == plan.direct_measure
    default = plan_approach(I_SHAPE, goal, ApproachMethod.VC_RULE, SRS)
    assert default.direct_measure is not None
    expected = (ApproachMethod.DIRECT if default.direct_measure.angle < 0.05
                else ApproachMethod.VC)
    assert default.used is expected


def test_line_approach_runs_on_the_normal_and_keeps_the_final_shape() -> None:
    s = DockingSettings(check_self_collision=False)
    plan = plan_approach(I_SHAPE, Goal(q_final=U_SHAPE), ApproachMethod.LINE, SRS, s)
    assert plan.status is ApproachStatus.OK
    np.testing.assert_array_equal(plan.q_final, U_SHAPE)
    goal = SRS.free_frames(U_SHAPE)[0]
    line = plan.waypoints[2:-1]
    assert len(line) == len(s.line_distances)
    for q, d in zip(line, sorted(s.line_distances, reverse=True), strict=True):
        f = SRS.free_frames(q)[0]
        want = frame_moved_back(goal, d)
        assert np.linalg.norm(f[:3, 3] - want[:3, 3]) <= s.ik.position_tolerance
    direct = plan_approach(I_SHAPE, Goal(q_final=U_SHAPE), ApproachMethod.DIRECT, SRS)
    assert plan.measure is not None and direct.measure is not None
    assert plan.measure.angle < 0.25 * direct.measure.angle


def test_best_is_never_worse_than_direct() -> None:
    goal = Goal(q_final=U_SHAPE)
    best = plan_approach(I_SHAPE, goal, ApproachMethod.BEST, SRS)
    direct = plan_approach(I_SHAPE, goal, ApproachMethod.DIRECT, SRS)
    assert best.measure is not None and direct.measure is not None
    assert best.measure.angle <= direct.measure.angle
    np.testing.assert_array_equal(best.q_final, U_SHAPE)


def test_unreachable_goal_is_a_status() -> None:
    target = target_from_reach([4, 0, 0, 0, 0, -1, 0])
    plan = plan_approach(I_SHAPE, Goal(target2root=target), ApproachMethod.VC, SRS)
    assert plan.status is ApproachStatus.GOAL_UNREACHABLE
    assert "goal" in plan.message
    assert len(plan.waypoints) == 1


def test_plate_offset_moves_the_goal_back_by_the_thickness() -> None:
    t = model.PLATE_SIZE[2]
    plan = plan_approach(I_SHAPE, Goal(q_final=U_SHAPE, extra_offset=t), ApproachMethod.VC, SRS)
    assert plan.status is ApproachStatus.OK
    end = forward_kinematics(plan.q_final, "SRS").end_position_root[0]
    base = forward_kinematics(U_SHAPE, "SRS").end_position_root[0]
    assert end[2] - base[2] == pytest.approx(t, abs=DockingSettings().ik.position_tolerance)
    np.testing.assert_allclose(plan.goal2root[:3, 3], base + np.array([0, 0, t]), atol=1e-12)


def test_backward_chain_vc() -> None:
    bw = chain_of("SRS", backward=True)
    plan = plan_approach(I_SHAPE, Goal(q_final=U_SHAPE), ApproachMethod.VC, bw)
    assert plan.status is ApproachStatus.OK
    np.testing.assert_array_equal(plan.q_final, U_SHAPE)
    at_vc = bw.free_frames(plan.waypoints[2])[0]
    goal = bw.free_frames(U_SHAPE)[0]
    want = frame_moved_back(goal, 0.01)
    assert np.linalg.norm(at_vc[:3, 3] - want[:3, 3]) <= 0.005


def test_aligned_retreat_keeps_the_normal_and_backs_off() -> None:
    s = DockingSettings()
    goal = SRS.free_frames(U_SHAPE)[0]
    path = aligned_retreat(U_SHAPE, goal, SRS, s)
    assert path is not None
    np.testing.assert_array_equal(path[0], U_SHAPE)
    frames = SRS.free_frames(path)
    normals_err = np.linalg.norm(frames[:, :3, 0] - goal[:3, 0], axis=1)
    assert normals_err.max() < 1e-5
    dist = np.linalg.norm(frames[:, :3, 3] - goal[:3, 3], axis=1)
    assert dist[-1] >= s.aligned_distance and dist[-2] < s.aligned_distance
    # It backs off the goal surface, never into it.
    assert ((frames[:, :3, 3] - goal[:3, 3]) @ goal[:3, 0]).max() <= 1e-9


@pytest.mark.parametrize(
    ("start", "goal"),
    [([0, 1, 1, 0, 2, 1], [-1, 1, 0, 0, 2, 1]),
     ([0, -1, 1, 0, 0, 1], [1, -2, 1, 0, 0, 2]),
     ([0, 0, 1, 0, 1, -1], [0, 1, 1, 0, 0, -1])],
)
def test_aligned_approach_beats_direct_and_keeps_the_final_shape(
        start: list[int], goal: list[int]) -> None:
    q0, qf = rad_from_move(start), rad_from_move(goal)
    plan = plan_approach(q0, Goal(q_final=qf), ApproachMethod.ALIGNED, SRS)
    direct = plan_approach(q0, Goal(q_final=qf), ApproachMethod.DIRECT, SRS)
    assert plan.status is ApproachStatus.OK and plan.used is ApproachMethod.ALIGNED
    np.testing.assert_array_equal(plan.q_final, qf)
    assert plan.measure is not None and direct.measure is not None
    assert plan.measure.angle < math.radians(0.3)
    assert plan.measure.n_close > 0
    assert "aligned" in plan.phases


def _self_collides(waypoints: np.ndarray) -> bool:
    from roombots.clouds.api import compute_clouds

    clouds = compute_clouds(waypoints[:-1], waypoints[1:], "SRS")
    return any(c.self_collision is not None for c in clouds)


@pytest.mark.parametrize("method", [ApproachMethod.LINE, ApproachMethod.ALIGNED])
def test_self_colliding_approach_falls_back_on_the_rule(method: ApproachMethod) -> None:
    # In the U shape the end element lies against the root element: backing off with the
    # normal kept slides it into the root element.
    unchecked = plan_approach(I_SHAPE, Goal(q_final=U_SHAPE), method, SRS,
                              DockingSettings(check_self_collision=False))
    assert unchecked.used is method and _self_collides(unchecked.waypoints)
    plan = plan_approach(I_SHAPE, Goal(q_final=U_SHAPE), method, SRS)
    assert plan.status is ApproachStatus.FALLBACK and "collide" in plan.message
    assert plan.used in (ApproachMethod.DIRECT, ApproachMethod.VC)
    assert not _self_collides(plan.waypoints)
    np.testing.assert_array_equal(plan.q_final, U_SHAPE)
    best = plan_approach(I_SHAPE, Goal(q_final=U_SHAPE), ApproachMethod.BEST, SRS)
    assert not _self_collides(best.waypoints)
