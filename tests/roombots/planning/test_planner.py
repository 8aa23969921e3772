"""Path planners over milestone roadmaps (report 4.5): statuses, safety, optimality."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import breadth_first_order, dijkstra

from roombots import model
from roombots.clouds.api import compute_cloud, compute_clouds
from roombots.model.grid import Grid
from roombots.model.motion import simulate_moves
from roombots.model.shapes import shape_table
from roombots.planning.lookup import find_milestone
from roombots.planning.planner import (
    COSTS,
    PathStatus,
    PlannerSettings,
    astar,
    dijkstra_csgraph,
    free_edges,
    greedy_report,
    heuristic,
    path_finding_distance,
    valid_milestones,
    verify_path,
)
from roombots.planning.roadmap import Roadmap, roadmap_from_clouds

CONNECTION = "SRS"
GRID = Grid.centred((5, 5, 5))
MASK = PlannerSettings(edge_check="mask")
LAZY = PlannerSettings(edge_check="lazy")


def neighbours(q: np.ndarray, end: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Report 4.5.3's relation (every wrapped joint change <= 120°, end connector <= 16 cm)."""
    dq = np.abs(model.wrap_angle(q[:, None] - q[None])).max(axis=2)
    de = np.linalg.norm(end[:, None] - end[None], axis=2)
    ok = (dq <= 2 * np.pi / 3 + 1e-9) & (de <= 0.16 + 1e-9) & ~np.eye(len(q), dtype=bool)
    src, dst = np.nonzero(ok)
    return src.astype(np.int64), dst.astype(np.int64)


def target(q_from: np.ndarray, q_to: np.ndarray) -> np.ndarray:
    """The joint vector a move from ``q_from`` towards milestone ``q_to`` ends at (the
    difference wrapped to (-π, π])."""
    return q_from + model.wrap_angle(q_to - q_from)


@pytest.fixture(scope="module")
def real() -> Roadmap:
    """A real roadmap: the 48 shape positions with joints 0, 3 and 5 at zero, the report's
    neighbour relation among them, and every edge's cloud from compute_clouds."""
    table = shape_table(CONNECTION)
    rows = np.nonzero((table.q_move[:, [0, 3, 5]] == 0).all(axis=1) & ~table.overlapping)[0]
    q = table.q_rad[rows]
    src, dst = neighbours(q, table.end_position[rows])
    clouds = compute_clouds(q[src], target(q[src], q[dst]), CONNECTION)
    return roadmap_from_clouds(CONNECTION, GRID, q, src, dst, clouds)


@pytest.fixture(scope="module")
def synthetic() -> Roadmap:
    """200 real shape positions with the real neighbour relation and move durations, but
    random cloud bitsets (each containing both ends' element boxes), for fast property
    checks of the search itself."""
    rng = np.random.default_rng(7)
    table = shape_table(CONNECTION)
    valid = np.nonzero(~table.overlapping)[0]
    rows = np.sort(rng.choice(valid, size=200, replace=False))
    q = table.q_rad[rows]
    end = table.end_position[rows]
    boxes = table.element_boxes[rows]
    src, dst = neighbours(q, end)
    durations = simulate_moves(q[src], target(q[src], q[dst])).durations
    words = np.zeros((len(src), GRID.n_words), dtype=np.uint64)
    for e in range(len(src)):
        extra = rng.integers(-3, 4, size=(int(rng.integers(2, 20)), 3))
        cloud = np.concatenate([boxes[src[e]], boxes[dst[e]], extra])
        words[e] = GRID.words_from_boxes(cloud)
    return Roadmap(
        connection=model.Connection.parse(CONNECTION), grid=GRID, q_rad=q, end_position=end,
        element_boxes=boxes, src=src, dst=dst, duration=durations,
        cloud_size=np.array([len(GRID.boxes_from_words(w)) for w in words]), words=words,
    )


