"""The walk planner (issue 14) on a real database (every SRS milestone, built once per
session): each status, walks that swap ends several times, a wall climb, a C3X-rooted start,
the programs of walks run clean in the room, every move's cloud free in the room (mapped
independently of the planner's placements), and the costs equal to an independent
single-level Dijkstra (the baseline)."""

from __future__ import annotations

import itertools
import math
import os
from pathlib import Path

import numpy as np
import pytest

from db.store import Store, open_store
from roombots import model
from roombots.model.backward import RZ90
from roombots.model.constants import BOX
from roombots.model.ik import target_from_reach
from roombots.planning.roadmap import Roadmap
from roombots.room.builders import bridge_8x6x4, floor, preset, wall_5x5x4
from roombots.room.footholds import ROOT_TARGET, Fixed, connector2world, site2world
from roombots.room.room import Room
from roombots.room.walk import (
    FAST_WALK,
    LockStep,
    MoveStep,
    UnlockStep,
    WalkGoal,
    WalkResult,
    WalkSettings,
    WalkStart,
    WalkStatus,
    plan_walk,
    run_walk_program,
    tables,
    walk_heuristic,
    walk_view,
)
from roombots.room.walk_baseline import baseline_walk

_BUILT: dict[str, Path] = {}


def full_srs_db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A full SRS database (every milestone an edge source), built once per test process
    by the real builder (shared by the walk tests of tests/server and tests/cli)."""
    if "db" not in _BUILT and os.environ.get("ROOMBOTS_WALK_TEST_DB"):
        _BUILT["db"] = Path(os.environ["ROOMBOTS_WALK_TEST_DB"])  # a prebuilt one, to iterate
    if "db" not in _BUILT:
        from db.build import build_database

        out = tmp_path_factory.mktemp("walk-db") / "srs.sqlite"
        build_database(out, ["SRS"], workers=2)
        _BUILT["db"] = out
    return _BUILT["db"]


@pytest.fixture(scope="session")
def store(tmp_path_factory: pytest.TempPathFactory) -> Store:
    return open_store(full_srs_db(tmp_path_factory))


@pytest.fixture(scope="session")
def roadmap(store: Store) -> Roadmap:
    return store.roadmap("SRS")


U = model.rad_from_move(np.array([0, 0, 1, 1, 0, 0], dtype=float))
"""The U shape: with C0X on the floor, C3X faces the floor one box away."""


def plan(store: Store, room: Room, start: WalkStart, goal: WalkGoal,
         settings: WalkSettings | None = None) -> WalkResult:
    return plan_walk(room, start, goal, store.roadmap("SRS"), settings or WalkSettings(),
                     store.cloud_settings)


# --- independent checks -------------------------------------------------------------------


def _placement_matrix(fixed: Fixed, site: tuple[int, ...]) -> np.ndarray:
    """The cloud frame of a foothold in the room from the model file's definitions: the
    rigid motion taking the root-frame target 0 0 0 0 0 -1 0 onto the site frame, turned by
    +π/2 about z for the backward chain (docs/room.md)."""
    t = target_from_reach(np.asarray(site, float)) @ np.linalg.inv(
        target_from_reach(np.asarray(ROOT_TARGET, float)))
    if fixed is Fixed.C3X:
        rz = np.eye(4)
        rz[:3, :3] = RZ90
        t = t @ rz
    return t


def _map(boxes: np.ndarray, t: np.ndarray) -> np.ndarray:
    c = boxes * BOX @ t[:3, :3].T + t[:3, 3]
    return np.rint(c / BOX).astype(np.int64)


def check_moves_free(room: Room, roadmap: Roadmap, result: WalkResult) -> None:
    """Every move's roadmap edges, mapped into the room by our own matrices, meet no solid
    box and stay in the room; the step's cloud contains them; the step's own cloud is free."""
    for st in result.steps:
        if not isinstance(st, MoveStep):
            continue
        t = _placement_matrix(st.fixed, st.site)
        mapped = []
        for e in st.edge_ids.tolist():
            boxes = _map(roadmap.grid.boxes_from_words(roadmap.words[e]), t)
            inside = ((boxes >= 0) & (boxes < np.asarray(room.shape))).all(axis=1)
            assert inside.all(), "a move leaves the room"
            assert not room.solid[boxes[:, 0], boxes[:, 1], boxes[:, 2]].any()
            mapped.append(boxes)
        cloud = {tuple(b) for b in st.cloud.tolist()}
        n_direct = len(mapped) - (1 if st.approach in ("vc", "direct") else 0)
        for boxes in mapped[:n_direct]:
            assert {tuple(b) for b in boxes.tolist()} <= cloud
        c = st.cloud
        assert ((c >= 0) & (c < np.asarray(room.shape))).all()
        assert not room.solid[c[:, 0], c[:, 1], c[:, 2]].any()


def check_locks(result: WalkResult) -> None:
    """Each lock: the free connector's frame at the joints then is the site frame."""
    fixed, site = result.start.fixed, result.start.site  # type: ignore[union-attr]
    q = result.start.q_rad  # type: ignore[union-attr]
    locked = {fixed}
    for st in result.steps:
        if isinstance(st, MoveStep):
            assert len(locked) == 1
            q = st.q_path[-1]
        elif isinstance(st, LockStep):
            idx = model.END_CONNECTOR_INDEX if fixed is Fixed.C0X else \
                model.ROOT_CONNECTOR_INDEX
            frame = connector2world(_foothold(fixed, site), q, "SRS", idx)[0]
            np.testing.assert_allclose(frame, site2world(st.site), atol=1e-9)
            locked.add(st.connector)
            new_site = st.site
        else:
            assert isinstance(st, UnlockStep) and st.connector is fixed and len(locked) == 2
            locked.discard(fixed)
            fixed, site = fixed.other, new_site


