"""The neighbour relation (report 4.5.3) and the symmetries the database builder relies on."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

from roombots import model
from roombots.clouds.api import compute_clouds
from roombots.model.kinematics import forward_kinematics
from roombots.model.shapes import shape_table
from roombots.planning.milestones import (
    DEFAULT_NEIGHBOURS,
    NeighbourSettings,
    canonical_keys,
    milestone_ids,
    move_increments_units,
    moves_from_keys,
    neighbour_counts,
    neighbour_pairs,
    rotate_boxes,
    wrapped_increments,
)

CONNECTIONS = [c.value for c in model.Connection]


@functools.cache
def _default_pairs(connection: str) -> tuple[np.ndarray, np.ndarray]:
    return neighbour_pairs(shape_table(connection))


def _box_set(boxes: np.ndarray) -> set[tuple[int, int, int]]:
    return {(int(a), int(b), int(c)) for a, b, c in np.asarray(boxes).tolist()}


def _is_neighbour(table, i: int, j: int, s: NeighbourSettings) -> bool:  # type: ignore[no-untyped-def]
    """Reference: the relation written out for one pair, in plain Python."""
    if i == j:
        return False
    for a, b in zip(table.q_rad[i], table.q_rad[j], strict=True):
        d = math.remainder(b - a, 2 * math.pi)  # in [-π, π]
        if abs(d) > s.max_joint_change + s.slack:
            return False
    dist = math.dist(table.end_position[i], table.end_position[j])
    return dist <= s.max_end_displacement + s.slack


@pytest.mark.parametrize("connection", CONNECTIONS)
def test_default_roadmap_is_connected_and_symmetric(connection: str) -> None:
    table = shape_table(connection)
    src, dst = _default_pairs(connection)
    n = len(table)
    assert len(src) > 0 and not np.any(src == dst)
    pairs = set(zip(src.tolist(), dst.tolist(), strict=True))
    assert pairs == {(b, a) for a, b in pairs}, "each neighbour pair appears in both directions"
    graph = csr_matrix((np.ones(len(src)), (src, dst)), shape=(n, n))
    n_comp, _ = connected_components(graph, directed=True, connection="strong")
    assert n_comp == 1
    order = np.lexsort((dst, src))
    assert np.array_equal(order, np.arange(len(src))), "sorted by (src, dst)"


@settings(max_examples=60, deadline=None)
@given(
    i=st.integers(0, 1295), j=st.integers(0, 1295),
    angle=st.sampled_from([math.pi / 2, 2 * math.pi / 3, math.pi]),
    dist=st.floats(0.0, 0.4),
    connection=st.sampled_from(CONNECTIONS),
)
def test_relation_matches_the_definition(
    i: int, j: int, angle: float, dist: float, connection: str
) -> None:
    table = shape_table(connection)
    s = NeighbourSettings(max_joint_change=angle, max_end_displacement=dist)
    src, dst = neighbour_pairs(table, s, sources=[i])
    assert set(src.tolist()) <= {i}
    assert (j in set(dst.tolist())) == _is_neighbour(table, i, j, s)


def test_larger_thresholds_give_a_superset() -> None:
    table = shape_table("SRS")
    small = set(zip(*(a.tolist() for a in neighbour_pairs(
        table, NeighbourSettings(max_end_displacement=0.08))), strict=True))
    large = set(zip(*(a.tolist() for a in _default_pairs("SRS")), strict=True))
    assert small < large


def test_counts_and_sources_subset() -> None:
    table = shape_table("PAR")
    counts = neighbour_counts(table)
    src, _ = neighbour_pairs(table, DEFAULT_NEIGHBOURS, sources=[5, 7])
    assert np.count_nonzero(src == 5) == counts[5]
    assert np.count_nonzero(src == 7) == counts[7]
    assert counts.sum() == len(_default_pairs("PAR")[0])


def test_bad_settings_are_rejected() -> None:
    with pytest.raises(ValueError, match="max_joint_change"):
        NeighbourSettings(max_joint_change=0.0)
    with pytest.raises(ValueError, match="max_end_displacement"):
        NeighbourSettings(max_end_displacement=-0.1)
    with pytest.raises(ValueError, match="sources"):
        neighbour_pairs(shape_table("SRS"), sources=[5000])


def test_every_shape_position_is_a_milestone() -> None:
    for c in CONNECTIONS:
        assert len(milestone_ids(shape_table(c))) == 1296


def test_increments_are_wrapped_whole_units() -> None:
    table = shape_table("SRS")
    src, dst = _default_pairs("SRS")
    units = move_increments_units(table, src, dst)
    rad = wrapped_increments(table.q_rad[src], table.q_rad[dst])
    assert np.allclose(model.rad_from_move(units), rad)
    assert np.all(np.abs(rad) <= DEFAULT_NEIGHBOURS.max_joint_change + 1e-9)
    # A wrapped M increment of half a turn is +π, never -π.
    w = wrapped_increments(np.zeros(6), model.rad_from_move([0, 2, 0, 0, -2, 0]))
    assert np.allclose(w[[1, 4]], [math.pi, math.pi])


def test_rotate_boxes_is_the_turn_about_the_diagonal() -> None:
    rng = np.random.default_rng(1)
    boxes = rng.integers(-4, 5, size=(50, 3))
    n = np.full(3, 1 / math.sqrt(3))
    k = np.array([[0, -n[2], n[1]], [n[2], 0, -n[0]], [-n[1], n[0], 0]])
    rot = np.eye(3) + math.sin(2 * math.pi / 3) * k + (1 - math.cos(2 * math.pi / 3)) * k @ k
    assert np.array_equal(rotate_boxes(boxes, 1), np.rint(boxes @ rot.T).astype(int))
    assert np.array_equal(rotate_boxes(boxes, -1), rotate_boxes(boxes, 2))
    assert np.array_equal(rotate_boxes(rotate_boxes(boxes, 1), 2), boxes)


def test_joint0_turn_rotates_the_whole_metamodule() -> None:
    """Forward kinematics: +2π/3 at joint 0 maps every element box by rotate_boxes(., 1)."""
    rng = np.random.default_rng(2)
    for c in CONNECTIONS:
        q = rng.uniform(-math.pi, math.pi, size=(20, 6))
        q2 = q.copy()
        q2[:, 0] += 2 * math.pi / 3
        a = forward_kinematics(q, c).sub_centres_root
        b = forward_kinematics(q2, c).sub_centres_root
        # The root's lower half stays (it is symmetric under the turn); the rest turns.
        assert np.allclose(b[:, 1:], a[:, 1:][..., [2, 0, 1]])


def _sample_edges(connection: str, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    src, dst = _default_pairs(connection)
    pick = np.random.default_rng(seed).choice(len(src), n, replace=False)
    return src[pick], dst[pick]


@pytest.mark.parametrize("connection", ["SRS", "PAR"])
def test_canonical_cloud_mapped_equals_direct_cloud(connection: str) -> None:
    """The joint-0 and joint-5-start symmetries, against compute_clouds on sampled moves."""
    table = shape_table(connection)
    src, dst = _sample_edges(connection, 8, seed=3)
    keys, turns = canonical_keys(table, src, dst)
    # Make sure every turn (joint 0 at -1, 0, 1) and joint 5 starts other than 0 are sampled.
    assert set(turns.tolist()) == {-1, 0, 1}
    assert np.any(table.q_move[src, 5] != 0)
    q_from, q_to = moves_from_keys(keys)
    canonical = compute_clouds(q_from, q_to, connection)
    qa = table.q_rad[src]
    direct = compute_clouds(qa, qa + wrapped_increments(qa, table.q_rad[dst]), connection)
    for c, d, t in zip(canonical, direct, turns, strict=True):
        assert _box_set(rotate_boxes(c.boxes, int(t))) == _box_set(d.boxes)
        assert (c.self_collision is None) == (d.self_collision is None)
        assert c.duration_s == pytest.approx(d.duration_s)


def test_joint5_increment_is_part_of_the_key() -> None:
    """The last half-element is not a solid of revolution about its diagonal: while joint 5
    turns, a rounded cap sweeps into the box beyond its +X face, which no static pose of it
    enters. So the cloud key keeps joint 5's increment (and only drops its start value)."""
    r = model.BALL_RADIUS
    p_root = np.array([r - 0.0005, 0.0, 0.0])  # just inside the ball, beyond the +X face
    assert p_root[0] > model.HALF_CUBE
    n = model.DIAGONAL
    for theta in np.linspace(0.1, 2 * math.pi / 3 - 0.1, 7):
        # the point in the frame of the half-element turned by theta about n
        c, s = math.cos(-theta), math.sin(-theta)
        local = p_root * c + np.cross(n, p_root) * s + n * (n @ p_root) * (1 - c)
        inside = (np.linalg.norm(local) <= r and np.all(local <= model.HALF_CUBE)
                  and n @ local >= 0)
        if inside:
            break
    else:  # pragma: no cover - would mean the symmetry holds
        pytest.fail("no turn of the half-element reaches beyond its +X face")
    table = shape_table("SRS")
    src, dst = _default_pairs("SRS")
    keys, _ = canonical_keys(table, src, dst)
    # Moves that differ only in joint 5's increment have different keys.
    assert len(np.unique(keys, axis=0)) > len(np.unique(keys[:, :9], axis=0))


