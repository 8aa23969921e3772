"""The symmetry that lets the stored (forward, root-frame) clouds serve the backward chain.

Claim (docs/room.md, "The backward chain"): with C3X held, pose ``q`` of connection ``c`` is,
as a set of submodule solids, the forward pose ``q[::-1]`` of the same connection ``c``,
carried by the fixed box-to-box placement ``cloud2world`` (the backward root frame turned by
+π/2 about z: ``site_placement(site) ∘ RZ90``); submodule k is the mirror's submodule 7 - k,
its frame composed with the half turn FLIP (X -> -X, n -> -n, which swaps the two halves of
an element). The servo law acts joint by joint and the S/M pattern is a palindrome, so a
move ``q_a -> q_b`` held at C3X sweeps exactly what the forward move ``q_a[::-1] ->
q_b[::-1]`` sweeps, mapped: its cloud is ``cloud2world.apply(cloud(q_a[::-1] -> q_b[::-1]))``.

Checked here against the model's own definition of a C3X foothold (``site2world ·
inverse(C3X2root(q)) · sub2root(q)``), and the clouds against an independent sampled sweep of
that definition (the sampling kernel of tests/roombots/clouds/reference_cloud.py).
"""

from __future__ import annotations

import numpy as np
import pytest

from roombots import model
from roombots.clouds.api import compute_cloud
from roombots.model.backward import FLIP
from roombots.model.constants import Connection
from roombots.model.kinematics import forward_kinematics
from roombots.model.motion import simulate_moves
from roombots.model.shapes import shape_table
from roombots.model.solids import contains_local
from roombots.room.footholds import (
    ROOT_TARGET,
    RZ90_PLACEMENT,
    Fixed,
    Foothold,
    cloud2world,
    cloud_q,
    submodule_poses_world,
)
from tests.roombots.clouds.reference_cloud import (
    GRID_HALF,
    ReferenceSettings,
    _boxes,
    _mark,
    _subsampled,
    surface_samples,
)

CONNECTIONS = [c.value for c in Connection]
SITES = [(3, 4, 1, 0, 0, -1, 0), (2, 2, 5, 0, 0, 1, 3), (1, 5, 2, -1, 0, 0, 1),
         (6, 1, 3, 0, 1, 0, 2)]


@pytest.mark.parametrize("connection", CONNECTIONS)
@pytest.mark.parametrize("site", SITES)
def test_held_at_c3x_is_the_mirror_forward_pose_of_reversed_joints(connection: str,
                                                                   site: tuple) -> None:
    rng = np.random.default_rng(len(connection) + site[0])
    q = rng.uniform(-2 * np.pi, 2 * np.pi, (200, 6))
    f = Foothold(Fixed.C3X, site)
    rot, centre = submodule_poses_world(f, q, connection)
    mirror = forward_kinematics(q[:, ::-1], connection)
    m = cloud2world(f).matrix()
    np.testing.assert_allclose(rot, m[:3, :3] @ mirror.sub2root[:, ::-1] @ FLIP, atol=1e-9)
    np.testing.assert_allclose(centre, mirror.sub_centres_root[:, ::-1] @ m[:3, :3].T
                               + m[:3, 3], atol=1e-9)


def test_flip_swaps_the_halves_of_an_element() -> None:
    """FLIP maps the lower half-element onto the upper one (and back): so sub k with frame
    R·FLIP is the solid of the other half with frame R; sub k and 7 - k differ in half."""
    rng = np.random.default_rng(0)
    p = rng.uniform(-0.07, 0.07, (20000, 3))
    for upper in (False, True):
        assert (contains_local(p @ FLIP.T, not upper) == contains_local(p, upper)).all()
    assert (model.SUBMODULE_IS_UPPER == ~model.SUBMODULE_IS_UPPER[::-1]).all()


def test_solids_agree_pointwise() -> None:
    """Points of the room inside the held metamodule = points inside the mapped mirror."""
    rng = np.random.default_rng(1)
    q = rng.uniform(-np.pi, np.pi, (10, 6))
    f = Foothold(Fixed.C3X, SITES[2])
    rot, centre = submodule_poses_world(f, q, "SRS")
    mirror = forward_kinematics(q[:, ::-1], "SRS")
    m = cloud2world(f).matrix()
    for n in range(10):
        pts = centre[n].mean(axis=0) + rng.uniform(-0.3, 0.3, (4000, 3))
        held = np.zeros(len(pts), dtype=bool)
        mapped = np.zeros(len(pts), dtype=bool)
        for k in range(8):
            local = (pts - centre[n, k]) @ rot[n, k]
            held |= contains_local(local, bool(model.SUBMODULE_IS_UPPER[k]))
            r_m = m[:3, :3] @ mirror.sub2root[n, k]
            c_m = m[:3, :3] @ mirror.sub_centres_root[n, k] + m[:3, 3]
            mapped |= contains_local((pts - c_m) @ r_m, bool(model.SUBMODULE_IS_UPPER[k]))
        assert held.any() and (held == mapped).all()