def random_occupancy(rng: np.random.Generator, roadmap: Roadmap, n_max: int = 20) -> np.ndarray:
    """A random set of occupied boxes around the metamodule, never the root box."""
    boxes = rng.integers(-3, 5, size=(int(rng.integers(0, n_max + 1)), 3))
    boxes = boxes[np.abs(boxes).sum(axis=1) > 0]
    return roadmap.grid.words_from_boxes(boxes.reshape(-1, 3))


def self_colliding(roadmap: Roadmap) -> np.ndarray:
    """Edges whose move self-collides, shape (E,)."""
    if roadmap.self_collides is None:
        return np.zeros(roadmap.n_edges, dtype=bool)
    return np.asarray(roadmap.self_collides, dtype=bool)


def connected_pair(rng: np.random.Generator, roadmap: Roadmap) -> tuple[int, int]:
    """A random start and a different goal reachable from it in free space."""
    m = roadmap.n_milestones
    ok = ~self_colliding(roadmap)
    graph = coo_matrix((np.ones(int(ok.sum())), (roadmap.src[ok], roadmap.dst[ok])),
                       shape=(m, m)).tocsr()
    while True:
        s = int(rng.integers(0, m))
        reach = breadth_first_order(graph, s, return_predecessors=False)
        reach = reach[reach != s]
        if len(reach):
            return s, int(rng.choice(reach))


_BOX_SETS: dict[int, tuple[list[set[tuple[int, ...]]], list[set[tuple[int, ...]]]]] = {}


def box_sets(roadmap: Roadmap) -> tuple[list[set[tuple[int, ...]]], list[set[tuple[int, ...]]]]:
    """Each milestone's element boxes and each edge's cloud boxes as Python sets."""
    key = id(roadmap)
    if key not in _BOX_SETS:
        nodes = [{tuple(b) for b in bx.tolist()} for bx in roadmap.element_boxes]
        edges = [{tuple(b) for b in roadmap.grid.boxes_from_words(w).tolist()}
                 for w in roadmap.words]
        _BOX_SETS[key] = (nodes, edges)
    return _BOX_SETS[key]


def reference_cost(roadmap: Roadmap, start: int, goal: int, occ: np.ndarray, cost: str) -> float:
    """Cheapest cost by scipy's Dijkstra on the graph of edges checked one by one."""
    occupied = {tuple(b) for b in roadmap.grid.boxes_from_words(occ).tolist()}
    node_sets, edge_sets = box_sets(roadmap)
    node_ok = np.array([not occupied & bx for bx in node_sets])
    if not (node_ok[start] and node_ok[goal]):
        return np.nan
    keep = np.array([not occupied & bx for bx in edge_sets]) & node_ok[roadmap.dst]
    keep &= ~self_colliding(roadmap)
    weight = {"time": roadmap.duration, "volume": roadmap.cloud_size.astype(float),
              "hops": np.ones(roadmap.n_edges)}[cost]
    # Keep only the cheapest of parallel edges (coo -> csr would add them up).
    best: dict[tuple[int, int], float] = {}
    for e in np.nonzero(keep)[0]:
        key = (int(roadmap.src[e]), int(roadmap.dst[e]))
        best[key] = min(best.get(key, np.inf), float(weight[e]))
    if not best:
        return 0.0 if start == goal else np.inf
    r, c = zip(*best, strict=True)
    m = roadmap.n_milestones
    graph = coo_matrix((list(best.values()), (r, c)), shape=(m, m)).tocsr()
    return float(dijkstra(graph, indices=start)[goal])


def check_found(roadmap: Roadmap, res, start: int, goal: int, occ: np.ndarray) -> None:  # type: ignore[no-untyped-def]
    assert res.status is PathStatus.FOUND
    assert res.path[0] == start and res.path[-1] == goal
    assert len(res.edge_ids) == len(res.path) - 1
    assert np.array_equal(roadmap.src[res.edge_ids], res.path[:-1])
    assert np.array_equal(roadmap.dst[res.edge_ids], res.path[1:])
    assert verify_path(roadmap, res.edge_ids, occ, res.path)


# --- the real roadmap -----------------------------------------------------------------


