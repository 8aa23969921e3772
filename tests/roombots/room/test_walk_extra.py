"""``plan_walk(room, ..., extra_solid=keys)`` (the base room's cached tables, the extra solid
boxes masked per query) gives exactly the answer of ``plan_walk(with_solid(room, keys), ...)``
(a new room with those boxes solid), on random cases: random starts, goals and extra boxes,
some of them taken from a walk found without them, so that the answers change."""

from __future__ import annotations

import numpy as np
import pytest

from db.store import Store, open_store
from roombots.planning.planner import valid_milestones
from roombots.room.builders import preset
from roombots.room.fleet import with_solid
from roombots.room.footholds import Fixed, Foothold, cloud_q
from roombots.room.occupancy import foothold_occupancy
from roombots.room.reservations import box_keys
from roombots.room.room import Room
from roombots.room.walk import (
    MoveStep,
    WalkGoal,
    WalkQuery,
    WalkResult,
    WalkSettings,
    WalkStart,
    extra_solid_mask,
    plan_walk,
    walk_view,
)

from .test_walk import full_srs_db


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> Store:
    return open_store(full_srs_db(tmp_path_factory))


SETTINGS = WalkSettings(max_expansions=1_500, max_ms=1e9)
"""Bounded by states, not time, so that both plans decide the same way."""


def _view(r: WalkResult) -> dict[str, object]:
    v = walk_view(r)
    v.pop("elapsed_ms")
    return v


def _random_start(room: Room, store: Store, rng: np.random.Generator) -> WalkStart:
    rm = store.roadmap("SRS")
    sites = room.sites()
    while True:
        s = sites[rng.integers(len(sites))]
        fixed = Fixed.C0X if rng.random() < 0.5 else Fixed.C3X
        f = Foothold(fixed, (*s.tolist(), int(rng.integers(4))))  # type: ignore[arg-type]
        valid = np.nonzero(valid_milestones(rm, foothold_occupancy(room, f, rm.grid)))[0]
        if len(valid):
            return WalkStart(fixed, f.site, cloud_q(f, rm.q_rad[int(rng.choice(valid))]))


@pytest.mark.parametrize("name,seed", [("bridge-8x6x4", 1), ("wall-5x5x4", 2),
                                       ("furniture-8x8x4", 3)])
def test_extra_solid_equals_a_room_with_those_boxes_solid(store: Store, name: str,
                                                           seed: int) -> None:
    rm = store.roadmap("SRS")
    room = preset(name)
    rng = np.random.default_rng(seed)
    sites = room.sites()
    free = np.argwhere(~room.solid)
    changed = found = found_plain = cases = 0
    while found_plain < 4 and cases < 40:
        cases += 1
        start = _random_start(room, store, rng)
        goal = WalkGoal(tuple(sites[rng.integers(len(sites))].tolist()))
        plain = plan_walk(room, start, goal, rm, SETTINGS, store.cloud_settings)
        keys = set(box_keys(free[rng.choice(len(free), size=int(rng.integers(1, 12)),
                                            replace=False)], room.shape))
        found_plain += plain.found
        moves = [s for s in plain.steps if isinstance(s, MoveStep)]
        if moves:  # block part of the walk found: the answer must change
            cloud = moves[int(rng.integers(len(moves)))].cloud
            cloud = cloud[~room.is_solid(cloud)]
            if len(cloud):
                keys |= set(box_keys(cloud[rng.choice(len(cloud), size=min(3, len(cloud)),
                                                      replace=False)], room.shape))
        a = plan_walk(with_solid(room, keys), start, goal, rm, SETTINGS, store.cloud_settings)
        b = plan_walk(room, start, goal, rm, SETTINGS, store.cloud_settings,
                      extra_solid=sorted(keys))
        assert _view(a) == _view(b)
        boxes = np.argwhere(extra_solid_mask(room, sorted(keys)))
        c = plan_walk(room, start, goal, rm, SETTINGS, store.cloud_settings,
                      extra_solid=boxes)
        assert _view(a) == _view(c)
        changed += _view(a) != _view(plain)
        found += a.found
    assert found_plain == 4 and changed >= 3  # walks were found, and the extra boxes mattered


