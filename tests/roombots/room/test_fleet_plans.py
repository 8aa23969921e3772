"""Bounded walk requests (:mod:`roombots.room.fleet_plans`, ``FleetSettings.request_ms``): a
walk the first search cannot decide within a request's time is ``planning`` and goes on at
the next request with the same inputs, to the answer an unbounded request gives; a decided
query answers the same inputs again; robots waiting to move count as moving (waited for, not
planned around)."""

from __future__ import annotations

import numpy as np
import pytest

from db.store import Store, open_store
from roombots import model
from roombots.room.builders import preset
from roombots.room.fleet import FleetReservation as Reservation
from roombots.room.fleet import FleetRobot as Robot
from roombots.room.fleet import FleetSettings, propose, robot_boxes
from roombots.room.fleet_plans import FleetPlans
from roombots.room.reservations import box_keys
from roombots.room.walk import WalkGoal, WalkSettings, WalkStart

from .test_fleet_detour import GOAL, ROOM, START, _blocker
from .test_walk import full_srs_db

WALK = WalkSettings(max_ms=1e9, max_expansions=20_000)
"""Bounded by states, not time: a sliced query decides as one query."""


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> Store:
    return open_store(full_srs_db(tmp_path_factory))


def _me(room_shape: tuple[int, int, int], start: WalkStart = START) -> Robot:
    return Robot(1, "SRS", start.fixed.value, start.site,
                 tuple(np.rint(model.move_from_rad(start.q_rad)).tolist()),
                 frozenset(box_keys(robot_boxes(start.fixed, start.site,
                                                np.rint(model.move_from_rad(start.q_rad)),
                                                "SRS"), room_shape)))


def test_planning_goes_on_to_the_unbounded_answer(store: Store) -> None:
    """Slices of 0.05 ms: the first requests answer ``planning`` (nothing reserved, when to
    ask again, why), the query goes on with each, and the answer is the unbounded one; the
    same request once more is served by the decided query."""
    rm, room = store.roadmap("SRS"), preset(ROOM)
    me = _me(room.shape)
    far = WalkGoal((6, 6, 1, 0, 0, -1))
    ref = propose(room, me, [me], [], [], far, rm, FleetSettings(walk=WALK),
                  store.cloud_settings)
    assert ref.status == "found" and len(ref.steps) > 3
    plans = FleetPlans()
    bounded = FleetSettings(walk=WALK, request_ms=0.01, min_slice_ms=0.05,
                            retry_after_ms=20.0)
    answers = []
    for _ in range(5_000):
        p = propose(room, me, [me], [], [], far, rm, bounded, store.cloud_settings, plans)
        answers.append(p)
        if p.status != "planning":
            break
    assert len(answers) > 2 and answers[-1].status == "found"
    for p in answers[:-1]:
        assert p.status == "planning" and p.steps == () and p.waiting_for == ()
        assert p.extra["retry_after_ms"] == 20.0 and "ask again" in p.reason
    slices = [p.extra["slices"] for p in answers]
    assert slices == list(range(1, len(answers) + 1))  # one kept query, one slice each
    assert answers[-1].steps == ref.steps
    assert plans.created == 1 and plans.reused == len(answers) - 1
    again = propose(room, me, [me], [], [], far, rm, bounded, store.cloud_settings, plans)
    assert again.status == "found" and again.steps == ref.steps
    assert plans.created == 1
    # Other inputs (another goal): another query.
    propose(room, me, [me], [], [], GOAL, rm, bounded, store.cloud_settings, plans)
    assert plans.created == 2


def test_unbounded_without_plans(store: Store) -> None:
    """``request_ms`` without a :class:`FleetPlans` to keep queries in: planned to the end."""
    rm, room = store.roadmap("SRS"), preset(ROOM)
    me = _me(room.shape)
    p = propose(room, me, [me], [], [], GOAL, rm,
                FleetSettings(walk=WALK, request_ms=0.01, min_slice_ms=0.05),
                store.cloud_settings)
    assert p.status == "found"


def test_a_waiting_robot_is_waited_for_an_idle_one_planned_around(store: Store) -> None:
    """A robot in the way that waits to move (state ``waiting``, nothing reserved) is a
    moving robot: ``wait`` for it when no detour is allowed; the same robot idle is planned
    around in the first search."""
    rm, room = store.roadmap("SRS"), preset(ROOM)
    me = _me(room.shape)
    other, _, _ = _blocker(store)
    no_detour = FleetSettings(walk=WALK, detour_s=0.0)
    waiting = Robot(other.id, other.connection, other.fixed, other.site, other.q,
                    other.boxes, "waiting")
    p = propose(room, me, [me, waiting], [], [], GOAL, rm, no_detour, store.cloud_settings)
    assert p.status == "wait" and p.waiting_for == (other.id,), p.reason
    idle = propose(room, me, [me, other], [], [], GOAL, rm, no_detour, store.cloud_settings)
    assert idle.status == "found" and idle.extra["plans"] == 1
    assert not set().union(*(set(s["boxes"]) for s in idle.steps)) & other.boxes
    # Moving (holding a reservation): waited for as before.
    moving = propose(room, me, [me, other], [Reservation(other.id, other.boxes)], [], GOAL,
                     rm, no_detour, store.cloud_settings)
    assert moving.status == "wait" and moving.waiting_for == (other.id,)