def test_found_paths_are_free_under_independently_computed_clouds(real: Roadmap) -> None:
    rng = np.random.default_rng(1)
    occupied_checked = 0
    found = 0
    for _ in range(60):
        occ = random_occupancy(rng, real, 25)
        s, g = connected_pair(rng, real)
        res = astar(real, s, g, occ, "time")
        if not res.found or len(res.edge_ids) < 2:
            continue
        check_found(real, res, s, g, occ)
        occupied = {tuple(b) for b in real.grid.boxes_from_words(occ).tolist()}
        for e in res.edge_ids:
            q0 = real.q_rad[real.src[e]]
            cloud = compute_cloud(np.stack([q0, target(q0, real.q_rad[real.dst[e]])]),
                                  CONNECTION)
            assert not occupied & {tuple(b) for b in cloud.boxes.tolist()}
            occupied_checked += 1
        found += 1
        if found >= 4:
            break
    assert found >= 4 and occupied_checked >= 8


def test_astar_matches_dijkstra_on_real_clouds(real: Roadmap) -> None:
    rng = np.random.default_rng(2)
    outcomes = set()
    for _ in range(40):
        occ = random_occupancy(rng, real, 30)
        s, g = connected_pair(rng, real)
        for cost in COSTS:
            ref = reference_cost(real, s, g, occ, cost)
            res = astar(real, s, g, occ, cost)
            outcomes.add(res.status)
            if np.isnan(ref):
                assert res.status in (PathStatus.START_BLOCKED, PathStatus.GOAL_BLOCKED)
            elif np.isinf(ref):
                assert res.status is PathStatus.NO_PATH
            else:
                check_found(real, res, s, g, occ)
                assert res.cost == pytest.approx(ref, rel=1e-9, abs=1e-12)
    assert PathStatus.FOUND in outcomes and PathStatus.NO_PATH in outcomes


def test_goal_enclosed_is_no_path(real: Roadmap) -> None:
    free = np.zeros(real.grid.n_words, dtype=np.uint64)
    # A goal with a start two or more moves away, in the same component.
    for g in range(real.n_milestones):
        into = np.nonzero(real.dst == g)[0]
        starts = [s for s in range(real.n_milestones)
                  if s != g and real.edge_between(s, g) is None
                  and astar(real, s, g, free, "hops").found]
        if starts:
            break
    s = starts[0]
    keep = {tuple(b) for b in np.concatenate([real.element_boxes[g],
                                              real.element_boxes[s]]).tolist()}
    wall = []
    for e in into:
        extra = [b for b in real.grid.boxes_from_words(real.words[e]).tolist()
                 if tuple(b) not in keep]
        assert extra, "every move into the goal sweeps a box beyond both ends"
        wall.append(extra[0])
    occ = real.grid.words_from_boxes(np.array(wall))
    assert valid_milestones(real, occ)[[s, g]].all()
    for settings in (MASK, LAZY):
        assert astar(real, s, g, occ, "time", settings).status is PathStatus.NO_PATH
    assert greedy_report(real, s, g, occ).status is PathStatus.NO_PATH
    assert dijkstra_csgraph(real, s, g, occ).status is PathStatus.NO_PATH


def blocking_box(roadmap: Roadmap, blocked: int, other: int) -> np.ndarray:
    """An element box of ``blocked`` that is not the root box nor one of ``other``'s."""
    others = {tuple(b) for b in roadmap.element_boxes[other].tolist()}
    for b in roadmap.element_boxes[blocked].tolist():
        if tuple(b) not in others and any(b):
            return np.array([b])
    raise AssertionError("no such box")


