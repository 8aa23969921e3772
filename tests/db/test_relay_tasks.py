"""Relay tasks in a real world database (db/relay.py): a leg's grant is refused (``wait``)
while another robot's reservation holds its boxes and granted once it is released; a leg in
progress is ``running``; the task and the plate's pose survive reopening the file."""

from __future__ import annotations

from pathlib import Path

import pytest

from db import relay as tasks
from db.world import Conflict, NotFound, Proposal, World
from roombots.room.builders import floor
from roombots.room.fleet import robot_boxes
from roombots.room.relay import leg_boxes, plan_relay, spot_boxes
from roombots.room.reservations import box_keys, replay_events
from roombots.room.room import Room

ROOM = floor(Room.empty((14, 13, 6)))
STANDS = [(4, 3, 0), (4, 8, 1), (9, 8, 2)]


def setup(world: World) -> tuple[list[int], int, int]:
    world.put_room("lab", ROOM.to_json(bits=True))
    ids = []
    for n, (i, j, roll) in enumerate([*STANDS, (12, 1, 0)]):
        site = (i, j, 1, 0, 0, -1, roll)
        boxes = box_keys(robot_boxes("C0X", site, [0] * 6, "SRS"), ROOM.shape)
        ids.append(world.add_robot("lab", f"m{n}", "SRS", "C0X", site, [0.0] * 6, boxes)[0])
    plate = world.add_plate("lab", "p", frozenset(box_keys(spot_boxes((6, 3, 1), ROOM),
                                                           ROOM.shape)))
    snap = world.snapshot("lab")
    plan = plan_relay(ROOM, snap.robots[:3], [], snap.lying_plates(), plate, (6.0, 3.0, 1.0),
                      (9.0, 5.5, 1.0))
    assert plan.status == "planned", plan.reason
    legs = [{"robot": leg.robot, "pick": list(leg.pick), "put": list(leg.put),
             "steps": list(leg.steps)} for leg in plan.legs]
    return ids, plate, tasks.create_task(world, "lab", plate, {"at": [9, 5.5, 1]}, legs)


def test_wait_running_and_reopen(tmp_path: Path) -> None:
    path = tmp_path / "world.sqlite"
    world = World(path, lease_s=600)
    ids, plate, task = setup(world)
    view = tasks.task_view(world, "lab", task)
    with world._read() as c:
        steps0 = tasks._task(c, "lab", task)["legs"][0]["steps"]
    # The fourth robot reserves (a real grant) boxes of the first leg.
    intruder = ids[3]
    snap = world.snapshot("lab")
    me = snap.robot(intruder)
    taken = sorted(leg_boxes(steps0) - set(snap.robot(ids[0]).boxes)
                   - set(snap.lying_plates()[plate]))[:2]
    step = {"boxes": taken, "after": {"fixed": me.fixed, "site": list(me.site),
                                       "q": list(me.q), "boxes": sorted(me.boxes)}}
    ans = world.request_walk("lab", intruder, {"site": list(me.site)},
                             lambda s, r: Proposal("found", (step,)))
    assert ans.status == "found"
    blocked = tasks.advance(world, "lab", task)
    assert blocked["status"] == "wait" and blocked["waiting_for"] == [intruder], blocked
    world.progress("lab", intruder, 0, "done")  # released
    granted = tasks.advance(world, "lab", task)
    assert granted["status"] == "granted" and granted["robot"] == ids[0]
    assert tasks.advance(world, "lab", task)["status"] == "running"
    for i, st in enumerate(steps0):
        world.progress("lab", ids[0], i, "done")
        if st["kind"] == "release":
            break
    world.close()
    # Reopened (a restart): the task, the plate's state and pose are what they were.
    world = World(path, lease_s=600)
    assert tasks.task_view(world, "lab", task) == {**view, "plans": [granted["plan"], None,
                                                                       None]}
    pose, state, boxes = tasks.plate_pose(world, "lab", plate)
    assert state == "lying" and pose == {"at": [4.0, 5.5, 1.0], "roll": 0}
    assert boxes == frozenset(box_keys(spot_boxes((4.0, 5.5, 1.0), ROOM), ROOM.shape))
    assert tasks.advance(world, "lab", task)["status"] == "running"  # steps left
    with pytest.raises(Conflict, match="already being relayed"):
        tasks.create_task(world, "lab", plate, {"at": [9, 5.5, 1]}, [])
    with pytest.raises(NotFound):
        tasks.advance(world, "lab", 999)
    with pytest.raises(NotFound):
        tasks.plate_pose(world, "lab", 999)
    assert replay_events(world.all_events()) == []
    world.close()
