"""The report's mesh and {sphere + cube} methods, re-implemented as baselines."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from roombots import model
from roombots.clouds.baselines import (
    half_cube_points,
    mesh_cloud,
    mesh_clouds,
    mesh_clouds_timed,
    mesh_points,
    sphere_cube_cloud,
    sphere_cube_clouds,
    sphere_cube_clouds_timed,
)
from roombots.model.motion import simulate_moves
from roombots.model.shapes import shape_table
from tests.roombots.clouds.reference_cloud import reference_clouds

VECTORS = Path(__file__).resolve().parents[3] / "tests" / "data" / "clouds.json"
METHODS = [mesh_clouds, sphere_cube_clouds]


def _set(boxes: np.ndarray) -> set[tuple[int, ...]]:
    return {tuple(int(v) for v in b) for b in np.asarray(boxes).reshape(-1, 3)}


def test_mesh_points_lie_on_the_submodule_surface() -> None:
    pts = mesh_points(1000)
    assert 900 <= len(pts) <= 1100
    planes = model.LOWER_HALF_PLANES
    slack = pts @ planes[:, :3].T - planes[:, 3]
    assert (slack < 0).all()  # strictly inside every plane
    on_sphere = np.abs(np.linalg.norm(pts, axis=1) - model.BALL_RADIUS) < 2e-6
    on_plane = (np.abs(slack) < 2e-6).any(axis=1)
    assert (on_sphere | on_plane).all()
    assert on_sphere.sum() > 200 and on_plane.sum() > 200


def test_half_cube_points_are_on_the_half_cube() -> None:
    p = half_cube_points()
    assert p.shape == (25, 3)
    assert (np.abs(p) <= model.HALF_CUBE + 1e-12).all()
    assert (p @ model.DIAGONAL <= 1e-12).all()
    assert len(np.unique(p.round(9), axis=0)) == 25


@pytest.mark.parametrize("method", METHODS)
def test_no_motion_gives_the_shape_boxes(method) -> None:  # type: ignore[no-untyped-def]
    t = shape_table("SRZ")
    idx = [0, 333, 1000]
    clouds = method(t.q_rad[idx], t.q_rad[idx], "SRZ")
    for i, c in zip(idx, clouds, strict=True):
        assert _set(c.boxes) == _set(t.element_boxes[i])
        assert c.duration_s == 0.0


@pytest.mark.parametrize("move", json.loads(VECTORS.read_text())["moves"],
                         ids=lambda m: f"{m['connection']}-{m['to']}")
def test_baselines_against_the_vectors(move: dict) -> None:  # type: ignore[type-arg]
    a = model.rad_from_move(move["from"])[None]
    b = model.rad_from_move(move["to"])[None]
    must = _set(np.array(move["must_contain"]))
    may = _set(np.array(move["may_contain"]))
    mesh = _set(mesh_clouds(a, b, move["connection"])[0].boxes)
    sc = _set(sphere_cube_clouds(a, b, move["connection"])[0].boxes)
    assert must <= mesh <= may
    assert must <= sc


def test_mesh_boxes_are_touched_by_the_solid() -> None:
    # mesh points are points of the real solid at real times: every box they add is
    # entered, so it is in the reference's "maybe" set
    rng = np.random.default_rng(5)
    t = shape_table("SRS")
    i = rng.choice(1296, 4, replace=False)
    a = t.q_rad[i]
    b = a + np.diag(model.MOVE_UNIT)[rng.choice(6, 4)]  # one joint, one step
    refs = reference_clouds(a, b, "SRS")
    for c, r in zip(mesh_clouds(a, b, "SRS"), refs, strict=True):
        assert _set(c.boxes) <= _set(r.maybe)
        # and the mesh finds most of what is entered by more than 1 mm
        assert len(_set(r.surely) - _set(c.boxes)) <= 0.1 * len(_set(r.surely))


def test_batched_equals_single_and_timing() -> None:
    t = shape_table("PAR")
    a, b = t.q_rad[[5, 70, 900]], t.q_rad[[600, 71, 3]]
    for timed in (mesh_clouds_timed, sphere_cube_clouds_timed):
        batch = timed(a, b, "PAR")
        assert batch.n_poses == int(simulate_moves(a, b).n_samples.sum())
        assert batch.elapsed_s > 0
        for k in range(3):
            single = timed(a[k:k + 1], b[k:k + 1], "PAR").clouds[0]
            np.testing.assert_array_equal(single.boxes, batch.clouds[k].boxes)
            assert single.duration_s == batch.clouds[k].duration_s > 0


@pytest.mark.parametrize(("path_fn", "method"), [(mesh_cloud, mesh_clouds),
                                                 (sphere_cube_cloud, sphere_cube_clouds)])
def test_path_cloud_is_the_union_of_its_legs(path_fn, method) -> None:  # type: ignore[no-untyped-def]
    path = model.rad_from_move([[0, 0, 0, 0, 0, 0], [0, 0, 1, 1, 0, 0], [1, -1, 1, 1, 0, 0]])
    whole = path_fn(path, "SRS")
    legs = method(path[:-1], path[1:], "SRS")
    assert _set(whole.boxes) == _set(legs[0].boxes) | _set(legs[1].boxes)
    assert whole.duration_s == pytest.approx(legs[0].duration_s + legs[1].duration_s)
    with pytest.raises(ValueError, match="at least 2"):
        path_fn(path[:1], "SRS")
