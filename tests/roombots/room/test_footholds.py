"""Sites, footholds and placements against tests/data/footholds.json and the model."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from roombots import model
from roombots.model.ik import target_from_reach
from roombots.model.kinematics import forward_kinematics
from roombots.room import builders
from roombots.room.footholds import (
    Fixed,
    Foothold,
    c3x_root2world,
    check_site,
    check_site_in,
    cloud2world,
    connector2world,
    element_boxes_world,
    element_centres_world,
    root2world,
    site2world,
    site_placement,
    submodule_poses_world,
)
from roombots.room.placement import CUBE_ROTATIONS, IDENTITY_INDEX, Placement, rotation_index

VECTORS = json.loads(
    (Path(__file__).resolve().parents[2] / "data" / "footholds.json").read_text()
)


def test_the_24_cube_rotations() -> None:
    assert CUBE_ROTATIONS.shape == (24, 3, 3)
    flat = {tuple(m.ravel()) for m in CUBE_ROTATIONS}
    assert len(flat) == 24
    for m in CUBE_ROTATIONS:
        assert (m.T @ m == np.eye(3, dtype=int)).all() and round(np.linalg.det(m)) == 1
    assert (CUBE_ROTATIONS[IDENTITY_INDEX] == np.eye(3)).all()
    with pytest.raises(ValueError, match="one of the 24 rotations"):
        rotation_index(np.diag([1.0, 1.0, -1.0]))


def test_placement_inverse_and_compose_box_to_box() -> None:
    rng = np.random.default_rng(3)
    boxes = rng.integers(-5, 6, (50, 3))
    for _ in range(40):
        p = Placement(int(rng.integers(24)), tuple(int(v) for v in rng.integers(-9, 9, 3)))
        q = Placement(int(rng.integers(24)), tuple(int(v) for v in rng.integers(-9, 9, 3)))
        assert (p.apply_inverse(p.apply(boxes)) == boxes).all()
        assert (p.inverse().apply(boxes) == p.apply_inverse(boxes)).all()
        assert (p.compose(q).apply(boxes) == p.apply(q.apply(boxes))).all()
        centres = np.c_[boxes * model.BOX, np.ones(len(boxes))]
        np.testing.assert_allclose((centres @ p.matrix().T)[:, :3], p.apply(boxes) * model.BOX,
                                   atol=1e-12)
        assert Placement.from_matrix(p.matrix()) == p
    with pytest.raises(ValueError, match="whole boxes"):
        t = np.eye(4)
        t[0, 3] = 0.05
        Placement.from_matrix(t)


@pytest.mark.parametrize("case", VECTORS["c0x"], ids=lambda c: str(c["site"]))
def test_c0x_root2world_matches_the_vectors_exactly(case: dict) -> None:
    f = Foothold(Fixed.C0X, tuple(case["site"]))
    p = root2world(f)
    expect = np.array(case["root2world"])
    assert np.array_equal(p.matrix(), expect + 0.0) or np.abs(p.matrix() - expect).max() < 1e-15
    assert (p.rotation == np.rint(expect[:3, :3])).all()
    assert list(p.shift) == case["site"][:3]
    # the definition: root-frame target 0 0 0 0 0 -1 0 onto the site frame
    np.testing.assert_allclose(p.matrix() @ target_from_reach([0, 0, 0, 0, 0, -1, 0]),
                               site2world(case["site"]), atol=1e-15)
    # and C0X of any pose lies on the site
    q = np.random.default_rng(1).uniform(-4, 4, (20, 6))
    c0x = connector2world(f, q, "SRS", model.ROOT_CONNECTOR_INDEX)
    np.testing.assert_allclose(c0x, np.broadcast_to(site2world(case["site"]), c0x.shape),
                               atol=1e-12)


@pytest.mark.parametrize("case", VECTORS["c3x"], ids=lambda c: f"{c['connection']}{c['site']}")
def test_c3x_poses_match_the_vectors(case: dict) -> None:
    f = Foothold(Fixed.C3X, tuple(case["site"]))
    centres = element_centres_world(f, case["q_rad"], case["connection"])[0]
    np.testing.assert_allclose(centres, case["element_centres_world"], atol=1e-9)
    t = c3x_root2world(case["site"], case["q_rad"], case["connection"])[0]
    np.testing.assert_allclose(t, case["placement"], atol=1e-9)
    # C3X itself is on the site frame
    c3x = connector2world(f, case["q_rad"], case["connection"], model.END_CONNECTOR_INDEX)[0]
    np.testing.assert_allclose(c3x, site2world(case["site"]), atol=1e-9)


def test_c3x_held_submodules_follow_the_formula_batched() -> None:
    rng = np.random.default_rng(8)
    q = rng.uniform(-np.pi, np.pi, (64, 6))
    site = (2, 3, 1, 0, 0, -1, 1)
    f = Foothold("C3X", site)  # type: ignore[arg-type]
    rot, centre = submodule_poses_world(f, q, "PER")
    fk = forward_kinematics(q, "PER")
    for n in (0, 17, 63):
        t = site2world(site) @ np.linalg.inv(fk.end_transform()[n])
        np.testing.assert_allclose(rot[n], t[:3, :3] @ fk.sub2root[n], atol=1e-12)
        np.testing.assert_allclose(centre[n], fk.sub_centres_root[n] @ t[:3, :3].T + t[:3, 3],
                                   atol=1e-12)
    # the held element (module 1's B) stays in the site's free box whatever q
    boxes = element_boxes_world(f, q, "PER")
    assert (boxes[:, 3] == [2, 3, 1]).all()


def test_sites_checked_in_form_and_in_the_room() -> None:
    assert check_site([1, 2, 3, 0, -1, 0, 5]) == (1, 2, 3, 0, -1, 0, 1)
    assert check_site([1, 2, 3, 0, -1, 0], roll=False) == (1, 2, 3, 0, -1, 0)
    with pytest.raises(ValueError, match=r"side .* unit axis"):
        check_site([1, 2, 3, 1, 1, 0, 0])
    with pytest.raises(ValueError, match=r"start\.site: expected 7 integers"):
        check_site([1, 2, 3, 0, 0, -1], "start.site")
    with pytest.raises(ValueError, match="expected 7 integers"):
        check_site([1, 2, 3.5, 0, 0, -1, 0])
    room = builders.preset("bridge-8x6x4")
    assert check_site_in(room, [1, 1, 1, 0, 0, -1, 2]) == (1, 1, 1, 0, 0, -1, 2)
    with pytest.raises(ValueError, match=r"goal\.site: box .* is solid"):
        check_site_in(room, [1, 1, 0, 0, 0, 1, 0], "goal.site")
    with pytest.raises(ValueError, match="faces is free"):
        check_site_in(room, [1, 1, 2, 0, 0, -1, 0])
    with pytest.raises(ValueError, match="faces is outside the room"):
        check_site_in(room, [1, 1, 4, 0, 0, 1, 0])
    with pytest.raises(ValueError, match="outside the room"):
        check_site_in(room, [9, 1, 1, 0, 0, -1, 0])
    with pytest.raises(ValueError, match="fixed: expected one of"):
        Foothold("C2Y", (1, 1, 1, 0, 0, -1, 0))  # type: ignore[arg-type]
    f = Foothold.on(room, "c3x", [1, 1, 1, 0, 0, -1, 0])
    assert f.fixed is Fixed.C3X and f.fixed.other is Fixed.C0X
    with pytest.raises(ValueError, match="only with C0X"):
        root2world(f)
    assert cloud2world(f) != cloud2world(Foothold("C0X", f.site))


def test_site_placement_table_equals_its_definition() -> None:
    """The fast site placement (a rotation per side and roll, the shift the site's box)
    equals ``site2world · inverse(target2root)`` on every side and roll, at random boxes."""
    from roombots.room import footholds as fh
    from roombots.room.room import SIDES

    rng = np.random.default_rng(7)
    for side in SIDES.tolist():
        for r in range(4):
            for box in rng.integers(-40, 70, size=(5, 3)).tolist():
                site = (*box, *side, r)
                assert site_placement(site) == fh._site_placement_of_matrix(site)
