"""Inverse kinematics: reach targets, exact shape search, damped least squares, statuses."""

from __future__ import annotations

import numpy as np
import pytest

from roombots import model
from roombots.model.constants import Connection
from roombots.model.ik import (
    IKSettings,
    IKStatus,
    jacobian,
    solve_ik,
    target_from_reach,
    unreachable_reason,
)
from roombots.model.kinematics import forward_kinematics, submodule_poses
from roombots.model.shapes import shape_table


def _residuals(q: np.ndarray, target: np.ndarray, connection: str) -> tuple[float, float]:
    fk = forward_kinematics(q, connection)
    pe = float(np.linalg.norm(fk.end_position_root[0] - target[:3, 3]))
    c = (np.trace(target[:3, :3].T @ fk.end2root[0]) - 1) / 2
    return pe, float(np.arccos(np.clip(c, -1, 1)))


def test_reach_target_of_the_i_shape() -> None:
    # Box (0,0,3), side +z: for PAR the zero pose, roll 0; SRS rolls module 1 by -π/2.
    for connection, roll in (("PAR", 0), ("SRS", -1), ("SRZ", 1), ("PER", 2)):
        want = forward_kinematics(np.zeros(6), connection).end_transform()[0]
        np.testing.assert_allclose(target_from_reach([0, 0, 3, 0, 0, 1, roll]), want, atol=1e-12)


def test_reach_target_frame_convention() -> None:
    t = target_from_reach([1, 0, 0, 0, -1, 0, 1])
    np.testing.assert_allclose(t[:3, 3], [0.11, -0.055, 0.0], atol=1e-12)
    np.testing.assert_allclose(t[:3, 0], [0, -1, 0], atol=1e-12)
    # reference = the axis after y (z), turned by +π/2 about x: cos·ref + sin·(x × ref)
    ref = np.array([0.0, 0.0, 1.0])
    np.testing.assert_allclose(t[:3, 1], np.cross(t[:3, 0], ref), atol=1e-12)
    r = t[:3, :3]
    np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)


@pytest.mark.parametrize(
    "args", [[0, 0, 0, 0, 0, 0, 0], [0, 0, 0, 1, 0, 0], [0, 0, 0, 1, 0, 0, np.nan]]
)
def test_reach_bad_arguments_raise(args: list[float]) -> None:
    with pytest.raises(ValueError, match="reach"):
        target_from_reach(args)


def test_bad_target_and_settings_raise() -> None:
    with pytest.raises(ValueError, match="target2root"):
        solve_ik(np.eye(3), "SRS")
    bad = np.eye(4)
    bad[0, 0] = 2.0
    with pytest.raises(ValueError, match="rotation"):
        solve_ik(bad, "SRS")
    with pytest.raises(ValueError, match="position_tolerance"):
        IKSettings(position_tolerance=0.0)
    with pytest.raises(ValueError, match="q_seed"):
        solve_ik(np.eye(4), "SRS", q_seed=np.zeros(5))


def test_jacobian_matches_finite_differences() -> None:
    rng = np.random.default_rng(3)
    q = rng.uniform(-np.pi, np.pi, (1, 6))
    rot, c = submodule_poses(q, Connection.SRZ)
    p = c[:, 7] + model.HALF_CUBE * rot[:, 7, :, 0]
    jac = jacobian(rot, c, p)[0]
    eps = 1e-7
    for j in range(6):
        dq = q.copy()
        dq[0, j] += eps
        rot2, c2 = submodule_poses(dq, Connection.SRZ)
        p2 = c2[:, 7] + model.HALF_CUBE * rot2[:, 7, :, 0]
        np.testing.assert_allclose((p2 - p)[0] / eps, jac[:3, j], atol=1e-6)
        skew = (rot2[0, 7] - rot[0, 7]) @ rot[0, 7].T / eps
        np.testing.assert_allclose([skew[2, 1], skew[0, 2], skew[1, 0]], jac[3:, j], atol=1e-6)


@pytest.mark.parametrize("connection", ["PAR", "SRZ", "PER", "SRS"])
def test_every_shape_target_is_solved_exactly(connection: str) -> None:
    table = shape_table(connection)
    targets = forward_kinematics(table.q_rad, connection).end_transform()
    results = [solve_ik(t, connection) for t in targets]
    assert all(r.status is IKStatus.REACHED and r.from_shape for r in results)
    assert all(r.shape_index is not None for r in results)
    got = forward_kinematics(np.array([r.q for r in results]), connection).end_transform()
    np.testing.assert_allclose(got, targets, atol=1e-9)


def test_shape_search_picks_the_position_nearest_the_seed() -> None:
    table = shape_table("SRS")
    fk = forward_kinematics(table.q_rad, "SRS")
    target = fk.end_transform()[0]
    same = np.nonzero(
        np.abs(fk.end_transform() - target).reshape(len(table), -1).max(axis=1) < 1e-9
    )[0]
    assert len(same) >= 2, "this test needs an end frame shared by two shape positions"
    for i in same:
        seed = table.q_rad[i] + 0.01
        res = solve_ik(target, "SRS", seed)
        assert res.shape_index == i
        np.testing.assert_allclose(res.q, table.q_rad[i], atol=1e-9)


def test_random_targets_from_a_near_seed_are_reached() -> None:
    rng = np.random.default_rng(7)
    n, reached = 60, 0
    for _ in range(n):
        q = rng.uniform(-np.pi, np.pi, 6)
        target = forward_kinematics(q, "SRS").end_transform()[0]
        seed = q + rng.uniform(-0.3, 0.3, 6)
        res = solve_ik(target, "SRS", seed)
        pe, oe = _residuals(res.q, target, "SRS")
        # the reported residuals are the true ones, whatever the status
        assert pe == pytest.approx(res.position_error, abs=1e-9)
        assert oe == pytest.approx(res.orientation_error, abs=1e-6)
        if res.reached:
            assert pe <= 0.005 and oe <= 0.01
            reached += 1
    assert reached >= 0.95 * n


def test_tolerances_are_honoured() -> None:
    q = np.array([0.3, -1.0, 0.7, 0.2, 1.3, -0.4])
    target = forward_kinematics(q, "SRZ").end_transform()[0]
    seed = q + 0.25
    fine = solve_ik(target, "SRZ", seed, IKSettings(position_tolerance=1e-9,
                                                     orientation_tolerance=1e-9))
    coarse = solve_ik(target, "SRZ", seed, IKSettings(position_tolerance=0.03,
                                                       orientation_tolerance=0.3))
    assert fine.reached and coarse.reached
    assert fine.position_error <= 1e-9 and fine.orientation_error <= 1e-9
    assert coarse.position_error <= 0.03
    assert coarse.iterations < fine.iterations


def test_far_target_is_unreachable_with_a_reason() -> None:
    target = target_from_reach([0, 0, 5, 0, 0, 1, 0])
    res = solve_ik(target, "SRS", np.zeros(6))
    assert res.status is IKStatus.UNREACHABLE
    assert "0.33" in res.reason
    assert res.position_error > 0.1


def test_unreachable_reason_never_rejects_a_reachable_target() -> None:
    rng = np.random.default_rng(11)
    q = rng.uniform(-np.pi, np.pi, (300, 6))
    targets = forward_kinematics(q, "PER").end_transform()
    assert all(unreachable_reason(t) is None for t in targets)


def test_root_box_target_is_unreachable() -> None:
    # The end connector cannot sit on the root element's own -z face.
    res = solve_ik(target_from_reach([0, 0, 0, 0, 0, -1, 0]), "SRS")
    assert res.status is IKStatus.UNREACHABLE
    assert not res.reached
