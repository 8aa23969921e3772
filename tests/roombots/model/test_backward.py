"""The backward chain rooted at module 1's C3X, movebw arguments and reachbw."""

from __future__ import annotations

import numpy as np
import pytest

from roombots import model
from roombots.model.backward import (
    FLIP,
    RZ90,
    backward_kinematics,
    free_transform,
    movebw_from_q,
    q_from_movebw,
    solve_ik_backward,
)
from roombots.model.ik import IKStatus, target_from_reach
from roombots.model.kinematics import Kinematics, forward_kinematics

CONNECTIONS = ["PAR", "SRZ", "PER", "SRS"]


def _pose(kin: Kinematics, connector: int) -> np.ndarray:
    t = np.zeros((len(kin.q), 4, 4))
    t[:, :3, :3] = kin.connector2root[:, connector]
    t[:, :3, 3] = kin.connector_positions_root[:, connector]
    t[:, 3, 3] = 1.0
    return t


@pytest.mark.parametrize("connection", CONNECTIONS)
def test_c0x_from_c3x_is_the_inverse_of_the_forward_pose(connection: str) -> None:
    rng = np.random.default_rng(5)
    q = rng.uniform(-2 * np.pi, 2 * np.pi, (500, 6))
    fwd = forward_kinematics(q, connection)
    bwd = backward_kinematics(q, connection)
    c0x, c3x = model.ROOT_CONNECTOR_INDEX, model.END_CONNECTOR_INDEX
    c3x_from_c0x = np.linalg.inv(_pose(fwd, c0x)) @ _pose(fwd, c3x)
    c0x_from_c3x = np.linalg.inv(_pose(bwd, c3x)) @ _pose(bwd, c0x)
    np.testing.assert_allclose(c0x_from_c3x, np.linalg.inv(c3x_from_c0x), atol=1e-9)
    # every submodule keeps its pose relative to the others
    rel_f = np.linalg.inv(fwd.sub2root[:, :1]) @ fwd.sub2root
    rel_b = np.linalg.inv(bwd.sub2root[:, :1]) @ bwd.sub2root
    np.testing.assert_allclose(rel_f, rel_b, atol=1e-9)


def test_backward_root_frame() -> None:
    bwd = backward_kinematics(np.zeros(6), "SRS")
    # C3X locked facing -z below the origin box, framed like the forward root's C0X
    fwd = forward_kinematics(np.zeros(6), "SRS")
    c3x, c0x = model.END_CONNECTOR_INDEX, model.ROOT_CONNECTOR_INDEX
    np.testing.assert_allclose(bwd.connector_positions_root[0, c3x], [0, 0, -0.055], atol=1e-12)
    np.testing.assert_allclose(bwd.connector2root[0, c3x], fwd.connector2root[0, c0x],
                               atol=1e-12)
    assert bwd.element_boxes[0].tolist() == [[0, 0, 3], [0, 0, 2], [0, 0, 1], [0, 0, 0]]
    free = free_transform(bwd)[0]
    np.testing.assert_allclose(free[:3, 3], [0, 0, 0.385], atol=1e-12)
    np.testing.assert_allclose(free[:3, 0], [0, 0, 1], atol=1e-12)


def test_root_stays_fixed_whatever_the_joints() -> None:
    rng = np.random.default_rng(2)
    bwd = backward_kinematics(rng.uniform(-3, 3, (50, 6)), "PER")
    np.testing.assert_allclose(bwd.sub_centres_root[:, 6:], 0.0, atol=1e-12)
    c3x = model.END_CONNECTOR_INDEX
    np.testing.assert_allclose(bwd.connector2root[:, c3x, :, 0],
                               np.broadcast_to([0, 0, -1.0], (50, 3)), atol=1e-12)


@pytest.mark.parametrize("connection", CONNECTIONS)
def test_backward_chain_is_the_rotated_forward_chain_of_reversed_joints(connection: str) -> None:
    rng = np.random.default_rng(9)
    q = rng.uniform(-np.pi, np.pi, (100, 6))
    bwd = backward_kinematics(q, connection)
    rev = forward_kinematics(q[:, ::-1], connection)
    np.testing.assert_allclose(bwd.sub2root, RZ90 @ rev.sub2root[:, ::-1] @ FLIP, atol=1e-12)
    np.testing.assert_allclose(bwd.sub_centres_root,
                               rev.sub_centres_root[:, ::-1] @ RZ90.T, atol=1e-12)


def test_movebw_arguments_are_the_joints_walked_from_c3x() -> None:
    q = q_from_movebw([1, 0, 0, 0, 0, 0])
    assert q[5] == pytest.approx(model.S_STEP) and np.count_nonzero(q) == 1
    q = q_from_movebw([0, 1, 0, 0, -1, 0])
    assert q[4] == pytest.approx(model.M_STEP) and q[1] == pytest.approx(-model.M_STEP)
    args = np.array([0.5, -1.0, 2.0, 1.0, 0.25, -0.5])
    np.testing.assert_allclose(movebw_from_q(q_from_movebw(args)), args, atol=1e-12)
    with pytest.raises(ValueError, match="movebw"):
        q_from_movebw([1, 2, 3])


def test_reachbw_reaches_backward_targets() -> None:
    rng = np.random.default_rng(4)
    q = rng.uniform(-np.pi, np.pi, (30, 6))
    targets = free_transform(backward_kinematics(q, "SRZ"))
    for i in range(len(q)):
        seed = q[i] + rng.uniform(-0.3, 0.3, 6)
        res = solve_ik_backward(targets[i], "SRZ", seed)
        assert res.status is IKStatus.REACHED
        got = free_transform(backward_kinematics(res.q, "SRZ"))[0]
        assert np.linalg.norm(got[:3, 3] - targets[i][:3, 3]) <= 0.005
        assert res.position_error == pytest.approx(np.linalg.norm(got[:3, 3] - targets[i][:3, 3]),
                                                   abs=1e-9)


def test_reachbw_of_the_i_shape_is_the_zero_pose() -> None:
    target = target_from_reach([0, 0, 3, 0, 0, 1, -1])
    res = solve_ik_backward(target, "SRS")
    assert res.status is IKStatus.REACHED and res.from_shape
    got = free_transform(backward_kinematics(res.q, "SRS"))[0]
    np.testing.assert_allclose(got, target, atol=1e-9)
