"""The fine lattice and the online fallback (issue 13): the symmetries of fine keys against
the kernel, a query the roadmap cannot solve and the fallback can (a roadmap built by hand
whose every edge is blocked by one obstacle), ``limit_reached`` under a tiny budget,
``no_path`` naming the lattice it exhausted, and the whole-path re-verification."""

from __future__ import annotations

import numpy as np
import pytest

from roombots import model
from roombots.clouds.api import compute_clouds
from roombots.model.grid import Grid
from roombots.planning import fine
from roombots.planning.fallback import (
    FALLBACK_RESOLUTION,
    FallbackSettings,
    FineClouds,
    fallback_search,
    verify_sweep,
)
from roombots.planning.milestones import rotate_boxes
from roombots.planning.planner import PathStatus, astar
from roombots.planning.roadmap import Roadmap, Row, roadmap_from_clouds

GRID = Grid.centred((5, 5, 5))
# Two shape positions (move units) whose two roadmap edges both sweep box (1, -1, -1).
START = [1, 2, -1, -1, -1, 0]
GOAL = [1, -1, 0, -1, -1, 0]
OBSTACLE = (1, -1, -1)


def sorted_rows(b: np.ndarray) -> list[list[int]]:
    return sorted(np.asarray(b, dtype=np.int64).reshape(-1, 3).tolist())


@pytest.fixture(scope="module")
def two_milestones() -> Roadmap:
    q = model.rad_from_move(np.array([START, GOAL], dtype=np.float64))
    clouds = compute_clouds(q[[0, 1]], q[[1, 0]], "SRS")
    return roadmap_from_clouds("SRS", GRID, q, [0, 1], [1, 0], clouds)


def occupancy(*boxes: tuple[int, int, int]) -> np.ndarray:
    return GRID.words_from_boxes(np.array(boxes, dtype=np.int64).reshape(-1, 3))


# --- the lattice ---------------------------------------------------------------------


def test_lattice_counts_and_shape_positions_are_nodes() -> None:
    assert fine.N_NODES == 82_944 and len(fine.FINE_MOVES) == 72
    assert len({tuple(m) for m in fine.FINE_MOVES.tolist()}) == 72
    assert (np.abs(fine.FINE_MOVES).sum(axis=1) <= 2).all()
    keys = fine.all_fine_keys()
    assert len(keys) == 663_552 == len(np.unique(keys))
    sample = keys[:: 997]
    assert np.array_equal(fine.pack_keys(fine.unpack_keys(sample)), sample)
    from roombots.model.shapes import shape_table

    for q in shape_table("SRS").q_rad[::97]:
        st = fine.steps_from_rad(q)
        assert st is not None and (st % 2 == 0).all()
    assert fine.steps_from_rad(np.full(6, 0.1)) is None


@pytest.mark.parametrize("connection", ["SRS", "PAR"])
def test_fine_key_symmetries_hold_against_compute_clouds(connection: str) -> None:
    """The cloud of a move equals its fine key's cloud turned ``turns`` times (joint 0 by
    multiples of 2π/3; joint 5's start modulo 2π/3), on random fine moves that exercise both."""
    rng = np.random.default_rng(11)
    n = 40
    start = rng.integers(0, 8, (n, 6)) % fine.PERIOD
    start[:, 0] = rng.integers(2, 6, n)  # joint 0 away from its canonical class
    start[:, 5] = rng.integers(2, 6, n)
    inc = fine.FINE_MOVES[rng.integers(0, 72, n)]
    keys, turns = fine.fine_keys(start, inc)
    assert (turns > 0).any()
    a, b = fine.moves_from_fine_keys(keys)
    canonical = compute_clouds(a, b, connection)
    q0 = fine.rad_from_steps(start)
    direct = compute_clouds(q0, q0 + fine.rad_from_steps(inc), connection)
    for c, d, u in zip(canonical, direct, turns.tolist(), strict=True):
        assert sorted_rows(rotate_boxes(c.boxes, u)) == sorted_rows(d.boxes)
        assert (c.self_collision is None) == (d.self_collision is None)
        assert c.duration_s == pytest.approx(d.duration_s)


def test_move_durations_depend_on_increments_only() -> None:
    d = fine.move_durations()
    rng = np.random.default_rng(2)
    start = fine.rad_from_steps(rng.integers(0, 8, (72, 6)))
    got = compute_clouds(start, start + fine.rad_from_steps(fine.FINE_MOVES), "SRS")
    assert np.allclose([c.duration_s for c in got], d)


# --- the fallback ----------------------------------------------------------------------