def _foothold(fixed: Fixed, site: tuple[int, ...]):  # type: ignore[no-untyped-def]
    from roombots.room.footholds import Foothold

    return Foothold(fixed, site)  # type: ignore[arg-type]


def check_run(store: Store, room: Room, result: WalkResult) -> None:
    run, problems = run_walk_program(room, result, "SRS", store.cloud_settings)
    assert problems == []
    assert run.ok and run.free is True
    # the runner's time: moves under the motion law, locks take no time in it
    locks = result.n_locks + result.n_unlocks
    assert run.duration_s + locks * model.LOCK_S == pytest.approx(result.duration_s,
                                                                  abs=1e-6)


# --- statuses -----------------------------------------------------------------------------


def test_found_across_the_bridge_swaps_ends_several_times(store: Store) -> None:
    room = bridge_8x6x4()
    start = WalkStart(Fixed.C0X, (1, 2, 1, 0, 0, -1, 0), U)
    goal = WalkGoal((6, 2, 1, 0, 0, -1))
    res = plan(store, room, start, goal)
    assert res.status is WalkStatus.FOUND and res.verified and res.optimal
    assert res.n_unlocks >= 2 and res.n_locks == res.n_unlocks + 1
    # the gap (i = 3, 4) is crossed: from i = 1 to i = 6
    sites = [s.site for s in res.steps if isinstance(s, LockStep)]
    assert sites[-1][:6] == goal.site
    assert res.steps[-1].kind == "lock"
    kinds = [s.kind for s in res.steps]
    for a, b in itertools.pairwise(kinds):
        assert not (a == "unlock" and b == "unlock")
    check_moves_free(room, store.roadmap("SRS"), res)
    check_locks(res)
    check_run(store, room, res)
    base = baseline_walk(room, start, goal, store.roadmap("SRS"), max_s=120)
    assert base.status == "found" and res.cost_s == pytest.approx(base.cost_s, abs=1e-9)
    # the executed time: the moves (approach segments included) and 1 s per lock/unlock
    moves = sum(s.duration_s for s in res.steps if isinstance(s, MoveStep))
    assert res.duration_s == pytest.approx(moves + model.LOCK_S * (
        res.n_locks + res.n_unlocks))


