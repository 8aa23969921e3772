"""Relay tasks in a real world database (db/relay.py): a leg's grant is refused (``wait``)
while another robot's reservation holds its boxes and granted by the progress report that
releases it; a leg in progress is ``running``; the task and the plate's pose survive
reopening the file; a relay runs to the end on progress reports alone; a failed step and an
admin cancel end the task cleanly."""

from __future__ import annotations

from pathlib import Path
from typing import Any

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
    world.progress("lab", intruder, 0, "done")  # released: the waiting leg is granted now
    plan0 = tasks.task_view(world, "lab", task)["plans"][0]
    assert plan0 is not None
    granted = {"plan": plan0}
    again = tasks.advance(world, "lab", task)  # advance stays a retry: the leg runs
    assert again["status"] == "running" and again["robot"] == ids[0] and again["plan"] == plan0
    relay_ev = [e["data"] for e in world.all_events() if e["kind"] == "relay"]
    assert [e["state"] for e in relay_ev] == ["running", "wait", "granted"]
    assert relay_ev[1]["waiting_for"] == [intruder] and relay_ev[2]["auto"] is True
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


def _legs(world: World, task: int) -> list[dict[str, Any]]:
    with world._read() as c:
        legs: list[dict[str, Any]] = tasks._task(c, "lab", task)["legs"]
    return legs


def _plate(world: World, plate: int) -> tuple[str, int | None]:
    with world._read() as c:
        row = c.execute("SELECT state, carrier FROM plates WHERE id=?", (plate,)).fetchone()
    return row[0], row[1]


def test_runs_to_the_end_on_progress_alone(tmp_path: Path) -> None:
    """No advance after the start: each leg's last step done grants the next in the same
    transaction, the last one ends the task; the plate lies at the target, unclaimed."""
    world = World(tmp_path / "world.sqlite", lease_s=600)
    _, plate, task = setup(world)
    assert tasks.advance(world, "lab", task)["status"] == "granted"  # the route's start
    legs = _legs(world, task)
    for k, leg in enumerate(legs):
        view = tasks.task_view(world, "lab", task)
        assert view["state"] == "running" and view["leg"] == k and view["plans"][k] is not None
        assert world.snapshot("lab").robot(leg["robot"]).state == "moving"
        for i in range(len(leg["steps"])):
            world.progress("lab", leg["robot"], i, "done")
    view = tasks.task_view(world, "lab", task)
    assert view["state"] == "done" and None not in view["plans"]
    assert _plate(world, plate) == ("lying", None)
    pose, state, boxes = tasks.plate_pose(world, "lab", plate)
    assert pose == {"at": [9.0, 5.5, 1.0], "roll": 0} and state == "lying"
    assert boxes == frozenset(box_keys(spot_boxes((9.0, 5.5, 1.0), ROOM), ROOM.shape))
    assert world.snapshot("lab").reservations == ()
    ev = [e["data"] for e in world.all_events() if e["kind"] == "relay"]
    assert [e["state"] for e in ev] == ["running"] + ["granted"] * len(legs) + ["done"]
    assert [e["auto"] for e in ev[1:-1]] == [False] + [True] * (len(legs) - 1)
    assert tasks.advance(world, "lab", task)["status"] == "done"
    assert replay_events(world.all_events()) == []
    world.close()


def test_failed_step_with_the_plate_held(tmp_path: Path) -> None:
    """A leg's step reported failed after the grab: the task fails, the plate stays carried
    by that robot (and the event says so), its reservation stays (failed) with every box it
    held; no further leg is granted; reporting where it is releases it (the walk's rule)."""
    world = World(tmp_path / "world.sqlite", lease_s=600)
    ids, plate, task = setup(world)
    tasks.advance(world, "lab", task)
    steps = _legs(world, task)[0]["steps"]
    grab = [s["kind"] for s in steps].index("grab")
    for i in range(grab + 1):
        world.progress("lab", ids[0], i, "done")
    before = {v.id: v.boxes for v in world.snapshot("lab").reservations}
    out = world.progress("lab", ids[0], grab + 1, "failed")
    assert out["state"] == "failed"
    view = tasks.task_view(world, "lab", task)
    assert view["state"] == "failed" and view["plans"][1:] == [None, None]
    assert _plate(world, plate) == ("carried", ids[0])
    snap = world.snapshot("lab")
    assert {v.id: v.boxes for v in snap.reservations} == before
    assert [v.state for v in snap.reservations] == ["failed"]
    (ev,) = [e for e in world.all_events() if e["kind"] == "relay"
             and e["data"]["state"] == "failed"]
    assert ev["data"]["carrier"] == ids[0] and "stays with that robot" in ev["data"]["reason"]
    assert tasks.advance(world, "lab", task)["status"] == "failed"
    with pytest.raises(Conflict, match="expected running"):
        tasks.cancel(world, "lab", task)
    me = snap.robot(ids[0])
    world.progress("lab", ids[0], grab + 1, "failed", {"fixed": me.fixed, "site": list(
        me.site), "q": list(me.q), "boxes": sorted(me.boxes)})
    assert world.snapshot("lab").reservations == ()
    assert tasks.task_view(world, "lab", task)["state"] == "failed"
    # The plate is free for a new task once it lies again (it is carried: refused).
    assert tasks.running_task(world, "lab", plate) is None
    world.close()