def test_roadmap_cannot_and_fallback_can(two_milestones: Roadmap) -> None:
    rm = two_milestones
    occ = occupancy(OBSTACLE)
    for e in range(rm.n_edges):  # the obstacle blocks every roadmap edge
        assert list(OBSTACLE) in GRID.boxes_from_words(rm.words[e]).tolist()
    assert astar(rm, Row(0), Row(1), occ).status is PathStatus.NO_PATH
    clouds = FineClouds("SRS")
    res = fallback_search(rm, Row(0), Row(1), occ, clouds, "time",
                          FallbackSettings(budget_s=30.0, weight=1.0))
    assert res.status is PathStatus.FOUND and res.verified and res.optimal
    assert res.resolution == FALLBACK_RESOLUTION
    assert np.allclose(res.q_path[0], rm.q_rad[0])
    assert np.allclose(model.wrap_angle(res.q_path[-1] - rm.q_rad[1]), 0.0, atol=1e-9)
    assert res.rows[0] == 0 and res.rows[-1] == 1
    assert not res.stored_steps.all()  # it left the roadmap
    assert res.clouds_computed > 0
    # every step, recomputed by the kernel, is free and equals the cloud reported
    legs = compute_clouds(res.q_path[:-1], res.q_path[1:], "SRS")
    for leg, boxes, d in zip(legs, res.clouds, res.durations.tolist(), strict=True):
        assert leg.self_collision is None
        assert list(OBSTACLE) not in leg.boxes.tolist()
        assert sorted_rows(leg.boxes) == sorted_rows(boxes)
        assert leg.duration_s == pytest.approx(d)
    assert res.cost == pytest.approx(float(res.durations.sum()))
    # a second query reuses the cached clouds and finds the same path without computing
    again = fallback_search(rm, Row(0), Row(1), occ, clouds, "time",
                            FallbackSettings(budget_s=30.0, weight=1.0))
    assert again.found and again.clouds_computed == 0 and again.clouds_reused > 0
    assert np.allclose(again.q_path, res.q_path)
    # the default (weighted, weight 2) search: a free path, not claimed optimal, no cheaper
    quick = fallback_search(rm, Row(0), Row(1), occ, clouds, "time")
    assert quick.found and quick.verified and not quick.optimal
    assert quick.cost >= res.cost - 1e-9


def test_free_roadmap_edge_is_used_when_cheapest(two_milestones: Roadmap) -> None:
    """With no obstacle the stored edge (one move) is no worse than any lattice detour."""
    rm = two_milestones
    res = fallback_search(rm, Row(0), Row(1), occupancy(), FineClouds("SRS"), "hops",
                          FallbackSettings(budget_s=30.0))
    assert res.found and len(res.durations) == 1 and bool(res.stored_steps[0])


def test_tiny_budget_is_limit_reached_not_no_path(two_milestones: Roadmap) -> None:
    occ = occupancy(OBSTACLE)
    res = fallback_search(two_milestones, Row(0), Row(1), occ, FineClouds("SRS"), "time",
                          FallbackSettings(budget_s=1e-9))
    assert res.status is PathStatus.LIMIT_REACHED and not res.found and not res.optimal
    capped = fallback_search(two_milestones, Row(0), Row(1), occ, FineClouds("SRS"), "time",
                             FallbackSettings(budget_s=30.0, max_expansions=1))
    assert capped.status is PathStatus.LIMIT_REACHED and capped.expanded == 1


def test_boxed_in_start_is_no_path_over_the_fine_lattice(two_milestones: Roadmap) -> None:
    """Every box of the grid but the start's and goal's own element boxes is occupied: no move
    of the lattice (nor of the roadmap) is free, and the search says which space it exhausted."""
    rm = two_milestones
    keep = {tuple(b) for b in rm.element_boxes.reshape(-1, 3).tolist()}
    every = GRID.boxes_from_index(np.arange(GRID.n_bits))
    boxes = np.array([b for b in every.tolist() if tuple(b) not in keep])
    res = fallback_search(rm, Row(0), Row(1), GRID.words_from_boxes(boxes), FineClouds("SRS"),
                          "time", FallbackSettings(budget_s=30.0))
    assert res.status is PathStatus.NO_PATH and res.expanded == 1
    assert "π/3" in res.resolution and "π/4" in res.resolution and "roadmap" in res.resolution