def test_blocked_and_invalid_endpoints(real: Roadmap) -> None:
    s, g = 0, real.n_milestones - 1
    occ_s = real.grid.words_from_boxes(blocking_box(real, s, g))
    occ_g = real.grid.words_from_boxes(blocking_box(real, g, s))
    free = np.zeros(real.grid.n_words, dtype=np.uint64)
    for planner in (astar, greedy_report, dijkstra_csgraph):
        assert planner(real, s, g, occ_s).status is PathStatus.START_BLOCKED
        assert planner(real, s, g, occ_g).status is PathStatus.GOAL_BLOCKED
        assert planner(real, real.n_milestones, g, free).status is PathStatus.INVALID_START
        assert planner(real, -1, g, free).status is PathStatus.INVALID_START
        assert planner(real, s, real.n_milestones + 5, free).status is PathStatus.INVALID_GOAL
        res = planner(real, s, s, free)
        assert res.status is PathStatus.FOUND and res.path.tolist() == [s] and res.cost == 0
    assert not valid_milestones(real, occ_s)[s] and valid_milestones(real, occ_s)[g]


def test_bad_arguments_raise_value_error(real: Roadmap) -> None:
    free = np.zeros(real.grid.n_words, dtype=np.uint64)
    with pytest.raises(ValueError, match="occupancy_words"):
        astar(real, 0, 1, np.zeros(real.grid.n_words + 1, dtype=np.uint64))
    with pytest.raises(ValueError, match="cost"):
        astar(real, 0, 1, free, "distance")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="start"):
        astar(real, "0", 1, free)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="edge_check"):
        PlannerSettings(edge_check="eager")  # type: ignore[arg-type]


def test_greedy_finds_a_path_when_astar_does_and_is_no_cheaper(real: Roadmap) -> None:
    rng = np.random.default_rng(3)
    free = np.zeros(real.grid.n_words, dtype=np.uint64)
    agreed = 0
    for _ in range(80):
        s, g = connected_pair(rng, real)
        occ = free if rng.random() < 0.5 else random_occupancy(rng, real, 6)
        best = astar(real, s, g, occ, "time")
        res = greedy_report(real, s, g, occ, "time")
        assert res.found == best.found
        if res.found:
            check_found(real, res, s, g, occ)
            assert res.cost >= best.cost - 1e-9
            agreed += 1
    assert agreed >= 10


def test_greedy_takes_the_closest_free_neighbour_first(real: Roadmap) -> None:
    free = np.zeros(real.grid.n_words, dtype=np.uint64)
    s = 0
    reach = [g for g in range(real.n_milestones)
             if g != s and real.edge_between(s, g) is None and astar(real, s, g, free).found]
    g = reach[-1]
    dist = path_finding_distance(real, g, PlannerSettings().angle_weight)
    out = np.nonzero(real.src == s)[0]
    first = int(real.dst[out[np.argmin(dist[real.dst[out]])]])
    res = greedy_report(real, s, g, free)
    assert res.found and int(res.path[1]) == first and res.edges_checked >= len(res.edge_ids)
    # Block that first step (a box of its cloud beyond both ends): the search turns elsewhere.
    e = real.edge_between(s, first)
    assert e is not None
    ends = {tuple(b) for b in np.concatenate([real.element_boxes[s],
                                              real.element_boxes[g]]).tolist()}
    extra = [b for b in real.grid.boxes_from_words(real.words[e]).tolist()
             if tuple(b) not in ends]
    occ = real.grid.words_from_boxes(np.array(extra[:1]))
    res2 = greedy_report(real, s, g, occ)
    if res2.found:
        assert int(res2.path[1]) != first or len(res2.path) == 2
        check_found(real, res2, s, g, occ)
    assert res2.edges_checked >= 1


def test_free_edges_and_validity_agree_with_box_sets(real: Roadmap) -> None:
    rng = np.random.default_rng(4)
    for _ in range(5):
        occ = random_occupancy(rng, real, 30)
        occupied = {tuple(b) for b in real.grid.boxes_from_words(occ).tolist()}
        expect = np.array([not occupied & {tuple(b) for b in real.grid.boxes_from_words(w).tolist()}
                           for w in real.words]) & ~self_colliding(real)
        assert np.array_equal(free_edges(real, occ), expect)
        expect_m = np.array([not occupied & {tuple(b) for b in bx.tolist()}
                             for bx in real.element_boxes])
        assert np.array_equal(valid_milestones(real, occ), expect_m)


