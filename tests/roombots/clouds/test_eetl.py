"""End-effector trajectory length, trajectoryList and trajectory distance."""

from __future__ import annotations

import math

import numpy as np
import pytest

from roombots import model
from roombots.clouds.eetl import (
    TrajectorySettings,
    eetl,
    eetl_timed,
    path_eetl,
    resample_polyline,
    rim_points,
    trajectory_distance,
    trajectory_list,
)
from roombots.model.kinematics import forward_kinematics
from roombots.model.motion import MotionLaw, MotionSettings


@pytest.mark.parametrize("connection", list(model.Connection))
def test_rim_point_is_on_the_end_connector_disc_rim(connection: model.Connection) -> None:
    rng = np.random.default_rng(1)
    q = rng.uniform(-4.0, 4.0, (50, 6))
    fk = forward_kinematics(q, connection)
    rim = rim_points(q, connection)
    offset = rim - fk.end_position_root
    # on the rim: at the disc radius from the face centre, in the face plane,
    # along the connector's reference direction
    np.testing.assert_allclose(np.linalg.norm(offset, axis=1), model.FACE_DISC_RADIUS, atol=1e-12)
    np.testing.assert_allclose(np.einsum("ni,ni->n", offset, fk.end_normal_root), 0, atol=1e-12)
    np.testing.assert_allclose(offset, model.FACE_DISC_RADIUS * fk.end2root[:, :, 1], atol=1e-12)


def test_no_motion_has_zero_length() -> None:
    q = model.rad_from_move([[0, 1, 0, -1, 2, 1]])
    assert eetl(q, q, "SRS")[0] == 0.0


def test_last_m_joint_turns_the_rim_point_on_a_circle() -> None:
    # M of module 1 turns the end connector about its own axis: the rim point runs
    # an arc of radius FACE_DISC_RADIUS.
    a = model.rad_from_move([[0, 0, 0, 0, 0, 0]])
    b = model.rad_from_move([[0, 0, 0, 0, 1, 0]])
    expected = model.FACE_DISC_RADIUS * math.pi / 2
    got = float(eetl(a, b, "SRS")[0])
    assert got == pytest.approx(expected, rel=2e-3)
    assert got <= expected  # a polyline inscribed in the arc


def test_last_s_joint_arc_length() -> None:
    # S2 of module 1 turns the rim point about element 3's diagonal by 2π/3.
    p = np.array([model.HALF_CUBE, model.FACE_DISC_RADIUS, 0.0])  # sub3 local frame
    radius = math.sqrt(p @ p - (model.DIAGONAL @ p) ** 2)
    a = model.rad_from_move([[0, 0, 0, 0, 0, 0]])
    b = model.rad_from_move([[0, 0, 0, 0, 0, 1]])
    assert float(eetl(a, b, "PAR")[0]) == pytest.approx(radius * 2 * math.pi / 3, rel=2e-3)


def test_single_joint_path_length_does_not_depend_on_the_law() -> None:
    a = model.rad_from_move([[0, 0, 0, 0, 0, 0]])
    b = model.rad_from_move([[1, 0, 0, 0, 0, 0]])
    servo = float(eetl(a, b, "SRS")[0])
    const = float(eetl(a, b, "SRS", MotionSettings(law=MotionLaw.CONSTANT))[0])
    assert servo == pytest.approx(const, rel=2e-3)
    assert servo > 0.5  # the whole arm swings: end point about 0.3 m from the axis


def test_batch_equals_single_moves() -> None:
    rng = np.random.default_rng(2)
    a = rng.uniform(-3, 3, (7, 6))
    b = rng.uniform(-3, 3, (7, 6))
    batch = eetl_timed(a, b, "SRZ")
    single = [float(eetl(a[i], b[i], "SRZ")[0]) for i in range(7)]
    np.testing.assert_allclose(batch.length, single, rtol=1e-12)
    assert batch.n_samples.shape == (7,)
    assert (batch.duration_s > 0).all()
    assert path_eetl(np.stack([a[0], b[0], a[1]]), "SRZ") == pytest.approx(
        float(eetl(a[0], b[0], "SRZ")[0] + eetl(b[0], a[1], "SRZ")[0])
    )


def test_trajectory_list_spacing_and_ends() -> None:
    path = model.rad_from_move([[0, 0, 0, 0, 0, 0], [0, 0, 1, 1, 0, 0], [1, 0, 1, 1, -1, 0]])
    pts = trajectory_list(path, "SRS")
    steps = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    assert (steps[:-1] > 0.001).all()
    np.testing.assert_allclose(pts[0], rim_points(path[:1], "SRS")[0])
    np.testing.assert_allclose(pts[-1], rim_points(path[-1:], "SRS")[0])
    coarse = trajectory_list(path, "SRS", settings=TrajectorySettings(min_step=0.02))
    assert len(coarse) < len(pts)
    # the stored polyline is no longer than the EETL of the path
    assert steps.sum() <= path_eetl(path, "SRS") + 1e-12


def test_resample_polyline_is_equally_spaced() -> None:
    p = np.array([[0.0, 0, 0], [1.0, 0, 0], [1.0, 2.0, 0]])
    r = resample_polyline(p, 31)
    np.testing.assert_allclose(r[0], p[0])
    np.testing.assert_allclose(r[-1], p[-1])
    np.testing.assert_allclose(np.linalg.norm(np.diff(r, axis=0), axis=1), 3.0 / 30)


def test_trajectory_distance() -> None:
    path = model.rad_from_move([[0, 0, 0, 0, 0, 0], [0, 0, 1, 1, 0, 0]])
    a = trajectory_list(path, "SRS")
    shift = np.array([0.01, -0.02, 0.0])
    assert trajectory_distance(a, a) == 0.0
    assert trajectory_distance(a, a + shift) == pytest.approx(100 * np.linalg.norm(shift))
    other = trajectory_list(path[::-1], "SRS")
    assert trajectory_distance(a, other) == pytest.approx(trajectory_distance(other, a))
    assert trajectory_distance(a, other) > 0.1
    with pytest.raises(ValueError, match="expected shape"):
        trajectory_distance(np.zeros((3, 2)), a)