def test_whole_path_sweep_rejects_a_colliding_path(two_milestones: Roadmap) -> None:
    rm = two_milestones
    res = fallback_search(rm, Row(0), Row(1), occupancy(OBSTACLE), FineClouds("SRS"), "time",
                          FallbackSettings(budget_s=30.0))
    assert res.found and verify_sweep(res.q_path, "SRS", occupancy(OBSTACLE), rm)
    # a box that one step sweeps makes the same path fail its sweep
    x, y, z = (int(v) for v in res.clouds[-1][-1])
    hit = (x, y, z)
    assert not verify_sweep(res.q_path, "SRS", occupancy(OBSTACLE, hit), rm)
    # the stored (blocked) roadmap edge fails it too
    assert not verify_sweep(rm.q_rad[[0, 1]], "SRS", occupancy(OBSTACLE), rm)


def test_bad_arguments_are_value_errors(two_milestones: Roadmap) -> None:
    with pytest.raises(ValueError, match="budget_s"):
        FallbackSettings(budget_s=0)
    with pytest.raises(ValueError, match="weight"):
        FallbackSettings(weight=0.5)
    with pytest.raises(ValueError, match="start"):
        fallback_search(two_milestones, Row(5), Row(1), occupancy(), FineClouds("SRS"))
    with pytest.raises(ValueError, match="clouds"):
        fallback_search(two_milestones, Row(0), Row(1), occupancy(), FineClouds("PAR"))
    with pytest.raises(ValueError, match="increments"):
        fine.fine_keys(np.zeros((1, 6)), np.full((1, 6), 2))


def _eager_dijkstra(rm: Roadmap, occupied: set[tuple[int, int, int]]) -> tuple[float, int]:
    """This test's own exhaustive search over the lattice's fine moves (every move of a node
    computed at once, no cache, no keys): (least servo time to the goal or inf, nodes settled).
    A move whose end pose has an element centre in an occupied box is not free (that element
    enters the box), so its cloud is not needed."""
    import heapq

    from roombots.model.kinematics import forward_kinematics

    s = fine.steps_from_rad(rm.q_rad[0])
    g = fine.steps_from_rad(rm.q_rad[1])
    assert s is not None and g is not None
    goal = tuple(g.tolist())
    dur = fine.move_durations()
    dist = {tuple(s.tolist()): 0.0}
    heap = [(0.0, tuple(s.tolist()))]
    done: set[tuple[int, ...]] = set()
    while heap:
        d, n = heapq.heappop(heap)
        if n in done:
            continue
        done.add(n)
        if n == goal:
            return d, len(done)
        here = np.array(n)
        succ = (here[None, :] + fine.FINE_MOVES) % fine.PERIOD
        centres = forward_kinematics(fine.rad_from_steps(succ), "SRS").element_centres_root
        boxes = np.rint(centres / model.BOX).astype(np.int64)
        ok = [k for k in range(72) if not any(tuple(b) in occupied for b in boxes[k].tolist())]
        if not ok:
            continue
        qa = fine.rad_from_steps(np.repeat(here[None, :], len(ok), axis=0))
        for k, c in zip(ok, compute_clouds(qa, qa + fine.rad_from_steps(fine.FINE_MOVES[ok]),
                                           "SRS"), strict=True):
            if c.self_collision is not None or occupied & {tuple(b) for b in c.boxes.tolist()}:
                continue
            m = tuple(succ[k].tolist())
            if d + dur[k] < dist.get(m, np.inf):
                dist[m] = d + dur[k]
                heapq.heappush(heap, (d + dur[k], m))
    return float("inf"), len(done)


def test_fallback_exhausts_the_same_component_as_an_exhaustive_search(
        two_milestones: Roadmap) -> None:
    """Everything occupied but the boxes the two roadmap edges sweep, and the obstacle: the
    fallback answers no_path after expanding exactly the component that an eager exhaustive
    Dijkstra written here settles (no node lost to lazy evaluation or pruning). (With the face
    neighbours of those boxes free too, both find the least servo time 1.792 s: checked once
    by hand, ~30 s of kernel time, too slow for the suite.)"""
    rm = two_milestones
    swept = {tuple(b) for e in range(rm.n_edges)
             for b in GRID.boxes_from_words(rm.words[e]).tolist()}
    every = GRID.boxes_from_index(np.arange(GRID.n_bits)).tolist()
    occupied: set[tuple[int, int, int]] = {
        (b[0], b[1], b[2]) for b in every if tuple(b) not in swept} | {OBSTACLE}
    occ = GRID.words_from_boxes(np.array(sorted(occupied)))
    res = fallback_search(rm, Row(0), Row(1), occ, FineClouds("SRS"), "time",
                          FallbackSettings(budget_s=60.0))
    best, settled = _eager_dijkstra(rm, occupied)
    assert res.status is PathStatus.NO_PATH and best == float("inf")
    assert res.expanded == settled > 1


# --- the indexed search over a stored level ------------------------------------------