def test_verify_path_rejects_broken_and_colliding_paths(real: Roadmap) -> None:
    free = np.zeros(real.grid.n_words, dtype=np.uint64)
    s = 0
    g = next(g for g in range(real.n_milestones)
             if g != s and real.edge_between(s, g) is None
             and astar(real, s, g, free, "hops").found)
    res = astar(real, s, g, free, "hops")
    assert verify_path(real, res.edge_ids, free, res.path)
    assert not verify_path(real, res.edge_ids[::-1], free)
    assert not verify_path(real, res.edge_ids, free, res.path[::-1])
    assert not verify_path(real, [real.n_edges], free)
    e = int(res.edge_ids[0])
    ends = {tuple(b) for b in real.element_boxes[real.src[e]].tolist()}
    box = next(b for b in real.grid.boxes_from_words(real.words[e]).tolist()
               if tuple(b) not in ends)
    assert not verify_path(real, res.edge_ids, real.grid.words_from_boxes([box]))


def test_self_colliding_edges_are_never_used(real: Roadmap) -> None:
    free = np.zeros(real.grid.n_words, dtype=np.uint64)
    s = 0
    g = next(g for g in range(real.n_milestones)
             if g != s and real.edge_between(s, g) is None
             and astar(real, s, g, free, "hops").found)
    first = astar(real, s, g, free, "time")
    flags = np.zeros(real.n_edges, dtype=bool)
    flags[first.edge_ids] = True
    marked = dataclasses.replace(real, self_collides=flags)
    for settings in (MASK, LAZY):
        res = astar(marked, s, g, free, "time", settings)
        assert not np.isin(res.edge_ids, first.edge_ids).any()
        if res.found:
            assert res.cost >= first.cost
    assert not free_edges(marked, free)[first.edge_ids].any()


def test_find_milestone_is_modulo_two_pi(real: Roadmap) -> None:
    q = real.q_rad[5] + np.array([2 * np.pi, 0, -2 * np.pi, 0, 4 * np.pi, 0])
    assert find_milestone(real, q) == 5
    assert find_milestone(real, real.q_rad[5] + 0.1) is None


# --- the synthetic roadmap (real milestones and durations, random clouds) ---------------


def test_heuristic_is_admissible_and_consistent(synthetic: Roadmap) -> None:
    rng = np.random.default_rng(5)
    weights = {"time": synthetic.duration, "volume": synthetic.cloud_size.astype(float),
               "hops": np.ones(synthetic.n_edges)}
    m = synthetic.n_milestones
    for cost in COSTS:
        w = weights[cost]
        # Reverse graph: distances from every milestone to the goal.
        rev = coo_matrix((w, (synthetic.dst, synthetic.src)), shape=(m, m)).tocsr()
        for goal in rng.choice(m, 5, replace=False):
            h = heuristic(synthetic, int(goal), cost)
            to_goal = dijkstra(rev, indices=int(goal))
            reach = np.isfinite(to_goal)
            assert (h[reach] <= to_goal[reach] + 1e-12).all()
            assert h[goal] == 0
            assert (h[synthetic.src] <= w + h[synthetic.dst] + 1e-12).all()
            assert h.max() > 0


@pytest.mark.parametrize("cost", COSTS)
def test_astar_is_optimal_against_dijkstra(synthetic: Roadmap, cost: str) -> None:
    rng = np.random.default_rng({"time": 11, "volume": 12, "hops": 13}[cost])
    found = 0
    for _ in range(40):
        occ = random_occupancy(rng, synthetic, 12)
        s, g = connected_pair(rng, synthetic)
        ref = reference_cost(synthetic, s, g, occ, cost)
        lazy = astar(synthetic, s, g, occ, cost, LAZY)  # type: ignore[arg-type]
        mask = astar(synthetic, s, g, occ, cost, MASK)  # type: ignore[arg-type]
        base = dijkstra_csgraph(synthetic, s, g, occ, cost)  # type: ignore[arg-type]
        assert lazy.status == mask.status == base.status
        if np.isfinite(ref) and not np.isnan(ref):
            found += 1
            for res in (lazy, mask, base):
                check_found(synthetic, res, s, g, occ)
                assert res.cost == pytest.approx(ref, rel=1e-9, abs=1e-12)
            assert mask.edges_checked == synthetic.n_edges
            assert lazy.edges_checked <= synthetic.n_edges
        elif np.isinf(ref):
            assert lazy.status is PathStatus.NO_PATH
    assert found >= 10