def test_servo_law_commutes_with_reversing_the_joints() -> None:
    rng = np.random.default_rng(2)
    a = rng.uniform(-np.pi, np.pi, (50, 6))
    b = a + rng.uniform(-2.5, 2.5, (50, 6))
    fwd = simulate_moves(a, b)
    rev = simulate_moves(a[:, ::-1], b[:, ::-1])
    assert (fwd.n_samples == rev.n_samples).all()
    assert np.array_equal(fwd.q, rev.q[:, :, ::-1])
    assert np.array_equal(model.MAX_SPEED, model.MAX_SPEED[::-1])


@pytest.mark.parametrize("connection", CONNECTIONS)
def test_milestones_are_closed_under_reversal(connection: str) -> None:
    t = shape_table(connection)
    valid = {tuple(r) for r in t.q_move[~t.overlapping].tolist()}
    assert {r[::-1] for r in valid} == valid


def _held_reference(q_from: np.ndarray, q_to: np.ndarray, connection: str,
                    s: ReferenceSettings) -> tuple[np.ndarray, np.ndarray]:
    """Sampled sweep (surely, maybe) of a move held at C3X on the site ROOT_TARGET, from the
    model's definition site2world · inverse(C3X2root(q)) · sub2root(q)."""
    traj = simulate_moves(q_from[None], q_to[None])
    _, q = traj.single(0)
    pts, cover = surface_samples(s.spacing)
    error = cover + s.max_step / 2
    f = Foothold(Fixed.C3X, ROOT_TARGET)
    rots, centres, signs = [], [], []
    for k in range(8):
        # joint j moves sub k of the held chain with the lever of joint 5-j on sub 7-k of the
        # forward chain (element distances along the chain, read from the other end)
        qs = _subsampled(q[:, ::-1], 7 - k, s.max_step)[:, ::-1]
        r, c = submodule_poses_world(f, qs, connection)
        rots.append(r[:, k])
        centres.append(c[:, k])
        signs.append(np.full(len(qs), -1.0 if model.SUBMODULE_IS_UPPER[k] else 1.0))
    size = 2 * GRID_HALF + 1
    grids = [np.zeros((size,) * 3, dtype=np.bool_) for _ in range(3)]
    depths = np.zeros((size,) * 3)
    ok = _mark(np.ascontiguousarray(np.concatenate(rots)),
               np.ascontiguousarray(np.concatenate(centres)), np.concatenate(signs), pts,
               s.deep, s.accuracy + error, grids[0], grids[1], grids[2], depths)
    assert ok
    return _boxes(grids[0]), _boxes(grids[1])


def _moves() -> list[tuple[str, np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(14)
    out = []
    for conn in CONNECTIONS:
        t = shape_table(conn)
        rows = np.nonzero(~t.overlapping)[0]
        for _ in range(5):
            q0 = t.q_rad[rng.choice(rows)]
            j = int(rng.integers(6))
            q1 = q0.copy()
            q1[j] += rng.choice([-1, 1]) * model.MOVE_UNIT[j]
            out.append((conn, q0, q1))
        for _ in range(2):
            q0 = rng.uniform(-np.pi, np.pi, 6)
            out.append((conn, q0, q0 + rng.uniform(-1.5, 1.5, 6)))
    return out


@pytest.mark.parametrize(("connection", "q_from", "q_to"), _moves())
def test_held_sweep_is_the_mapped_cloud_of_the_reversed_move(
        connection: str, q_from: np.ndarray, q_to: np.ndarray) -> None:
    f = Foothold(Fixed.C3X, ROOT_TARGET)  # the room is the backward root frame here
    assert cloud2world(f) == RZ90_PLACEMENT
    cloud = compute_cloud(cloud_q(f, np.stack([q_from, q_to])), connection)
    mapped = {tuple(b) for b in cloud2world(f).apply(cloud.boxes).tolist()}
    surely, maybe = _held_reference(q_from, q_to, connection, ReferenceSettings())
    surely_s = {tuple(b) for b in surely.tolist()}
    maybe_s = {tuple(b) for b in maybe.tolist()}
    assert surely_s <= mapped, sorted(surely_s - mapped)  # conservative for the held move
    assert mapped <= maybe_s, sorted(mapped - maybe_s)  # and tight
    assert (0, 0, 0) in mapped  # the held element's box (the site's free box)


def test_the_check_fails_without_the_reversal_or_the_turn() -> None:
    """The reference tells the right map from near misses: the unreversed joints, or the
    backward root frame without the +π/2 turn, are caught."""
    rng = np.random.default_rng(5)
    q0 = rng.uniform(-np.pi, np.pi, 6)
    q1 = q0 + rng.uniform(-1.5, 1.5, 6)
    surely, maybe = _held_reference(q0, q1, "SRS", ReferenceSettings())
    surely_s = {tuple(b) for b in surely.tolist()}
    maybe_s = {tuple(b) for b in maybe.tolist()}
    f = Foothold(Fixed.C3X, ROOT_TARGET)
    unreversed = compute_cloud(np.stack([q0, q1]), "SRS")
    reversed_ = compute_cloud(cloud_q(f, np.stack([q0, q1])), "SRS")
    for boxes in (cloud2world(f).apply(unreversed.boxes), reversed_.boxes):
        wrong = {tuple(b) for b in boxes.tolist()}
        assert not (surely_s <= wrong <= maybe_s)