def test_wall_climb(store: Store) -> None:
    """wall-5x5x4: from the floor to a site high on the grid wall (i = 0)."""
    room = wall_5x5x4()
    start = WalkStart(Fixed.C0X, (4, 2, 1, 0, 0, -1, 0), U)
    goal = WalkGoal((1, 2, 4, -1, 0, 0))
    res = plan(store, room, start, goal)
    assert res.found and res.optimal and res.n_unlocks >= 2
    fast = plan(store, room, start, goal, FAST_WALK)  # at most 3x the least cost
    assert fast.found and res.cost_s <= fast.cost_s <= 3.0 * res.cost_s + 1e-9
    last = res.steps[-1]
    assert isinstance(last, LockStep) and last.site[:6] == (1, 2, 4, -1, 0, 0)
    assert room.solid[0, 2, 4] and room.carries_sites([[0, 2, 4]])[0]  # the wall
    check_moves_free(room, store.roadmap("SRS"), res)
    check_locks(res)
    check_run(store, room, res)


def test_c3x_rooted_start(store: Store) -> None:
    """Held at C3X (the backward chain): the plan, its program (which first makes the
    runner's root C3X) and its run in the room."""
    room = bridge_8x6x4()
    start = WalkStart(Fixed.C3X, (1, 2, 1, 0, 0, -1, 0), U[::-1].copy())
    goal = WalkGoal((6, 3, 1, 0, 0, -1))
    res = plan(store, room, start, goal)
    assert res.found and res.verified and res.optimal
    first = next(s for s in res.steps if isinstance(s, MoveStep))
    assert first.fixed is Fixed.C3X and first.site == start.site
    assert res.program.splitlines()[2:4] == ["lock 1 C3X", "unlock 0 C0X"]
    assert "movebwVC" in res.program or "moveVC" in res.program
    check_moves_free(room, store.roadmap("SRS"), res)
    check_locks(res)
    check_run(store, room, res)
    base = baseline_walk(room, start, goal, store.roadmap("SRS"), max_s=120)
    assert res.cost_s == pytest.approx(base.cost_s, abs=1e-9)


def test_programs_of_several_walks_run_clean(store: Store) -> None:
    """Walks from both ends, with and without root swaps, in three rooms."""
    ub = U[::-1].copy()
    cases = [
        (wall_5x5x4(), WalkStart(Fixed.C0X, (3, 2, 1, 0, 0, -1, 0), U),
         WalkGoal((2, 2, 4, 0, 0, 1))),
        (wall_5x5x4(), WalkStart(Fixed.C0X, (3, 2, 4, 0, 0, 1, 0), U),
         WalkGoal((4, 2, 1, 0, 0, -1))),
        (preset("furniture-8x8x4"), WalkStart(Fixed.C3X, (1, 1, 1, 0, 0, -1, 2), ub),
         WalkGoal((3, 2, 1, 0, 0, -1))),
        (bridge_8x6x4(), WalkStart(Fixed.C0X, (6, 1, 1, 0, 0, -1, 1), U),
         WalkGoal((5, 4, 1, 0, 0, -1, 2))),
    ]
    swaps = 0
    for room, start, goal in cases:
        res = plan(store, room, start, goal)
        assert res.found, (room.name, res.reason)
        swaps += res.n_unlocks
        check_moves_free(room, store.roadmap("SRS"), res)
        check_locks(res)
        check_run(store, room, res)
        if len(goal.site) == 7:
            last = res.steps[-1]
            assert isinstance(last, LockStep) and last.site == goal.site
    assert swaps >= 3


