"""The plate relay's planner (roombots.room.relay): the chain of 3 metamodules, each step's
cloud recomputed independently and free, and every outcome (wait, no_chain: too few robots,
gap, collision, invalid) on real rooms."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from roombots import model
from roombots.clouds.api import Attachment, compute_clouds
from roombots.programs.plates import PLATE_SIDE, PLATE_THICKNESS
from roombots.room.builders import add_block, floor
from roombots.room.fleet import FleetReservation, FleetRobot, robot_boxes
from roombots.room.footholds import site_placement
from roombots.room.relay import (
    DEFAULT_VARIANTS,
    check_spot,
    leg_template,
    plan_relay,
    relay_view,
    spot_boxes,
    spot_from_boxes,
)
from roombots.room.reservations import box_keys, boxes_of_keys
from roombots.room.room import Room

ROOM = floor(Room.empty((14, 13, 6)))
STANDS = [(4, 3, 0), (4, 8, 1), (9, 8, 2)]
START = (6.0, 3.0, 1.0)
TO = (9.0, 5.5, 1.0)
PLATE = 7


Bot = FleetRobot
Res = FleetReservation


def bot(rid: int, i: int, j: int, roll: int, room: Room = ROOM) -> Bot:
    site = (i, j, 1, 0, 0, -1, roll)
    return Bot(rid, "SRS", "C0X", site, (0.0,) * 6,
               frozenset(box_keys(robot_boxes("C0X", site, [0] * 6, "SRS"), room.shape)))


ROBOTS = [bot(n + 1, i, j, r) for n, (i, j, r) in enumerate(STANDS)]


def plates(room: Room = ROOM) -> dict[int, frozenset[int]]:
    return {PLATE: frozenset(box_keys(spot_boxes(START, room), room.shape))}


def test_three_metamodules_relay_and_every_cloud_is_exact_and_free() -> None:
    plan = plan_relay(ROOM, ROBOTS, [], plates(), PLATE, START, TO)
    assert plan.status == "planned", plan.reason
    assert plan.chain == (1, 2, 3)
    assert plan.legs[0].pick == START and plan.legs[-1].put == TO
    for a, b in zip(plan.legs, plan.legs[1:], strict=False):
        assert a.put == b.pick  # each one puts it down where the next picks it up
    t = PLATE_THICKNESS
    held = (Attachment(model.END_CONNECTOR_INDEX, (t / 2, PLATE_SIDE / 2, PLATE_SIDE / 2),
                       (t / 2, 0.0, 0.0)),)
    others = {r.id: r.boxes for r in ROBOTS}
    for leg in plan.legs:
        me = next(r for r in ROBOTS if r.id == leg.robot)
        place = site_placement(me.site)
        holding = False
        kinds = [st["kind"] for st in leg.steps]
        assert kinds.count("grab") == 1 and kinds.count("release") == 1
        assert kinds.index("grab") < kinds.index("release")
        for st in leg.steps:
            if st["kind"] == "grab":
                holding = True
                assert st["plate"]["state"] == "carried"
                continue
            if st["kind"] == "release":
                holding = False
                assert st["plate"]["pose"] == {"at": list(leg.put), "roll": 0}
                assert set(st["plate"]["boxes"]) == box_keys(spot_boxes(leg.put, ROOM),
                                                              ROOM.shape)
                continue
            q0, q1 = (model.rad_from_move(np.asarray(p, dtype=float)) for p in st["path"])
            (cloud,) = compute_clouds(q0[None], q1[None], "SRS",
                                      attachments=held if holding else ())
            room_boxes = place.apply(cloud.boxes)
            assert {tuple(b) for b in room_boxes.tolist()} == {tuple(b) for b in st["cloud"]}
            assert set(st["boxes"]) == box_keys(room_boxes, ROOM.shape)
            assert ROOM.contains(room_boxes).all() and not ROOM.is_solid(room_boxes).any()
            for rid, keys in others.items():
                if rid != leg.robot:
                    assert not keys & set(st["boxes"]), (leg.robot, rid)
        assert leg.steps[-1]["after"]["q"] == [0.0] * 6  # home again
    view = relay_view(plan)
    assert view["status"] == "planned" and view["chain"] == [1, 2, 3]
    assert all("after" not in s and "boxes" not in s for s in view["legs"][0]["steps"])


def test_forced_chain_and_too_few_robots() -> None:
    plan = plan_relay(ROOM, ROBOTS, [], plates(), PLATE, START, TO, forced=[1, 2, 3])
    assert plan.status == "planned" and plan.chain == (1, 2, 3)
    two = plan_relay(ROOM, ROBOTS, [], plates(), PLATE, START, TO, forced=[1, 2])
    assert two.status == "no_chain" and two.why in ("gap", "too_few_robots")
    wrong = plan_relay(ROOM, ROBOTS, [], plates(), PLATE, START, TO, forced=[2, 1, 3])
    assert wrong.status == "no_chain"
    far = plan_relay(ROOM, ROBOTS[:1], [], plates(), PLATE, START, (6.0, 11.0, 1.0))
    assert far.status == "no_chain" and far.why == "too_few_robots", far.reason
    assert "need at least" in far.reason
    none = plan_relay(ROOM, [], [], plates(), PLATE, START, TO)
    assert none.status == "no_chain" and none.why == "too_few_robots"
    bent = replace(ROBOTS[1], q=(0.0, 0.0, 1.0, 1.0, 0.0, 0.0))
    bad = plan_relay(ROOM, [ROBOTS[0], bent, ROBOTS[2]], [], plates(), PLATE, START, TO,
                     forced=[1, 2, 3])
    assert bad.status == "no_chain" and bad.why == "invalid" and "not at home" in bad.reason


def test_gap_names_the_nearest_spot() -> None:
    moved = [ROBOTS[0], ROBOTS[1], bot(3, 10, 9, 2)]  # the third one a box too far
    plan = plan_relay(ROOM, moved, [], plates(), PLATE, START, TO)
    assert plan.status == "no_chain" and plan.why == "gap", plan.reason
    assert "[6.5, 8.0, 1.0]" in plan.reason


def test_collision_with_furniture_and_with_a_parked_robot() -> None:
    # A block in the way of the second leg's carry: a chain exists but it meets the room.
    tpl = leg_template(DEFAULT_VARIANTS[1])
    place = site_placement(ROBOTS[1].site)
    swept = {tuple(b) for st in tpl.steps for b in place.apply(st.cloud).tolist()}
    mine = {tuple(b) for b in boxes_of_keys(ROBOTS[1].boxes, ROOM.shape).tolist()}
    plate_keys = {tuple(b) for b in spot_boxes((4.0, 5.5, 1.0), ROOM).tolist()}
    high = sorted(b for b in swept - mine - plate_keys if b[2] >= 3)
    assert high
    room = add_block(ROOM, high[0], high[0], False)
    plan = plan_relay(room, ROBOTS, [], plates(room), PLATE, START, TO)
    assert plan.status == "no_chain" and plan.why == "collision", plan.reason
    assert "solid box" in plan.reason
    # A fourth robot parked in the first leg's way.
    tpl0 = leg_template(DEFAULT_VARIANTS[0])
    p0 = site_placement(ROBOTS[0].site)
    reach = {tuple(b) for st in tpl0.steps for b in p0.apply(st.cloud).tolist()}
    taken = {tuple(b) for r in ROBOTS for b in boxes_of_keys(r.boxes, ROOM.shape).tolist()}
    taken |= {tuple(b) for b in spot_boxes(START, ROOM).tolist()}
    column = sorted((i, j) for i, j, k in reach if k == 1 and all(
        (i, j, z) not in taken for z in range(1, 5)))
    parked = bot(4, *column[0], 0)
    assert {tuple(b) for b in boxes_of_keys(parked.boxes, ROOM.shape).tolist()} & reach
    plan = plan_relay(ROOM, [*ROBOTS, parked], [], plates(), PLATE, START, TO)
    assert plan.status == "no_chain" and plan.why == "collision" and "robot 4" in plan.reason


def test_wait_for_another_robots_reservation() -> None:
    tpl = leg_template(DEFAULT_VARIANTS[0])
    p0 = site_placement(ROBOTS[0].site)
    swept = box_keys(np.concatenate([p0.apply(st.cloud) for st in tpl.steps]), ROOM.shape)
    res = [Res(9, frozenset(sorted(swept - ROBOTS[0].boxes)[:3]))]
    plan = plan_relay(ROOM, ROBOTS, res, plates(), PLATE, START, TO)
    assert plan.status == "wait" and plan.waiting_for == (9,), plan.reason


def test_target_checks() -> None:
    plan = plan_relay(ROOM, ROBOTS, [], plates(), PLATE, START, (20.0, 1.0, 1.0))
    assert plan.status == "no_chain" and plan.why == "invalid"
    plan = plan_relay(ROOM, ROBOTS, [], plates(), PLATE, START, (6.0, 6.0, 3.0))
    assert plan.why == "invalid" and "nothing to lie on" in plan.reason
    other = {**plates(), 8: frozenset(box_keys(spot_boxes(TO, ROOM), ROOM.shape))}
    plan = plan_relay(ROOM, ROBOTS, [], other, PLATE, START, TO)
    assert plan.why == "collision" and "plate 8" in plan.reason
    same = plan_relay(ROOM, ROBOTS, [], plates(), PLATE, START, START)
    assert same.status == "planned" and same.legs == ()


def test_spots() -> None:
    for spot in [(6.0, 3.0, 1.0), (4.0, 5.5, 1.0), (6.5, 8.0, 1.0)]:
        assert spot_from_boxes(spot_boxes(spot, ROOM)) == spot
    with pytest.raises(ValueError, match="flat plate"):
        spot_from_boxes([[1, 1, 1], [1, 1, 2]])
    with pytest.raises(ValueError, match="lying plate"):
        spot_from_boxes(np.zeros((0, 3)))
    assert check_spot([9, 5.5, 1]) == (9.0, 5.5, 1.0)
    for bad in ([1, 2], [1.25, 2, 1], [1, 2, 1.5], ["a", 1, 1], [True, 1, 1]):
        with pytest.raises(ValueError, match=r"to\.at"):
            check_spot(bad)


def test_turning_robots_relay_the_plate_1_65_m(tmp_path_factory: pytest.TempPathFactory
                                               ) -> None:
    """With the SRS roadmap each metamodule turns on its site between two hand-overs (a
    walk): 3 metamodules 5 boxes apart carry the plate 15 boxes along y, straight."""
    from db.store import open_store
    from tests.roombots.room.test_walk import full_srs_db

    store = open_store(full_srs_db(tmp_path_factory))
    room = floor(Room.empty((10, 20, 6)))
    robots = [bot(1, 4, 4, 1, room), bot(2, 4, 9, 1, room), bot(3, 4, 14, 1, room)]
    start, to = (4.0, 1.5, 1.0), (4.0, 16.5, 1.0)
    keys = frozenset(box_keys(spot_boxes(start, room), room.shape))
    plan = plan_relay(room, robots, [], {PLATE: keys}, PLATE, start, to,
                      roadmap=store.roadmap("SRS"), cloud_settings=store.cloud_settings)
    assert plan.status == "planned", plan.reason
    assert plan.chain == (1, 1, 2, 2, 3, 3)
    assert [leg.turn_steps > 0 for leg in plan.legs] == [False, True] * 3
    assert [leg.roll for leg in plan.legs] == [1, 0] * 3
    assert math.dist(start, to) * 0.11 >= 1.5
    others = {r.id: r.boxes for r in robots}
    for leg in plan.legs[1::2]:
        walk = leg.steps[:leg.turn_steps]
        assert walk[-1]["after"]["site"][6] == leg.roll  # turned, on its own box
        assert walk[-1]["after"]["site"][:6] == list(robots[leg.robot - 1].site[:6])
        lying = box_keys(spot_boxes(leg.pick, room), room.shape)
        for st in walk:
            cloud = np.asarray(st.get("cloud", []), dtype=np.int64).reshape(-1, 3)
            assert room.contains(cloud).all() and not room.is_solid(cloud).any()
            assert not set(st["boxes"]) & lying  # the plate it is about to pick up
            for rid, k in others.items():
                if rid != leg.robot:
                    assert not k & set(st["boxes"])
    store.close()
    # Without the roadmap there is no turn, and no chain reaches that far.
    flat = plan_relay(room, robots, [], {PLATE: keys}, PLATE, start, to)
    assert flat.status == "no_chain", flat.reason