def stored(level: tuple[np.ndarray, ...]) -> FineClouds:
    """A FineClouds whose stored level (and its index) is ``level``."""
    out = FineClouds("SRS")
    out.load(*level)
    assert out.index is not None
    return out


def test_index_decides_moves_as_the_kernel(two_milestones: Roadmap) -> None:
    """For random lattice moves (joint 0 and 5 away from their canonical class), the index's
    key of the move and its blocked bit in a random occupancy equal what the move's own
    kernel cloud says (a box in the occupancy); a self-colliding move has no bit (-2)."""
    rng = np.random.default_rng(5)
    n = 60
    start = rng.integers(0, 8, (n, 6)) % fine.PERIOD
    inc = fine.FINE_MOVES[rng.integers(0, 72, n)]
    keys, turns = fine.fine_keys(start, inc)
    codes = np.unique(fine.pack_keys(keys))
    a, b = fine.moves_from_fine_keys(fine.unpack_keys(codes))
    canon = compute_clouds(a, b, "SRS")
    sizes = np.array([len(c.boxes) for c in canon])
    level = (codes, np.concatenate([[0], np.cumsum(sizes)]),
             np.concatenate([c.boxes for c in canon]).astype(np.int8),
             np.array([c.self_collision is not None for c in canon]))
    index = stored(level).index
    assert index is not None and not index.complete and index.n_keys == len(codes)
    q0 = fine.rad_from_steps(start)
    direct = compute_clouds(q0, q0 + fine.rad_from_steps(inc), "SRS")
    every = GRID.boxes_from_index(np.arange(GRID.n_bits))
    occ = every[rng.random(len(every)) < 0.08]
    occupied = {tuple(x) for x in occ.tolist()}
    bits = index.blocked_bits(occ)
    cls = (((((start[:, 0] % 2) * 8 + start[:, 1]) * 6 + start[:, 2]) * 6 + start[:, 3]) * 8
           + start[:, 4]) * 2 + start[:, 5] % 2
    move = [int(np.flatnonzero((fine.FINE_MOVES == d).all(axis=1))[0]) for d in inc]
    pos = index.keypos[cls * 72 + np.array(move)]
    assert (pos >= -2).all()
    own = fine.pack_keys(keys)
    outcomes = set()
    for i, c in enumerate(direct):
        if pos[i] == -2:  # self-colliding: no bit, never free
            assert c.self_collision is not None
            assert bool(level[3][np.searchsorted(codes, own[i])])
            blocked = True
        else:
            assert codes[index.rows[pos[i]]] == own[i]
            assert c.self_collision is None
            blocked = bool((int(bits[turns[i], pos[i] >> 6]) >> int(pos[i] & 63)) & 1)
            assert blocked == bool(occupied & {tuple(x) for x in c.boxes.tolist()})
        outcomes.add(blocked)
    assert outcomes == {True, False}
    assert index.rows.shape == (int((~level[3]).sum()),)
    # a key the level lacks is -1
    assert (index.keypos == -1).sum() == 9216 * 72 - len(codes)


def test_indexed_search_finds_the_lazy_optimum(two_milestones: Roadmap) -> None:
    """The stored level is the clouds the lazy optimal search computed: the indexed search
    finds a path of the same (optimal) cost from them alone, verified, computing nothing."""
    rm = two_milestones
    occ = occupancy(OBSTACLE)
    lazy_clouds = FineClouds("SRS")
    lazy = fallback_search(rm, Row(0), Row(1), occ, lazy_clouds, "time",
                           FallbackSettings(budget_s=30.0, weight=1.0))
    assert lazy.found and lazy.optimal
    clouds = stored(lazy_clouds.cached_level())
    res = fallback_search(rm, Row(0), Row(1), occ, clouds, "time",
                          FallbackSettings(budget_s=30.0))
    assert res.status is PathStatus.FOUND and res.verified
    assert res.clouds_computed == 0 and res.resolution == FALLBACK_RESOLUTION
    assert res.cost == pytest.approx(lazy.cost)
    assert res.cost == pytest.approx(float(res.durations.sum()))
    assert res.rows[0] == 0 and res.rows[-1] == 1
    legs = compute_clouds(res.q_path[:-1], res.q_path[1:], "SRS")
    for leg, boxes in zip(legs, res.clouds, strict=True):
        assert leg.self_collision is None and list(OBSTACLE) not in leg.boxes.tolist()
        assert sorted_rows(leg.boxes) == sorted_rows(boxes)
    # the other costs: hops and volume (each step's cloud size), as the lazy search finds them
    for cost in ("hops", "volume"):
        got = fallback_search(rm, Row(0), Row(1), occ, clouds, cost,
                              FallbackSettings(budget_s=30.0))
        assert got.found and got.verified and got.clouds_computed == 0
        per_step = [len(b) for b in got.clouds] if cost == "volume" else [1] * len(got.clouds)
        assert got.cost == pytest.approx(float(sum(per_step)))
    # the same stored clouds searched lazily: the same cost
    lazy_again = fallback_search(rm, Row(0), Row(1), occ, clouds, "time",
                                 FallbackSettings(budget_s=30.0, weight=1.0, method="lazy"))
    assert lazy_again.found and lazy_again.cost == pytest.approx(res.cost)


