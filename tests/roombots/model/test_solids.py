"""Submodule solids: exact predicate and signed distance, watertight meshes."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from roombots import model
from roombots.model.kinematics import forward_kinematics
from roombots.model.solids import (
    contains_local,
    contains_root,
    element_mesh,
    metamodule_meshes,
    signed_distance_local,
    signed_distance_root,
    submodule_mesh,
)

R = model.BALL_RADIUS
H = model.HALF_CUBE


@pytest.mark.parametrize("upper", [False, True])
def test_mesh_is_watertight_with_the_analytic_volume(upper: bool) -> None:
    mesh = submodule_mesh(upper)
    assert mesh.is_watertight and mesh.is_volume
    assert mesh.volume == pytest.approx(model.SUBMODULE_VOLUME, rel=0.005)


def test_element_mesh_volume() -> None:
    mesh = element_mesh()
    assert mesh.is_watertight
    assert mesh.volume == pytest.approx(model.ELEMENT_VOLUME, rel=0.005)


def test_analytic_volume_by_monte_carlo() -> None:
    rng = np.random.default_rng(0)
    pts = rng.uniform(-R, R, (400_000, 3))
    frac = contains_local(pts, upper=True).mean()
    volume = frac * (2 * R) ** 3
    # standard error about 0.25 % of the volume: 4 sigma
    assert volume == pytest.approx(model.SUBMODULE_VOLUME, rel=0.01)


def test_two_halves_make_the_element() -> None:
    lower, upper = submodule_mesh(False), submodule_mesh(True)
    union = trimesh.boolean.union([lower, upper], engine="manifold")
    whole = element_mesh()
    assert union.is_watertight
    assert union.volume == pytest.approx(whole.volume, rel=1e-6)
    assert lower.volume + upper.volume == pytest.approx(whole.volume, rel=1e-6)
    # and the predicates: every point of the element is in exactly one half (off the cut)
    rng = np.random.default_rng(1)
    pts = rng.uniform(-R, R, (50_000, 3))
    in_element = ((pts * pts).sum(axis=1) <= R * R) & (np.abs(pts).max(axis=1) <= H)
    lo, up = contains_local(pts, False), contains_local(pts, True)
    assert np.array_equal(lo | up, in_element)
    assert not np.any(lo & up)


@pytest.mark.parametrize("upper", [False, True])
def test_mesh_vertices_lie_on_the_exact_surface(upper: bool) -> None:
    mesh = submodule_mesh(upper)
    d = signed_distance_local(mesh.vertices, upper)
    assert np.abs(d).max() < 1e-6
    # face centroids are a little inside (chords of the sphere), never outside
    dc = signed_distance_local(mesh.triangles_center, upper)
    assert dc.max() < 1e-6 and dc.min() > -5e-4


@pytest.mark.parametrize("upper", [False, True])
def test_sampled_points_agree_with_mesh_and_predicate(upper: bool) -> None:
    rng = np.random.default_rng(2)
    pts = rng.uniform(-0.07, 0.07, (20_000, 3))
    d = signed_distance_local(pts, upper)
    inside = contains_local(pts, upper)
    assert np.array_equal(d <= 0, inside)
    clear = np.abs(d) > 1e-3  # away from the tessellation error
    mesh_inside = submodule_mesh(upper).contains(pts[clear])
    assert np.array_equal(mesh_inside, inside[clear])


def test_signed_distance_known_points() -> None:
    pts = np.array([
        [0.0, 0.0, 0.0],  # centre: on the cut plane
        [0.1, 0.0, 0.0],  # in front of the +X face disc
        [0.2, 0.01, 0.01],
        [0.1, 0.04, 0.0],  # over the +X cap, nearest point on the disc's rim
        [0.1, 0.1, 0.1],  # along the diagonal: nearest point on the sphere
        [0.01, 0.01, 0.01],  # inside: nearest is the cut plane
        [-0.01, -0.01, -0.01],  # below the cut plane
    ])
    rho = math.sqrt(R * R - H * H)
    want = [
        0.0,
        0.1 - H,
        0.2 - H,
        math.hypot(0.1 - H, 0.04 - rho),
        math.sqrt(3) * 0.1 - R,
        -0.01 * math.sqrt(3),
        0.01 * math.sqrt(3),
    ]
    np.testing.assert_allclose(signed_distance_local(pts, upper=True), want, atol=1e-12)


@pytest.mark.parametrize("upper", [False, True])
def test_signed_distance_is_exact_outside(upper: bool) -> None:
    # Never more than the distance to any point of the solid, and reached by a
    # dense sample of the solid up to its spacing.
    rng = np.random.default_rng(3)
    solid = rng.uniform(-R, R, (600_000, 3))
    solid = solid[contains_local(solid, upper)]
    tree = cKDTree(solid)
    pts = rng.uniform(-0.1, 0.1, (4000, 3))
    pts = pts[~contains_local(pts, upper)]
    d = signed_distance_local(pts, upper)
    brute, _ = tree.query(pts)
    assert np.all(d <= brute + 1e-12)
    assert np.all(d >= brute - 3e-3)


def test_signed_distance_is_one_lipschitz() -> None:
    rng = np.random.default_rng(4)
    a = rng.uniform(-0.09, 0.09, (20_000, 3))
    b = a + rng.normal(scale=0.01, size=a.shape)
    da, db = signed_distance_local(a, True), signed_distance_local(b, True)
    assert np.all(np.abs(da - db) <= np.linalg.norm(a - b, axis=1) + 1e-12)


def test_world_variants_match_the_placed_meshes() -> None:
    q = np.array([0.4, -0.8, 1.9, 0.3, 1.2, -2.2])
    fk = forward_kinematics(q, "SRS")
    meshes = metamodule_meshes(q, "SRS")
    assert len(meshes) == 8
    rng = np.random.default_rng(5)
    pts = rng.uniform([-0.3, -0.3, -0.1], [0.3, 0.3, 0.45], (5000, 3))
    inside = contains_root(pts, fk.sub2root[0], fk.sub_centres_root[0],
                            model.SUBMODULE_IS_UPPER)
    d = signed_distance_root(pts, fk.sub2root[0], fk.sub_centres_root[0],
                              model.SUBMODULE_IS_UPPER)
    assert inside.shape == d.shape == (8, len(pts))
    assert np.array_equal(d <= 0, inside)
    for k, mesh in enumerate(meshes):
        assert mesh.volume == pytest.approx(model.SUBMODULE_VOLUME, rel=0.005)
        clear = np.abs(d[k]) > 1e-3
        assert np.array_equal(mesh.contains(pts[clear]), inside[k, clear])


def test_bad_shapes_raise() -> None:
    with pytest.raises(ValueError, match="points"):
        contains_local(np.zeros((3, 2)), True)
    with pytest.raises(ValueError, match="sub2root"):
        contains_root(np.zeros((1, 3)), np.eye(3)[None].repeat(2, 0), np.zeros((3, 3)), True)
    with pytest.raises(ValueError, match="q"):
        metamodule_meshes(np.zeros(5))


def test_meshes_are_copies() -> None:
    a = submodule_mesh(True)
    a.apply_translation([1.0, 0.0, 0.0])
    assert np.abs(submodule_mesh(True).vertices).max() < R + 1e-9
