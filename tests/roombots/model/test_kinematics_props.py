"""Property tests of forward kinematics, shapes and move units (hypothesis)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from roombots import model
from roombots.model.kinematics import forward_kinematics
from roombots.model.shapes import shape_table

CONNECTIONS = ["PAR", "SRZ", "PER", "SRS"]
angles = arrays(np.float64, 6, elements=st.floats(-4 * math.pi, 4 * math.pi,
                                                   allow_nan=False, allow_infinity=False))
batches = st.integers(1, 20).flatmap(
    lambda n: arrays(np.float64, (n, 6), elements=st.floats(-10.0, 10.0))
)
connections = st.sampled_from(CONNECTIONS)
steps = arrays(np.int64, 6, elements=st.integers(-7, 7))


@settings(max_examples=60, deadline=None)
@given(q=batches, connection=connections)
def test_rotations_are_orthonormal_with_det_plus_one(q: np.ndarray, connection: str) -> None:
    fk = forward_kinematics(q, connection)
    for rot in (fk.sub2root, fk.connector2root):
        flat = rot.reshape(-1, 3, 3)
        np.testing.assert_allclose(flat @ flat.swapaxes(1, 2),
                                   np.broadcast_to(np.eye(3), flat.shape), atol=1e-12)
        np.testing.assert_allclose(np.linalg.det(flat), 1.0, atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(q=angles, joint=st.integers(0, 5), turns=st.integers(-3, 3), connection=connections)
def test_a_full_turn_changes_nothing(q: np.ndarray, joint: int, turns: int,
                                     connection: str) -> None:
    q2 = q.copy()
    q2[joint] += turns * 2 * math.pi
    a, b = forward_kinematics(q, connection), forward_kinematics(q2, connection)
    np.testing.assert_allclose(a.sub2root, b.sub2root, atol=1e-9)
    np.testing.assert_allclose(a.sub_centres_root, b.sub_centres_root, atol=1e-9)
    np.testing.assert_allclose(a.connector_positions_root, b.connector_positions_root,
                               atol=1e-9)


def test_a_joint_at_two_pi_equals_zero() -> None:
    for j in range(6):
        q = np.zeros(6)
        q[j] = 2 * math.pi
        for c in CONNECTIONS:
            a, b = forward_kinematics(q, c), forward_kinematics(np.zeros(6), c)
            np.testing.assert_allclose(a.connector2root, b.connector2root, atol=1e-12)
            np.testing.assert_allclose(a.sub_centres_root, b.sub_centres_root, atol=1e-12)


@settings(max_examples=80, deadline=None)
@given(k=steps, connection=connections)
def test_grid_steps_put_elements_and_connectors_on_the_grid(k: np.ndarray,
                                                            connection: str) -> None:
    fk = forward_kinematics(model.rad_from_move(k), connection)
    centres = fk.element_centres_root[0] / model.BOX
    np.testing.assert_allclose(centres, np.rint(centres), atol=1e-9)
    # every frame is a signed permutation, every connector on a box face centre
    np.testing.assert_allclose(np.abs(fk.sub2root), np.rint(np.abs(fk.sub2root)), atol=1e-9)
    faces = fk.connector_positions_root[0] / model.BOX
    frac = np.abs(faces - np.rint(faces))
    np.testing.assert_allclose(np.sort(frac, axis=1), np.tile([0, 0, 0.5], (20, 1)), atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(q=batches, connection=connections)
def test_consecutive_element_centres_are_one_box_apart(q: np.ndarray, connection: str) -> None:
    fk = forward_kinematics(q, connection)
    gaps = np.linalg.norm(np.diff(fk.element_centres_root, axis=1), axis=2)
    np.testing.assert_allclose(gaps, model.BOX, atol=1e-12)
    np.testing.assert_allclose(fk.element_centres_root[:, 0], 0.0, atol=1e-15)


@settings(max_examples=60, deadline=None)
@given(q=batches, connection=connections)
def test_connectors_sit_on_their_faces(q: np.ndarray, connection: str) -> None:
    fk = forward_kinematics(q, connection)
    from roombots.model.kinematics import CONNECTOR_SUBMODULE

    centres = fk.sub_centres_root[:, CONNECTOR_SUBMODULE]
    normals = fk.connector2root[..., 0]
    np.testing.assert_allclose(fk.connector_positions_root,
                               centres + model.HALF_CUBE * normals, atol=1e-12)


@pytest.mark.parametrize("connection", CONNECTIONS)
def test_zero_pose_is_the_i_shape(connection: str) -> None:
    fk = forward_kinematics(np.zeros(6), connection)
    assert fk.element_boxes[0].tolist() == [[0, 0, 0], [0, 0, 1], [0, 0, 2], [0, 0, 3]]
    np.testing.assert_allclose(fk.end_position_root[0], [0, 0, 0.385], atol=1e-12)
    np.testing.assert_allclose(fk.end_normal_root[0], [0, 0, 1], atol=1e-12)
    root = fk.connector2root[0, model.ROOT_CONNECTOR_INDEX]
    np.testing.assert_allclose(root[:, 0], [0, 0, -1], atol=1e-12)


def test_srs_u_shape_of_the_model_file() -> None:
    fk = forward_kinematics(model.rad_from_move([0, 0, 1, 1, 0, 0]), "SRS")
    assert fk.element_boxes[0].tolist() == [[0, 0, 0], [0, 0, 1], [1, 0, 1], [1, 0, 0]]
    np.testing.assert_allclose(fk.end_normal_root[0], [0, 0, -1], atol=1e-12)
    table = shape_table("SRS")
    i = table.index_of([0, 0, 1, 1, 0, 0])
    assert i is not None and table.kinds[i] == "U"


@pytest.mark.parametrize(
    ("connection", "missing"), [("SRS", set()), ("SRZ", set()), ("PAR", {"U"}), ("PER", {"S"})]
)
def test_basic_shapes_per_connection(connection: str, missing: set[str]) -> None:
    kinds = set(shape_table(connection).kinds)
    assert kinds == {"I", "L", "S", "3dS", "U"} - missing


@pytest.mark.parametrize("connection", CONNECTIONS)
def test_shape_positions_never_overlap_and_give_63_patterns(connection: str) -> None:
    table = shape_table(connection)
    assert len(table) == 1296
    assert not table.overlapping.any()
    assert all(len({tuple(b) for b in boxes.tolist()}) == 4 for boxes in table.element_boxes)
    patterns = {tuple(boxes.ravel().tolist()) for boxes in table.element_boxes}
    assert len(patterns) == 63


@settings(max_examples=100, deadline=None)
@given(q=angles)
def test_move_units_round_trip(q: np.ndarray) -> None:
    np.testing.assert_allclose(model.rad_from_move(model.move_from_rad(q)), q, atol=1e-12)
    np.testing.assert_allclose(model.move_from_rad(model.rad_from_move(q)), q, atol=1e-12)


def test_move_units_scale() -> None:
    q = model.rad_from_move([1, 1, 1, 1, 1, 1])
    np.testing.assert_allclose(q, [2 * math.pi / 3, math.pi / 2] + [2 * math.pi / 3] * 2
                               + [math.pi / 2, 2 * math.pi / 3])
    with pytest.raises(ValueError, match="q_move"):
        model.rad_from_move([1, 2])