def test_extra_solid_no_box_added_is_the_room(store: Store) -> None:
    rm = store.roadmap("SRS")
    room = preset("bridge-8x6x4")
    start = _random_start(room, store, np.random.default_rng(5))
    goal = WalkGoal(tuple(room.sites()[0].tolist()))
    a = plan_walk(room, start, goal, rm, SETTINGS, store.cloud_settings)
    solid = box_keys(room.solid_boxes()[:5], room.shape)
    for extra in ([], solid, np.zeros((0, 3), dtype=np.int64)):
        b = plan_walk(room, start, goal, rm, SETTINGS, store.cloud_settings,
                      extra_solid=extra)
        assert _view(a) == _view(b)


def test_extra_solid_errors() -> None:
    room = preset("bridge-8x6x4")
    n = room.n_boxes
    with pytest.raises(ValueError, match=r"extra_solid: expected flat keys in 0\.\.239, got 240"):
        extra_solid_mask(room, [3, n])
    with pytest.raises(ValueError, match="extra_solid: expected flat keys in"):
        extra_solid_mask(room, [-1])
    with pytest.raises(ValueError, match=r"extra_solid: expected boxes inside the room"):
        extra_solid_mask(room, np.array([[0, 0, 0], [8, 0, 0]]))
    with pytest.raises(ValueError, match="extra_solid: expected integer"):
        extra_solid_mask(room, [0.5])
    with pytest.raises(ValueError, match="extra_solid: expected flat keys"):
        extra_solid_mask(room, np.zeros((2, 2), dtype=np.int64))
    m = extra_solid_mask(room, [0, 8 * 6])
    assert m.sum() == 2 and m[0, 0, 0] and m[0, 0, 1]