def test_failed_before_the_grab_releases_the_claim(tmp_path: Path) -> None:
    world = World(tmp_path / "world.sqlite", lease_s=600)
    ids, plate, task = setup(world)
    tasks.advance(world, "lab", task)
    assert _plate(world, plate) == ("lying", ids[0])  # claimed by the leg's robot
    world.progress("lab", ids[0], 0, "failed")
    assert tasks.task_view(world, "lab", task)["state"] == "failed"
    assert _plate(world, plate) == ("lying", None)
    assert [v.state for v in world.snapshot("lab").reservations] == ["failed"]
    # Another robot's failure does not touch the task of a new relay of the plate.
    assert tasks.running_task(world, "lab", plate) is None
    world.close()


def test_cancel_not_started_and_in_progress(tmp_path: Path) -> None:
    """Cancel a granted leg not started: its reservation is released whole, the robot idle,
    the plate unclaimed. Cancel in the middle of a carry: the reservation is cut to where the
    robot stands and the step in progress (which it may still report), the plate stays with
    the robot; advance then says cancelled and no leg is granted by progress."""
    world = World(tmp_path / "world.sqlite", lease_s=600)
    ids, plate, task = setup(world)
    tasks.advance(world, "lab", task)
    out = tasks.cancel(world, "lab", task)
    assert out["state"] == "cancelled" and out["carrier"] is None
    assert world.snapshot("lab").reservations == ()
    assert world.snapshot("lab").robot(ids[0]).state == "idle"
    assert _plate(world, plate) == ("lying", None)
    assert tasks.advance(world, "lab", task)["status"] == "cancelled"
    with pytest.raises(Conflict, match="is cancelled"):
        tasks.cancel(world, "lab", task)
    with pytest.raises(NotFound):
        tasks.cancel(world, "lab", 999)

    # A second task on the same plate (the first one ended), cancelled mid-carry.
    task2 = tasks.create_task(world, "lab", plate, {"at": [9, 5.5, 1]}, _legs(world, task))
    tasks.advance(world, "lab", task2)
    steps = _legs(world, task2)[0]["steps"]
    grab = [s["kind"] for s in steps].index("grab")
    for i in range(grab + 2):
        world.progress("lab", ids[0], i, "done")
    me = world.snapshot("lab").robot(ids[0])
    out = tasks.cancel(world, "lab", task2)
    assert out["state"] == "cancelled" and out["carrier"] == ids[0]
    assert "stays with that robot" in out["reason"]
    (v,) = world.snapshot("lab").reservations
    assert v.boxes == me.boxes | frozenset(steps[grab + 2]["boxes"])
    assert (v.next_step, v.last_step) == (grab + 2, grab + 3)
    assert _plate(world, plate) == ("carried", ids[0])
    world.progress("lab", ids[0], grab + 2, "done")  # the step in progress ends it
    assert world.snapshot("lab").reservations == ()
    assert tasks.task_view(world, "lab", task2)["state"] == "cancelled"
    assert replay_events(world.all_events()) == []
    world.close()


def test_waits_between_legs_and_resumes_on_progress(tmp_path: Path) -> None:
    """Leg 1's boxes reserved by another robot when leg 0 ends: the report of leg 0's last
    step makes the task wait (an event naming that robot), and the report that releases that
    reservation grants leg 1 in its transaction; the relay then runs to the end."""
    world = World(tmp_path / "world.sqlite", lease_s=600)
    ids, plate, task = setup(world)
    tasks.advance(world, "lab", task)
    legs = _legs(world, task)
    snap = world.snapshot("lab")
    held = set().union(*(v.boxes for v in snap.reservations), *(r.boxes for r in snap.robots),
                       *snap.lying_plates().values())
    taken = sorted(leg_boxes(legs[1]["steps"]) - leg_boxes(legs[0]["steps"]) - held)[:2]
    assert taken
    intruder = ids[3]
    me = snap.robot(intruder)
    step = {"boxes": taken, "after": {"fixed": me.fixed, "site": list(me.site),
                                       "q": list(me.q), "boxes": sorted(me.boxes)}}
    assert world.request_walk("lab", intruder, {"site": list(me.site)},
                              lambda s, r: Proposal("found", (step,))).status == "found"
    for i in range(len(legs[0]["steps"])):
        world.progress("lab", legs[0]["robot"], i, "done")
    view = tasks.task_view(world, "lab", task)
    assert view["state"] == "running" and view["leg"] == 1 and view["plans"][1] is None
    ev = [e["data"] for e in world.all_events() if e["kind"] == "relay"]
    assert ev[-1]["state"] == "wait" and ev[-1]["waiting_for"] == [intruder], ev[-1]
    again = tasks.advance(world, "lab", task)  # an explicit retry still waits
    assert again["status"] == "wait" and again["waiting_for"] == [intruder]
    world.progress("lab", intruder, 0, "done")  # releases its reservation: leg 1 granted
    view = tasks.task_view(world, "lab", task)
    assert view["leg"] == 1 and view["plans"][1] is not None
    ev = [e["data"] for e in world.all_events() if e["kind"] == "relay"]
    assert ev[-1]["state"] == "granted" and ev[-1]["auto"] is True and ev[-1]["leg"] == 1
    for leg in legs[1:]:
        for i in range(len(leg["steps"])):
            world.progress("lab", leg["robot"], i, "done")
    assert tasks.task_view(world, "lab", task)["state"] == "done"
    assert _plate(world, plate) == ("lying", None)
    assert replay_events(world.all_events()) == []
    world.close()