def test_joint5_move_sweeps_beyond_the_end_face() -> None:
    """The cloud of a pure joint-5 turn of the I shape holds the box above the end face."""
    q = model.rad_from_move(np.array([[0, 0, 0, 0, 0, 0], [0, 0, 0, 0, 0, 1]], dtype=float))
    (cloud,) = compute_clouds(q[:1], q[1:], "SRS")
    assert (0, 0, 4) in _box_set(cloud.boxes)


def test_mirror_of_the_chain() -> None:
    """FK: connection c with joints -q is the x <-> y mirror of MIRROR_CONNECTION[c] with q,
    every submodule frame conjugated by the local Y <-> Z swap (which keeps a half-element)."""
    from roombots.model.kinematics import submodule_poses
    from roombots.planning.milestones import MIRROR_CONNECTION

    w = np.array([[0, 1, 0], [1, 0, 0], [0, 0, 1.0]])
    q_local = np.array([[1, 0, 0], [0, 0, 1], [0, 1, 0.0]])
    q = np.random.default_rng(4).uniform(-4, 4, size=(30, 6))
    for c in model.Connection:
        rot_a, centre_a = submodule_poses(q, c)
        rot_b, centre_b = submodule_poses(-q, MIRROR_CONNECTION[c])
        assert np.allclose(centre_b, centre_a @ w.T)
        assert np.allclose(rot_b, w @ rot_a @ q_local)
    for planes in (model.LOWER_HALF_PLANES, model.UPPER_HALF_PLANES):
        swapped = planes[:, [0, 2, 1, 3]]
        assert {tuple(r) for r in swapped.round(12).tolist()} == {
            tuple(r) for r in planes.round(12).tolist()}