def test_goal_end_and_final_joints(store: Store) -> None:
    """goal.fixed says which end ends on the goal site; goal.q the final joints."""
    room = wall_5x5x4()
    start = WalkStart(Fixed.C0X, (3, 2, 1, 0, 0, -1, 0), np.zeros(6))
    near = plan(store, room, start, WalkGoal((3, 2, 4, 0, 0, 1)))
    assert near.found and near.n_locks == 1 and near.duration_s == pytest.approx(1.0)
    u_start = WalkStart(Fixed.C0X, (3, 2, 1, 0, 0, -1, 0), U)
    res = plan(store, room, u_start, WalkGoal((2, 2, 4, 0, 0, 1), fixed=Fixed.C0X))
    assert res.found
    last = res.steps[-1]
    assert (isinstance(last, LockStep) and last.connector is Fixed.C0X) or (
        isinstance(last, UnlockStep) and last.connector is Fixed.C3X)
    check_run(store, room, res)
    # held on the start site already, at other final joints: one move, no lock
    q_goal = model.rad_from_move(np.array([0, 0, 1, 0, 0, 0], dtype=float))
    mv = plan(store, room, start, WalkGoal((3, 2, 1, 0, 0, -1), fixed=Fixed.C0X, q_rad=q_goal))
    assert mv.found and [s.kind for s in mv.steps] == ["move"]
    assert np.abs(model.wrap_angle(mv.final_q_rad - q_goal)).max() < 1e-9  # type: ignore[operator]
    here = plan(store, room, start, WalkGoal((3, 2, 1, 0, 0, -1)))
    assert here.found and here.steps == () and here.duration_s == 0.0


def test_no_path(store: Store) -> None:
    room = bridge_8x6x4()
    start = WalkStart(Fixed.C0X, (1, 5, 1, 0, 0, -1, 0), np.zeros(6))
    goal = WalkGoal((2, 2, 1, 0, 0, -1))
    res = plan(store, room, start, goal)
    assert res.status is WalkStatus.NO_PATH and not res.found and res.steps == ()
    assert baseline_walk(room, start, goal, store.roadmap("SRS")).status == "no_path"
    # two floors with nothing between them: the relaxed foothold graph proves it at once
    r2 = floor(floor(Room.empty((4, 4, 12)), k=0), k=11)
    far = plan(store, r2, WalkStart(Fixed.C0X, (1, 1, 1, 0, 0, -1, 0), U),
               WalkGoal((1, 1, 10, 0, 0, 1)))
    assert far.status is WalkStatus.NO_PATH and far.footholds_expanded == 0


def test_invalid_start_and_goal(store: Store) -> None:
    room = bridge_8x6x4()
    goal = WalkGoal((6, 2, 1, 0, 0, -1))
    not_site = plan(store, room, WalkStart(Fixed.C0X, (1, 2, 2, 0, 0, -1, 0), U), goal)
    assert not_site.status is WalkStatus.INVALID_START and "start.site" in not_site.reason
    off = plan(store, room, WalkStart(Fixed.C0X, (1, 2, 1, 0, 0, -1, 0),
                                      np.array([0.5, 0, 0, 0, 0, 0])), goal)
    assert off.status is WalkStatus.INVALID_START and "not a milestone" in off.reason
    blocked = plan(store, room, WalkStart(Fixed.C0X, (3, 4, 0, -1, 0, 0, 0), np.zeros(6)),
                   goal)
    assert blocked.status is WalkStatus.INVALID_START and "meets solid" in blocked.reason
    start = WalkStart(Fixed.C0X, (1, 2, 1, 0, 0, -1, 0), U)
    bad_goal = plan(store, room, start, WalkGoal((1, 2, 3, 0, 0, -1)))
    assert bad_goal.status is WalkStatus.INVALID_GOAL and "goal.site" in bad_goal.reason
    q_goal = plan(store, room, start, WalkGoal((6, 2, 1, 0, 0, -1), q_rad=np.full(6, 0.3)))
    assert q_goal.status is WalkStatus.INVALID_GOAL and "goal.q" in q_goal.reason
    with pytest.raises(ValueError, match=r"start\.site"):
        WalkStart(Fixed.C0X, (1, 2, 1, 0, 0, 0, 0), U)
    with pytest.raises(ValueError, match=r"goal\.site"):
        WalkGoal((1, 2, 1, 0, 1, 1))
    with pytest.raises(ValueError, match=r"start\.q"):
        WalkStart(Fixed.C0X, (1, 2, 1, 0, 0, -1, 0), np.zeros(5))


