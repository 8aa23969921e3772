"""The walk planner's tighter swap bound (each state's first swap bounded from its own
milestone): the per-roadmap move table against a plain Dijkstra, admissibility against the
baseline's least cost on random cases, and the room boundary (a walk along a room's last row
that must sweep outside the room is `no_path`, the same walk with one more row of air is
found)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from db.store import Store
from roombots.planning.planner import valid_milestones
from roombots.planning.roadmap import Roadmap
from roombots.room.builders import add_block, bridge_8x6x4, floor, wall_5x5x4
from roombots.room.footholds import Fixed, Foothold, cloud_q
from roombots.room.occupancy import foothold_occupancy
from roombots.room.room import Room
from roombots.room.walk import WalkGoal, WalkSettings, WalkStart, plan_walk, tables
from roombots.room.walk_baseline import baseline_walk
from roombots.room.walk_tables import dock_keys, swap_move_bound
from tests.roombots.room.test_walk import U, check_run, roadmap, store  # noqa: F401

OPTIMAL = WalkSettings(weights=(1.0,), phase_expansions=(), max_expansions=200_000,
                       max_ms=120_000.0)


def test_swap_move_bound_is_the_least_move(roadmap: Roadmap) -> None:  # noqa: F811
    """Each entry is the shortest time over non-self-colliding edges from the milestone to a
    docking milestone of that key other than itself (checked from a plain Dijkstra)."""
    t = tables(roadmap)
    m = len(t.offsets) - 1
    src = np.repeat(np.arange(m), np.diff(t.offsets))
    ok = t.base_free
    g = csr_matrix((t.duration[ok], (src[ok], t.dst[ok])), shape=(m, m))
    swap = swap_move_bound(roadmap)
    rng = np.random.default_rng(3)
    for e in (0, 1):
        uk, idx = dock_keys(t, e)
        assert swap[e].shape == (m, len(uk))
        for row in rng.choice(m, 8, replace=False).tolist():
            d = dijkstra(g, indices=row)
            d[row] = np.inf
            for k in rng.choice(len(uk), 20, replace=False).tolist():
                members = np.nonzero(idx == k)[0]
                assert swap[e][row, k] == pytest.approx(float(d[members].min()), abs=1e-12)
        assert (swap[e] >= t.min_duration - 1e-12).all()  # at least one edge


def _random_cases(room: Room, rm: Roadmap, n: int, seed: int
                  ) -> list[tuple[WalkStart, WalkGoal]]:
    """Starts on random sites, ends, rolls and valid milestones; goals within 3 boxes."""
    rng = np.random.default_rng(seed)
    sites = room.sites()
    out: list[tuple[WalkStart, WalkGoal]] = []
    while len(out) < n:
        s = sites[rng.integers(len(sites))]
        fixed = Fixed.C0X if rng.random() < 0.5 else Fixed.C3X
        f = Foothold(fixed, (*s.tolist(), int(rng.integers(4))))  # type: ignore[arg-type]
        valid = np.nonzero(valid_milestones(rm, foothold_occupancy(room, f, rm.grid)))[0]
        near = sites[np.abs(sites[:, :3] - s[None, :3]).max(axis=1) <= 3]
        if not len(valid) or not len(near):
            continue
        q = cloud_q(f, rm.q_rad[int(rng.choice(valid))])
        g = near[rng.integers(len(near))]
        out.append((WalkStart(fixed, f.site, q), WalkGoal(tuple(g.tolist()))))
    return out


@pytest.mark.parametrize("make, seed", [(wall_5x5x4, 5), (bridge_8x6x4, 6)])
def test_optimal_search_matches_the_baseline(store: Store, make: object,  # noqa: F811
                                             seed: int) -> None:
    """With the tighter bound, optimal A* still returns the baseline's least cost on every
    random case the baseline solves (an overestimating bound would return a dearer walk
    marked optimal), and says no_path exactly where the baseline does."""
    rm = store.roadmap("SRS")
    room = make()  # type: ignore[operator]
    solved = 0
    for start, goal in _random_cases(room, rm, 12, seed):
        base = baseline_walk(room, start, goal, rm, max_s=8)
        if base.status == "limit_reached":
            continue
        res = plan_walk(room, start, goal, rm, OPTIMAL, store.cloud_settings)
        assert res.status.value == base.status, (start, goal)
        if res.found:
            solved += 1
            assert res.optimal
            assert res.cost_s == pytest.approx(base.cost_s, abs=1e-9), (start, goal)
    assert solved >= 2


def test_last_row_walk_needs_room_beyond_the_boundary(store: Store) -> None:  # noqa: F811
    """On a plain 10 x 12 x 5 floor, C0X held on the last row (j = 11) at roll 0 in the U
    shape, every move would sweep boxes at j = 12, outside the room (solid): no_path, and the
    baseline agrees; with one more row of air (no floor there) the same walk is found. The
    second-to-last row (j = 10) walks west and east."""
    rm = store.roadmap("SRS")
    room = floor(Room.empty((10, 12, 5)))
    for j, found in ((11, False), (10, True)):
        for a, b in ((8, 1), (1, 8)):
            start = WalkStart(Fixed.C0X, (a, j, 1, 0, 0, -1, 0), U)
            goal = WalkGoal((b, j, 1, 0, 0, -1))
            res = plan_walk(room, start, goal, rm, WalkSettings(), store.cloud_settings)
            assert res.found is found, (j, a, b, res.status)
    start = WalkStart(Fixed.C0X, (8, 11, 1, 0, 0, -1, 0), U)
    goal = WalkGoal((1, 11, 1, 0, 0, -1))
    assert baseline_walk(room, start, goal, rm, max_s=60).status == "no_path"
    wider = add_block(Room.empty((10, 13, 5)), (0, 0, 0), (9, 11, 0), True, "floor")
    res = plan_walk(wider, start, goal, rm, WalkSettings(), store.cloud_settings)
    assert res.found and res.verified
    check_run(store, wider, res)