@pytest.mark.parametrize("field,value", [("request_ms", 0), ("request_ms", -1.0),
                                         ("request_ms", float("nan")),
                                         ("min_slice_ms", 0.0), ("retry_after_ms", -1.0)])
def test_settings_errors(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=f"{field}: expected"):
        FleetSettings(**{field: value})  # type: ignore[arg-type]


def test_plans_size_error() -> None:
    with pytest.raises(ValueError, match="size: expected an integer >= 1"):
        FleetPlans(0)


def test_plans_are_kept_per_room_object(store: Store) -> None:
    """A kept query serves only the very room object it was made in (a room changed and
    parsed again is another query)."""
    rm = store.roadmap("SRS")
    room_a, room_b = preset(ROOM), preset(ROOM)
    me = _me(room_a.shape)
    plans = FleetPlans()
    s = FleetSettings(walk=WALK, request_ms=1e6)
    propose(room_a, me, [me], [], [], GOAL, rm, s, store.cloud_settings, plans)
    propose(room_b, me, [me], [], [], GOAL, rm, s, store.cloud_settings, plans)
    assert plans.created == 2 and plans.reused == 0


def test_a_kept_walk_serves_while_what_parked_since_is_off_it(store: Store) -> None:
    """The first search is kept by robot, start and goal: a robot that parks off the walk
    found leaves the answer as it was (no new search); one that parks on it makes a new
    search around it."""
    rm, room = store.roadmap("SRS"), preset(ROOM)
    me = _me(room.shape)
    plans = FleetPlans()
    s = FleetSettings(walk=WALK, request_ms=1e6)
    first = propose(room, me, [me], [], [], GOAL, rm, s, store.cloud_settings, plans)
    assert first.status == "found" and plans.created == 1
    far = [v for v in room.sites().tolist() if v[2:] == [1, 0, 0, -1] and v[0] >= 6
           and v[1] >= 6]
    site = (*far[0], 0)
    off = Robot(3, "SRS", "C0X", site, (0.0,) * 6,
                frozenset(box_keys(robot_boxes("C0X", site, [0] * 6, "SRS"), room.shape)))
    swept = set().union(*(set(st["boxes"]) for st in first.steps))
    assert not off.boxes & swept
    again = propose(room, me, [me, off], [], [], GOAL, rm, s, store.cloud_settings, plans)
    assert again.steps == first.steps and plans.created == 1
    other, _, _ = _blocker(store)  # idle, on the walk
    around = propose(room, me, [me, other], [], [], GOAL, rm, s, store.cloud_settings, plans)
    assert around.status == "found" and plans.created == 2
    assert not set().union(*(set(st["boxes"]) for st in around.steps)) & other.boxes


def test_the_detour_search_goes_on_over_requests(store: Store) -> None:
    """A moving robot on the walk and a detour allowed: bounded to slices of 0.05 ms the
    detour search goes on over the requests (``planning``) to the walk an unbounded request
    finds around it; with no detour allowed, ``wait`` for it."""
    rm, room = store.roadmap("SRS"), preset(ROOM)
    me = _me(room.shape)
    other, _, _ = _blocker(store)
    moving = [Reservation(other.id, other.boxes)]
    free = FleetSettings(walk=WALK, detour_s=1e6, detour_ms=1e6)
    ref = propose(room, me, [me, other], moving, [], GOAL, rm, free, store.cloud_settings)
    assert ref.status == "found" and ref.extra["plans"] == 2
    bounded = FleetSettings(walk=WALK, detour_s=1e6, detour_ms=1e6, request_ms=0.01,
                            min_slice_ms=0.05)
    plans = FleetPlans()
    answers = []
    for _ in range(5_000):
        p = propose(room, me, [me, other], moving, [], GOAL, rm, bounded,
                    store.cloud_settings, plans)
        answers.append(p.status)
        if p.status != "planning":
            break
    assert answers[-1] == "found" and "planning" in answers and p.steps == ref.steps
    assert not set().union(*(set(st["boxes"]) for st in p.steps)) & other.boxes
    assert len(plans) == 1  # the detour query is dropped once decided; the first is kept
    no_detour = FleetSettings(walk=WALK, detour_s=0.0, request_ms=0.01, min_slice_ms=0.05)
    plans = FleetPlans()
    for _ in range(5_000):
        p = propose(room, me, [me, other], moving, [], GOAL, rm, no_detour,
                    store.cloud_settings, plans)
        if p.status != "planning":
            break
    assert p.status == "wait" and p.waiting_for == (other.id,), p.reason