def test_limits_give_limit_reached_never_no_path(store: Store) -> None:
    room = bridge_8x6x4()
    start = WalkStart(Fixed.C0X, (1, 2, 1, 0, 0, -1, 0), U)
    goal = WalkGoal((6, 2, 1, 0, 0, -1))
    few = plan(store, room, start, goal, WalkSettings(max_expansions=2))
    assert few.status is WalkStatus.LIMIT_REACHED and few.footholds_expanded <= 2
    assert "max_expansions=2" in few.reason
    quick = plan(store, room, start, goal, WalkSettings(max_ms=1e-3))
    assert quick.status is WalkStatus.LIMIT_REACHED
    with pytest.raises(ValueError, match="max_ms"):
        WalkSettings(max_ms=0)
    with pytest.raises(ValueError, match="weights"):
        WalkSettings(weights=(0.5,))


def test_weighted_phase_is_not_optimal_but_close(store: Store) -> None:
    room = bridge_8x6x4()
    start = WalkStart(Fixed.C0X, (1, 2, 1, 0, 0, -1, 0), U)
    goal = WalkGoal((6, 2, 1, 0, 0, -1))
    best = plan(store, room, start, goal)
    weighted = plan(store, room, start, goal, WalkSettings(weights=(3.0,)))
    assert weighted.found and not weighted.optimal and best.optimal
    assert best.cost_s <= weighted.cost_s <= 3.0 * best.cost_s + 1e-9
    check_run(store, room, weighted)


def test_heuristic_is_a_lower_bound(store: Store) -> None:
    """On walks of 1 to 3 locks (C0X and C3X held at the start) the planner's cost equals the
    baseline's least cost, and the heuristic at the start never exceeds it."""
    room = wall_5x5x4()
    t = tables(store.roadmap("SRS"))
    cases = [
        (WalkStart(Fixed.C0X, (3, 2, 1, 0, 0, -1, 0), np.zeros(6)), (3, 2, 4, 0, 0, 1)),
        (WalkStart(Fixed.C0X, (3, 2, 4, 0, 0, 1, 0), U), (4, 2, 1, 0, 0, -1)),
        (WalkStart(Fixed.C0X, (4, 2, 1, 0, 0, -1, 0), U), (2, 2, 4, 0, 0, 1)),
        (WalkStart(Fixed.C3X, (3, 2, 1, 0, 0, -1, 1), U[::-1].copy()), (3, 2, 4, 0, 0, 1)),
    ]
    for start, g in cases:
        goal = WalkGoal(g)
        base = baseline_walk(room, start, goal, store.roadmap("SRS"), max_s=600)
        res = plan(store, room, start, goal)
        assert base.status == res.status.value
        if not res.found:
            continue
        assert res.optimal and res.cost_s == pytest.approx(base.cost_s, abs=1e-9)
        fixed = (np.asarray(start.site[:3]) + 0.5 * np.asarray(start.site[3:6])) * BOX
        idx = model.END_CONNECTOR_INDEX if start.fixed is Fixed.C0X else \
            model.ROOT_CONNECTOR_INDEX
        free = connector2world(start.foothold, start.q_rad, "SRS", idx)[0, :3, 3]
        goal_pos = (np.asarray(g[:3]) + 0.5 * np.asarray(g[3:6])) * BOX
        h = walk_heuristic(fixed, free, goal_pos, t.reach, t.min_duration, t.end_speed, True)
        assert h <= base.cost_s + 1e-9


def test_view(store: Store) -> None:
    room = bridge_8x6x4()
    res = plan(store, room, WalkStart(Fixed.C0X, (1, 2, 1, 0, 0, -1, 0), U),
               WalkGoal((6, 2, 1, 0, 0, -1)))
    v = walk_view(res, "move")
    assert v["status"] == "found" and v["verified"] and v["program"] == res.program
    moves = [s for s in v["steps"] if s["kind"] == "move"]
    assert moves[0]["path"][0] == [0, 0, 1, 1, 0, 0]
    for a, b in itertools.pairwise(moves):
        assert a["path"][-1] == b["path"][0]  # joints unchanged by lock and unlock
    assert {s["kind"] for s in v["steps"]} == {"move", "lock", "unlock"}
    r = walk_view(res, "rad")
    assert r["steps"][0]["path"][0] == pytest.approx(U.tolist())
    assert math.isclose(v["duration_s"], res.duration_s)
    with pytest.raises(ValueError, match="units"):
        walk_view(res, "deg")