def test_concurrent_queries_give_the_sequential_answers(synthetic: Roadmap) -> None:
    from concurrent.futures import ThreadPoolExecutor

    rng = np.random.default_rng(21)
    queries = [(*connected_pair(rng, synthetic), random_occupancy(rng, synthetic, 12))
               for _ in range(40)]
    expect = [astar(synthetic, s, g, occ) for s, g, occ in queries]
    with ThreadPoolExecutor(4) as pool:
        got = list(pool.map(lambda a: astar(synthetic, *a), queries))
    for e, r in zip(expect, got, strict=True):
        assert e.status is r.status and e.path.tolist() == r.path.tolist()
        assert e.cost == r.cost


def test_edge_order_does_not_matter(synthetic: Roadmap) -> None:
    perm = np.random.default_rng(22).permutation(synthetic.n_edges)
    shuffled = dataclasses.replace(
        synthetic, src=synthetic.src[perm], dst=synthetic.dst[perm],
        duration=synthetic.duration[perm], cloud_size=synthetic.cloud_size[perm],
        words=synthetic.words[perm])
    rng = np.random.default_rng(23)
    for _ in range(20):
        s, g = connected_pair(rng, synthetic)
        occ = random_occupancy(rng, synthetic, 12)
        for settings in (MASK, LAZY):
            a = astar(synthetic, s, g, occ, "time", settings)
            b = astar(shuffled, s, g, occ, "time", settings)
            assert a.status is b.status and a.cost == pytest.approx(b.cost, rel=1e-12)
            if b.found:
                check_found(shuffled, b, s, g, occ)


def test_expansion_limit_is_limit_reached_not_no_path(real: Roadmap) -> None:
    free = np.zeros(real.grid.n_words, dtype=np.uint64)
    pairs = [(s, g) for s in range(real.n_milestones) for g in range(real.n_milestones)
             if s != g and real.edge_between(s, g) is None]
    s, g = next((s, g) for s, g in pairs if astar(real, s, g, free).found)
    full = astar(real, s, g, free)
    assert full.status is PathStatus.FOUND and full.optimal and full.expanded > 1
    tight = PlannerSettings(max_expansions=1)
    for res in (astar(real, s, g, free, settings=tight),
                astar(real, s, g, free, settings=dataclasses.replace(tight, edge_check="mask")),
                greedy_report(real, s, g, free, settings=tight)):
        assert res.status is PathStatus.LIMIT_REACHED and res.status.value == "limit_reached"
        assert not res.found and not res.optimal and len(res.path) == 0
    # Just enough expansions: found again, same cost.
    enough = astar(real, s, g, free, settings=PlannerSettings(max_expansions=full.expanded))
    assert enough.found and enough.cost == full.cost and enough.optimal


def test_only_proved_costs_are_optimal(real: Roadmap) -> None:
    free = np.zeros(real.grid.n_words, dtype=np.uint64)
    s, g = next((s, g) for s in range(real.n_milestones) for g in range(real.n_milestones)
                if s != g and astar(real, s, g, free).found)
    a = astar(real, s, g, free)
    d = dijkstra_csgraph(real, s, g, free)
    r = greedy_report(real, s, g, free)
    assert a.found and d.found and r.found
    assert a.optimal and d.optimal and not r.optimal
    assert r.cost >= a.cost - 1e-9
    blocked = astar(real, s, g, real.element_words[g])
    assert not blocked.found and not blocked.optimal