def _scipy_bound(graph, goal: WalkGoal, min_move_s: float, removed):  # type: ignore[no-untyped-def]
    """The goal bound by scipy: the reversed graph without the removed sites' footholds and a
    virtual source joined to every goal foothold."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import dijkstra

    from roombots import model

    n = graph.n_footholds
    fid = np.arange(n)
    full = np.concatenate([graph.sites[fid // 8], ((fid // 2) % 4)[:, None]], axis=1)
    is_goal = (full[:, :len(goal.site)] == np.asarray(goal.site)[None]).all(axis=1)
    is_goal &= ~removed[fid // 8]
    keep = ~(removed[graph.src // 8] | removed[graph.dst // 8])
    src, dst = graph.src[keep], graph.dst[keep]
    w = np.where(is_goal[dst], model.LOCK_S + min_move_s, 2 * model.LOCK_S + min_move_s)
    gi = np.nonzero(is_goal)[0]
    mat = csr_matrix((np.concatenate([w, np.full(len(gi), 1e-300)]),
                      (np.concatenate([dst, np.full(len(gi), n)]),
                       np.concatenate([src, gi]))), shape=(n + 1, n + 1))
    d = dijkstra(mat, directed=True, indices=n)
    return np.maximum(0.0, np.asarray(d[:n]) - 1e-300) * (1 - 1e-9)


@pytest.mark.parametrize("name", ["bridge-8x6x4", "furniture-10x10x10"])
def test_goal_bound_equals_scipy_on_the_reversed_graph(store: Store, name: str) -> None:
    from roombots.room.walk_tables import _graph_bound, _room_graph, tables

    rm = store.roadmap("SRS")
    room = preset(name)
    graph = _room_graph(room, rm)
    t = tables(rm)
    rng = np.random.default_rng(11)
    sites = room.sites()
    for _ in range(6):
        goal = WalkGoal(tuple(sites[rng.integers(len(sites))].tolist()))
        removed = rng.random(len(sites)) < rng.choice([0.0, 0.05, 0.3])
        ours = _graph_bound(graph, goal, t.min_duration, removed)
        ref = _scipy_bound(graph, goal, t.min_duration, removed)
        assert np.array_equal(np.isinf(ours), np.isinf(ref))
        fin = np.isfinite(ref)
        assert np.isfinite(ref).sum() > 0 or removed.any()
        np.testing.assert_allclose(ours[fin], ref[fin], rtol=1e-12, atol=0)


@pytest.mark.parametrize("name,seed", [("bridge-8x6x4", 7), ("furniture-8x8x4", 8)])
def test_phases_resumed_or_restarted_keep_the_weighted_bound(store: Store, name: str,
                                                             seed: int) -> None:
    """Small phase budgets so that most walks need all three phases: with the phases going
    on from one another (the default) or each starting again, a walk is found exactly when
    plain A* finds one, its cost within the last phase's weight of the least, and
    ``optimal`` only when it is the least."""
    rm = store.roadmap("SRS")
    room = preset(name)
    rng = np.random.default_rng(seed)
    sites = room.sites()
    optimal = WalkSettings(weights=(1.0,), phase_expansions=(), max_ms=1e9)
    found = multi = cases = 0
    while found < 5 and cases < 80:
        cases += 1
        start = _random_start(room, store, rng)
        goal = WalkGoal(tuple(sites[rng.integers(len(sites))].tolist()))
        best = plan_walk(room, start, goal, rm, optimal, store.cloud_settings)
        for resume in (True, False):
            s = WalkSettings(phase_expansions=(2, 3), max_ms=1e9, resume_phases=resume)
            r = plan_walk(room, start, goal, rm, s, store.cloud_settings)
            assert r.status == best.status
            if r.found:
                assert best.cost_s - 1e-9 <= r.cost_s <= 8.0 * best.cost_s + 1e-9
                if r.optimal:
                    assert r.cost_s == pytest.approx(best.cost_s)
                multi += r.footholds_expanded > 5
        found += best.found
    assert found >= 5 and multi >= 2  # walks, and walks that went past the first phases


@pytest.mark.parametrize("name,seed", [("bridge-8x6x4", 11), ("furniture-8x8x4", 12)])
def test_walk_query_in_slices_decides_as_one_query(store: Store, name: str, seed: int
                                                   ) -> None:
    """A query run in slices of 0.3 ms (``WalkQuery.run(slice_ms)``, going on where the last
    slice stopped: the same open list) gives exactly the answer of :func:`plan_walk` in one
    go (bounded by states, not time), within the last phase's weight of the least cost;
    the answer is kept once decided, and a long walk takes several slices."""
    rm = store.roadmap("SRS")
    room = preset(name)
    rng = np.random.default_rng(seed)
    sites = room.sites()
    optimal = WalkSettings(weights=(1.0,), phase_expansions=(), max_ms=1e9)
    s = WalkSettings(phase_expansions=(3, 5), max_ms=1e9)
    found = sliced = cases = 0
    while (found < 4 or sliced < 2) and cases < 80:
        cases += 1
        start = _random_start(room, store, rng)
        goal = WalkGoal(tuple(sites[rng.integers(len(sites))].tolist()))
        one = plan_walk(room, start, goal, rm, s, store.cloud_settings)
        best = plan_walk(room, start, goal, rm, optimal, store.cloud_settings)
        q = WalkQuery(room, start, goal, rm, s, store.cloud_settings)
        r = None
        for _ in range(100_000):
            r = q.run(slice_ms=0.3)
            if r is not None:
                break
        assert r is not None and q.result is r and q.run(0.3) is r
        assert r.status == one.status == best.status
        assert r.footholds_expanded == q.expanded == one.footholds_expanded
        assert _view(r) == _view(one)
        if r.found:
            assert r.verified
            assert best.cost_s - 1e-9 <= r.cost_s <= 8.0 * best.cost_s + 1e-9
            if r.optimal:
                assert r.cost_s == pytest.approx(best.cost_s)
        found += r.found
        sliced += q.slices > 2
    assert found >= 4 and sliced >= 2


def test_walk_query_slice_errors(store: Store) -> None:
    rm = store.roadmap("SRS")
    room = preset("wall-5x5x4")
    start = _random_start(room, store, np.random.default_rng(3))
    q = WalkQuery(room, start, WalkGoal(tuple(room.sites()[0].tolist())), rm)
    for bad in (0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="slice_ms: expected a finite number > 0"):
            q.run(bad)