@pytest.mark.parametrize("connection", ["SRZ", "PAR", "PER"])
def test_representative_cloud_mapped_equals_direct_cloud(connection: str) -> None:
    """The mirror symmetry, against compute_clouds: each key's cloud is its representative's,
    mirrored where flagged."""
    from roombots.planning.milestones import mirror_boxes, representative_keys

    table = shape_table(connection)
    src, dst = _sample_edges(connection, 10, seed=5)
    keys, _ = canonical_keys(table, src, dst)
    rep_conn, rep_keys, mirrored = representative_keys(connection, keys)
    assert mirrored.any()
    own = compute_clouds(*moves_from_keys(keys), connection)
    rep = compute_clouds(*moves_from_keys(rep_keys), rep_conn)
    for a, b, m in zip(own, rep, mirrored, strict=True):
        mapped = mirror_boxes(b.boxes) if m else b.boxes
        assert _box_set(mapped) == _box_set(a.boxes)
        assert (a.self_collision is None) == (b.self_collision is None)


def test_default_neighbourhood_frees_the_locked_u_shapes() -> None:
    """In this U of SRS the end element lies flush against the root element: every move to
    a neighbour within the report's 16 cm self-collides, so 16 cm would isolate it once
    self-colliding moves are dropped. The default 18 cm gives it free moves out and in."""
    table = shape_table("SRS")
    i = table.index_of([-1, -1, 1, 1, -1, 1])
    assert i is not None and table.kinds[i] == "U"

    def free(settings: NeighbourSettings) -> tuple[int, int]:
        _, dst = neighbour_pairs(table, settings, sources=[i])
        qa = np.repeat(table.q_rad[[i]], len(dst), axis=0)
        out = compute_clouds(qa, qa + wrapped_increments(qa, table.q_rad[dst]), "SRS")
        qb = table.q_rad[dst]
        back = compute_clouds(qb, qb + wrapped_increments(qb, qa), "SRS")
        return (sum(c.self_collision is None for c in out),
                sum(c.self_collision is None for c in back))

    assert free(NeighbourSettings(max_end_displacement=0.16)) == (0, 0)
    n_out, n_in = free(DEFAULT_NEIGHBOURS)
    assert n_out > 0 and n_in > 0