def test_indexed_tiny_budget_and_cap_are_limit_reached(two_milestones: Roadmap) -> None:
    rm = two_milestones
    occ = occupancy(OBSTACLE)
    lazy_clouds = FineClouds("SRS")
    fallback_search(rm, Row(0), Row(1), occ, lazy_clouds, "time",
                    FallbackSettings(budget_s=30.0, weight=1.0))
    clouds = stored(lazy_clouds.cached_level())
    res = fallback_search(rm, Row(0), Row(1), occ, clouds, "time",
                          FallbackSettings(budget_s=1e-9))
    assert res.status is PathStatus.LIMIT_REACHED and not res.found and res.expanded == 0
    capped = fallback_search(rm, Row(0), Row(1), occ, clouds, "time",
                             FallbackSettings(budget_s=30.0, max_expansions=1))
    assert capped.status is PathStatus.LIMIT_REACHED and capped.expanded == 1
    assert capped.clouds_computed == 0  # the cap, not a lack of keys, stopped it


def test_indexed_no_path_is_the_exhaustive_component(two_milestones: Roadmap) -> None:
    """The occupancy of the exhaustive test above, the stored level the clouds the lazy search
    computed: the indexed search alone (nothing computed) proves no_path after expanding the
    same component as the lazy search (itself checked against the eager Dijkstra above); a
    level that lacks the component's keys proves nothing by itself, and the lazy search goes
    on (computing them) to the same no_path; the boxed-in start is proved alone too."""
    rm = two_milestones
    swept = {tuple(b) for e in range(rm.n_edges)
             for b in GRID.boxes_from_words(rm.words[e]).tolist()}
    every = GRID.boxes_from_index(np.arange(GRID.n_bits)).tolist()
    occupied = {(b[0], b[1], b[2]) for b in every if tuple(b) not in swept} | {OBSTACLE}
    occ = GRID.words_from_boxes(np.array(sorted(occupied)))
    lazy_clouds = FineClouds("SRS")
    lazy = fallback_search(rm, Row(0), Row(1), occ, lazy_clouds, "time",
                           FallbackSettings(budget_s=60.0))
    assert lazy.status is PathStatus.NO_PATH and lazy.clouds_computed > 0
    res = fallback_search(rm, Row(0), Row(1), occ, stored(lazy_clouds.cached_level()),
                          "time", FallbackSettings(budget_s=60.0))
    assert res.status is PathStatus.NO_PATH and res.clouds_computed == 0
    assert res.expanded == lazy.expanded > 1
    assert "π/3" in res.resolution and "roadmap" in res.resolution
    empty = (np.zeros(0, dtype=np.int64), np.zeros(1, dtype=np.int64),
             np.zeros((0, 3), dtype=np.int8), np.zeros(0, dtype=bool))
    partial = fallback_search(rm, Row(0), Row(1), occ, stored(empty), "time",
                              FallbackSettings(budget_s=60.0))
    assert partial.status is PathStatus.NO_PATH and partial.clouds_computed > 0
    assert partial.expanded == lazy.expanded
    keep = {tuple(b) for b in rm.element_boxes.reshape(-1, 3).tolist()}
    boxed = GRID.words_from_boxes(np.array([b for b in every if tuple(b) not in keep]))
    lazy_clouds = FineClouds("SRS")
    lazy = fallback_search(rm, Row(0), Row(1), boxed, lazy_clouds, "time",
                           FallbackSettings(budget_s=30.0))
    res = fallback_search(rm, Row(0), Row(1), boxed, stored(lazy_clouds.cached_level()),
                          "time", FallbackSettings(budget_s=30.0))
    assert lazy.status is res.status is PathStatus.NO_PATH
    assert res.expanded == 1 and res.clouds_computed == 0


def test_bad_indexed_settings_are_value_errors() -> None:
    with pytest.raises(ValueError, match="method"):
        FallbackSettings(method="eager")
    with pytest.raises(ValueError, match="chunk"):
        FallbackSettings(chunk=0)
