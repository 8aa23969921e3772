"""The walk planner's cost bound (``WalkSettings.max_cost_s``: ``cost_limit``, never
``no_path``) and the fleet's two searches built on it (:func:`roombots.room.fleet.propose`):
a walk that misses every moving robot is granted from the first search, a cheap detour around
them is taken, a costly one is not (``wait`` for the robots the walk meets), and a robot that
holds no reservation is planned around (never waited for)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from db.store import Store, open_store
from roombots import model
from roombots.room.builders import preset
from roombots.room.fleet import FleetReservation as Reservation
from roombots.room.fleet import FleetRobot as Robot
from roombots.room.fleet import FleetSettings, propose, robot_boxes, with_solid
from roombots.room.footholds import Fixed
from roombots.room.reservations import box_keys
from roombots.room.walk import (
    MoveStep,
    WalkGoal,
    WalkSettings,
    WalkStart,
    WalkStatus,
    plan_walk,
)

from .test_walk import full_srs_db

OPTIMAL = WalkSettings(weights=(1.0,), phase_expansions=(), max_ms=1e9)
"""Plain A*: the least cost, so that "cheaper than the least cost" has no answer."""


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> Store:
    return open_store(full_srs_db(tmp_path_factory))


ROOM = "furniture-8x8x4"
START = WalkStart(Fixed.C0X, (1, 1, 1, 0, 0, -1, 0), model.rad_from_move([0, 0, 0, 0, 0, 0]))
GOAL = WalkGoal((5, 1, 1, 0, 0, -1))


def _swept(steps: object) -> set[int]:
    out: set[int] = set()
    for st in steps:  # type: ignore[attr-defined]
        if isinstance(st, MoveStep):
            out |= set(box_keys(st.cloud, preset(ROOM).shape))
    return out


def test_cost_limit_below_the_least_cost_and_found_above(store: Store) -> None:
    rm, room = store.roadmap("SRS"), preset(ROOM)
    best = plan_walk(room, START, GOAL, rm, OPTIMAL, store.cloud_settings)
    assert best.found and best.optimal
    c = best.cost_s
    at = plan_walk(room, START, GOAL, rm, replace(OPTIMAL, max_cost_s=c),
                   store.cloud_settings)
    assert at.status == WalkStatus.COST_LIMIT and "max_cost_s" in at.reason
    assert not at.steps and at.footholds_expanded >= 1
    above = plan_walk(room, START, GOAL, rm, replace(OPTIMAL, max_cost_s=c + 1e-6),
                      store.cloud_settings)
    assert above.found and math.isclose(above.cost_s, c)
    assert [type(s) for s in above.steps] == [type(s) for s in best.steps]
    low = plan_walk(room, START, GOAL, rm, replace(OPTIMAL, max_cost_s=0.5),
                    store.cloud_settings)  # under the start's own lower bound: no search
    assert low.status == WalkStatus.COST_LIMIT and low.footholds_expanded == 0
    # the weighted phases stay under the bound too
    fast = plan_walk(room, START, GOAL, rm, WalkSettings(max_cost_s=c * 1.5),
                     store.cloud_settings)
    assert fast.found and fast.cost_s < c * 1.5
    with pytest.raises(ValueError, match="max_cost_s: expected a number > 0"):
        WalkSettings(max_cost_s=0.0)
    with pytest.raises(ValueError, match="max_cost_s"):
        WalkSettings(max_cost_s=float("nan"))
    with pytest.raises(ValueError, match="detour_s: expected a finite number >= 0"):
        FleetSettings(detour_s=-1.0)


def _blocker(store: Store) -> tuple[Robot, set[int], float]:
    """A robot standing on the floor in the middle of the least-cost walk of START -> GOAL
    (its four element boxes among the walk's boxes), the walk's boxes, and its cost."""
    rm, room = store.roadmap("SRS"), preset(ROOM)
    best = plan_walk(room, START, GOAL, rm, OPTIMAL, store.cloud_settings)
    swept = _swept(best.steps)
    start_boxes = set(box_keys(robot_boxes("C0X", START.site, [0] * 6, "SRS"), room.shape))
    for i in range(room.shape[0]):
        for j in range(room.shape[1]):
            site = (i, j, 1, 0, 0, -1, 0)
            if not room.is_site(site) or (i, j) in ((1, 1), (5, 1)):
                continue
            keys = set(box_keys(robot_boxes("C0X", site, [0] * 6, "SRS"), room.shape))
            if keys & swept and not keys & start_boxes:
                return Robot(2, "SRS", "C0X", site, (0.0,) * 6, frozenset(keys)), swept, \
                    best.cost_s
    raise AssertionError("no floor site in the way of the walk")


def test_propose_detour_or_wait(store: Store) -> None:
    rm, room = store.roadmap("SRS"), preset(ROOM)
    me = Robot(1, "SRS", "C0X", START.site,
               tuple(np.rint(model.move_from_rad(START.q_rad)).tolist()),
               frozenset(box_keys(robot_boxes("C0X", START.site, [0] * 6, "SRS"),
                                  room.shape)))
    other, swept, cost = _blocker(store)
    moving = [Reservation(other.id, other.boxes)]
    # Nobody in the way: one search, the walk of the room.
    alone = propose(room, me, [me], [], [], GOAL, rm, FleetSettings(walk=OPTIMAL),
                    store.cloud_settings)
    assert alone.status == "found" and alone.extra["plans"] == 1
    # A moving robot on that walk, no detour allowed: wait for it.
    no_detour = FleetSettings(walk=OPTIMAL, detour_s=0.0)
    p = propose(room, me, [me, other], moving, [], GOAL, rm, no_detour, store.cloud_settings)
    assert p.status == "wait" and p.waiting_for == (other.id,), p.reason
    assert p.extra["plans"] == 2 and "moving robots [2]" in p.reason
    # Any detour allowed: a walk around it, the least cost with it solid.
    around = propose(room, me, [me, other], moving, [], GOAL, rm,
                     FleetSettings(walk=OPTIMAL, detour_s=1e6), store.cloud_settings)
    ref = plan_walk(with_solid(room, other.boxes), START, GOAL, rm, OPTIMAL,
                    store.cloud_settings)
    assert ref.found and ref.cost_s >= cost
    assert around.status == "found" and around.extra["plans"] == 2
    got = set().union(*(set(s["boxes"]) for s in around.steps))
    assert not got & other.boxes
    assert math.isclose(around.extra["duration_s"], ref.duration_s)
    # The same robot holding no reservation (parked): planned around in the first search.
    parked = propose(room, me, [me, other], [], [], GOAL, rm, no_detour,
                     store.cloud_settings)
    assert parked.status == "found" and parked.extra["plans"] == 1
    assert math.isclose(parked.extra["duration_s"], ref.duration_s)
    # A moving robot off the walk: granted from the first search.
    far = [s for s in room.sites().tolist()
           if s[2:] == [1, 0, 0, -1] and s[0] >= 6 and s[1] >= 6]
    assert far
    site = (*far[0], 0)
    keys = frozenset(box_keys(robot_boxes("C0X", site, [0] * 6, "SRS"), room.shape))
    assert not keys & swept
    off = Robot(3, "SRS", "C0X", site, (0.0,) * 6, keys)
    p = propose(room, me, [me, off], [Reservation(3, keys)], [], GOAL, rm, no_detour,
                store.cloud_settings)
    assert p.status == "found" and p.extra["plans"] == 1
